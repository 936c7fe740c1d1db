"""``srlfd reproduce ballistic``: the paper's §5 experiment end to end (Table 2, Figure 4), over 10 seeds.

Runs, every one the same as its lone ``srlfd fit`` / ``srlfd transfer tracker`` run (:mod:`srlfd.ensemble`: one
Lightning run trains the seeds and same-shaped configurations of a row as one vectorised model):

* SRLfD pretraining (K = 6, S_d = 4) for Table 2a's seeds, the K sweep {1, 2, 4, 6, 8} (S_d = 4) and the S_d sweep
  {2, …, 20} (K = 6) for the sweep seeds, each exported to ``<out>/registry/seed<N>/``;
* the tracker psi_new on every SRLfD encoder and the five baselines (ground truth, Kalman, position, end-to-end,
  random), with the paper's 32 hidden units (Table 2a) and with 128 (Table 2a-wide, ``--wide-seeds``).

Runs land in the shared layout::

    <out>/pretrain/ballistic/srlfd-s<S>-k<K>/seed<N>/        SRLfD pretraining (TensorBoard: val/tracking_error)
    <out>/transfer/ballistic/<method>/seed<N>/               Table 2a: SRLfD and the baselines
    <out>/transfer/ballistic-wide/<method>/seed<N>/          Table 2a-wide: the same with 128 hidden units
    <out>/transfer/ballistic-sweep-k/srlfd-s4-k<K>/seed<N>/  Table 2b
    <out>/transfer/ballistic-sweep-sd/srlfd-s<S>-k6/seed<N>/ Table 2c

and the tables (mean ± std, 95 % bootstrap CI and IQM over seeds, ×10⁻³ m², paper column beside), the paper's
orderings with the bootstrap interval of each difference and a verdict (:func:`orderings`), and box plots go under
``--report``. The plan is two phases of independent jobs (phase 1: pretraining and the baselines' trackers;
phase 2: the trackers on the phase-1 encoders); ``--jobs N`` runs a phase's jobs as N processes with one torch
thread each. Every member seeds itself, so the numbers depend neither on N nor on scheduling. ``--launcher
local|slurm`` submits the same jobs (the ``--job I`` lines of ``--dry-run``) through submitit
(:func:`srlfd.launch.launch`), one phase after the other. Each ``--job I`` run leaves its summaries in
``<out>/jobs/job<I>.json``, which ``--report-only`` and the launcher gather into ``summaries.json``.

The command line is :mod:`srlfd.reproduce.ballistic_cli` (import-light); this module imports torch and Lightning.
"""

from __future__ import annotations

import json
import math
import multiprocessing as mp
import shlex
import shutil
import time
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import asdict
from pathlib import Path
from typing import Any

import numpy as np
import torch
import yaml

from srlfd.ballistic_budgets import DEFAULT_WIDE_SEEDS, PRETRAIN_BUDGETS, TRACKER_BUDGETS, WIDE_HIDDEN
from srlfd.callbacks import export_module
from srlfd.compare import load_runs
from srlfd.compare import report as compare_report
from srlfd.datamodules.ballistic import BallisticDataModule
from srlfd.ensemble import (
    EnsembleSRLfD,
    EnsembleTracker,
    PretrainEnsembleData,
    PretrainMember,
    TrackerEnsembleData,
    TrackerMember,
    fit_ensemble,
)
from srlfd.errors import SrlfdError
from srlfd.launch import launch, python_command
from srlfd.models.registry import get_method
from srlfd.nn import LinearRecurrentEncoder
from srlfd.registry import save_encoder, update_card
from srlfd.runs import make_logger, quiet_lightning, run_dir
from srlfd.stats import bootstrap_diff, bootstrap_mean, verdict
from srlfd.transfer.tracker import build_tracker, method_spec, tracker_params, train_tracker, write_summary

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

BASELINE_TRACKERS = ("ground-truth", "position", "random", "end-to-end")
"""The baselines that train a tracker (Kalman needs none)."""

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


def _plan_pretrain(seeds: int, sweep_seeds: int) -> list[list[dict[str, Any]]]:
    """The pretraining members, grouped into ensembles: one group per batch shape (K' = min(K, 6)), the S_d sweep
    split in two by state size (zero padding a 2-state model to 20 would cost it the 20-state model's matmuls)."""
    main = [{"seed": s, "k": MAIN_K, "sd": MAIN_SD} for s in range(seeds)]
    k6 = main + [
        {"seed": s, "k": k, "sd": MAIN_SD}
        for s in range(sweep_seeds)
        for k in K_SWEEP
        if k >= MAIN_K and k != MAIN_K
    ]
    groups = [k6]
    for k in K_SWEEP:
        if k < MAIN_K:
            groups.append([{"seed": s, "k": k, "sd": MAIN_SD} for s in range(sweep_seeds)])
    small = [sd for sd in SD_SWEEP if sd != MAIN_SD and sd <= 8]
    large = [sd for sd in SD_SWEEP if sd != MAIN_SD and sd > 8]
    for sizes in (small, large):
        groups.append([{"seed": s, "k": MAIN_K, "sd": sd} for s in range(sweep_seeds) for sd in sizes])
    return [g for g in groups if g]


