"""User-facing errors. The CLI prints these as one line and exits non-zero, without a traceback."""


class SrlfdError(Exception):
    """An error the user can act on; the message says what to do."""


class RegistryError(SrlfdError):
    """A registry entry is unknown, unreadable, tampered with or inconsistent with its card."""


class ConfigError(SrlfdError, ValueError):
    """A value the user gave (a config key, a flag, a batch that does not fit the model) is invalid.

    Also a ``ValueError``, so code that caught the ``ValueError`` / ``assert`` these checks used to raise still works.
    """
