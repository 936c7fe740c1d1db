"""``srlfd transfer sac``: SB3 SAC on a new Reacher task (one random goal per run) from a frozen encoder's state.

Three kinds of state, picked by ``--encoder``:

* a registry name (``srlfd-reacher-s16``, ``pca-reacher-noisy-s48``…): the frozen encoder runs inside a VecEnv
  wrapper (:class:`srlfd.wrappers.EncoderStateVecEnv`) and SAC sees ``[phi(o_{t-1}), phi(o_t)]``;
* ``ground-truth``: SAC on (θ1, θ̇1, θ2, θ̇2) (``obs_mode="state"``);
* ``raw-pixels``: SAC on the frame pair, its features extractor the paper's phi (:class:`srlfd.nn.ConvEncoder`)
  applied to both frames and trained end to end, with :class:`PairFrameReplayBuffer` storing 2 frames per
  transition instead of SB3's 4.

Everything lands in ``{out}/transfer/{experiment}/{encoder}/seed{S}/``: TensorBoard events (``eval/success_rate``
and SB3's ``rollout/``, ``train/`` tags), ``progress.csv``, ``agent_last.zip`` and ``replay_buffer.pkl`` (saved at every
evaluation: the same command continues an interrupted run from there; the buffer is deleted when the run ends), ``agent.zip`` (the final agent; SB3's zip holds the weights as PyTorch
tensors and the hyperparameters as JSON, with a pickled fallback for the few objects JSON cannot hold — load only
agents you trust), ``vecnormalize.pkl`` with ``--normalize-state`` (the state's running mean and variance, for
``VecNormalize.load``) and ``summary.json`` (config, goal, evaluation history, final success rate, timings,
and at the end ``state_scale``: how much each state dimension varied in the replay buffer), rewritten after
every evaluation.

Evaluation is always the paper's metric: the success rate of the deterministic policy over ``--eval-episodes``
episodes of the *sparse* task, whatever the training reward (``--reward``).

This module is the runner (:func:`train`); the run's configuration is :class:`~srlfd.transfer.sac_config.SacConfig`
and the command line :mod:`srlfd.transfer.sac_cli`.
"""

from __future__ import annotations

import dataclasses
import json
import os
import pickle
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
import torch
from stable_baselines3 import SAC
from stable_baselines3.common.monitor import Monitor
from stable_baselines3.common.vec_env import DummyVecEnv, VecEnv, VecNormalize

from srlfd.envs import make_env
from srlfd.envs.reacher import sample_goals
from srlfd.errors import SrlfdError
from srlfd.nn import Encoder
from srlfd.registry import git_commit, list_encoders, load_encoder
from srlfd.runs import progress_enabled, sb3_logger
from srlfd.transfer.sac_config import (
    EXPERIMENTS,
    RUN_PLACE_FIELDS,
    SPECIAL_ENCODERS,
    SacConfig,
    parse_float_or_auto,
    raw_pixels_precision,
    run_dir_for,
    run_group,
)
from srlfd.transfer.sac_parts import (
    PairConvExtractor,
    PairFrameReplayBuffer,
    ProgressBar,
    SuccessEval,
    atomic_save,
    filled,
    replay_buffer_bytes,
    state_scale,
)
from srlfd.wrappers import EncoderStateVecEnv, FramePairVecEnv, ShapedReward

__all__ = [
    "SacConfig",
    "train",
    "build",
    "run_dir_for",
    "check_encoder",
    "task_goal",
    "make_vec_env",
    "PairConvExtractor",
    "PairFrameReplayBuffer",
    "SuccessEval",
    "atomic_save",
    "replay_buffer_bytes",
]


def task_goal(seed: int) -> np.ndarray:
    """The run's task: one goal (x, y) in m drawn from the env's goal law with ``seed``."""
    return sample_goals(np.random.default_rng(np.random.SeedSequence([seed, 0x5AC])))


