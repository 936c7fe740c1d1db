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
import math
import os
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

from srlfd.errors import SrlfdError

if TYPE_CHECKING:  # heavy imports stay inside functions: this module is imported to build `srlfd --help`
    import numpy as np

    from srlfd.nn import Encoder

__all__ = ["SacConfig", "train", "run_dir_for", "check_encoder", "task_goal", "add_arguments", "run"]

SPECIAL_ENCODERS = ("ground-truth", "raw-pixels")
EXPERIMENTS = ("reacher", "reacher-noisy")
#: largest step count, buffer or batch size accepted (the paper's runs: 10⁵ steps, a 10⁶ buffer)
MAX_COUNT = 10**9
#: seeds are in [0, MAX_SEED] (SB3 seeds numpy, which takes 32-bit seeds; the eval envs add 1 000 003)
MAX_SEED = 2**31 - 1


@dataclass
class SacConfig:
    """One SAC transfer run. Defaults: the paper's SAC (256-256 policy and critics, lr 1e-3) and SB3's defaults
    elsewhere, except where a comment says why."""

    encoder: str | Encoder = "ground-truth"
    """Registry name of a frozen frame encoder, or ``ground-truth`` / ``raw-pixels``. In Python, also a loaded
    encoder module (e.g. ``srlfd.load_encoder(name)``): its card names the run, and ``encoder`` becomes that name."""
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
    sparse SAC on the ground truth had 0/30 successes after 30 000 steps: docs/notes/environment.md). Evaluation
    is always sparse."""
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
    overwrite: bool = False
    """Replace a finished run of the same folder (an unfinished one is always replaced)."""
    progress: bool = True
    """A progress bar over the env steps with the last success rate (tqdm, on stderr); it is drawn only on a
    terminal and outside CI (``SRLFD_PROGRESS=1`` forces it); ``--no-progress`` / ``--quiet`` turn it off."""

    def __post_init__(self) -> None:
        self._encoder_module: Encoder | None = (
            None  # not a field: asdict() and the summary keep the name only
        )
        if not isinstance(self.encoder, str):
            name = (getattr(self.encoder, "card", None) or {}).get("name")
            if not isinstance(name, str):
                raise SrlfdError(
                    f"SacConfig(encoder=<{type(self.encoder).__name__}>): the module has no registry card naming it; "
                    "pass a module from srlfd.load_encoder, or save yours with srlfd.registry.save_encoder and pass its name"
                )
            self._encoder_module, self.encoder = self.encoder, name
        if self.experiment not in EXPERIMENTS:
            raise SrlfdError(f"unknown experiment {self.experiment!r}: use one of {', '.join(EXPERIMENTS)}")
        if self.reward not in ("sparse", "dense"):
            raise SrlfdError(
                f"--reward {self.reward!r}: use 'sparse' (the paper's) or 'dense' (-distance shaping)"
            )
        for name in (
            "timesteps",
            "n_envs",
            "eval_every",
            "eval_episodes",
            "batch_size",
            "train_freq",
            "latent_dim",
            "gradient_steps",
            "threads",
        ):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or not 0 < value <= MAX_COUNT:
                raise SrlfdError(
                    f"--{name.replace('_', '-')} must be an integer in [1, {MAX_COUNT}], got {value}"
                )
        for name, value in (("learning-starts", self.learning_starts), ("buffer-size", self.buffer_size)):
            if value is not None and not 0 <= int(value) <= MAX_COUNT:
                raise SrlfdError(f"--{name} must be an integer in [0, {MAX_COUNT}], got {value}")
        if isinstance(self.seed, bool) or not isinstance(self.seed, int) or not 0 <= self.seed <= MAX_SEED:
            raise SrlfdError(f"--seed must be an integer in [0, {MAX_SEED}], got {self.seed}")
        for name, value, low, high, open_low in (
            ("learning-rate", self.learning_rate, 0.0, 1.0, True),
            ("gamma", self.gamma, 0.0, 1.0, False),
            ("tau", self.tau, 0.0, 1.0, True),
        ):
            if not (math.isfinite(value) and (low < value if open_low else low <= value) and value <= high):
                interval = f"{'(' if open_low else '['}{low:g}, {high:g}]"
                raise SrlfdError(f"--{name} must be in {interval}, got {value}")
        for name, text in (("ent-coef", self.ent_coef), ("target-entropy", self.target_entropy)):
            number = _parse_float_or_auto(str(text).removeprefix("auto_"))
            if isinstance(number, float) and not math.isfinite(number):
                raise SrlfdError(f"--{name} must be auto or a finite number, got {text}")


def run_dir_for(cfg: SacConfig) -> Path:
    """``{out}/transfer/{experiment}/{group}/seed{S}`` (:func:`srlfd.runs.run_dir`); the group is the encoder's
    registry name, ``ground-truth``, or ``raw-pixels-s{2 * latent_dim}``."""
    from srlfd.runs import run_dir

    method, state_dim = _group(cfg)
    return run_dir(cfg.out, "transfer", cfg.experiment, method, state_dim=state_dim, seed=cfg.seed)


def _group(cfg: SacConfig) -> tuple[str, int | None]:
    name = str(cfg.encoder)  # a module passed as encoder was replaced by its card's name in __post_init__
    return (name, 2 * cfg.latent_dim) if name == "raw-pixels" else (name, None)


def task_goal(seed: int) -> np.ndarray:
    """The run's task: one goal (x, y) in m drawn from the env's goal law with ``seed``."""
    import numpy as np

    from srlfd.envs.reacher import sample_goals

    return sample_goals(np.random.default_rng(np.random.SeedSequence([seed, 0x5AC])))


def check_encoder(encoder: Encoder, name: str, experiment: str, registry: str | None = None) -> None:
    """Refuse, before any training, an encoder whose card does not fit ``experiment``'s pixel observations."""
    from srlfd.registry import list_encoders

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