def plan(seeds: int, sweep_seeds: int, wide_seeds: int = 0) -> list[list[dict[str, Any]]]:
    """The jobs, in two phases (a phase's jobs are independent; phase 2 reads phase 1's encoders).

    A job is ``{"kind": "pretrain" | "trackers" | "kalman", "members": [...]}``; a ``pretrain`` or ``trackers``
    job is one ensemble run (:mod:`srlfd.ensemble`). The sweeps' (K = 6, S_d = 4) point is the main run of the same
    seed (copied into the sweep tables, not re-run).
    """
    phase1: list[dict[str, Any]] = [
        {"kind": "pretrain", "members": g} for g in _plan_pretrain(seeds, sweep_seeds)
    ]
    for experiment, n, hidden in (("ballistic", seeds, 32), ("ballistic-wide", wide_seeds, WIDE_HIDDEN)):
        # two ensembles per width (the state-only baselines; those with a phi), so two processes share the work
        for kinds in (BASELINE_TRACKERS[:2], BASELINE_TRACKERS[2:]):
            members = [
                {"encoder": b, "seed": s, "experiment": experiment, "hidden": hidden}
                for b in kinds
                for s in range(n)
            ]
            if members:
                phase1.append({"kind": "trackers", "hidden": hidden, "members": members})
    kalman = []
    for experiment, n in (("ballistic", seeds), ("ballistic-wide", wide_seeds)):
        for s in range(n):
            kalman.append({"seed": s, "experiment": experiment, "name": None, "kalman_position_var": None})
            # The other convention, for the record: initial position variance 1 m² instead of 0.
            kalman.append(
                {
                    "seed": s,
                    "experiment": experiment,
                    "name": KALMAN_ALT_NAME,
                    "kalman_position_var": KALMAN_ALT_VAR,
                }
            )
    phase1.append({"kind": "kalman", "members": kalman})
    phase2: list[dict[str, Any]] = []
    main = [
        {"encoder": _srlfd_name(MAIN_K, MAIN_SD), "seed": s, "experiment": "ballistic"} for s in range(seeds)
    ]
    sweep_k = [
        {"encoder": _srlfd_name(k, MAIN_SD), "seed": s, "experiment": "ballistic-sweep-k"}
        for s in range(sweep_seeds)
        for k in K_SWEEP
        if k != MAIN_K
    ]
    phase2.append({"kind": "trackers", "hidden": 32, "members": [m | {"hidden": 32} for m in main + sweep_k]})
    sd_members = [
        {"encoder": _srlfd_name(MAIN_K, sd), "seed": s, "experiment": "ballistic-sweep-sd", "hidden": 32}
        for s in range(sweep_seeds)
        for sd in SD_SWEEP
        if sd != MAIN_SD
    ]
    if sd_members:
        phase2.append({"kind": "trackers", "hidden": 32, "members": sd_members})
    if wide_seeds:
        wide = [
            {
                "encoder": _srlfd_name(MAIN_K, MAIN_SD),
                "seed": s,
                "experiment": "ballistic-wide",
                "hidden": WIDE_HIDDEN,
            }
            for s in range(wide_seeds)
        ]
        phase2.append({"kind": "trackers", "hidden": WIDE_HIDDEN, "members": wide})
    return [sorted(phase1, key=_cost, reverse=True), sorted(phase2, key=_cost, reverse=True)]


def _cost(job: dict[str, Any]) -> float:
    """Rough relative cost of a job (to start the longest first)."""
    if job["kind"] == "kalman":
        return 0.0
    return len(job["members"]) * (job.get("hidden", 32) / 32) ** 0.8


def _srlfd_name(k: int, sd: int) -> str:
    return f"srlfd-ballistic-s{sd}-k{k}"


PROGRESS_EVERY_S = 60.0
"""Seconds between two progress lines of a running job (its first epoch always prints one)."""


def _progress(label: str, max_epochs: int, every_s: float = PROGRESS_EVERY_S) -> Any:
    """An ensemble epoch hook printing ``[label] epoch e/E, a/M members training, t s`` at most every ``every_s``
    seconds: a job trains for minutes, and the pool's own line comes only when it ends."""
    t0 = time.perf_counter()
    last = [-math.inf]

    def hook(module: Any, errors: list[float]) -> None:
        now = time.perf_counter() - t0
        if now - last[0] < every_s and module.current_epoch > 0:
            return
        last[0] = now
        active = sum(module.book.active)
        print(
            f"[{label}] epoch {module.current_epoch + 1}/{max_epochs}, {active}/{len(errors)} members "
            f"training, {now:.0f} s",
            flush=True,
        )

    return hook


def _log_epochs(loggers: list[Any], iterations_per_epoch: int) -> Any:
    """An ensemble epoch hook writing each active member's ``val/tracking_error`` to its own TensorBoard run."""

    def hook(module: Any, errors: list[float]) -> None:
        step = (module.current_epoch + 1) * iterations_per_epoch - 1
        for m, err in enumerate(errors):
            if module.book.epochs[m] == module.current_epoch + 1:  # recorded this epoch: still active
                loggers[m].log_metrics({"val/tracking_error": err}, step=step)

    return hook


