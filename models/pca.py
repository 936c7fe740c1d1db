"""PCA as a layer (paper §4: "the 8 or 24 most significant dimensions are kept").

:class:`PCAEncoder` is a frame encoder whose buffers are the mean frame and the first ``latent_dim`` principal
axes: ``φ(o) = (o/255 - mean) @ componentsᵀ``. :class:`PCA` fits it through ``srlfd fit`` with
:class:`StreamingPCA` on the uint8 training frames, one batch at a time (each batch is converted to float on its
own, so memory is bounded by the batch, never the dataset). :class:`StreamingPCA` is scikit-learn's
``IncrementalPCA`` algorithm (Ross et al. 2008) with the SVD of the stacked ``(k + B + 1) × D`` matrix taken
through its ``(k + B + 1)²`` Gram matrix in float64 and torch: on 64×64×3 frames (D = 12 288) that is ~0.4 ms per
frame on one CPU thread against 40–65 ms for ``IncrementalPCA.partial_fit`` at batch 512 (measured; the
test checks both give the same components). After every batch the current estimate is copied into the
encoder's buffers, so validation, checkpoints and the export always see a valid PCA. Use ``max_epochs: 1``: one
pass over the frames (``ReacherDemoDataModule(mode="images")``); a resumed run restarts the fit.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import torch
from torch import Tensor, nn

from srlfd.errors import ConfigError
from srlfd.models.base import RepresentationModule
from srlfd.models.registry import REACHER_EXPERIMENTS, register_method
from srlfd.nn import PCAEncoder  # defined in srlfd.nn (no Lightning needed to load it); re-exported here

__all__ = ["PCAEncoder", "PCA", "StreamingPCA"]


class StreamingPCA:
    """Incremental PCA over batches (same updates as ``sklearn.decomposition.IncrementalPCA.partial_fit``).

    Args:
        n_components: k, axes kept.

    ``partial_fit(x: (B, D) float64 tensor)`` with ``B + n_seen >= k``; after it, ``mean_`` (D,), ``components_``
    (k, D) (unit rows, sign fixed so each row's largest-magnitude entry is positive, as sklearn's ``svd_flip``),
    ``singular_values_`` (k,), ``explained_variance_ratio_`` (k,) and ``n_samples_seen_``.
    """

    def __init__(self, n_components: int) -> None:
        self.n_components = n_components
        self.n_samples_seen_ = 0
        self.mean_: Tensor | None = None
        self.components_: Tensor | None = None
        self.singular_values_: Tensor | None = None
        self._sq_sum: Tensor | None = None  # Σ x² per feature, for the total variance

    def partial_fit(self, x: Tensor) -> StreamingPCA:
        x = x.double()
        n_b, n_old = x.shape[0], self.n_samples_seen_
        n_tot = n_old + n_b
        if n_tot < self.n_components:
            raise ConfigError(
                f"PCA needs at least {self.n_components} frames to fit {self.n_components} "
                f"components, got {n_tot}; use more demonstrations or a smaller state_dim"
            )
        batch_mean = x.mean(0)
        xc = x - batch_mean
        if self.mean_ is None:
            mean, rows = batch_mean, xc
            self._sq_sum = (x * x).sum(0)
        else:
            assert (
                self.components_ is not None
                and self.singular_values_ is not None
                and self._sq_sum is not None
            )
            mean = (n_old * self.mean_ + n_b * batch_mean) / n_tot
            correction = ((n_old / n_tot) * n_b) ** 0.5 * (self.mean_ - batch_mean)
            rows = torch.cat([self.singular_values_[:, None] * self.components_, xc, correction[None]])
            self._sq_sum = self._sq_sum + (x * x).sum(0)
        # SVD through the Gram matrix: rows = U S Vᵀ, rows rowsᵀ = U S² Uᵀ, Vᵀ = Uᵀ rows / S.
        eigval, eigvec = torch.linalg.eigh(rows @ rows.T)
        k = self.n_components
        top = torch.argsort(eigval, descending=True)[:k]
        s = eigval[top].clamp_min(0).sqrt()
        vt = (eigvec[:, top].T @ rows) / s.clamp_min(1e-12)[:, None]
        sign = torch.sign(vt.gather(1, vt.abs().argmax(1, keepdim=True)))
        self.components_ = vt * sign
        self.singular_values_ = s
        self.mean_ = mean
        self.n_samples_seen_ = n_tot
        total_var = float((self._sq_sum / n_tot - mean * mean).sum()) * n_tot
        self.explained_variance_ratio_ = s**2 / max(total_var, 1e-300)
        return self


@register_method(
    "pca",
    experiments=REACHER_EXPERIMENTS,
    data="images",
    training="one-pass",
    label="PCA",
    description="PCA as a layer: IncrementalPCA over one pass of the training frames (bounded memory)",
)
class PCA(RepresentationModule):
    """Fits a :class:`PCAEncoder` with ``IncrementalPCA`` (no gradient steps; ``automatic_optimization=False``).

    Args:
        experiment: ``"reacher"`` or ``"reacher-noisy"``.
        state_dim: S, the size of ``[φ(o_{t-1}), φ(o_t)]`` (:class:`RepresentationModule`); ``S/2`` components
            are kept per frame.
        obs_shape: ``(H, W, 3)`` of the uint8 frames.

    The first training batch must hold at least ``S/2`` frames (a smaller one is skipped). Logged: ``train/explained_variance`` (fraction of the variance the kept components explain, so far)
    and ``val/loss`` = mean squared reconstruction error per pixel value on the validation frames.
    """

    def __init__(
        self, experiment: str = "reacher", state_dim: int = 16, obs_shape: Sequence[int] = (64, 64, 3)
    ) -> None:
        super().__init__(experiment=experiment, lr=0.0)
        if state_dim % 2 != 0 or state_dim <= 0:
            raise ConfigError(f"state_dim must be even and positive, got {state_dim}")
        self.save_hyperparameters()
        self.automatic_optimization = False
        self.phi = PCAEncoder(state_dim // 2, tuple(obs_shape))
        self._ipca: Any = None

    def encoder(self) -> nn.Module:
        return self.phi

    def configure_optimizers(self) -> None:
        return None  # fitted in closed form, batch by batch

    def training_step(self, batch: dict[str, Tensor], batch_idx: int) -> None:
        obs = batch["obs"]
        if obs.shape[0] < self.phi.latent_dim:
            return None  # the first update needs n_samples >= n_components
        if self._ipca is None:
            self._ipca = StreamingPCA(self.phi.latent_dim)
        x = obs.reshape(obs.shape[0], -1).double() / 255.0  # this batch only, on the module's device
        self._ipca.partial_fit(x)
        assert self._ipca.mean_ is not None and self._ipca.components_ is not None
        self.phi.mean.copy_(self._ipca.mean_)
        self.phi.components.copy_(self._ipca.components_)
        self.log(
            "train/explained_variance",
            float(self._ipca.explained_variance_ratio_.sum()),
            prog_bar=True,
            batch_size=obs.shape[0],
        )
        self.log("train/frames", float(self._ipca.n_samples_seen_), batch_size=obs.shape[0])
        return None

    def _shared_step(self, batch: dict[str, Tensor], stage: str) -> dict[str, Tensor]:
        obs = batch["obs"]
        x = obs.reshape(obs.shape[0], -1).float() / 255.0
        recon = self.phi(obs) @ self.phi.components + self.phi.mean
        return {"loss": ((recon - x) ** 2).mean()}

    def quality_metrics(self) -> dict[str, Any]:
        """The base's read-outs and ``explained_variance`` (fraction of the frames' variance kept)."""
        out = super().quality_metrics()
        if self._ipca is not None and out:
            out["explained_variance"] = float(self._ipca.explained_variance_ratio_.sum())
        return out
