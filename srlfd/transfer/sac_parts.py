"""The SB3 pieces of ``srlfd transfer sac``: the raw-pixels features extractor, the frame-pair replay buffer and
the success-rate evaluation callback. Module-level classes, so saved agents reload them by import path."""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import torch
from stable_baselines3.common.buffers import BaseBuffer, ReplayBuffer
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.evaluation import evaluate_policy
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor
from stable_baselines3.common.type_aliases import ReplayBufferSamples
from stable_baselines3.common.vec_env import sync_envs_normalization

from srlfd.errors import ConfigError
from srlfd.nn import ConvEncoder

__all__ = ["PairConvExtractor", "PairFrameReplayBuffer", "SuccessEval", "atomic_save", "replay_buffer_bytes"]


class PairConvExtractor(BaseFeaturesExtractor):
    """The paper's phi applied to both frames of ``(B, 2, H, W, C)`` pixels -> ``(B, 2 * latent_dim)``,
    trained end to end with SAC (raw-pixels baseline). Pixels arrive as floats in 0–255; ``ConvEncoder``
    divides by 255 itself. ``bf16=True`` runs phi under bf16 autocast (its backward too) and returns fp32
    features, so the MLPs, the weights and Adam stay fp32; worth it only where bf16 is native
    (:func:`srlfd.optim.native_bf16`)."""

    def __init__(self, observation_space: gym.spaces.Box, latent_dim: int = 8, bf16: bool = False) -> None:
        super().__init__(observation_space, features_dim=2 * latent_dim)
        self.phi = ConvEncoder(latent_dim, obs_shape=tuple(observation_space.shape[1:]))
        self.bf16 = bf16

    def forward(self, observations: torch.Tensor) -> torch.Tensor:
        with torch.autocast(observations.device.type, dtype=torch.bfloat16, enabled=self.bf16):
            features = self.phi.encode_pair(observations[:, 0], observations[:, 1])
        return features.float()


