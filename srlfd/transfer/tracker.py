"""``srlfd transfer tracker --encoder NAME``: the ballistic tracker psi_new on a frozen encoder's states (paper §5).

psi_new (one hidden layer of 32, LeakyReLU, output 2) learns to predict the projectile's next position from
the state s_t; it is scored on the paper's tracker validation paths by the tracking error, the mean over the
10 predictions per path of the squared L2 distance to the true next position (m²).

``--encoder`` is a registry name (``srlfd.load_encoder``) or one of the baselines, all through the same loop:

* ``ground-truth``: s_t = (x, y, vx, vy); ``position``: s_t = (x, y);
* ``random``: the ballistic phi with weights ~ N(0, 0.02), frozen; ``end-to-end``: the same phi trained jointly
  with psi_new (both of size ``--state-dim``);
* ``kalman``: the paper's Kalman filter (no learning), see :func:`srlfd.envs.ballistic.kalman_predictions`.

Runs land in ``<out>/transfer/<experiment>/<method>/seed<N>/`` (TensorBoard events with ``val/tracking_error``
per epoch, hparams, and ``summary.json``). The reported error is the mean over the last 5 validation epochs, as
in the paper's Figure 4 (fewer when the run is shorter).

This module stays import-light: torch and Lightning are imported inside functions.
"""

from __future__ import annotations

import argparse
import json
import math
import time
from dataclasses import asdict, dataclass, field, fields, replace
from pathlib import Path
from typing import Any

from srlfd.ballistic_budgets import TRACKER_BUDGETS, TrackerBudget  # defined once there (no torch import)
from srlfd.errors import SrlfdError
from srlfd.schedules import LR_SCHEDULES

ENCODER_CARD_KEYS = ("name", "method", "experiment", "dataset_id", "sha256", "path", "shadows")
"""Card fields a run's summary records about a registry encoder: which file was loaded (``path``, ``sha256``) and
the shipped entry it hides, if any (``shadows``, see :func:`srlfd.registry.load_encoder`)."""
BASELINES = ("ground-truth", "position", "random", "end-to-end", "kalman")
"""Names ``--encoder`` accepts besides registry entries."""
LAST_EPOCHS = 5
"""The reported error averages this many last validation epochs (paper: "over last 5 epochs")."""
TRAIN_LAWS = ("oracles", "validation")
"""Names of the tracker's training laws (:data:`srlfd.datamodules.ballistic.TRACKER_TRAIN_LAWS`; kept here so
``srlfd --help`` need not import torch)."""


@dataclass(kw_only=True)
class TrackerConfig:
    """One ``srlfd transfer tracker`` run (the flags are these fields; ``--config FILE`` reads them from YAML through
    jsonargparse, and flags given beside it override the file).

    Attributes:
        encoder: registry name (e.g. srlfd-ballistic-s4-k6) or a baseline: ground-truth, position, random,
            end-to-end, kalman.
        seed: seed of the tracker's init, data and s_0.
        budget: named budget of srlfd.ballistic_budgets.TRACKER_BUDGETS (quick, paper, smoke).
        iterations: override: iterations per epoch.
        epochs: override: maximum epochs.
        patience: override: early-stopping patience (epochs).
        lr: override: Adam learning rate.
        lr_schedule: override: learning-rate schedule: constant, cosine (anneals to 0 over the run) or
            warmup-cosine (a linear warm-up over the first 5 % of the iterations, then the cosine).
        standardize: override: standardise the tracker's input states (quick: on; paper: off).
        train_law: override: the tracker's training paths: validation (v0 = 20, alpha0 in [25, 55] deg) or oracles
            (the oracles' family, v0 in [10, 30], alpha0 in [20, 70] deg).
        hidden: psi_new's hidden width (paper: 32).
        state_dim: state size of the random / end-to-end phi.
        kalman_position_var: kalman: initial position variance in m² (0 = the paper's equations, exact after 2
            points).
        registry: look the encoder up in this folder only.
        out: runs folder; the run goes to OUT/transfer/EXPERIMENT/...
        experiment: experiment folder name under OUT/transfer.
        name: method folder name (default: derived from the encoder).
    """

    encoder: str | None = None
    seed: int = 0
    budget: str = field(default="quick", metadata={"choices": tuple(sorted(TRACKER_BUDGETS))})
    iterations: int | None = None
    epochs: int | None = None
    patience: int | None = None
    lr: float | None = None
    lr_schedule: str | None = field(default=None, metadata={"choices": LR_SCHEDULES})
    standardize: bool | None = None
    train_law: str | None = field(default=None, metadata={"choices": TRAIN_LAWS})
    hidden: int = 32
    state_dim: int = 4
    kalman_position_var: float = 0.0
    registry: str | None = None
    out: str = "runs"
    experiment: str = "ballistic"
    name: str | None = None


