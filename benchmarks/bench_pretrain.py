"""SRLfD pretraining throughput: Lightning ``MultiHeadSRLfD`` + ``ReacherDemoDataModule`` vs a plain PyTorch loop.

Same run, same model class and initial weights, same Adam parameter groups (1e-4 φ / 1e-3 heads), same 64×64
synthetic demonstrations (:func:`srlfd.datamodules.reacher.synthetic_demos`; pixels do not change the cost). The
plain loop iterates over batches prepared beforehand in memory; the Lightning run builds its batches in the
datamodule (one gather per step) inside ``Trainer.fit``. Samples = transitions ``(o_{t-1}, o_t, a_t)``, i.e.
``K × batch_per_task`` per step; the first steps are warm-up and not timed. Runs alternate (plain, Lightning, …)
and the median of the repeats is reported; ratio = Lightning / plain (target ≥ 0.9). A third variant is the
recipe ``srlfd fit`` trains the Reacher methods with: Lightning at :func:`srlfd.optim.auto_precision` (bf16 mixed
precision on CPUs with AMX-BF16 / AVX512-BF16), its ratio against the plain fp32 loop (target ≥ 1.5); a fourth
is the same recipe with the float32 pixel path it had before :func:`srlfd.nn.unit_pixels` (same values, more
memory traffic), its ratio against the recipe.

Also: batches/s the datamodule serves vs indexing the same in-memory tensors directly (ratio, target ≥ 0.9).
On CPU the benchmark uses one thread (``torch.set_num_threads(1)``) so that shared cores give stable numbers;
on a CUDA machine both runs use the GPU.
"""

from __future__ import annotations

import copy
import statistics
import time
from unittest import mock

import torch
from torch import Tensor

from srlfd.optim import auto_precision

TASKS = 16


def _float32_pixels(pixels: Tensor) -> Tensor:
    """The pixel normalisation before :func:`srlfd.nn.unit_pixels`: always float32 (autocast casts it after)."""
    return pixels.float() / 255.0


def _data(quick: bool):
    from srlfd.datamodules.reacher import ReacherDemoDataModule, synthetic_demos

    train = synthetic_demos(TASKS, 2, 20, seed=0)
    val = synthetic_demos(TASKS, 1, 3, seed=1)
    return train, val, ReacherDemoDataModule.from_arrays


def _plain(model, batches, warm: int, device: torch.device) -> float:
    """Samples/s of a hand-written loop over prepared in-memory batches (moved to ``device`` each step, as
    Lightning does)."""
    model = model.to(device).train()
    opt = torch.optim.Adam(model.param_groups())
    t0 = 0.0
    for i, batch in enumerate(batches):
        if i == warm:
            if device.type == "cuda":
                torch.cuda.synchronize()
            t0 = time.perf_counter()
        batch = {k: v.to(device, non_blocking=True) for k, v in batch.items()}
        loss = model._shared_step(batch, "train")["loss"]
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
    if device.type == "cuda":
        torch.cuda.synchronize()
    n = batches[0]["obs"].shape[0] * batches[0]["obs"].shape[1] * (len(batches) - warm)
    return n / (time.perf_counter() - t0)


def _lightning(model, dm, steps: int, warm: int, device: torch.device, precision: str = "32-true") -> float:
    import lightning as L

    class Clock(L.Callback):
        def __init__(self) -> None:
            self.t: list[float] = []

        def on_train_batch_end(self, trainer, pl_module, outputs, batch, batch_idx) -> None:
            if device.type == "cuda":
                torch.cuda.synchronize()
            self.t.append(time.perf_counter())

    clock = Clock()
    trainer = L.Trainer(
        max_steps=steps,
        limit_val_batches=0,
        num_sanity_val_steps=0,
        logger=False,
        enable_checkpointing=False,
        enable_progress_bar=False,
        enable_model_summary=False,
        accelerator=device.type,
        devices=1,
        callbacks=[clock],
        precision=precision,
    )
    trainer.fit(model, dm)
    # t[warm - 1] is the end of the last warm-up step: the timed steps are warm … steps - 1, as in the plain loop
    return TASKS * dm.batch_per_task * (steps - warm) / (clock.t[-1] - clock.t[warm - 1])


