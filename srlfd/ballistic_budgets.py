"""The ballistic experiment's budgets (paper §5): one keyword-built definition of each, no torch import.

:data:`PRETRAIN_BUDGETS` is how recurrent SRLfD pretrains (``srlfd reproduce ballistic``, and
``configs/ballistic/srlfd-quick.yaml``, which :func:`quick_config_yaml` writes from it and
``tests/test_ballistic_pipeline.py`` checks); :data:`TRACKER_BUDGETS` is how every tracker psi_new trains
(``srlfd transfer tracker --budget``, and the reproduction). How the numbers were chosen:
``docs/notes/ballistic.md``.
"""

from __future__ import annotations

from dataclasses import dataclass

__all__ = [
    "PRETRAIN_BUDGETS",
    "PretrainBudget",
    "TRACKER_BUDGETS",
    "TrackerBudget",
    "quick_config_yaml",
]


@dataclass(frozen=True, kw_only=True)
class PretrainBudget:
    """How long and how recurrent SRLfD pretrains; validated on ``val/tracking_error`` once per epoch."""

    iterations_per_epoch: int
    """Training iterations (batches of 252 paths) between two validations."""
    max_epochs: int
    """Upper bound on epochs; the run has at most ``iterations_per_epoch x max_epochs`` iterations."""
    patience: int
    """Early-stopping patience, in epochs (``max_epochs``: never stops early)."""
    lr: float
    """Adam learning rate of phi and the heads; the peak rate under ``cosine``."""
    lr_schedule: str = "constant"
    """``constant`` (paper) or ``cosine`` (anneal to 0 over the whole run)."""

    @property
    def iterations(self) -> int:
        return self.iterations_per_epoch * self.max_epochs


@dataclass(frozen=True, kw_only=True)
class TrackerBudget:
    """How long and how a tracker psi_new trains (``srlfd transfer tracker``)."""

    iterations_per_epoch: int
    """Training iterations (batches of 256 paths) between two validations."""
    max_epochs: int
    """Upper bound on epochs."""
    patience: int
    """Early-stopping patience, in epochs, on ``val/tracking_error``."""
    lr: float
    """Adam learning rate of psi_new (and of phi for end-to-end); the peak rate under ``cosine``."""
    lr_schedule: str = "constant"
    """``constant`` (paper) or ``cosine`` (anneal to 0 over ``max_epochs x iterations_per_epoch``)."""
    standardize: bool = False
    """Standardise psi_new's input states per dimension with statistics measured once on 4 096 training paths
    (``False``: the paper's raw states)."""
    train_law: str = "oracles"
    """The tracker's training paths, a key of :data:`srlfd.datamodules.ballistic.TRACKER_TRAIN_LAWS`
    (``validation``: v0 = 20, alpha0 ~ U[25°, 55°]; ``oracles``: the oracles' whole family). The paper does not say
    which; validation uses the paper's fixed paths either way."""

    @property
    def iterations(self) -> int:
        return self.iterations_per_epoch * self.max_epochs


PRETRAIN_BUDGETS: dict[str, PretrainBudget] = {
    # Paper: 10 000 iterations per epoch, patience 40, Adam 1e-4; max_epochs only bounds a runaway run.
    "paper": PretrainBudget(iterations_per_epoch=10_000, max_epochs=1000, patience=40, lr=1e-4),
    # 36 000 iterations at a 300x larger learning rate, annealed to 0; the best epoch is exported. The cosine
    # schedule sets the length (patience = max_epochs: never cut short). At 12 000 the S_d = 4 state kept only part
    # of the horizontal velocity; a 10-seed run at 24 000 (pretraining) / 12 000 (tracker) gave SRLfD-s4-k6
    # 62.8 ± 57.6e-3 against end-to-end's 12.2, its seed 0 probe_r2_dx 0.81 vs 0.997 here (docs/notes/ballistic.md).
    "quick": PretrainBudget(
        iterations_per_epoch=500, max_epochs=72, patience=72, lr=3e-2, lr_schedule="cosine"
    ),
    # Seconds: exercises the plumbing only (tests); its numbers mean nothing.
    "smoke": PretrainBudget(iterations_per_epoch=4, max_epochs=2, patience=1, lr=1e-2),
}