def _pretrain_job(
    job: dict[str, Any], budget_name: str, out: Path, command: str, label: str = "pretraining"
) -> list[dict[str, Any]]:
    """One pretraining ensemble: train, export every member's best weights with its card, log its curve."""

    budget = PRETRAIN_BUDGETS[budget_name]
    t0 = time.perf_counter()
    members = [PretrainMember(m["seed"], m["k"], m["sd"]) for m in job["members"]]
    loggers = []
    for mb in members:
        path = run_dir(out, "pretrain", "ballistic", "srlfd", mb.state_dim, mb.tasks, mb.seed)
        if path.exists():
            shutil.rmtree(path)  # one run per folder, so re-runs give the same events
        data = BallisticDataModule(tasks=mb.tasks, iterations_per_epoch=1, seed=mb.seed)
        params = {
            "budget": budget_name,
            **asdict(budget),
            "dataset_id": data.dataset_id,
            "ensemble": len(members),
        }
        loggers.append(
            make_logger(out, "pretrain", "ballistic", "srlfd", mb.state_dim, mb.tasks, mb.seed, params)
        )
    model = EnsembleSRLfD(members, lr=budget.lr, lr_schedule=budget.lr_schedule, patience=budget.patience)
    model.epoch_hooks += [
        _log_epochs(loggers, budget.iterations_per_epoch),
        _progress(label, budget.max_epochs),
    ]
    trainer = fit_ensemble(
        model, PretrainEnsembleData(members, budget.iterations_per_epoch), budget.max_epochs
    )
    model.load_best()
    duration = time.perf_counter() - t0
    results = []
    for m, mb in enumerate(members):
        loggers[m].finalize("success")
        lone = model.member_model(m)
        data = BallisticDataModule(tasks=mb.tasks, iterations_per_epoch=1, seed=mb.seed)
        metrics = lone.evaluate(data.val_dataloader())
        name = _srlfd_name(mb.tasks, mb.state_dim)
        registry = out / "registry" / f"seed{mb.seed}"
        card = export_module(
            lone,
            name=name,
            registry=str(registry),
            overwrite=True,
            metrics=metrics,
            budget=budget_name,
            config=yaml.safe_dump(fit_config(mb.tasks, mb.state_dim, mb.seed, budget_name), sort_keys=False),
            extra={
                "command": command,
                "seed": mb.seed,
                "dataset_id": data.dataset_id,
                "oracles_v0_alpha_deg": data.oracle_table(),
                "dataset": data.dataset_description(),
                "epochs": model.book.epochs[m],
                "best_epoch": model.book.best_epoch[m],
                "global_step": trainer.global_step,
                "precision": "32-true",
                "fit_wall_s": round(duration, 1),
                "checkpoint": None,
                "ensemble": {
                    "members": len(members),
                    "note": "trained in one vectorised run with the other members (srlfd.ensemble); the weights "
                    "are those of the lone run of this seed (tests/test_ensemble.py)",
                },
            },
        )
        results.append(
            {
                "phase": "pretrain",
                "name": name,
                "seed": mb.seed,
                "k": mb.tasks,
                "state_dim": mb.state_dim,
                "val_tracking_error_best": model.book.best[m],
                "epochs": model.book.epochs[m],
                "duration_s": duration,
                "run_dir": str(
                    run_dir(out, "pretrain", "ballistic", "srlfd", mb.state_dim, mb.tasks, mb.seed)
                ),
                "card": str(card),
            }
        )
    return results


def _tracker_job(
    job: dict[str, Any], budget_name: str, out: Path, command: str, label: str = "trackers"
) -> list[dict[str, Any]]:
    """One tracker ensemble: every member's curve in its own run folder, its ``summary.json``, and the result on
    its encoder's card (SRLfD encoders; the random baseline's phi is exported with it)."""

    budget = TRACKER_BUDGETS[budget_name]
    t0 = time.perf_counter()
    members = []
    for spec in job["members"]:
        encoder, seed = spec["encoder"], spec["seed"]
        registry = out / "registry" / f"seed{seed}"
        reg = None if encoder in BASELINE_TRACKERS else str(registry)
        module, card = build_tracker(
            encoder, seed, budget, state_dim=MAIN_SD, hidden=spec["hidden"], registry=reg
        )
        kind = encoder if encoder in ("ground-truth", "position", "end-to-end") else "frozen"
        states = module.states
        members.append(TrackerMember(kind, seed, module, getattr(states, "encoder", None), key=(spec, card)))
    model = EnsembleTracker(members, budget.lr, budget.lr_schedule, budget.patience)
    loggers, paths, params_of = [], [], []
    for mb in model.members:
        spec, card = mb.key
        method, spec_dim, spec_k = method_spec(spec["encoder"], MAIN_SD, card)
        path = run_dir(out, "transfer", spec["experiment"], method, spec_dim, spec_k, mb.seed)
        if path.exists():
            shutil.rmtree(path)
        s_dim = int(mb.tracker.state_mean.shape[0])
        hp = {"pretrain_name": spec["encoder"]} if card else {}
        params = tracker_params(spec["encoder"], budget_name, budget, s_dim, spec["hidden"], hparams=hp)
        params["ensemble"] = len(members)
        paths.append(path)
        params_of.append(params)
        loggers.append(
            make_logger(out, "transfer", spec["experiment"], method, spec_dim, spec_k, mb.seed, params)
        )
    model.epoch_hooks += [
        _log_epochs(loggers, budget.iterations_per_epoch),
        _progress(label, budget.max_epochs),
    ]
    data = TrackerEnsembleData(
        [mb.seed for mb in model.members], budget.iterations_per_epoch, budget.train_law
    )
    fit_ensemble(model, data, budget.max_epochs)
    duration = time.perf_counter() - t0
    results = []
    for m, mb in enumerate(model.members):
        spec, card = mb.key
        loggers[m].finalize("success")
        summary = write_summary(
            paths[m], mb.seed, params_of[m], model.book.history[m], model.book.epochs[m], duration, card
        )
        if spec["hidden"] == 32 and spec["experiment"] != "ballistic-wide":
            registry = out / "registry" / f"seed{mb.seed}"
            if spec["encoder"] == "random":  # ship the random phi too, with the error its tracker reached
                _record_transfer(
                    export_random_baseline(MAIN_SD, mb.seed, registry, command, budget_name),
                    summary,
                    registry,
                    command,
                )
            elif card is not None:
                _record_transfer(spec["encoder"], summary, registry, command)
        results.append(summary)
    return results


