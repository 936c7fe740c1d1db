"""Autoencoder and β-VAE baselines (paper §4 "comparison strategies"): the same φ as SRLfD as the encoder.

Trained on the demonstration frames (``ReacherDemoDataModule(mode="images")``), actions ignored. The encoder is the
paper's :class:`~srlfd.nn.ConvEncoder` with ``latent_dim = S/2`` (a frame's code), so the exported state is
``[φ(o_{t-1}), φ(o_t)]`` of size S like every other method. The decoder mirrors φ with transposed convolutions and
outputs pixel intensities in [0, 1] (sigmoid). Reconstruction loss: squared error summed over the pixels of a frame
(intensities in [0, 1]), averaged over frames; the VAE adds β·KL(q(z|o) ‖ N(0, I)) per frame and exports its mean.
Once per validation epoch a grid of originals (top row) and reconstructions (bottom row) goes to TensorBoard.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import torch
from torch import Tensor, nn

from srlfd.budgets import ReacherPretrain
from srlfd.errors import ConfigError
from srlfd.models.base import RepresentationModule
from srlfd.models.registry import REACHER_EXPERIMENTS, register_method
from srlfd.nn import ConvEncoder, unit_pixels

__all__ = ["ConvDecoder", "AutoEncoder", "VAE"]


class ConvDecoder(nn.Module):
    """Mirror of :class:`ConvEncoder`: FC ``latent_dim`` → 32×h×w, deconv 64@3×3/1 → 32@4×4/2 → C@8×8/4, sigmoid.

    Output ``(B, H, W, C)`` in [0, 1]; ``output_padding`` is chosen so the output has exactly ``obs_shape``.
    """

    def __init__(self, latent_dim: int, obs_shape: Sequence[int] = (64, 64, 3)) -> None:
        super().__init__()
        h, w, c = (int(s) for s in obs_shape)
        # Spatial sizes after each encoder conv (kernel, stride): (8, 4), (4, 2), (3, 1).
        sizes = [(h, w)]
        for k, s in ((8, 4), (4, 2), (3, 1)):
            sizes.append(((sizes[-1][0] - k) // s + 1, (sizes[-1][1] - k) // s + 1))
        self.start = sizes[-1]

        def deconv(
            c_in: int, c_out: int, k: int, s: int, out_hw: tuple[int, int], in_hw: tuple[int, int]
        ) -> nn.ConvTranspose2d:
            pad = (out_hw[0] - ((in_hw[0] - 1) * s + k), out_hw[1] - ((in_hw[1] - 1) * s + k))
            return nn.ConvTranspose2d(c_in, c_out, kernel_size=k, stride=s, output_padding=pad)

        self.fc = nn.Linear(latent_dim, 32 * self.start[0] * self.start[1])
        self.deconv = nn.Sequential(
            nn.ReLU(),
            deconv(32, 64, 3, 1, sizes[2], sizes[3]),
            nn.ReLU(),
            deconv(64, 32, 4, 2, sizes[1], sizes[2]),
            nn.ReLU(),
            deconv(32, c, 8, 4, sizes[0], sizes[1]),
        )

    def forward(self, z: Tensor) -> Tensor:
        x = self.fc(z).view(z.shape[0], 32, *self.start)
        return torch.sigmoid(self.deconv(x)).permute(0, 2, 3, 1)


@register_method(
    "ae",
    experiments=REACHER_EXPERIMENTS,
    data="images",
    label="AE",
    description="Autoencoder baseline: the same φ as encoder, deconvolution decoder, trained on the demonstration "
    "frames",
)
class AutoEncoder(RepresentationModule):
    """Deterministic autoencoder: ``o → φ(o) → decoder → ô``.

    Args:
        experiment: ``"reacher"`` or ``"reacher-noisy"``.
        state_dim: S, the size of ``[φ(o_{t-1}), φ(o_t)]`` (:class:`RepresentationModule`); the code of one frame
            has S/2 dimensions (paper: 8 or 24).
        lr: Adam learning rate of encoder and decoder.
        lr_schedule: ``constant``, ``cosine`` (annealed to 0 over the run, per step) or ``warmup-cosine`` (the
            cosine after a linear warm-up over the first 5 % of the steps).
        obs_shape: ``(H, W, 3)`` of the uint8 frames.
        n_logged_images: frames shown in the TensorBoard reconstruction grid.
        init_seed: seed of the initialisation (``None``: the global RNG).
    """

    prefers_bf16 = True

    def __init__(
        self,
        experiment: str = "reacher",
        state_dim: int = 16,
        lr: float = 1e-4,
        obs_shape: Sequence[int] = (64, 64, 3),
        n_logged_images: int = 8,
        init_seed: int | None = None,
        lr_schedule: str = "constant",
    ) -> None:
        super().__init__(experiment=experiment, lr=lr)
        if state_dim % 2 != 0 or state_dim <= 0:
            raise ConfigError(f"state_dim must be even and positive, got {state_dim}")
        self.save_hyperparameters()
        with torch.random.fork_rng(enabled=init_seed is not None):
            if init_seed is not None:
                torch.manual_seed(init_seed)
            self._build(state_dim // 2, tuple(obs_shape))

    def _build(self, latent: int, obs_shape: tuple[int, ...]) -> None:
        self.phi = ConvEncoder(latent_dim=latent, obs_shape=obs_shape)
        self.decoder = ConvDecoder(latent, obs_shape)

    def encoder(self) -> nn.Module:
        return self.phi

    def reconstruct(self, obs: Tensor) -> tuple[Tensor, dict[str, Tensor]]:
        """``obs`` uint8 ``(B, H, W, 3)`` → (reconstruction in [0, 1], extra loss terms)."""
        return self.decoder(self.phi(obs)), {}

    def _shared_step(self, batch: dict[str, Any], stage: str) -> dict[str, Tensor]:
        obs = batch["obs"]
        recon, extra = self.reconstruct(obs)
        target = obs.float() / 255.0
        rec = ((recon - target) ** 2).flatten(1).sum(1).mean()  # per-frame sum of squared errors
        out = {"recon": rec, **extra}
        out["loss"] = rec + self.hparams.get("beta", 0.0) * extra["kl"] if "kl" in extra else rec
        if stage == "val" and batch.get("_log_images", False):
            self._log_reconstructions(obs, recon)
        return out

    def validation_step(self, batch: dict[str, Any], batch_idx: int) -> None:
        if batch_idx == 0 and not self.trainer.sanity_checking:
            batch = {**batch, "_log_images": True}
        super().validation_step(batch, batch_idx)

    def _log_reconstructions(self, obs: Tensor, recon: Tensor) -> None:
        experiment = getattr(self.logger, "experiment", None)
        if experiment is None or not hasattr(experiment, "add_images"):
            return  # no TensorBoard logger (e.g. tests with logger=False)
        n = min(self.hparams.n_logged_images, obs.shape[0])
        top = obs[:n].float() / 255.0
        grid = torch.cat(
            [torch.cat(list(top), dim=1), torch.cat(list(recon[:n].detach().float()), dim=1)], dim=0
        )
        experiment.add_image(
            "val/reconstructions", grid.clamp(0, 1).cpu(), self.global_step, dataformats="HWC"
        )


@register_method(
    "vae",
    experiments=REACHER_EXPERIMENTS,
    data="images",
    label="VAE",
    description="VAE baseline (β = 1): the same φ gives the posterior mean, which is exported",
)
class VAE(AutoEncoder):
    """β-VAE: φ gives the posterior mean, a second linear layer on φ's conv features gives log σ².

    The exported encoder is φ itself (a plain :class:`ConvEncoder`): the posterior MEAN, deterministic.

    Args:
        beta: weight of the KL term, dimensionless (1 = the VAE of Kingma & Welling, the zoo's; > 1 = β-VAE; < 1
            lets the posterior carry more: on the Reacher frames β = 1 keeps ~3.4 nats per frame, β = 0.1 9–15).
        (others as :class:`AutoEncoder`)
    """

    def __init__(
        self,
        experiment: str = "reacher",
        state_dim: int = 16,
        lr: float = 1e-4,
        beta: float = 1.0,
        obs_shape: Sequence[int] = (64, 64, 3),
        n_logged_images: int = 8,
        init_seed: int | None = None,
        lr_schedule: str = "constant",
    ) -> None:
        if not beta >= 0:
            raise ConfigError(f"beta must be non-negative, got {beta}")
        super().__init__(
            experiment=experiment,
            state_dim=state_dim,
            lr=lr,
            obs_shape=obs_shape,
            n_logged_images=n_logged_images,
            init_seed=init_seed,
            lr_schedule=lr_schedule,
        )
        self.save_hyperparameters()

    @classmethod
    def default_init_args(
        cls, experiment: str, state_dim: int, schedule: ReacherPretrain | None, tasks: int
    ) -> dict[str, Any]:
        """The autoencoder's, and ``beta`` (1: the VAE of Kingma & Welling), written out in the config."""
        return {**super().default_init_args(experiment, state_dim, schedule, tasks), "beta": 1.0}

    def _build(self, latent: int, obs_shape: tuple[int, ...]) -> None:
        super()._build(latent, obs_shape)
        self.logvar = nn.Linear(self.phi.fc.in_features, latent)

    def reconstruct(self, obs: Tensor) -> tuple[Tensor, dict[str, Tensor]]:
        h = self.phi.conv(unit_pixels(obs.permute(0, 3, 1, 2)))  # same normalisation as ConvEncoder.forward
        mu, logvar = self.phi.fc(h), self.logvar(h).clamp(-10, 10)
        # Sample while training; the posterior mean at validation (what the export computes).
        z = mu + torch.randn_like(mu) * torch.exp(0.5 * logvar) if self.training else mu
        kl = 0.5 * (mu**2 + logvar.exp() - 1 - logvar).sum(1).mean()
        return self.decoder(z), {"kl": kl}
