"""Lightning callbacks: export the trained encoder to the registry at the end of ``fit``."""

from __future__ import annotations

import shlex
import sys
import time
from pathlib import Path
from typing import Any

import lightning as L
import torch

from srlfd.errors import SrlfdError

__all__ = ["ExportEncoder", "QualityCurve", "export_checkpoint", "load_checkpoint_module"]


class ExportEncoder(L.Callback):
    """At the end of ``fit``, export the best checkpoint's encoder to the registry, with its card.

    Args:
        name: registry name; default: the module's ``export_name()`` (``<method>-<experiment>-s<S>[-k<K>]``).
        registry: target folder (default: first of ``$SRLFD_REGISTRY``, else ``./checkpoints``).
        overwrite: replace an entry of the same name.
        budget: the budget name recorded on the card (``quick``, ``paper``, …).

    The best checkpoint is the one the trainer's ``ModelCheckpoint`` selected; without one the final weights are
    exported. Validation metrics on the card are re-measured on the exported weights. Only rank 0 writes.
    """

    def __init__(
        self, name: str | None = None, registry: str | None = None, overwrite: bool = False, budget: str | None = None
    ) -> None:
        self.name = name
        self.registry = registry
        self.overwrite = overwrite
        self.budget = budget
        self.config_yaml: str | None = None  # set by the CLI: the exact config that produced the run
        self.exported_path: Path | None = None
        self._t0: float | None = None

    def on_fit_start(self, trainer: L.Trainer, pl_module: L.LightningModule) -> None:
        self._t0 = time.perf_counter()

    def on_fit_end(self, trainer: L.Trainer, pl_module: L.LightningModule) -> None:
        if not trainer.is_global_zero:
            return
        ckpt_cb = trainer.checkpoint_callback
        best = getattr(ckpt_cb, "best_model_path", "") if ckpt_cb is not None else ""
        if best:
            ckpt = torch.load(best, map_location=pl_module.device, weights_only=True)
            pl_module.load_state_dict(ckpt["state_dict"])
        extra: dict[str, Any] = {"checkpoint": best or None, "epochs": trainer.current_epoch,
                                 "global_step": trainer.global_step, "precision": str(trainer.precision),
                                 "fit_wall_s": round(time.perf_counter() - self._t0, 1) if self._t0 else None}
        dm = getattr(trainer, "datamodule", None)
        metrics: dict[str, float] = {}
        if dm is not None and hasattr(dm, "val_dataloader"):
            metrics = pl_module.evaluate(dm.val_dataloader())  # type: ignore[operator]
        self.exported_path = export_module(
            pl_module, name=self.name, registry=self.registry, overwrite=self.overwrite, metrics=metrics,
            budget=self.budget, config=self.config_yaml, extra=extra,
        )
        print(f"exported encoder to {self.exported_path}")


def export_module(
    pl_module: Any,
    name: str | None = None,
    registry: str | None = None,
    overwrite: bool = False,
    metrics: dict[str, float] | None = None,
    budget: str | None = None,
    config: str | None = None,
    extra: dict[str, Any] | None = None,
) -> Path:
    """Save ``pl_module.encoder()`` with the method's card fields, quality metrics and provenance."""
    from srlfd.registry import save_encoder

    fields = pl_module.card_fields()
    fields["metrics"] = dict(metrics or {})
    fields["quality"] = pl_module.quality_metrics()
    fields["budget"] = budget
    fields["command"] = shlex.join(["srlfd", *sys.argv[1:]])
    fields["config"] = config
    fields.update(extra or {})
    return save_encoder(pl_module.encoder(), name or pl_module.export_name(), fields, registry=registry,
                        overwrite=overwrite)


def load_checkpoint_module(path: str | Path, trust_class_path: bool = False) -> Any:
    """Rebuild a method from a Lightning checkpoint written by ``srlfd fit``, without unpickling code.

    The checkpoint is read with ``weights_only=True``; the class comes from ``srlfd_class_path`` (allow-listed to
    the ``srlfd`` packages) and is built from the saved hyperparameters.
    """
    from srlfd.registry import _import_class

    path = Path(path)
    if not path.is_file():
        raise SrlfdError(f"checkpoint {path} does not exist")
    try:
        ckpt = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as e:  # torch raises UnpicklingError, RuntimeError, EOFError… depending on the damage
        raise SrlfdError(f"cannot read checkpoint {path} with weights_only=True: {str(e).splitlines()[0]}") from None
    class_path = ckpt.get("srlfd_class_path") if isinstance(ckpt, dict) else None
    if not class_path:
        raise SrlfdError(f"checkpoint {path} was not written by `srlfd fit` (no srlfd_class_path)")
    cls = _import_class(class_path, trust_class_path)
    module = cls(**ckpt.get("hyper_parameters", {}))
    module.load_state_dict(ckpt["state_dict"])
    return module


def export_checkpoint(path: str | Path, name: str | None = None, registry: str | None = None,
                      overwrite: bool = False, trust_class_path: bool = False) -> Path:
    """``srlfd export CKPT``: export the encoder of a Lightning checkpoint to the registry."""
    module = load_checkpoint_module(path, trust_class_path=trust_class_path)
    return export_module(module, name=name, registry=registry, overwrite=overwrite,
                         extra={"checkpoint": str(path)})


class QualityCurve(L.Callback):
    """After every validation epoch, log representation quality (:mod:`srlfd.quality`) and wall time.

    Logs ``quality/{knn_mse, knn_probe_r2, linear_probe_r2}``, ``quality/knn_probe_r2_{target}`` and
    ``time/wall_s`` (seconds since ``fit`` started) at the current step, so validation loss and quality can be
    plotted against wall time. Costs one encoding of ``max_fit + max_eval`` frame pairs per epoch; add it for
    recipe studies: ``srlfd fit --config … --trainer.callbacks+=srlfd.callbacks.QualityCurve``.

    Args:
        max_fit: training samples the read-outs are fitted on.
        max_eval: validation samples they are scored on.
    """

    def __init__(self, max_fit: int = 5_000, max_eval: int = 3_000) -> None:
        self.max_fit = max_fit
        self.max_eval = max_eval
        self._t0 = time.perf_counter()

    def on_fit_start(self, trainer: L.Trainer, pl_module: L.LightningModule) -> None:
        self._t0 = time.perf_counter()

    def on_validation_epoch_end(self, trainer: L.Trainer, pl_module: L.LightningModule) -> None:
        from srlfd.quality import quality_from_module

        if trainer.sanity_checking or not trainer.is_global_zero:
            return
        q = quality_from_module(pl_module, max_fit=self.max_fit, max_eval=self.max_eval)
        if not q:
            return
        metrics = {f"quality/{k}": float(q[k]) for k in ("knn_mse", "knn_probe_r2", "linear_probe_r2")}
        metrics.update({f"quality/knn_probe_r2_{t}": float(v) for t, v in q["knn_probe_r2_per_target"].items()})
        metrics["time/wall_s"] = time.perf_counter() - self._t0
        for logger in trainer.loggers:
            logger.log_metrics(metrics, step=trainer.global_step)
