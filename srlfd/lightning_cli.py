"""``srlfd fit | validate | test | predict``: LightningCLI in subclass mode, TensorBoard under ``runs/``."""

from __future__ import annotations

import importlib

from lightning.pytorch.cli import LightningCLI

from srlfd.callbacks import ExportEncoder
from srlfd.models.base import RepresentationModule
from srlfd.optim import auto_precision

TRAINER_DEFAULTS = {
    "logger": {
        "class_path": "lightning.pytorch.loggers.TensorBoardLogger",
        "init_args": {"save_dir": "runs", "name": "fit", "default_hp_metric": False},
    },
}


class SrlfdCLI(LightningCLI):
    """Any ``model.class_path`` deriving from :class:`RepresentationModule` and any ``LightningDataModule``."""

    def __init__(self, args: list[str] | None = None, run: bool = True) -> None:
        super().__init__(
            model_class=RepresentationModule,
            subclass_mode_model=True,
            subclass_mode_data=True,
            trainer_defaults=TRAINER_DEFAULTS,
            save_config_kwargs={"overwrite": True},
            args=args,
            run=run,
        )

    def before_instantiate_classes(self) -> None:
        # Conv methods train in bf16 where the hardware runs it natively, unless the user chose a precision.
        cfg = self.config.get(self.subcommand, self.config) if self.subcommand else self.config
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

    def before_fit(self) -> None:
        # Put the exact resolved config on the card of whatever this run exports.
        # The subcommand's own parser: the top-level one rejects `trainer.*` keys before the subcommand.
        config = self._parser(self.subcommand).dump(self.config.get(self.subcommand, self.config), skip_none=False)
        for cb in self.trainer.callbacks:  # type: ignore[attr-defined]
            if isinstance(cb, ExportEncoder):
                cb.config_yaml = config