_FLAG_TYPES: dict[str, type] = {"int": int, "float": float, "str": str}


def _field_help() -> dict[str, str]:
    """Each field's help text, from :class:`TrackerConfig`'s docstring (``docstring_parser``, as jsonargparse)."""
    import docstring_parser

    doc = docstring_parser.parse(TrackerConfig.__doc__ or "")
    return {p.arg_name: " ".join((p.description or "").split()) for p in doc.params}


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """One flag per :class:`TrackerConfig` field (``--kalman-position-var`` for ``kalman_position_var``), help
    text from its docstring; every default is the dataclass's (flags not given stay unset, so ``--config``'s
    values are not overridden by defaults)."""
    helps = _field_help()
    parser.add_argument(
        "--config", default=None, help="YAML file of TrackerConfig fields (read by jsonargparse)"
    )
    for f in fields(TrackerConfig):
        flag = "--" + f.name.replace("_", "-")
        kind = str(f.type).replace(" | None", "")
        # None means "the budget's value" (the help says so): only a real default is worth printing
        text = helps[f.name] if f.default is None else f"{helps[f.name]} (default: {f.default})"
        text = text.replace("%", "%%")  # argparse %-formats help strings
        if kind == "bool":
            parser.add_argument(
                flag, action=argparse.BooleanOptionalAction, default=argparse.SUPPRESS, help=text
            )
            continue
        parser.add_argument(
            flag,
            type=_FLAG_TYPES[kind],
            choices=f.metadata.get("choices"),
            default=argparse.SUPPRESS,
            help=text,
        )


def config_from_args(args: argparse.Namespace) -> TrackerConfig:
    """The run's :class:`TrackerConfig`: the dataclass defaults, then ``--config`` (jsonargparse validates the file
    against the dataclass: unknown keys and wrong types are refused), then the flags given."""
    values: dict[str, Any] = {}
    path = getattr(args, "config", None)
    if path:
        from jsonargparse import ArgumentParser

        reader = ArgumentParser(exit_on_error=False)
        reader.add_class_arguments(TrackerConfig)
        try:
            values = reader.parse_path(path, defaults=False).as_dict()
        except Exception as e:  # jsonargparse raises ArgumentError / ValueError with a multi-line message
            lines = [ln.strip() for ln in str(e).splitlines() if ln.strip()] or [type(e).__name__]
            first = " ".join(lines[:2])
            raise SrlfdError(f"--config {path}: {first}; keys are TrackerConfig's fields (--help)") from None
        values.pop("__path__", None)
    for f in fields(TrackerConfig):
        if hasattr(args, f.name):
            values[f.name] = getattr(args, f.name)
    cfg = TrackerConfig(**values)
    if not cfg.encoder:
        raise SrlfdError(
            "--encoder is required (a registry name or a baseline), on the command line or in --config"
        )
    return cfg


def run(args: argparse.Namespace) -> int:
    return run_config(config_from_args(args))