def check_encoder(encoder: Encoder, name: str, experiment: str, registry: str | None = None) -> None:
    """Refuse, before any training, an encoder whose card does not fit ``experiment``'s pixel observations."""
    card = getattr(encoder, "card", {}) or {}
    trained_on = card.get("experiment")
    if getattr(encoder, "recurrent", False) or card.get("recurrent"):
        raise SrlfdError(
            f"{name} is a recurrent encoder trained on {trained_on}; SAC on the Reacher needs a frame encoder, "
            f"e.g. srlfd-{experiment}-s16 (`srlfd zoo list '*-{experiment}-*'`)"
        )
    if trained_on != experiment:
        if trained_on not in EXPERIMENTS:  # --experiment takes the Reacher experiments only
            raise SrlfdError(
                f"{name} was trained on {trained_on}, not on a Reacher experiment; use an encoder trained on "
                f"{experiment}, e.g. srlfd-{experiment}-s16 (`srlfd zoo list '*-{experiment}-*'`)"
            )
        other = name.replace(str(trained_on), experiment, 1) if str(trained_on) in name else None
        names = {c["name"] for c in list_encoders(registry=registry)} if other else set()
        alt = f" or {other}" if other in names else f" or an encoder trained on {experiment}"
        raise SrlfdError(f"{name} was trained on {trained_on}; use --experiment {trained_on}{alt}")
    if str(getattr(encoder, "obs_dtype", card.get("obs_dtype"))) != "uint8" or len(encoder.obs_shape) != 3:
        raise SrlfdError(
            f"{name} reads {card.get('obs_dtype')} observations of shape {list(encoder.obs_shape)}; "
            "the Reacher emits uint8 (H, W, 3) images: use an image encoder (e.g. srlfd-reacher-s16)"
        )
    h, w, c = encoder.obs_shape
    if h != w or c != 3:
        raise SrlfdError(
            f"{name} expects images of shape {list(encoder.obs_shape)}; the Reacher renders square RGB"
        )


# ----------------------------------------------------------------------------------------------- building
def make_vec_env(
    cfg: SacConfig, goal: np.ndarray, n_envs: int, seed: int, train: bool, encoder: Encoder | None
) -> Any:
    """The vectorised Reacher for ``cfg.encoder`` (frames wrapped into the encoder's state or frame pairs).

    ``Monitor`` sits right on the env, so SB3's ``rollout/ep_rew_mean`` is the sparse return (= success rate) even
    when training uses :class:`srlfd.wrappers.ShapedReward`, which wraps it (training envs only)."""
    obs_mode = "state" if cfg.encoder == "ground-truth" else "pixels"
    size = int(encoder.obs_shape[0]) if encoder is not None else 64

    def factory() -> Any:
        env = Monitor(make_env(cfg.experiment, obs_mode=obs_mode, goal=tuple(goal), image_size=size))
        return ShapedReward(env) if (train and cfg.reward == "dense") else env

    venv: VecEnv = DummyVecEnv([factory] * n_envs)
    venv.seed(seed)
    if encoder is not None:
        venv = EncoderStateVecEnv(venv, encoder, device=cfg.device)
    elif cfg.encoder == "raw-pixels":
        return FramePairVecEnv(venv)
    if cfg.normalize_state:
        # The eval env's statistics are frozen and copied from the training env before each evaluation.
        venv = VecNormalize(venv, training=train, norm_obs=True, norm_reward=False, gamma=cfg.gamma)
    return venv


