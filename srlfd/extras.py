"""Optional dependencies ("extras") and the one-line error that names the extra to install.

The core install (``pip install srlfd``: torch, safetensors, numpy, gymnasium) loads every zoo encoder and runs
the gymnasium wrappers of :mod:`srlfd.wrappers`. The rest comes with extras (``pyproject.toml``):

* ``envs``: pybullet — the Reacher (``srlfd/Reacher-v0``);
* ``rl``: stable-baselines3, tensorboard, jsonargparse — the SB3 wrappers (:mod:`srlfd.sb3`), ``srlfd transfer
  sac``, oracles;
* ``data``: minari[hdf5], tqdm — ``srlfd demos``, the Reacher datamodule;
* ``train``: lightning, jsonargparse, torchmetrics, scikit-learn, tensorboard, submitit — ``srlfd fit | export |
  reproduce`` (submitit: ``reproduce … --launcher local|slurm``, :mod:`srlfd.launch`);
* ``reports``: matplotlib, scipy, tensorboard — ``srlfd compare``, plots;
* ``all``: every extra above (the README's commands); ``dev``: ``all`` + pytest, ruff, mypy (the test suite, CI).

:func:`require` imports an optional module or raises :class:`MissingExtraError` (an :class:`SrlfdError` and a
``ModuleNotFoundError``) whose message is one line naming the ``pip install`` command; :func:`missing_extra`
turns any ``ModuleNotFoundError`` for an optional package into that error (the CLI uses it).
"""

from __future__ import annotations

import importlib
from types import ModuleType

from srlfd.errors import SrlfdError

__all__ = ["EXTRAS", "MissingExtraError", "require", "missing_extra", "install_hint"]

#: top-level module -> the extra of ``pyproject.toml`` that installs it
EXTRAS: dict[str, str] = {
    "pybullet": "envs",
    "pybullet_data": "envs",
    "pybullet_utils": "envs",
    "stable_baselines3": "rl",
    "minari": "data",
    "h5py": "data",
    "tqdm": "data",
    "lightning": "train",
    "pytorch_lightning": "train",
    "jsonargparse": "train",
    "torchmetrics": "train",
    "sklearn": "train",
    "submitit": "train",
    "yaml": "train",
    "matplotlib": "reports",
    "PIL": "reports",
    "scipy": "reports",
    "tensorboard": "all",  # used by rl, train and reports alike
}


class MissingExtraError(SrlfdError, ModuleNotFoundError):
    """An optional package is not installed; the message says which ``pip install 'srlfd[EXTRA]'`` brings it."""


def install_hint(module: str) -> str:
    """``pip install 'srlfd[EXTRA]'`` for the top-level ``module`` (``srlfd[all]`` when it is not an extra's)."""
    return f"pip install 'srlfd[{EXTRAS.get(module.partition('.')[0], 'all')}]'"


def require(module: str, feature: str) -> ModuleType:
    """``import module`` or raise :class:`MissingExtraError`: "FEATURE needs PACKAGE: pip install 'srlfd[EXTRA]'".

    Args:
        module: dotted module name, e.g. ``"stable_baselines3.common.vec_env"``.
        feature: what needs it, for the message (e.g. ``"srlfd.wrappers.EncoderStateVecEnv"``).
    """
    try:
        return importlib.import_module(module)
    except ModuleNotFoundError as e:
        raise (missing_extra(e, feature) or e) from None


def missing_extra(error: ModuleNotFoundError, feature: str | None = None) -> MissingExtraError | None:
    """The one-line :class:`MissingExtraError` for ``error`` if it names an optional package, else ``None``."""
    if isinstance(error, MissingExtraError):
        return error
    top = (error.name or "").partition(".")[0]
    if top not in EXTRAS:
        return None
    needs = f"{feature} needs" if feature else "this needs"
    return MissingExtraError(f"{needs} {top}, which is not installed: {install_hint(top)}", name=top)
