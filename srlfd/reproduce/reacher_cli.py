"""``srlfd reproduce reacher``: its command line. The work is :func:`srlfd.reproduce.reacher.reproduce`, imported
when the command runs, so that ``--help`` needs neither torch nor Lightning."""

from __future__ import annotations

import argparse
import os
import shlex
import sys
from dataclasses import replace
from pathlib import Path

from srlfd.budgets import REACHER_BUDGETS, ReacherBudget, steps_tag
from srlfd.demos import oracle_slug
from srlfd.errors import SrlfdError

__all__ = ["add_arguments", "default_budget", "folder_tag", "run", "resolve_budget"]

DEFAULT_BUDGET = "quick"
"""The budget a run without ``--budget`` gets."""
REPORT_FALLBACK = "zoo"
"""The budget ``--report-only`` without ``--budget`` reports when the default budget has no results yet: the one
whose results are committed (the README's Table 1 and the cards)."""


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--budget",
        choices=tuple(REACHER_BUDGETS),
        default=None,
        help="quick: clean, S=16, SRLfD/PCA/random/ground truth, 2 seeds, 20k SAC steps; zoo: what "
        "the shipped cards carry (both experiments, 5 seeds; many hours on 2 cores, resumable); "
        "paper: everything, 8 seeds, 100k steps (days); smoke: tiny, tests the plumbing (default: quick; with "
        f"--report-only and no quick results yet, {REPORT_FALLBACK}: the committed Table 1)",
    )
    parser.add_argument(
        "--seeds", type=int, default=None, help="SAC seeds per configuration (default: the budget's)"
    )
    parser.add_argument(
        "--jobs",
        type=int,
        default=max(1, min(2, os.cpu_count() or 1)),
        help="fits and SAC runs (and demo workers) side by side, one thread each",
    )
    parser.add_argument(
        "--runs",
        default=None,
        help="runs root (default: runs/reproduce-reacher-{budget}); two invocations on one --runs share its jobs "
        "(each claims a job before it starts; the other skips it)",
    )
    parser.add_argument(
        "--results",
        default=None,
        help="where each finished run's summary is copied, to commit; runs found there are skipped "
        "(default: results/reacher-{budget})",
    )
    parser.add_argument(
        "--registry",
        default=None,
        help="where the reproduction's encoders are exported and looked up (default: <runs>/registry)",
    )
    parser.add_argument(
        "--report-only",
        action="store_true",
        help="run nothing: rebuild Table 1, the curves and the cards' transfer fields from --results",
    )
    parser.add_argument(
        "--cards",
        nargs="*",
        default=None,
        help="registry folders whose cards get the transfer results (matched by sha256; default: "
        "the reproduction's registry, and the shipped zoo for --budget zoo; shipped cards only take results "
        "of the zoo budget's own SAC: its step count and default settings)",
    )
    parser.add_argument(
        "--ship",
        action="store_true",
        help="maintainers: copy the reproduction's Reacher encoders into the shipped zoo folder "
        "(replacing entries of the same name), then write their transfer results",
    )
    parser.add_argument(
        "--last", type=int, default=1, help="average the last N evaluations of each run (paper: 1)"
    )
    parser.add_argument(
        "--methods",
        nargs="+",
        default=None,
        metavar="METHOD",
        help="run only these methods of the budget, e.g. `--methods srlfd pca`; "
        "ground truth runs unless --no-ground-truth (default: every method of the budget)",
    )
    parser.add_argument(
        "--sizes",
        nargs="+",
        type=int,
        default=None,
        metavar="S",
        help="run only these state sizes of the budget, e.g. `--methods ae --sizes 48` or `--methods raw-pixels "
        "--sizes 16` (raw pixels: φ's latent is half the size); ground truth has no size and is not narrowed "
        "(default: every size of the budget)",
    )
    parser.add_argument(
        "--experiments",
        nargs="+",
        default=None,
        metavar="E",
        help="run only these experiments of the budget, e.g. `--experiments reacher` (the clean images); "
        "ground truth belongs to the clean one (default: every experiment of the budget)",
    )
    parser.add_argument(
        "--timesteps",
        type=int,
        default=None,
        help="SAC steps per run (default: the budget's); runs of another length get folders of their own: "
        "--runs and --results default to …-{budget}-{N}k, e.g. results/reacher-zoo-40k for `--budget zoo "
        "--timesteps 40000`",
    )
    parser.add_argument("--no-ground-truth", action="store_true", help="skip the ground-truth SAC runs")
    parser.add_argument(
        "--fit-args", default="", help="extra `srlfd fit` arguments for every method, one string"
    )
    parser.add_argument(
        "--sac-args",
        default="",
        help="extra `srlfd transfer sac` arguments for every SAC run, one string, e.g. the authors' update "
        "schedule `--sac-args '--train-freq 100 --gradient-steps 64'`; runs with other SAC settings are other "
        "runs, so they need their own --results and --runs (refused without both)",
    )
    parser.add_argument(
        "--oracle",
        default=None,
        help="fit every encoder with its method's recipe on this oracle's demonstrations alone: analytic, "
        "analytic:POLE or sac (datasets of its own, srlfd/reacher-k16-sac-train-v0); refits every encoder (the "
        "shipped ones are not reused) and defaults --runs and --results to …-{budget}-{oracle}. Default: each "
        "encoder's zoo recipe (srlfd.budgets.REACHER_PRETRAIN_ENTRIES: the analytic oracle's demonstrations, "
        "except where an entry names others)",
    )
    parser.add_argument("--dry-run", action="store_true", help="print the plan (commands, skips) and stop")


