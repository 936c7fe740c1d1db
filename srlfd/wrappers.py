"""Vectorised-env wrappers for the transfer phase: a frozen encoder's state, frame pairs, a shaped training reward.

* :class:`EncoderStateVecEnv` runs a frozen registry encoder on every env's frames and emits the paper's state
  ``[phi(o_{t-1}), phi(o_t)]`` (float32, ``2 * latent_dim``), batched over envs in one forward pass under
  ``torch.no_grad()``, so the replay buffer holds small vectors instead of images.
* :class:`FramePairVecEnv` emits the raw pair ``(o_{t-1}, o_t)`` as uint8 ``(2, H, W, C)`` for the raw-pixels
  baseline, whose SAC trains the same phi end to end.
* :class:`ShapedReward` (a gymnasium wrapper) replaces the sparse training reward by ``-distance`` plus a bonus
  on success; evaluation always runs on the unwrapped sparse env.

Both vec wrappers share the frame-pair bookkeeping of :class:`_PairVecEnv`: on an episode's first step the
previous frame is ``o_0`` itself, and SB3's auto-reset is respected — when ``done[i]`` the returned observation is
the *new* episode's ``o_0`` (so its pair is ``(o_0, o_0)``) while ``info[i]["terminal_observation"]`` (the last
frame of the finished episode, which SB3 bootstraps from on truncation) is paired with that episode's previous
frame.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
import torch
from gymnasium import spaces
from stable_baselines3.common.vec_env import VecEnv, VecEnvWrapper
from stable_baselines3.common.vec_env.base_vec_env import VecEnvStepReturn
from torch import nn

__all__ = ["EncoderStateVecEnv", "FramePairVecEnv", "ShapedReward"]


class _PairVecEnv(VecEnvWrapper):
    """Tracks each env's previous frame and turns frames into pairs; subclasses map pairs to observations."""

    def __init__(self, venv: VecEnv, observation_space: spaces.Space) -> None:
        frame_space = venv.observation_space
        assert isinstance(frame_space, spaces.Box) and frame_space.dtype == np.uint8 and len(frame_space.shape) == 3, (
            f"expected uint8 (H, W, C) image observations, got {frame_space}; make the env with obs_mode='pixels'"
        )
        super().__init__(venv, observation_space=observation_space)
        self._prev = np.zeros((venv.num_envs, *frame_space.shape), dtype=np.uint8)

    def _from_pairs(self, prev: np.ndarray, obs: np.ndarray) -> np.ndarray:
        """``prev, obs: (N, H, W, C)`` uint8 -> ``(N, *observation_space.shape)``."""
        raise NotImplementedError

    def reset(self) -> np.ndarray:
        obs = np.asarray(self.venv.reset())
        self._prev = obs.copy()  # first step of an episode: o_{t-1} := o_0
        return self._from_pairs(obs, obs)

    def step_wait(self) -> VecEnvStepReturn:
        obs, rewards, dones, infos = self.venv.step_wait()
        obs = np.asarray(obs)
        # Terminal frames belong to the finished episode: pair them with its previous frame, in the same batch.
        term = [i for i, d in enumerate(dones) if d and infos[i].get("terminal_observation") is not None]
        prev = np.concatenate([self._prev, self._prev[term]]) if term else self._prev
        cur = np.concatenate([obs, np.stack([infos[i]["terminal_observation"] for i in term])]) if term else obs
        # After a done, `obs` is the next episode's o_0 (SB3 auto-reset): its previous frame is itself.
        prev = prev.copy()
        prev[: self.num_envs][dones] = obs[dones]
        out = self._from_pairs(prev, cur)
        for j, i in enumerate(term):
            infos[i] = dict(infos[i], terminal_observation=out[self.num_envs + j])
        self._prev = obs.copy()
        return out[: self.num_envs], rewards, dones, infos


