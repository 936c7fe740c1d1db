"""PCA as a layer (paper §4: "the 8 or 24 most significant dimensions are kept").

:class:`PCAEncoder` is a frame encoder whose buffers are the mean frame and the first ``latent_dim`` principal
axes: ``φ(o) = (o/255 - mean) @ componentsᵀ``. :class:`PCA` fits it through ``srlfd fit`` with scikit-learn's
``IncrementalPCA`` on the uint8 training frames, one batch at a time (each batch is converted to float on its own,
so memory is bounded by the batch, never the dataset). After every batch the current estimate is copied into the
encoder's buffers, so validation, checkpoints and the export always see a valid PCA. Use ``max_epochs: 1``: one
pass over the frames (``ReacherDemoDataModule(mode="images")``); a resumed run restarts the fit.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
import torch
from torch import Tensor, nn

from srlfd.models.base import RepresentationModule
from srlfd.nn import FrameEncoder

__all__ = ["PCAEncoder", "PCA"]


class PCAEncoder(FrameEncoder):
    """Linear projection of a flattened uint8 frame onto principal axes.

    Args:
        latent_dim: number of components kept per frame (S/2).
        obs_shape: ``(H, W, C)`` of the uint8 frames.

    Buffers: ``mean`` ``(H·W·C,)`` and ``components`` ``(latent_dim, H·W·C)``, in [0, 1] intensity units.
    """

    def __init__(self, latent_dim: int, obs_shape: Sequence[int] = (64, 64, 3)) -> None:
        obs_shape = tuple(int(s) for s in obs_shape)
        assert latent_dim > 0, f"latent_dim must be positive, got {latent_dim}"
        super().__init__(latent_dim=latent_dim, obs_shape=list(obs_shape))
        self.obs_shape = obs_shape
        self.obs_dtype = "uint8"
        self.latent_dim = int(latent_dim)
        d = int(np.prod(obs_shape))
        assert latent_dim <= d, f"latent_dim={latent_dim} exceeds the {d} pixel values of a frame"
        self.register_buffer("mean", torch.zeros(d))
        self.register_buffer("components", torch.zeros(self.latent_dim, d))

    def forward(self, obs: Tensor) -> Tensor:
        assert obs.shape[1:] == self.obs_shape, (
            f"expected observations of shape (B, {', '.join(map(str, self.obs_shape))}), got {tuple(obs.shape)}")
        x = obs.reshape(obs.shape[0], -1).float() / 255.0
        return (x - self.mean) @ self.components.T


class PCA(RepresentationModule):
    """Fits a :class:`PCAEncoder` with ``IncrementalPCA`` (no gradient steps; ``automatic_optimization=False``).

    Args:
        experiment: ``"reacher"`` or ``"reacher-noisy"``.
        state_dim: S; ``S/2`` components are kept per frame.
        obs_shape: ``(H, W, 3)`` of the uint8 frames.

    Training batches must hold at least ``S/2`` frames (an ``IncrementalPCA`` requirement); a smaller last batch is
    skipped. Logged: ``train/explained_variance`` (fraction of the variance the kept components explain, so far)
    and ``val/loss`` = mean squared reconstruction error per pixel value on the validation frames.
    """

    method = "pca"
    monitor = "val/loss"

    def __init__(self, experiment: str = "reacher", state_dim: int = 16, obs_shape: Sequence[int] = (64, 64, 3)
                 ) -> None:
        super().__init__(experiment=experiment, lr=0.0)
        assert state_dim % 2 == 0 and state_dim > 0, f"state_dim must be even and positive, got {state_dim}"
        self.save_hyperparameters()
        self.automatic_optimization = False
        self.phi = PCAEncoder(state_dim // 2, tuple(obs_shape))
        self._ipca: Any = None

    def encoder(self) -> nn.Module:
        return self.phi

    def export_name(self) -> str:
        return f"pca-{self.experiment}-s{self.hparams.state_dim}"

    def configure_optimizers(self) -> None:
        return None  # fitted in closed form, batch by batch

    def training_step(self, batch: dict[str, Tensor], batch_idx: int) -> None:
        from sklearn.decomposition import IncrementalPCA

        obs = batch["obs"]
        if obs.shape[0] < self.phi.latent_dim:
            return None  # IncrementalPCA needs n_samples >= n_components per partial_fit
        if self._ipca is None:
            self._ipca = IncrementalPCA(n_components=self.phi.latent_dim)
        x = obs.reshape(obs.shape[0], -1).cpu().numpy().astype(np.float64) / 255.0  # this batch only
        self._ipca.partial_fit(x)
        self.phi.mean.copy_(torch.from_numpy(self._ipca.mean_).to(self.phi.mean))
        self.phi.components.copy_(torch.from_numpy(self._ipca.components_).to(self.phi.components))
        self.log("train/explained_variance", float(self._ipca.explained_variance_ratio_.sum()), prog_bar=True, batch_size=obs.shape[0])
        self.log("train/frames", float(self._ipca.n_samples_seen_), batch_size=obs.shape[0])
        return None

    def _shared_step(self, batch: dict[str, Tensor], stage: str) -> dict[str, Tensor]:
        obs = batch["obs"]
        x = obs.reshape(obs.shape[0], -1).float() / 255.0
        recon = self.phi(obs) @ self.phi.components + self.phi.mean
        return {"loss": ((recon - x) ** 2).mean()}

    def quality_metrics(self) -> dict[str, Any]:
        from srlfd.quality import quality_from_module

        out = quality_from_module(self)
        if self._ipca is not None and out:
            out["explained_variance"] = float(self._ipca.explained_variance_ratio_.sum())
        return out