def run_config(cfg: TrackerConfig) -> int:
    """Train one tracker from its config and print its result (``srlfd transfer tracker``)."""
    from srlfd.runs import quiet_lightning

    quiet_lightning()
    assert cfg.encoder is not None
    summary = train_tracker(
        cfg.encoder,
        seed=cfg.seed,
        budget=resolve_budget(
            cfg.budget,
            cfg.iterations,
            cfg.epochs,
            cfg.patience,
            cfg.lr,
            cfg.lr_schedule,
            cfg.standardize,
            cfg.train_law,
        ),
        budget_name=cfg.budget,
        state_dim=cfg.state_dim,
        hidden=cfg.hidden,
        kalman_position_var=cfg.kalman_position_var,
        registry=cfg.registry,
        out=cfg.out,
        experiment=cfg.experiment,
        name=cfg.name,
    )
    if summary["diverged"]:
        raise SrlfdError(
            f"{summary['method']} seed {summary['seed']}: training diverged (tracking error not finite, "
            f"summary in {summary['run_dir']}); lower --lr (was {summary['lr']})"
        )
    print(
        f"{summary['method']} seed {summary['seed']}: tracking error {summary['tracking_error']:.6g} m² "
        f"({summary['tracking_error'] * 1e3:.4g} ×10⁻³) in {summary['duration_s']:.1f} s -> {summary['run_dir']}"
    )
    return 0


def resolve_budget(
    name: str,
    iterations: int | None = None,
    epochs: int | None = None,
    patience: int | None = None,
    lr: float | None = None,
    lr_schedule: str | None = None,
    standardize: bool | None = None,
    train_law: str | None = None,
) -> TrackerBudget:
    """The named budget with overrides applied; refuses non-positive values."""
    if name not in TRACKER_BUDGETS:
        raise SrlfdError(f"unknown budget {name!r}; choose one of {', '.join(sorted(TRACKER_BUDGETS))}")
    numeric: dict[str, Any] = {
        "iterations_per_epoch": iterations,
        "max_epochs": epochs,
        "patience": patience,
        "lr": lr,
    }
    for key, value in numeric.items():
        flag = f"--{key.replace('_per_epoch', '').replace('max_', '')}"
        if value is not None and not (math.isfinite(value) and value > 0):
            raise SrlfdError(f"{flag} must be positive (and finite), got {value}")
        if value is not None and key != "lr" and value > MAX_COUNT:
            raise SrlfdError(f"{flag} must be at most {MAX_COUNT}, got {value}")
    if lr is not None and lr > MAX_LR:
        raise SrlfdError(f"--lr must be at most {MAX_LR} (an Adam step that large diverges), got {lr}")
    overrides = {**numeric, "lr_schedule": lr_schedule, "standardize": standardize, "train_law": train_law}
    return replace(TRACKER_BUDGETS[name], **{k: v for k, v in overrides.items() if v is not None})


#: largest --lr accepted (Adam; the budgets use 1e-4 to 3e-2)
MAX_LR = 1.0
#: largest --iterations / --epochs / --patience accepted
MAX_COUNT = 10**9
#: seeds are in [0, MAX_SEED] (Lightning's and numpy's seeding take 32-bit seeds)
MAX_SEED = 2**31 - 1


def check_inputs(
    seed: int,
    budget: TrackerBudget,
    state_dim: int = 4,
    hidden: int = 32,
    kalman_position_var: float = 0.0,
) -> None:
    """Refuse, before anything is written, the values a run cannot use (one :class:`SrlfdError` naming the flag)."""
    if isinstance(seed, bool) or not isinstance(seed, int) or not 0 <= seed <= MAX_SEED:
        raise SrlfdError(f"--seed must be an integer in [0, {MAX_SEED}], got {seed}")
    if not 0 < hidden <= MAX_COUNT:
        raise SrlfdError(f"--hidden must be positive, got {hidden}")
    if not 0 < state_dim <= 1 << 16:
        raise SrlfdError(f"--state-dim must be positive (at most {1 << 16}), got {state_dim}")
    if not (math.isfinite(kalman_position_var) and kalman_position_var >= 0):
        raise SrlfdError(f"--kalman-position-var must be non-negative, got {kalman_position_var}")
    resolve_budget(
        "smoke",
        budget.iterations_per_epoch,
        budget.max_epochs,
        budget.patience,
        budget.lr,
    )  # the same checks as the CLI's overrides, on the budget used


