"""Random-network baseline (paper §4, after Gaier & Ha 2019): the SRLfD φ with frozen weights ~ N(0, 0.02²).

No training step: the configs run ``srlfd fit`` with ``max_steps: 0``, so the fit loop only sets up, then
:class:`~srlfd.callbacks.ExportEncoder` (``on_fit_end``) exports φ with its quality metrics measured on the
demonstrations. The weights are reproducible from the card: ``ConvEncoder(init_std=0.02, seed=init_seed)``.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

from torch import Tensor, nn

from srlfd.errors import ConfigError
from srlfd.models.base import RepresentationModule
from srlfd.nn import ConvEncoder

__all__ = ["RandomNetwork"]


class RandomNetwork(RepresentationModule):
    """A frozen random :class:`ConvEncoder`.

    Args:
        experiment: ``"reacher"`` or ``"reacher-noisy"``.
        state_dim: S; φ outputs S/2 per frame.
        init_std: standard deviation of every weight (biases are 0); paper: 0.02.
        init_seed: seed of the weights (stored in the encoder's ``init_args``, so the card rebuilds them exactly).
        obs_shape: ``(H, W, 3)`` of the uint8 frames.
    """

    method = "random"
    monitor = "val/loss"

    def __init__(
        self,
        experiment: str = "reacher",
        state_dim: int = 16,
        init_std: float = 0.02,
        init_seed: int = 0,
        obs_shape: Sequence[int] = (64, 64, 3),
    ) -> None:
        super().__init__(experiment=experiment, lr=0.0)
        if state_dim % 2 != 0 or state_dim <= 0:
            raise ConfigError(f"state_dim must be even and positive, got {state_dim}")
        self.save_hyperparameters()
        self.automatic_optimization = False
        self.phi = ConvEncoder(
            latent_dim=state_dim // 2, obs_shape=tuple(obs_shape), init_std=init_std, seed=init_seed
        )
        self.phi.requires_grad_(False)

    def encoder(self) -> nn.Module:
        return self.phi

    def export_name(self) -> str:
        return f"random-{self.experiment}-s{self.hparams.state_dim}"

    def configure_optimizers(self) -> None:
        return None  # nothing is trained

    def training_step(self, batch: Any, batch_idx: int) -> None:
        return None  # frozen by definition; a config with max_steps > 0 just iterates without changing φ

    def _shared_step(self, batch: dict[str, Tensor], stage: str) -> dict[str, Tensor]:
        return {}  # no objective: the card's quality metrics are what describe this encoder

    def quality_metrics(self) -> dict[str, Any]:
        from srlfd.quality import quality_from_module

        return quality_from_module(self)
