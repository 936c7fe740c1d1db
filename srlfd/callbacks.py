"""Lightning callbacks: export the trained encoder to the registry at the end of ``fit``; stop a fit whose encoder
has died; log representation quality during a fit."""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

import lightning as L
import torch

from srlfd.errors import RegistryError, SrlfdError
from srlfd.models.base import RepresentationModule
from srlfd.registry import check_name, default_write_path, is_shipped_zoo, shipped_zoo
from srlfd.runs import invocation

__all__ = [
    "DeadEncoderStop",
    "ExportEncoder",
    "QualityCurve",
    "check_resume_matches",
    "export_checkpoint",
    "load_checkpoint_module",
    "load_checkpoint_module_and_step",
]

#: how ``srlfd fit`` users set the export options (``SrlfdCLI`` adds these flags); named in error messages
CLI_FLAGS = {
    "overwrite": "--export.overwrite=true",
    "name": "--export.name=NAME",
    "registry": "--export.registry=FOLDER",
    "fast_dev_run": "--export.fast_dev_run=true",
}


class ExportEncoder(L.Callback):
    """At the end of ``fit``, export the best checkpoint's encoder to the registry, with its card.

    Args:
        name: registry name; default: the module's ``export_name()`` (``<method>-<experiment>-s<S>[-k<K>]``).
        registry: target folder (default: the first ``$SRLFD_REGISTRY`` folder, else the per-user registry
            :func:`srlfd.registry.user_registry`; never ``./checkpoints`` or the shipped zoo unless named here).
        overwrite: replace an entry of the same name in that folder.
        budget: the budget name recorded on the card (``quick``, ``paper``, …).
        fast_dev_run: export also when the trainer runs ``fast_dev_run`` (by default such a smoke run exports
            nothing).
        quality_dataset: measure the card's ``quality`` read-outs on this demonstration training id (and its
            validation split) instead of the fit's own data, so encoders fitted on different demonstrations are
            compared on the same frames; the card's ``quality_dataset`` names it.

    Before the first training step (``on_fit_start``) the name is checked and an existing entry without
    ``overwrite`` is refused, so a collision never costs a training run. The best checkpoint is the one the
    trainer's ``ModelCheckpoint`` selected; without one the final weights are exported. Validation metrics on the
    card are re-measured on the exported weights. Only rank 0 writes.

    A fit resumed from a checkpoint (``--ckpt_path last``) must be the same fit: the checkpoint's model and data
    hyperparameters are compared with the run's (:func:`check_resume_matches`, a one-line error on any
    difference). The card's ``fit_wall_s`` then counts every part of the fit (this callback's state travels in
    the checkpoint) and ``resumed_at_steps`` says where it was resumed.
    """

    def __init__(
        self,
        name: str | None = None,
        registry: str | None = None,
        overwrite: bool = False,
        budget: str | None = None,
        fast_dev_run: bool = False,
        quality_dataset: str | None = None,
    ) -> None:
        self.name = name
        self.quality_dataset = quality_dataset
        self.registry = registry
        self.overwrite = overwrite
        self.budget = budget
        self.fast_dev_run = fast_dev_run
        self.config_yaml: str | None = None  # set by the CLI: the exact config that produced the run
        self.exported_path: Path | None = None
        self._t0: float | None = None
        self._wall_before = 0.0  # seconds of fit before the checkpoint this run resumed from
        self._resumed: list[int] = []  # global steps this fit was resumed at, oldest first

    def target(self, pl_module: Any) -> tuple[str, Path]:
        """``(name, folder)`` this callback exports to."""
        name = self.name or pl_module.export_name()
        return name, Path(self.registry) if self.registry is not None else default_write_path()

    def skips(self, trainer: L.Trainer) -> bool:
        """Whether this run exports nothing: a ``fast_dev_run`` not asked to export."""
        return bool(getattr(trainer, "fast_dev_run", False)) and not self.fast_dev_run

    def check_target(self, pl_module: Any) -> None:
        """Refuse, before any training, a bad name or an existing entry that ``overwrite`` does not allow."""
        name, folder = self.target(pl_module)
        try:
            check_name(name)
        except RegistryError as e:
            raise SrlfdError(f"{e} (set it with {CLI_FLAGS['name']})") from None
        if (folder / f"{name}.json").exists() and not self.overwrite:
            raise SrlfdError(
                f"encoder {name!r} already exists in {folder}; to replace it pass {CLI_FLAGS['overwrite']} "
                f"(ExportEncoder(overwrite=True)), or keep both with {CLI_FLAGS['name']}"
            )

    def fit_wall_s(self) -> float | None:
        """Seconds of fit so far, the parts before a resume included (``None`` before ``fit`` starts)."""
        return None if self._t0 is None else self._wall_before + time.perf_counter() - self._t0

    def state_dict(self) -> dict[str, Any]:
        wall = self.fit_wall_s()
        return {
            "fit_wall_s": wall if wall is not None else self._wall_before,
            "resumed_at_steps": self._resumed,
        }

    def load_state_dict(self, state_dict: dict[str, Any]) -> None:
        self._wall_before = float(state_dict.get("fit_wall_s") or 0.0)
        # on_load_checkpoint (called first) appended this resume's step
        self._resumed = [*state_dict.get("resumed_at_steps", []), *self._resumed]

    def on_load_checkpoint(
        self, trainer: L.Trainer, pl_module: L.LightningModule, checkpoint: dict[str, Any]
    ) -> None:
        if self.skips(trainer):
            return
        check_resume_matches(checkpoint, pl_module, getattr(trainer, "datamodule", None))
        self._resumed.append(int(checkpoint.get("global_step", 0)))

    def on_fit_start(self, trainer: L.Trainer, pl_module: L.LightningModule) -> None:
        self._t0 = time.perf_counter()
        if not self.skips(trainer):
            self.check_target(pl_module)

    def on_fit_end(self, trainer: L.Trainer, pl_module: L.LightningModule) -> None:
        if not trainer.is_global_zero:
            return
        if self.skips(trainer):
            print(f"fast_dev_run: no encoder exported (pass {CLI_FLAGS['fast_dev_run']} to export anyway)")
            return
        ckpt_cb = trainer.checkpoint_callback
        best = getattr(ckpt_cb, "best_model_path", "") if ckpt_cb is not None else ""
        if best:
            ckpt = torch.load(best, map_location=pl_module.device, weights_only=True)
            pl_module.load_state_dict(ckpt["state_dict"])
        extra: dict[str, Any] = {
            "checkpoint": best or None,
            "epochs": trainer.current_epoch,
            "global_step": trainer.global_step,
            "precision": str(trainer.precision),
            "fit_wall_s": None if (wall := self.fit_wall_s()) is None else round(wall, 1),
        }
        if self._resumed:
            extra["resumed_at_steps"] = list(self._resumed)
        dm = getattr(trainer, "datamodule", None)
        metrics: dict[str, float] = {}
        if dm is not None and hasattr(dm, "val_dataloader"):
            metrics = pl_module.evaluate(dm.val_dataloader())  # type: ignore[operator]
        self.exported_path = export_module(
            pl_module,
            name=self.name,
            registry=self.registry,
            overwrite=self.overwrite,
            metrics=metrics,
            budget=self.budget,
            config=self.config_yaml,
            extra=extra,
            quality_dataset=self.quality_dataset,
        )
        print(f"exported encoder to {self.exported_path}")
        note = shadow_note(self.exported_path)
        if note:
            print(note)


