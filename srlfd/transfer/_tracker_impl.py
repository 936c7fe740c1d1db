"""The tracker's torch / Lightning parts, kept out of :mod:`srlfd.transfer.tracker` so ``srlfd --help`` stays light.

State builders map a tracker batch (``obs (N, T, 2)`` m, ``vel (N, T, 2)`` m/s) to states ``(N, T, S)``;
:class:`TrackerModule` trains psi_new on ``s_1 .. s_{T-2}`` to predict ``o_2 .. o_{T-1}``.
"""

from __future__ import annotations

from typing import Any

import lightning as L
import torch
from torch import Tensor, nn

from srlfd.envs.ballistic import tracking_error
from srlfd.errors import ConfigError
from srlfd.models.recurrent import log_this_step, s0_generator, supervised_states, supervised_targets
from srlfd.nn import mlp
from srlfd.optim import LR_SCHEDULES, adam_with_schedule

__all__ = ["EncoderStates", "GroundTruthStates", "PositionStates", "TrackerModule"]


class GroundTruthStates(nn.Module):
    """s_t = (x_t, y_t, vx_t, vy_t)."""

    def forward(self, batch: dict[str, Tensor], generator: torch.Generator | None = None) -> Tensor:
        return torch.cat([batch["obs"], batch["vel"]], dim=-1)


class PositionStates(nn.Module):
    """s_t = (x_t, y_t)."""

    def forward(self, batch: dict[str, Tensor], generator: torch.Generator | None = None) -> Tensor:
        return batch["obs"]


class EncoderStates(nn.Module):
    """States from an :mod:`srlfd.nn` encoder taking (x, y): ``s_t`` for recurrent encoders, else
    ``[phi(o_{t-1}), phi(o_t)]`` (with o_{-1} = o_0).

    Args:
        encoder: the encoder; frozen (``requires_grad_(False)``) unless ``trainable``.
        trainable: train it jointly with the tracker (the end-to-end baseline).
    """

    def __init__(self, encoder: nn.Module, trainable: bool) -> None:
        super().__init__()
        self.encoder = encoder
        self.trainable = trainable
        if not trainable:
            self.encoder.requires_grad_(False)

    def forward(self, batch: dict[str, Tensor], generator: torch.Generator | None = None) -> Tensor:
        obs = batch["obs"]
        if getattr(self.encoder, "recurrent", False):
            return self.encoder.unroll(obs, generator=generator)  # type: ignore[operator]
        n, n_t, d = obs.shape
        prev = torch.cat([obs[:, :1], obs[:, :-1]], dim=1)
        pair = self.encoder.encode_pair(prev.reshape(n * n_t, d), obs.reshape(n * n_t, d))  # type: ignore[operator]
        return pair.reshape(n, n_t, -1)


class TrackerModule(L.LightningModule):
    """psi_new on states from ``states``; logs ``train/loss`` and ``val/tracking_error`` (m²).

    Args:
        states: a state builder (above).
        state_dim: S, the size of its states.
        lr: Adam learning rate (paper: 1e-4).
        hidden: psi_new's hidden width (paper: 32).
        val_seed: seed of the s_0 drawn at validation, so the metric is deterministic.
        lr_schedule: ``constant`` (paper) or ``cosine`` (anneal ``lr`` to 0 over the run; the quick budget).
        standardize: feed psi_new ``(s - mean) / std``, per state dimension, with the mean and std measured once
            at the start of training on the datamodule's ``standardizer_batch()`` (4 096 training paths; see
            :meth:`fit_standardizer`). The states
            of different methods differ in scale by orders of magnitude (metres and m/s for ground truth, ~1e-2
            for the random network); one fixed affine map per run puts every method on the same footing for the
            same optimiser budget. ``False`` is the paper's setting.
    """

    def __init__(
        self,
        states: nn.Module,
        state_dim: int,
        lr: float = 1e-4,
        hidden: int = 32,
        val_seed: int = 0,
        lr_schedule: str = "constant",
        standardize: bool = False,
    ) -> None:
        super().__init__()
        if lr_schedule not in LR_SCHEDULES:
            raise ValueError(f"lr_schedule must be one of {LR_SCHEDULES}, got {lr_schedule!r}")
        self.lr_schedule = lr_schedule
        self.save_hyperparameters(ignore=["states"])
        self.states = states
        self.psi = mlp(state_dim, (hidden,), 2, nn.LeakyReLU)
        self.lr = lr
        self.val_seed = val_seed
        self.val_history: list[float] = []
        self.standardize = standardize
        # Buffers, so a saved tracker carries its standardisation; identity until fit_standardizer runs.
        self.register_buffer("state_mean", torch.zeros(state_dim))
        self.register_buffer("state_std", torch.ones(state_dim))

    @torch.no_grad()
    def fit_standardizer(self, batch: dict[str, Tensor], generator: torch.Generator | None = None) -> None:
        """Set ``state_mean`` / ``state_std`` from the states of ``batch`` at the supervised steps (s_1 .. s_{T-2}).

        A dimension that is constant on the batch keeps std 1 (it carries nothing to rescale).
        """
        mean, std_buf = self.state_mean, self.state_std
        assert isinstance(mean, Tensor) and isinstance(std_buf, Tensor)
        s = self.states(batch, generator=generator)[:, 1:-1].reshape(-1, mean.shape[0])
        std = s.std(dim=0)
        mean.copy_(s.mean(dim=0))
        std_buf.copy_(torch.where(std > 1e-12, std, torch.ones_like(std)))

    def on_fit_start(self) -> None:
        if self.standardize:
            make = getattr(getattr(self.trainer, "datamodule", None), "standardizer_batch", None)
            if make is None:
                raise ConfigError(
                    "standardize=True needs a datamodule with standardizer_batch() "
                    "(srlfd.datamodules.ballistic.BallisticTrackerDataModule), or standardize=False"
                )
            self.fit_standardizer(make(), torch.Generator().manual_seed(self.val_seed + 1))

    def _error(self, batch: dict[str, Tensor], generator: torch.Generator | None) -> Tensor:
        s = supervised_states(self.states(batch, generator=generator))  # s_1 .. s_{T-2}
        s = (s - self.state_mean) / self.state_std
        return tracking_error(self.psi(s), supervised_targets(batch["obs"]))

    def training_step(self, batch: dict[str, Tensor], batch_idx: int) -> Tensor:
        loss = self._error(batch, s0_generator(batch))
        if log_this_step(
            self
        ):  # self.log costs about as much as this whole step: only when the logger writes
            self.log(
                "train/loss", loss.detach(), on_step=True, on_epoch=False, batch_size=batch["obs"].shape[0]
            )
        return loss

    def validation_step(self, batch: dict[str, Tensor], batch_idx: int) -> None:
        err = self._error(batch, torch.Generator().manual_seed(self.val_seed))
        self.log("val/tracking_error", err, batch_size=batch["obs"].shape[0])

    def on_validation_epoch_end(self) -> None:
        if not self.trainer.sanity_checking:
            self.val_history.append(float(self.trainer.callback_metrics["val/tracking_error"]))

    def configure_optimizers(self) -> Any:
        return adam_with_schedule(
            self, [p for p in self.parameters() if p.requires_grad], self.lr, self.lr_schedule
        )
