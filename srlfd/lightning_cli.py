"""``srlfd fit | validate | test | predict``: LightningCLI in subclass mode, TensorBoard under ``runs/``.

On top of LightningCLI:

* ``--export.overwrite / --export.name / --export.registry / --export.fast_dev_run`` set the options of the
  config's :class:`~srlfd.callbacks.ExportEncoder` without knowing its position in ``trainer.callbacks``;
* before any data is loaded, the model's heads are checked against the datamodule's tasks, and (``fit``) the
  export target against the registry, so a mismatch or a name collision is one line, not a traceback after
  training;
* ``predict`` writes the encoder states it emits to ``<log_dir>/predictions.pt``;
* one run folder per seed (:mod:`srlfd.runs`): a TensorBoard logger without a ``version`` logs to ``seed{N}``
  (N = ``seed_everything``) instead of ``version_0``, and ``validate | test | predict`` log beside the fit's
  seed folders, in ``<name>/<subcommand>/seed{N}``, never inside the fit's own folder (an explicit version
  that is not a seed folder is kept as given);
* a progress bar (Lightning's) unless ``--quiet`` / ``--no-progress``, under CI, or when stderr is not a
  terminal (:func:`srlfd.runs.progress_enabled`; a config's explicit ``trainer.enable_progress_bar`` wins over
  the automatic choice, ``--quiet`` over both);
* a bad key, value or config file is one line, ``srlfd fit: error: …`` with the key and the innermost reason,
  instead of jsonargparse's 40-line usage and nested union report (``JSONARGPARSE_DEBUG=true`` raises the full
  error);
* every ``fit`` records a TensorBoard HParams session (phase, method, experiment, state_dim, k, seed, budget,
  lr, precision) and, at its end, the monitored validation metric's final and best values as scalars
  ``final/<monitor>`` and ``best/<monitor>`` (HParams metric columns).
"""

from __future__ import annotations

import importlib
import os
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any, NoReturn

import lightning.pytorch as L
import torch
from lightning.pytorch.callbacks import Callback
from lightning.pytorch.cli import LightningArgumentParser, LightningCLI

from srlfd.callbacks import DeadEncoderStop, ExportEncoder
from srlfd.errors import ConfigError
from srlfd.models.base import RepresentationModule
from srlfd.optim import auto_precision
from srlfd.runs import SEED_DIR, progress_enabled

TRAINER_DEFAULTS = {
    "logger": {
        "class_path": "lightning.pytorch.loggers.TensorBoardLogger",
        "init_args": {"save_dir": "runs", "name": "fit", "default_hp_metric": False},
    },
    # Without a logger, checkpoints go to <default_root_dir>/checkpoints: keep them out of ./checkpoints (the zoo).
    "default_root_dir": "runs",
}
PREDICTIONS_FILE = "predictions.pt"
"""Where ``srlfd predict`` writes its outputs, under the run's log folder."""


_NOISE = (
    "Does not validate against any of the Union subtypes",
    "Subtypes:",
    "Errors:",
    "Given value type:",
    "Expected a <class 'NoneType'>",
    "Given value: NestedArg(",
)
"""Lines of jsonargparse's nested error reports that say nothing the user can act on: every srlfd key is an
``X | None`` union, so each report lists the union and the ``None`` branch's failure beside the real one."""


def concise_error(message: str) -> str:
    """jsonargparse's (often nested, multi-line) parse error as one line: the key, then the reasons that are not
    union bookkeeping, e.g. ``Parser key "model": Problem with given class_path '…MultiHeadSRLfD': Option 'bogus'
    is not accepted``."""
    lines = [ln.strip().lstrip("-").strip() for ln in message.splitlines()]
    kept = [ln for ln in lines if ln and not ln.startswith(_NOISE)]
    if not kept:
        return message.strip()
    out = kept[0]
    for line in kept[1:]:
        out += (" " if out.endswith(":") else "; ") + line
    return out