def build(cfg: SacConfig) -> tuple[Any, Any, Any, Encoder | None]:
    """Load and check the encoder, make the envs and the SAC agent: ``(model, train_env, eval_env, encoder)``."""
    encoder = None
    if cfg.encoder not in SPECIAL_ENCODERS:
        if cfg._encoder_module is not None:
            encoder = cfg._encoder_module.eval().to(cfg.device)
        else:
            encoder = load_encoder(str(cfg.encoder), registry=cfg.registry, device=cfg.device)
        check_encoder(encoder, str(cfg.encoder), cfg.experiment, cfg.registry)
    torch.manual_seed(cfg.seed)
    goal = task_goal(cfg.seed)
    train_env = make_vec_env(cfg, goal, cfg.n_envs, cfg.seed, train=True, encoder=encoder)
    n_eval = min(cfg.eval_episodes, 5)  # a few eval envs so the encoder runs batched
    eval_env = make_vec_env(cfg, goal, n_eval, cfg.seed + 1_000_003, train=False, encoder=encoder)
    policy_kwargs: dict[str, Any] = {"net_arch": {"pi": list(cfg.net_arch), "qf": list(cfg.net_arch)}}
    kwargs: dict[str, Any] = {}
    buffer_size = cfg.buffer_size
    if cfg.encoder == "raw-pixels":
        policy_kwargs.update(
            features_extractor_class=PairConvExtractor,
            features_extractor_kwargs={
                "latent_dim": cfg.latent_dim,
                "bf16": raw_pixels_precision(cfg) == "bf16-mixed",
            },
            normalize_images=False,
        )
        kwargs["replay_buffer_class"] = PairFrameReplayBuffer
        buffer_size = buffer_size or 50_000
    model = SAC(
        "MlpPolicy",
        train_env,
        learning_rate=cfg.learning_rate,
        buffer_size=buffer_size or 1_000_000,
        learning_starts=cfg.learning_starts,
        batch_size=cfg.batch_size,
        tau=cfg.tau,
        gamma=cfg.gamma,
        train_freq=cfg.train_freq,
        gradient_steps=cfg.gradient_steps,
        ent_coef=parse_float_or_auto(cfg.ent_coef),
        target_entropy=parse_float_or_auto(cfg.target_entropy),
        policy_kwargs=policy_kwargs,
        seed=cfg.seed,
        device=cfg.device,
        verbose=cfg.verbose,
        **kwargs,
    )
    return model, train_env, eval_env, encoder


_RUN_FILES = (
    "events.out.tfevents.*",
    "progress.csv",
    "progress-upto*.csv",
    "agent.zip",
    "agent_last.zip",
    "replay_buffer.pkl",
    "vecnormalize.pkl",
    "summary.json",
)
_RESUME_IGNORES = ("timesteps", *RUN_PLACE_FIELDS)
"""SacConfig fields an interrupted run may be continued with other values of (where it runs, how long)."""


def _check_previous(out: Path, overwrite: bool) -> None:
    try:
        status = json.loads((out / "summary.json").read_text()).get("status")
    except (OSError, json.JSONDecodeError):
        return
    if status == "done" and not overwrite:
        raise SrlfdError(
            f"{out} already holds a finished run; pass --overwrite to replace it, or another --seed/--out"
        )


def _resumable(out: Path, cfg: SacConfig) -> dict[str, Any] | None:
    """The summary of the interrupted run in ``out`` when ``cfg`` can continue it (``--resume``, a checkpoint on
    disk, the same settings but the :data:`_RESUME_IGNORES`, fewer steps done than asked); otherwise ``None``,
    saying why when there was an unfinished run."""
    try:
        prev = json.loads((out / "summary.json").read_text())
    except (OSError, json.JSONDecodeError):
        return None
    ckpt = prev.get("checkpoint")
    if not cfg.resume or prev.get("status") == "done" or not ckpt:
        return None
    files = ["agent_last.zip", "replay_buffer.pkl"] + (["vecnormalize.pkl"] if cfg.normalize_state else [])
    missing = [f for f in files if not (out / f).is_file()]
    mine = {k: v for k, v in dataclasses.asdict(cfg).items() if k not in _RESUME_IGNORES}
    theirs = {k: v for k, v in (prev.get("config") or {}).items() if k not in _RESUME_IGNORES}
    diff = sorted(k for k in mine.keys() | theirs.keys() if mine.get(k) != theirs.get(k))
    why = (
        f"its {', '.join(missing)} is missing"
        if missing
        else f"its settings differ ({', '.join(f'{k}: {theirs.get(k)} vs {mine.get(k)}' for k in diff)})"
        if diff
        else f"it is at {ckpt['timesteps']} of the {cfg.timesteps} steps asked"
        if int(ckpt["timesteps"]) >= cfg.timesteps
        else None
    )
    if why:
        print(f"{out}: not resuming the unfinished run ({why}); starting over", file=sys.stderr)
        return None
    return prev