class EncoderStateVecEnv(_PairVecEnv):
    """Observations ``[phi(o_{t-1}), phi(o_t)]``: float32 ``(N, 2 * latent_dim)`` from a frozen frame encoder.

    Args:
        venv: vectorised env emitting uint8 ``(H, W, C)`` frames matching ``encoder.obs_shape``.
        encoder: a frame encoder (:class:`srlfd.nn.FrameEncoder` contract), e.g. from :func:`srlfd.load_encoder`;
            it is put in eval mode and never receives gradients.
        device: where the encoder runs (the frames are moved there).
    """

    def __init__(self, venv: VecEnv, encoder: nn.Module, device: str | torch.device = "cpu") -> None:
        assert not getattr(encoder, "recurrent", False), (
            "EncoderStateVecEnv takes frame encoders; a recurrent encoder's state is s_t itself, not a frame pair"
        )
        assert tuple(venv.observation_space.shape) == tuple(encoder.obs_shape), (  # type: ignore[union-attr]
            f"the env emits frames of shape {venv.observation_space.shape}, the encoder expects "
            f"{tuple(encoder.obs_shape)}; make the env with image_size={encoder.obs_shape[0]}"
        )
        self.encoder = encoder.eval().to(device)
        self.device = torch.device(device)
        dim = 2 * int(encoder.latent_dim)
        space = spaces.Box(-np.inf, np.inf, shape=(dim,), dtype=np.float32)
        super().__init__(venv, space)

    @torch.no_grad()
    def _from_pairs(self, prev: np.ndarray, obs: np.ndarray) -> np.ndarray:
        p = torch.from_numpy(prev).to(self.device)
        o = torch.from_numpy(obs).to(self.device)
        if hasattr(self.encoder, "encode_pair"):
            z = self.encoder.encode_pair(p, o)
        else:
            z = torch.cat([self.encoder(p), self.encoder(o)], dim=1)
        return z.float().cpu().numpy()


class FramePairVecEnv(_PairVecEnv):
    """Observations ``(o_{t-1}, o_t)``: uint8 ``(N, 2, H, W, C)``, for SAC trained end to end on pixels.

    The 4-D space is deliberately not an SB3 "image space", so SB3 neither transposes it nor divides it by 255:
    the features extractor (:class:`srlfd.transfer.sac.PairConvExtractor`) normalises, like every srlfd encoder.
    """

    def __init__(self, venv: VecEnv) -> None:
        h, w, c = venv.observation_space.shape  # type: ignore[misc]
        space = spaces.Box(0, 255, shape=(2, h, w, c), dtype=np.uint8)
        super().__init__(venv, space)

    def _from_pairs(self, prev: np.ndarray, obs: np.ndarray) -> np.ndarray:
        return np.stack([prev, obs], axis=1)


class ShapedReward(gym.Wrapper):
    """Dense TRAINING reward ``-distance / scale + success_bonus * is_success`` (the env's ``info["distance"]``, m).

    The paper's reward is sparse (1 on success, which also ends the episode); with the light, fast pybullet arm
    that is a hard exploration problem (DESIGN.md), so training may use this shaping. Termination is unchanged,
    so a negative per-step reward also rewards finishing early. Evaluation never uses it.

    Args:
        env: a Reacher env (its ``info`` carries ``distance`` and ``is_success``).
        scale: distance (m) that costs 1 per step (default 0.1 m: about half the workspace radius).
        success_bonus: reward added on the success step.
    """

    def __init__(self, env: gym.Env, scale: float = 0.1, success_bonus: float = 1.0) -> None:
        super().__init__(env)
        assert scale > 0, f"scale must be positive (metres), got {scale}"
        self.scale = float(scale)
        self.success_bonus = float(success_bonus)

    def step(self, action: Any):
        obs, _, terminated, truncated, info = self.env.step(action)
        reward = -float(info["distance"]) / self.scale + self.success_bonus * float(info["is_success"])
        return obs, reward, terminated, truncated, info
