"""The one run layout every phase writes to, so TensorBoard and ``srlfd compare`` overlay runs directly.

A run lives in ``{root}/{phase}/{experiment}/{method}[-s{S}][-k{K}]/seed{N}/`` (e.g.
``runs/transfer/ballistic/srlfd-s4-k6/seed3/``). ``srlfd compare`` groups runs by that path without the trailing
``seed{N}`` folder, so all seeds of one configuration share a group, and TensorBoard's HParams view shows the
same grouping (the session group name is the group folder).

Three writers, all landing their event files directly in the ``seed{N}`` folder:

- :func:`make_logger` — a Lightning ``TensorBoardLogger`` (``srlfd fit``, the ballistic tracker);
- :func:`summary_writer` — a plain ``torch.utils.tensorboard.SummaryWriter`` for hand-written loops;
- :func:`sb3_logger` — a Stable-Baselines3 ``Logger`` (``model.set_logger(...)``) for the SAC runner.

Each records the run's hyperparameters (method, state_dim, k, seed, plus whatever ``hparams`` adds: budget, lr, …)
as a TensorBoard HParams session; metric columns are discovered by TensorBoard from the scalar tags, so log the
same tags across methods (``val/tracking_error``, ``eval/success_rate``, …).
"""

from __future__ import annotations

import re
import shlex
import sys
import time
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

from srlfd.errors import SrlfdError

if TYPE_CHECKING:  # heavy imports stay out of `srlfd --help`
    from lightning.pytorch.loggers import TensorBoardLogger
    from stable_baselines3.common.logger import Logger
    from torch.utils.tensorboard import SummaryWriter

__all__ = [
    "SEED_DIR",
    "group_name",
    "invocation",
    "record_invocation",
    "make_logger",
    "progress_enabled",
    "quiet_lightning",
    "resume_args",
    "run_dir",
    "run_hparams",
    "sb3_logger",
    "summary_writer",
]

#: the last folder of a run: ``seed{N}``; ``srlfd compare`` strips it to form the group key
SEED_DIR = re.compile(r"^seed(\d+)$")
_NAME = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.+=-]*$")


_INVOKED: list[str] | None = None


def record_invocation(argv: Sequence[str]) -> None:
    """Remember the arguments ``srlfd.cli.main`` was given (after ``srlfd``): what :func:`invocation` reports."""
    global _INVOKED
    _INVOKED = list(argv)


def invocation() -> str:
    """The command line this process runs, for the ``command`` field of cards, datasets and summaries:
    ``srlfd …`` as ``srlfd.cli.main`` received it (also under ``python -m srlfd.cli`` or ``main([...])``), else
    this process's own ``sys.argv`` (a script calling the library)."""
    if _INVOKED is not None:
        return shlex.join(["srlfd", *_INVOKED])
    return shlex.join([Path(sys.argv[0]).name if sys.argv else "python", *sys.argv[1:]])


def _check_name(what: str, value: str) -> str:
    if not isinstance(value, str) or not _NAME.match(value):
        raise SrlfdError(
            f"{what} {value!r} is not a valid run-folder name: use letters, digits and _.+=- only "
            "(no '/', no spaces), e.g. 'transfer', 'ballistic', 'srlfd'"
        )
    return value


def group_name(method: str, state_dim: int | None = None, k: int | None = None) -> str:
    """The configuration folder ``{method}[-s{S}][-k{K}]``, e.g. ``srlfd-s4-k6``, ``kalman``, ``pca-s16``.

    Args:
        method: method name as in the registry (``srlfd``, ``pca``, ``end-to-end``, ``ground-truth``…).
        state_dim: the state size S the policy/tracker sees (the paper's "dim"); ``None`` for state-less baselines.
        k: number of oracle policies K, for methods that have one.
    """
    name = _check_name("method", method)
    if state_dim is not None:
        if int(state_dim) < 1:
            raise SrlfdError(f"state_dim must be a positive integer, got {state_dim!r}")
        name += f"-s{int(state_dim)}"
    if k is not None:
        if int(k) < 1:
            raise SrlfdError(f"k (number of oracles) must be a positive integer, got {k!r}")
        name += f"-k{int(k)}"
    return name


