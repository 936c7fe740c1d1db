"""srlfd: State Representation Learning from Demonstration (Merckling et al., LOD 2020).

The public entry points are lazy so that ``import srlfd`` (and ``srlfd --help``) stay fast:

>>> import srlfd
>>> encoder = srlfd.load_encoder("srlfd-ballistic-s4-k6")   # frozen nn.Module, card in encoder.card
"""

from __future__ import annotations

from typing import Any

__version__ = "0.1.0"
__all__ = ["load_encoder", "list_encoders", "__version__"]


def __getattr__(name: str) -> Any:
    if name in ("load_encoder", "list_encoders"):
        from srlfd import registry

        return getattr(registry, name)
    raise AttributeError(f"module 'srlfd' has no attribute {name!r}")
