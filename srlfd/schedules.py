"""Names and constants of the learning-rate schedules (no torch import, so ``--help`` and the CLI's argument
parsers can offer them as choices; :mod:`srlfd.optim` builds them)."""

from __future__ import annotations

__all__ = ["LR_SCHEDULES", "WARMUP_FRACTION", "WARMUP_START"]

LR_SCHEDULES = ("constant", "cosine", "warmup-cosine")
"""Learning-rate schedules: ``constant`` (the paper), ``cosine`` (decay to 0 over the run, per step) or
``warmup-cosine`` (a linear warm-up over the first :data:`WARMUP_FRACTION` of the steps, then the cosine)."""

WARMUP_FRACTION = 0.05
"""Share of a ``warmup-cosine`` run's optimizer steps spent ramping every rate linearly from
:data:`WARMUP_START` × its peak up to the peak (300 of a 6 000-step fit)."""

WARMUP_START = 0.01
"""Where a warm-up starts, as a fraction of the peak rate (``LinearLR`` needs a positive start)."""