def _finite_or_none(value: float) -> float | None:
    """``value``, or None where it is NaN or infinite (``summary.json`` stays strict JSON)."""
    return value if math.isfinite(value) else None


def method_spec(
    encoder: str, state_dim: int, card: dict[str, Any] | None = None
) -> tuple[str, int | None, int | None]:
    """``(method, S, K)`` of the run folder ``{method}[-s{S}][-k{K}]`` (:func:`srlfd.runs.group_name`):
    ``ground-truth``, ``position``, ``kalman``, ``random-s4``, ``end-to-end-s4``, or for a registry encoder its
    card's method, state size and number of heads (``srlfd-ballistic-s4-k6`` → ``srlfd-s4-k6``)."""
    if encoder in ("ground-truth", "position", "kalman"):
        return encoder, None, None
    if encoder in ("random", "end-to-end"):
        return encoder, state_dim, None
    assert card is not None
    tasks = card.get("tasks", card.get("n_heads"))  # cards exported before the rename say n_heads
    return (
        str(card.get("method", "encoder")),
        int(card.get("state_dim", card["latent_dim"])),
        (int(tasks) if tasks is not None else None),
    )


def _build_states(encoder: str, state_dim: int, seed: int, registry: str | None) -> tuple[Any, int, Any]:
    """``(states module, state size, card or None)`` for an encoder name or baseline."""
    from srlfd.transfer._tracker_impl import EncoderStates, GroundTruthStates, PositionStates

    if encoder == "ground-truth":
        return GroundTruthStates(), 4, None
    if encoder == "position":
        return PositionStates(), 2, None
    if state_dim <= 0:
        raise SrlfdError(f"--state-dim must be positive, got {state_dim}")
    from srlfd.nn import LinearRecurrentEncoder

    if encoder == "random":
        random_phi = LinearRecurrentEncoder(state_dim, init_std=0.02, seed=seed)
        return EncoderStates(random_phi, trainable=False), state_dim, None
    if encoder == "end-to-end":
        return EncoderStates(LinearRecurrentEncoder(state_dim), trainable=True), state_dim, None
    from srlfd.registry import load_encoder

    phi = load_encoder(encoder, registry=registry)  # RegistryError lists close names when unknown
    card = phi.card
    if tuple(card["obs_shape"]) != (2,):
        raise SrlfdError(
            f"encoder {encoder!r} takes observations of shape {tuple(card['obs_shape'])}; the tracker "
            "feeds (x, y) positions — pick a ballistic encoder (srlfd zoo list 'srlfd-ballistic-*')"
        )
    from srlfd.nn import state_dim_of

    return EncoderStates(phi, trainable=False), state_dim_of(phi), card


def _tracker_module(states_module: Any, s_dim: int, seed: int, budget: TrackerBudget, hidden: int) -> Any:
    """psi_new on ``states_module``, initialised from ``torch.manual_seed(seed)`` (after the states are built)."""
    import torch

    from srlfd.transfer._tracker_impl import TrackerModule

    torch.manual_seed(seed)
    return TrackerModule(
        states_module,
        s_dim,
        lr=budget.lr,
        hidden=hidden,
        lr_schedule=budget.lr_schedule,
        standardize=budget.standardize,
    )


