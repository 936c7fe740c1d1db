"""Frozen-encoder wrappers for any RL library: the env emits a zoo encoder's state instead of raw observations.

The state is the paper's: ``[phi(o_{t-1}), phi(o_t)]`` (float32, ``2 * latent_dim``) for a frame encoder, where
an episode's first step pairs ``o_0`` with itself; ``s_t = phi(o_t, s_{t-1})`` (float32, ``latent_dim``) for a
recurrent encoder, from a fresh ``s_{-1} ~ initial_state`` at every reset. Every frame is encoded once, under
``torch.no_grad()``, so a replay buffer holds small vectors instead of images.

* :class:`FrozenEncoder` — a gymnasium ``ObservationWrapper`` around one env (CleanRL, SB3, torchrl's
  ``GymWrapper``, RLlib…)::

      env = FrozenEncoder(gym.make("srlfd/Reacher-v0", goal=(0.1, 0.08)), "srlfd-reacher-s16")   # obs (16,)

* :class:`FrozenEncoderVector` — the same state for a gymnasium vector env, **batched**: one encoder forward
  pass per step over all sub-envs (and their final observations), honouring the vector env's autoreset mode
  (next-step, same-step, or disabled with ``reset(options={"reset_mask": …})``)::

      envs = FrozenEncoderVector(gym.make_vec("srlfd/Reacher-v0", num_envs=8, goal=(0.1, 0.08)), "srlfd-reacher-s16")

  (``gym.make_vec(..., wrappers=[lambda e: FrozenEncoder(e, name)])`` also works, one forward per sub-env.)
* :class:`ShapedReward` — the dense training reward of ``srlfd transfer sac``.
* Stable-Baselines3 (the ``rl`` extra; loaded from :mod:`srlfd.sb3` on first use): :class:`EncoderStateVecEnv`
  (batched state for an SB3 ``VecEnv``), :class:`FramePairVecEnv` (raw frame pairs) and
  :class:`FrozenEncoderExtractor` (a features extractor applying the frozen encoder inside the policy).

This module needs only the core install (torch, numpy, gymnasium, safetensors).
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Any, cast

import gymnasium as gym
import numpy as np
import torch
from gymnasium import spaces
from gymnasium.vector import AutoresetMode, VectorEnv, VectorWrapper
from gymnasium.vector.utils import batch_space
from torch import Tensor

from srlfd.errors import ConfigError, SrlfdError
from srlfd.extras import require
from srlfd.nn import Encoder, RecurrentEncoder
from srlfd.registry import load_encoder

if TYPE_CHECKING:  # loaded on first use by __getattr__ (they need SB3, the `rl` extra)
    from srlfd.sb3 import EncoderStateVecEnv, FramePairVecEnv, FrozenEncoderExtractor

__all__ = [
    "FrozenEncoder",
    "FrozenEncoderVector",
    "ShapedReward",
    "EncoderStateVecEnv",
    "FramePairVecEnv",
    "FrozenEncoderExtractor",
    "resolve_encoder",
]

_SB3_NAMES = ("EncoderStateVecEnv", "FramePairVecEnv", "FrozenEncoderExtractor")


def __getattr__(name: str) -> Any:  # the SB3 classes, without importing SB3 for the gymnasium wrappers
    if name in _SB3_NAMES:
        require("stable_baselines3", f"srlfd.wrappers.{name}")
        from srlfd import sb3

        return getattr(sb3, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def resolve_encoder(
    encoder: str | Encoder,
    registry: str | Path | None = None,
    device: str | torch.device | None = None,
    trust_class_path: bool = False,
) -> Encoder:
    """A registry name loaded frozen (:func:`srlfd.registry.load_encoder`, on ``device`` or the CPU), or a loaded
    encoder module put in eval mode (and moved to ``device`` if given)."""
    if isinstance(encoder, str):
        return load_encoder(
            encoder, registry=registry, trust_class_path=trust_class_path, device=device or "cpu"
        )
    if not all(hasattr(encoder, a) for a in ("obs_shape", "latent_dim")):
        raise SrlfdError(
            f"{type(encoder).__name__} is not an srlfd encoder (no obs_shape / latent_dim); pass a "
            "registry name such as 'srlfd-reacher-s16' or a module from srlfd.load_encoder"
        )
    encoder = encoder.eval()
    return encoder.to(device) if device is not None else encoder


def _encoder_name(encoder: Encoder) -> str:
    return str((getattr(encoder, "card", None) or {}).get("name", type(encoder).__name__))


def _check_space(space: gym.Space, encoder: Encoder) -> None:
    """Refuse observations the encoder cannot read, saying how to make the env emit the right ones."""
    name, want = _encoder_name(encoder), tuple(int(s) for s in encoder.obs_shape)
    images = str(getattr(encoder, "obs_dtype", "")) == "uint8"
    fix = (
        (
            f"make the env emit uint8 ({', '.join(map(str, want))}) frames (the Reacher: obs_mode='pixels', "
            f"image_size={want[0]})"
        )
        if images
        else f"make the env emit observations of shape {want}"
    )
    if not isinstance(space, spaces.Box):
        raise SrlfdError(f"{name} reads one array per step, the env's observation space is {space}; {fix}")
    if tuple(space.shape) != want:
        raise SrlfdError(
            f"the env emits observations of shape {tuple(space.shape)}, {name} expects {want}; {fix}"
        )
    if images and space.dtype != np.uint8:
        raise SrlfdError(
            f"the env emits {space.dtype} observations, {name} reads uint8 images (0–255); {fix}"
        )


def _state_space(encoder: Encoder) -> spaces.Box:
    dim = int(encoder.latent_dim) * (1 if getattr(encoder, "recurrent", False) else 2)
    return spaces.Box(-np.inf, np.inf, shape=(dim,), dtype=np.float32)


class _EncoderState:
    """The per-env memory behind both gymnasium wrappers: ``phi(o_{t-1})`` (frame encoders) or ``s_{t-1}``
    (recurrent ones), shape ``(N, latent_dim)`` on the encoder's device, and the last state emitted per env."""

    def __init__(self, encoder: Encoder, num_envs: int) -> None:
        self.encoder = encoder
        self.recurrent = bool(getattr(encoder, "recurrent", False))
        self.num_envs = num_envs
        self.memory: Tensor | None = None
        self.last: np.ndarray | None = None  # (N, state_dim) float32
        self.generator = torch.Generator()  # initial states of recurrent encoders; seeded by reset(seed=…)

    def seed(self, seed: int) -> None:
        self.generator.manual_seed(int(seed))

    @torch.no_grad()
    def advance(
        self,
        obs: np.ndarray,
        starts: np.ndarray,
        rows: np.ndarray | None = None,
        finals: np.ndarray | None = None,
        final_rows: np.ndarray | None = None,
    ) -> tuple[np.ndarray, np.ndarray | None]:
        """Encode one step of every env in one forward pass; returns ``(states (N, D), final_states (M, D))``.

        Args:
            obs: ``(N, *obs_shape)`` observations of all envs.
            starts: ``(N,)`` bool: the observation is an episode's first (``o_0``).
            rows: encode only these envs (a partial reset); the others keep their last state and memory.
            finals: ``(M, *obs_shape)`` last observations of episodes that ended this step (same-step autoreset),
                of the envs ``final_rows``; their states use each env's memory from before this step.
        """
        n = self.num_envs
        rows = np.arange(n) if rows is None else np.asarray(rows, dtype=np.int64)
        final_rows = (
            np.zeros(0, dtype=np.int64) if final_rows is None else np.asarray(final_rows, dtype=np.int64)
        )
        rows_t, final_t = torch.from_numpy(rows), torch.from_numpy(final_rows)
        starts = np.asarray(starts, dtype=bool)
        if self.memory is None and not (starts[rows].all() and len(rows) == n):
            raise SrlfdError("call reset() on the wrapper before step()")
        memory = self.memory
        x = np.asarray(obs)[rows]
        if len(final_rows):
            assert finals is not None and memory is not None
            x = np.concatenate([x, np.asarray(finals)])
        start_t = torch.as_tensor(starts[rows])
        if self.recurrent:
            m = (
                torch.zeros(len(rows), int(self.encoder.latent_dim))
                if memory is None
                else memory[rows_t].clone()
            )
            if start_t.any():
                recurrent = cast(RecurrentEncoder, self.encoder)
                s0 = recurrent.initial_state(int(start_t.sum()), generator=self.generator)
                m = m.to(s0)
                m[start_t.to(m.device)] = s0
            if len(final_rows):
                assert memory is not None
                m = torch.cat([m, memory[final_t].to(m)])
            s_all = self.encoder(x, m)
            states, final_states, new_memory = s_all[: len(rows)], s_all[len(rows) :], s_all[: len(rows)]
        else:
            z_all = self.encoder(x)
            z = z_all[: len(rows)]
            prev = (
                z if memory is None else torch.where(start_t.to(z.device)[:, None], z, memory[rows_t].to(z))
            )
            states, new_memory, final_states = torch.cat([prev, z], dim=1), z, z_all[:0]
            if len(final_rows):
                assert memory is not None
                final_states = torch.cat([memory[final_t].to(z), z_all[len(rows) :]], dim=1)
        if self.memory is None:
            self.memory = new_memory.clone()
        else:
            self.memory[rows_t] = new_memory.to(self.memory)
        out = states.float().cpu().numpy()
        if self.last is None:
            self.last = out.copy()
        else:
            self.last[rows] = out
        finals_out = final_states.float().cpu().numpy() if len(final_rows) else None
        return self.last.copy(), finals_out


