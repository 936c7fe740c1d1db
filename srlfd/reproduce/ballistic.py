"""``srlfd reproduce ballistic``: the paper's §5 experiment end to end (Table 2 and Figure 4).

For each seed: pretrain recurrent SRLfD (K = 6, S_d = 4), export it to ``<out>/registry/seed<N>/``, train the
tracker on it, and run the five baselines (ground truth, Kalman, position, end-to-end, random) through
``srlfd transfer tracker``'s code. Then the K sweep {1, 2, 4, 6, 8} (S_d = 4) and the S_d sweep
{2, …, 20} (K = 6), each point a pretraining + tracker. Runs land in the shared layout::

    <out>/pretrain/ballistic/srlfd-s<S>-k<K>/seed<N>/       SRLfD pretraining (TensorBoard, best checkpoint)
    <out>/transfer/ballistic/<method>/seed<N>/              Table 2a: SRLfD and the baselines
    <out>/transfer/ballistic-sweep-k/srlfd-s4-k<K>/seed<N>/ Table 2b
    <out>/transfer/ballistic-sweep-sd/srlfd-s<S>-k6/seed<N>/ Table 2c

and the tables (mean ± std, 95 % bootstrap CI and IQM over seeds, ×10⁻³ m², paper column beside) and box plots are written by
:func:`srlfd.compare.report` under ``--report``. ``--jobs N`` runs independent jobs as N processes with one torch
thread each; every job seeds itself, so the numbers do not depend on N or on scheduling. ``--launcher local|slurm``
submits the same jobs (the ``--job I`` lines of ``--dry-run``) through submitit (:func:`srlfd.launch.launch`):
processes on this machine or a SLURM array (``--jobs`` at once), then writes the tables here. Each ``--job I`` run
leaves its summaries in ``<out>/jobs/job<I>.json``, which ``--report-only`` and the launcher gather into
``summaries.json``.

Import-light: torch and Lightning are imported inside the functions.
"""

from __future__ import annotations

import argparse
import json
import os
import time
from dataclasses import asdict
from pathlib import Path
from typing import Any

from srlfd.errors import SrlfdError
from srlfd.runs import quiet_lightning
from srlfd.transfer.tracker import BASELINES, TRACKER_BUDGETS, TrackerBudget

K_SWEEP = (1, 2, 4, 6, 8)
"""Numbers of oracles of Table 2b (S_d = 4)."""
SD_SWEEP = (2, 3, 4, 5, 6, 7, 8, 10, 12, 14, 20)
"""State sizes of Table 2c (K = 6)."""
MAIN_K, MAIN_SD = 6, 4
"""The paper's default SRLfD configuration."""
KALMAN_ALT_NAME, KALMAN_ALT_VAR = "kalman-pvar1", 1.0
"""Table 2a also shows the Kalman filter with an initial position variance of 1 m² (ours is 0 m²)."""
SCALE = 1e3
"""Tables report tracking errors in 10⁻³ m², as the paper does."""

#: paper Table 2 (×10⁻³), keyed by run group: mean, std over 10 runs
PAPER_TABLE2A: dict[str, list[float]] = {
    "ground-truth": [7.97, 1.64],
    "kalman": [8.14, 0.6],
    "position": [3000.0, 26.9],
    "end-to-end-s4": [22.4, 13.7],
    "random-s4": [130.0, 74.5],
    "srlfd-s4-k6": [17.1, 7.46],
}
PAPER_TABLE2B: dict[str, list[float]] = {
    "srlfd-s4-k1": [31.5, 19.7],
    "srlfd-s4-k2": [31.4, 16.1],
    "srlfd-s4-k4": [26.3, 16.4],
    "srlfd-s4-k6": [17.1, 7.46],
    "srlfd-s4-k8": [18.4, 16.8],
}
PAPER_TABLE2C: dict[str, list[float]] = {
    "srlfd-s2-k6": [2200.0, 175.0],
    "srlfd-s3-k6": [147.0, 60.4],
    "srlfd-s4-k6": [17.1, 7.46],
    "srlfd-s5-k6": [9.37, 4.56],
    "srlfd-s6-k6": [5.21, 1.78],
    "srlfd-s7-k6": [3.61, 1.37],
    "srlfd-s8-k6": [2.41, 0.733],
    "srlfd-s10-k6": [2.16, 0.574],
    "srlfd-s12-k6": [1.83, 0.686],
    "srlfd-s14-k6": [1.44, 0.44],
    "srlfd-s20-k6": [1.38, 0.432],
}