# ----------------------------------------------------------------------------------------------- SB3 pieces
def __getattr__(name: str) -> Any:  # `sac.PairFrameReplayBuffer` etc. without importing SB3 at CLI start-up
    if name in (
        "PairConvExtractor",
        "PairFrameReplayBuffer",
        "SuccessEval",
        "replay_buffer_bytes",
        "atomic_save",
    ):
        from srlfd.transfer import sac_parts

        return getattr(sac_parts, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


# ----------------------------------------------------------------------------------------------- building
def make_vec_env(
    cfg: SacConfig, goal: np.ndarray, n_envs: int, seed: int, train: bool, encoder: Encoder | None
) -> Any:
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


def build(cfg: SacConfig) -> tuple[Any, Any, Any, Encoder | None]:
    """Load and check the encoder, make the envs and the SAC agent: ``(model, train_env, eval_env, encoder)``."""
    import torch
    from stable_baselines3 import SAC

    encoder = None
    if cfg.encoder not in SPECIAL_ENCODERS:
        from srlfd.registry import load_encoder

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
        from srlfd.transfer import sac_parts

        policy_kwargs.update(
            features_extractor_class=sac_parts.PairConvExtractor,
            features_extractor_kwargs={"latent_dim": cfg.latent_dim},
            normalize_images=False,
        )
        kwargs["replay_buffer_class"] = sac_parts.PairFrameReplayBuffer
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
        ent_coef=_parse_float_or_auto(cfg.ent_coef),
        target_entropy=_parse_float_or_auto(cfg.target_entropy),
        policy_kwargs=policy_kwargs,
        seed=cfg.seed,
        device=cfg.device,
        verbose=cfg.verbose,
        **kwargs,
    )
    return model, train_env, eval_env, encoder


_RUN_FILES = ("events.out.tfevents.*", "progress.csv", "agent.zip", "agent_last.zip", "summary.json")


def _check_previous(out: Path, overwrite: bool) -> None:
    try:
        status = json.loads((out / "summary.json").read_text()).get("status")
    except (OSError, json.JSONDecodeError):
        return
    if status == "done" and not overwrite:
        raise SrlfdError(
            f"{out} already holds a finished run; pass --overwrite to replace it, or another --seed/--out"
        )


