"""Seed ensembles (:mod:`srlfd.ensemble`): a member is the lone run of its seed.

On a Xeon with AVX-512 the member's validation curve and weights are bit-identical to the lone run's (the batched
kernels happen to sum in the same order); on an AMD EPYC (AVX2) they sum in another order and the float32 rounding
differs. The tests allow a relative 1e-5 (``TOL``) for the pretraining, and for the trackers 1e-4 at the quick
budget's learning rate (measured there: ≤ 1.3e-5) — see the tracker test for the chaotic case.
"""

from __future__ import annotations

import math

import lightning as L
import pytest
import torch

from srlfd.datamodules.ballistic import BallisticDataModule
from srlfd.ensemble import (
    EnsembleSRLfD,
    EnsembleTracker,
    MemberBook,
    PretrainEnsembleData,
    PretrainMember,
    TrackerEnsembleData,
    TrackerMember,
    fit_ensemble,
)
from srlfd.errors import ConfigError
from srlfd.models.recurrent import RecurrentSRLfD
from srlfd.runs import quiet_lightning
from srlfd.transfer.tracker import TrackerBudget, build_tracker, train_tracker

TOL = 1e-5
"""Relative tolerance of a member against its lone run (float32)."""


class _History(L.Callback):
    def __init__(self) -> None:
        self.values: list[float] = []

    def on_validation_epoch_end(self, trainer: L.Trainer, pl_module: L.LightningModule) -> None:
        self.values.append(float(trainer.callback_metrics["val/tracking_error"]))


def _lone_pretrain(mb: PretrainMember, iterations: int, epochs: int) -> tuple[RecurrentSRLfD, list[float]]:
    """What ``srlfd reproduce ballistic``'s lone pretraining does (seed, data, model, cosine Adam)."""
    L.seed_everything(mb.seed, verbose=False)
    data = BallisticDataModule(tasks=mb.tasks, iterations_per_epoch=iterations, seed=mb.seed)
    model = RecurrentSRLfD(tasks=mb.tasks, state_dim=mb.state_dim, lr=3e-2, lr_schedule="cosine")
    hist = _History()
    trainer = L.Trainer(
        max_epochs=epochs,
        accelerator="cpu",
        logger=False,
        enable_checkpointing=False,
        enable_progress_bar=False,
        enable_model_summary=False,
        num_sanity_val_steps=0,
        deterministic=True,
        callbacks=[hist],
    )
    trainer.fit(model, datamodule=data)
    return model, hist.values


def test_pretrain_member_equals_lone_run() -> None:
    """300 iterations (3 epochs x 100) of 3 members, one of them with more heads and a larger state (so the others
    are zero padded): every member's validation curve and weights equal the lone run of its seed."""
    quiet_lightning()
    torch.set_num_threads(1)
    members = [PretrainMember(0, 6, 4), PretrainMember(1, 6, 4), PretrainMember(2, 8, 5)]
    ens = EnsembleSRLfD(members, lr=3e-2, lr_schedule="cosine")
    fit_ensemble(ens, PretrainEnsembleData(members, 100), 3)
    for m, mb in enumerate(members):
        lone, hist = _lone_pretrain(mb, 100, 3)
        assert ens.book.history[m] == pytest.approx(hist, rel=TOL)
        member = ens.member_model(m)
        for (name, a), (_, b) in zip(lone.named_parameters(), member.named_parameters(), strict=True):
            torch.testing.assert_close(
                b, a.detach(), rtol=TOL, atol=TOL * float(a.detach().abs().max()), msg=name
            )
    # the seeds differ, so the members do: the test would not pass with one stream copied to all
    assert ens.book.history[0] != ens.book.history[1]


@pytest.mark.parametrize(
    ("lr", "rel", "early_stops"),
    [
        # the quick budget's peak learning rate: rounding stays at the float32 level (AMD EPYC: ≤ 1.3e-5)
        (3e-2, 1e-4, False),
        # 10x that, so that members stop at different epochs: Adam at 0.3 amplifies the kernels' rounding into
        # percent-level curve differences on AVX2 (AMD EPYC: ≤ 3.6e-2; Xeon AVX-512: 0); the epochs still agree
        (3e-1, 1e-1, True),
    ],
)
def test_tracker_members_equal_lone_runs(tmp_path, lr: float, rel: float, early_stops: bool) -> None:  # type: ignore[no-untyped-def]
    """Every tracker kind (ground truth, position, frozen random phi, end-to-end) over two seeds, 4 epochs x 50
    iterations with patience 1: same curves (within ``rel``) and stopping epochs as the lone ``train_tracker``
    runs."""
    quiet_lightning()
    torch.set_num_threads(1)
    budget = TrackerBudget(
        iterations_per_epoch=50, max_epochs=4, patience=1, lr=lr, lr_schedule="constant", standardize=True
    )
    specs = [("ground-truth", 0), ("position", 0), ("random", 0), ("end-to-end", 0), ("end-to-end", 1)]
    members = []
    for enc, seed in specs:
        module, _ = build_tracker(enc, seed, budget)
        kind = enc if enc in ("ground-truth", "position", "end-to-end") else "frozen"
        members.append(
            TrackerMember(kind, seed, module, getattr(module.states, "encoder", None), key=(enc, seed))
        )
    ens = EnsembleTracker(members, budget.lr, budget.lr_schedule, budget.patience)
    fit_ensemble(ens, TrackerEnsembleData([s for _, s in specs], 50, budget.train_law), budget.max_epochs)
    for m, mb in enumerate(ens.members):
        enc, seed = mb.key
        lone = train_tracker(enc, seed=seed, budget=budget, out=tmp_path / f"lr{lr}")
        assert ens.book.history[m] == pytest.approx(lone["val_history"], rel=rel), (enc, seed)
        assert ens.book.epochs[m] == lone["epochs"], (enc, seed)
    # the seeds differ, so the members do: a curve copied to every member would not pass
    assert ens.book.history[3] != ens.book.history[4]
    if not early_stops:
        return
    assert len(set(ens.book.epochs)) > 1, "no member stopped early: the test no longer checks frozen members"


def test_member_book_follows_lightning_early_stopping() -> None:
    """Improvement resets the patience counter; ``patience`` epochs without one, or a non-finite value, stop."""
    book = MemberBook(3, patience=2)
    seqs = [[3.0, 2.0, 2.5, 2.5, 1.0], [3.0, 1.0, 0.5, 0.4, 0.3], [3.0, math.nan, 1.0, 1.0, 1.0]]
    for epoch in range(5):
        book.update([s[epoch] for s in seqs], epoch)
    assert book.history[:2] == [seqs[0][:4], seqs[1]]
    assert book.history[2][0] == 3.0 and math.isnan(book.history[2][1]) and len(book.history[2]) == 2
    assert book.epochs == [4, 5, 2]
    assert book.best == [2.0, 0.3, 3.0] and book.best_epoch == [1, 4, 0]
    assert book.active == [False, True, False]


def test_ensemble_refuses_mixed_batch_shapes() -> None:
    """K = 1 and K = 6 batches differ in shape (K' x P): the error says to group by min(K, 6)."""
    with pytest.raises(ConfigError, match="min\\(K, 6\\)"):
        PretrainEnsembleData([PretrainMember(0, 1, 4), PretrainMember(0, 6, 4)], 10)