PretrainBudget = TrackerBudget
"""How long SRLfD pretrains: the same fields as a tracker's budget (iterations per epoch, epochs, patience, lr,
lr_schedule), validated on ``val/tracking_error``."""


PRETRAIN_BUDGETS: dict[str, PretrainBudget] = {
    # Paper: 10 000 iterations per epoch, patience 40, Adam 1e-4; max_epochs only bounds a runaway run.
    "paper": PretrainBudget(iterations_per_epoch=10_000, max_epochs=1000, patience=40, lr=1e-4),
    # 36 000 iterations at a 300x larger learning rate, annealed to 0 (the best checkpoint is exported: 3e-2 is
    # noisy early on). The cosine schedule sets the run's length, so early stopping never cuts it short: at 12 000
    # iterations the heads were still coarse and the S_d = 4 state kept only part of the horizontal velocity
    # (probe_r2_dx 0.78 vs 0.997 at 36 000; docs/notes/ballistic.md).
    "quick": PretrainBudget(
        iterations_per_epoch=500, max_epochs=72, patience=72, lr=3e-2, lr_schedule="cosine"
    ),
    # Seconds: exercises the plumbing only (tests); its numbers mean nothing.
    "smoke": PretrainBudget(iterations_per_epoch=4, max_epochs=2, patience=1, lr=1e-2),
}
DEFAULT_SEEDS = {"quick": 3, "paper": 10, "smoke": 1}
DEFAULT_SWEEP_SEEDS = {"quick": 1, "paper": 10, "smoke": 0}


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--budget",
        choices=sorted(PRETRAIN_BUDGETS),
        default="quick",
        help="quick: ~30 min for all tables on 2 idle CPU cores (Table 2a alone: --sweep-seeds 0); "
        "paper: 10 000 iterations per epoch, Adam 1e-4, patience 40 (days)",
    )
    parser.add_argument(
        "--seeds", type=int, default=None, help="seeds 0..N-1 for Table 2a (default: 3 quick, 10 paper)"
    )
    parser.add_argument(
        "--sweep-seeds",
        type=int,
        default=None,
        help="seeds of the K and S_d sweeps (default: 1 quick, 10 paper); 0 skips the sweeps",
    )
    parser.add_argument(
        "--out", default="runs", help="runs folder (pretrain/, transfer/, registry/ go under it)"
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
        "--report-only",
        action="store_true",
        help="run nothing: write the tables and plots from the runs already under --out",
    )
    from srlfd.launch import LAUNCHERS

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
    reproduce(
        args.budget,
        seeds,
        sweep_seeds,
        args.out,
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
    )
    return 0


def plan(seeds: int, sweep_seeds: int) -> list[dict[str, Any]]:
    """Every job, longest first: SRLfD pretraining + tracker jobs, then the baselines.

    The sweeps' (K = 6, S_d = 4) point is the main run of the same seed (copied, not re-run).
    """
    jobs: list[dict[str, Any]] = []
    for seed in range(seeds):
        jobs.append({"kind": "srlfd", "k": MAIN_K, "sd": MAIN_SD, "seed": seed, "experiment": "ballistic"})
    for seed in range(sweep_seeds):
        jobs += [
            {"kind": "srlfd", "k": k, "sd": MAIN_SD, "seed": seed, "experiment": "ballistic-sweep-k"}
            for k in K_SWEEP
            if k != MAIN_K
        ]
        jobs += [
            {"kind": "srlfd", "k": MAIN_K, "sd": sd, "seed": seed, "experiment": "ballistic-sweep-sd"}
            for sd in SD_SWEEP
            if sd != MAIN_SD
        ]
    jobs.sort(key=lambda j: -j["sd"])  # big states first: better packing over processes
    for seed in range(seeds):
        jobs += [
            {"kind": "baseline", "encoder": b, "seed": seed, "experiment": "ballistic"} for b in BASELINES
        ]
        # The other Kalman convention, for the record (instant): initial position variance 1 m² instead of 0.
        jobs.append(
            {
                "kind": "baseline",
                "encoder": "kalman",
                "seed": seed,
                "experiment": "ballistic",
                "name": KALMAN_ALT_NAME,
                "kalman_position_var": KALMAN_ALT_VAR,
            }
        )
    return jobs


