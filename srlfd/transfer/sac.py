"""``srlfd transfer sac``: SB3 SAC on a new Reacher task (one random goal per run) from a frozen encoder's state.

Three kinds of state, picked by ``--encoder``:

* a registry name (``srlfd-reacher-s16``, ``pca-reacher-noisy-s48``…): the frozen encoder runs inside a VecEnv
  wrapper (:class:`srlfd.wrappers.EncoderStateVecEnv`) and SAC sees ``[phi(o_{t-1}), phi(o_t)]``;
* ``ground-truth``: SAC on (θ1, θ̇1, θ2, θ̇2) (``obs_mode="state"``);
* ``raw-pixels``: SAC on the frame pair, its features extractor the paper's phi (:class:`srlfd.nn.ConvEncoder`)
  applied to both frames and trained end to end, with :class:`PairFrameReplayBuffer` storing 2 frames per
  transition instead of SB3's 4.

Everything lands in ``{out}/transfer/{experiment}/{encoder}/seed{S}/``: TensorBoard events (``eval/success_rate``
and SB3's ``rollout/``, ``train/`` tags), ``progress.csv``, ``agent_last.zip`` (saved at every evaluation, so an
interrupted run keeps its last agent), ``agent.zip`` (the final agent; SB3's zip holds the weights as PyTorch
tensors and the hyperparameters as JSON, with a pickled fallback for the few objects JSON cannot hold — load only
agents you trust) and ``summary.json`` (config, goal, evaluation history, final success rate, timings), rewritten
after every evaluation.

Evaluation is always the paper's metric: the success rate of the deterministic policy over ``--eval-episodes``
episodes of the *sparse* task, whatever the training reward (``--reward``).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

from srlfd.errors import SrlfdError

if TYPE_CHECKING:  # heavy imports stay inside functions: this module is imported to build `srlfd --help`
    import numpy as np
    from torch import nn

__all__ = ["SacConfig", "train", "run_dir_for", "check_encoder", "task_goal", "add_arguments", "run"]

SPECIAL_ENCODERS = ("ground-truth", "raw-pixels")
EXPERIMENTS = ("reacher", "reacher-noisy")


@dataclass
class SacConfig:
    """One SAC transfer run. Defaults: the paper's SAC (256-256 policy and critics, lr 1e-3) and SB3's defaults
    elsewhere, except where a comment says why."""

    encoder: str = "ground-truth"
    """Registry name of a frozen frame encoder, or ``ground-truth`` / ``raw-pixels``."""
    experiment: str = "reacher"
    """``reacher`` (clean) or ``reacher-noisy`` (σ = 10 pixel noise + moving distractor)."""
    timesteps: int = 20_000
    """Environment steps (summed over the parallel envs)."""
    seed: int = 0
    """Seeds SAC, the envs and the task goal (drawn from the env's goal law)."""
    n_envs: int = 1
    """Parallel envs (``DummyVecEnv``: one process; the encoder runs batched over them)."""
    eval_every: int = 5_000
    """Evaluate every this many env steps (and once at the end)."""
    eval_episodes: int = 50
    """Episodes per evaluation (the paper: 50)."""
    out: str = "runs"
    """Root of the run folders."""
    registry: str | None = None
    """Look the encoder up only in this folder (default: the registry search path)."""
    reward: str = "dense"
    """Training reward: ``sparse`` (the paper's: 1 on success) or ``dense`` (``-distance/0.1 m + 1`` on success;
    DESIGN.md measured sparse SAC at 0/30 after 30k steps). Evaluation is always sparse."""
    learning_rate: float = 1e-3
    """Adam learning rate of policy, critics and entropy coefficient (the paper: 1e-3)."""
    net_arch: list[int] = field(default_factory=lambda: [256, 256])
    """Hidden layers of the policy and of each critic (the paper: 256-256)."""
    buffer_size: int | None = None
    """Replay capacity in transitions; default: SB3's 1e6 for vector states, 50 000 for raw pixels
    (24.6 KB per transition, 1.2 GB)."""
    learning_starts: int = 100
    """Uniform-random steps before learning starts (SB3 default)."""
    batch_size: int = 256
    """SAC mini-batch (SB3 default)."""
    train_freq: int = 1
    """Env steps (per env) between updates (SB3 default)."""
    gradient_steps: int = 1
    """Gradient steps per update (SB3 default; the authors' later code used a higher update-to-data ratio)."""
    gamma: float = 0.99
    """Discount (SB3 default)."""
    tau: float = 0.005
    """Target-network Polyak coefficient (SB3 default)."""
    ent_coef: str = "auto"
    """Entropy coefficient: ``auto`` (learned, SB3 default), ``auto_<init>`` or a fixed float as text."""
    target_entropy: str = "auto"
    """Entropy target of the learned coefficient: ``auto`` (= −action dim = −2, SB3 default) or a float as text."""
    latent_dim: int = 8
    """raw-pixels only: phi's output per frame (state size 2 × latent_dim; the paper's 16 ↔ 8, 48 ↔ 24)."""
    threads: int = 1
    """``torch.set_num_threads`` (1: one run per core, seeds in parallel)."""
    device: str = "cpu"
    """Torch device of SAC and of the encoder."""
    verbose: int = 0
    """SB3 verbosity (1 also prints SB3's table to stdout)."""

    def __post_init__(self) -> None:
        if self.experiment not in EXPERIMENTS:
            raise SrlfdError(f"unknown experiment {self.experiment!r}: use one of {', '.join(EXPERIMENTS)}")
        if self.reward not in ("sparse", "dense"):
            raise SrlfdError(f"--reward {self.reward!r}: use 'sparse' (the paper's) or 'dense' (-distance shaping)")
        for name in ("timesteps", "n_envs", "eval_every", "eval_episodes", "batch_size", "train_freq", "latent_dim"):
            if int(getattr(self, name)) <= 0:
                raise SrlfdError(f"--{name.replace('_', '-')} must be positive, got {getattr(self, name)}")


def run_dir_for(cfg: SacConfig) -> Path:
    """``{out}/transfer/{experiment}/{encoder}/seed{S}`` (the encoder name is the method folder)."""
    return Path(cfg.out) / "transfer" / cfg.experiment / cfg.encoder / f"seed{cfg.seed}"


def task_goal(seed: int) -> np.ndarray:
    """The run's task: one goal (x, y) in m drawn from the env's goal law with ``seed``."""
    import numpy as np

    from srlfd.envs.reacher import sample_goals

    return sample_goals(np.random.default_rng(np.random.SeedSequence([seed, 0x5AC])))


def check_encoder(encoder: nn.Module, name: str, experiment: str, registry: str | None = None) -> None:
    """Refuse, before any training, an encoder whose card does not fit ``experiment``'s pixel observations."""
    from srlfd.registry import list_encoders

    card = getattr(encoder, "card", {}) or {}
    trained_on = card.get("experiment")
    if trained_on != experiment:
        other = name.replace(str(trained_on), experiment, 1) if trained_on and str(trained_on) in name else None
        names = {c["name"] for c in list_encoders(registry=registry)} if other else set()
        alt = f" or {other}" if other in names else (f" or an encoder trained on {experiment}" if trained_on else "")
        raise SrlfdError(f"{name} was trained on {trained_on}; use --experiment {trained_on}{alt}")
    if getattr(encoder, "recurrent", False) or card.get("recurrent"):
        raise SrlfdError(f"{name} is a recurrent encoder (ballistic); SAC on the Reacher needs a frame encoder")
    if str(getattr(encoder, "obs_dtype", card.get("obs_dtype"))) != "uint8" or len(encoder.obs_shape) != 3:
        raise SrlfdError(
            f"{name} reads {card.get('obs_dtype')} observations of shape {list(encoder.obs_shape)}; "
            "the Reacher emits uint8 (H, W, 3) images: use an image encoder (e.g. srlfd-reacher-s16)"
        )
    h, w, c = encoder.obs_shape
    if h != w or c != 3:
        raise SrlfdError(f"{name} expects images of shape {list(encoder.obs_shape)}; the Reacher renders square RGB")


# ----------------------------------------------------------------------------------------------- SB3 pieces
def _sb3_classes() -> dict[str, type]:
    """Classes that subclass SB3/torch, built lazily so importing this module stays cheap."""
    global _CLASSES
    if _CLASSES:
        return _CLASSES
    import gymnasium as gym
    import numpy as np
    import torch
    from stable_baselines3.common.buffers import BaseBuffer, ReplayBuffer
    from stable_baselines3.common.callbacks import BaseCallback
    from stable_baselines3.common.evaluation import evaluate_policy
    from stable_baselines3.common.torch_layers import BaseFeaturesExtractor
    from stable_baselines3.common.type_aliases import ReplayBufferSamples

    from srlfd.nn import ConvEncoder

    class PairConvExtractor(BaseFeaturesExtractor):
        """The paper's phi applied to both frames of ``(B, 2, H, W, C)`` pixels -> ``(B, 2 * latent_dim)``,
        trained end to end with SAC (raw-pixels baseline). Pixels arrive as floats in 0–255; ``ConvEncoder``
        divides by 255 itself."""

        def __init__(self, observation_space: gym.spaces.Box, latent_dim: int = 8) -> None:
            super().__init__(observation_space, features_dim=2 * latent_dim)
            self.phi = ConvEncoder(latent_dim, obs_shape=tuple(observation_space.shape[1:]))

        def forward(self, observations: torch.Tensor) -> torch.Tensor:
            return self.phi.encode_pair(observations[:, 0], observations[:, 1])

    class PairFrameReplayBuffer(ReplayBuffer):
        """Replay buffer for frame-pair observations ``(2, H, W, C)`` that stores 2 frames per transition, not 4.

        A transition ``((o_{t-1}, o_t), a, r, (o_t, o_{t+1}))`` keeps ``o_t`` and ``o_{t+1}`` only; ``o_{t-1}`` is
        the previous transition's ``o_t`` (same env, one slot earlier) unless the episode starts at ``t``, where
        the pair repeats ``o_0``. Which one applies is decided at ``add`` by comparing frames, so it is exact even
        across resets the buffer is not told about. The oldest slot of a full buffer is never sampled (its
        predecessor was overwritten). Timeouts are handled like SB3's ``ReplayBuffer``.
        """

        def __init__(self, buffer_size: int, observation_space: gym.spaces.Box, action_space: gym.spaces.Space,
                     device: torch.device | str = "auto", n_envs: int = 1, optimize_memory_usage: bool = False,
                     handle_timeout_termination: bool = True) -> None:
            assert len(observation_space.shape) == 4 and observation_space.shape[0] == 2, (
                f"PairFrameReplayBuffer stores (2, H, W, C) frame pairs, got {observation_space.shape}; "
                "wrap the env in srlfd.wrappers.FramePairVecEnv"
            )
            assert not optimize_memory_usage, "PairFrameReplayBuffer already shares frames: leave optimize_memory_usage off"
            BaseBuffer.__init__(self, buffer_size, observation_space, action_space, device, n_envs=n_envs)
            self.buffer_size = max(buffer_size // n_envs, 1)
            self.optimize_memory_usage = False
            self.handle_timeout_termination = handle_timeout_termination
            frame = observation_space.shape[1:]
            self.frames = np.zeros((self.buffer_size, n_envs, *frame), dtype=observation_space.dtype)  # o_t
            self.next_frames = np.zeros((self.buffer_size, n_envs, *frame), dtype=observation_space.dtype)  # o_{t+1}
            self.linked = np.zeros((self.buffer_size, n_envs), dtype=bool)  # o_{t-1} is frames[pos - 1]
            self.actions = np.zeros((self.buffer_size, n_envs, self.action_dim),
                                    dtype=self._maybe_cast_dtype(action_space.dtype))
            self.rewards = np.zeros((self.buffer_size, n_envs), dtype=np.float32)
            self.dones = np.zeros((self.buffer_size, n_envs), dtype=np.float32)
            self.timeouts = np.zeros((self.buffer_size, n_envs), dtype=np.float32)

        def add(self, obs: np.ndarray, next_obs: np.ndarray, action: np.ndarray, reward: np.ndarray,
                done: np.ndarray, infos: list[dict[str, Any]]) -> None:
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
            if self.full:  # skip the oldest slot, self.pos: its predecessor is the newest transition
                inds = (np.random.randint(1, self.buffer_size, size=batch_size) + self.pos) % self.buffer_size
            else:
                inds = np.random.randint(0, self.pos, size=batch_size)
            return self._get_samples(inds, env=env)

        def pairs(self, inds: np.ndarray, env_inds: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
            """The stored transitions' observation and next observation pairs, ``(len(inds), 2, H, W, C)``."""
            cur = self.frames[inds, env_inds]
            before = self.frames[(inds - 1) % self.buffer_size, env_inds]
            link = self.linked[inds, env_inds].reshape(-1, *([1] * (cur.ndim - 1)))
            prev = np.where(link, before, cur)
            return np.stack([prev, cur], axis=1), np.stack([cur, self.next_frames[inds, env_inds]], axis=1)

        def _get_samples(self, batch_inds: np.ndarray, env: Any = None) -> ReplayBufferSamples:
            env_inds = np.random.randint(0, high=self.n_envs, size=(len(batch_inds),))
            obs, next_obs = self.pairs(batch_inds, env_inds)
            not_timeout = 1 - self.timeouts[batch_inds, env_inds]
            data = (obs, self.actions[batch_inds, env_inds], next_obs,
                    (self.dones[batch_inds, env_inds] * not_timeout).reshape(-1, 1),
                    self.rewards[batch_inds, env_inds].reshape(-1, 1))
            return ReplayBufferSamples(*tuple(map(self.to_torch, data)))

    class SuccessEval(BaseCallback):
        """Every ``every`` env steps and at the end: the deterministic policy's success rate over ``episodes``
        episodes of the sparse task, logged as ``eval/success_rate`` (plus ``eval/mean_return``,
        ``eval/mean_ep_length``); then the agent is saved to ``agent_last.zip`` and ``on_eval(history)`` runs."""

        def __init__(self, eval_env: Any, every: int, episodes: int, run_dir: Path, on_eval: Any = None) -> None:
            super().__init__()
            self.eval_env = eval_env
            self.every = every
            self.episodes = episodes
            self.run_dir = run_dir
            self.on_eval = on_eval
            self.history: list[dict[str, float]] = []
            self._next = every

        def evaluate(self) -> None:
            successes: list[bool] = []

            def grab(local: dict[str, Any], _: dict[str, Any]) -> None:
                if local["done"]:
                    successes.append(bool(local["info"].get("is_success", False)))

            returns, lengths = evaluate_policy(self.model, self.eval_env, n_eval_episodes=self.episodes,
                                               deterministic=True, return_episode_rewards=True, callback=grab,
                                               warn=False)
            rate = float(np.mean(successes)) if successes else 0.0
            row = {"timesteps": int(self.num_timesteps), "success_rate": rate,
                   "mean_return": float(np.mean(returns)), "mean_ep_length": float(np.mean(lengths))}
            self.history.append(row)
            for k in ("success_rate", "mean_return", "mean_ep_length"):
                self.logger.record(f"eval/{k}", row[k])
            self.logger.dump(self.num_timesteps)
            _atomic_save(self.model, self.run_dir / "agent_last.zip")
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

    _CLASSES.update(PairConvExtractor=PairConvExtractor, PairFrameReplayBuffer=PairFrameReplayBuffer,
                    SuccessEval=SuccessEval)
    return _CLASSES


_CLASSES: dict[str, type] = {}


def __getattr__(name: str) -> Any:  # `from srlfd.transfer.sac import PairFrameReplayBuffer` builds them on demand
    if name in ("PairConvExtractor", "PairFrameReplayBuffer", "SuccessEval"):
        return _sb3_classes()[name]
    raise AttributeError(name)


def _atomic_save(model: Any, path: Path) -> None:
    tmp = path.with_name(f".{path.stem}.tmp.zip")
    model.save(tmp)
    os.replace(tmp, path)


def replay_buffer_bytes(buffer: Any) -> int:
    """Bytes allocated by a replay buffer's arrays (its full capacity, whether filled or not)."""
    import numpy as np

    return int(sum(v.nbytes for v in vars(buffer).values() if isinstance(v, np.ndarray)))


# ----------------------------------------------------------------------------------------------- building
def make_vec_env(cfg: SacConfig, goal: np.ndarray, n_envs: int, seed: int, train: bool,
                 encoder: nn.Module | None) -> Any:
    """The vectorised Reacher for ``cfg.encoder`` (frames wrapped into the encoder's state or frame pairs).

    ``Monitor`` sits right on the env, so SB3's ``rollout/ep_rew_mean`` is the sparse return (= success rate) even
    when training uses :class:`srlfd.wrappers.ShapedReward`, which wraps it (training envs only)."""
    from stable_baselines3.common.monitor import Monitor
    from stable_baselines3.common.vec_env import DummyVecEnv

    from srlfd.envs import make_env
    from srlfd.wrappers import EncoderStateVecEnv, FramePairVecEnv, ShapedReward

    obs_mode = "state" if cfg.encoder == "ground-truth" else "pixels"
    size = int(encoder.obs_shape[0]) if encoder is not None else 64

    def factory() -> Any:
        env = Monitor(make_env(cfg.experiment, obs_mode=obs_mode, goal=tuple(goal), image_size=size))
        return ShapedReward(env) if (train and cfg.reward == "dense") else env

    venv = DummyVecEnv([factory] * n_envs)
    venv.seed(seed)
    if encoder is not None:
        return EncoderStateVecEnv(venv, encoder, device=cfg.device)
    if cfg.encoder == "raw-pixels":
        return FramePairVecEnv(venv)
    return venv


def _parse_float_or_auto(text: str) -> float | str:
    try:
        return float(text)
    except ValueError:
        return text


def build(cfg: SacConfig) -> tuple[Any, Any, Any, nn.Module | None]:
    """Load and check the encoder, make the envs and the SAC agent: ``(model, train_env, eval_env, encoder)``."""
    import torch
    from stable_baselines3 import SAC

    encoder = None
    if cfg.encoder not in SPECIAL_ENCODERS:
        from srlfd.registry import load_encoder

        encoder = load_encoder(cfg.encoder, registry=cfg.registry, device=cfg.device)
        check_encoder(encoder, cfg.encoder, cfg.experiment, cfg.registry)
    torch.manual_seed(cfg.seed)
    goal = task_goal(cfg.seed)
    train_env = make_vec_env(cfg, goal, cfg.n_envs, cfg.seed, train=True, encoder=encoder)
    n_eval = min(cfg.eval_episodes, 5)  # a few eval envs so the encoder runs batched
    eval_env = make_vec_env(cfg, goal, n_eval, cfg.seed + 1_000_003, train=False, encoder=encoder)
    policy_kwargs: dict[str, Any] = {"net_arch": {"pi": list(cfg.net_arch), "qf": list(cfg.net_arch)}}
    kwargs: dict[str, Any] = {}
    buffer_size = cfg.buffer_size
    if cfg.encoder == "raw-pixels":
        classes = _sb3_classes()
        policy_kwargs.update(features_extractor_class=classes["PairConvExtractor"],
                             features_extractor_kwargs={"latent_dim": cfg.latent_dim}, normalize_images=False)
        kwargs["replay_buffer_class"] = classes["PairFrameReplayBuffer"]
        buffer_size = buffer_size or 50_000
    model = SAC(
        "MlpPolicy", train_env, learning_rate=cfg.learning_rate, buffer_size=buffer_size or 1_000_000,
        learning_starts=cfg.learning_starts, batch_size=cfg.batch_size, tau=cfg.tau, gamma=cfg.gamma,
        train_freq=cfg.train_freq, gradient_steps=cfg.gradient_steps, ent_coef=_parse_float_or_auto(cfg.ent_coef),
        target_entropy=_parse_float_or_auto(cfg.target_entropy), policy_kwargs=policy_kwargs, seed=cfg.seed,
        device=cfg.device, verbose=cfg.verbose, **kwargs,
    )
    return model, train_env, eval_env, encoder


def train(cfg: SacConfig) -> dict[str, Any]:
    """Run one transfer: build, learn with periodic evaluation and saving, write ``summary.json``; return it."""
    import torch
    from stable_baselines3.common.logger import configure

    from srlfd.registry import git_commit

    torch.set_num_threads(cfg.threads)
    model, train_env, eval_env, encoder = build(cfg)
    out = run_dir_for(cfg)
    out.mkdir(parents=True, exist_ok=True)
    model.set_logger(configure(str(out), ["tensorboard", "csv"] + (["stdout"] if cfg.verbose else [])))
    goal = task_goal(cfg.seed)
    t0 = time.perf_counter()
    summary: dict[str, Any] = {
        "encoder": cfg.encoder, "experiment": cfg.experiment, "seed": cfg.seed, "goal": [float(g) for g in goal],
        "state": "ground-truth (θ1, θ̇1, θ2, θ̇2)" if cfg.encoder == "ground-truth" else
        ("frame pair, phi trained end to end" if cfg.encoder == "raw-pixels" else "[phi(o_{t-1}), phi(o_t)] frozen"),
        "state_dim": int(model.observation_space.shape[0]) if encoder is not None or cfg.encoder == "ground-truth"
        else 2 * cfg.latent_dim,
        "encoder_card": {k: encoder.card.get(k) for k in ("name", "method", "experiment", "dataset_id", "sha256")}
        if encoder is not None else None,
        "config": dataclasses.asdict(cfg), "replay_buffer_bytes": replay_buffer_bytes(model.replay_buffer),
        "git_commit": git_commit(), "status": "running", "eval": [],
    }

    def write(history: list[dict[str, float]], status: str = "running") -> None:
        wall = time.perf_counter() - t0
        summary.update(eval=history, status=status, wall_s=wall, timesteps_done=int(model.num_timesteps),
                       env_steps_per_s=model.num_timesteps / wall if wall > 0 else None,
                       final_success_rate=history[-1]["success_rate"] if history else None)
        tmp = out / ".summary.json.tmp"
        tmp.write_text(json.dumps(summary, indent=2) + "\n")
        os.replace(tmp, out / "summary.json")

    evaluator = _sb3_classes()["SuccessEval"](eval_env, cfg.eval_every, cfg.eval_episodes, out, on_eval=write)
    write([], "running")
    try:
        model.learn(total_timesteps=cfg.timesteps, callback=evaluator, progress_bar=False)
    except KeyboardInterrupt:
        write(evaluator.history, "interrupted")
        raise
    finally:
        train_env.close()
        eval_env.close()
    _atomic_save(model, out / "agent.zip")
    write(evaluator.history, "done")
    model.logger.close()
    return summary


# ----------------------------------------------------------------------------------------------- CLI
def add_arguments(parser: argparse.ArgumentParser) -> None:
    defaults = SacConfig()
    parser.add_argument("--encoder", required=True,
                        help="registry name of a frozen image encoder (e.g. srlfd-reacher-s16), or ground-truth | raw-pixels")
    parser.add_argument("--experiment", choices=EXPERIMENTS, default=defaults.experiment)
    for name, f in SacConfig.__dataclass_fields__.items():
        if name in ("encoder", "experiment", "net_arch"):
            continue
        default = getattr(defaults, name)
        typ = type(default) if default is not None else (int if name == "buffer_size" else str)
        choices = ("sparse", "dense") if name == "reward" else None
        parser.add_argument(f"--{name.replace('_', '-')}", type=typ, default=default, choices=choices,
                            help=_field_doc(name))
    parser.add_argument("--net-arch", type=int, nargs="+", default=defaults.net_arch, help=_field_doc("net_arch"))


def _field_doc(name: str) -> str:
    """The attribute docstring of ``SacConfig.<name>`` (read from the source), for ``--help``."""
    import ast
    import inspect

    global _DOCS
    if not _DOCS:
        tree = ast.parse(inspect.getsource(SacConfig))
        body = tree.body[0].body  # type: ignore[attr-defined]
        for a, b in zip(body[:-1], body[1:], strict=True):
            if isinstance(a, ast.AnnAssign) and isinstance(b, ast.Expr) and isinstance(b.value, ast.Constant):
                _DOCS[a.target.id] = " ".join(str(b.value.value).split()).replace("%", "%%")  # type: ignore[union-attr]
    return _DOCS.get(name, "")


_DOCS: dict[str, str] = {}


def run(args: argparse.Namespace) -> int:
    fields = {k: getattr(args, k) for k in SacConfig.__dataclass_fields__ if hasattr(args, k)}
    summary = train(SacConfig(**fields))
    rate = summary["final_success_rate"]
    print(f"{summary['encoder']} on {summary['experiment']} seed {summary['seed']}: success rate {rate:.3f} after "
          f"{summary['timesteps_done']} steps ({summary['env_steps_per_s']:.1f} steps/s) -> {run_dir_for(SacConfig(**fields))}")
    return 0