class SrlfdArgumentParser(LightningArgumentParser):
    """LightningCLI's parser with one-line errors (:func:`concise_error`), like every other ``srlfd`` command."""

    def error(self, message: str, ex: Exception | None = None) -> NoReturn:
        if not self.exit_on_error or os.environ.get("JSONARGPARSE_DEBUG"):
            super().error(message, ex)
        parser = getattr(ex, "subcommand_parser", None) or self
        prog = parser.prog.replace(" [options]", "")
        sys.stderr.write(f"{prog}: error: {concise_error(message)} (`{prog} --help` lists every key)\n")
        self.exit(2)


@dataclass
class ExportOptions:
    """Command-line overrides of the config's ``srlfd.callbacks.ExportEncoder`` (``None``: keep the config's).

    Args:
        overwrite: replace an existing registry entry of the export's name.
        name: registry name to export under.
        registry: registry folder to export to.
        fast_dev_run: export also under ``--trainer.fast_dev_run`` (a smoke run exports nothing by default).
    """

    overwrite: bool | None = None
    name: str | None = None
    registry: str | None = None
    fast_dev_run: bool | None = None


class SrlfdCLI(LightningCLI):
    """Any ``model.class_path`` deriving from :class:`RepresentationModule` and any ``LightningDataModule``."""

    def __init__(self, args: list[str] | None = None, run: bool = True) -> None:
        super().__init__(
            model_class=RepresentationModule,
            parser_class=SrlfdArgumentParser,
            parser_kwargs={"prog": "srlfd"},  # not sys.argv[0], which is __main__.py under `python -m srlfd`
            subclass_mode_model=True,
            subclass_mode_data=True,
            trainer_defaults=TRAINER_DEFAULTS,
            save_config_kwargs={"overwrite": True},
            args=args,
            run=run,
        )

    def add_arguments_to_parser(self, parser: LightningArgumentParser) -> None:
        parser.add_class_arguments(ExportOptions, "export", instantiate=False)
        parser.add_argument(
            "--quiet",
            "--no-progress",
            action="store_true",
            help="no progress bar (it is also off under CI and when stderr is not a terminal; "
            "SRLFD_PROGRESS=1 forces it on)",
        )

    def _subcommand_config(self) -> Any:
        return self.config.get(self.subcommand, self.config) if self.subcommand else self.config

    def before_instantiate_classes(self) -> None:
        cfg = self._subcommand_config()
        trainer = cfg.get("trainer")
        if trainer is not None:
            if cfg.get("quiet"):
                trainer.enable_progress_bar = False
            elif trainer.get("enable_progress_bar") is None:
                trainer.enable_progress_bar = progress_enabled()
            self._seed_run_folder(cfg, trainer)
        self._choose_precision(cfg)

    def _seed_run_folder(self, cfg: Any, trainer: Any) -> None:
        """A TensorBoard logger without a version logs to ``seed{N}``; other subcommands beside the fit's."""
        logger = trainer.get("logger")
        if not (hasattr(logger, "get") and str(logger.get("class_path", "")).endswith("TensorBoardLogger")):
            return
        init = logger.get("init_args")
        if init is None:
            return
        seed = cfg.get("seed_everything")
        if init.get("version") is None and isinstance(seed, int) and not isinstance(seed, bool):
            init.version = f"seed{seed}"
        # A seed folder is a fit's: the other loops log to <name>/<subcommand>/seed{N}, beside it. An explicit
        # other version (e.g. `predict`) is already a folder of its own.
        if self.subcommand in ("validate", "test", "predict") and SEED_DIR.match(str(init.get("version"))):
            init.name = f"{init.get('name') or 'lightning_logs'}/{self.subcommand}"

    def _choose_precision(self, cfg: Any) -> None:
        # Conv methods train in bf16 where the hardware runs it natively, unless the user chose a precision.
        trainer, model = cfg.get("trainer"), cfg.get("model")
        if trainer is None or model is None or trainer.get("precision") is not None:
            return
        module_name, _, cls_name = str(model.get("class_path", "")).rpartition(".")
        try:
            cls = getattr(importlib.import_module(module_name), cls_name)
        except (ImportError, AttributeError, ValueError):
            return  # jsonargparse reports a bad class_path itself, with a better message
        if getattr(cls, "prefers_bf16", False):
            trainer.precision = auto_precision(str(trainer.get("accelerator") or "auto"))

    def export_callbacks(self) -> list[ExportEncoder]:
        return [cb for cb in self.trainer.callbacks if isinstance(cb, ExportEncoder)]  # type: ignore[attr-defined]

    def apply_export_options(self) -> None:
        """Apply ``--export.*`` to the config's ExportEncoder; refuse them when the config has none."""
        options = self._subcommand_config().get("export")
        given = {
            k: v for k, v in (dict(vars(options)) if options is not None else {}).items() if v is not None
        }
        callbacks = self.export_callbacks()
        if given and not callbacks:
            flags = ", ".join(f"--export.{k}" for k in given)
            raise ConfigError(
                f"{flags} given, but the config has no srlfd.callbacks.ExportEncoder; add one with "
                "--trainer.callbacks+=srlfd.callbacks.ExportEncoder"
            )
        for cb in callbacks:
            for key, value in given.items():
                setattr(cb, key, value)

    def before_fit(self) -> None:
        check_heads_match(self.model, self.datamodule)
        self.apply_export_options()
        # Put the exact resolved config on the card of whatever this run exports.
        # The subcommand's own parser: the top-level one rejects `trainer.*` keys before the subcommand.
        config = self._parser(self.subcommand).dump(self._subcommand_config(), skip_none=False)
        for cb in self.export_callbacks():
            cb.config_yaml = config
            if not cb.skips(self.trainer):
                cb.check_target(self.model)  # before the datamodule loads anything, let alone trains
        self._record_hparams()
        if not any(isinstance(cb, DeadEncoderStop) for cb in self.trainer.callbacks):  # type: ignore[attr-defined]
            self.trainer.callbacks.append(DeadEncoderStop())  # type: ignore[attr-defined]

    def _fit_hparams(self) -> dict[str, Any]:
        """The HParams of this fit: the run layout's fields, the export's budget, the learning rate, precision."""
        model, hp = self.model, dict(getattr(self.model, "hparams", {}))
        state_dim = hp.get("state_dim")
        if state_dim is None:
            from srlfd.nn import state_dim_of

            try:
                state_dim = state_dim_of(model.encoder())
            except Exception:  # noqa: BLE001 - a method without a sized encoder: no state_dim column
                state_dim = None
        tasks = _tasks(model)
        budgets = [cb.budget for cb in self.export_callbacks() if getattr(cb, "budget", None)]
        seed = self._subcommand_config().get("seed_everything")
        params: dict[str, Any] = {
            "phase": "pretrain",
            "experiment": getattr(model, "experiment", None),
            "method": getattr(model, "method", type(model).__name__),
            "state_dim": state_dim,
            "k": tasks,
            "seed": seed if isinstance(seed, int) and not isinstance(seed, bool) else None,
            "budget": budgets[0] if budgets else None,
            "lr": hp.get("lr", getattr(model, "lr", None)),
            "precision": str(self.trainer.precision),
            "max_epochs": self.trainer.max_epochs,
        }
        return {k: v for k, v in params.items() if v is not None}

    def _tensorboard(self) -> Any:
        from lightning.pytorch.loggers import TensorBoardLogger

        logger = self.trainer.logger
        return logger if isinstance(logger, TensorBoardLogger) else None

    def _record_hparams(self) -> None:
        """Add :class:`FitRecord`: the HParams session at fit start, the monitored metric at the end."""
        if self._tensorboard() is not None:
            record = FitRecord(self._fit_hparams(), getattr(self.model, "monitor", None))
            self.trainer.callbacks.append(record)  # type: ignore[attr-defined]

    def before_validate(self) -> None:
        check_heads_match(self.model, self.datamodule)

    def before_test(self) -> None:
        check_heads_match(self.model, self.datamodule)

    def before_predict(self) -> None:
        check_heads_match(self.model, self.datamodule)

    def predict(self, **kwargs: Any) -> None:
        """``trainer.predict``, then the encoder states it returned saved to ``<log_dir>/predictions.pt``."""
        predictions = self.trainer.predict(**kwargs)
        if not predictions:
            return
        folder = Path(self.trainer.log_dir or self.trainer.default_root_dir)
        path = save_predictions(predictions, folder / PREDICTIONS_FILE)
        print(f"wrote predictions to {path}")