class FrozenEncoder(gym.ObservationWrapper):
    """Gymnasium wrapper: observations become a frozen encoder's state, float32 ``(state_dim,)``.

    Frame encoders: ``[phi(o_{t-1}), phi(o_t)]`` (``2 * latent_dim``), ``(phi(o_0), phi(o_0))`` after every
    ``reset``; recurrent encoders: ``s_t = phi(o_t, s_{t-1})`` (``latent_dim``), ``s_{-1}`` drawn from
    ``initial_state`` at every reset (reproducibly: ``reset(seed=…)`` also seeds that draw). Episodes end
    exactly as the env's do; an agent must call ``reset`` after ``terminated`` or ``truncated`` as usual (SB3's
    and gymnasium's vector envs do).

    Args:
        env: emits what the encoder reads: uint8 ``(H, W, C)`` frames for image encoders (the Reacher with
            ``obs_mode="pixels"``), ``obs_shape`` float vectors for recurrent ones.
        encoder: a registry name (``"srlfd-reacher-s16"``, :func:`srlfd.list_encoders`) or a loaded encoder
            module (:func:`srlfd.load_encoder`, or any :mod:`srlfd.nn` encoder); it runs in eval mode and never
            receives gradients.
        registry: look the name up only in this folder.
        device: where the encoder runs (default: CPU for a name, the module's own device for a module).
        trust_class_path: passed to :func:`srlfd.load_encoder`.
    """

    def __init__(
        self,
        env: gym.Env,
        encoder: str | Encoder,
        *,
        registry: str | Path | None = None,
        device: str | torch.device | None = None,
        trust_class_path: bool = False,
    ) -> None:
        super().__init__(env)
        self.encoder = resolve_encoder(encoder, registry, device, trust_class_path)
        _check_space(env.observation_space, self.encoder)
        self.observation_space = _state_space(self.encoder)
        self._state = _EncoderState(self.encoder, num_envs=1)
        self._starting = True

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict]:
        if seed is not None:
            self._state.seed(seed)
        self._starting = True
        return super().reset(seed=seed, options=options)

    def observation(self, observation: np.ndarray) -> np.ndarray:
        starts = np.array([self._starting])
        self._starting = False
        return self._state.advance(np.asarray(observation)[None], starts)[0][0]