def fit_config(n_heads: int, state_dim: int, seed: int, budget_name: str) -> dict[str, Any]:
    """The pretraining of :func:`pretrain_srlfd` as an ``srlfd fit --config`` (LightningCLI) config.

    Recorded on the card so the setup is readable in one place; ``srlfd fit --config`` on it trains the same
    model on the same data with the same budget (the card's ``command`` is what produced the weights).
    """
    from srlfd.models.registry import get_method

    budget = PRETRAIN_BUDGETS[budget_name]
    return {
        "seed_everything": seed,
        "model": {
            "class_path": get_method("srlfd", "ballistic").class_path,
            "init_args": {
                "n_heads": n_heads,
                "state_dim": state_dim,
                "lr": budget.lr,
                "lr_schedule": budget.lr_schedule,
                "experiment": "ballistic",
            },
        },
        "data": {
            "class_path": "srlfd.datamodules.ballistic.BallisticDataModule",
            "init_args": {
                "n_oracles": n_heads,
                "iterations_per_epoch": budget.iterations_per_epoch,
                "seed": seed,
                "oracle_seed": 0,
            },
        },
        "trainer": {
            "max_epochs": budget.max_epochs,
            "deterministic": True,
            "num_sanity_val_steps": 0,
            "log_every_n_steps": min(50, budget.iterations_per_epoch),
            "callbacks": [
                {
                    "class_path": "lightning.pytorch.callbacks.ModelCheckpoint",
                    "init_args": {"monitor": "val/tracking_error", "mode": "min", "filename": "best"},
                },
                {
                    "class_path": "lightning.pytorch.callbacks.EarlyStopping",
                    "init_args": {
                        "monitor": "val/tracking_error",
                        "mode": "min",
                        "patience": budget.patience,
                    },
                },
                {"class_path": "srlfd.callbacks.ExportEncoder", "init_args": {"budget": budget_name}},
            ],
        },
    }


