"""``srlfd compare RUNDIR [--out DIR]``: the parser of the comparison command; the work is
:func:`srlfd.compare.report` (whose module imports numpy only; TensorBoard's reader and matplotlib load when a
report is made)."""

from __future__ import annotations

import argparse
from pathlib import Path

from srlfd.compare import DEFAULT_METRIC, report


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "rundir", help="folder of runs (layout runs/{phase}/{experiment}/{method}-s{S}[-k{K}]/seed{N})"
    )
    parser.add_argument(
        "--metric", default=DEFAULT_METRIC, help="scalar tag to compare (e.g. eval/success_rate)"
    )
    parser.add_argument(
        "--last", type=int, default=1, help="average the last N evaluations of each run (paper: 5)"
    )
    parser.add_argument(
        "--out",
        default=None,
        help="output folder for table.md, table.csv, curves.png, boxplot.png (default: report/<RUNDIR's name>)",
    )
    parser.add_argument(
        "--scale", type=float, default=1.0, help="multiply values, e.g. 1e3 for Table 2's 10^-3 units"
    )
    parser.add_argument(
        "--unit", default=None, help="unit of the scaled values, for labels (e.g. '10^-3 m^2')"
    )
    parser.add_argument(
        "--paper",
        default=None,
        help='JSON file {"group key": value | [mean, std]} in the scaled units, shown beside ours',
    )
    parser.add_argument("--title", default=None, help="figure title")
    parser.add_argument("--xlabel", default="step", help="x-axis label of the learning curves")
    parser.add_argument("--logy", choices=("auto", "on", "off"), default="auto", help="log-scale y axis")


def run(args: argparse.Namespace) -> int:
    out = Path(args.out) if args.out else Path("report") / (Path(args.rundir).resolve().name or "compare")
    table = report(
        args.rundir,
        out,
        metric=args.metric,
        last=args.last,
        paper=args.paper,
        scale=args.scale,
        unit=args.unit,
        title=args.title,
        xlabel=args.xlabel,
        logy=args.logy,
    )
    print(table, end="")
    print(f"\nwrote table.md, table.csv, curves.png, boxplot.png to {out}")
    return 0
