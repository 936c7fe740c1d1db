"""User-facing errors. The CLI prints these as one line and exits non-zero, without a traceback."""


class SrlfdError(Exception):
    """An error the user can act on; the message says what to do."""


class RegistryError(SrlfdError):
    """A registry entry is unknown, unreadable, tampered with or inconsistent with its card."""
