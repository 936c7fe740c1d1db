"""``srlfd reproduce ballistic``: its command line. The work is :func:`srlfd.reproduce.ballistic.reproduce`,
imported when the command runs, so that ``--help`` needs neither torch nor Lightning."""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

from srlfd.ballistic_budgets import (
    DEFAULT_SEEDS,
    DEFAULT_SWEEP_SEEDS,
    DEFAULT_WIDE_SEEDS,
    PRETRAIN_BUDGETS,
    WIDE_HIDDEN,
)
from srlfd.errors import SrlfdError
from srlfd.launch import LAUNCHERS


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--budget",
        choices=sorted(PRETRAIN_BUDGETS),
        default="quick",
        help="quick: every table at short schedules (srlfd.ballistic_budgets; ~2.5 h on 2 CPU cores, ~4 h of CPU; "
        "re-run the same command to resume); "
        "paper: 10 000 iterations per epoch, Adam 1e-4, patience 40 (days)",
    )
    parser.add_argument(
        "--seeds", type=int, default=None, help="seeds 0..N-1 for Table 2a (default: 10, the paper's)"
    )
    parser.add_argument(
        "--sweep-seeds",
        type=int,
        default=None,
        help="seeds of the K and S_d sweeps (default: 3 quick, 10 paper); 0 skips the sweeps",
    )
    parser.add_argument(
        "--wide-seeds",
        type=int,
        default=None,
        help=f"seeds of Table 2a-wide, the same rows with {WIDE_HIDDEN}-unit trackers (default: 3 quick, 10 "
        "paper); 0 skips it",
    )
    parser.add_argument(
        "--out",
        default=None,
        help="runs folder (pretrain/, transfer/, registry/ go under it) (default: runs; with --report-only, "
        "--budget quick and no finished job in runs yet: results/ballistic-quick, the committed run)",
    )
    parser.add_argument("--report", default="report/ballistic", help="tables and box plots go here")
    parser.add_argument(
        "--jobs",
        type=int,
        default=max(1, min(2, os.cpu_count() or 1)),
        help="independent runs as this many processes, one torch thread each (the tables do not "
        "depend on it)",
    )
    parser.add_argument(
        "--kalman-position-var",
        type=float,
        default=0.0,
        help="Kalman filter's initial position variance (0 = the paper's equations)",
    )
    parser.add_argument(
        "--dry-run",
        action="store_true",
        help="print one command per independent job (then the report command) and stop: hand them "
        "to a SLURM array or a Ray cluster",
    )
    parser.add_argument(
        "--job",
        type=int,
        default=None,
        metavar="I",
        help="run only job I of the plan (what --dry-run prints), no tables",
    )
    parser.add_argument(
        "--restart",
        action="store_true",
        help="run every job again, ignoring the jobs an interrupted or earlier run of the same command recorded "
        "under --out (by default those are skipped)",
    )
    parser.add_argument(
        "--report-only",
        action="store_true",
        help="run nothing: write the tables and plots from the runs already under --out",
    )
    parser.add_argument(
        "--launcher",
        choices=LAUNCHERS,
        default=None,
        help="submit the --job I commands through submitit instead of a process pool: local (processes on "
        "this machine) or slurm (a SLURM array, --jobs tasks at once); then write the tables",
    )
    parser.add_argument(
        "--launch-folder",
        default=None,
        help="submitit's folder (job pickles, one log per job); default <out>/launch/ballistic",
    )
    parser.add_argument(
        "--timeout-min", type=int, default=24 * 60, help="--launcher: wall-clock limit of one job (minutes)"
    )
    parser.add_argument(
        "--slurm",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="--launcher slurm: a submitit SLURM parameter without its slurm_ prefix, e.g. partition=cpu, "
        "account=abc, qos=normal (repeat the flag for several)",
    )


def run(args: argparse.Namespace) -> int:
    seeds = DEFAULT_SEEDS[args.budget] if args.seeds is None else args.seeds
    sweep_seeds = DEFAULT_SWEEP_SEEDS[args.budget] if args.sweep_seeds is None else args.sweep_seeds
    if seeds <= 0:
        raise SrlfdError(f"--seeds must be positive, got {seeds}")
    if sweep_seeds < 0:
        raise SrlfdError(f"--sweep-seeds must be non-negative, got {sweep_seeds}")
    wide_seeds = DEFAULT_WIDE_SEEDS[args.budget] if args.wide_seeds is None else args.wide_seeds
    if wide_seeds < 0:
        raise SrlfdError(f"--wide-seeds must be non-negative, got {wide_seeds}")
    if args.jobs <= 0:
        raise SrlfdError(f"--jobs must be positive, got {args.jobs}")
    if args.kalman_position_var < 0:
        raise SrlfdError(f"--kalman-position-var must be non-negative, got {args.kalman_position_var}")
    if args.launcher and (args.dry_run or args.job is not None or args.report_only):
        raise SrlfdError(
            "--launcher runs the whole plan: it does not go with --dry-run, --job or --report-only"
        )
    slurm: dict[str, str] = {}
    for item in args.slurm:
        key, eq, value = item.partition("=")
        if not eq or not key:
            raise SrlfdError(f"--slurm takes KEY=VALUE (e.g. partition=cpu), got {item!r}")
        slurm[key.removeprefix("slurm_")] = value
    from srlfd.reproduce.ballistic import COMMITTED_OUT, reproduce

    out = args.out
    if out is None:
        out = "runs"
        if (
            args.report_only
            and args.budget == "quick"
            and not any(Path(out).glob("jobs/job*.json"))
            and any(Path(COMMITTED_OUT).glob("jobs/job*.json"))
        ):
            print(
                f"no finished job in {out}/jobs yet: reporting the committed quick run in {COMMITTED_OUT} "
                "(pass --out to choose)",
                file=sys.stderr,
            )
            out = COMMITTED_OUT
    reproduce(
        args.budget,
        seeds,
        sweep_seeds,
        out,
        args.report,
        args.jobs,
        args.kalman_position_var,
        dry_run=args.dry_run,
        only_job=args.job,
        report_only=args.report_only,
        launcher=args.launcher,
        launch_folder=args.launch_folder,
        timeout_min=args.timeout_min,
        slurm=slurm,
        wide_seeds=wide_seeds,
        restart=args.restart,
    )
    return 0