#: hyperparameters that say how a fit runs, not what it fits: a resume may change them
RUNTIME_HPARAMS = frozenset({"num_workers", "workers", "val_batch_size"})


def _public(hparams: Any) -> dict[str, Any]:
    """Hyperparameters that define the fit: without the bookkeeping keys LightningCLI adds (``_class_path``,
    ``_instantiator``) and without :data:`RUNTIME_HPARAMS`."""
    return {
        str(k): v
        for k, v in dict(hparams or {}).items()
        if not str(k).startswith("_") and str(k) not in RUNTIME_HPARAMS
    }


def check_resume_matches(checkpoint: dict[str, Any], pl_module: Any, datamodule: Any = None) -> None:
    """Refuse to resume a fit from a ``checkpoint`` written by another configuration.

    ``--ckpt_path last`` picks up whatever ``last.ckpt`` the run folder holds; if it came from a fit with other
    model or data hyperparameters (another learning rate, another dataset), continuing it would export a
    mixture under this run's card. Raises :class:`~srlfd.errors.SrlfdError` naming the first differences.
    """
    pairs = [("model", checkpoint.get("hyper_parameters"), getattr(pl_module, "hparams", None))]
    if datamodule is not None and "datamodule_hyper_parameters" in checkpoint:
        pairs.append(
            ("data", checkpoint["datamodule_hyper_parameters"], getattr(datamodule, "hparams", None))
        )
    diffs: list[str] = []
    for part, saved, now in pairs:
        if saved is None or now is None:
            continue
        old, new = _public(saved), _public(now)
        diffs += [
            f"{part}.{k} {old.get(k, '(unset)')!r} → {new.get(k, '(unset)')!r}"
            for k in sorted(old.keys() | new.keys())
            if old.get(k) != new.get(k)
        ]
    if diffs:
        shown = "; ".join(diffs[:3]) + (f"; and {len(diffs) - 3} more" if len(diffs) > 3 else "")
        raise SrlfdError(
            f"cannot resume: the checkpoint was written by another configuration ({shown}); resume with the "
            "same config, or start a new run (delete its last.ckpt, or log elsewhere with "
            "--trainer.logger.init_args.version=NAME)"
        )