def run_dir(
    root: str | Path,
    phase: str,
    experiment: str,
    method: str,
    state_dim: int | None = None,
    k: int | None = None,
    seed: int = 0,
) -> Path:
    """``{root}/{phase}/{experiment}/{method}[-s{S}][-k{K}]/seed{N}`` (not created).

    Args:
        root: the runs folder, usually ``runs``.
        phase: ``fit`` (representation learning), ``transfer`` (tracker / SAC), ``oracle``, …
        experiment: ``ballistic``, ``reacher``, ``reacher-noisy``.
        method, state_dim, k: see :func:`group_name`.
        seed: the run's seed; seeds of one configuration are siblings.
    """
    if int(seed) < 0:
        raise SrlfdError(f"seed must be a non-negative integer, got {seed!r}")
    return (
        Path(root)
        / _check_name("phase", phase)
        / _check_name("experiment", experiment)
        / group_name(method, state_dim, k)
        / f"seed{int(seed)}"
    )


def run_hparams(
    phase: str,
    experiment: str,
    method: str,
    state_dim: int | None = None,
    k: int | None = None,
    seed: int = 0,
    hparams: Mapping[str, Any] | None = None,
) -> dict[str, Any]:
    """The hyperparameters recorded for a run: the layout fields, then ``hparams`` (which may not contradict them)."""
    fields: dict[str, Any] = {
        "phase": phase,
        "experiment": experiment,
        "method": method,
        "state_dim": state_dim,
        "k": k,
        "seed": int(seed),
    }
    for key, value in (hparams or {}).items():
        if key in fields and fields[key] is not None and value != fields[key]:
            raise SrlfdError(
                f"hparams[{key!r}]={value!r} contradicts the run layout ({key}={fields[key]!r}); "
                "pass it as the layout argument instead"
            )
        fields[key] = value
    return {k_: v for k_, v in fields.items() if v is not None}


def _session_start_summary(params: Mapping[str, Any], group: str) -> Any:
    """A TensorBoard HParams ``SessionStartInfo`` summary, with ``group_name`` set so TensorBoard groups seeds.

    ``torch.utils.tensorboard.summary.hparams`` cannot set the group name and also writes an ``Experiment`` summary
    that would pin the metric columns; without one TensorBoard builds the experiment from all sessions and
    discovers every scalar tag as a metric, which is what we want across methods with different hparams.
    """
    from tensorboard.compat.proto.summary_pb2 import Summary
    from tensorboard.plugins.hparams import metadata, plugin_data_pb2

    info = plugin_data_pb2.SessionStartInfo(group_name=group, start_time_secs=time.time())
    for key, value in params.items():
        if isinstance(value, bool):
            info.hparams[key].bool_value = value
        elif isinstance(value, (int, float)):
            info.hparams[key].number_value = float(value)
        else:  # lists, paths, … are shown as text
            info.hparams[key].string_value = str(value)
    smd = metadata.create_summary_metadata(plugin_data_pb2.HParamsPluginData(session_start_info=info))
    return Summary(value=[Summary.Value(tag=metadata.SESSION_START_INFO_TAG, metadata=smd)])


def _write_hparams(writer: SummaryWriter, params: Mapping[str, Any], group: str) -> None:
    writer._get_file_writer().add_summary(_session_start_summary(params, group))  # as Lightning/SB3 do
    writer.flush()


def make_logger(
    root: str | Path,
    phase: str,
    experiment: str,
    method: str,
    state_dim: int | None = None,
    k: int | None = None,
    seed: int = 0,
    hparams: Mapping[str, Any] | None = None,
) -> TensorBoardLogger:
    """A Lightning ``TensorBoardLogger`` whose ``log_dir`` is exactly :func:`run_dir` (checkpoints go under it).

    ``save_dir={root}/{phase}/{experiment}``, ``name={method}-s{S}[-k{K}]``, ``version=seed{N}``; the hparams
    (layout fields + ``hparams``, e.g. ``{"budget": "quick", "lr": 1e-4}``) are written at once as an HParams
    session and also saved to ``hparams.yaml``. ``default_hp_metric`` is off: no fake ``hp_metric`` scalar.
    """
    from lightning.pytorch.loggers import TensorBoardLogger

    path = run_dir(root, phase, experiment, method, state_dim, k, seed)
    params = run_hparams(phase, experiment, method, state_dim, k, seed, hparams)
    logger = TensorBoardLogger(
        save_dir=str(path.parent.parent), name=path.parent.name, version=path.name, default_hp_metric=False
    )
    if (
        Path(logger.log_dir) != path
    ):  # Lightning changed how it lays out log folders: a bug here, not the user's
        raise RuntimeError(f"TensorBoardLogger log_dir {logger.log_dir} != run layout {path}")
    logger.log_hyperparams(params)  # metrics=None + default_hp_metric=False: only hparams.yaml, no TB summary
    _write_hparams(logger.experiment, params, path.parent.name)
    return logger


