"""Training budgets that several parts of the framework read: one definition each.

``REACHER_PRETRAIN`` is the Reacher representation pretraining recipe. ``configs/reacher/generate.py`` writes it into
every ``configs/reacher/*.yaml``, ``srlfd reproduce reacher`` runs those configs unchanged (no step overrides), and
the shipped Reacher zoo was exported by them, so a card's budget, its config and a fresh reproduction agree.
How the numbers were chosen (measured curves of validation loss and representation quality against wall time):
``docs/notes/reacher-pretraining.md``.
"""

from __future__ import annotations

from dataclasses import dataclass

__all__ = ["ReacherPretrain", "REACHER_PRETRAIN", "REACHER_PRETRAIN_NAME"]


@dataclass(frozen=True)
class ReacherPretrain:
    """One image method's pretraining schedule (LightningCLI keys in brackets)."""

    steps_per_epoch: int
    """Optimizer steps between two validations (``data.steps_per_epoch``)."""
    max_epochs: int
    """Validations in the run (``trainer.max_epochs``); the run has ``steps_per_epoch x max_epochs`` steps."""
    lr: float
    """Peak Adam learning rate of φ (and of the decoder for AE / VAE)."""
    lr_heads: float | None = None
    """Peak Adam learning rate of the SRLfD heads (``None`` for methods without heads)."""
    lr_schedule: str = "cosine"
    """``cosine``: every rate anneals to 0 over the run, so the run ends on the validation loss's plateau."""

    @property
    def steps(self) -> int:
        return self.steps_per_epoch * self.max_epochs


REACHER_PRETRAIN_NAME = "zoo-v2"
"""The name written on the cards (``budget``) of encoders trained at :data:`REACHER_PRETRAIN`."""

REACHER_PRETRAIN: dict[str, ReacherPretrain] = {
    # Issue-#15 measurements: φ at 1e-4 (the paper's rate) reached val/loss 0.315 in 600 steps, 1e-3 reached
    # 0.185, and 3 000 steps at 1e-3 reached 0.084; the cosine decay lands the last steps on that plateau.
    "srlfd": ReacherPretrain(steps_per_epoch=250, max_epochs=12, lr=1e-3, lr_heads=1e-3),
    "ae": ReacherPretrain(steps_per_epoch=250, max_epochs=12, lr=1e-3),
    "vae": ReacherPretrain(steps_per_epoch=250, max_epochs=12, lr=1e-3),
}