def _restore(cfg: SacConfig, out: Path, prev: dict[str, Any], train_env: Any) -> SAC | None:
    """The agent and replay buffer of ``prev``'s last checkpoint on ``train_env`` (and its ``VecNormalize``
    statistics), or ``None`` if the files on disk are not that checkpoint's."""
    ckpt = prev["checkpoint"]
    model = SAC.load(out / "agent_last.zip", env=train_env, device=cfg.device)
    model.load_replay_buffer(out / "replay_buffer.pkl")
    if model.num_timesteps != ckpt["timesteps"] or filled(model.replay_buffer) != ckpt["buffer"]:
        print(f"{out}: the checkpoint files do not match summary.json; starting over", file=sys.stderr)
        return None
    if isinstance(train_env, VecNormalize):
        with open(out / "vecnormalize.pkl", "rb") as f:
            stats = pickle.load(f)  # our own file, written by this runner
        train_env.obs_rms, train_env.ret_rms = stats.obs_rms, stats.ret_rms
    return model


def _clear_previous(out: Path) -> None:
    """Remove a previous run's files (only the ones a run writes), so curves never mix two runs' events."""
    for pattern in _RUN_FILES:
        for f in out.glob(pattern):
            f.unlink()


def train(cfg: SacConfig) -> dict[str, Any]:
    """Run one transfer: build, learn with periodic evaluation and saving, write ``summary.json``; return it."""
    torch.set_num_threads(cfg.threads)
    out = run_dir_for(cfg)
    _check_previous(out, cfg.overwrite)
    prev = _resumable(out, cfg)
    model, train_env, eval_env, encoder = build(cfg)
    restored = _restore(cfg, out, prev, train_env) if prev is not None else None
    if restored is None:
        prev = None
        _clear_previous(out)
    else:
        model = restored
        # SB3's CSV logger truncates progress.csv: keep the rows of the steps before the interruption
        if (out / "progress.csv").is_file():
            os.replace(out / "progress.csv", out / f"progress-upto{model.num_timesteps}.csv")
    out.mkdir(parents=True, exist_ok=True)
    method, state_dim = run_group(cfg)
    hparams = {
        k: v
        for k, v in dataclasses.asdict(cfg).items()
        if isinstance(v, (int, float, str, bool))
        and k not in ("encoder", "experiment", "seed", "out", "progress")
    }
    model.set_logger(
        sb3_logger(
            cfg.out,
            "transfer",
            cfg.experiment,
            method,
            state_dim=state_dim,
            seed=cfg.seed,
            hparams=hparams,
            formats=["tensorboard", "csv"] + (["stdout"] if cfg.verbose else []),
        )
    )
    goal = task_goal(cfg.seed)
    start_steps = int(model.num_timesteps)
    t0 = time.perf_counter() - (float(prev.get("wall_s") or 0.0) if prev else 0.0)  # wall_s: the kept work's
    summary: dict[str, Any] = {
        "encoder": cfg.encoder,
        "experiment": cfg.experiment,
        "seed": cfg.seed,
        "goal": [float(g) for g in goal],
        "state": "ground-truth (θ1, θ̇1, θ2, θ̇2)"
        if cfg.encoder == "ground-truth"
        else (
            "frame pair, phi trained end to end"
            if cfg.encoder == "raw-pixels"
            else "[phi(o_{t-1}), phi(o_t)] frozen"
        )
        + (", standardised (VecNormalize)" if cfg.normalize_state else ""),
        "state_dim": int(model.observation_space.shape[0])
        if encoder is not None or cfg.encoder == "ground-truth"
        else 2 * cfg.latent_dim,
        "encoder_card": {
            k: encoder.card.get(k)
            for k in ("name", "method", "experiment", "dataset_id", "sha256", "path", "shadows")
            if k in encoder.card or k not in ("path", "shadows")  # path: the file loaded (with sha256)
        }
        if encoder is not None
        else None,
        "config": dataclasses.asdict(cfg),
        "precision": raw_pixels_precision(cfg),
        "replay_buffer_bytes": replay_buffer_bytes(model.replay_buffer),
        "git_commit": git_commit(),
        "status": "running",
        "eval": [],
        "resumed_from": [*(prev.get("resumed_from") or []), start_steps] if prev else [],
    }
    if prev:  # its files stay on disk until the next evaluation: a resume killed before then resumes again
        summary["checkpoint"] = prev["checkpoint"]

    def write(history: list[dict[str, float]], status: str = "running") -> None:
        wall = time.perf_counter() - t0
        summary.update(
            eval=history,
            status=status,
            wall_s=wall,
            timesteps_done=int(model.num_timesteps),
            env_steps_per_s=model.num_timesteps / wall if wall > 0 else None,
            final_success_rate=history[-1]["success_rate"] if history else None,
        )
        tmp = out / ".summary.json.tmp"
        tmp.write_text(json.dumps(summary, indent=2) + "\n")
        os.replace(tmp, out / "summary.json")

    def checkpoint(history: list[dict[str, float]]) -> None:
        """After each evaluation (which saved ``agent_last.zip``): the buffer and statistics, then the summary
        naming them, so a killed run resumes from here."""
        if cfg.resume:
            tmp = out / ".replay_buffer.tmp.pkl"
            model.save_replay_buffer(tmp)
            os.replace(tmp, out / "replay_buffer.pkl")
            if isinstance(train_env, VecNormalize):
                train_env.save(str(out / ".vecnormalize.tmp.pkl"))
                os.replace(out / ".vecnormalize.tmp.pkl", out / "vecnormalize.pkl")
            summary["checkpoint"] = {
                "timesteps": int(model.num_timesteps),
                "buffer": filled(model.replay_buffer),
            }
        write(history)

    history = prev["eval"] if prev else None
    evaluator = SuccessEval(
        eval_env, cfg.eval_every, cfg.eval_episodes, out, on_eval=checkpoint, history=history
    )
    callbacks: list[Any] = [evaluator]
    if progress_enabled(quiet=not cfg.progress):
        desc = f"sac {cfg.encoder} {cfg.experiment} seed {cfg.seed}"
        callbacks.append(ProgressBar(cfg.timesteps, desc, evaluator))
    if prev:
        print(
            f"{out}: resuming the interrupted run at step {start_steps} of {cfg.timesteps}", file=sys.stderr
        )
    write(evaluator.history, "running")
    try:
        model.learn(
            total_timesteps=cfg.timesteps - start_steps,
            callback=callbacks,
            progress_bar=False,
            reset_num_timesteps=prev is None,
        )
    except KeyboardInterrupt:
        write(evaluator.history, "interrupted")
        raise
    finally:
        train_env.close()
        eval_env.close()
    atomic_save(model, out / "agent.zip")
    summary["state_scale"] = state_scale(model.replay_buffer)
    if isinstance(train_env, VecNormalize):
        train_env.save(str(out / "vecnormalize.pkl"))
    summary.pop("checkpoint", None)
    write(evaluator.history, "done")
    (out / "replay_buffer.pkl").unlink(missing_ok=True)  # only a resume needs it
    model.logger.close()
    return summary