class PairFrameReplayBuffer(ReplayBuffer):
    """Replay buffer for frame-pair observations ``(2, H, W, C)`` that stores 2 frames per transition, not 4.

    A transition ``((o_{t-1}, o_t), a, r, (o_t, o_{t+1}))`` keeps ``o_t`` and ``o_{t+1}`` only; ``o_{t-1}`` is
    the previous transition's ``o_t`` (same env, one slot earlier) unless the episode starts at ``t``, where
    the pair repeats ``o_0``. Which one applies is decided at ``add`` by comparing frames, so it is exact even
    across resets the buffer is not told about. The oldest slot of a full buffer is never sampled (its
    predecessor was overwritten). Timeouts are handled like SB3's ``ReplayBuffer``.
    """

    def __init__(
        self,
        buffer_size: int,
        observation_space: gym.spaces.Box,
        action_space: gym.spaces.Space,
        device: torch.device | str = "auto",
        n_envs: int = 1,
        optimize_memory_usage: bool = False,
        handle_timeout_termination: bool = True,
    ) -> None:
        if not (len(observation_space.shape) == 4 and observation_space.shape[0] == 2):
            raise ConfigError(
                f"PairFrameReplayBuffer stores (2, H, W, C) frame pairs, got {observation_space.shape}; "
                "wrap the env in srlfd.wrappers.FramePairVecEnv"
            )
        if optimize_memory_usage:
            raise ConfigError("PairFrameReplayBuffer already shares frames: leave optimize_memory_usage off")
        BaseBuffer.__init__(self, buffer_size, observation_space, action_space, device, n_envs=n_envs)
        self.buffer_size = max(buffer_size // n_envs, 1)
        self.optimize_memory_usage = False
        self.handle_timeout_termination = handle_timeout_termination
        frame = observation_space.shape[1:]
        self.frames = np.zeros((self.buffer_size, n_envs, *frame), dtype=observation_space.dtype)  # o_t
        self.next_frames = np.zeros(
            (self.buffer_size, n_envs, *frame), dtype=observation_space.dtype
        )  # o_{t+1}
        self.linked = np.zeros((self.buffer_size, n_envs), dtype=bool)  # o_{t-1} is frames[pos - 1]
        self.actions = np.zeros(
            (self.buffer_size, n_envs, self.action_dim), dtype=self._maybe_cast_dtype(action_space.dtype)
        )
        self.rewards = np.zeros((self.buffer_size, n_envs), dtype=np.float32)
        self.dones = np.zeros((self.buffer_size, n_envs), dtype=np.float32)
        self.timeouts = np.zeros((self.buffer_size, n_envs), dtype=np.float32)

    def add(
        self,
        obs: np.ndarray,
        next_obs: np.ndarray,
        action: np.ndarray,
        reward: np.ndarray,
        done: np.ndarray,
        infos: list[dict[str, Any]],
    ) -> None:
        obs, next_obs = np.asarray(obs), np.asarray(next_obs)
        has_prev = self.full or self.pos > 0
        prev_slot = (self.pos - 1) % self.buffer_size
        for e in range(self.n_envs):
            linked = has_prev and np.array_equal(obs[e, 0], self.frames[prev_slot, e])
            if not linked and not np.array_equal(obs[e, 0], obs[e, 1]):
                raise ValueError(
                    "PairFrameReplayBuffer: the observation's older frame is neither the previous transition's "
                    "frame nor a repeat of the current one; feed it consecutive pairs from FramePairVecEnv"
                )
            self.linked[self.pos, e] = linked
        self.frames[self.pos] = obs[:, 1]
        self.next_frames[self.pos] = next_obs[:, 1]
        self.actions[self.pos] = np.asarray(action).reshape(self.n_envs, self.action_dim)
        self.rewards[self.pos] = np.asarray(reward)
        self.dones[self.pos] = np.asarray(done)
        if self.handle_timeout_termination:
            self.timeouts[self.pos] = np.array([info.get("TimeLimit.truncated", False) for info in infos])
        self.pos += 1
        if self.pos == self.buffer_size:
            self.full = True
            self.pos = 0

    def sample(self, batch_size: int, env: Any = None) -> ReplayBufferSamples:
        # np.random's global state, like SB3's buffers: SAC(seed=…) seeds it, so sampling stays reproducible.
        if self.full:  # skip the oldest slot, self.pos: its predecessor is the newest transition
            inds = (np.random.randint(1, self.buffer_size, size=batch_size) + self.pos) % self.buffer_size  # noqa: NPY002
        else:
            inds = np.random.randint(0, self.pos, size=batch_size)  # noqa: NPY002
        return self._get_samples(inds, env=env)

    def pairs(self, inds: np.ndarray, env_inds: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The stored transitions' observation and next observation pairs, ``(len(inds), 2, H, W, C)``."""
        cur = self.frames[inds, env_inds]
        before = self.frames[(inds - 1) % self.buffer_size, env_inds]
        link = self.linked[inds, env_inds].reshape(-1, *([1] * (cur.ndim - 1)))
        prev = np.where(link, before, cur)
        return np.stack([prev, cur], axis=1), np.stack([cur, self.next_frames[inds, env_inds]], axis=1)

    def _get_samples(self, batch_inds: np.ndarray, env: Any = None) -> ReplayBufferSamples:
        env_inds = np.random.randint(0, high=self.n_envs, size=(len(batch_inds),))  # noqa: NPY002
        obs, next_obs = self.pairs(batch_inds, env_inds)
        not_timeout = 1 - self.timeouts[batch_inds, env_inds]
        data = (
            obs,
            self.actions[batch_inds, env_inds],
            next_obs,
            (self.dones[batch_inds, env_inds] * not_timeout).reshape(-1, 1),
            self.rewards[batch_inds, env_inds].reshape(-1, 1),
        )
        return ReplayBufferSamples(*tuple(map(self.to_torch, data)))


class SuccessEval(BaseCallback):
    """Every ``every`` env steps and at the end: the deterministic policy's success rate over ``episodes``
    episodes of the sparse task, logged as ``eval/success_rate`` (plus ``eval/mean_return``,
    ``eval/mean_ep_length``); then the agent is saved to ``agent_last.zip`` and ``on_eval(history)`` runs."""

    def __init__(
        self,
        eval_env: Any,
        every: int,
        episodes: int,
        run_dir: Path,
        on_eval: Any = None,
        history: list[dict[str, float]] | None = None,
    ) -> None:
        """``history``: the evaluations of the run this one resumes (the next comes ``every`` steps after its last)."""
        super().__init__()
        self.eval_env = eval_env
        self.every = every
        self.episodes = episodes
        self.run_dir = run_dir
        self.on_eval = on_eval
        self.history: list[dict[str, float]] = list(history or [])
        self._next = (int(self.history[-1]["timesteps"]) if self.history else 0) + every

    def evaluate(self) -> None:
        successes: list[bool] = []

        def grab(local: dict[str, Any], _: dict[str, Any]) -> None:
            if local["done"]:
                successes.append(bool(local["info"].get("is_success", False)))

        # VecNormalize: evaluate with the training env's current statistics (a no-op for other envs)
        sync_envs_normalization(self.training_env, self.eval_env)
        returns, lengths = evaluate_policy(
            self.model,
            self.eval_env,
            n_eval_episodes=self.episodes,
            deterministic=True,
            return_episode_rewards=True,
            callback=grab,
            warn=False,
        )
        rate = float(np.mean(successes)) if successes else 0.0
        row = {
            "timesteps": int(self.num_timesteps),
            "success_rate": rate,
            "mean_return": float(np.mean(returns)),
            "mean_ep_length": float(np.mean(lengths)),
        }
        self.history.append(row)
        for k in ("success_rate", "mean_return", "mean_ep_length"):
            self.logger.record(f"eval/{k}", row[k])
        self.logger.dump(self.num_timesteps)
        atomic_save(self.model, self.run_dir / "agent_last.zip")
        if self.on_eval is not None:
            self.on_eval(self.history)

    def _on_step(self) -> bool:
        if self.num_timesteps >= self._next:
            self._next += self.every
            self.evaluate()
        return True

    def _on_training_end(self) -> None:
        if not self.history or self.history[-1]["timesteps"] != self.num_timesteps:
            self.evaluate()


class ProgressBar(BaseCallback):
    """A tqdm bar over the run's environment steps (to stderr), its postfix the last evaluation's success rate
    (read from ``evaluator``'s history)."""

    def __init__(self, total: int, desc: str, evaluator: SuccessEval | None = None) -> None:
        super().__init__()
        self.total = total
        self.desc = desc
        self.evaluator = evaluator
        self.bar: Any = None
        self._evals = 0

    def _on_training_start(self) -> None:
        import sys

        from tqdm.auto import tqdm

        self.bar = tqdm(total=self.total, desc=self.desc, unit="step", file=sys.stderr, dynamic_ncols=True)

    def _on_step(self) -> bool:
        self.bar.update(self.model.num_timesteps - self.bar.n)
        self._postfix()
        return True

    def _postfix(self) -> None:
        history = self.evaluator.history if self.evaluator is not None else []
        if len(history) != self._evals:
            self._evals = len(history)
            self.bar.set_postfix(success=f"{history[-1]['success_rate']:.2f}", refresh=False)

    def _on_training_end(self) -> None:
        if self.bar is not None:
            self._postfix()  # the final evaluation runs in the evaluator's training-end hook, before this one
            self.bar.refresh()
            self.bar.close()


def atomic_save(model: Any, path: Path) -> None:
    """``model.save(path)`` through a temp file + rename, so an interrupted save never leaves a broken zip."""
    tmp = path.with_name(f".{path.stem}.tmp.zip")
    model.save(tmp)
    os.replace(tmp, path)


def filled(buffer: ReplayBuffer | None) -> int:
    """Transitions a replay buffer holds (over all its envs; 0 for none)."""
    if buffer is None:
        return 0
    return int((buffer.buffer_size if buffer.full else buffer.pos) * buffer.n_envs)


def replay_buffer_bytes(buffer: Any) -> int:
    """Bytes allocated by a replay buffer's arrays (its full capacity, whether filled or not)."""
    return int(sum(v.nbytes for v in vars(buffer).values() if isinstance(v, np.ndarray)))


def state_scale(buffer: ReplayBuffer) -> dict[str, float | int] | None:
    """How much each dimension of the stored state varies: the median, smallest and largest per-dimension
    standard deviation of the replay buffer's observations (raw, before any ``VecNormalize``: SB3 stores the
    original ones), and how many were used. ``None`` for frame observations or an empty buffer.

    A frozen encoder whose features move by ~1e-3 across frames (the paper's N(0, 0.02) random network) hands SAC
    a state whose differences its default initialisation and learning rate hardly resolve; this says so."""
    obs = getattr(buffer, "observations", None)
    if not isinstance(obs, np.ndarray) or obs.ndim != 3 or obs.dtype == np.uint8:
        return None
    n = buffer.buffer_size if buffer.full else buffer.pos
    if n < 2:
        return None
    std = obs[:n].reshape(-1, obs.shape[-1]).astype(np.float64).std(axis=0)  # every env's transitions
    return {
        "std_median": float(np.median(std)),
        "std_min": float(std.min()),
        "std_max": float(std.max()),
        "samples": int(n * obs.shape[1]),
    }
