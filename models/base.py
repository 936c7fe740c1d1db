"""The base LightningModule every representation method builds on.

A method is one file in ``models/``: a subclass under :func:`srlfd.models.registry.register_method` (which
declares its name, experiments, data, training, monitor and paper label) that implements three things:

* ``__init__(experiment, state_dim, ...)`` (calling ``self.save_hyperparameters()``) building its modules;
* ``_shared_step(batch, stage) -> dict[str, Tensor]`` returning named scalars, ``"loss"`` among them in training;
* ``encoder()`` returning the :mod:`srlfd.nn` encoder to export to the registry.

The base logs every returned scalar as ``{stage}/{name}``, wires Adam (``param_groups()`` lets a method give parts
of the network their own learning rate), and supplies what the export needs: the registry name
(:meth:`~RepresentationModule.export_name`), the card fields and the representation-quality read-outs
(:meth:`~RepresentationModule.quality_metrics`, chosen by the method's registered data), so a method that
overrides none of them still exports a complete card. :meth:`~RepresentationModule.default_init_args` gives the
``model.init_args`` of its generated configs.
"""

from __future__ import annotations

import inspect
from typing import TYPE_CHECKING, Any, ClassVar

import lightning as L
import torch
from torch import Tensor, nn

from srlfd.optim import adam_with_schedule

if TYPE_CHECKING:
    from srlfd.budgets import ReacherPretrain
    from srlfd.models.registry import MethodSpec

__all__ = ["RepresentationModule"]


