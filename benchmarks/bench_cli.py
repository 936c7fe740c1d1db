"""``srlfd --help`` and every ``srlfd … --help``: wall time of a fresh process (interpreter start-up included), the
median of a few runs, one row per command (issue 17: each under 0.5 s). Ratio = time / 0.5 s."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import time

from srlfd.cli import command_paths

TARGET_S = 0.5


def _srlfd() -> list[str]:
    exe = shutil.which("srlfd")
    return [exe] if exe else [sys.executable, "-m", "srlfd.cli"]


def time_help(command: tuple[str, ...], reps: int) -> float:
    """Median wall seconds of ``srlfd COMMAND --help`` in a new process."""
    times = []
    for _ in range(reps):
        t0 = time.perf_counter()
        subprocess.run(
            [*_srlfd(), *command, "--help"], capture_output=True, check=True, env=os.environ.copy()
        )
        times.append(time.perf_counter() - t0)
    return sorted(times)[reps // 2]


def run(quick: bool = False) -> list[dict]:
    reps = 3 if quick else 7
    rows = []
    for command in command_paths():
        seconds = time_help(command, reps)
        name = " ".join(("srlfd", *command, "--help"))
        rows.append({"name": name, "value": seconds * 1e3, "unit": "ms", "ratio": seconds / TARGET_S})
    return rows