def _kalman_job(
    job: dict[str, Any], budget_name: str, out: Path, kalman_position_var: float
) -> list[dict[str, Any]]:

    results = []
    for spec in job["members"]:
        var = spec["kalman_position_var"]
        results.append(
            train_tracker(
                "kalman",
                seed=spec["seed"],
                budget=TRACKER_BUDGETS[budget_name],
                budget_name=budget_name,
                kalman_position_var=kalman_position_var if var is None else var,
                out=out,
                experiment=spec["experiment"],
                name=spec["name"],
            )
        )
    return results


def run_job(
    job: dict[str, Any],
    budget_name: str,
    out: str,
    kalman_position_var: float,
    command: str | None = None,
    label: str | None = None,
) -> list[dict[str, Any]]:
    """One job (a process-pool task): returns the summaries it produced.

    ``command`` is the ``srlfd reproduce ballistic …`` line being run; it goes on every card this job writes.
    ``label`` (e.g. ``job 3``) starts the job's progress lines.
    """

    torch.set_num_threads(1)  # one thread per job: same numbers whatever --jobs is, and no oversubscription
    quiet_lightning()
    command = command or f"srlfd reproduce ballistic --budget {budget_name}"
    if job["kind"] == "pretrain":
        res = _pretrain_job(job, budget_name, Path(out), command, label or "pretraining")
        for r in res:
            print(
                f"pretrained {r['name']} seed {r['seed']}: val tracking error "
                f"{r['val_tracking_error_best'] * SCALE:.4g} ×10⁻³",
                flush=True,
            )
        return res
    if job["kind"] == "trackers":
        return _tracker_job(job, budget_name, Path(out), command, label or "trackers")
    return _kalman_job(job, budget_name, Path(out), kalman_position_var)


def _execute(
    jobs: list[dict[str, Any]],
    budget_name: str,
    out: str,
    n_jobs: int,
    kalman_position_var: float,
    command: str,
    first: int = 0,
    restart: bool = False,
) -> list[dict[str, Any]]:
    """Run independent jobs, ``n_jobs`` processes at once; ``first`` numbers them in the whole plan.

    Each finished job records its runs in ``<out>/jobs/job<I>.json`` (with the command, the job and the budget's
    numbers); a later call skips a job whose record matches (an interrupted reproduction resumes where it
    stopped) unless ``restart``. Returns the runs in plan order, whatever order the jobs finished in."""

    runs: dict[int, list[dict[str, Any]]] = {}
    todo: list[int] = []
    for i, job in enumerate(jobs):
        rec = None if restart else _job_record(Path(out), first + i, command, job, budget_name)
        if rec is None:
            todo.append(i)
        else:
            runs[i] = rec
            print(
                f"[job {first + i}] {_describe(job)}: skip, done before ({Path(out) / JOB_SUMMARY.format(i=first + i)})"
            )
    t0 = time.perf_counter()

    def done(i: int, res: list[dict[str, Any]]) -> None:
        _write_job_summary(Path(out), first + i, command, jobs[i], res, budget_name)
        runs[i] = res
        print(
            f"[job {first + i} {time.perf_counter() - t0:6.1f} s] {_describe(jobs[i])}: {len(res)} runs done",
            flush=True,
        )

    if n_jobs == 1 or len(todo) <= 1:
        for i in todo:
            done(i, run_job(jobs[i], budget_name, out, kalman_position_var, command, f"job {first + i}"))
    else:
        # spawn: fresh interpreters, no forked torch/OpenMP state; each worker is reused for several jobs.
        with ProcessPoolExecutor(max_workers=n_jobs, mp_context=mp.get_context("spawn")) as pool:
            futures = {
                pool.submit(
                    run_job, jobs[i], budget_name, out, kalman_position_var, command, f"job {first + i}"
                ): i
                for i in todo
            }
            for fut in as_completed(
                futures
            ):  # record each job as it ends: an interruption loses only the running
                done(futures[fut], fut.result())
    return [r for i in range(len(jobs)) for r in runs[i]]


