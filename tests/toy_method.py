"""A toy representation method, registered from outside the package: what "a new method is one file" means.

It predicts a frame's mean colour from φ(o) (a made-up objective, NOT a method of the paper). Nothing else in the
repository names it: ``tests/test_method_registry.py`` and the parametrised tests of
``tests/test_image_methods.py`` find it through the registry once this module is imported, and get its configs,
its fit and its export (card name, quality read-outs) from the base class and the registry.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import torch
from torch import Tensor, nn

from srlfd.budgets import ReacherPretrain
from srlfd.models.base import RepresentationModule
from srlfd.models.registry import REACHER_EXPERIMENTS, register_method
from srlfd.nn import ConvEncoder

__all__ = ["MeanColour"]


@register_method(
    "toy",
    experiments=REACHER_EXPERIMENTS,
    data="images",
    label="toy",
    description="Toy method (tests only): φ regresses a frame's mean colour",
    pretrain=ReacherPretrain(steps_per_epoch=10, max_epochs=2, lr=1e-3),
)
class MeanColour(RepresentationModule):
    """φ (the SRLfD conv encoder, S/2 outputs) and a linear read-out of the frame's mean RGB in [0, 1].

    Args:
        experiment: ``"reacher"`` or ``"reacher-noisy"``.
        state_dim: S; φ outputs S/2 per frame.
        lr: Adam learning rate.
        lr_schedule: ``constant`` or ``cosine``.
        obs_shape: ``(H, W, 3)`` of the uint8 frames.
    """

    def __init__(
        self,
        experiment: str = "reacher",
        state_dim: int = 16,
        lr: float = 1e-3,
        lr_schedule: str = "constant",
        obs_shape: Sequence[int] = (64, 64, 3),
    ) -> None:
        super().__init__(experiment=experiment, lr=lr)
        self.save_hyperparameters()
        self.phi = ConvEncoder(latent_dim=state_dim // 2, obs_shape=tuple(obs_shape))
        self.readout = nn.Linear(state_dim // 2, 3)

    def encoder(self) -> nn.Module:
        return self.phi

    def _shared_step(self, batch: dict[str, Any], stage: str) -> dict[str, Tensor]:
        obs = batch["obs"]  # (B, H, W, 3) uint8
        target = obs.float().mean(dim=(1, 2)) / 255.0  # (B, 3)
        return {"loss": torch.mean((self.readout(self.phi(obs)) - target) ** 2)}
