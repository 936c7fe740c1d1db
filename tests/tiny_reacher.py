"""Tiny Reacher demonstrations for fits in tests: 2 tasks, 2 steps per epoch, small batches."""

from __future__ import annotations

from typing import Any

from srlfd.datamodules.reacher import ReacherDemoDataModule


def tiny_datamodule(demos: tuple[Any, Any], mode: str) -> ReacherDemoDataModule:
    """A datamodule over ``demos`` (train, val :func:`~srlfd.datamodules.reacher.synthetic_demos` of 2 tasks) in
    the config's data ``mode``: 4 transitions per task, 2 steps per epoch."""
    return ReacherDemoDataModule.from_arrays(
        *demos,
        dataset="synthetic/reacher-k2-train-v0",
        tasks=2,
        mode=mode,
        batch_per_task=4,
        image_batch_size=24,
        val_batch_size=16,
        steps_per_epoch=2,
    )
