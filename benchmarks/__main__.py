"""Run the benchmarks and print one table: ``python -m benchmarks [topic ...] [--quick] [--json FILE]``."""

from __future__ import annotations

import argparse
import importlib
import json
import pkgutil
import sys
import time
from pathlib import Path

import benchmarks


def topics() -> list[str]:
    return sorted(
        m.name[len("bench_") :]
        for m in pkgutil.iter_modules(benchmarks.__path__)
        if m.name.startswith("bench_")
    )


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m benchmarks", description=__doc__)
    parser.add_argument("topics", nargs="*", help=f"subset to run (default: all of {', '.join(topics())})")
    parser.add_argument("--quick", action="store_true", help="fewer repetitions (noisier)")
    parser.add_argument("--json", type=Path, default=None, help="also write every row to this JSON file")
    args = parser.parse_args(argv)
    chosen = args.topics or topics()
    unknown = sorted(set(chosen) - set(topics()))
    if unknown:
        parser.error(f"unknown topics {unknown}; available: {topics()}")
    rows = []
    for topic in chosen:
        t0 = time.perf_counter()
        module = importlib.import_module(f"benchmarks.bench_{topic}")
        for row in module.run(quick=args.quick):
            rows.append({"topic": topic, **row})
            ratio = f"  ratio {row['ratio']:.3f}" if row.get("ratio") is not None else ""
            print(f"[{topic}] {row['name']}: {row['value']:.4g} {row.get('unit', '')}{ratio}", flush=True)
        print(f"[{topic}] done in {time.perf_counter() - t0:.1f} s", flush=True)
    if args.json:
        args.json.write_text(json.dumps(rows, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