def shadow_note(card_path: Path) -> str | None:
    """A note when an exported entry has the name of a shipped zoo entry (and so hides it on the search path)."""
    if is_shipped_zoo(card_path.parent) or not (shipped_zoo() / card_path.name).is_file():
        return None
    return (
        f"note: {card_path.stem!r} is also the name of a shipped zoo entry; `load_encoder` and `--encoder` "
        f"find the first one on the search path (yours in {card_path.parent} comes before the zoo's)"
    )


def export_module(
    pl_module: Any,
    name: str | None = None,
    registry: str | None = None,
    overwrite: bool = False,
    metrics: dict[str, float] | None = None,
    budget: str | None = None,
    config: str | None = None,
    extra: dict[str, Any] | None = None,
    quality_dataset: str | None = None,
) -> Path:
    """Save ``pl_module.encoder()`` with the method's card fields, quality metrics and provenance; the quality
    read-outs on ``quality_dataset``'s frames when given (:func:`srlfd.quality.quality_on_dataset`), else on the
    fit's own."""
    from srlfd.registry import save_encoder

    fields = pl_module.card_fields()
    fields["metrics"] = dict(metrics or {})
    if quality_dataset is None:
        fields["quality"] = pl_module.quality_metrics()
    else:
        from srlfd.quality import quality_on_dataset

        fields["quality"] = quality_on_dataset(pl_module.encoder(), quality_dataset)
        fields["quality_dataset"] = quality_dataset
    fields["budget"] = budget
    fields["command"] = invocation()
    fields["config"] = config
    fields.update(extra or {})
    return save_encoder(
        pl_module.encoder(), name or pl_module.export_name(), fields, registry=registry, overwrite=overwrite
    )