def pretrain_srlfd(
    n_heads: int,
    state_dim: int,
    seed: int,
    budget_name: str,
    out: str | Path,
    registry: str | Path,
    command: str | None = None,
) -> dict[str, Any]:
    """Fit recurrent SRLfD and export its phi as ``srlfd-ballistic-s<S>-k<K>`` into ``registry``.

    ``command`` (the ``srlfd reproduce ballistic …`` line that runs this job) is written on the card, with the
    job's :func:`fit_config`.
    """
    import shutil

    import lightning as L
    from lightning.pytorch.callbacks import EarlyStopping, ModelCheckpoint

    from srlfd.callbacks import ExportEncoder
    from srlfd.datamodules.ballistic import BallisticDataModule
    from srlfd.models.registry import get_method
    from srlfd.runs import make_logger, run_dir

    budget = PRETRAIN_BUDGETS[budget_name]
    t0 = time.perf_counter()
    path = run_dir(out, "pretrain", "ballistic", "srlfd", state_dim, n_heads, seed)
    if path.exists():
        shutil.rmtree(path)  # one run per folder, so re-runs give the same events and checkpoint
    L.seed_everything(seed, workers=True, verbose=False)
    data = BallisticDataModule(n_oracles=n_heads, iterations_per_epoch=budget.iterations_per_epoch, seed=seed)
    method: Any = get_method("srlfd", "ballistic").cls  # RecurrentSRLfD (its own arguments)
    model = method(n_heads=n_heads, state_dim=state_dim, lr=budget.lr, lr_schedule=budget.lr_schedule)
    logger = make_logger(
        out,
        "pretrain",
        "ballistic",
        "srlfd",
        state_dim,
        n_heads,
        seed,
        {"budget": budget_name, **asdict(budget), "dataset_id": data.dataset_id},
    )
    export = ExportEncoder(registry=str(registry), overwrite=True, budget=budget_name)
    trainer = L.Trainer(
        max_epochs=budget.max_epochs,
        accelerator="cpu",
        devices=1,
        logger=logger,
        callbacks=[
            ModelCheckpoint(dirpath=path / "checkpoints", filename="best", monitor=model.monitor, mode="min"),
            EarlyStopping(model.monitor, patience=budget.patience, mode="min"),
            export,
        ],
        enable_progress_bar=False,
        enable_model_summary=False,
        num_sanity_val_steps=0,
        log_every_n_steps=min(50, budget.iterations_per_epoch),
        deterministic=True,
    )
    trainer.fit(model, datamodule=data)
    import yaml

    from srlfd.registry import update_card

    # This job runs in a spawned worker, whose sys.argv is not the user's command: record the real one.
    update_card(
        model.export_name(),
        {
            "command": command or f"srlfd reproduce ballistic --budget {budget_name}",
            "config": yaml.safe_dump(fit_config(n_heads, state_dim, seed, budget_name), sort_keys=False),
            "seed": seed,
        },
        registry=registry,
    )
    best = trainer.checkpoint_callback.best_model_score  # type: ignore[union-attr]
    return {
        "phase": "pretrain",
        "name": model.export_name(),
        "seed": seed,
        "k": n_heads,
        "state_dim": state_dim,
        "val_tracking_error_best": float(best) if best is not None else None,
        "epochs": trainer.current_epoch,
        "duration_s": time.perf_counter() - t0,
        "run_dir": str(path),
        "card": str(export.exported_path),
    }


RANDOM_NAME = "random-ballistic-s{state_dim}"
"""Registry name of the random-network baseline's phi (exported by :func:`export_random_baseline`)."""


def export_random_baseline(
    state_dim: int, seed: int, registry: str | Path, command: str, budget_name: str
) -> str:
    """Save the random-network baseline's phi — exactly the module ``srlfd transfer tracker --encoder random``
    builds for this seed (:class:`~srlfd.nn.LinearRecurrentEncoder`, weights ~ N(0, 0.02), biases 0, seeded by
    ``seed``) — to ``registry`` as ``random-ballistic-s<S>``; returns the name."""
    from srlfd.nn import LinearRecurrentEncoder
    from srlfd.registry import save_encoder

    name = RANDOM_NAME.format(state_dim=state_dim)
    phi = LinearRecurrentEncoder(state_dim, init_std=0.02, seed=seed)
    save_encoder(
        phi,
        name,
        {
            "method": "random",
            "experiment": "ballistic",
            "dataset_id": None,
            "budget": budget_name,
            "seed": seed,
            "metrics": {},
            "quality": {},
            "command": command,
            "config": f"LinearRecurrentEncoder(state_dim={state_dim}, init_std=0.02, seed={seed}); no training",
            "note": "the paper's random-network baseline: untrained phi, weights ~ N(0, 0.02), biases 0",
        },
        registry=registry,
        overwrite=True,
    )
    return name


def _record_transfer(name: str, tracker: dict[str, Any], registry: Path, command: str) -> None:
    """Write the tracker's measured error on the encoder's card (``transfer.tracker``)."""
    from srlfd.registry import update_card

    update_card(
        name,
        {
            "transfer": {
                "tracker": {
                    "tracking_error": tracker["tracking_error"],
                    "tracking_error_x1e3": tracker["tracking_error"] * SCALE,
                    "tracking_error_best": tracker["tracking_error_best"],
                    "seeds": [tracker["seed"]],
                    "budget": tracker["budget"],
                    "metric": tracker["metric"],
                    "command": command,
                }
            }
        },
        registry=registry,
    )


