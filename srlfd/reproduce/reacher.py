"""``srlfd reproduce reacher``: the paper's §4 / Table 1 end to end — oracles → demos → methods → SAC transfer.

Every stage is a ``srlfd`` command run as a subprocess, its output a name on disk, so any stage can be re-run
alone and an interrupted reproduction resumes where it stopped:

1. oracles: ``srlfd oracle eval --oracle analytic`` checks the analytic oracle the demos use (cheap; skipped
   once its log exists);
2. demos: ``srlfd demos reacher --experiment E --tasks 16 …`` writes ``srlfd/{E}-k16-{train,val}-v0`` (only
   when some encoder below is missing; the command itself skips complete splits);
3. methods: ``srlfd fit --config configs/reacher/{method}-{E}-s{S}.yaml`` exports ``{method}-{E}-s{S}`` to the
   registry (skipped when the registry already has that name);
4. SAC: ``srlfd transfer sac --encoder … --seed N`` per (encoder, seed), ``--jobs`` at a time with one torch
   thread each (skipped when the run's ``summary.json`` says done with the budget's timesteps).

Then it prints Table 1's form (final success rate, mean ± std over seeds, clean and noisy, the paper's numbers
beside ours), and ``srlfd compare`` writes per-experiment tables, learning curves (mean line, shaded std) and
box plots under ``{runs}/report/{E}/``.

Budgets: ``quick`` (clean experiment, state size 16, SRLfD, PCA, random network and ground truth, 2 seeds, 20 000
SAC steps; SRLfD pre-trained for 3 epochs), ``paper`` (everything, 8 seeds, 100 000 SAC steps, the configs'
full training), and a hidden ``smoke`` budget (tiny everything) that tests the plumbing.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import shlex
import subprocess
import sys
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

from srlfd.errors import SrlfdError

__all__ = ["Budget", "BUDGETS", "PAPER_TABLE1", "Plan", "plan", "add_arguments", "run"]

TRAINED_METHODS = ("srlfd", "vae", "ae")  # methods whose fit takes epochs (PCA: one pass; random: none)
#: Table 1 (mean, std): (method, state size) -> {experiment: (mean, std)}
PAPER_TABLE1: dict[tuple[str, int], dict[str, tuple[float, float]]] = {
    ("srlfd", 48): {"reacher": (0.992, 0.0080), "reacher-noisy": (0.928, 0.029)},
    ("srlfd", 16): {"reacher": (0.980, 0.022), "reacher-noisy": (0.833, 0.082)},
    ("pca", 48): {"reacher": (0.908, 0.072), "reacher-noisy": (0.725, 0.10)},
    ("pca", 16): {"reacher": (0.832, 0.13), "reacher-noisy": (0.591, 0.18)},
    ("vae", 48): {"reacher": (0.749, 0.27), "reacher-noisy": (0.650, 0.13)},
    ("vae", 16): {"reacher": (0.574, 0.16), "reacher-noisy": (0.448, 0.18)},
    ("raw-pixels", 48): {"reacher": (0.365, 0.39), "reacher-noisy": (0.106, 0.063)},
    ("raw-pixels", 16): {"reacher": (0.118, 0.13), "reacher-noisy": (0.149, 0.14)},
    ("random", 48): {"reacher": (0.552, 0.21), "reacher-noisy": (0.143, 0.14)},
    ("random", 16): {"reacher": (0.239, 0.13), "reacher-noisy": (0.0863, 0.037)},
    ("ground-truth", 4): {"reacher": (0.995, 0.0054), "reacher-noisy": (0.995, 0.0054)},
}
LABELS = {"srlfd": "SRLfD", "pca": "PCA", "vae": "VAE", "ae": "AE", "raw-pixels": "raw pixels",
          "random": "random network", "ground-truth": "ground truth"}


@dataclass(frozen=True)
class Budget:
    """What one budget runs."""

    experiments: tuple[str, ...]
    """``reacher`` and/or ``reacher-noisy``."""
    sizes: tuple[int, ...]
    """State sizes S = 2 × latent_dim (the paper: 16 and 48)."""
    methods: tuple[str, ...]
    """Representation methods (registry ``{method}-{E}-s{S}``) plus ``raw-pixels``; ground truth is separate."""
    ground_truth: bool
    """Also run SAC on the ground-truth state (clean experiment only: the state has no pixels)."""
    seeds: int
    """Default number of seeds (SAC runs per configuration; the paper: 8)."""
    timesteps: int
    """SAC env steps per run."""
    eval_every: int
    """SAC evaluation period (env steps)."""
    eval_episodes: int
    """Episodes per evaluation (the paper: 50)."""
    demo_paths: tuple[int, int]
    """Demonstration paths per task (train, val); the paper: 238 + 60."""
    oracle_episodes: int
    """Episodes of the oracle check."""
    fit_args: dict[str, tuple[str, ...]] = field(default_factory=dict)
    """Extra ``srlfd fit`` arguments per method (``*`` = every method that trains)."""
    sac_args: tuple[str, ...] = ()
    """Extra ``srlfd transfer sac`` arguments."""


BUDGETS: dict[str, Budget] = {
    "smoke": Budget(("reacher",), (16,), ("random",), True, 1, 200, 100, 2, (2, 1), 5,
                    {"*": ("--trainer.max_epochs=1", "--data.init_args.steps_per_epoch=2",
                           "--trainer.limit_val_batches=2")},
                    ("--learning-starts", "50", "--batch-size", "32", "--buffer-size", "1000", "--net-arch", "32", "32")),
    "quick": Budget(("reacher",), (16,), ("srlfd", "pca", "random"), True, 2, 20_000, 2_500, 50, (238, 60), 100,
                    {"*": ("--trainer.max_epochs=3",)}),
    "paper": Budget(("reacher", "reacher-noisy"), (16, 48), ("srlfd", "pca", "vae", "random", "raw-pixels"), True, 8,
                    100_000, 5_000, 50, (238, 60), 500),
}


@dataclass
class SacJob:
    experiment: str
    method: str
    size: int
    seed: int
    encoder: str  # registry name, ground-truth or raw-pixels
    args: list[str]
    run_dir: Path


@dataclass
class Plan:
    """The commands of one reproduction, in stage order; ``stages`` entries are ``(label, argv, skip_reason)``."""

    oracle: list[tuple[str, list[str], str | None]]
    demos: list[tuple[str, list[str], str | None]]
    fits: list[tuple[str, list[str], str | None]]
    sac: list[tuple[SacJob, str | None]]


def _srlfd() -> list[str]:
    """``srlfd`` as a subprocess: this interpreter running the CLI module (works without the console script)."""
    return [sys.executable, "-m", "srlfd.cli"]


def _config_path(method: str, experiment: str, size: int) -> Path:
    import srlfd.configs

    path = Path(srlfd.configs.__file__).parent / "reacher" / f"{method}-{experiment}-s{size}.yaml"
    if not path.is_file():
        raise SrlfdError(f"no config {path}; the Reacher methods are {sorted(set(LABELS) - {'raw-pixels', 'ground-truth'})}"
                         " (configs/reacher/{method}-{experiment}-s{S}.yaml)")
    return path


def _sac_done(run_dir: Path, timesteps: int) -> bool:
    try:
        s = json.loads((run_dir / "summary.json").read_text())
    except (OSError, json.JSONDecodeError):
        return False
    return s.get("status") == "done" and int(s.get("timesteps_done", 0)) >= timesteps


def plan(budget: Budget, seeds: int, runs: Path, workers: int, extra_fit: list[str],
         registry: Path | None = None) -> Plan:
    """Every command of the reproduction with the reason each is skipped (``None`` = to run).

    Encoders are looked up, and exported, only in ``registry`` (default ``<runs>/registry``): a reproduction never
    mistakes the shipped zoo's entries (trained at another budget) for its own, and never writes into it.
    """
    registry = registry if registry is not None else runs / "registry"
    from srlfd.errors import RegistryError
    from srlfd.registry import find_entry
    from srlfd.transfer.sac import SacConfig, run_dir_for

    logs = runs / "logs"
    fits: list[tuple[str, list[str], str | None]] = []
    demos_needed: set[str] = set()
    for e in budget.experiments:
        for m in budget.methods:
            if m == "raw-pixels":
                continue
            for s in budget.sizes:
                name = f"{m}-{e}-s{s}"
                try:
                    found: str | None = f"in the registry ({find_entry(name, registry=registry).parent})"
                except RegistryError:
                    found = None
                    demos_needed.add(e)
                fit_args = [*budget.fit_args.get(m, ()), *(budget.fit_args.get("*", ()) if m in TRAINED_METHODS else ())]
                # The configs log under ./runs/pretrain; a reproduction keeps everything under its own runs root.
                fit_args.append(f"--trainer.logger.init_args.save_dir={runs / 'pretrain'}")
                fits.append((name, [*_srlfd(), "fit", "--config", str(_config_path(m, e, s)), *fit_args, *extra_fit],
                             found))
    oracle_log = logs / "oracle-analytic.log"
    oracle = [("oracle analytic", [*_srlfd(), "oracle", "eval", "--oracle", "analytic", "--experiment",
                                   budget.experiments[0], "--episodes", str(budget.oracle_episodes)],
               "checked before" if oracle_log.is_file() else (None if demos_needed else "no demos needed"))]
    train_p, val_p = budget.demo_paths
    demos = [(f"demos {e}", [*_srlfd(), "demos", "reacher", "--experiment", e, "--tasks", "16", "--train-paths",
                             str(train_p), "--val-paths", str(val_p), "--workers", str(workers), "--no-progress"],
              None if e in demos_needed else "every encoder of this experiment is in the registry")
             for e in budget.experiments]
    sac: list[tuple[SacJob, str | None]] = []
    configs: list[tuple[str, str, int, str, list[str]]] = []
    for e in budget.experiments:
        if budget.ground_truth and e == "reacher":
            configs.append((e, "ground-truth", 4, "ground-truth", []))
        for m in budget.methods:
            for s in budget.sizes:
                if m == "raw-pixels":
                    configs.append((e, m, s, "raw-pixels", ["--latent-dim", str(s // 2)]))
                else:
                    configs.append((e, m, s, f"{m}-{e}-s{s}", []))
    for e, m, s, enc, more in configs:
        for seed in range(seeds):
            args = [*_srlfd(), "transfer", "sac", "--encoder", enc, "--experiment", e, "--seed", str(seed),
                    "--timesteps", str(budget.timesteps), "--eval-every", str(budget.eval_every), "--eval-episodes",
                    str(budget.eval_episodes), "--out", str(runs), "--threads", "1", "--overwrite", *more,
                    *budget.sac_args]  # --overwrite: only runs not done with this budget's steps get here
            cfg = SacConfig(encoder=enc, experiment=e, seed=seed, out=str(runs),
                            latent_dim=s // 2 if m == "raw-pixels" else 8)
            rd = run_dir_for(cfg)
            done = "done" if _sac_done(rd, budget.timesteps) else None
            sac.append((SacJob(e, m, s, seed, enc, args, rd), done))
    return Plan(oracle, demos, fits, sac)


def _run(label: str, argv: list[str], log: Path, registry: Path) -> float:
    """Run one stage command, its output to ``log``; raise with the log's tail on failure. Returns seconds.

    ``registry`` goes first on the child's search path, so fits export there and SAC finds those encoders first.
    """
    log.parent.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    search = os.pathsep.join(p for p in (str(registry), os.environ.get("SRLFD_REGISTRY", "")) if p)
    # one thread per job: jobs run side by side
    env = dict(os.environ, OMP_NUM_THREADS="1", MKL_NUM_THREADS="1", SRLFD_REGISTRY=search)
    with log.open("w") as f:
        f.write("$ " + shlex.join(argv) + "\n")
        f.flush()
        rc = subprocess.call(argv, stdout=f, stderr=subprocess.STDOUT, env=env)
    dt = time.perf_counter() - t0
    if rc != 0:
        tail = "\n".join(log.read_text().splitlines()[-15:])
        raise SrlfdError(f"stage {label!r} failed (exit {rc}) after {dt:.0f} s; log {log}:\n{tail}")
    print(f"  {label}: done in {dt:.0f} s (log {log})", flush=True)
    return dt


def _final(run_dir: Path, last: int) -> float | None:
    try:
        s = json.loads((run_dir / "summary.json").read_text())
    except (OSError, json.JSONDecodeError):
        return None
    evals = [e["success_rate"] for e in s.get("eval", [])]
    return sum(evals[-last:]) / len(evals[-last:]) if evals else None


def _mean_std(values: list[float]) -> tuple[float, float]:
    m = sum(values) / len(values)
    sd = math.sqrt(sum((v - m) ** 2 for v in values) / (len(values) - 1)) if len(values) > 1 else 0.0
    return m, sd


def table1(jobs: list[SacJob], last: int) -> str:
    """Table 1's form: one row per (method, size), ours and the paper's per experiment (mean ± std over seeds)."""
    cells: dict[tuple[str, int], dict[str, list[float]]] = {}
    for j in jobs:
        v = _final(j.run_dir, last)
        if v is not None:
            cells.setdefault((j.method, j.size), {}).setdefault(j.experiment, []).append(v)
    exps = ("reacher", "reacher-noisy")
    head = "| SAC + | dim | " + " | ".join(f"{e} (ours) | {e} (paper)" for e in exps) + " |"
    lines = [head, "|" + "---|" * (2 + 2 * len(exps))]
    for (method, size), paper in PAPER_TABLE1.items():
        ours = cells.get((method, size), {})
        if not ours:
            continue
        row = [LABELS.get(method, method), str(size)]
        for e in exps:
            vals = ours.get(e)
            if method == "ground-truth" and e == "reacher-noisy":
                row.append("= clean (no pixels)")
            elif vals:
                m, sd = _mean_std(vals)
                row.append(f"{m:.3f} ± {sd:.3f} (n={len(vals)})")
            else:
                row.append("—")
            pm, ps = paper[e]
            row.append(f"{pm:.3g} ± {ps:.2g}")
        lines.append("| " + " | ".join(row) + " |")
    return "\n".join(lines) + "\n"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--budget", choices=("quick", "paper", "smoke"), default="quick",
                        help="quick: clean, S=16, SRLfD/PCA/random/ground truth, 2 seeds, 20k SAC steps (~1 h here); "
                             "paper: everything (days on 2 cores); smoke: tiny, tests the plumbing")
    parser.add_argument("--seeds", type=int, default=None, help="SAC seeds per configuration (default: the budget's)")
    parser.add_argument("--jobs", type=int, default=max(1, min(2, os.cpu_count() or 1)),
                        help="SAC runs (and demo workers) side by side, one thread each")
    parser.add_argument("--runs", default=None, help="runs root (default: runs/reproduce-reacher-{budget})")
    parser.add_argument("--registry", default=None,
                        help="where the reproduction's encoders are exported and looked up (default: <runs>/registry; "
                             "point it at a zoo folder to transfer existing encoders instead of training them)")
    parser.add_argument("--last", type=int, default=1, help="average the last N evaluations of each run (paper: 1)")
    parser.add_argument("--methods", nargs="+", default=None, help=argparse.SUPPRESS)
    parser.add_argument("--timesteps", type=int, default=None, help=argparse.SUPPRESS)
    parser.add_argument("--no-ground-truth", action="store_true", help=argparse.SUPPRESS)
    parser.add_argument("--fit-args", default="", help="extra `srlfd fit` arguments for every method, one string")
    parser.add_argument("--dry-run", action="store_true", help="print the plan (commands, skips) and stop")


def run(args: argparse.Namespace) -> int:
    budget = BUDGETS[args.budget]
    if args.methods:
        budget = replace(budget, methods=tuple(args.methods))
    if args.timesteps:
        budget = replace(budget, timesteps=args.timesteps, eval_every=min(budget.eval_every, args.timesteps))
    if args.no_ground_truth:
        budget = replace(budget, ground_truth=False)
    seeds = args.seeds or budget.seeds
    if seeds < 1 or args.jobs < 1:
        raise SrlfdError("--seeds and --jobs must be at least 1")
    runs = Path(args.runs or f"runs/reproduce-reacher-{args.budget}")
    registry = Path(args.registry) if args.registry else runs / "registry"
    p = plan(budget, seeds, runs, args.jobs, shlex.split(args.fit_args), registry=registry)
    logs = runs / "logs"
    stages = [("oracles", p.oracle), ("demos", p.demos), ("methods", p.fits)]
    t_start = time.perf_counter()
    for title, items in stages:
        print(f"[{title}]", flush=True)
        for label, argv, skip in items:
            if args.dry_run or skip:
                print(f"  {label}: {'skip, ' + skip if skip else 'would run'}: {shlex.join(argv)}", flush=True)
                continue
            log = logs / ("oracle-analytic.log" if title == "oracles" else f"{label.replace(' ', '-')}.log")
            _run(label, argv, log, registry)
    todo = [j for j, skip in p.sac if not skip]
    print(f"[sac] {len(p.sac)} runs, {len(p.sac) - len(todo)} done already, {len(todo)} to run, {args.jobs} at a time",
          flush=True)
    if args.dry_run:
        for j, skip in p.sac:
            print(f"  {j.run_dir}: {'skip, ' + skip if skip else 'would run'}: {shlex.join(j.args)}")
        return 0
    with ThreadPoolExecutor(max_workers=args.jobs) as pool:
        futures = [pool.submit(_run, f"sac {j.encoder} {j.experiment} seed{j.seed}", j.args,
                               logs / f"sac-{j.experiment}-{j.run_dir.parent.name}-seed{j.seed}.log", registry)
                   for j in todo]
        errors = [f.exception() for f in futures if f.exception() is not None]
    if errors:
        raise SrlfdError(f"{len(errors)} SAC runs failed; first: {errors[0]}")
    jobs = [j for j, _ in p.sac]
    table = table1(jobs, args.last)
    header = (f"Reacher transfer (Table 1 form): final success rate of the deterministic policy over "
              f"{budget.eval_episodes} episodes after {budget.timesteps} SAC steps, mean ± std over {seeds} seeds "
              f"(budget {args.budget}; last {args.last} evaluation(s))\n\n")
    out = runs / "report"
    out.mkdir(parents=True, exist_ok=True)
    (out / "table1.md").write_text(header + table)
    print("\n" + header + table, flush=True)
    _curves(budget, runs, args.last)
    print(f"wrote {out}/table1.md and per-experiment tables/curves under {out}/ "
          f"({time.perf_counter() - t_start:.0f} s)")
    return 0


def _curves(budget: Budget, runs: Path, last: int) -> None:
    """Per-experiment table, learning curves (mean, shaded std) and box plots with ``srlfd compare``."""
    from srlfd.compare import report

    for e in budget.experiments:
        paper: dict[str, Any] = {}
        for (m, s), row in PAPER_TABLE1.items():
            group = "ground-truth" if m == "ground-truth" else (f"raw-pixels-s{s}" if m == "raw-pixels" else f"{m}-{e}-s{s}")
            if (runs / "transfer" / e / group).is_dir():
                paper[group] = list(row[e])
        rundir = runs / "transfer" / e
        if rundir.is_dir():
            report(rundir, runs / "report" / e, metric="eval/success_rate", last=last, paper=paper,
                   title=f"SAC on {e}: eval/success_rate", xlabel="env steps", logy="off")