def summary_writer(
    root: str | Path,
    phase: str,
    experiment: str,
    method: str,
    state_dim: int | None = None,
    k: int | None = None,
    seed: int = 0,
    hparams: Mapping[str, Any] | None = None,
) -> SummaryWriter:
    """A ``torch.utils.tensorboard.SummaryWriter`` writing in :func:`run_dir`, hparams already recorded.

    Log with ``writer.add_scalar(tag, value, global_step=step)`` and ``close()`` it at the end.
    """
    from torch.utils.tensorboard import SummaryWriter

    path = run_dir(root, phase, experiment, method, state_dim, k, seed)
    writer = SummaryWriter(log_dir=str(path))
    _write_hparams(
        writer, run_hparams(phase, experiment, method, state_dim, k, seed, hparams), path.parent.name
    )
    return writer


def sb3_logger(
    root: str | Path,
    phase: str,
    experiment: str,
    method: str,
    state_dim: int | None = None,
    k: int | None = None,
    seed: int = 0,
    hparams: Mapping[str, Any] | None = None,
    formats: Sequence[str] = ("stdout", "csv", "tensorboard"),
) -> Logger:
    """A Stable-Baselines3 ``Logger`` (``stable_baselines3.common.logger.configure``) writing in :func:`run_dir`.

    Use ``model.set_logger(sb3_logger(...))`` rather than SB3's ``tensorboard_log=`` (which adds ``SAC_1/``
    folders). SB3 dumps at ``step=model.num_timesteps``, so curves are against environment steps.

    Args:
        formats: SB3 output formats; ``tensorboard`` is required (it is what ``srlfd compare`` reads).
    """
    if "tensorboard" not in formats:
        raise SrlfdError(
            f"sb3_logger formats {list(formats)} must include 'tensorboard' (srlfd compare reads it)"
        )
    from stable_baselines3.common.logger import TensorBoardOutputFormat, configure

    path = run_dir(root, phase, experiment, method, state_dim, k, seed)
    logger = configure(str(path), list(formats))
    params = run_hparams(phase, experiment, method, state_dim, k, seed, hparams)
    for fmt in logger.output_formats:
        if isinstance(fmt, TensorBoardOutputFormat):
            _write_hparams(fmt.writer, params, path.parent.name)
    return logger


def resume_args(log_root: Path) -> list[str]:
    """``["--ckpt_path=last"]`` when an ``srlfd fit`` logging below ``log_root`` left a ``last.ckpt`` there (it was
    interrupted), else ``[]``: runners pass it so a rerun continues the fit instead of starting it again.

    Lightning then picks the run's own ``last.ckpt``, and :class:`srlfd.callbacks.ExportEncoder` refuses one
    written by another configuration.
    """
    return ["--ckpt_path=last"] if any(Path(log_root).rglob("checkpoints/last*.ckpt")) else []


PROGRESS_ENV = "SRLFD_PROGRESS"
"""``SRLFD_PROGRESS=1`` forces progress bars on (e.g. into a log file), ``SRLFD_PROGRESS=0`` off."""


def progress_enabled(quiet: bool = False, stream: Any = None) -> bool:
    """Whether to draw a progress bar: never with ``quiet`` (``--quiet`` / ``--no-progress``); else
    ``SRLFD_PROGRESS`` when set (``1``/``0``); else only on a terminal (``stream``, default ``sys.stderr``, is a
    TTY) and not under CI (``CI`` set and not ``0``/``false``), so logs and CI output carry no bar redraws."""
    import os
    import sys

    if quiet:
        return False
    forced = os.environ.get(PROGRESS_ENV, "").strip().lower()
    if forced:
        return forced not in ("0", "false", "no", "off")
    if os.environ.get("CI", "").strip().lower() not in ("", "0", "false", "no"):
        return False
    stream = sys.stderr if stream is None else stream
    try:
        return bool(stream.isatty())
    except (AttributeError, ValueError):  # closed or not a file
        return False


def quiet_lightning() -> None:
    """Drop Lightning's per-Trainer banners and the warnings that do not apply here (32 runs would bury the table)."""
    import logging
    import warnings

    import lightning.pytorch  # noqa: F401  # first: importing it resets its logger to INFO

    logging.getLogger("lightning.pytorch").setLevel(logging.WARNING)
    # Our IterableDataset yields whole batches in the main process: its __len__ is exact.
    warnings.filterwarnings("ignore", message=".*IterableDataset.*__len__.*")
    # The frozen encoder of a tracker is in eval mode on purpose.
    warnings.filterwarnings("ignore", message=".*module\\(s\\) in eval mode.*")
    warnings.filterwarnings("ignore", message=".*LeafSpec.*")