def resolve_budget(
    name: str,
    methods: list[str] | None,
    timesteps: int | None,
    ground_truth: bool = True,
    sac_args: list[str] | None = None,
    oracle: str | None = None,
    sizes: list[int] | None = None,
    experiments: list[str] | None = None,
) -> ReacherBudget:
    """Budget ``name`` narrowed to ``methods``, state ``sizes`` and ``experiments`` (``None``: all of them), with
    ``timesteps`` SAC steps per run (``None``: the budget's), without ground truth unless ``ground_truth``, and
    ``sac_args`` after the budget's own ``srlfd transfer sac`` arguments, its encoders fitted on ``oracle``'s
    demonstrations. Raises on a method, size or experiment the budget lacks."""
    budget = REACHER_BUDGETS[name]
    if methods:
        known = sorted({c[0] for c in (*budget.sac, *budget.fit_only)})
        unknown = sorted(set(methods) - set(known))
        if unknown:
            raise SrlfdError(
                f"--methods: {', '.join(unknown)} not in the {name} budget; choose from {', '.join(known)}"
            )
        budget = replace(
            budget,
            sac=tuple(c for c in budget.sac if c[0] in methods),
            fit_only=tuple(c for c in budget.fit_only if c[0] in methods),
        )
    if sizes:
        # Raw pixels have a size (φ's latent is S/2 per frame); ground truth is not in ``sac``.
        known_sizes = sorted({c[1] for c in (*budget.sac, *budget.fit_only)})
        unknown_sizes = sorted(set(sizes) - set(known_sizes))
        if unknown_sizes:
            raise SrlfdError(
                f"--sizes: {', '.join(map(str, unknown_sizes))} not among the state sizes of these methods in the "
                f"{name} budget; choose from {', '.join(map(str, known_sizes))}"
            )
        budget = replace(
            budget,
            sac=tuple(c for c in budget.sac if c[1] in sizes),
            fit_only=tuple(c for c in budget.fit_only if c[1] in sizes),
        )
    if experiments:
        unknown_experiments = sorted(set(experiments) - set(budget.experiments))
        if unknown_experiments:
            raise SrlfdError(
                f"--experiments: {', '.join(unknown_experiments)} not in the {name} budget; choose from "
                f"{', '.join(budget.experiments)}"
            )
        budget = replace(budget, experiments=tuple(e for e in budget.experiments if e in experiments))
    if timesteps is not None and timesteps < 1:
        raise SrlfdError(f"--timesteps must be at least 1, got {timesteps}")
    if timesteps:
        budget = replace(budget, timesteps=timesteps, eval_every=min(budget.eval_every, timesteps))
    if not ground_truth:
        budget = replace(budget, ground_truth=False)
    if sac_args:
        budget = replace(budget, sac_args=(*budget.sac_args, *sac_args))
    if oracle != budget.oracle:
        budget = replace(budget, oracle=oracle)
    return budget