def run_job(
    job: dict[str, Any], budget_name: str, out: str, kalman_position_var: float, command: str | None = None
) -> list[dict[str, Any]]:
    """One job (a process-pool task): returns the summaries it produced.

    ``command`` is the ``srlfd reproduce ballistic …`` line being run; it goes on every card this job writes.
    """
    import torch

    from srlfd.transfer.tracker import train_tracker

    torch.set_num_threads(1)  # one thread per job: same numbers whatever --jobs is, and no oversubscription
    quiet_lightning()
    command = command or f"srlfd reproduce ballistic --budget {budget_name}"
    tracker_budget = TRACKER_BUDGETS[budget_name]
    seed = job["seed"]
    registry = Path(out) / "registry" / f"seed{seed}"
    if job["kind"] == "baseline":
        res = train_tracker(
            job["encoder"],
            seed=seed,
            budget=tracker_budget,
            budget_name=budget_name,
            state_dim=MAIN_SD,
            kalman_position_var=job.get("kalman_position_var", kalman_position_var),
            out=out,
            experiment=job["experiment"],
            name=job.get("name"),
        )
        if job["encoder"] == "random":  # ship the random phi too, with the error its tracker reached
            name = export_random_baseline(MAIN_SD, seed, registry, command, budget_name)
            _record_transfer(name, res, registry, command)
        return [res]
    pre = pretrain_srlfd(job["k"], job["sd"], seed, budget_name, out, registry, command)
    print(
        f"pretrained {pre['name']} seed {seed}: val tracking error "
        f"{pre['val_tracking_error_best'] * SCALE:.4g} ×10⁻³ in {pre['duration_s']:.0f} s",
        flush=True,
    )
    tracker = train_tracker(
        pre["name"],
        seed=seed,
        budget=tracker_budget,
        budget_name=budget_name,
        registry=str(registry),
        out=out,
        experiment=job["experiment"],
        hparams={"pretrain_val_tracking_error": pre["val_tracking_error_best"]},
    )
    _record_transfer(pre["name"], tracker, registry, command)
    tracker["pretrain"] = pre
    return [pre, tracker]


def _execute(
    jobs: list[dict[str, Any]],
    budget_name: str,
    out: str,
    n_jobs: int,
    kalman_position_var: float,
    command: str | None = None,
) -> list[dict[str, Any]]:
    results: list[dict[str, Any]] = []
    t0 = time.perf_counter()

    def done(i: int, res: list[dict[str, Any]]) -> None:
        results.extend(res)
        last = res[-1]
        print(
            f"[{i + 1}/{len(jobs)} {time.perf_counter() - t0:6.1f} s] {last.get('run_dir')}: "
            f"tracking error {last['tracking_error'] * SCALE:.4g} ×10⁻³",
            flush=True,
        )

    if n_jobs == 1:
        for i, job in enumerate(jobs):
            done(i, run_job(job, budget_name, out, kalman_position_var, command))
        return results
    import multiprocessing as mp
    from concurrent.futures import ProcessPoolExecutor, as_completed

    # spawn: fresh interpreters, no forked torch/OpenMP state; each worker is reused for many jobs.
    with ProcessPoolExecutor(max_workers=n_jobs, mp_context=mp.get_context("spawn")) as pool:
        futures = [pool.submit(run_job, job, budget_name, out, kalman_position_var, command) for job in jobs]
        for n, fut in enumerate(as_completed(futures)):
            done(n, fut.result())
    return results


def _copy_main_point(out: Path, sweep_seeds: int) -> None:
    """Put the main (K = 6, S_d = 4) runs into both sweep folders, so each sweep table has all its rows."""
    import shutil

    for seed in range(sweep_seeds):
        src = out / "transfer" / "ballistic" / f"srlfd-s{MAIN_SD}-k{MAIN_K}" / f"seed{seed}"
        for exp in ("ballistic-sweep-k", "ballistic-sweep-sd"):
            dst = out / "transfer" / exp / f"srlfd-s{MAIN_SD}-k{MAIN_K}" / f"seed{seed}"
            if dst.exists():
                shutil.rmtree(dst)
            shutil.copytree(src, dst)