def run(quick: bool = False) -> list[dict]:
    from srlfd.models.srlfd import MultiHeadSRLfD

    device = torch.device("cuda" if torch.cuda.is_available() else "cpu")
    threads = torch.get_num_threads()
    if device.type == "cpu":
        torch.set_num_threads(1)
    batch_per_task = 16 if quick else 64
    if device.type == "cuda":
        batch_per_task = 64
    steps, warm = (12, 3) if quick and device.type == "cpu" else (40, 5)
    if device.type == "cuda":
        steps, warm = 200, 20
    repeats = 2 if quick else 3
    train, val, from_arrays = _data(quick)
    rows: list[dict] = []
    try:
        dm = from_arrays(
            train, val, tasks=TASKS, batch_per_task=batch_per_task, steps_per_epoch=steps, seed=0
        )
        dm.setup("fit")
        pin = device.type == "cuda"
        batches = [{k: v.pin_memory() if pin else v for k, v in b.items()} for b in dm.train_dataloader()]
        base = MultiHeadSRLfD(state_dim=16, tasks=TASKS, init_seed=0)
        recipe = auto_precision(device.type)
        plain, light, fast, before = [], [], [], []

        def fresh():  # each Lightning run gets its own datamodule, seeded alike
            return from_arrays(
                train, val, tasks=TASKS, batch_per_task=batch_per_task, steps_per_epoch=steps, seed=0
            )

        for _ in range(repeats):  # alternate, so load changes on a shared machine hit every variant alike
            plain.append(_plain(copy.deepcopy(base), batches, warm, device))
            light.append(_lightning(copy.deepcopy(base), fresh(), steps, warm, device))
            fast.append(_lightning(copy.deepcopy(base), fresh(), steps, warm, device, precision=recipe))
            with mock.patch("srlfd.nn.unit_pixels", _float32_pixels):
                before.append(_lightning(copy.deepcopy(base), fresh(), steps, warm, device, precision=recipe))
        p, q, r = statistics.median(plain), statistics.median(light), statistics.median(fast)
        b = statistics.median(before)
        tag = f"{device.type}, K={TASKS}x{batch_per_task}, S=16"
        rows.append({"name": f"plain PyTorch loop fp32 samples/s ({tag})", "value": p, "unit": "samples/s"})
        rows.append(
            {
                "name": f"Lightning MultiHeadSRLfD fp32 samples/s ({tag})",
                "value": q,
                "unit": "samples/s",
                "ratio": q / p,
            }
        )
        # The recipe `srlfd fit` uses (srlfd.optim.auto_precision): bf16 autocast where the hardware has it.
        # Without native bf16 the recipe is fp32 too: say so, or a ratio of ~1 reads as a failed speed-up.
        why = (
            ""
            if recipe != "32-true"
            else "; no native bf16 on this hardware, so the recipe is fp32 and ~1 is expected"
        )
        rows.append(
            {
                "name": f"Lightning MultiHeadSRLfD {recipe} (the fit recipe) samples/s ({tag}), "
                f"ratio vs the plain fp32 loop (target >= 1.5 with native bf16{why})",
                "value": r,
                "unit": "samples/s",
                "ratio": r / p,
            }
        )

        rows.append(
            {
                "name": f"the fit recipe with the float32 pixel path (uint8 -> float32 / 255, then autocast's cast; "
                f"before srlfd.nn.unit_pixels) samples/s ({tag}), ratio vs the recipe",
                "value": b,
                "unit": "samples/s",
                "ratio": b / r,
            }
        )

        # Serving: the datamodule's loader vs gathering the same indices from the same tensors directly.
        s = dm.train_split
        n_batches = 200 if quick else 1000
        serve = from_arrays(train, val, tasks=TASKS, batch_per_task=64, steps_per_epoch=n_batches, seed=0)
        serve.setup("fit")
        t0 = time.perf_counter()
        for _ in serve.train_dataloader():
            pass
        t_dm = time.perf_counter() - t0
        gen = torch.Generator().manual_seed(0)
        t0 = time.perf_counter()
        for _ in range(n_batches):
            idx = s.pair_idx[torch.randint(0, s.pair_idx.numel(), (TASKS, 64), generator=gen)]
            _ = (s.pixels[s.prev[idx]], s.pixels[idx], s.actions[idx])
        t_direct = time.perf_counter() - t0
        rows.append(
            {
                "name": "direct tensor indexing batches/s (K=16x64 pairs)",
                "value": n_batches / t_direct,
                "unit": "batches/s",
            }
        )
        rows.append(
            {
                "name": "ReacherDemoDataModule batches/s (K=16x64 pairs)",
                "value": n_batches / t_dm,
                "unit": "batches/s",
                "ratio": t_direct / t_dm,
            }
        )
    finally:
        torch.set_num_threads(threads)
    return rows


if __name__ == "__main__":
    for row in run(quick=True):
        print(row)