def _clear_previous(out: Path) -> None:
    """Remove a previous run's files (only the ones a run writes), so curves never mix two runs' events."""
    for pattern in _RUN_FILES:
        for f in out.glob(pattern):
            f.unlink()


def train(cfg: SacConfig) -> dict[str, Any]:
    """Run one transfer: build, learn with periodic evaluation and saving, write ``summary.json``; return it."""
    import torch

    from srlfd.registry import git_commit
    from srlfd.runs import progress_enabled, sb3_logger
    from srlfd.transfer import sac_parts

    torch.set_num_threads(cfg.threads)
    out = run_dir_for(cfg)
    _check_previous(out, cfg.overwrite)
    model, train_env, eval_env, encoder = build(cfg)
    _clear_previous(out)
    out.mkdir(parents=True, exist_ok=True)
    method, state_dim = _group(cfg)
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
    t0 = time.perf_counter()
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
        ),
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
        "replay_buffer_bytes": sac_parts.replay_buffer_bytes(model.replay_buffer),
        "git_commit": git_commit(),
        "status": "running",
        "eval": [],
    }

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

    evaluator = sac_parts.SuccessEval(eval_env, cfg.eval_every, cfg.eval_episodes, out, on_eval=write)
    callbacks: list[Any] = [evaluator]
    if progress_enabled(quiet=not cfg.progress):
        desc = f"sac {cfg.encoder} {cfg.experiment} seed {cfg.seed}"
        callbacks.append(sac_parts.ProgressBar(cfg.timesteps, desc, evaluator))
    write([], "running")
    try:
        model.learn(total_timesteps=cfg.timesteps, callback=callbacks, progress_bar=False)
    except KeyboardInterrupt:
        write(evaluator.history, "interrupted")
        raise
    finally:
        train_env.close()
        eval_env.close()
    sac_parts.atomic_save(model, out / "agent.zip")
    write(evaluator.history, "done")
    model.logger.close()
    return summary


# ----------------------------------------------------------------------------------------------- CLI
def add_arguments(parser: argparse.ArgumentParser) -> None:
    defaults = SacConfig()
    parser.add_argument(
        "--encoder",
        required=True,
        help="registry name of a frozen image encoder (e.g. srlfd-reacher-s16), or ground-truth | raw-pixels",
    )
    parser.add_argument(
        "--experiment", choices=EXPERIMENTS, default=defaults.experiment, help=_field_doc("experiment")
    )
    for name in SacConfig.__dataclass_fields__:
        if name in ("encoder", "experiment", "net_arch", "progress"):
            continue
        default = getattr(defaults, name)
        if isinstance(default, bool):
            parser.add_argument(f"--{name.replace('_', '-')}", action="store_true", help=_field_doc(name))
            continue
        typ: Any = type(default) if default is not None else (int if name == "buffer_size" else str)
        typ = _count if typ is int else typ
        choices = ("sparse", "dense") if name == "reward" else None
        parser.add_argument(
            f"--{name.replace('_', '-')}", type=typ, default=default, choices=choices, help=_field_doc(name)
        )
    parser.add_argument(
        "--net-arch", type=int, nargs="+", default=defaults.net_arch, help=_field_doc("net_arch")
    )
    parser.add_argument(
        "--no-progress",
        "--quiet",
        dest="progress",
        action="store_false",
        help="no progress bar (it is drawn only on a terminal outside CI; SRLFD_PROGRESS=1 forces it)",
    )


def _count(text: str) -> int:
    """An integer flag; ``1e5`` style is accepted when it is a whole number (range checks: :class:`SacConfig`)."""
    try:
        return int(text)
    except ValueError:
        pass
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"invalid integer {text!r}") from None
    if not (math.isfinite(value) and value == int(value)):
        raise argparse.ArgumentTypeError(f"invalid integer {text!r}")
    return int(value)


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
    print(
        f"{summary['encoder']} on {summary['experiment']} seed {summary['seed']}: success rate {rate:.3f} after "
        f"{summary['timesteps_done']} steps ({summary['env_steps_per_s']:.1f} steps/s) -> {run_dir_for(SacConfig(**fields))}"
    )
    return 0
