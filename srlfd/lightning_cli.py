"""``srlfd fit | validate | test | predict``: LightningCLI in subclass mode, TensorBoard under ``runs/``."""

from __future__ import annotations

from lightning.pytorch.cli import LightningCLI

from srlfd.callbacks import ExportEncoder
from srlfd.models.base import RepresentationModule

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

    def before_fit(self) -> None:
        # Put the exact resolved config on the card of whatever this run exports.
        # The subcommand's own parser: the top-level one rejects `trainer.*` keys before the subcommand.
        config = self._parser(self.subcommand).dump(self.config.get(self.subcommand, self.config), skip_none=False)
        for cb in self.trainer.callbacks:  # type: ignore[attr-defined]
            if isinstance(cb, ExportEncoder):
                cb.config_yaml = config