class FrozenEncoderVector(VectorWrapper):
    """Gymnasium vector wrapper: the :class:`FrozenEncoder` state for every sub-env, batched.

    Each step runs the encoder once over the ``num_envs`` new observations (plus, under same-step autoreset,
    the final observations of the episodes that just ended). Observations: float32 ``(num_envs, state_dim)``.
    Resets follow the vector env's ``metadata["autoreset_mode"]``:

    * ``NextStep`` (gymnasium's default): the step after a done returns the new episode's ``o_0``, paired with
      itself;
    * ``SameStep``: the done step returns the new ``o_0`` (paired with itself) and ``info["final_obs"][i]``
      becomes the final state of the finished episode (its previous frame with its last frame);
    * ``Disabled``: ``reset(options={"reset_mask": done})`` restarts the masked envs, the others keep their state.

    Args: as :class:`FrozenEncoder`, with ``env`` a ``gymnasium.vector.VectorEnv`` (``gym.make_vec``,
    ``SyncVectorEnv``, ``AsyncVectorEnv``).
    """

    def __init__(
        self,
        env: VectorEnv,
        encoder: str | Encoder,
        *,
        registry: str | Path | None = None,
        device: str | torch.device | None = None,
        trust_class_path: bool = False,
    ) -> None:
        super().__init__(env)
        self.encoder = resolve_encoder(encoder, registry, device, trust_class_path)
        _check_space(env.single_observation_space, self.encoder)
        self.autoreset_mode = AutoresetMode(env.metadata.get("autoreset_mode", AutoresetMode.NEXT_STEP))
        self.single_observation_space = _state_space(self.encoder)
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self._state = _EncoderState(self.encoder, num_envs=self.num_envs)
        self._autoreset = np.zeros(self.num_envs, dtype=bool)

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        mask = (options or {}).get("reset_mask")  # read first: SyncVectorEnv pops it from options
        obs, info = self.env.reset(seed=seed, options=options)
        if seed is not None:
            self._state.seed(seed if isinstance(seed, int) else int(seed[0]))  # a list of seeds: the first
        rows = None if mask is None or self._state.memory is None else np.flatnonzero(mask)
        states, _ = self._state.advance(obs, np.ones(self.num_envs, dtype=bool), rows=rows)
        if rows is None:
            self._autoreset[:] = False
        else:
            self._autoreset[rows] = False
        return states, info

    def step(self, actions: Any) -> tuple[np.ndarray, Any, Any, Any, dict[str, Any]]:
        obs, rewards, terminations, truncations, info = self.env.step(actions)
        done = np.logical_or(terminations, truncations)
        finals = final_rows = None
        if self.autoreset_mode == AutoresetMode.NEXT_STEP:
            starts = self._autoreset.copy()
        elif self.autoreset_mode == AutoresetMode.SAME_STEP:
            starts = done
            final_rows = np.flatnonzero(done)
            if len(final_rows):
                finals = np.stack([np.asarray(info["final_obs"][i]) for i in final_rows])
        else:
            starts = np.zeros(self.num_envs, dtype=bool)
        states, final_states = self._state.advance(obs, starts, finals=finals, final_rows=final_rows)
        if final_states is not None and final_rows is not None:
            final_obs = np.empty(self.num_envs, dtype=object)
            for j, i in enumerate(final_rows):
                final_obs[i] = final_states[j]
            info = {**info, "final_obs": final_obs}
        self._autoreset = done
        return states, rewards, terminations, truncations, info


class ShapedReward(gym.Wrapper):
    """Dense TRAINING reward ``-distance / scale + success_bonus * is_success`` (the env's ``info["distance"]``, m).

    The paper's reward is sparse (1 on success, which also ends the episode); with the light, fast pybullet arm
    that is a hard exploration problem (``docs/notes/environment.md``), so training may use this shaping. Termination is unchanged,
    so a negative per-step reward also rewards finishing early. Evaluation never uses it.

    Args:
        env: a Reacher env (its ``info`` carries ``distance`` and ``is_success``).
        scale: distance (m) that costs 1 per step (default 0.1 m: about half the workspace radius).
        success_bonus: reward added on the success step.
    """

    def __init__(self, env: gym.Env, scale: float = 0.1, success_bonus: float = 1.0) -> None:
        super().__init__(env)
        if scale <= 0:
            raise ConfigError(f"scale must be positive (metres), got {scale}")
        self.scale = float(scale)
        self.success_bonus = float(success_bonus)

    def step(self, action: Any):
        obs, _, terminated, truncated, info = self.env.step(action)
        reward = -float(info["distance"]) / self.scale + self.success_bonus * float(info["is_success"])
        return obs, reward, terminated, truncated, info