def reproduce_command(
    budget_name: str, seeds: int, sweep_seeds: int, kalman_position_var: float = 0.0
) -> str:
    """The ``srlfd reproduce ballistic`` line that gives these runs (``--jobs``, ``--out`` do not change them)."""
    cmd = f"srlfd reproduce ballistic --budget {budget_name} --seeds {seeds} --sweep-seeds {sweep_seeds}"
    return cmd + (f" --kalman-position-var {kalman_position_var:g}" if kalman_position_var else "")


def _describe(job: dict[str, Any]) -> str:
    if job["kind"] == "srlfd":
        return (
            f"{job['experiment']}: SRLfD S_d={job['sd']} K={job['k']} seed {job['seed']} (pretrain + tracker)"
        )
    return f"{job['experiment']}: {job.get('name', job['encoder'])} seed {job['seed']}"


JOB_SUMMARY = "jobs/job{i}.json"
"""Where ``--job I`` writes the summaries of its runs, under ``--out``."""


def _write_job_summary(
    out: Path, i: int, command: str, job: dict[str, Any], res: list[dict[str, Any]]
) -> None:
    path = out / JOB_SUMMARY.format(i=i)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(".tmp")
    tmp.write_text(json.dumps({"command": command, "job": job, "runs": res}, indent=2) + "\n")
    tmp.replace(path)


def _gather_job_summaries(out: Path, jobs: list[dict[str, Any]], command: str) -> list[dict[str, Any]]:
    """The runs recorded by ``--job I`` for this plan (same command and job), in plan order; others ignored."""
    results: list[dict[str, Any]] = []
    for i, job in enumerate(jobs):
        path = out / JOB_SUMMARY.format(i=i)
        try:
            rec = json.loads(path.read_text())
        except (FileNotFoundError, json.JSONDecodeError):
            continue
        if rec.get("command") == command and rec.get("job") == job:
            results.extend(rec.get("runs", []))
    return results


def _launch(
    jobs: list[dict[str, Any]],
    command: str,
    out: Path,
    launcher: str,
    folder: Path,
    parallel: int,
    timeout_min: int,
    slurm: dict[str, Any] | None,
) -> list[dict[str, Any]]:
    """Every ``--job I`` line through submitit (:func:`srlfd.launch.launch`); the runs they recorded."""
    import shlex

    from srlfd.launch import launch, python_command

    args = shlex.split(command)[1:]  # drop "srlfd": the jobs run `python -m srlfd.cli` of this interpreter
    commands = [python_command(*args, "--out", str(out), "--job", str(i)) for i in range(len(jobs))]
    for i in range(len(jobs)):  # no stale record of an earlier run may stand in for a job of this one
        (out / JOB_SUMMARY.format(i=i)).unlink(missing_ok=True)
    launch(
        commands,
        folder,
        launcher,
        parallel=parallel,
        name="srlfd-ballistic",
        timeout_min=timeout_min,
        env={"OMP_NUM_THREADS": "1"},
        slurm=slurm,
    )
    return _gather_job_summaries(out, jobs, command)


