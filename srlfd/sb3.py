"""Stable-Baselines3 pieces for frozen srlfd encoders (the ``rl`` extra): vectorised-env wrappers and a features
extractor. Import them from :mod:`srlfd.wrappers` (``srlfd.wrappers.EncoderStateVecEnv``…), which loads this module
only when one is asked for, so the core install (no SB3) can import :mod:`srlfd.wrappers`.

* :class:`EncoderStateVecEnv` runs a frozen registry encoder on every env's frames and emits the paper's state
  ``[phi(o_{t-1}), phi(o_t)]`` (float32, ``2 * latent_dim``), batched over envs in one forward pass under
  ``torch.no_grad()`` (each frame is encoded once: ``phi(o_{t-1})`` is kept from the previous step), so the replay
  buffer holds small vectors instead of images.
* :class:`FramePairVecEnv` emits the raw pair ``(o_{t-1}, o_t)`` as uint8 ``(2, H, W, C)`` for the raw-pixels
  baseline, whose SAC trains the same phi end to end.
* :class:`FrozenEncoderExtractor` is an SB3 features extractor that applies a frozen zoo encoder inside the
  policy, to frame-pair observations ``(2, H, W, C)`` (:class:`FramePairVecEnv`, or gymnasium's
  ``FrameStackObservation(env, 2)``): the replay buffer then holds images, so prefer
  :class:`srlfd.wrappers.FrozenEncoder` unless the policy must see pixels.

Both vec wrappers share the frame-pair bookkeeping of :class:`_PairVecEnv`: on an episode's first step the
previous frame is ``o_0`` itself, and SB3's auto-reset is respected — when ``done[i]`` the returned observation is
the *new* episode's ``o_0`` (so its pair is ``(o_0, o_0)``) while ``info[i]["terminal_observation"]`` (the last
frame of the finished episode, which SB3 bootstraps from on truncation) is paired with that episode's previous
frame.
"""

from __future__ import annotations

import copy
from pathlib import Path
from typing import cast

import gymnasium as gym
import numpy as np
import torch
from gymnasium import spaces
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor
from stable_baselines3.common.vec_env import VecEnv, VecEnvWrapper
from stable_baselines3.common.vec_env.base_vec_env import VecEnvStepReturn

from srlfd.errors import ConfigError, SrlfdError
from srlfd.nn import Encoder, FrameEncoder
from srlfd.registry import load_encoder

__all__ = ["EncoderStateVecEnv", "FramePairVecEnv", "FrozenEncoderExtractor"]


class _PairVecEnv(VecEnvWrapper):
    """Pairs each env's previous and current frame, through a per-frame embedding that is computed once per frame.

    Subclasses define ``_embed(frames: (M, H, W, C) uint8) -> (M, ...)`` and ``_pair(prev, cur) -> observations``;
    the previous step's embeddings are cached, so every frame is embedded (encoded) exactly once.
    """

    def __init__(self, venv: VecEnv, observation_space: spaces.Space) -> None:
        frame_space = venv.observation_space
        if not (
            isinstance(frame_space, spaces.Box)
            and frame_space.dtype == np.uint8
            and len(frame_space.shape) == 3
        ):
            raise ConfigError(
                f"expected uint8 (H, W, C) image observations, got {frame_space}; make the env with obs_mode='pixels'"
            )
        super().__init__(venv, observation_space=observation_space)
        self._prev: np.ndarray | None = None  # embeddings of each env's previous frame, (N, ...)

    def _embed(self, frames: np.ndarray) -> np.ndarray:
        raise NotImplementedError

    def _pair(self, prev: np.ndarray, cur: np.ndarray) -> np.ndarray:
        raise NotImplementedError

    def reset(self) -> np.ndarray:
        z = self._embed(np.asarray(self.venv.reset()))
        self._prev = z  # first step of an episode: o_{t-1} := o_0
        return self._pair(z, z)

    def step_wait(self) -> VecEnvStepReturn:
        obs, rewards, dones, infos = self.venv.step_wait()
        if self._prev is None:
            raise SrlfdError("call reset() before step()")
        # Terminal frames belong to the finished episodes: embed them in the same batch as the new frames.
        term = [i for i, d in enumerate(dones) if d and infos[i].get("terminal_observation") is not None]
        frames = np.asarray(obs)
        if term:
            frames = np.concatenate([frames, np.stack([infos[i]["terminal_observation"] for i in term])])
        z_all = self._embed(frames)
        z = z_all[: self.num_envs]
        if term:
            terminal = self._pair(self._prev[term], z_all[self.num_envs :])
            for j, i in enumerate(term):
                infos[i] = dict(infos[i], terminal_observation=terminal[j])
        # After a done, `obs` is the next episode's o_0 (SB3 auto-reset): its previous frame is itself.
        prev = np.where(dones.reshape(-1, *([1] * (z.ndim - 1))), z, self._prev)
        self._prev = z
        return self._pair(prev, z), rewards, dones, infos