class FitRecord(Callback):
    """On global rank 0: the fit's HParams session (``params``, grouped by the run's configuration folder) and
    ``hparams.yaml`` at fit start; at the end of training, ``monitor``'s final value (``final/<monitor>``) and the
    best one a ``ModelCheckpoint`` on it kept (``best/<monitor>``) as scalars, the HParams view's metric columns."""

    def __init__(self, params: dict[str, Any], monitor: str | None) -> None:
        self.params = params
        self.monitor = monitor

    def on_fit_start(self, trainer: L.Trainer, pl_module: L.LightningModule) -> None:
        from lightning.pytorch.loggers import TensorBoardLogger

        from srlfd.runs import _write_hparams

        logger = trainer.logger
        if not isinstance(logger, TensorBoardLogger) or not trainer.is_global_zero:
            return
        logger.log_hyperparams(self.params)  # hparams.yaml (no summary: default_hp_metric is off, no metrics)
        _write_hparams(logger.experiment, self.params, Path(logger.log_dir).parent.name)

    def on_train_end(self, trainer: L.Trainer, pl_module: L.LightningModule) -> None:
        from lightning.pytorch.loggers import TensorBoardLogger

        logger = trainer.logger
        if not isinstance(logger, TensorBoardLogger) or not trainer.is_global_zero or not self.monitor:
            return
        step = trainer.global_step
        final = trainer.callback_metrics.get(self.monitor)
        if final is not None:
            logger.experiment.add_scalar(f"final/{self.monitor}", float(final), global_step=step)
        for cb in trainer.checkpoint_callbacks:
            best = getattr(cb, "best_model_score", None)
            if getattr(cb, "monitor", None) == self.monitor and best is not None:
                logger.experiment.add_scalar(f"best/{self.monitor}", float(best), global_step=step)
                break
        logger.experiment.flush()