def reproduce(
    budget_name: str,
    seeds: int,
    sweep_seeds: int,
    out: str | Path = "runs",
    report: str | Path = "report/ballistic",
    n_jobs: int = 1,
    kalman_position_var: float = 0.0,
    dry_run: bool = False,
    only_job: int | None = None,
    report_only: bool = False,
    launcher: str | None = None,
    launch_folder: str | Path | None = None,
    timeout_min: int = 24 * 60,
    slurm: dict[str, Any] | None = None,
) -> dict[str, str]:
    """Run every job, then write and print the three tables; returns table name -> markdown.

    ``dry_run`` prints the plan as independent commands (``--job I`` each, then ``--report-only``) for a cluster
    scheduler; ``only_job`` runs one of them; ``report_only`` only writes the tables from existing runs.
    ``launcher`` (``local`` or ``slurm``) submits the ``--job I`` commands through submitit, ``n_jobs`` at once,
    with its files under ``launch_folder`` (default ``<out>/launch/ballistic``), instead of a process pool.

    Every encoder is exported to ``<out>/registry/seed<N>/`` with the command, its config and the error its
    tracker reached on the card (``transfer.tracker``); ``srlfd zoo`` entries are copies of seed 0's.
    """
    from srlfd.compare import report as compare_report

    if budget_name not in PRETRAIN_BUDGETS:
        raise SrlfdError(
            f"unknown budget {budget_name!r}; choose one of {', '.join(sorted(PRETRAIN_BUDGETS))}"
        )
    sweep_seeds = min(sweep_seeds, seeds)  # the sweeps reuse the main (6, 4) runs of their seeds
    out = Path(out)
    report = Path(report)
    jobs = plan(seeds, sweep_seeds)
    command = reproduce_command(budget_name, seeds, sweep_seeds, kalman_position_var)
    if dry_run:
        for i, job in enumerate(jobs):
            print(f"{command} --out {out} --job {i}   # {_describe(job)}")
        print(f"{command} --out {out} --report {report} --report-only   # after every job: tables and plots")
        return {}
    if only_job is not None:
        if not 0 <= only_job < len(jobs):
            raise SrlfdError(f"--job must be in [0, {len(jobs)}) for this plan; `--dry-run` lists the jobs")
        res = run_job(jobs[only_job], budget_name, str(out), kalman_position_var, command)
        _write_job_summary(out, only_job, command, jobs[only_job], res)
        return {}
    where = f"submitit {launcher} jobs" if launcher else f"process{'es' if n_jobs > 1 else ''}"
    print(
        f"srlfd reproduce ballistic: budget {budget_name}, {seeds} seeds (sweeps: {sweep_seeds}), "
        f"{len(jobs)} jobs on {n_jobs} {where}",
        flush=True,
    )
    t0 = time.perf_counter()
    if report_only:
        results = _gather_job_summaries(out, jobs, command)
    elif launcher:
        folder = Path(launch_folder) if launch_folder else out / "launch" / "ballistic"
        results = _launch(jobs, command, out, launcher, folder, n_jobs, timeout_min, slurm)
    else:
        results = _execute(jobs, budget_name, str(out), n_jobs, kalman_position_var, command)
    duration = time.perf_counter() - t0
    if sweep_seeds:
        _copy_main_point(out, sweep_seeds)
    tables: dict[str, str] = {}
    specs = [("table2a", "ballistic", PAPER_TABLE2A, "Table 2a: SRLfD (K = 6, S_d = 4) and the baselines")]
    if sweep_seeds:
        specs += [
            ("table2b", "ballistic-sweep-k", PAPER_TABLE2B, "Table 2b: SRLfD S_d = 4, number of oracles K"),
            ("table2c", "ballistic-sweep-sd", PAPER_TABLE2C, "Table 2c: SRLfD K = 6, state size S_d"),
        ]
    for key, exp, paper, title in specs:
        tables[key] = compare_report(
            out / "transfer" / exp,
            report / key,
            metric="val/tracking_error",
            last=5,
            paper=paper,
            scale=SCALE,
            unit="10⁻³ m²",
            title=title,
        )
        print(f"\n## {title} (tracking error ×10⁻³ m² over seeds: mean ± std, 95 % CI, IQM)\n\n{tables[key]}")
    report.mkdir(parents=True, exist_ok=True)
    (report / "summaries.json").write_text(
        json.dumps(
            {
                "budget": budget_name,
                "seeds": seeds,
                "sweep_seeds": sweep_seeds,
                "jobs": n_jobs,
                "launcher": launcher,
                "duration_s": duration,
                "runs": results,
            },
            indent=2,
        )
        + "\n"
    )
    print(
        f"\nall runs: {duration:.0f} s wall on {n_jobs} process(es); tables and box plots in {report}/; "
        f"tensorboard --logdir {out}"
    )
    return tables
