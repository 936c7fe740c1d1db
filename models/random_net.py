"""Random-network baselines (paper §4 and §5, after Gaier & Ha 2019): φ with frozen weights ~ N(0, 0.02²).

:class:`RandomNetwork` is the SRLfD conv φ (Reacher), :class:`RandomRecurrent` the linear recurrent φ (ballistic).
No training step: the configs run ``srlfd fit`` with ``max_steps: 0``, so the fit loop only sets up, then
:class:`~srlfd.callbacks.ExportEncoder` (``on_fit_end``) exports φ with its quality metrics. The weights are
reproducible from the card: ``ConvEncoder(init_std=0.02, seed=init_seed)``, ``LinearRecurrentEncoder(S,
init_std=0.02, seed=init_seed)``.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

from torch import Tensor, nn

from srlfd.errors import ConfigError
from srlfd.models.base import RepresentationModule
from srlfd.models.registry import REACHER_EXPERIMENTS, register_method
from srlfd.nn import ConvEncoder, LinearRecurrentEncoder

__all__ = ["RandomNetwork", "RandomRecurrent"]


@register_method(
    "random",
    experiments=REACHER_EXPERIMENTS,
    data="images",
    training="none",
    label="random network",
    description="Random network: φ with frozen weights ~ N(0, 0.02); max_steps 0, the export runs at fit end",
)
class RandomNetwork(RepresentationModule):
    """A frozen random :class:`ConvEncoder`.

    Args:
        experiment: ``"reacher"`` or ``"reacher-noisy"``.
        state_dim: S, the size of ``[φ(o_{t-1}), φ(o_t)]`` (:class:`RepresentationModule`); φ outputs S/2 per
            frame.
        init_std: standard deviation of every weight (biases are 0); paper: 0.02.
        init_seed: seed of the weights (stored in the encoder's ``init_args``, so the card rebuilds them exactly).
        obs_shape: ``(H, W, 3)`` of the uint8 frames.
    """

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

    def configure_optimizers(self) -> None:
        return None  # nothing is trained

    def training_step(self, batch: Any, batch_idx: int) -> None:
        return None  # frozen by definition; a config with max_steps > 0 just iterates without changing φ

    def _shared_step(self, batch: dict[str, Tensor], stage: str) -> dict[str, Tensor]:
        return {}  # no objective: the card's quality metrics (the base's) are what describe this encoder


@register_method(
    "random",
    experiments=("ballistic",),
    data="ballistic",
    training="none",
    monitor="val/tracking_error",
    label="random network",
    description="Random network: linear recurrent φ with frozen weights ~ N(0, 0.02); max_steps 0",
)
class RandomRecurrent(RepresentationModule):
    """A frozen random :class:`LinearRecurrentEncoder` (the ballistic random-network baseline).

    ``srlfd reproduce ballistic`` saves the same encoder directly (``export_random_baseline``); this class lets
    ``srlfd fit`` export it with a card like every other method's.

    Args:
        experiment: ``"ballistic"``.
        state_dim: S_d, the size of the recurrent state s_t (:class:`RepresentationModule`).
        init_std: standard deviation of every weight (biases are 0); paper: 0.02.
        init_seed: seed of the weights (stored in the encoder's ``init_args``).
        s0_var: variance of s_0 (paper: 0.02).
    """

    def __init__(
        self,
        experiment: str = "ballistic",
        state_dim: int = 4,
        init_std: float = 0.02,
        init_seed: int = 0,
        s0_var: float = 0.02,
    ) -> None:
        super().__init__(experiment=experiment, lr=0.0)
        if state_dim <= 0:
            raise ConfigError(f"state_dim must be positive, got {state_dim}")
        self.save_hyperparameters()
        self.automatic_optimization = False
        self.phi = LinearRecurrentEncoder(state_dim, s0_var=s0_var, init_std=init_std, seed=init_seed)
        self.phi.requires_grad_(False)

    def encoder(self) -> nn.Module:
        return self.phi

    def configure_optimizers(self) -> None:
        return None  # nothing is trained

    def training_step(self, batch: Any, batch_idx: int) -> None:
        return None

    def _shared_step(self, batch: dict[str, Tensor], stage: str) -> dict[str, Tensor]:
        return {}  # no heads, no objective: the card's quality read-outs describe this encoder