def _tasks(obj: Any) -> int | None:
    """K, the number of tasks (oracles) of a model's heads or a datamodule's demonstrations; ``None`` if it has
    none (e.g. an autoencoder)."""
    value = getattr(obj, "tasks", None)
    return value if isinstance(value, int) and not isinstance(value, bool) else None


def check_heads_match(model: Any, datamodule: Any) -> None:
    """Refuse a model whose number of heads differs from the datamodule's number of tasks (oracles)."""
    heads, tasks = _tasks(model), _tasks(datamodule)
    if heads is None or tasks is None or heads == tasks:
        return
    raise ConfigError(
        f"the model has tasks={heads} heads but the data has tasks={tasks} tasks; set both, e.g. "
        f"--model.init_args.tasks={tasks} --data.init_args.tasks={tasks}"
    )


def save_predictions(predictions: list[Any], path: Path) -> Path:
    """Concatenate per-batch prediction dicts (``{key: (B, ...) tensor}``) along the batch axis and save them
    with ``torch.save`` (tensors only: readable with ``weights_only=True``)."""
    if isinstance(predictions[0], list):  # several predict dataloaders: keep the first one's
        predictions = predictions[0]
    if isinstance(predictions[0], dict):
        out: Any = {k: torch.cat([p[k].detach().cpu() for p in predictions]) for k in predictions[0]}
    else:
        out = torch.cat([p.detach().cpu() for p in predictions])
    path.parent.mkdir(parents=True, exist_ok=True)
    torch.save(out, path)
    return path
