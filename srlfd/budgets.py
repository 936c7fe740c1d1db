"""Training budgets that several parts of the framework read: one definition each.

``REACHER_PRETRAIN`` is the Reacher representation pretraining recipe. ``configs/reacher/generate.py`` writes it into
every ``configs/reacher/*.yaml``, ``srlfd reproduce reacher`` runs those configs unchanged (no step overrides), and
the shipped Reacher zoo was exported by them, so a card's budget, its config and a fresh reproduction agree.
How the numbers were chosen (measured curves of validation loss and representation quality against wall time):
``docs/notes/reacher-pretraining.md``.

``REACHER_BUDGETS`` are the budgets of ``srlfd reproduce reacher`` (which experiments, methods, seeds and SAC steps
each runs); its command line reads them for ``--budget`` and ``--methods``, the reproduction for its plan.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

__all__ = [
    "steps_tag",
    "ReacherPretrain",
    "REACHER_PRETRAIN",
    "REACHER_PRETRAIN_NAME",
    "ReacherBudget",
    "REACHER_BUDGETS",
    "REACHER_EXPERIMENTS",
    "SAC_ONLY_STATES",
]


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
    max_epochs_at: tuple[tuple[int, int], ...] = ()
    """``(state size S, validations)`` pairs that replace ``max_epochs`` at that S: a larger state can take
    longer to reach its plateau."""

    @property
    def steps(self) -> int:
        return self.steps_per_epoch * self.max_epochs

    def at(self, state_dim: int) -> ReacherPretrain:
        """The schedule at state size ``state_dim`` (``max_epochs`` from :attr:`max_epochs_at` where it says)."""
        epochs = dict(self.max_epochs_at).get(state_dim)
        return self if epochs is None else replace(self, max_epochs=epochs, max_epochs_at=())


REACHER_PRETRAIN_NAME = "zoo-v2"
"""The name written on the cards (``budget``) of encoders trained at :data:`REACHER_PRETRAIN`."""

REACHER_PRETRAIN: dict[str, ReacherPretrain] = {
    # Issue-#15 measurements: φ at 1e-4 (the paper's rate) reached val/loss 0.315 in 600 steps, 1e-3 reached
    # 0.185, and 3 000 steps at 1e-3 reached 0.084; the cosine decay lands the last steps on that plateau.
    # Both state sizes were still improving at 3 000 steps (val/loss 0.101 at S = 16, 0.092 at S = 48); 6 000
    # (the same cosine, stretched) reach 0.067 / 0.056 and lower KNN-MSE (docs/notes/reacher-pretraining.md).
    "srlfd": ReacherPretrain(steps_per_epoch=250, max_epochs=24, lr=1e-3, lr_heads=1e-3),
    # The AE's reconstruction loss was still falling at 3 000 steps at both sizes (11.7 → 8.5 at S = 16, 9.8 → 7.3
    # at S = 48, clean); 6 000 steps lower its KNN-MSE and lift its SAC result (docs/notes/reacher-pretraining.md).
    "ae": ReacherPretrain(steps_per_epoch=250, max_epochs=24, lr=1e-3),
    # Every gradient-trained method gets SRLfD's 6 000 steps (the same compute each): the clean VAE-16 sat on a
    # plateau of its loss at 22.4 for ~1 750 steps, then fell to 17.3. At S = 48 the longer fit is the worse SAC
    # state (docs/notes/reacher-pretraining.md); it is shipped anyway, so no method is given a length of its own.
    "vae": ReacherPretrain(steps_per_epoch=250, max_epochs=24, lr=1e-3),
}


# ------------------------------------------------------------------------------------- the Reacher reproduction
REACHER_EXPERIMENTS = ("reacher", "reacher-noisy")
"""The two Reacher experiments: clean frames, and frames with pixel noise and a moving distractor."""


def steps_tag(steps: int) -> str:
    """A SAC length as a name part: ``40000`` → ``40k``, ``12345`` → ``12345steps`` (folder names, card keys)."""
    return f"{steps // 1000}k" if steps % 1000 == 0 else f"{steps}steps"


SAC_ONLY_STATES = ("raw-pixels", "ground-truth")
"""SAC states of Table 1 that are not registry encoders (nothing to pretrain)."""


@dataclass(frozen=True)
class ReacherBudget:
    """What one ``srlfd reproduce reacher`` budget runs."""

    experiments: tuple[str, ...]
    """``reacher`` and/or ``reacher-noisy``."""
    sac: tuple[tuple[str, int], ...]
    """(method, state size) SAC configurations per experiment, in priority order; ``raw-pixels`` is SAC on
    the frames; ground truth is separate."""
    ground_truth: bool
    """Also run SAC on the ground-truth state (clean experiment only: the state has no pixels)."""
    seeds: int
    """Default number of seeds (SAC runs per configuration; the paper: 8)."""
    timesteps: int
    """SAC env steps per run."""
    eval_every: int
    """SAC evaluation period (env steps)."""
    eval_episodes: int
    """Episodes per evaluation (the paper: 50)."""
    demo_paths: tuple[int, int]
    """Demonstration paths per task (train, val); the paper: 238 + 60."""
    oracle_episodes: int
    """Episodes of the oracle check."""
    fit_only: tuple[tuple[str, int], ...] = ()
    """Encoders trained for the zoo without a SAC run (after every SAC configuration's)."""
    fit_args: dict[str, tuple[str, ...]] = field(default_factory=dict)
    """Extra ``srlfd fit`` arguments per method (``*`` = every method); only the smoke budget uses them."""
    sac_args: tuple[str, ...] = ()
    """Extra ``srlfd transfer sac`` arguments."""
    oracle: str = "analytic"
    """Oracle of the demonstrations every encoder is fitted on (``srlfd demos reacher --oracle``); with any other
    than the analytic one the datasets have ids of their own (``…-k16-sac-train-v0``) and the shipped encoders,
    fitted on the analytic oracle's, are never reused."""

    def encoders(self) -> list[tuple[str, int]]:
        """(method, size) of every encoder to fit, SAC configurations first."""
        out = [c for c in self.sac if c[0] not in SAC_ONLY_STATES]
        return out + [c for c in self.fit_only if c not in out]


_REACHER_ALL = (
    ("srlfd", 16),
    ("pca", 16),
    ("vae", 16),
    ("random", 16),
    ("raw-pixels", 16),
    ("srlfd", 48),
    ("pca", 48),
    ("vae", 48),
    ("random", 48),
    ("raw-pixels", 48),
)
REACHER_BUDGETS: dict[str, ReacherBudget] = {
    "smoke": ReacherBudget(
        ("reacher",),
        (("random", 16),),
        True,
        1,
        200,
        100,
        2,
        (2, 1),
        5,
        fit_args={
            "*": (
                "--data.init_args.dataset=srlfd/reacher-k16-p2v1-train-v0",  # demo_paths (2, 1): its own id
                "--trainer.max_epochs=1",
                "--data.init_args.steps_per_epoch=2",
                "--trainer.limit_val_batches=2",
            )
        },
        sac_args=(
            "--learning-starts",
            "50",
            "--batch-size",
            "32",
            "--buffer-size",
            "1000",
            "--net-arch",
            "32",
            "32",
        ),
    ),
    "quick": ReacherBudget(
        ("reacher",), (("srlfd", 16), ("pca", 16), ("random", 16)), True, 2, 20_000, 2_500, 50, (238, 60), 100
    ),
    "zoo": ReacherBudget(
        REACHER_EXPERIMENTS,
        # every shipped Reacher encoder gets its transfer result; the paper's rows first, AE (not in the paper's
        # Table 1) last in each size; raw pixels (phi trained inside SAC, hours per run on a CPU) after them all
        (
            ("srlfd", 16),
            ("pca", 16),
            ("random", 16),
            ("vae", 16),
            ("ae", 16),
            ("srlfd", 48),
            ("pca", 48),
            ("vae", 48),
            ("random", 48),
            ("ae", 48),
            ("raw-pixels", 16),
            ("raw-pixels", 48),
        ),
        True,
        5,
        20_000,
        2_500,
        50,
        (238, 60),
        100,
    ),
    "paper": ReacherBudget(
        REACHER_EXPERIMENTS,
        _REACHER_ALL,
        True,
        8,
        100_000,
        5_000,
        50,
        (238, 60),
        500,
        fit_only=(("ae", 16), ("ae", 48)),
    ),
}
