"""Training budgets that several parts of the framework read: one definition each.

``REACHER_PRETRAIN`` is the Reacher representation pretraining recipe of each method, and
``REACHER_PRETRAIN_ENTRIES`` that of the zoo entries with one of their own (schedule and demonstrations). ``configs/reacher/generate.py`` writes it into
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
    "REACHER_PRETRAIN_ENTRIES",
    "REACHER_GOALS",
    "reacher_pretrain",
    "ReacherBudget",
    "REACHER_BUDGETS",
    "REACHER_EXPERIMENTS",
    "SAC_ONLY_STATES",
]


@dataclass(frozen=True)
class ReacherPretrain:
    """One image method's pretraining recipe for one zoo entry: schedule and demonstrations (LightningCLI keys in
    brackets)."""

    steps_per_epoch: int
    """Optimizer steps between two validations (``data.steps_per_epoch``)."""
    max_epochs: int
    """Validations in the run (``trainer.max_epochs``); the run has ``steps_per_epoch x max_epochs`` steps."""
    lr: float
    """Peak Adam learning rate of φ (and of the decoder for AE / VAE)."""
    lr_heads: float | None = None
    """Peak Adam learning rate of the SRLfD heads (``None`` for methods without heads)."""
    lr_schedule: str = "cosine"
    """``cosine``: every rate anneals to 0 over the run, so the run ends on the validation loss's plateau;
    ``warmup-cosine``: a linear warm-up over the first 5 % of the steps first (a fit whose first steps at the
    peak rate switch every ReLU of φ off starts instead)."""
    oracle: str = "analytic"
    """Oracle of the demonstrations (``srlfd demos reacher --oracle``): ``analytic`` (the paper's
    ``srlfd/{experiment}-k16-train-v0``) or ``sac`` (``…-k16-sac-train-v0``)."""
    extra_oracles: tuple[str, ...] = ()
    """Oracles of more demonstrations of the same 16 goals (``data.extra_datasets``): each adds 16 tasks, whose
    heads follow :attr:`oracle`'s, so the model has ``16 x (1 + len(extra_oracles))`` heads."""
    batch_per_task: int | None = None
    """Transitions per task per step (``data.batch_per_task``; ``None``: the method's default, 64 for SRLfD)."""

    @property
    def steps(self) -> int:
        return self.steps_per_epoch * self.max_epochs

    @property
    def tasks(self) -> int:
        """K, the heads of a method with one head per task: 16 goals per demonstration dataset."""
        return REACHER_GOALS * (1 + len(self.extra_oracles))

    def datasets(self, experiment: str) -> tuple[str, list[str]]:
        """``(training id, extra training ids)`` of ``experiment``'s demonstrations this recipe fits on."""
        from srlfd.demos import dataset_id

        return dataset_id(experiment, REACHER_GOALS, "train", oracle=self.oracle), [
            dataset_id(experiment, REACHER_GOALS, "train", oracle=o) for o in self.extra_oracles
        ]

    @property
    def oracles(self) -> tuple[str, ...]:
        """Every oracle whose demonstrations the fit reads."""
        return (self.oracle, *self.extra_oracles)

    def describe(self) -> str:
        """One line: length, schedule and demonstrations (``6000 steps, warmup-cosine from 1e-3, the analytic
        and sac oracles' demonstrations (32 tasks)``)."""
        demos = " and ".join(self.oracles) + (" oracles'" if self.extra_oracles else " oracle's")
        return (
            f"{self.steps} steps, {self.lr_schedule} from {self.lr:g}, the {demos} demonstrations "
            f"({self.tasks} tasks)"
        )


REACHER_GOALS = 16
"""Goals (tasks) of one Reacher demonstration dataset: the paper's K = 16."""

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
"""Method → its recipe at every zoo entry that :data:`REACHER_PRETRAIN_ENTRIES` does not name."""

REACHER_PRETRAIN_ENTRIES: dict[tuple[str, str, int], ReacherPretrain] = {
    # On the analytic oracle's demonstrations SRLfD-48's state held the shoulder's speed worse than PCA-48's
    # (KNN-MSE 0.98 vs 0.89 on the zoo's frames) whatever the schedule; the SAC oracle's unsaturated actions
    # say more about speed: 3 000 steps with a warm-up reach 0.855 (a second seed 0.858), and a SAC state as
    # good as the 6 000-step analytic fit's (docs/notes/reacher-pretraining.md).
    ("srlfd", "reacher", 48): replace(
        REACHER_PRETRAIN["srlfd"], max_epochs=12, lr_schedule="warmup-cosine", oracle="sac"
    ),
    # Under noise the SAC oracle's demonstrations alone gave a low KNN-MSE (0.925) but a worse SAC state at
    # 40 000 SAC steps (0.928 vs 0.972); both oracles' (32 heads, the same 1 024 transitions per step) give
    # KNN-MSE 0.938 (PCA-48: 0.953) and a SAC state as good as the analytic fit's.
    ("srlfd", "reacher-noisy", 48): replace(
        REACHER_PRETRAIN["srlfd"], lr_schedule="warmup-cosine", extra_oracles=("sac",), batch_per_task=32
    ),
}
"""(method, experiment, state size) → the recipe of a zoo entry that has one of its own."""


def reacher_pretrain(
    method: str, experiment: str, state_dim: int, default: ReacherPretrain | None = None
) -> ReacherPretrain | None:
    """The recipe of zoo entry ``{method}-{experiment}-s{state_dim}``: its own
    (:data:`REACHER_PRETRAIN_ENTRIES`), else the method's (:data:`REACHER_PRETRAIN`), else ``default`` (a method
    registered with its own schedule)."""
    return REACHER_PRETRAIN_ENTRIES.get((method, experiment, state_dim)) or REACHER_PRETRAIN.get(
        method, default
    )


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
    oracle: str | None = None
    """Oracle of the demonstrations every encoder is fitted on with its method's recipe
    (``srlfd demos reacher --oracle``; the datasets have ids of their own, ``…-k16-sac-train-v0``, and the
    shipped encoders are never reused); ``None``: each encoder's zoo recipe (:func:`reacher_pretrain`)."""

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