class RepresentationModule(L.LightningModule):
    """Base of every method in ``srlfd.models``.

    Two sizes keep one meaning across methods, configs, cards and registry names (``…-s<S>[-k<K>]``):

    * ``state_dim`` (S): the size of the state a downstream learner gets from the exported encoder,
      :func:`srlfd.nn.state_dim_of`. For a frame encoder that state is ``[φ(o_{t-1}), φ(o_t)]``, so φ outputs S/2
      per frame and S is even (the Reacher: 16 or 48); for a recurrent encoder it is ``s_t`` itself, S its latent
      size (the ballistic task: S_d = 4).
    * K, the number of demonstrated tasks, one oracle and one imitation head each: ``tasks`` in every method,
      datamodule and card (Reacher and ballistic alike), ``k`` in dataset ids (``reacher-k16``), run folders and
      registry names (``srlfd-ballistic-s4-k6``).

    Attributes:
        method: the method's short name on the card and in registry names (``"srlfd"``, ``"ae"``…); set by
            ``@register_method``.
        monitor: the validation metric that selects the checkpoint to export (``mode="min"``); set by
            ``@register_method``.
        method_spec: the :class:`~srlfd.models.registry.MethodSpec` of the class (``None`` if unregistered).
        experiment: ``"ballistic"``, ``"reacher"`` or ``"reacher-noisy"`` (an ``__init__`` argument).
        prefers_bf16: train under bf16 mixed precision where the hardware supports it (see below; a subclass
            sets it).
    """

    method: ClassVar[str] = "unknown"
    monitor: ClassVar[str] = "val/loss"
    method_spec: ClassVar[MethodSpec | None] = None
    prefers_bf16: bool = False
    """Conv methods set this: ``srlfd fit`` then trains them under bf16 autocast where the CPU (AMX / AVX512-BF16)
    or GPU runs bf16 natively, unless ``--trainer.precision`` is given (the card records the precision used)."""

    def __init__(self, experiment: str = "unknown", lr: float = 1e-4) -> None:
        super().__init__()
        self.experiment = experiment
        self.lr = lr

    # --- what a method implements -------------------------------------------------------------------------
    def _shared_step(self, batch: Any, stage: str) -> dict[str, Tensor]:
        raise NotImplementedError

    def encoder(self) -> nn.Module:
        raise NotImplementedError

    @classmethod
    def default_init_args(
        cls, experiment: str, state_dim: int, schedule: ReacherPretrain | None, tasks: int
    ) -> dict[str, Any]:
        """``model.init_args`` of the method's generated config (:meth:`MethodSpec.config
        <srlfd.models.registry.MethodSpec.config>`).

        Args:
            experiment: the experiment name.
            state_dim: S, the size of the exported state (see the class docstring).
            schedule: the Reacher pretraining schedule of a ``steps`` method (``None`` for the others).
            tasks: K, the number of oracles in the demonstrations.

        Default: ``experiment`` and ``state_dim``, then ``lr`` and ``lr_schedule`` from ``schedule`` where
        ``__init__`` takes them. Override to map the schedule onto other arguments (e.g. per-part rates).
        """
        args: dict[str, Any] = {"experiment": experiment, "state_dim": state_dim}
        params = inspect.signature(cls.__init__).parameters
        if schedule is not None:
            if "lr" in params:
                args["lr"] = schedule.lr
            if "lr_schedule" in params:
                args["lr_schedule"] = schedule.lr_schedule
        return args

    def export_name(self) -> str:
        """Registry name: ``<method>-<experiment>-s<S>``, S the exported state's size (:func:`srlfd.nn.state_dim_of`)."""
        from srlfd.nn import state_dim_of

        return f"{self.method}-{self.experiment}-s{state_dim_of(self.encoder())}"

    def card_fields(self) -> dict[str, Any]:
        """Fields this method contributes to its registry card (extend in subclasses)."""
        dm = getattr(self.trainer, "datamodule", None) if self._trainer is not None else None
        fields = {
            "method": self.method,
            "experiment": self.experiment,
            "dataset_id": getattr(dm, "dataset_id", None),
            "hparams": dict(self.hparams),
        }
        if extra := getattr(dm, "extra_datasets", ()):
            fields["extra_dataset_ids"] = list(extra)
        return fields

    def quality_metrics(self) -> dict[str, Any]:
        """Representation-quality read-outs measured at export, for the card's ``quality``.

        Ballistic methods (registered with ``data="ballistic"``, or a recurrent encoder): linear-probe R² of the
        state to position and displacement (:func:`srlfd.quality.ballistic_probe_r2`). Reacher methods: probes of
        the ground-truth state on the trainer's demonstrations (:func:`srlfd.quality.quality_from_module`; ``{}``
        without a datamodule, e.g. ``srlfd export``). Extend (``super().quality_metrics()``) to add read-outs.
        """
        spec = type(self).method_spec
        ballistic = (
            spec.data == "ballistic" if spec is not None else getattr(self.encoder(), "recurrent", False)
        )
        if ballistic:
            from srlfd.quality import ballistic_probe_r2

            return dict(ballistic_probe_r2(self.encoder()))
        from srlfd.quality import quality_from_module

        return quality_from_module(self)

    # --- Lightning plumbing ---------------------------------------------------------------------------------
    def training_step(self, batch: Any, batch_idx: int) -> Tensor:
        out = self._shared_step(batch, "train")
        self.log_dict(
            {f"train/{k}": v for k, v in out.items()}, prog_bar=True, batch_size=self._batch_size(batch)
        )
        return out["loss"]

    def validation_step(self, batch: Any, batch_idx: int) -> None:
        out = self._shared_step(batch, "val")
        self.log_dict(
            {f"val/{k}": v for k, v in out.items()},
            prog_bar=True,
            sync_dist=True,
            batch_size=self._batch_size(batch),
        )

    def test_step(self, batch: Any, batch_idx: int) -> None:
        out = self._shared_step(batch, "test")
        self.log_dict(
            {f"test/{k}": v for k, v in out.items()}, sync_dist=True, batch_size=self._batch_size(batch)
        )

    @torch.no_grad()
    def predict_step(self, batch: Any, batch_idx: int) -> dict[str, Tensor]:
        """Encoder outputs of a batch (``srlfd predict``).

        A pairs batch (``prev``, ``obs``: ``(..., H, W, 3)`` uint8) gives ``{"state": (N, S)}``, the paper's state
        ``[φ(o_{t-1}), φ(o_t)]``; a frames batch (``obs`` alone) gives ``{"latent": (N, S/2)}`` = ``φ(o_t)``. ``N``
        is the product of the leading axes.
        """
        obs = batch["obs"] if isinstance(batch, dict) else batch[0]
        phi = self.encoder()
        frames = obs.flatten(0, -4) if obs.dim() > 4 else obs
        encode_pair = getattr(phi, "encode_pair", None)
        if isinstance(batch, dict) and "prev" in batch and callable(encode_pair):
            prev = batch["prev"]
            return {"state": encode_pair(prev.flatten(0, -4) if prev.dim() > 4 else prev, frames)}
        return {"latent": phi(frames)}

    @staticmethod
    def _batch_size(batch: Any) -> int | None:
        first = batch[0] if isinstance(batch, (list, tuple)) else batch
        if isinstance(first, dict):
            first = next(iter(first.values()))
        return int(first.shape[0]) if isinstance(first, Tensor) else None

    def param_groups(self) -> list[dict[str, Any]]:
        """Optimiser parameter groups; default: every parameter at ``self.lr``."""
        return [{"params": [p for p in self.parameters() if p.requires_grad], "lr": self.lr}]

    def configure_optimizers(self) -> Any:
        # A method with an ``lr_schedule`` hyperparameter gets it; every other method trains at constant rates.
        return adam_with_schedule(
            self, self.param_groups(), self.lr, str(self.hparams.get("lr_schedule", "constant"))
        )

    def on_save_checkpoint(self, checkpoint: dict[str, Any]) -> None:
        # `srlfd export CKPT` rebuilds the module from this, without unpickling any class.
        cls = type(self)
        checkpoint["srlfd_class_path"] = f"{cls.__module__}.{cls.__qualname__}"

    @torch.no_grad()
    def evaluate(self, dataloader: Any) -> dict[str, float]:
        """Mean of ``_shared_step(batch, "val")`` over ``dataloader`` (weighted by batch size), for the card."""
        was_training = self.training
        self.eval()
        sums: dict[str, float] = {}
        n_total = 0
        for batch in dataloader:
            batch = self.transfer_batch_to_device(batch, self.device, 0)
            n = self._batch_size(batch) or 1
            for k, v in self._shared_step(batch, "val").items():
                sums[k] = sums.get(k, 0.0) + float(v) * n
            n_total += n
        self.train(was_training)
        return {f"val/{k}": v / max(n_total, 1) for k, v in sums.items()}
