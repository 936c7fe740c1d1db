"""Optimiser helpers shared by every method and transfer learner (no method-specific code here)."""

from __future__ import annotations

from typing import Any

import torch

from srlfd.schedules import LR_SCHEDULES, WARMUP_FRACTION, WARMUP_START

__all__ = ["LR_SCHEDULES", "WARMUP_FRACTION", "WARMUP_START", "adam_with_schedule", "cosine_schedule"]


def adam_with_schedule(module: Any, params: Any, lr: float, schedule: str) -> Any:
    """Adam on ``params`` (a parameter list or parameter groups with their own ``lr``) at ``lr``, with ``schedule``.

    ``cosine`` anneals every group's rate from its peak to 0 over the trainer's total optimizer steps
    (``trainer.estimated_stepping_batches``, i.e. ``max_epochs x steps_per_epoch`` or ``max_steps``), stepping
    every iteration: the standard fix for a short budget, where a constant large rate leaves the last iterations
    bouncing around the optimum instead of settling into it. ``warmup-cosine`` first ramps every rate up over
    :data:`WARMUP_FRACTION` of the steps: Adam's first updates, taken with barely estimated second moments, are
    the ones that can switch off every ReLU of a conv encoder at a high peak rate. Returns what
    ``configure_optimizers`` returns.

    A group with a positive ``weight_decay`` makes it AdamW (decoupled decay: each step multiplies the weights by
    ``1 − lr·weight_decay``); with none, plain Adam (AdamW at 0 decay is the same update).
    """
    if schedule not in LR_SCHEDULES:
        raise ValueError(f"lr_schedule must be one of {LR_SCHEDULES}, got {schedule!r}")
    decayed = isinstance(params, list) and any(
        isinstance(g, dict) and g.get("weight_decay", 0.0) > 0 for g in params
    )
    opt = torch.optim.AdamW(params, lr=lr, weight_decay=0.0) if decayed else torch.optim.Adam(params, lr=lr)
    if schedule == "constant":
        return opt
    total = module.trainer.estimated_stepping_batches
    if not (0 < total < float("inf")):
        raise ValueError(f"lr_schedule={schedule!r} needs a finite run: set trainer max_epochs or max_steps")
    sched = cosine_schedule(opt, int(total), warmup=schedule == "warmup-cosine")
    return {"optimizer": opt, "lr_scheduler": {"scheduler": sched, "interval": "step", "frequency": 1}}


def cosine_schedule(opt: torch.optim.Optimizer, total: int, warmup: bool = False) -> Any:
    """A per-step scheduler annealing ``opt``'s rates to 0 over ``total`` steps, after a linear warm-up over
    ``max(1, round(WARMUP_FRACTION · total))`` of them when ``warmup`` (the cosine then spans the rest)."""
    if not warmup:
        return torch.optim.lr_scheduler.CosineAnnealingLR(opt, T_max=total, eta_min=0.0)
    ramp = max(1, round(WARMUP_FRACTION * total))
    return torch.optim.lr_scheduler.SequentialLR(
        opt,
        [
            torch.optim.lr_scheduler.LinearLR(
                opt, start_factor=WARMUP_START, end_factor=1.0, total_iters=ramp
            ),
            torch.optim.lr_scheduler.CosineAnnealingLR(opt, T_max=max(1, total - ramp), eta_min=0.0),
        ],
        milestones=[ramp],
    )


def native_bf16(accelerator: str = "auto") -> bool:
    """Whether ``accelerator`` runs bf16 natively: a CUDA GPU with bf16, or a CPU with AMX-BF16 / AVX512-BF16.

    Elsewhere bf16 autocast is emulated and slower than fp32, so callers fall back to ``32-true``.
    """
    if accelerator in ("auto", "gpu", "cuda") and torch.cuda.is_available():
        return bool(torch.cuda.is_bf16_supported())
    if accelerator not in ("auto", "cpu"):
        return False
    try:
        with open("/proc/cpuinfo") as f:
            flags = next((line.split(":", 1)[1].split() for line in f if line.startswith("flags")), [])
    except OSError:  # not Linux: no cheap, reliable check, so stay in fp32
        return False
    return "amx_bf16" in flags or "avx512_bf16" in flags


def auto_precision(accelerator: str = "auto") -> str:
    """``bf16-mixed`` where :func:`native_bf16`, else ``32-true`` (Lightning precision names)."""
    return "bf16-mixed" if native_bf16(accelerator) else "32-true"