def _copy_main_point(out: Path, sweep_seeds: int) -> None:
    """Put the main (K = 6, S_d = 4) runs into both sweep folders, so each sweep table has all its rows (the
    seeds that have one: a report of an unfinished run lacks some)."""
    for seed in range(sweep_seeds):
        src = out / "transfer" / "ballistic" / f"srlfd-s{MAIN_SD}-k{MAIN_K}" / f"seed{seed}"
        if not src.is_dir():
            continue
        for exp in ("ballistic-sweep-k", "ballistic-sweep-sd"):
            dst = out / "transfer" / exp / f"srlfd-s{MAIN_SD}-k{MAIN_K}" / f"seed{seed}"
            if dst.exists():
                shutil.rmtree(dst)
            shutil.copytree(src, dst)


def reproduce_command(
    budget_name: str,
    seeds: int,
    sweep_seeds: int,
    kalman_position_var: float = 0.0,
    wide_seeds: int | None = None,
) -> str:
    """The ``srlfd reproduce ballistic`` line that gives these runs (``--jobs``, ``--out`` do not change them)."""
    cmd = f"srlfd reproduce ballistic --budget {budget_name} --seeds {seeds} --sweep-seeds {sweep_seeds}"
    if wide_seeds is not None:
        cmd += f" --wide-seeds {wide_seeds}"
    return cmd + (f" --kalman-position-var {kalman_position_var:g}" if kalman_position_var else "")


def _describe(job: dict[str, Any]) -> str:
    n = len(job["members"])
    if job["kind"] == "pretrain":
        shapes = sorted({(m["k"], m["sd"]) for m in job["members"]})
        what = ", ".join(f"K={k} S_d={sd}" for k, sd in shapes)
        return f"SRLfD pretraining, {n} members in one ensemble ({what})"
    if job["kind"] == "kalman":
        return f"Kalman filter, {n} evaluations"
    exps = sorted({m["experiment"] for m in job["members"]})
    encs = sorted({m["encoder"] for m in job["members"]})
    return f"trackers ({job.get('hidden', 32)} hidden units), {n} members in one ensemble: {', '.join(encs)} ({', '.join(exps)})"


ORDERINGS_2A: list[tuple[str, str]] = [
    ("ground-truth", "srlfd-s4-k6"),
    ("kalman", "srlfd-s4-k6"),
    ("srlfd-s4-k6", "end-to-end-s4"),
    ("end-to-end-s4", "random-s4"),
    ("random-s4", "position"),
]
"""Table 2a's orderings ``(lower, higher)`` in the paper: ground truth and Kalman below SRLfD, and SRLfD < end-to-end
< random < position at S_d = 4, K = 6."""
ORDERINGS_2B: list[tuple[str, str]] = [
    (f"srlfd-s4-k{MAIN_K}", f"srlfd-s4-k{k}") for k in K_SWEEP if k < MAIN_K
]
"""The K trend (Table 2b): K = 6 oracles give a lower error than fewer (the paper: 17.1 vs 26.3–31.5)."""
ORDERINGS_2C: list[tuple[str, str]] = [
    (f"srlfd-s{b}-k{MAIN_K}", f"srlfd-s{a}-k{MAIN_K}")
    for a, b in zip(SD_SWEEP[:-1], SD_SWEEP[1:], strict=True)
]
"""The S_d trend (Table 2c): each larger state below the next smaller one (the paper's column decreases)."""


def orderings(
    rundir: Path, pairs: list[tuple[str, str]], paper: dict[str, list[float]], last: int = 5
) -> tuple[str, list[dict[str, Any]]]:
    """Each ordering ``lower < higher`` as the difference ``mean(higher) − mean(lower)`` over seeds (×10⁻³ m²) with
    its 95 % percentile-bootstrap interval (:func:`srlfd.stats.bootstrap_diff`, seeded) and a verdict
    (:func:`srlfd.stats.verdict`): ``holds`` (interval above 0), ``reversed`` (below 0) or ``tie``; the paper's
    difference of means beside. Returns the markdown table and the rows."""

    runs, _ = load_runs(rundir, "val/tracking_error", last, SCALE)
    finals: dict[str, list[float]] = {}
    for r in sorted(runs, key=lambda r: (r.group, r.seed or 0)):
        finals.setdefault(r.group, []).append(float(r.final))
    rows = []
    lines = [
        "| ordering | paper: difference | ours: difference [95 % CI] | seeds | verdict |",
        "| --- | ---: | ---: | ---: | --- |",
    ]
    for lower, higher in pairs:
        if lower not in finals or higher not in finals:
            continue
        a, b = finals[higher], finals[lower]
        if len(a) < 2 or len(b) < 2:
            diff_txt, v, lo, hi = f"{sum(a) / len(a) - sum(b) / len(b):.3g}", "– (one seed)", None, None
            est = sum(a) / len(a) - sum(b) / len(b)
        else:
            d = bootstrap_diff(a, b)
            v, est, lo, hi = verdict(d), d.estimate, d.low, d.high
            diff_txt = f"{d.estimate:.3g} [{d.low:.3g}, {d.high:.3g}]"
        p = f"{paper[higher][0] - paper[lower][0]:.3g}" if lower in paper and higher in paper else "–"
        lines.append(f"| `{lower}` < `{higher}` | {p} | {diff_txt} | {len(b)} / {len(a)} | **{v}** |")
        rows.append({"lower": lower, "higher": higher, "difference": est, "ci": [lo, hi], "verdict": v})
    lines += [
        "",
        "Difference: mean(higher) − mean(lower) of the runs' final values (×10⁻³ m²); 95 % percentile-bootstrap "
        "interval (each group's seeds resampled on their own, 10 000 resamples, seeded). holds: the interval is "
        "above 0; reversed: below 0; tie: it contains 0.",
    ]
    return "\n".join(lines) + "\n", rows