class EncoderStateVecEnv(_PairVecEnv):
    """Observations ``[phi(o_{t-1}), phi(o_t)]``: float32 ``(N, 2 * latent_dim)`` from a frozen frame encoder.

    Each frame is encoded once (the previous step's latents are kept), batched over envs under ``no_grad``.

    Args:
        venv: vectorised env emitting uint8 ``(H, W, C)`` frames matching ``encoder.obs_shape``.
        encoder: a frame encoder (:class:`srlfd.nn.FrameEncoder` contract), e.g. from :func:`srlfd.load_encoder`;
            it is put in eval mode and never receives gradients.
        device: where the encoder runs (the frames are moved there).
    """

    def __init__(self, venv: VecEnv, encoder: Encoder, device: str | torch.device = "cpu") -> None:
        if getattr(encoder, "recurrent", False):
            raise ConfigError(
                "EncoderStateVecEnv takes frame encoders; a recurrent encoder's state is s_t itself, not a frame pair"
            )
        if tuple(venv.observation_space.shape or ()) != tuple(encoder.obs_shape):
            raise ConfigError(
                f"the env emits frames of shape {venv.observation_space.shape}, the encoder expects "
                f"{tuple(encoder.obs_shape)}; make the env with image_size={encoder.obs_shape[0]}"
            )
        self.encoder = encoder.eval().to(device)
        self.device = torch.device(device)
        dim = 2 * int(encoder.latent_dim)
        space = spaces.Box(-np.inf, np.inf, shape=(dim,), dtype=np.float32)
        super().__init__(venv, space)

    @torch.no_grad()
    def _embed(self, frames: np.ndarray) -> np.ndarray:
        return self.encoder(torch.from_numpy(frames).to(self.device)).float().cpu().numpy()

    def _pair(self, prev: np.ndarray, cur: np.ndarray) -> np.ndarray:
        return np.concatenate([prev, cur], axis=1)


class FramePairVecEnv(_PairVecEnv):
    """Observations ``(o_{t-1}, o_t)``: uint8 ``(N, 2, H, W, C)``, for SAC trained end to end on pixels.

    The 4-D space is deliberately not an SB3 "image space", so SB3 neither transposes it nor divides it by 255:
    the features extractor (:class:`srlfd.transfer.sac_parts.PairConvExtractor`) normalises, like every srlfd
    encoder.
    """

    def __init__(self, venv: VecEnv) -> None:
        h, w, c = venv.observation_space.shape  # type: ignore[misc]
        space = spaces.Box(0, 255, shape=(2, h, w, c), dtype=np.uint8)
        super().__init__(venv, space)

    def _embed(self, frames: np.ndarray) -> np.ndarray:
        return frames.copy()  # DummyVecEnv reuses its buffer: keep our own copy of the previous frames

    def _pair(self, prev: np.ndarray, cur: np.ndarray) -> np.ndarray:
        return np.stack([prev, cur], axis=1)


class FrozenEncoderExtractor(BaseFeaturesExtractor):
    """SB3 features extractor: a frozen frame encoder applied to frame pairs, ``[phi(o_{t-1}), phi(o_t)]``.

    Observations: ``(B, 2, H, W, C)`` pairs of raw frames (values 0–255; a 4-D space is not an SB3 "image
    space", so SB3 neither transposes nor rescales it) -> features ``(B, 2 * latent_dim)``. The encoder's
    weights never train (``requires_grad`` off, kept in eval mode), but they are saved with the agent.

    >>> policy_kwargs = {"features_extractor_class": FrozenEncoderExtractor,
    ...                  "features_extractor_kwargs": {"encoder": "srlfd-reacher-s16"}}
    >>> SAC("MlpPolicy", FrameStackObservation(env, 2), policy_kwargs=policy_kwargs)

    Args:
        observation_space: the pair space ``Box(0, 255, (2, H, W, C), uint8)``.
        encoder: a registry name (preferred: the agent's saved ``policy_kwargs`` then hold a name, not a module)
            or a frame-encoder module (copied, so actor and critics never share one object).
        registry: look the name up only in this folder.
    """

    def __init__(
        self, observation_space: gym.spaces.Box, encoder: str | Encoder, registry: str | Path | None = None
    ) -> None:
        phi = load_encoder(encoder, registry=registry) if isinstance(encoder, str) else copy.deepcopy(encoder)
        if getattr(phi, "recurrent", False):
            raise SrlfdError(
                "FrozenEncoderExtractor takes frame encoders; wrap the env in "
                "srlfd.wrappers.FrozenEncoder to give a policy a recurrent encoder's state"
            )
        want = (2, *tuple(phi.obs_shape))
        if tuple(observation_space.shape or ()) != want:
            raise SrlfdError(
                f"FrozenEncoderExtractor expects frame-pair observations of shape {want}, got "
                f"{observation_space.shape}; wrap the env in gymnasium.wrappers.FrameStackObservation(env, 2) "
                "or srlfd.wrappers.FramePairVecEnv"
            )
        super().__init__(observation_space, features_dim=2 * int(phi.latent_dim))
        self.phi = phi.eval().requires_grad_(False)

    def train(self, mode: bool = True) -> FrozenEncoderExtractor:
        super().train(mode)
        self.phi.eval()  # frozen: SB3's set_training_mode must not switch it to training behaviour
        return self

    def forward(self, observations: torch.Tensor) -> torch.Tensor:
        with torch.no_grad():
            return cast(FrameEncoder, self.phi).encode_pair(observations[:, 0], observations[:, 1])
