"""``srlfd demos reacher | info``: the parser of the demonstration commands; the work is in :mod:`srlfd.demos`
(whose module imports numpy only; Minari, pybullet and the oracles load when a command runs)."""

from __future__ import annotations

import argparse
import json
import os

from srlfd import demos
from srlfd._subcommands import HelpFormatter, print_table
from srlfd.runs import invocation


def add_arguments(parser: argparse.ArgumentParser) -> None:
    sub = parser.add_subparsers(dest="action", required=True, metavar="ACTION")
    r = sub.add_parser(
        "reacher",
        help="generate the Reacher demonstrations (train + val Minari datasets)",
        description="Generate the Reacher demonstrations: K oracle policies (one per goal) rendered to 64x64 frames, "
        "written as two Minari datasets (train, val) under $MINARI_DATASETS_PATH (default ~/.minari/datasets). "
        "Ids: srlfd/{experiment}-k{K}-{train,val}-v0 for the paper's size of the analytic oracle; other sizes add "
        "-p{T}v{V}, other oracles their name (srlfd/reacher-k16-sac-train-v0). "
        "The paper's size (16 tasks, 238 + 60 paths) takes ~5 min per experiment on one core (measured: 4.6 min, noisy).",
        formatter_class=HelpFormatter,
    )
    r.add_argument(
        "--experiment",
        default="reacher",
        choices=list(demos.EXPERIMENTS),
        help="reacher: clean frames; reacher-noisy: pixel noise and a moving distractor",
    )
    r.add_argument("--tasks", type=int, default=16, help="number of tasks K (goals)")
    r.add_argument("--train-paths", type=int, default=238, help="paths per task, training split")
    r.add_argument("--val-paths", type=int, default=60, help="paths per task, validation split")
    r.add_argument(
        "--oracle",
        default="analytic",
        help="analytic | analytic:POLE (closed-loop pole in [0, 1), default 0.5; 0.8 saturates less) | sac | a registry name of a SAC oracle",
    )
    r.add_argument("--workers", type=int, default=1, help="parallel processes")
    r.add_argument("--seed", type=int, default=0, help="seeds the goals and every path")
    r.add_argument("--image-size", type=int, default=64, help="observation side in pixels")
    r.add_argument("--registry", default=None, help="registry folder holding the SAC oracle")
    r.add_argument("--overwrite", action="store_true", help="replace existing datasets")
    r.add_argument("--no-progress", action="store_true", help="no progress bar")
    sub.add_parser(
        "list",
        help="list the demonstration datasets under $MINARI_DATASETS_PATH (id, oracle, sizes)",
        description="One row per split: id, experiment, split, oracle, tasks, paths per task, episodes, steps, "
        "size on disk (MB).",
    )
    info = sub.add_parser("info", help="print a demonstration dataset's metadata as JSON")
    info.add_argument("dataset", help="e.g. srlfd/reacher-k16-train-v0 or srlfd/reacher-k16-p2v1-val-v0")


def run(args: argparse.Namespace) -> int:
    if args.action == "info":
        print(json.dumps(demos.dataset_info(args.dataset), indent=2))
        return 0
    if args.action == "list":
        rows = demos.list_datasets()
        if not rows:
            where = os.environ.get("MINARI_DATASETS_PATH", "~/.minari/datasets")
            print(f"no demonstration datasets under {where}; create them with `{demos.demo_command()}`")
            return 0
        print_table(list(demos.LIST_COLUMNS), [[str(r[c]) for c in demos.LIST_COLUMNS] for r in rows])
        return 0
    ids = demos.generate_demos(
        args.experiment,
        args.tasks,
        args.train_paths,
        args.val_paths,
        oracle=args.oracle,
        workers=args.workers,
        seed=args.seed,
        overwrite=args.overwrite,
        image_size=args.image_size,
        registry=args.registry,
        progress=not args.no_progress,
        command=invocation(),
    )
    for did in ids:
        print(did)
    return 0
