"""Demonstration generation and loading rates, side by side in one run.

``python -m benchmarks demos [--quick]``. In a temporary ``$MINARI_DATASETS_PATH``: generation frames/s with 1
and 2 worker processes (oracle + env + lossless Minari/HDF5 writes) against the bare env's own pixel steps/s, and
the load rate of :func:`srlfd.demos.load_demos` (frames/s from disk). If the full-size clean dataset
(``srlfd/reacher-k16-{train,val}-v0``, made with ``srlfd demos reacher --workers 2``) exists under the user's
``$MINARI_DATASETS_PATH``, its disk size, in-memory size, load rate and recorded generation time are reported too.
"""

from __future__ import annotations

import os
import tempfile
import time
from pathlib import Path


def _dir_size(path: Path) -> int:
    return sum(f.stat().st_size for f in path.rglob("*") if f.is_file())


def _full_rows() -> list[dict]:
    from srlfd import demos

    rows = []
    for split in demos.SPLITS:
        did = demos.dataset_id("reacher", 16, split)
        path = demos._dataset_dir(did)
        if not (path / "data").is_dir():
            rows.append(
                {
                    "name": f"{did} not generated (run: {demos.demo_command(workers=2)})",
                    "value": 0.0,
                    "unit": "",
                }
            )
            continue
        t0 = time.perf_counter()
        arrays = demos.load_demos(did)
        load_s = time.perf_counter() - t0
        meta = arrays.metadata
        rows += [
            {"name": f"{did}: frames", "value": float(len(arrays)), "unit": "frames"},
            {"name": f"{did}: paths", "value": float(arrays.n_paths), "unit": "paths"},
            {"name": f"{did}: disk size", "value": _dir_size(path) / 2**20, "unit": "MiB"},
            {"name": f"{did}: memory as DemoArrays", "value": arrays.nbytes / 2**20, "unit": "MiB"},
            {"name": f"{did}: load rate", "value": len(arrays) / load_s, "unit": "frames/s"},
            {
                "name": f"{did}: generation time (recorded)",
                "value": float(meta["generation_seconds"]),
                "unit": "s",
            },
            {
                "name": f"{did}: generation rate (recorded)",
                "value": float(meta["frames_per_second"]),
                "unit": "frames/s",
            },
            {"name": f"{did}: oracle success rate", "value": float(meta["success_rate"]), "unit": ""},
        ]
        del arrays
    return rows


def run(quick: bool = False) -> list[dict]:
    from benchmarks.bench_reacher_env import _env_rate
    from srlfd import demos

    tasks, paths = (4, 6) if quick else (8, 16)
    env_rate = _env_rate(1000 if quick else 4000)
    rows = [{"name": "bare env pixel steps/s (random actions)", "value": env_rate, "unit": "steps/s"}]
    old = os.environ.get("MINARI_DATASETS_PATH")
    full = _full_rows()  # read the user's datasets before pointing Minari at the temp dir
    try:
        with tempfile.TemporaryDirectory() as tmp:
            rates = {}
            for workers in (1, 2):
                os.environ["MINARI_DATASETS_PATH"] = str(Path(tmp) / f"w{workers}")
                t0 = time.perf_counter()
                (did,) = demos.generate_demos("reacher", tasks, paths, 0, workers=workers, seed=0)
                seconds = time.perf_counter() - t0
                t0 = time.perf_counter()
                arrays = demos.load_demos(did)
                load_s = time.perf_counter() - t0
                rates[workers] = len(arrays) / seconds
                rows.append(
                    {
                        "name": f"generation, {workers} worker(s), K={tasks} x {paths} paths "
                        f"({len(arrays)} frames, incl. process start-up)",
                        "value": rates[workers],
                        "unit": "frames/s",
                        "ratio": rates[workers] / env_rate,
                    }
                )
                if workers == 1:
                    rows.append(
                        {
                            "name": f"load_demos from disk ({len(arrays)} frames)",
                            "value": len(arrays) / load_s,
                            "unit": "frames/s",
                        }
                    )
            rows.append(
                {"name": "generation speed-up, 2 vs 1 workers", "value": rates[2] / rates[1], "unit": "x"}
            )
    finally:
        if old is None:
            os.environ.pop("MINARI_DATASETS_PATH", None)
        else:
            os.environ["MINARI_DATASETS_PATH"] = old
    return rows + full
