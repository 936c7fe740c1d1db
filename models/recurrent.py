"""Recurrent SRLfD for the ballistic experiment (paper §5).

phi is linear, ``s_t = phi([o_t, s_{t-1}])`` with ``s_0 ~ N(0, 0.02 I)``; K heads psi^k (hidden 32, LeakyReLU,
output 2) imitate the oracles, whose action is the next position. Over a path of T = 12 positions the first two
initialise the state: o_0 and o_1 are fed, and from s_t the heads predict o_{t+1} for t = 1..10 — the 10
supervised samples per path. The loss is the mean over those samples of the squared L2 error (m²), which on the
validation set is also the reported ``tracking_error``.
"""

from __future__ import annotations

from typing import Any

import torch
from torch import Tensor

from srlfd.envs.ballistic import tracking_error
from srlfd.errors import ConfigError
from srlfd.models.base import RepresentationModule
from srlfd.models.registry import register_method
from srlfd.nn import HeadBank, LinearRecurrentEncoder
from srlfd.optim import LR_SCHEDULES, adam_with_schedule

__all__ = [
    "LR_SCHEDULES",
    "RecurrentSRLfD",
    "adam_with_schedule",
    "log_this_step",
    "s0_generator",
    "supervised_states",
    "supervised_targets",
]


def log_this_step(module: Any) -> bool:
    """Whether the trainer's logger writes train-step metrics at this step (``log_every_n_steps``)."""
    trainer = module._trainer
    if trainer is None or trainer.barebones:  # barebones trainers forbid self.log
        return False
    every = trainer.log_every_n_steps
    return bool(trainer.fast_dev_run) or (every > 0 and (module.global_step + 1) % every == 0)


def s0_generator(batch: dict[str, Tensor]) -> torch.Generator | None:
    """The generator of a training batch's s_0 draws: seeded by its ``s0_seed`` (the ballistic datamodules draw one
    per iteration from the iteration's stream); ``None`` (the global RNG) for a batch without one."""
    seed = batch.get("s0_seed")
    return None if seed is None else torch.Generator().manual_seed(int(seed))


def supervised_states(states: Tensor) -> Tensor:
    """The states that predict: ``s_1 .. s_{T-2}`` of ``states (..., T, S)`` → ``(..., T - 2, S)``."""
    return states[..., 1:-1, :]


def supervised_targets(obs: Tensor) -> Tensor:
    """Their targets ``o_2 .. o_{T-1}`` of ``obs (..., T, 2)`` → ``(..., T - 2, 2)``."""
    return obs[..., 2:, :]