def load_checkpoint_module(path: str | Path, trust_class_path: bool = False) -> Any:
    """Rebuild a method from a Lightning checkpoint written by ``srlfd fit``, without unpickling code.

    The checkpoint is read with ``weights_only=True``; the class comes from ``srlfd_class_path`` (allow-listed to
    the ``srlfd`` packages, and a :class:`RepresentationModule`) and is built from the saved hyperparameters, less
    the bookkeeping keys LightningCLI adds (``_class_path``, ``_instantiator``: every key starting with ``_``).
    """
    return load_checkpoint_module_and_step(path, trust_class_path)[0]


def load_checkpoint_module_and_step(path: str | Path, trust_class_path: bool = False) -> tuple[Any, int]:
    """:func:`load_checkpoint_module` and the checkpoint's ``global_step`` (optimisation steps done; −1 when the
    checkpoint has none), from one read of the file."""
    ckpt = _read_checkpoint(path)
    return _module_from_checkpoint(Path(path), ckpt, trust_class_path), int(ckpt.get("global_step", -1))


def _read_checkpoint(path: str | Path) -> dict[str, Any]:
    """The checkpoint at ``path``, read with ``weights_only=True``; any damage is one :class:`SrlfdError`."""
    path = Path(path)
    if not path.is_file():
        raise SrlfdError(f"checkpoint {path} does not exist")
    try:
        ckpt = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as e:  # torch raises UnpicklingError, RuntimeError, EOFError… depending on the damage
        lines = str(e).splitlines() or [type(e).__name__]
        raise SrlfdError(f"cannot read checkpoint {path} with weights_only=True: {lines[0]}") from None
    if not isinstance(ckpt, dict):
        raise SrlfdError(f"checkpoint {path} was not written by `srlfd fit` (not a Lightning checkpoint)")
    return ckpt


def _module_from_checkpoint(path: Path, ckpt: dict[str, Any], trust_class_path: bool) -> Any:
    from srlfd.registry import _import_class

    class_path = ckpt.get("srlfd_class_path")
    if not class_path:
        raise SrlfdError(f"checkpoint {path} was not written by `srlfd fit` (no srlfd_class_path)")
    cls = _import_class(class_path, trust_class_path, base=RepresentationModule)
    hparams = ckpt.get("hyper_parameters", {})
    state = ckpt.get("state_dict")
    if not isinstance(hparams, dict) or not isinstance(state, dict):
        raise SrlfdError(
            f"checkpoint {path} lacks a hyper_parameters / state_dict mapping; export another checkpoint"
        )
    init_args = {k: v for k, v in hparams.items() if not str(k).startswith("_")}
    try:
        module = cls(**init_args)
    except (TypeError, ValueError) as e:
        raise SrlfdError(
            f"checkpoint {path}: cannot build {class_path} from its hyperparameters ({e})"
        ) from None
    try:
        module.load_state_dict(state)
    except RuntimeError as e:
        first = str(e).splitlines()[0] if str(e) else type(e).__name__
        raise SrlfdError(
            f"checkpoint {path}: its weights do not fit {class_path} ({first}); "
            "was it written by another version of the method?"
        ) from None
    return module


def export_checkpoint(
    path: str | Path,
    name: str | None = None,
    registry: str | None = None,
    overwrite: bool = False,
    trust_class_path: bool = False,
) -> Path:
    """``srlfd export CKPT``: export the encoder of a Lightning checkpoint to the registry."""
    ckpt = _read_checkpoint(path)
    module = _module_from_checkpoint(Path(path), ckpt, trust_class_path)
    extra: dict[str, Any] = {"checkpoint": str(path)}
    dm_hparams = ckpt.get("datamodule_hyper_parameters") or {}
    if isinstance(dm_hparams, dict) and isinstance(dm_hparams.get("dataset"), str):
        extra["dataset_id"] = dm_hparams["dataset"]  # the card of a fit-time export says the same
        if extras := dm_hparams.get("extra_datasets"):
            extra["extra_dataset_ids"] = list(extras)
    return export_module(module, name=name, registry=registry, overwrite=overwrite, extra=extra)


