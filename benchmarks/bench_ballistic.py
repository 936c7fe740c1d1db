"""Ballistic SRLfD pretraining throughput: Lightning ``RecurrentSRLfD`` vs a plain PyTorch loop, same run.

Both train the same model class from the same initial weights with the same Adam (lr 1e-4) on the same batches
(K = 6, S_d = 4, B = 252 paths of 12 positions from :class:`BallisticDataModule`, generated once beforehand). The
Lightning run is ``Trainer.fit`` with logging, checkpointing, validation and progress bar off — what a budget run
adds on top is one validation per epoch (a single 24-path batch) — and, for reference, ``Trainer(barebones=True)``
(Lightning's minimal-overhead mode, which also skips some hooks). Iterations/s excludes warm-up steps; runs
alternate (plain, Lightning, …) and the median of the repeats is reported. ratio = Lightning / plain (target ≥ 0.9).

Also: iterations/s of the datamodule's on-the-fly generation alone (it runs inside every Lightning step of a real
run), and of Lightning fed by the datamodule instead of the prepared list.
One torch thread (``torch.set_num_threads(1)``), CPU: the model is ~1.4 k parameters.
"""

from __future__ import annotations

import copy
import statistics
import time

import torch


def _batches(n: int) -> list[dict[str, torch.Tensor]]:
    from srlfd.datamodules.ballistic import BallisticDataModule

    return list(BallisticDataModule(iterations_per_epoch=n, seed=0).train_dataloader())


def _plain(model, batches, warm: int) -> float:  # type: ignore[no-untyped-def]
    model.train()
    opt = torch.optim.Adam(model.param_groups())
    t0 = 0.0
    for i, batch in enumerate(batches):
        if i == warm:
            t0 = time.perf_counter()
        loss = model._shared_step(batch, "train")["loss"]
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
    return (len(batches) - warm) / (time.perf_counter() - t0)


def _lightning(model, loader, steps: int, warm: int, barebones: bool = False) -> float:  # type: ignore[no-untyped-def]
    import lightning as L

    class Clock(L.Callback):
        t0 = 0.0

        def on_train_batch_start(self, trainer, pl_module, batch, batch_idx):  # type: ignore[no-untyped-def]
            if batch_idx == warm:
                self.t0 = time.perf_counter()

    clock = Clock()
    flags = (
        {"barebones": True}
        if barebones
        else {
            "logger": False,
            "enable_checkpointing": False,
            "enable_progress_bar": False,
            "enable_model_summary": False,
        }
    )
    trainer = L.Trainer(
        max_steps=steps,
        max_epochs=1,
        accelerator="cpu",
        devices=1,
        limit_val_batches=0,
        num_sanity_val_steps=0,
        callbacks=[clock],
        **flags,
    )
    trainer.fit(model, train_dataloaders=loader)
    return (steps - warm) / (time.perf_counter() - clock.t0)


def run(quick: bool) -> list[dict]:
    import logging

    from torch.utils.data import DataLoader

    from srlfd.datamodules.ballistic import BallisticDataModule
    from srlfd.models.recurrent import RecurrentSRLfD

    logging.getLogger("lightning.pytorch").setLevel(logging.ERROR)
    torch.set_num_threads(1)
    steps, warm, repeats = (300, 30, 3) if quick else (1500, 100, 5)
    batches = _batches(steps)
    torch.manual_seed(0)
    base = RecurrentSRLfD(n_heads=6, state_dim=4, lr=1e-4)
    plain, light, light_dm, bare = [], [], [], []
    for _ in range(repeats):
        plain.append(_plain(copy.deepcopy(base), batches, warm))
        light.append(_lightning(copy.deepcopy(base), DataLoader(batches, batch_size=None), steps, warm))
        bare.append(_lightning(copy.deepcopy(base), DataLoader(batches, batch_size=None), steps, warm, True))
        dm = BallisticDataModule(iterations_per_epoch=steps, seed=0)
        light_dm.append(_lightning(copy.deepcopy(base), dm.train_dataloader(), steps, warm))
    dm = BallisticDataModule(iterations_per_epoch=steps, seed=0)
    t0 = time.perf_counter()
    n = sum(1 for _ in dm.train_dataloader())
    gen_rate = n / (time.perf_counter() - t0)
    p, lt, ld, lb = (statistics.median(x) for x in (plain, light, light_dm, bare))
    return [
        {"name": "plain PyTorch loop, iterations/s (B = 252 paths)", "value": p, "unit": "it/s"},
        {
            "name": "Lightning Trainer.fit, same batches, iterations/s",
            "value": lt,
            "unit": "it/s",
            "ratio": lt / p,
        },
        {
            "name": "Lightning Trainer(barebones=True), same batches, iterations/s",
            "value": lb,
            "unit": "it/s",
            "ratio": lb / p,
        },
        {
            "name": "Lightning fed by BallisticDataModule (on-the-fly paths), iterations/s",
            "value": ld,
            "unit": "it/s",
            "ratio": ld / p,
        },
        {
            "name": "BallisticDataModule batch generation alone, batches/s",
            "value": gen_rate,
            "unit": "batches/s",
        },
    ]