@register_method(
    "srlfd",
    experiments=("ballistic",),
    data="ballistic",
    monitor="val/tracking_error",
    label="SRLfD",
    description="Recurrent SRLfD (paper §5): linear recurrent φ, K heads hidden 32 imitate the oracles",
)
class RecurrentSRLfD(RepresentationModule):
    """Multi-head SRLfD with a linear recurrent phi.

    Args:
        tasks: K, one head per oracle (must match the datamodule's ``tasks``).
        state_dim: S_d, the size of s_t.
        hidden: hidden width of every head (paper: 32).
        lr: Adam learning rate for phi and the heads (paper: 1e-4).
        s0_var: variance of s_0 (paper: 0.02).
        val_seed: seed of the s_0 drawn for validation, so the validation metric is a deterministic function of
            the weights.
        experiment: experiment name on the card.
        lr_schedule: ``constant`` (paper) or ``cosine`` (anneal ``lr`` to 0 over the run; the quick budget).
    """

    def __init__(
        self,
        tasks: int = 6,
        state_dim: int = 4,
        hidden: int = 32,
        lr: float = 1e-4,
        s0_var: float = 0.02,
        val_seed: int = 0,
        experiment: str = "ballistic",
        lr_schedule: str = "constant",
    ) -> None:
        super().__init__(experiment=experiment, lr=lr)
        if lr_schedule not in LR_SCHEDULES:
            raise ConfigError(f"lr_schedule must be one of {LR_SCHEDULES}, got {lr_schedule!r}")
        self.lr_schedule = lr_schedule
        self.save_hyperparameters()
        self.phi = LinearRecurrentEncoder(state_dim=state_dim, obs_dim=2, s0_var=s0_var)
        self.heads = HeadBank(tasks, state_dim, (hidden,), 2, "leaky_relu")
        self.tasks = tasks
        self.val_seed = val_seed

    def configure_optimizers(self) -> Any:
        return adam_with_schedule(self, self.param_groups(), self.lr, self.lr_schedule)

    def encoder(self) -> LinearRecurrentEncoder:
        return self.phi

    def export_name(self) -> str:
        return f"{self.method}-{self.experiment}-s{self.hparams.state_dim}-k{self.tasks}"

    def card_fields(self) -> dict[str, Any]:
        fields = super().card_fields()
        fields["tasks"] = self.tasks
        dm = getattr(self.trainer, "datamodule", None) if self._trainer is not None else None
        if dm is not None and hasattr(dm, "oracle_table"):
            fields["oracles_v0_alpha_deg"] = dm.oracle_table()
        if dm is not None and hasattr(dm, "dataset_description"):
            fields["dataset"] = dm.dataset_description()
        return fields

    def predict_next(self, obs: Tensor, heads: Tensor, generator: torch.Generator | None = None) -> Tensor:
        """Head predictions ``(K', P, T - 2, 2)`` of o_{t+1}, t = 1..T-2, for ``obs (K', P, T, 2)``."""
        k, p, n_t, _ = obs.shape
        if tuple(heads.shape) != (k,):
            raise ConfigError(f"heads must be (K',) = ({k},), got {tuple(heads.shape)}")
        if int(heads.max()) >= self.tasks:
            raise ConfigError(
                f"batch uses head {int(heads.max())} but the model has {self.tasks}; set "
                f"--model.init_args.tasks to the data's tasks"
            )
        states = self.phi.unroll(obs.reshape(k * p, n_t, 2), generator=generator)  # (K'P, T, S)
        x = supervised_states(states).reshape(k, p * (n_t - 2), -1)
        return self.heads(x, heads).reshape(k, p, n_t - 2, 2)

    def training_step(self, batch: dict[str, Tensor], batch_idx: int) -> Tensor:
        loss = self._shared_step(batch, "train")["loss"]
        # Lightning's self.log costs ~1 ms per call on CPU, as much as this whole ~1.4 k-parameter step, so log only
        # on the steps the logger writes (the train-step metrics are flushed when (global_step + 1) is a multiple).
        if log_this_step(self):
            self.log(
                "train/loss",
                loss.detach(),
                on_step=True,
                on_epoch=False,
                prog_bar=True,
                batch_size=batch["obs"].shape[0] * batch["obs"].shape[1],
            )
        return loss

    def _shared_step(self, batch: dict[str, Tensor], stage: str) -> dict[str, Tensor]:
        obs, heads = batch["obs"], batch["heads"]
        # Training draws s_0 from the batch's own stream (``s0_seed``, a function of the data seed and iteration, so
        # an ensemble member draws the same s_0 as the lone run; the global RNG for batches without one);
        # validation from a fixed generator, so the metric is a deterministic function of the weights.
        gen = torch.Generator().manual_seed(self.val_seed) if stage != "train" else s0_generator(batch)
        pred = self.predict_next(obs, heads, generator=gen)
        loss = tracking_error(pred, supervised_targets(obs))
        if stage == "train":
            return {"loss": loss}
        return {"loss": loss, "tracking_error": loss}

    @torch.no_grad()
    def predict_step(self, batch: dict[str, Tensor], batch_idx: int) -> dict[str, Tensor]:
        """States of every path of a batch (``srlfd predict``): ``obs (K', P, T, 2)`` m → ``{"states": (K'·P, T,
        S), "obs": (K'·P, T, 2), "heads": (K'·P,)}``, with s_0 drawn from the fixed validation generator."""
        obs, heads = batch["obs"], batch["heads"]
        k, p, n_t, _ = obs.shape
        flat = obs.reshape(k * p, n_t, 2)
        states = self.phi.unroll(flat, generator=torch.Generator().manual_seed(self.val_seed))
        return {"states": states, "obs": flat, "heads": heads.repeat_interleave(p)}
