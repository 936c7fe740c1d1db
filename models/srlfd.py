"""Multi-head SRLfD on images (paper §3–4): one shared φ, K imitation heads trained together.

The state ``s_t = [φ(o_{t-1}), φ(o_t)]`` (size S, so φ outputs S/2 per frame) feeds K heads ψ^k (FC 256-256-2,
ReLU) that regress the action ``a_t`` the k-th oracle executed. Every optimisation step holds a mini-batch for
EVERY head (``ReacherDemoDataModule(mode="pairs")``), the loss is the squared error averaged over heads and samples.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import torch
import torchmetrics
from torch import Tensor, nn

from srlfd.budgets import ReacherPretrain
from srlfd.errors import ConfigError
from srlfd.models.base import RepresentationModule
from srlfd.models.registry import REACHER_EXPERIMENTS, register_method
from srlfd.nn import ConvEncoder, HeadBank

__all__ = ["MultiHeadSRLfD", "PerHeadMSE"]


class PerHeadMSE(torchmetrics.Metric):
    """Mean squared error per head over a whole validation pass (sums and counts, summed across DDP ranks).

    ``update(sq_err: (K', N, A), heads: (K',))``; ``compute() -> (K,)`` (NaN for a head with no sample).
    """

    full_state_update = False
    sums: Tensor
    counts: Tensor

    def __init__(self, tasks: int) -> None:
        super().__init__()
        self.add_state("sums", torch.zeros(tasks, dtype=torch.float64), dist_reduce_fx="sum")
        self.add_state("counts", torch.zeros(tasks, dtype=torch.float64), dist_reduce_fx="sum")

    def update(self, sq_err: Tensor, heads: Tensor) -> None:
        self.sums.index_add_(0, heads, sq_err.double().flatten(1).sum(1))
        self.counts.index_add_(0, heads, torch.full_like(heads, sq_err[0].numel(), dtype=torch.float64))

    def compute(self) -> Tensor:
        return self.sums / self.counts


@register_method(
    "srlfd",
    experiments=REACHER_EXPERIMENTS,
    data="pairs",
    label="SRLfD",
    description="Multi-head SRLfD (paper §4): conv φ, K = 16 heads FC 256-256-2, 64 transitions per head per step; "
    "Adam peak 1e-3 (φ and heads), cosine decay (srlfd.budgets.REACHER_PRETRAIN)",
)
class MultiHeadSRLfD(RepresentationModule):
    """SRLfD pretraining on Reacher demonstrations.

    Args:
        experiment: ``"reacher"`` or ``"reacher-noisy"`` (goes into the export name).
        state_dim: S, size of ``[φ(o_{t-1}), φ(o_t)]`` (16 or 48 in the paper); φ outputs S/2 per frame.
        tasks: K, the number of heads (one per oracle); must match the datamodule.
        head_hidden: hidden sizes of each head (paper: 256, 256).
        action_dim: size of the action (Reacher: 2 torques).
        lr_encoder: Adam learning rate of φ (paper: 1e-4).
        lr_heads: Adam learning rate of the heads (paper: 1e-3).
        lr_schedule: ``constant`` (the paper), ``cosine`` (both rates annealed to 0 over the run, per step) or
            ``warmup-cosine`` (the cosine after a linear warm-up over the first 5 % of the steps).
        weight_decay: decoupled (AdamW) weight decay of φ and the heads, per unit learning rate; 0 (the paper):
            plain Adam.
        obs_shape: ``(H, W, 3)`` of the uint8 observations.
        init_seed: seed of φ's and the heads' initialisation (``None``: the global RNG, i.e. ``seed_everything``).
    """

    prefers_bf16 = True

    def __init__(
        self,
        experiment: str = "reacher",
        state_dim: int = 16,
        tasks: int = 16,
        head_hidden: Sequence[int] = (256, 256),
        action_dim: int = 2,
        lr_encoder: float = 1e-4,
        lr_heads: float = 1e-3,
        lr_schedule: str = "constant",
        weight_decay: float = 0.0,
        obs_shape: Sequence[int] = (64, 64, 3),
        init_seed: int | None = None,
    ) -> None:
        super().__init__(experiment=experiment, lr=lr_encoder)
        if state_dim % 2 != 0 or state_dim <= 0:
            raise ConfigError(
                f"state_dim is the size of [φ(o_t-1), φ(o_t)] and must be even and positive, got {state_dim}"
            )
        if weight_decay < 0:
            raise ConfigError(f"weight_decay must be >= 0 (0: plain Adam), got {weight_decay}")
        self.save_hyperparameters()
        with torch.random.fork_rng(
            enabled=init_seed is not None
        ):  # seed the init without touching the global RNG
            if init_seed is not None:
                torch.manual_seed(init_seed)
            self.phi = ConvEncoder(latent_dim=state_dim // 2, obs_shape=tuple(obs_shape))
            self.heads = HeadBank(tasks, state_dim, tuple(head_hidden), action_dim, "relu")
        self.val_mse = PerHeadMSE(tasks)
        self.tasks = tasks

    def encoder(self) -> nn.Module:
        return self.phi

    @classmethod
    def default_init_args(
        cls, experiment: str, state_dim: int, schedule: ReacherPretrain | None, tasks: int
    ) -> dict[str, Any]:
        """K heads, and the schedule's rates for φ (``lr_encoder``) and the heads (``lr_heads``)."""
        args: dict[str, Any] = {"experiment": experiment, "state_dim": state_dim, "tasks": tasks}
        if schedule is not None:
            args.update(lr_encoder=schedule.lr, lr_heads=schedule.lr_heads, lr_schedule=schedule.lr_schedule)
        return args

    def param_groups(self) -> list[dict[str, Any]]:
        decay = {"weight_decay": self.hparams.weight_decay} if self.hparams.weight_decay > 0 else {}
        return [
            {"params": list(self.phi.parameters()), "lr": self.hparams.lr_encoder, **decay},
            {"params": list(self.heads.parameters()), "lr": self.hparams.lr_heads, **decay},
        ]

    def predict_actions(self, batch: dict[str, Tensor]) -> Tensor:
        """Actions of the heads ``batch["task"]`` for ``prev``, ``obs`` ``(K', B, H, W, 3)`` → ``(K', B, A)``."""
        prev, obs, task = batch["prev"], batch["obs"], batch["task"]
        k, b = obs.shape[:2]
        if int(task.max()) >= self.tasks:
            raise ConfigError(
                f"batch has task id {int(task.max())} but the model has {self.tasks} heads; set "
                "--model.init_args.tasks to the data's tasks"
            )
        state = self.phi.encode_pair(prev.flatten(0, 1), obs.flatten(0, 1))  # (K'·B, S)
        return self.heads(state.view(k, b, -1), task)

    def _shared_step(self, batch: dict[str, Tensor], stage: str) -> dict[str, Tensor]:
        sq_err = (self.predict_actions(batch) - batch["action"]) ** 2
        if stage != "train":
            self.val_mse.update(sq_err.detach(), batch["task"])
        return {"loss": sq_err.mean()}

    # Validation: per-head MSE over the whole pass; val/loss is their mean (each head counts equally).
    def validation_step(self, batch: dict[str, Tensor], batch_idx: int) -> None:
        self._shared_step(batch, "val")

    def on_validation_epoch_end(self) -> None:
        per_head = self.val_mse.compute()
        self.val_mse.reset()
        seen = ~torch.isnan(per_head)
        self.log("val/loss", per_head[seen].mean().float(), prog_bar=True)
        self.log_dict({f"val/loss_head{k}": per_head[k].float() for k in range(self.tasks) if seen[k]})

    @torch.no_grad()
    def evaluate(self, dataloader: Any) -> dict[str, float]:
        was_training = self.training
        self.eval()
        self.val_mse.reset()
        for batch in dataloader:
            self._shared_step(self.transfer_batch_to_device(batch, self.device, 0), "val")
        # Local sums (no DDP sync): the export runs on rank 0 alone, a collective here would hang.
        per_head = self.val_mse.sums / self.val_mse.counts
        self.val_mse.reset()
        self.train(was_training)
        seen = ~torch.isnan(per_head)
        out = {"val/loss": float(per_head[seen].mean())}
        out.update({f"val/loss_head{k}": float(per_head[k]) for k in range(self.tasks) if seen[k]})
        return out
