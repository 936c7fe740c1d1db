"""srlfd: State Representation Learning from Demonstration (Merckling et al., LOD 2020).

The public entry points are lazy so that ``import srlfd`` (and ``srlfd --help``) stay fast:

>>> import srlfd
>>> encoder = srlfd.load_encoder("srlfd-ballistic-s4-k6")   # frozen nn.Module, card in encoder.card
>>> srlfd.list_methods()                                      # the registered representation methods
['ae', 'pca', 'random', 'srlfd', 'vae']

``import srlfd`` also registers the gymnasium ids ``srlfd/Reacher-v0`` and ``srlfd/ReacherNoisy-v0`` (as a
gymnasium plugin package does), without importing torch or pybullet: at once if gymnasium is already imported,
otherwise right after gymnasium's first import, so ``import srlfd`` alone does not pay for gymnasium either:

>>> import gymnasium as gym
>>> env = gym.make("srlfd/Reacher-v0")          # needs the ``envs`` extra (pybullet) only here
"""

from __future__ import annotations

import sys
import warnings
from collections.abc import Sequence
from importlib.machinery import ModuleSpec
from types import ModuleType
from typing import TYPE_CHECKING, Any

__version__ = "0.1.0"
__all__ = ["load_encoder", "list_encoders", "list_methods", "__version__"]

if TYPE_CHECKING:  # what __getattr__ loads on first use, for IDEs and type checkers
    from srlfd.models.registry import list_methods
    from srlfd.registry import list_encoders, load_encoder

_LAZY = {
    "load_encoder": "srlfd.registry",
    "list_encoders": "srlfd.registry",
    "list_methods": "srlfd.models.registry",  # imports the methods (torch, Lightning) when it is called
}


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        import importlib

        return getattr(importlib.import_module(_LAZY[name]), name)
    raise AttributeError(f"module 'srlfd' has no attribute {name!r}")


def _register_envs() -> None:
    """Register srlfd's gymnasium ids (``srlfd.envs`` imports only gymnasium and :mod:`srlfd.errors`)."""
    try:
        import srlfd.envs  # noqa: F401  (importing it registers the ids)
    except Exception as e:  # never break the user's `import gymnasium`
        warnings.warn(f"srlfd could not register its gymnasium envs: {e}", stacklevel=2)


class _RegisteringLoader:
    """Runs gymnasium's own loader, then registers srlfd's ids, then hands the real loader back to the module."""

    def __init__(self, loader: Any) -> None:
        self._loader = loader

    def create_module(self, spec: ModuleSpec) -> ModuleType | None:
        return self._loader.create_module(spec)

    def exec_module(self, module: ModuleType) -> None:
        self._loader.exec_module(module)
        module.__loader__ = self._loader
        if module.__spec__ is not None:
            module.__spec__.loader = self._loader
        _register_envs()

    def __getattr__(self, name: str) -> Any:
        return getattr(self._loader, name)


class _OnGymnasiumImport:
    """A one-shot ``sys.meta_path`` finder: wraps gymnasium's loader the first time ``gymnasium`` is imported."""

    def find_spec(
        self, name: str, path: Sequence[str] | None = None, target: ModuleType | None = None
    ) -> ModuleSpec | None:
        if name != "gymnasium":
            return None
        if self in sys.meta_path:
            sys.meta_path.remove(self)
        for finder in sys.meta_path:
            find = getattr(finder, "find_spec", None)
            spec = find(name, path, target) if find is not None else None
            if spec is not None:
                if spec.loader is not None and hasattr(spec.loader, "exec_module"):
                    spec.loader = _RegisteringLoader(spec.loader)
                return spec
        return None  # gymnasium is not installed: the import fails as usual


if "gymnasium" in sys.modules:
    _register_envs()
elif not any(isinstance(f, _OnGymnasiumImport) for f in sys.meta_path):
    sys.meta_path.insert(0, _OnGymnasiumImport())
