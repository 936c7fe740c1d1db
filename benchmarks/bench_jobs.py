"""Wall time of the ballistic quick reproduction with ``--jobs 1`` vs ``--jobs 2``, in the same session.

``quick=True`` (and the default) time Table 2a only (``--seeds 2 --sweep-seeds 0``: 2 SRLfD pretraining + tracker
jobs and 14 baseline jobs) so the pair fits in minutes; ``SRLFD_BENCH_FULL=1`` times the whole quick plan.
Ratio = wall(jobs 1) / wall(jobs 2): the issue's target is ≥ 1.7× on 2 cores.
"""

from __future__ import annotations

import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path


def _wall(jobs: int, folder: str, full: bool) -> float:
    args = ["--budget", "quick"] + ([] if full else ["--seeds", "2", "--sweep-seeds", "0"])
    cmd = [
        sys.executable,
        "-m",
        "srlfd.cli",
        "reproduce",
        "ballistic",
        *args,
        "--jobs",
        str(jobs),
        "--out",
        f"{folder}/runs-j{jobs}",
        "--report",
        f"{folder}/report-j{jobs}",
    ]
    t0 = time.perf_counter()
    subprocess.run(cmd, check=True, capture_output=True, env={**os.environ, "OMP_NUM_THREADS": "1"})
    return time.perf_counter() - t0


def run(quick: bool = False) -> list[dict]:
    full = os.environ.get("SRLFD_BENCH_FULL") == "1"
    with tempfile.TemporaryDirectory() as folder:
        one = _wall(1, folder, full)
        two = _wall(2, folder, full)
        tables = [
            Path(f"{folder}/report-j{j}/table2a/table.md").read_text().replace(f"runs-j{j}", "")
            for j in (1, 2)
        ]
        same = tables[0] == tables[1]
    what = "full quick plan" if full else "Table 2a, 2 seeds"
    return [
        {"name": f"reproduce ballistic quick ({what}), --jobs 1 wall", "value": one, "unit": "s"},
        {
            "name": f"reproduce ballistic quick ({what}), --jobs 2 wall",
            "value": two,
            "unit": "s",
            "ratio": one / two,
        },
        {"name": "tables identical between --jobs 1 and --jobs 2", "value": float(same), "unit": "(1 = yes)"},
    ]