class QualityCurve(L.Callback):
    """After every validation epoch, log representation quality (:mod:`srlfd.quality`) and wall time.

    Logs ``quality/{knn_mse, knn_probe_r2, linear_probe_r2}``, ``quality/knn_probe_r2_{target}`` and
    ``time/wall_s`` (seconds of fit so far, a resumed fit's earlier parts included) at the current step, so
    validation loss and quality can be plotted against wall time. Costs one encoding of ``max_fit + max_eval`` frame pairs per epoch; add it for
    recipe studies: ``srlfd fit --config … --trainer.callbacks+=srlfd.callbacks.QualityCurve``.

    Args:
        max_fit: training samples the read-outs are fitted on.
        max_eval: validation samples they are scored on.
    """

    def __init__(self, max_fit: int = 5_000, max_eval: int = 3_000) -> None:
        self.max_fit = max_fit
        self.max_eval = max_eval
        self._t0 = time.perf_counter()
        self._wall_before = 0.0  # seconds of fit before the checkpoint a resumed run started from

    def state_dict(self) -> dict[str, Any]:
        return {"wall_s": self._wall_before + time.perf_counter() - self._t0}

    def load_state_dict(self, state_dict: dict[str, Any]) -> None:
        self._wall_before = float(state_dict.get("wall_s") or 0.0)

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
        metrics.update(
            {f"quality/knn_probe_r2_{t}": float(v) for t, v in q["knn_probe_r2_per_target"].items()}
        )
        metrics["time/wall_s"] = self._wall_before + time.perf_counter() - self._t0
        for logger in trainer.loggers:
            logger.log_metrics(metrics, step=trainer.global_step)


class DeadEncoderStop(L.Callback):
    """Stop a fit whose image encoder has died instead of training on (and exporting) a useless φ.

    After every validation epoch (not the sanity check), φ encodes the first ``frames`` frames of the first
    validation batch. If every sample gets the same state, every ReLU of φ is off for every input (a too-large
    early step does this; no gradient reaches φ again, so the fit cannot recover); if a state is not finite, the
    fit diverged. Either way it raises :class:`~srlfd.errors.SrlfdError` with the fix. ``srlfd fit`` adds it to
    every fit; it only looks at batches with uint8 image frames under ``"obs"`` (shape ``(..., H, W, 3)``).

    Args:
        frames: validation frames encoded per check (one forward pass of φ in eval mode).
    """

    def __init__(self, frames: int = 256) -> None:
        self.frames = frames

    def on_validation_batch_end(
        self,
        trainer: L.Trainer,
        pl_module: L.LightningModule,
        outputs: Any,
        batch: Any,
        batch_idx: int,
        dataloader_idx: int = 0,
    ) -> None:
        obs = batch.get("obs") if isinstance(batch, dict) else None
        if trainer.sanity_checking or batch_idx != 0 or not isinstance(obs, torch.Tensor):
            return
        if obs.dtype != torch.uint8 or obs.ndim < 4 or not isinstance(pl_module, RepresentationModule):
            return
        frames = obs.reshape(-1, *obs.shape[-3:])[: self.frames]
        if frames.shape[0] < 2:
            return
        with torch.no_grad():
            state = pl_module.encoder()(frames).float()
        where = f"after {trainer.global_step} steps"
        if not torch.isfinite(state).all():
            raise SrlfdError(
                f"the encoder's states are not finite {where}: the fit diverged; lower the learning rate "
                "(--model.init_args.lr…) or use --trainer.precision=32-true"
            )
        if bool((state == state[0]).all()):
            raise SrlfdError(
                f"the encoder died {where}: it gives {frames.shape[0]} different validation frames the same state "
                "(every ReLU off; it cannot recover). Start again with another --seed_everything, a lower "
                "learning rate or a warm-up (--model.init_args.lr_schedule=warmup-cosine)"
            )
