"""``$SRLFD_REGISTRY``, read in one place: the folders a user puts first on the registry's search path.

Import-light (no torch), so the reproductions' orchestrators, which hand the variable to their child commands,
read it the same way as :mod:`srlfd.registry` and :mod:`srlfd.oracles`, which search it.
"""

from __future__ import annotations

import os
from collections.abc import Mapping
from pathlib import Path

__all__ = ["REGISTRY_ENV", "registry_env_folders", "prepend_registry_folder"]

REGISTRY_ENV = "SRLFD_REGISTRY"
"""``os.pathsep``-separated folders searched before the per-user registry, ``./checkpoints`` and the shipped zoo;
exports go to the first one."""


def registry_env_folders(environ: Mapping[str, str] | None = None) -> list[Path]:
    """The folders of ``$SRLFD_REGISTRY``, in order, empty entries dropped; ``[]`` when it is unset or empty."""
    value = (os.environ if environ is None else environ).get(REGISTRY_ENV, "")
    return [Path(p) for p in value.split(os.pathsep) if p]


def prepend_registry_folder(folder: str | Path, environ: Mapping[str, str] | None = None) -> str:
    """A ``$SRLFD_REGISTRY`` value with ``folder`` first, then the current folders: a child process exports to
    ``folder`` and still finds what the user's registry holds."""
    return os.pathsep.join([str(folder), *map(str, registry_env_folders(environ))])
