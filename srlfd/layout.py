"""The repository's layout: ``models/``, ``datamodules/``, ``configs/`` and ``checkpoints/`` at the root are the
packages ``srlfd.models``, ``srlfd.datamodules``, ``srlfd.configs`` and ``srlfd.checkpoints`` (``package-dir`` in
``pyproject.toml``).

From the repository root (the current folder is on ``sys.path``) the folders would also import under their own
names, as second copies of the same files: a class from ``models.base`` is not the one from
``srlfd.models.base``, so ``issubclass`` and registry checks fail in confusing ways. Each of these packages calls
:func:`check_package_name` first, which refuses the bare name with a one-line message.
"""

from __future__ import annotations

__all__ = ["INSTALLED_AS", "check_package_name"]

#: folder at the repository root -> the package it is installed as
INSTALLED_AS = {
    "models": "srlfd.models",
    "datamodules": "srlfd.datamodules",
    "configs": "srlfd.configs",
    "checkpoints": "srlfd.checkpoints",
}


def check_package_name(name: str) -> None:
    """Raise ``ImportError`` if a root folder is being imported as ``name`` instead of its ``srlfd.`` name."""
    if name in INSTALLED_AS:
        raise ImportError(
            f"`import {name}` loads the repository folder {name}/ a second time under another name; "
            f"import {INSTALLED_AS[name]} instead (e.g. `from {INSTALLED_AS[name]} import …`)"
        )
