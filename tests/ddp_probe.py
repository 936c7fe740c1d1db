"""A callback used only by tests/test_ddp.py: each rank records a fingerprint of every training batch."""

from __future__ import annotations

import hashlib
from pathlib import Path

import lightning as L
import torch


def _fingerprint(batch) -> str:
    h = hashlib.sha256()
    items = (
        batch.values()
        if isinstance(batch, dict)
        else (batch if isinstance(batch, (list, tuple)) else [batch])
    )
    for x in items:
        if isinstance(x, torch.Tensor):
            h.update(x.detach().cpu().contiguous().numpy().tobytes())
    return h.hexdigest()


class BatchProbe(L.Callback):
    """Appends ``sha256(batch)`` to ``<out_dir>/rank<R>.txt`` for every training batch, and one line
    ``<rank> <file name>`` to ``<out_dir>/writes.txt`` for every file the registry writes (so a second write of the
    same entry, which would leave the same two files, is seen)."""

    def __init__(self, out_dir: str) -> None:
        self.out_dir = Path(out_dir)

    def setup(self, trainer, pl_module, stage: str) -> None:
        import srlfd.registry as registry

        real, out_dir, rank = registry._atomic_write, self.out_dir, trainer.global_rank

        def counted(path: Path, data: bytes) -> None:
            out_dir.mkdir(parents=True, exist_ok=True)
            with (out_dir / "writes.txt").open("a") as f:
                f.write(f"{rank} {Path(path).name}\n")
            real(path, data)

        registry._atomic_write = counted

    def on_train_batch_start(self, trainer, pl_module, batch, batch_idx) -> None:
        self.out_dir.mkdir(parents=True, exist_ok=True)
        with (self.out_dir / f"rank{trainer.global_rank}.txt").open("a") as f:
            f.write(f"{trainer.world_size} {_fingerprint(batch)}\n")
