"""``load_encoder`` latency, cold in a fresh process (``import torch`` excluded) and warm, for each encoder kind.

The cold figure is what a user pays in a new script after ``import torch``: importing srlfd's registry, reading the
card, hashing and reading the weights, rebuilding and freezing the module. Ratio = cold / warm.
"""

from __future__ import annotations

import os
import subprocess
import sys
import tempfile
import textwrap
import time

CHILD = textwrap.dedent(
    """
    import sys, time
    import torch  # excluded from the timing
    t0 = time.perf_counter()
    import srlfd
    enc = srlfd.load_encoder(sys.argv[1])
    print(time.perf_counter() - t0)
    """
)


def _entries(folder: str) -> list[str]:
    import torch

    from srlfd.nn import ConvEncoder, LinearRecurrentEncoder
    from srlfd.registry import save_encoder

    torch.manual_seed(0)
    save_encoder(
        ConvEncoder(24), "srlfd-reacher-s48", {"method": "srlfd", "experiment": "reacher"}, registry=folder
    )
    save_encoder(
        LinearRecurrentEncoder(4),
        "srlfd-ballistic-s4-k6",
        {"method": "srlfd", "experiment": "ballistic"},
        registry=folder,
    )
    return ["srlfd-reacher-s48", "srlfd-ballistic-s4-k6"]


def run(quick: bool = False) -> list[dict]:
    from srlfd.registry import load_encoder

    reps = 3 if quick else 7
    rows = []
    with tempfile.TemporaryDirectory() as folder:
        env = {**os.environ, "SRLFD_REGISTRY": folder}
        for name in _entries(folder):
            cold = sorted(
                float(
                    subprocess.run(
                        [sys.executable, "-c", CHILD, name],
                        env=env,
                        capture_output=True,
                        text=True,
                        check=True,
                    ).stdout.strip()
                )
                for _ in range(reps)
            )[reps // 2]
            load_encoder(name, registry=folder)  # warm the page cache and imports
            t0 = time.perf_counter()
            for _ in range(reps * 10):
                load_encoder(name, registry=folder)
            warm = (time.perf_counter() - t0) / (reps * 10)
            rows.append({"name": f"load_encoder cold ({name})", "value": cold * 1e3, "unit": "ms"})
            rows.append(
                {
                    "name": f"load_encoder warm ({name})",
                    "value": warm * 1e3,
                    "unit": "ms",
                    "ratio": cold / warm,
                }
            )
    return rows
