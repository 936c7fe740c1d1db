"""The configuration of one ``srlfd transfer sac`` run: :class:`SacConfig`, its checks and its run folder.

Import-light (no torch, no SB3), so the command line (:mod:`srlfd.transfer.sac_cli`, which builds its flags from
this dataclass with jsonargparse) and the Reacher reproduction (which plans run folders) read it without the
runner. The runner itself is :mod:`srlfd.transfer.sac`. Every field's docstring is its ``--help`` text.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol

from srlfd.errors import SrlfdError
from srlfd.runs import run_dir

__all__ = [
    "SacConfig",
    "CardedEncoder",
    "EXPERIMENTS",
    "RUN_PLACE_FIELDS",
    "raw_pixels_precision",
    "accelerator_of",
    "SPECIAL_ENCODERS",
    "run_dir_for",
    "run_group",
]


class CardedEncoder(Protocol):
    """A loaded registry encoder (``srlfd.load_encoder(name)``): a module whose ``card["name"]`` names it."""

    card: dict[str, Any]


SPECIAL_ENCODERS = ("ground-truth", "raw-pixels")
PRECISIONS = ("auto", "32-true", "bf16-mixed")
#: SacConfig fields that say where a run lives and runs and how it reports, not how SAC learns: two runs that
#: differ only in them measure the same thing (the reproduction's report and ``--resume`` compare the others)
RUN_PLACE_FIELDS = ("out", "registry", "threads", "device", "verbose", "overwrite", "resume", "progress")
EXPERIMENTS = ("reacher", "reacher-noisy")
#: largest step count, buffer or batch size accepted (the paper's runs: 10⁵ steps, a 10⁶ buffer)
MAX_COUNT = 10**9
#: seeds are in [0, MAX_SEED] (SB3 seeds numpy, which takes 32-bit seeds; the eval envs add 1 000 003)
MAX_SEED = 2**31 - 1


@dataclass
class SacConfig:
    """One SAC transfer run. Defaults: the paper's SAC (256-256 policy and critics, lr 1e-3) and SB3's defaults
    elsewhere, except where a comment says why."""

    encoder: str | CardedEncoder = "ground-truth"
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
    """Gradient steps per update (SB3 default: 1 per env step). The authors' released code takes 64 every 2
    episodes of at most 50 steps, ~0.64 per env step: ``--train-freq 100 --gradient-steps 64``, about a third fewer
    updates and 1.5× the env steps per second here (``python -m benchmarks sac_schedule``; docs/notes/sac.md).
    Every committed Table 1 run uses SB3's default."""
    gamma: float = 0.99
    """Discount (SB3 default)."""
    tau: float = 0.005
    """Target-network Polyak coefficient (SB3 default)."""
    ent_coef: str = "auto"
    """Entropy coefficient: ``auto`` (learned, SB3 default), ``auto_<init>`` or a fixed float as text."""
    target_entropy: str = "auto"
    """Entropy target of the learned coefficient: ``auto`` (= −action dim = −2, SB3 default) or a float as text."""
    normalize_state: bool = False
    """Standardise the state SAC sees by a running mean and variance (SB3's ``VecNormalize``, observations only,
    clipped at ±10 std; frozen during evaluation; saved to ``vecnormalize.pkl`` beside the agent). For vector
    states (an encoder or the ground truth): the paper's random network emits features ~10⁻³ apart, which SAC
    reads unnormalised by default."""
    latent_dim: int = 8
    """raw-pixels only: phi's output per frame (state size 2 × latent_dim; the paper's 16 ↔ 8, 48 ↔ 24)."""
    precision: str = "auto"
    """raw-pixels only: the precision phi runs at inside SAC: ``bf16-mixed`` (bf16 autocast of the conv, forward
    and backward; weights, optimiser and the MLPs stay fp32), ``32-true``, or ``auto`` = ``bf16-mixed`` where the
    CPU / GPU has native bf16, else ``32-true`` (``srlfd.optim.auto_precision``; the summary records the choice).
    ~1.4× the env steps per second on an AMX-BF16 CPU (``python -m benchmarks sac``). Frozen encoders and the
    ground truth always run fp32."""
    threads: int = 1
    """``torch.set_num_threads`` (1: one run per core, seeds in parallel)."""
    device: str = "cpu"
    """Torch device of SAC and of the encoder."""
    verbose: int = 0
    """SB3 verbosity (1 also prints SB3's table to stdout)."""
    overwrite: bool = False
    """Replace a finished run of the same folder (an unfinished one is resumed, see ``--no-resume``, or replaced)."""
    resume: bool = True
    """Keep the replay buffer at every evaluation (``replay_buffer.pkl``, beside ``agent_last.zip``; ~150 MB for a
    vector state, ~1.2 GB for raw pixels; deleted when the run finishes), and continue an interrupted run of the
    same folder from its last evaluation when its settings match (``--timesteps`` may grow). ``--no-resume``
    starts over and keeps no buffer."""
    progress: bool = True
    """A progress bar over the env steps with the last success rate (tqdm, on stderr); it is drawn only on a
    terminal and outside CI (``SRLFD_PROGRESS=1`` forces it); ``--no-progress`` / ``--quiet`` turn it off."""

    def __post_init__(self) -> None:
        self._encoder_module: Any = (
            None  # the loaded encoder; not a field: asdict() and the summary keep the name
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
        if self.normalize_state and self.encoder == "raw-pixels":
            raise SrlfdError(
                "--normalize-state standardises a vector state; raw-pixels trains its own conv on the frames: "
                "drop --normalize-state or pick an encoder"
            )
        if self.precision not in PRECISIONS:
            raise SrlfdError(f"--precision {self.precision!r}: use one of {', '.join(PRECISIONS)}")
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
            number = parse_float_or_auto(str(text).removeprefix("auto_"))
            if isinstance(number, float) and not math.isfinite(number):
                raise SrlfdError(f"--{name} must be auto or a finite number, got {text}")


def run_dir_for(cfg: SacConfig) -> Path:
    """``{out}/transfer/{experiment}/{group}/seed{S}`` (:func:`srlfd.runs.run_dir`); the group is the encoder's
    registry name, ``ground-truth``, or ``raw-pixels-s{2 * latent_dim}``."""
    method, state_dim = run_group(cfg)
    return run_dir(cfg.out, "transfer", cfg.experiment, method, state_dim=state_dim, seed=cfg.seed)


def run_group(cfg: SacConfig) -> tuple[str, int | None]:
    name = str(cfg.encoder)  # a module passed as encoder was replaced by its card's name in __post_init__
    return (name, 2 * cfg.latent_dim) if name == "raw-pixels" else (name, None)


def raw_pixels_precision(cfg: SacConfig) -> str:
    """The precision phi trains at inside SAC: ``cfg.precision`` resolved (``auto``: bf16 where native on
    ``cfg.device``); ``32-true`` for every state but raw pixels."""
    if cfg.encoder != "raw-pixels":
        return "32-true"
    if cfg.precision != "auto":
        return cfg.precision
    from srlfd.optim import auto_precision  # imports torch: not at module level, `--help` must stay light

    return auto_precision(accelerator_of(cfg.device))


def accelerator_of(device: str) -> str:
    """A torch/SB3 device string -> what :func:`srlfd.optim.native_bf16` checks: ``cuda…`` -> ``cuda``, ``auto``
    -> ``auto`` (SB3 puts ``auto`` on the GPU when there is one, and so does the check), anything else -> ``cpu``."""
    device = str(device)
    if device == "auto":
        return "auto"
    return "cuda" if device.startswith("cuda") else "cpu"


def parse_float_or_auto(text: str) -> float | str:
    """``"0.1"`` -> 0.1; anything that is not a number (``auto``, ``auto_0.1``) is returned as given."""
    try:
        return float(text)
    except ValueError:
        return text