def build_tracker(
    encoder: str,
    seed: int,
    budget: TrackerBudget,
    state_dim: int = 4,
    hidden: int = 32,
    registry: str | None = None,
) -> tuple[Any, dict[str, Any] | None]:
    """``(TrackerModule, encoder card or None)`` exactly as :func:`train_tracker` starts it (same seeding), with its
    standardisation fitted when the budget asks for it — the start of an ensemble member
    (:class:`srlfd.ensemble.EnsembleTracker`). Not for ``kalman`` (nothing to train)."""
    import lightning as L
    import torch

    from srlfd.datamodules.ballistic import BallisticTrackerDataModule

    if encoder == "kalman":
        raise SrlfdError("the Kalman baseline has no tracker to train; use train_tracker('kalman')")
    check_inputs(seed, budget, state_dim if encoder in ("random", "end-to-end") else 4, hidden)
    L.seed_everything(seed, workers=True, verbose=False)
    states_module, s_dim, card = _build_states(encoder, state_dim, seed, registry)
    module = _tracker_module(states_module, s_dim, seed, budget, hidden)
    if budget.standardize:  # what TrackerModule.on_fit_start does in a lone run
        data = BallisticTrackerDataModule(
            iterations_per_epoch=budget.iterations_per_epoch, seed=seed, train_law=budget.train_law
        )
        module.fit_standardizer(data.standardizer_batch(), torch.Generator().manual_seed(module.val_seed + 1))
    return module, card


def train_tracker(
    encoder: str,
    seed: int = 0,
    budget: TrackerBudget | None = None,
    budget_name: str = "quick",
    state_dim: int = 4,
    kalman_position_var: float = 0.0,
    hidden: int = 32,
    registry: str | None = None,
    out: str | Path = "runs",
    experiment: str = "ballistic",
    name: str | None = None,
    hparams: dict[str, Any] | None = None,
) -> dict[str, Any]:
    """Train (or, for ``kalman``, evaluate) one tracker; returns the summary also written to ``summary.json``.

    Args:
        encoder: registry name or baseline (see module doc).
        seed: seeds Lightning (init, s_0 draws) and the training paths.
        budget: iterations, epochs, patience, lr (default: ``TRACKER_BUDGETS[budget_name]``).
        budget_name: recorded in hparams and the summary.
        state_dim: size of the random / end-to-end phi.
        kalman_position_var: the Kalman filter's initial position variance (m²).
        hidden: psi_new's hidden width (paper: 32; recorded in the hparams when it differs).
        registry: folder to look the encoder up in (default: the search path).
        out: runs folder; the run folder ``out/transfer/experiment/name/seed<N>`` is replaced if it exists.
        experiment: experiment folder name (the sweeps of ``srlfd reproduce ballistic`` use their own).
        name: method folder name (default from :func:`method_spec`).
        hparams: extra hyperparameters to log (K, state dim… of the pretrained encoder).
    """
    import shutil

    import lightning as L

    from srlfd.runs import make_logger, run_dir

    budget = budget or resolve_budget(budget_name)
    needs_state_dim = encoder in ("random", "end-to-end")
    check_inputs(seed, budget, state_dim if needs_state_dim else 4, hidden, kalman_position_var)
    t0 = time.perf_counter()
    L.seed_everything(seed, workers=True, verbose=False)
    if encoder == "kalman":
        states_module, s_dim, card = None, 4, None
    else:
        states_module, s_dim, card = _build_states(encoder, state_dim, seed, registry)
    method, spec_dim, spec_k = (name, None, None) if name else method_spec(encoder, state_dim, card)
    path = run_dir(out, "transfer", experiment, method, spec_dim, spec_k, seed)
    if path.exists():
        shutil.rmtree(path)  # a re-run replaces its own folder, so the events hold one run only
    params = tracker_params(encoder, budget_name, budget, s_dim, hidden, kalman_position_var, hparams)
    logger = make_logger(out, "transfer", experiment, method, spec_dim, spec_k, seed, params)
    if encoder == "kalman":
        history = [_kalman_error(kalman_position_var)]
        logger.log_metrics({"val/tracking_error": history[0]}, step=0)
        epochs = 0
    else:
        from srlfd.datamodules.ballistic import BallisticTrackerDataModule

        assert states_module is not None
        module = _tracker_module(states_module, s_dim, seed, budget, hidden)
        data = BallisticTrackerDataModule(
            iterations_per_epoch=budget.iterations_per_epoch, seed=seed, train_law=budget.train_law
        )
        trainer = L.Trainer(
            max_epochs=budget.max_epochs,
            accelerator="cpu",
            devices=1,
            logger=logger,
            callbacks=[
                L.pytorch.callbacks.EarlyStopping("val/tracking_error", patience=budget.patience, mode="min")
            ],
            enable_checkpointing=False,
            enable_progress_bar=False,
            enable_model_summary=False,
            num_sanity_val_steps=0,
            log_every_n_steps=min(50, budget.iterations_per_epoch),
            deterministic=True,
        )
        trainer.fit(module, datamodule=data)
        history = list(module.val_history)
        epochs = trainer.current_epoch
    duration = time.perf_counter() - t0
    logger.finalize("success")
    return write_summary(path, seed, params, history, epochs, duration, card)


