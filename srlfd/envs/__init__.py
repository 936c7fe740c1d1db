"""Environments: the PyBullet Reacher (``srlfd/Reacher-v0``, ``srlfd/ReacherNoisy-v0``).

Importing this package registers both ids with gymnasium; so does ``import srlfd`` (:mod:`srlfd` imports this
module as soon as gymnasium is imported). Registration imports gymnasium only: the env module itself, and pybullet
(the ``envs`` extra), load only when an env is made. :func:`make_env` is the one constructor every stage uses,
keyed by the experiment name:

>>> from srlfd.envs import make_env
>>> env = make_env("reacher-noisy", obs_mode="pixels")          # σ = 10 pixel noise + moving ball distractor
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym

from srlfd.errors import SrlfdError

__all__ = ["EXPERIMENTS", "make_env", "REACHER_ID", "REACHER_NOISY_ID"]

REACHER_ID = "srlfd/Reacher-v0"
REACHER_NOISY_ID = "srlfd/ReacherNoisy-v0"
_ENTRY = "srlfd.envs.reacher:ReacherEnv"
#: The paper's step cap (50) is enforced inside the env (``max_steps``), so no TimeLimit wrapper is added.
_VARIANTS: dict[str, dict[str, Any]] = {
    REACHER_ID: {},
    REACHER_NOISY_ID: {"noise_sigma": 10.0, "distractor": True},
}
#: experiment name -> gymnasium id
EXPERIMENTS = {"reacher": REACHER_ID, "reacher-noisy": REACHER_NOISY_ID}

for _id, _kwargs in _VARIANTS.items():
    if _id not in gym.registry:
        gym.register(id=_id, entry_point=_ENTRY, kwargs=_kwargs, disable_env_checker=True)


def make_env(experiment: str, **kwargs: Any) -> gym.Env:
    """The Reacher of ``experiment`` (``"reacher"`` or ``"reacher-noisy"``); ``kwargs`` go to
    :class:`srlfd.envs.reacher.ReacherEnv` (``obs_mode``, ``goal``, ``image_size``, ``noise_sigma``, ``distractor``…)."""
    if experiment not in EXPERIMENTS:
        raise SrlfdError(f"unknown experiment {experiment!r}: make_env knows {sorted(EXPERIMENTS)}")
    return gym.make(EXPERIMENTS[experiment], **kwargs)