def _unfinished_runs(out: Path, experiments: list[str]) -> list[str]:
    """Tracker run folders (``transfer/<exp>/<method>/seed<N>``) with TensorBoard events but no ``summary.json``,
    the file a run writes when it ends."""
    return [
        d.relative_to(out / "transfer").as_posix()
        for exp in experiments
        for d in sorted((out / "transfer" / exp).glob("*/seed*"))
        if d.is_dir() and not (d / "summary.json").is_file() and any(d.glob("events.out.tfevents.*"))
    ]


def _tables(
    out: Path, report: Path, seeds: int, sweep_seeds: int, wide_seeds: int
) -> tuple[dict[str, str], dict[str, Any]]:

    specs = [
        (
            "table2a",
            "ballistic",
            PAPER_TABLE2A,
            ORDERINGS_2A,
            "Table 2a: SRLfD (K = 6, S_d = 4) and the baselines",
        )
    ]
    if wide_seeds:
        specs.append(
            (
                "table2a-wide",
                "ballistic-wide",
                PAPER_TABLE2A,
                ORDERINGS_2A,
                f"Table 2a-wide: the same with {WIDE_HIDDEN} hidden units in the tracker",
            )
        )
    if sweep_seeds:
        specs += [
            (
                "table2b",
                "ballistic-sweep-k",
                PAPER_TABLE2B,
                ORDERINGS_2B,
                "Table 2b: SRLfD S_d = 4, number of oracles K",
            ),
            (
                "table2c",
                "ballistic-sweep-sd",
                PAPER_TABLE2C,
                ORDERINGS_2C,
                "Table 2c: SRLfD K = 6, state size S_d",
            ),
        ]
    tables: dict[str, str] = {}
    verdicts: dict[str, Any] = {}
    unfinished = _unfinished_runs(out, [exp for _, exp, *_ in specs])
    if unfinished:
        print(
            f"warning: {len(unfinished)} tracker runs under {out / 'transfer'} have no summary.json (still running "
            f"or interrupted: {', '.join(unfinished[:3])}{', …' if len(unfinished) > 3 else ''}); their rows use the "
            "epochs logged so far. Re-run the same command without --report-only to finish them."
        )
    for key, exp, paper, pairs, title in specs:
        table = compare_report(
            out / "transfer" / exp,
            report / key,
            metric="val/tracking_error",
            last=5,
            paper=paper,
            scale=SCALE,
            unit="10⁻³ m²",
            title=title,
        )
        order_md, rows = orderings(out / "transfer" / exp, pairs, paper)
        (report / key / "orderings.md").write_text(order_md)
        tables[key] = f"{table}\nThe paper's orderings:\n\n{order_md}"
        verdicts[key] = rows
        print(f"\n## {title} (tracking error ×10⁻³ m² over seeds: mean ± std, 95 % CI, IQM)\n\n{tables[key]}")
    return tables, verdicts