def folder_tag(budget: str, timesteps: int, oracle: str | None = None) -> str:
    """The name the default ``--runs`` / ``--results`` folders end in: the budget, then the SAC length when it
    is not the budget's (``zoo-40k``), then the oracle when one is named (``zoo-sac``, ``zoo-analytic``), so runs
    of another length or on other demonstrations never land among (and overwrite) the budget's own results."""
    tag = budget
    if timesteps != REACHER_BUDGETS[budget].timesteps:
        tag += f"-{steps_tag(timesteps)}"
    return tag if oracle is None else f"{tag}-{oracle_slug(oracle) or 'analytic'}"


def _has_results(folder: Path) -> bool:
    return any(folder.glob("*/*/seed*.json"))


def _default_results(budget: str, args: argparse.Namespace) -> Path:
    """The default ``--results`` folder of ``budget`` at ``args``' SAC length and oracle."""
    timesteps = args.timesteps or REACHER_BUDGETS[budget].timesteps
    return Path(f"results/reacher-{folder_tag(budget, timesteps, args.oracle)}")


def default_budget(args: argparse.Namespace) -> str:
    """``--budget``, or the default when it is not given: :data:`DEFAULT_BUDGET`, except that ``--report-only``
    (with no ``--results``) on a checkout holding no results of it reports :data:`REPORT_FALLBACK`'s committed
    results instead, saying so on stderr, rather than failing on a fresh clone."""
    if args.budget is not None:
        return args.budget
    if args.report_only and not args.results:
        default, fallback = (_default_results(b, args) for b in (DEFAULT_BUDGET, REPORT_FALLBACK))
        if not _has_results(default) and _has_results(fallback):
            print(
                f"no {DEFAULT_BUDGET} results in {default} yet: reporting the committed {REPORT_FALLBACK} results "
                f"in {fallback} (pass --budget to choose)",
                file=sys.stderr,
            )
            return REPORT_FALLBACK
    return DEFAULT_BUDGET


def run(args: argparse.Namespace) -> int:
    args.budget = default_budget(args)
    budget = resolve_budget(
        args.budget,
        args.methods,
        args.timesteps,
        not args.no_ground_truth,
        shlex.split(args.sac_args),
        args.oracle,
        args.sizes,
        args.experiments,
    )
    seeds = args.seeds or budget.seeds
    if seeds < 1 or args.jobs < 1:
        raise SrlfdError("--seeds and --jobs must be at least 1")
    tag = folder_tag(args.budget, budget.timesteps, args.oracle)
    if args.sac_args and not (args.results and args.runs):
        raise SrlfdError(
            "--sac-args changes how SAC learns, so its runs must not mix with the budget's: give them their own "
            f"--results and --runs (e.g. --results results/reacher-{tag}-mine --runs runs/reacher-{tag}-mine)"
        )
    runs = Path(args.runs or f"runs/reproduce-reacher-{tag}")
    from srlfd.reproduce.reacher import reproduce  # torch, Lightning: only once the command runs

    return reproduce(
        budget,
        args.budget,
        seeds=seeds,
        jobs=args.jobs,
        runs=runs,
        results=Path(args.results or f"results/reacher-{tag}"),
        registry=Path(args.registry) if args.registry else runs / "registry",
        cards=[Path(c) for c in args.cards] if args.cards is not None else None,
        report_only=args.report_only,
        ship=args.ship,
        last=args.last,
        fit_args=shlex.split(args.fit_args),
        dry_run=args.dry_run,
    )