TRACKER_BUDGETS: dict[str, TrackerBudget] = {
    # Paper: 10 000 iterations per epoch, patience 40, Adam 1e-4 (max_epochs only bounds a runaway run). The
    # training law is not in the paper; "oracles" is the one under which the position baseline gives the paper's
    # ~3 000e-3 (docs/notes/ballistic.md).
    "paper": TrackerBudget(
        iterations_per_epoch=10_000, max_epochs=1000, patience=40, lr=1e-4, train_law="oracles"
    ),
    # 24 000 iterations at a larger, decaying learning rate, on standardised states (at 8 000, or on raw states,
    # the trackers were far from converged; 12 000 was part of the shortened run above: docs/notes/ballistic.md).
    "quick": TrackerBudget(
        iterations_per_epoch=250,
        max_epochs=96,
        patience=24,
        lr=3e-2,
        lr_schedule="cosine",
        standardize=True,
        train_law="oracles",
    ),
    # Seconds: exercises the plumbing only (tests, `--dry-run` checks); its numbers mean nothing.
    "smoke": TrackerBudget(iterations_per_epoch=3, max_epochs=2, patience=1, lr=1e-3),
}


#: seeds per table of ``srlfd reproduce ballistic`` at each budget: Table 2a (the paper's 10), the K and S_d sweeps,
#: Table 2a-wide
DEFAULT_SEEDS = {"quick": 10, "paper": 10, "smoke": 1}
DEFAULT_SWEEP_SEEDS = {"quick": 3, "paper": 10, "smoke": 0}
DEFAULT_WIDE_SEEDS = {"quick": 3, "paper": 10, "smoke": 0}
WIDE_HIDDEN = 128
"""Hidden width of Table 2a-wide's trackers (the paper's is 32): the capacity effect on ground truth."""


def quick_config_yaml(name: str = "quick") -> str:
    """``configs/ballistic/srlfd-quick.yaml``: ``srlfd fit`` of SRLfD (K = 6, S_d = 4, seed 0) at
    ``PRETRAIN_BUDGETS[name]`` — the pretraining of the quick reproduction's seed 0 (the shipped zoo entry).

    ``python -m srlfd.ballistic_budgets > configs/ballistic/srlfd-quick.yaml`` regenerates the file; a test checks
    the shipped file is this text."""
    b = PRETRAIN_BUDGETS[name]
    return f"""\
# Generated by `python -m srlfd.ballistic_budgets > configs/ballistic/srlfd-quick.yaml` from
# srlfd/ballistic_budgets.py PRETRAIN_BUDGETS["{name}"] (the budget of `srlfd reproduce ballistic --budget {name}`,
# which exported the shipped ballistic zoo); tests/test_ballistic_pipeline.py checks the two agree. Edit the budget,
# not this file. {b.max_epochs} x {b.iterations_per_epoch} iterations, {b.lr_schedule} learning rate from {b.lr:g}.
# Run:  srlfd fit --config configs/ballistic/srlfd-{name}.yaml
seed_everything: 0
model:
  class_path: srlfd.models.recurrent.RecurrentSRLfD
  init_args:
    tasks: 6
    state_dim: 4
    hidden: 32
    lr: {b.lr!r}
    lr_schedule: {b.lr_schedule}
    s0_var: 0.02
    experiment: ballistic
data:
  class_path: srlfd.datamodules.ballistic.BallisticDataModule
  init_args:
    tasks: 6
    batch_size: 256
    max_tasks_per_batch: 6
    iterations_per_epoch: {b.iterations_per_epoch}
    seed: 0
    oracle_seed: 0
trainer:
  max_epochs: {b.max_epochs}
  log_every_n_steps: 50
  logger:
    class_path: lightning.pytorch.loggers.TensorBoardLogger
    init_args:
      save_dir: runs/pretrain
      name: ballistic/srlfd-s4-k6
      version: seed0-{name}
      default_hp_metric: false
  callbacks:
    - class_path: lightning.pytorch.callbacks.ModelCheckpoint
      init_args:
        monitor: val/tracking_error
        mode: min
        filename: best
    - class_path: lightning.pytorch.callbacks.ModelCheckpoint
      init_args:  # periodic last.ckpt: `--ckpt_path last` resumes an interrupted run mid-epoch
        save_last: true
        save_top_k: 0
        every_n_train_steps: 100
    - class_path: lightning.pytorch.callbacks.EarlyStopping
      init_args:
        monitor: val/tracking_error
        mode: min
        check_on_train_epoch_end: false  # judge on validation results only (also when max_steps ends an epoch early)
        patience: {b.patience}
    - class_path: srlfd.callbacks.ExportEncoder
      init_args:
        budget: {name}
        overwrite: true
"""


if __name__ == "__main__":
    print(quick_config_yaml(), end="")