def fit_config(tasks: int, state_dim: int, seed: int, budget_name: str) -> dict[str, Any]:
    """One pretraining member as an ``srlfd fit --config`` (LightningCLI) config.

    Recorded on the card so the setup is readable in one place; ``srlfd fit --config`` on it trains the same
    model on the same data with the same budget (the card's ``command`` is what produced the weights).
    """

    budget = PRETRAIN_BUDGETS[budget_name]
    return {
        "seed_everything": seed,
        "model": {
            "class_path": get_method("srlfd", "ballistic").class_path,
            "init_args": {
                "tasks": tasks,
                "state_dim": state_dim,
                "lr": budget.lr,
                "lr_schedule": budget.lr_schedule,
                "experiment": "ballistic",
            },
        },
        "data": {
            "class_path": "srlfd.datamodules.ballistic.BallisticDataModule",
            "init_args": {
                "tasks": tasks,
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


RANDOM_NAME = "random-ballistic-s{state_dim}"
"""Registry name of the random-network baseline's phi (exported by :func:`export_random_baseline`)."""


def export_random_baseline(
    state_dim: int, seed: int, registry: str | Path, command: str, budget_name: str
) -> str:
    """Save the random-network baseline's phi — exactly the module ``srlfd transfer tracker --encoder random``
    builds for this seed (:class:`~srlfd.nn.LinearRecurrentEncoder`, weights ~ N(0, 0.02), biases 0, seeded by
    ``seed``) — to ``registry`` as ``random-ballistic-s<S>``; returns the name."""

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


JOB_SUMMARY = "jobs/job{i}.json"
COMMITTED_OUT = "results/ballistic-quick"
"""The ``--out`` of the committed quick run (the README's Table 2)."""
COMMITTED_REPORT = f"srlfd reproduce ballistic --budget quick --out {COMMITTED_OUT} --report-only"
"""The command that reports the committed quick run."""
"""Where ``--job I`` writes the summaries of its runs, under ``--out``."""


def _budget_numbers(budget_name: str) -> dict[str, Any]:
    """The budget's values, so that a job record from an edited budget is never reused."""
    return {
        "pretrain": asdict(PRETRAIN_BUDGETS[budget_name]),
        "tracker": asdict(TRACKER_BUDGETS[budget_name]),
    }


def _write_job_summary(
    out: Path, i: int, command: str, job: dict[str, Any], res: list[dict[str, Any]], budget_name: str
) -> None:
    path = out / JOB_SUMMARY.format(i=i)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(".tmp")
    record = {"command": command, "job": job, "budget": _budget_numbers(budget_name), "runs": res}
    tmp.write_text(json.dumps(record, indent=2) + "\n")
    tmp.replace(path)


def _job_record(
    out: Path, i: int, command: str, job: dict[str, Any], budget_name: str | None = None
) -> list[dict[str, Any]] | None:
    """The runs job ``i`` recorded under ``out`` if the record is of this command and job (and, given
    ``budget_name``, of the budget's current values); else ``None``."""
    try:
        rec = json.loads((out / JOB_SUMMARY.format(i=i)).read_text())
    except (FileNotFoundError, json.JSONDecodeError):
        return None
    if rec.get("command") != command or rec.get("job") != job:
        return None
    if budget_name is not None and rec.get("budget") != _budget_numbers(budget_name):
        return None
    return list(rec.get("runs", []))


def _gather_job_summaries(
    out: Path, jobs: list[dict[str, Any]], command: str, first: int = 0
) -> list[dict[str, Any]]:
    """The runs recorded by ``--job I`` for these jobs (numbered from ``first``; same command and job), in plan
    order; others ignored."""
    return [r for i, job in enumerate(jobs, start=first) for r in (_job_record(out, i, command, job) or [])]


def _launch(
    jobs: list[dict[str, Any]],
    command: str,
    out: Path,
    launcher: str,
    folder: Path,
    parallel: int,
    timeout_min: int,
    slurm: dict[str, Any] | None,
    first: int = 0,
) -> list[dict[str, Any]]:
    """The ``--job I`` lines of one phase (jobs ``first``, ``first + 1``, …) through submitit
    (:func:`srlfd.launch.launch`); the runs they recorded."""

    args = shlex.split(command)[1:]  # drop "srlfd": the jobs run `python -m srlfd.cli` of this interpreter
    numbers = range(first, first + len(jobs))
    commands = [python_command(*args, "--out", str(out), "--job", str(i)) for i in numbers]
    for i in numbers:  # no stale record of an earlier run may stand in for a job of this one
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
    return _gather_job_summaries(out, jobs, command, first)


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
    wide_seeds: int | None = None,
    restart: bool = False,
) -> dict[str, str]:
    """Run every job, then write and print the tables; returns table name -> markdown (table and orderings).

    ``dry_run`` prints the plan as independent commands (``--job I`` each, phase by phase, then ``--report-only``)
    for a cluster scheduler; ``only_job`` runs one of them; ``report_only`` only writes the tables from existing
    runs. Jobs already recorded under ``out`` by an earlier call of the same command and budget are skipped
    (``restart``: run them again). ``launcher`` (``local`` or ``slurm``) submits the ``--job I`` commands through submitit, ``n_jobs`` at
    once, one phase after the other, with its files under ``launch_folder`` (default ``<out>/launch/ballistic``).

    Every encoder is exported to ``<out>/registry/seed<N>/`` with the command, its config and the error its
    tracker reached on the card (``transfer.tracker``); ``srlfd zoo`` entries are copies of seed 0's.
    """
    if budget_name not in PRETRAIN_BUDGETS:
        raise SrlfdError(
            f"unknown budget {budget_name!r}; choose one of {', '.join(sorted(PRETRAIN_BUDGETS))}"
        )
    wide = DEFAULT_WIDE_SEEDS[budget_name] if wide_seeds is None else wide_seeds
    sweep_seeds = min(sweep_seeds, seeds)  # the sweeps reuse the main (6, 4) runs of their seeds
    wide = min(wide, seeds)  # Table 2a-wide's SRLfD rows are Table 2a's encoders
    out = Path(out)
    report = Path(report)
    phases = plan(seeds, sweep_seeds, wide)
    jobs = [j for ph in phases for j in ph]
    command = reproduce_command(budget_name, seeds, sweep_seeds, kalman_position_var, wide)
    if dry_run:
        i = 0
        for p, ph in enumerate(phases):
            for job in ph:
                print(f"{command} --out {out} --job {i}   # phase {p + 1}: {_describe(job)}")
                i += 1
        print(f"{command} --out {out} --report {report} --report-only   # after every job: tables and plots")
        return {}
    if only_job is not None:
        if not 0 <= only_job < len(jobs):
            raise SrlfdError(f"--job must be in [0, {len(jobs)}) for this plan; `--dry-run` lists the jobs")
        res = run_job(jobs[only_job], budget_name, str(out), kalman_position_var, command, f"job {only_job}")
        _write_job_summary(out, only_job, command, jobs[only_job], res, budget_name)
        return {}
    where = f"submitit {launcher} jobs" if launcher else f"process{'es' if n_jobs > 1 else ''}"
    n_members = sum(len(j["members"]) for j in jobs)
    print(
        f"srlfd reproduce ballistic: budget {budget_name}, {seeds} seeds (sweeps: {sweep_seeds}, {WIDE_HIDDEN}-unit "
        f"trackers: {wide}), {n_members} runs in {len(jobs)} jobs (2 phases) on {n_jobs} {where}",
        flush=True,
    )
    t0 = time.perf_counter()
    if report_only:
        results = _gather_job_summaries(out, jobs, command)
        if not results:
            raise SrlfdError(
                f"no finished job of `{command}` under {out}/jobs: run it first (without --report-only), "
                f"or give the --out of an earlier run; the committed quick run: `{COMMITTED_REPORT}`"
            )
    elif launcher:
        folder = Path(launch_folder) if launch_folder else out / "launch" / "ballistic"
        results = []
        first = 0
        for ph in phases:
            results += _launch(ph, command, out, launcher, folder, n_jobs, timeout_min, slurm, first)
            first += len(ph)
    else:
        results = []
        first = 0
        for ph in phases:
            results += _execute(
                ph, budget_name, str(out), n_jobs, kalman_position_var, command, first, restart
            )
            first += len(ph)
    duration = time.perf_counter() - t0
    if sweep_seeds:
        _copy_main_point(out, sweep_seeds)
    tables, verdicts = _tables(out, report, seeds, sweep_seeds, wide)
    report.mkdir(parents=True, exist_ok=True)
    (report / "summaries.json").write_text(
        json.dumps(
            {
                "budget": budget_name,
                "seeds": seeds,
                "sweep_seeds": sweep_seeds,
                "wide_seeds": wide,
                "jobs": n_jobs,
                "launcher": launcher,
                "duration_s": duration,
                "orderings": verdicts,
                "runs": results,
            },
            indent=2,
        )
        + "\n"
    )
    if not report_only:
        _record_over_seeds(out, seeds, command)
    print(
        f"\nall runs: {duration:.0f} s wall on {n_jobs} process(es); tables and box plots in {report}/; "
        f"tensorboard --logdir {out}"
    )
    return tables


_OVER_SEEDS = "mean over seeds (encoder and tracker of seed N) of "


def _own_tracker(tracker: dict[str, Any] | None) -> dict[str, Any] | None:
    """A card's own tracker run: ``tracker`` itself, or, once :func:`_record_over_seeds` has put the mean over
    seeds there, the run it kept in ``this_encoder`` (so recording again, e.g. after a resumed run, is exact)."""
    if not tracker or "this_encoder" not in tracker:
        return tracker
    return {
        **tracker["this_encoder"],
        "budget": tracker["budget"],
        "metric": str(tracker["metric"]).removeprefix(_OVER_SEEDS),
    }


def _record_over_seeds(out: Path, seeds: int, command: str) -> None:
    """On seed 0's cards (the zoo's), the tracker's result over every seed of the encoder's configuration, as the
    SAC cards hold theirs: ``transfer.tracker`` = mean over seeds (``tracking_error`` m², ``tracking_error_x1e3``),
    ``_std``, ``_ci95`` (95 % bootstrap interval of the mean), ``per_seed`` (×10⁻³) and ``seeds``; seed 0's own
    run (the tracker on these very weights) stays in ``this_encoder``."""

    reg0 = out / "registry" / "seed0"
    if not reg0.is_dir():
        return
    for card_path in sorted(reg0.glob("*-ballistic-*.json")):
        own = _own_tracker((json.loads(card_path.read_text()).get("transfer") or {}).get("tracker"))
        if not own or own.get("tracking_error") is None:
            continue
        per_seed: dict[str, float] = {}
        for seed in range(seeds):
            path = out / "registry" / f"seed{seed}" / card_path.name
            t = _own_tracker(
                (json.loads(path.read_text()).get("transfer") or {}).get("tracker")
                if path.is_file()
                else None
            )
            if t and t.get("seeds") == [seed] and t.get("tracking_error") is not None:
                per_seed[str(seed)] = float(t["tracking_error"]) * SCALE
        values = list(per_seed.values())
        tracker: dict[str, Any] = {
            "tracking_error": float(np.mean(values)) / SCALE,
            "tracking_error_x1e3": float(np.mean(values)),
        }
        if len(values) > 1:
            ci = bootstrap_mean(values)
            tracker["tracking_error_x1e3_std"] = float(np.std(values, ddof=1))
            tracker["tracking_error_x1e3_ci95"] = [ci.low, ci.high]
        tracker |= {
            "per_seed": per_seed,
            "seeds": [int(k) for k in per_seed],
            "budget": own["budget"],
            "metric": _OVER_SEEDS + own["metric"],
            "this_encoder": {k: own[k] for k in ("tracking_error", "tracking_error_best", "seeds")},
            "command": command,
        }
        update_card(card_path.stem, {"transfer": {"tracker": tracker}}, registry=reg0)