def tracker_params(
    encoder: str,
    budget_name: str,
    budget: TrackerBudget,
    s_dim: int,
    hidden: int = 32,
    kalman_position_var: float = 0.0,
    hparams: dict[str, Any] | None = None,
) -> dict[str, Any]:
    """The hyperparameters a tracker run logs and writes in its summary."""
    params: dict[str, Any] = {
        "encoder": encoder,
        "budget": budget_name,
        "tracker_state_dim": s_dim,
        **asdict(budget),
        **(hparams or {}),
    }
    if encoder == "kalman":
        params["kalman_position_var"] = kalman_position_var
    elif hidden != 32:
        params["tracker_hidden"] = hidden
    return params


def write_summary(
    path: Path,
    seed: int,
    params: dict[str, Any],
    history: list[float],
    epochs: int,
    duration: float,
    card: dict[str, Any] | None,
) -> dict[str, Any]:
    """Write a tracker run's ``summary.json`` into its run folder ``path`` and return it (also what an ensemble
    member writes, :mod:`srlfd.reproduce.ballistic`). The reported error is the mean of the last
    :data:`LAST_EPOCHS` values of ``history`` (``val/tracking_error`` per epoch, m²)."""
    value = sum(history[-LAST_EPOCHS:]) / len(history[-LAST_EPOCHS:])
    finite = [h for h in history if math.isfinite(h)]
    summary = {
        "method": path.parent.name,
        "seed": seed,
        **params,
        "tracking_error": _finite_or_none(value),
        "tracking_error_best": min(finite) if finite else None,
        "val_history": [_finite_or_none(h) for h in history],
        "diverged": not math.isfinite(value),
        "epochs": epochs,
        "duration_s": duration,
        "run_dir": str(path),
        "metric": f"mean of val/tracking_error over the last {LAST_EPOCHS} epochs, m² (null: diverged)",
        "encoder_card": {k: card.get(k) for k in ENCODER_CARD_KEYS if k in card} if card else None,
    }
    path.mkdir(parents=True, exist_ok=True)
    (path / "summary.json").write_text(json.dumps(summary, indent=2, allow_nan=False) + "\n")
    return summary


def _kalman_error(position_var: float) -> float:
    """Tracking error of the Kalman filter on the tracker validation paths (computed in float64)."""
    import torch

    from srlfd.datamodules.ballistic import tracker_validation_set
    from srlfd.envs.ballistic import kalman_predictions, tracking_error

    if position_var < 0:
        raise SrlfdError(f"--kalman-position-var must be non-negative, got {position_var}")
    val = tracker_validation_set(dtype=torch.float64)
    pred = kalman_predictions(val["obs"], val["dt"], position_var=position_var)
    return float(tracking_error(pred, val["obs"][:, 2:]))
