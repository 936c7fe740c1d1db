"""``srlfd reproduce reacher`` (its command line: :mod:`srlfd.reproduce.reacher_cli`): the paper's §4 / Table 1 end to end — oracles → demos → methods → SAC transfer.

Every stage is a ``srlfd`` command run as a subprocess, its output a name on disk, so any stage can be re-run
alone and an interrupted reproduction resumes where it stopped:

1. oracles: ``srlfd oracle eval --oracle O`` checks each oracle whose demonstrations a fit to run reads (cheap;
   skipped once its log exists);
2. demos: ``srlfd demos reacher --experiment E --tasks 16 --oracle O …`` writes ``srlfd/{E}-k16-{train,val}-v0``
   (another oracle's: ``srlfd/{E}-k16-{oracle}-{train,val}-v0``) for every oracle a fit to run reads (the command
   itself skips complete splits);
3. methods: ``srlfd fit --config configs/reacher/{method}-{E}-s{S}.yaml``, unchanged: the pretraining recipe is
   the configs' (:func:`srlfd.budgets.reacher_pretrain`: the method's, or the zoo entry's own where
   ``REACHER_PRETRAIN_ENTRIES`` names one, with its length, schedule and demonstrations), the one the shipped zoo
   was trained at. ``--oracle O`` (:attr:`~srlfd.budgets.ReacherBudget.oracle`) instead fits every method's own
   recipe on that oracle's demonstrations alone. Exports go to the reproduction's registry; a fit is skipped
   when that registry, or the shipped zoo (an entry of this pretraining budget fitted for the length and on the
   demonstrations its config names), already holds the encoder;
4. SAC: ``srlfd transfer sac --encoder … --seed N`` per (encoder, seed).

Fits and SAC runs form one job graph, run ``--jobs`` at a time with one torch thread each: a SAC run starts as
soon as its encoder exists, in priority order (the configurations of Table 1's headline first, seed by seed).

**Results accumulate.** Each finished SAC run's ``summary.json`` (configuration, encoder hash, evaluation
history) is copied to ``--results`` (default ``results/reacher-{budget}/``, meant to be committed), as
``{experiment}/{group}/seed{N}.json``, and each fit's curves to ``pretrain/{name}.csv``. A run whose summary is
there with the budget's steps is skipped, on any machine. ``--report-only`` rebuilds everything from that folder
alone in seconds: Table 1 (mean ± std and a 95 % bootstrap interval per cell), the pairwise differences
SRLfD − baseline with their intervals and a verdict, the learning curves of both experiments (the paper's
Figure 3) and the ``transfer`` field of every card whose encoder (same sha256) the summaries name.

Budgets: ``quick`` (clean experiment, state size 16, SRLfD, PCA, random network and ground truth, 2 seeds, 20 000
SAC steps), ``zoo`` (what the shipped Reacher cards carry: both experiments, every pixel method at 16 and 48, 5 seeds,
20 000 steps), ``paper`` (everything, 8 seeds,
100 000 SAC steps) and a hidden ``smoke`` budget (tiny everything) that tests the plumbing.
"""

from __future__ import annotations

import csv
import functools
import json
import os
import re
import shlex
import shutil
import subprocess
import sys
import time
from concurrent.futures import FIRST_COMPLETED, Future, ThreadPoolExecutor, wait
from dataclasses import dataclass, field, fields, replace
from pathlib import Path
from typing import Any

import numpy as np

import srlfd.configs
from srlfd import claims
from srlfd.budgets import REACHER_BUDGETS as BUDGETS
from srlfd.budgets import REACHER_EXPERIMENTS as EXPERIMENTS
from srlfd.budgets import REACHER_PRETRAIN_NAME, steps_tag
from srlfd.budgets import SAC_ONLY_STATES as SPECIAL
from srlfd.budgets import ReacherBudget as Budget
from srlfd.compare import read_scalars, scalar_wall_times
from srlfd.demos import PAPER_TASKS, dataset_id, oracle_slug
from srlfd.errors import RegistryError, SrlfdError
from srlfd.models.registry import get_method, method_labels
from srlfd.paths import REGISTRY_ENV, prepend_registry_folder
from srlfd.registry import (
    card_text,
    config_differences,
    find_entry,
    list_encoders,
    load_encoder,
    read_card,
    shipped_zoo,
    update_card,
)
from srlfd.runs import resume_args
from srlfd.stats import bootstrap_diff, bootstrap_mean, iqm, verdict
from srlfd.transfer.sac_config import RUN_PLACE_FIELDS, SacConfig, run_dir_for

__all__ = [
    "Budget",
    "BUDGETS",
    "PAPER_TABLE1",
    "labels",
    "Job",
    "plan",
    "reproduce",
    "load_results",
    "table1",
    "comparisons",
    "report",
    "write_fit_curves",
]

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
MIN_SEEDS_FOR_INTERVALS = 3
"""Fewer seeds than this get no bootstrap interval and no verdict: 1 or 2 values resample to a meaningless band."""
_SPECIAL_LABELS = {"raw-pixels": "raw pixels", "ground-truth": "ground truth"}


@functools.cache
def labels() -> dict[str, str]:
    """Table label of every registered method (``srlfd.models.registry``) and of the two special SAC states.

    A function, not a constant: the labels are the registered methods', known once the models are imported."""
    return {**method_labels(), **_SPECIAL_LABELS}


@dataclass
class Job:
    """One command of the reproduction: a fit (``kind="fit"``) or a SAC run (``kind="sac"``)."""

    kind: str
    label: str
    argv: list[str]
    log: Path
    skip: str | None = None
    """Why it is not run (``None``: to run)."""
    needs: str | None = None
    """Label of the fit job this one waits for."""
    experiment: str = ""
    method: str = ""
    size: int = 0
    seed: int = 0
    encoder: str = ""
    run_dir: Path | None = None
    result: Path | None = None
    """Where the finished SAC run's summary is copied (the committed results)."""
    timesteps: int = 0
    """The SAC run's env steps: a summary with fewer (or not ``done``) is not a finished run."""


@dataclass
class Plan:
    oracle: list[tuple[str, list[str], str | None]]
    demos: list[tuple[str, list[str], str | None]]
    jobs: list[Job]

    @property
    def fits(self) -> list[Job]:
        return [j for j in self.jobs if j.kind == "fit"]

    @property
    def sac(self) -> list[Job]:
        return [j for j in self.jobs if j.kind == "sac"]


def _srlfd() -> list[str]:
    """``srlfd`` as a subprocess: this interpreter running the CLI module (works without the console script)."""
    return [sys.executable, "-m", "srlfd.cli"]


def _config_path(method: str, experiment: str, size: int) -> Path:
    """The config of (method, experiment, size), relative to the working directory when it is inside it (so the
    command recorded on the card is the one a clone of the repository runs)."""
    path = Path(srlfd.configs.__file__).parent / "reacher" / f"{method}-{experiment}-s{size}.yaml"
    if not path.is_file():
        raise SrlfdError(
            f"no config {path}; write it with `python -m srlfd.configs.reacher.generate` "
            "(configs/reacher/{method}-{experiment}-s{S}.yaml)"
        )
    try:
        return path.relative_to(Path.cwd())
    except ValueError:
        return path


def _read_json(path: Path) -> dict[str, Any] | None:
    try:
        data = json.loads(path.read_text())
    except (OSError, json.JSONDecodeError):
        return None
    return data if isinstance(data, dict) else None


def _sac_done(summary: dict[str, Any] | None, timesteps: int) -> bool:
    if not summary:
        return False
    return summary.get("status") == "done" and int(summary.get("timesteps_done", 0)) >= timesteps


def _group(method: str, experiment: str, size: int) -> str:
    if method == "ground-truth":
        return "ground-truth"
    return f"raw-pixels-s{size}" if method == "raw-pixels" else f"{method}-{experiment}-s{size}"


def oracle_log_name(oracle: str) -> str:
    """The log of ``oracle``'s check (its existence marks the check done)."""
    return f"oracle-{oracle_slug(oracle) or 'analytic'}.log"


def train_dataset(budget: Budget, experiment: str) -> str:
    """The demonstration dataset every encoder of ``experiment`` is fitted on under a budget that names an oracle
    (:attr:`~srlfd.budgets.ReacherBudget.oracle`; its training id)."""
    return dataset_id(
        experiment, PAPER_TASKS, "train", *budget.demo_paths, oracle=budget.oracle or "analytic"
    )


def _fit_config(budget: Budget, method: str, experiment: str, size: int) -> dict[str, Any]:
    """The config the fit of ``method-experiment-sS`` runs: its zoo entry's (``configs/reacher/``), or under a
    budget that names an oracle the method's own recipe on that oracle's demonstrations alone."""
    spec = get_method(method, experiment)
    if budget.oracle is None:
        return spec.config(experiment, size)
    base = spec.schedule()
    return spec.config(experiment, size, None if base is None else replace(base, oracle=budget.oracle))


def _config_overrides(have: dict[str, Any], want: dict[str, Any]) -> list[str]:
    """``srlfd fit`` arguments that turn config ``have`` into ``want`` (the model's and the data's arguments and
    the run's length; a key ``want`` lacks is reset to an empty list, as ``extra_datasets`` must be)."""
    args: list[str] = []
    for part in ("model", "data"):
        a, b = have[part].get("init_args", {}), want[part].get("init_args", {})
        for key in sorted(set(a) | set(b)):
            if a.get(key) != b.get(key):
                value = b.get(key, [])
                args.append(
                    f"--{part}.init_args.{key}={value if isinstance(value, str) else json.dumps(value)}"
                )
    if have["trainer"].get("max_epochs") != want["trainer"].get("max_epochs"):
        args.append(f"--trainer.max_epochs={want['trainer']['max_epochs']}")
    return args


def _fit_oracles(budget: Budget, method: str, experiment: str, size: int) -> tuple[str, ...]:
    """The oracles whose demonstrations the fit of ``method-experiment-sS`` reads."""
    if budget.oracle is not None:
        return (budget.oracle,)
    schedule = get_method(method, experiment).schedule(experiment, size)
    return ("analytic",) if schedule is None else schedule.oracles


def _analytic_first(oracles: set[str]) -> list[str]:
    return sorted(oracles, key=lambda o: (o != "analytic", o))


def _fit_skip(name: str, registry: Path, config: dict[str, Any] | None = None) -> str | None:
    """Why encoder ``name`` needs no fit: in the reproduction's registry, or shipped at this pretraining budget
    by ``config`` as it is now (:func:`srlfd.registry.config_differences`; ``None``: never the shipped one)."""
    try:
        return f"in the registry ({find_entry(name, registry=registry).parent})"
    except RegistryError:
        pass
    if config is None:
        return None
    try:
        card = read_card(find_entry(name, registry=shipped_zoo()))
    except RegistryError:
        return None
    if card.get("budget") != REACHER_PRETRAIN_NAME:
        return None
    if config_differences(card, config):
        return None  # shipped by another config than the entry's now (its length, demonstrations or schedule)
    return f"shipped in the zoo at the {REACHER_PRETRAIN_NAME} pretraining budget"


def plan(
    budget: Budget,
    seeds: int,
    runs: Path,
    workers: int,
    extra_fit: list[str],
    registry: Path | None = None,
    results: Path | None = None,
) -> Plan:
    """Every command of the reproduction with the reason each is skipped (``None`` = to run).

    Encoders are exported to ``registry`` (default ``<runs>/registry``), never into the shipped zoo.
    """
    registry = registry if registry is not None else runs / "registry"
    results = results if results is not None else runs / "results"
    logs = runs / "logs"
    jobs: list[Job] = []
    demos_needed: dict[str, set[str]] = {}  # experiment -> oracles whose demonstrations a fit to run reads
    fit_label: dict[tuple[str, str, int], str] = {}
    own_demos = budget.oracle is not None
    for e in budget.experiments:
        for m, s in budget.encoders():
            name = f"{m}-{e}-s{s}"
            config = _fit_config(budget, m, e, s)
            skip = _fit_skip(name, registry, None if own_demos else config)
            if skip is None:
                demos_needed.setdefault(e, set()).update(_fit_oracles(budget, m, e, s))
            args = [*budget.fit_args.get(m, ()), *budget.fit_args.get("*", ())]
            if (
                own_demos
            ):  # the method's recipe on the budget's oracle, after the budget's own so that it wins
                overrides = _config_overrides(get_method(m, e).config(e, s), config)
                # the dataset id of the budget's demonstration sizes, not the config's paper sizes
                args += [a for a in overrides if not a.startswith("--data.init_args.dataset=")]
                args.append(f"--data.init_args.dataset={train_dataset(budget, e)}")
            # The configs log under ./runs/pretrain; a reproduction keeps everything under its own runs root.
            args.append(f"--trainer.logger.init_args.save_dir={runs / 'pretrain'}")
            # an interrupted fit left its last.ckpt: continue it instead of starting again
            args += resume_args(runs / "pretrain" / e / f"{m}-s{s}") if skip is None else []
            fit_label[(m, e, s)] = name
            jobs.append(
                Job(
                    "fit",
                    name,
                    [*_srlfd(), "fit", "--config", str(_config_path(m, e, s)), *args, *extra_fit],
                    logs / f"fit-{name}.log",
                    skip,
                    experiment=e,
                    method=m,
                    size=s,
                    encoder=name,
                    result=results / "pretrain" / f"{name}.csv",
                )
            )
    needed = _analytic_first({o for oracles in demos_needed.values() for o in oracles})
    oracle = [
        (
            f"oracle {o}",
            [
                *_srlfd(),
                "oracle",
                "eval",
                "--oracle",
                o,
                "--experiment",
                budget.experiments[0],
                "--episodes",
                str(budget.oracle_episodes),
            ],
            "checked before" if (logs / oracle_log_name(o)).is_file() else None,
        )
        for o in needed or [budget.oracle or "analytic"]
    ]
    if not needed:
        oracle = [(label, argv, skip or "no demos needed") for label, argv, skip in oracle]
    train_p, val_p = budget.demo_paths
    demos = [
        (
            f"demos {e}" + (f" {o}" if oracle_slug(o) else ""),
            [
                *_srlfd(),
                "demos",
                "reacher",
                "--experiment",
                e,
                "--tasks",
                "16",
                "--train-paths",
                str(train_p),
                "--val-paths",
                str(val_p),
                "--oracle",
                o,
                "--workers",
                str(workers),
                "--no-progress",
            ],
            None if o in demos_needed.get(e, ()) else "every encoder of this experiment is trained",
        )
        for e in budget.experiments
        for o in _analytic_first(demos_needed.get(e) or {budget.oracle or "analytic"})
    ]
    # Tier 1: the headline state size (every method at the first configuration's size) and ground truth;
    # tier 2: the rest. Seed-major inside a tier, so an interrupted reproduction has every tier-1 cell at a few
    # seeds before any tier-2 run starts.
    head_size = budget.sac[0][1] if budget.sac else 0
    tiers: list[list[tuple[str, str, int]]] = [[], []]
    for m, s in budget.sac:
        tiers[0 if s == head_size else 1].extend((e, m, s) for e in budget.experiments)
    if budget.ground_truth and "reacher" in budget.experiments:
        tiers[0].insert(min(len(tiers[0]), len(budget.experiments)), ("reacher", "ground-truth", 4))
    sac: list[Job] = [
        sac_job(
            budget, runs, results, e, m, s, seed, fit_label.get((m, e, s)), registry if own_demos else None
        )
        for tier in tiers
        for seed in range(seeds)
        for e, m, s in tier
    ]
    # Each fit goes right before the first SAC run that needs it; zoo-only fits come last.
    ordered: list[Job] = []
    fits = {j.label: j for j in jobs}
    for j in sac:
        if j.needs in fits:
            ordered.append(fits.pop(j.needs))
        ordered.append(j)
    return Plan(oracle, demos, [*ordered, *fits.values()])


def sac_job(
    budget: Budget,
    runs: Path,
    results: Path,
    e: str,
    m: str,
    s: int,
    seed: int,
    needs: str | None,
    registry: Path | None = None,
) -> Job:
    """One SAC run; ``registry``: look the encoder up there only (never fall back to the shipped zoo)."""
    enc = m if m in SPECIAL else f"{m}-{e}-s{s}"
    more = ["--latent-dim", str(s // 2)] if m == "raw-pixels" else []
    if registry is not None and m not in SPECIAL:
        more += ["--registry", str(registry)]
    argv = [
        *_srlfd(),
        "transfer",
        "sac",
        "--encoder",
        enc,
        "--experiment",
        e,
        "--seed",
        str(seed),
        "--timesteps",
        str(budget.timesteps),
        "--eval-every",
        str(budget.eval_every),
        "--eval-episodes",
        str(budget.eval_episodes),
        "--out",
        str(runs),
        "--threads",
        "1",
        "--overwrite",
        *more,
        *budget.sac_args,
    ]  # --overwrite: only runs not done with this budget's steps get here
    rd = run_dir_for(
        SacConfig(
            encoder=enc, experiment=e, seed=seed, out=str(runs), latent_dim=s // 2 if m == "raw-pixels" else 8
        )
    )
    result = results / e / _group(m, e, s) / f"seed{seed}.json"
    if _sac_done(_read_json(result), budget.timesteps):
        skip: str | None = f"done ({result})"
    elif _sac_done(_read_json(rd / "summary.json"), budget.timesteps):
        skip = "done"
    else:
        skip = None
    label = f"sac {enc} {e} seed{seed}"
    return Job(
        "sac",
        label,
        argv,
        runs / "logs" / f"sac-{e}-{rd.parent.name}-seed{seed}.log",
        skip,
        needs,
        e,
        m,
        s,
        seed,
        enc,
        rd,
        result,
        budget.timesteps,
    )


def _run(label: str, argv: list[str], log: Path, registry: Path) -> float:
    """Run one stage command, its output to ``log``; raise with the log's tail on failure. Returns seconds.

    ``registry`` goes first on the child's search path, so fits export there and SAC finds those encoders first.
    """
    log.parent.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    # one thread per job: jobs run side by side
    env = dict(os.environ, OMP_NUM_THREADS="1", MKL_NUM_THREADS="1")
    env[REGISTRY_ENV] = prepend_registry_folder(registry)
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


def _save_fit_curves(job: Job, runs: Path) -> None:
    """The fit's TensorBoard scalars (validation loss, quality, wall time per epoch) as a small CSV result."""
    group = runs / "pretrain" / job.experiment / f"{job.method}-s{job.size}"
    versions = sorted(
        group.glob("version_*"),
        key=lambda p: int(p.name.split("_")[-1]) if p.name.split("_")[-1].isdigit() else -1,
    )
    # srlfd fit now logs to seed{N} (the run layout); version_* is the older layout
    versions += sorted((p for p in group.glob("seed*") if p.is_dir()), key=lambda p: p.stat().st_mtime)
    if versions and job.result is not None:
        write_fit_curves(versions[-1], job.result)


def write_fit_curves(run_dir: Path, dest: Path) -> bool:
    """The TensorBoard scalars of the fit logged in ``run_dir`` (validation loss and its terms, such as the
    VAE's ``val/recon`` and ``val/kl``; quality; wall time per epoch; not the per-head losses) as a small CSV at
    ``dest``, one row per logged step. ``False`` (and nothing written) when the run logged no ``val/loss``."""
    scalars = read_scalars(run_dir)
    if "time/wall_s" not in scalars and "val/loss" in scalars:  # a fit without the QualityCurve callback
        wall = scalar_wall_times(run_dir, "val/loss")
        scalars["time/wall_s"] = (np.array(list(wall), dtype=np.int64), np.array(list(wall.values())))
    keep = sorted(t for t in scalars if t.startswith(("val/", "quality/", "time/")) and "head" not in t)
    if "val/loss" not in keep:
        return False
    steps = sorted({int(s) for t in keep for s in scalars[t][0]})
    table = {t: dict(zip((int(s) for s in scalars[t][0]), scalars[t][1], strict=True)) for t in keep}
    dest.parent.mkdir(parents=True, exist_ok=True)
    with dest.open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["step", *keep])
        for s in steps:
            w.writerow([s, *(f"{table[t][s]:.6g}" if s in table[t] else "" for t in keep)])
    return True


def execute_jobs(jobs: list[Job], workers: int, registry: Path, runs: Path) -> list[str]:
    """Run the jobs ``workers`` at a time, each after the fit it needs; returns the failures' messages.

    Each job is claimed (:mod:`srlfd.claims`: a lock on a ``.claim`` file beside its log, held until its result is
    copied) before it starts, so a second invocation on the same ``runs`` folder (another terminal, another machine
    on a shared disk) takes the jobs this one has not: a job claimed elsewhere, or finished elsewhere since this
    plan was made, is skipped."""
    done = {j.label for j in jobs if j.kind == "fit" and j.skip}
    for j in jobs:  # work an earlier invocation finished but did not copy among the results (it was stopped)
        if not j.skip or j.result is None or j.result.is_file():
            continue
        if j.kind == "fit":
            _save_fit_curves(j, runs)
        elif j.run_dir is not None and (j.run_dir / "summary.json").is_file():
            _copy_summary(j)
    failed: set[str] = set()
    elsewhere: set[str] = set()
    pending = [j for j in jobs if not j.skip]
    errors: list[str] = []
    running: dict[Future[float], Job] = {}
    try:
        with ThreadPoolExecutor(max_workers=workers) as pool:
            while pending or running:
                for j in [j for j in pending if j.needs in failed or j.needs in elsewhere]:
                    pending.remove(j)
                    if j.needs in elsewhere:
                        print(
                            f"  {j.label}: not run, its encoder's fit runs in another invocation", flush=True
                        )
                    else:
                        errors.append(f"{j.label}: not run, its encoder's fit {j.needs!r} failed")
                ready = [j for j in pending if j.needs is None or j.needs in done]
                while ready and len(running) < workers:
                    j = ready.pop(0)
                    pending.remove(j)
                    if (
                        j.result is not None
                        and j.kind == "sac"
                        and _sac_done(_read_json(j.result), j.timesteps)
                    ):
                        print(f"  {j.label}: finished by another invocation ({j.result})", flush=True)
                        done.add(j.label)
                        continue
                    holder = claims.claim(_claim_path(j))
                    if holder is not None:
                        print(
                            f"  {j.label}: running in another invocation ({holder}; delete "
                            f"{_claim_path(j)} if it is gone)",
                            flush=True,
                        )
                        elsewhere.add(j.label)
                        continue
                    running[pool.submit(_run, j.label, j.argv, j.log, registry)] = j
                if not running:
                    if pending:  # nothing can start: a needed fit is not in this plan
                        errors.extend(
                            f"{j.label}: its encoder {j.needs!r} is neither trained nor planned"
                            for j in pending
                        )
                    break
                finished, _ = wait(running, return_when=FIRST_COMPLETED)
                for fut in finished:
                    j = running.pop(fut)
                    try:
                        error = _finish(j, fut, runs)
                    finally:  # after the summary's copy: another invocation then sees the job finished
                        claims.release(_claim_path(j))
                    if error is None:
                        done.add(j.label)
                    else:
                        failed.add(j.label)
                        errors.append(error)
    finally:  # stopped (Ctrl-C): the jobs still held are free for the next invocation
        for j in running.values():
            claims.release(_claim_path(j))
    return errors


def _finish(j: Job, fut: Future[float], runs: Path) -> str | None:
    """Record finished job ``j`` (its fit's curves, or its SAC summary copied among the results); returns why it
    failed, or ``None``."""
    if fut.exception() is not None:
        return str(fut.exception())
    if j.kind == "fit":
        _save_fit_curves(j, runs)
    elif j.run_dir is not None and j.result is not None:
        summary = _read_json(j.run_dir / "summary.json") or {}
        if not _sac_done(summary, j.timesteps):
            return (
                f"{j.label}: exited, but its summary says {summary.get('status', 'nothing')} "
                f"after {summary.get('timesteps_done', 0)} of {j.timesteps} steps (log {j.log})"
            )
        _copy_summary(j)
    return None


def _claim_path(job: Job) -> Path:
    """The claim file of ``job``: beside its log, so every invocation on one runs folder finds it."""
    return job.log.with_suffix(".claim")


def _copy_summary(job: Job) -> None:
    """The finished SAC run's ``summary.json`` into the results folder (atomic: a stopped copy leaves none)."""
    assert job.run_dir is not None and job.result is not None
    job.result.parent.mkdir(parents=True, exist_ok=True)
    tmp = job.result.with_name(f".{job.result.name}.tmp")
    shutil.copyfile(job.run_dir / "summary.json", tmp)
    os.replace(tmp, job.result)


# ----------------------------------------------------------------------------------------------- results
@dataclass
class Cell:
    """The finished runs of one (experiment, method, size) configuration."""

    experiment: str
    method: str
    size: int
    finals: dict[int, float]
    """seed → final success rate (mean of the last ``last`` evaluations)."""
    curves: dict[int, tuple[list[int], list[float]]]
    """seed → (env steps, success rate) of every evaluation."""
    encoder_sha256: set[str]
    timesteps: int
    sac_settings: dict[str, Any] = field(default_factory=dict)
    """The runs' SAC settings that differ from :class:`SacConfig`'s defaults (the same for every seed)."""
    state_std: dict[int, float] = field(default_factory=dict)
    """seed → median per-dimension std of the state in the run's replay buffer (runs that recorded it)."""


_PER_RUN_FIELDS = frozenset(("encoder", "experiment", "seed", *RUN_PLACE_FIELDS))
"""SacConfig fields that name a run or where it runs, not how SAC learns: seeds of one cell may differ in them."""


def _sac_settings(summary: dict[str, Any]) -> dict[str, Any]:
    """How the run's SAC learned: its config without the per-run fields (older summaries: what they recorded)."""
    return {k: v for k, v in (summary.get("config") or {}).items() if k not in _PER_RUN_FIELDS}


def _non_default(settings: dict[str, Any]) -> dict[str, Any]:
    defaults = {f.name: getattr(SacConfig(), f.name) for f in fields(SacConfig) if f.name in settings}
    skip = (
        "timesteps",
        "eval_every",
        "eval_episodes",
        "latent_dim",
        "buffer_size",
    )  # in the header / per state
    return {k: v for k, v in settings.items() if k not in skip and k in defaults and defaults[k] != v}


def load_results(results: Path, last: int = 1, timesteps: int | None = None) -> list[Cell]:
    """Every finished SAC summary under ``results`` (``{experiment}/{group}/seed{N}.json``), by configuration.

    Raises if the seeds of one configuration were trained with different SAC settings (e.g. another
    ``--gradient-steps``): such runs measure different things and belong in separate results folders."""
    cells: dict[tuple[str, str, int], Cell] = {}
    settings_seen: dict[tuple[str, str, int], tuple[dict[str, Any], Path]] = {}
    for path in sorted(results.glob("*/*/seed*.json")):
        s = _read_json(path)
        if not s or s.get("status") != "done" or not s.get("eval"):
            continue
        if timesteps is not None and int(s.get("timesteps_done", 0)) < timesteps:
            continue
        card = s.get("encoder_card") or {}
        enc = str(s["encoder"])
        method = card.get("method") or ("ground-truth" if enc == "ground-truth" else enc)
        size = int(s.get("state_dim") or 0)
        key = (str(s["experiment"]), str(method), size)
        settings = _sac_settings(s)
        first = settings_seen.setdefault(key, (settings, path))
        # keys only one summary has come from another srlfd version: compare what both recorded
        diff = sorted(k for k in settings.keys() & first[0].keys() if settings[k] != first[0][k])
        if diff:
            raise SrlfdError(
                f"{path} and {first[1]} are runs of one configuration with different SAC settings "
                f"({', '.join(f'{k}: {first[0].get(k)} vs {settings.get(k)}' for k in diff)}); keep each setting "
                "in its own --results folder"
            )
        cell = cells.setdefault(
            key, Cell(*key, {}, {}, set(), int(s.get("timesteps_done", 0)), _non_default(settings))
        )
        evals = s["eval"]
        rates = [float(e["success_rate"]) for e in evals]
        cell.finals[int(s["seed"])] = sum(rates[-last:]) / len(rates[-last:])
        cell.curves[int(s["seed"])] = ([int(e["timesteps"]) for e in evals], rates)
        if card.get("sha256"):
            cell.encoder_sha256.add(str(card["sha256"]))
        if (s.get("state_scale") or {}).get("std_median") is not None:
            cell.state_std[int(s["seed"])] = float(s["state_scale"]["std_median"])
        cell.timesteps = min(cell.timesteps, int(s.get("timesteps_done", 0)))
    order = {k: i for i, k in enumerate(PAPER_TABLE1)}
    return sorted(
        cells.values(),
        key=lambda c: (order.get((c.method, c.size), len(order)), c.method, c.size, c.experiment),
    )


def format_cell(values: list[float]) -> str:
    """Final success rates of one configuration (one per seed) as Table 1 prints them: mean ± std, and from
    :data:`MIN_SEEDS_FOR_INTERVALS` seeds on the 95 % bootstrap interval and the IQM."""
    m, sd = float(np.mean(values)), float(np.std(values, ddof=1)) if len(values) > 1 else 0.0
    if len(values) < MIN_SEEDS_FOR_INTERVALS:
        return f"{m:.3f} ± {sd:.3f} (n={len(values)})" if len(values) > 1 else f"{m:.3f} (n=1)"
    ci = bootstrap_mean(values)
    return f"{m:.3f} ± {sd:.3f} [{ci.low:.2f}, {ci.high:.2f}] IQM {iqm(values):.2f} (n={len(values)})"


def table1(cells: list[Cell]) -> str:
    """Table 1's form: one row per (method, size), ours (mean ± std [95 % bootstrap CI of the mean], interquartile
    mean, seeds) and the paper's (mean ± std over its 8 seeds)."""
    head = "| SAC + | dim | " + " | ".join(f"{e} (ours) | {e} (paper)" for e in EXPERIMENTS) + " |"
    lines = [head, "|" + "---|" * (2 + 2 * len(EXPERIMENTS))]
    rows: dict[tuple[str, int], dict[str, Cell]] = {}
    for c in cells:
        rows.setdefault((c.method, c.size), {})[c.experiment] = c
    for (method, size), by_exp in rows.items():
        paper = PAPER_TABLE1.get((method, size), {})
        row = [labels().get(method, method), str(size)]
        for e in EXPERIMENTS:
            if method == "ground-truth" and e == "reacher-noisy":
                row.append("= clean (no pixels)")
            elif e in by_exp:
                row.append(format_cell(list(by_exp[e].finals.values())))
            else:
                row.append("—")
            row.append(f"{paper[e][0]:.3g} ± {paper[e][1]:.2g}" if e in paper else "—")
        lines.append("| " + " | ".join(row) + " |")
    return "\n".join(lines) + "\n"


def comparisons(cells: list[Cell]) -> str:
    """SRLfD minus every other pixel method of the same size, per experiment, then each larger SRLfD state minus
    the next smaller one: difference of the mean final success rates with its 95 % bootstrap interval and a
    verdict (holds / tie / reversed)."""
    lines = ["| experiment | SRLfD − | dim | difference [95 % CI] | verdict |", "|---|---|---|---|---|"]
    by_key = {(c.experiment, c.method, c.size): c for c in cells}
    pairs = [
        (by_key.get((c.experiment, "srlfd", c.size)), c, labels().get(c.method, c.method)) for c in cells
    ]
    pairs = [(ours, c, label) for ours, c, label in pairs if c.method not in ("srlfd", "ground-truth")]
    # the larger SRLfD state against the smaller one (the paper's 48 is at least as good as its 16)
    sizes = sorted({c.size for c in cells if c.method == "srlfd"})
    for e in EXPERIMENTS:
        for small, big in zip(sizes, sizes[1:], strict=False):
            if (e, "srlfd", small) in by_key:
                pairs.append((by_key.get((e, "srlfd", big)), by_key[(e, "srlfd", small)], f"SRLfD-{small}"))
    for ours, c, label in pairs:
        if ours is None:
            continue
        a, b = list(ours.finals.values()), list(c.finals.values())
        if min(len(a), len(b)) < MIN_SEEDS_FOR_INTERVALS:
            diff = sum(a) / len(a) - sum(b) / len(b)
            lines.append(
                f"| {c.experiment} | {label} | {ours.size} | {diff:.3f} | too few seeds ({len(a)} vs {len(b)}; "
                f"a verdict needs {MIN_SEEDS_FOR_INTERVALS} each) |"
            )
            continue
        d = bootstrap_diff(a, b)
        lines.append(f"| {c.experiment} | {label} | {ours.size} | {d} | {verdict(d)} |")
    return "\n".join(lines) + "\n" if len(lines) > 2 else ""


def _window_mean(curve: tuple[list[int], list[float]], upto: int, width: int) -> float | None:
    """Mean success rate of the ``width`` evaluations ending at the last one at or before ``upto`` steps."""
    steps, rates = curve
    idx = [i for i, s in enumerate(steps) if s <= upto]
    if len(idx) < width:
        return None
    end = idx[-1] + 1
    return float(np.mean(rates[end - width : end]))


def flattening(cells: list[Cell], width: int = 2, at: float = 0.75, tol: float = 0.02) -> str:
    """Has SAC flattened? Per configuration, each seed's success rate over its last ``width`` evaluations minus
    over the ``width`` ending at ``at`` of the run (paired by seed), i.e. what its last quarter added, with a 95 %
    bootstrap interval of the mean gain: ``still rising`` (interval above 0 and a mean gain of at least ``tol``,
    one episode in 50), ``falling`` (interval below 0 and a loss of at least ``tol``), else ``flat``. Two
    evaluations per window because one 50-episode evaluation alone moves by ~0.07 (binomial std at 0.8)."""
    lines = [
        "| experiment | SAC + | dim | at 3/4 (steps) | end (steps) | gain [95 % CI] | verdict |",
        "|---|---|---|---|---|---|---|",
    ]
    for c in cells:
        half = int(c.timesteps * at)
        pairs = [
            (_window_mean(curve, half, width), _window_mean(curve, c.timesteps, width))
            for curve in c.curves.values()
        ]
        pairs = [(a, b) for a, b in pairs if a is not None and b is not None]
        if len(pairs) < MIN_SEEDS_FOR_INTERVALS:
            continue
        a, b = (np.array(x) for x in zip(*pairs, strict=True))
        gain = bootstrap_mean(list(b - a))
        word = (
            "still rising"
            if gain.low > 0 and gain.estimate >= tol
            else ("falling" if gain.high < 0 and gain.estimate <= -tol else "flat")
        )
        label = labels().get(c.method, c.method)
        lines.append(
            f"| {c.experiment} | {label} | {c.size} | {a.mean():.3f} ({half}) | {b.mean():.3f} ({c.timesteps}) | "
            f"{gain} | {word} (n={len(pairs)}) |"
        )
    return "\n".join(lines) + "\n" if len(lines) > 2 else ""


def state_scales(cells: list[Cell]) -> str:
    """How much the state SAC learned from varies, per configuration with runs that recorded it: the median over
    seeds of each run's median per-dimension std (raw, before ``--normalize-state``), with the seeds' range."""
    lines = [
        "| experiment | SAC + | dim | state std (median over seeds) [range] | runs |",
        "|---|---|---|---|---|",
    ]
    for c in cells:
        if c.state_std:
            v = list(c.state_std.values())
            label = labels().get(c.method, c.method)
            lines.append(
                f"| {c.experiment} | {label} | {c.size} | {np.median(v):.3g} [{min(v):.3g}, {max(v):.3g}] | {len(v)} |"
            )
    return "\n".join(lines) + "\n" if len(lines) > 2 else ""


def curve_styles(keys: list[tuple[str, int]]) -> dict[tuple[str, int], tuple[str, str]]:
    """(color, line style) of each (method, size) in the learning-curve figure: the color says the method
    (tab10, the same in every figure), the line style the state size (the largest solid, then dashed, dotted, dash-dot);
    ground truth is black and dotted. One color per configuration would run past tab10's ten once every method
    has two sizes, and two configurations would share a line."""
    from matplotlib import colormaps, colors

    # a fixed order (the paper's methods, then the others by name), so a method keeps its color in every figure
    paper = [m for m in dict.fromkeys(m for m, _ in PAPER_TABLE1) if m != "ground-truth"]
    methods = paper + sorted({k[0] for k in keys} - {*paper, "ground-truth"})
    method_colors = {m: colors.to_hex(colormaps["tab10"](i % 10)) for i, m in enumerate(methods)}
    sizes = sorted({k[1] for k in keys if k[0] != "ground-truth"}, reverse=True)
    size_styles = {sz: ("-", "--", ":", "-.")[i % 4] for i, sz in enumerate(sizes)}
    return {
        k: ("black", ":") if k[0] == "ground-truth" else (method_colors[k[0]], size_styles[k[1]])
        for k in keys
    }


def plot_curves(cells: list[Cell], path: Path, names: list[str] | None = None) -> None:
    """The paper's Figure 3: success rate against env steps, one panel per experiment, mean line and shaded
    95 % bootstrap band over seeds for every configuration. ``names``: one legend label per cell (default: the
    method and size), for cells of one configuration that differ otherwise (e.g. the demonstrations)."""
    import matplotlib  # only the figures need it (~1 s to import): plans and dry runs do not pay it

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    exps = [e for e in EXPERIMENTS if any(c.experiment == e for c in cells)]
    if not exps:
        return
    gt = [c for c in cells if c.method == "ground-truth"]
    fig, axes = plt.subplots(1, len(exps), figsize=(6.2 * len(exps), 4.2), squeeze=False, sharey=True)
    styles = curve_styles(sorted({(c.method, c.size) for c in cells}))
    named = dict(zip(map(id, cells), names, strict=True)) if names is not None else {}
    # one color per name when named, else per configuration
    name_colors = {n: plt.get_cmap("tab10")(i % 10) for i, n in enumerate(dict.fromkeys(names or []))}
    for ax, e in zip(axes[0], exps, strict=True):
        for c in [c for c in cells if c.experiment == e] + (gt if e != "reacher" else []):
            steps = sorted(set.intersection(*(set(x) for x, _ in c.curves.values())))
            y = np.array([[dict(zip(x, r, strict=True))[s] for s in steps] for x, r in c.curves.values()])
            band = [bootstrap_mean(col) for col in y.T]
            label = named.get(id(c)) or f"{labels().get(c.method, c.method)}" + (
                "" if c.method == "ground-truth" else f"-{c.size}"
            )
            col, ls = (name_colors[named[id(c)]], "-") if named else styles[(c.method, c.size)]
            ax.plot(
                steps,
                y.mean(0),
                color=col,
                label=f"{label} (n={len(y)})",
                ls=ls,
            )
            ax.fill_between(steps, [b.low for b in band], [b.high for b in band], color=col, alpha=0.15, lw=0)
        ax.set_title(f"SAC on {e}: success rate of the deterministic policy")
        ax.set_xlabel("env steps")
        ax.grid(alpha=0.3)
        ax.set_ylim(-0.02, 1.02)
    axes[0][0].set_ylabel("success rate (50 episodes)")
    for ax in axes[0]:  # one legend per panel: a cell can have other seed counts on each experiment
        ax.legend(loc="upper left", fontsize=7)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _merge_epoch_rows(rows: list[dict[str, str]]) -> list[dict[str, str]]:
    """Lightning logs a validation epoch's loss at the last step of the epoch and callbacks log at the next one:
    join such neighbouring rows, so each epoch is one row with its loss, quality and wall time."""
    out: list[dict[str, str]] = []
    for r in rows:
        prev = out[-1] if out else None
        if (
            prev is not None
            and int(r["step"]) == int(prev["step"]) + 1
            and not any(prev.get(k) and r.get(k) for k in r if k != "step")
        ):
            prev.update({k: v for k, v in r.items() if k != "step" and v})
        else:
            out.append(dict(r))
    return out


def plot_pretraining(results: Path, path: Path) -> bool:
    """Pretraining curves from ``{results}/pretrain/*.csv`` against wall time: validation loss, and the
    nearest-neighbour read-out R² of the joint angle θ1 (cos) and of the joint velocities. False if none."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    files = sorted((results / "pretrain").glob("*.csv"))
    curves = []
    for f in files:
        with f.open() as fh:
            rows = _merge_epoch_rows(list(csv.DictReader(fh)))
        rows = [r for r in rows if r.get("time/wall_s") and r.get("val/loss")]
        if rows:
            curves.append((f.stem, rows))
    if not curves:
        return False
    panels = (
        ("val/loss", "validation loss (log)"),
        ("quality/knn_probe_r2_cos_theta1", "KNN read-out R², cos θ1"),
        ("quality/knn_probe_r2_dtheta1", "KNN read-out R², θ̇1"),
        ("quality/knn_probe_r2_dtheta2", "KNN read-out R², θ̇2"),
    )
    fig, axes = plt.subplots(1, len(panels), figsize=(4.2 * len(panels), 3.6 + 0.18 * len(curves)))
    tab20 = plt.get_cmap("tab20")
    colours = [tab20(i) for i in range(tab20.N)]
    for i, (name, rows) in enumerate(curves):
        # One colour per fit in every panel (each axis would restart its own cycle), and one legend for them all:
        # every fit has a validation loss, only some logged the read-outs.
        for ax, (key, _) in zip(axes, panels, strict=True):
            pts = [(float(r["time/wall_s"]) / 60, float(r[key])) for r in rows if r.get(key)]
            if pts:
                ax.plot(*zip(*pts, strict=True), marker=".", color=colours[i % len(colours)], label=name)
    for ax, (_, title) in zip(axes, panels, strict=True):
        ax.set_title(title, fontsize=10)
        ax.set_xlabel("wall time (min, one thread)")
        ax.grid(alpha=0.3)
    axes[0].set_yscale("log")
    fig.legend(*axes[0].get_legend_handles_labels(), loc="lower center", ncol=4, fontsize=7, frameon=False)
    fig.tight_layout(rect=(0, 0.045 * ((len(curves) + 3) // 4), 1, 1))
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return True


def transfer_fields(cell: Cell, budget: str, command: str, key: str = "sac") -> dict[str, Any]:
    """The ``transfer`` entry a card gets from one configuration's runs, under ``key``."""
    vals = [cell.finals[s] for s in sorted(cell.finals)]
    ci = bootstrap_mean(vals) if len(vals) >= MIN_SEEDS_FOR_INTERVALS else None
    return {
        key: {
            "experiment": cell.experiment,
            "success_rate": float(np.mean(vals)),
            "success_rate_std": float(np.std(vals, ddof=1)) if len(vals) > 1 else 0.0,
            "success_rate_ci95": [ci.low, ci.high] if ci is not None else None,
            "per_seed": dict(zip(map(str, sorted(cell.finals)), vals, strict=True)),
            "seeds": sorted(cell.finals),
            "timesteps": cell.timesteps,
            "eval_episodes": 50,
            "budget": budget,
            "command": command,
        }
    }


def is_zoo_setting(cell: Cell) -> bool:
    """Whether ``cell``'s runs are the ``zoo`` budget's SAC (its step count, every other setting SAC's default):
    the results every shipped card holds under ``transfer.sac``, so that column of ``srlfd zoo list`` measures the
    same thing on every card."""
    return cell.timesteps == BUDGETS["zoo"].timesteps and not cell.sac_settings


def shipped_transfer_key(cell: Cell) -> str | None:
    """Where a shipped card keeps ``cell``'s result: ``sac`` for the zoo budget's SAC, ``sac-40k`` for the same SAC
    run longer (SRLfD's curves flatten later than the zoo budget's 20 000 steps), ``None`` for other SAC settings
    (``--normalize-state``, another update schedule: a side experiment, not a property of the encoder)."""
    if cell.sac_settings:
        return None
    if is_zoo_setting(cell):
        return "sac"
    return f"sac-{steps_tag(cell.timesteps)}"


def update_cards(
    cells: list[Cell], budget: str, command: str, registries: list[Path]
) -> tuple[list[str], list[Cell]]:
    """Write each configuration's transfer result onto the cards of the very encoder its runs used (same
    sha256) in ``registries``; returns the names updated and the cells held back from the shipped zoo (other SAC
    settings, e.g. ``--normalize-state``). On the shipped cards a longer run goes under its own key
    (:func:`shipped_transfer_key`), beside the zoo budget's ``sac``."""
    updated: list[str] = []
    held_back: list[Cell] = []
    zoo = shipped_zoo().resolve()
    for folder in registries:
        if not folder.is_dir():
            continue
        by_sha = {c.get("sha256"): c["name"] for c in list_encoders(registry=folder)}
        for cell in cells:
            key = shipped_transfer_key(cell) if folder.resolve() == zoo else "sac"
            if key is None:
                held_back += [cell] if cell.encoder_sha256 & by_sha.keys() else []
                continue
            for sha in cell.encoder_sha256:
                if sha in by_sha and len(cell.encoder_sha256) == 1:
                    update_card(
                        by_sha[sha],
                        {"transfer": transfer_fields(cell, budget, command, key)},
                        registry=folder,
                    )
                    updated.append(by_sha[sha])
    return updated, held_back


def report(
    results: Path,
    out: Path,
    budget: str,
    last: int = 1,
    timesteps: int | None = None,
    cards: list[Path] | None = None,
) -> str:
    """Table 1, the comparisons and the curves from the committed results; returns the Markdown written."""
    cells = load_results(results, last, timesteps)
    if not cells:
        where = "" if results.is_dir() else f" ({results.resolve()} does not exist: run from the checkout)"
        raise SrlfdError(
            f"no finished SAC results under {results}{where}; run `srlfd reproduce reacher --budget "
            f"{budget}` first (it copies each run's summary there)"
        )
    steps = sorted({c.timesteps for c in cells})
    header = (
        f"Reacher transfer (Table 1 form): final success rate of the deterministic policy over 50 episodes "
        f"after {'/'.join(map(str, steps))} SAC steps; mean ± std [95 % bootstrap CI of the mean], IQM (seeds) "
        f"(budget {budget}; last {last} evaluation(s); from {results})\n\n"
    )
    other = {
        f"{labels().get(c.method, c.method)}-{c.size} on {c.experiment}"
        if c.method != "ground-truth"
        else "ground truth": c.sac_settings
        for c in cells
        if c.sac_settings
    }
    if other:
        header += (
            "SAC settings other than `srlfd transfer sac`'s defaults: "
            + "; ".join(f"{name}: {', '.join(f'{k}={v}' for k, v in s.items())}" for name, s in other.items())
            + "\n\n"
        )
    text = header + table1(cells)
    comp = comparisons(cells)
    if comp:
        text += (
            "\nSRLfD minus each baseline of the same state size, and SRLfD-48 minus SRLfD-16 (difference of mean "
            "final success rates, 95 % bootstrap interval; holds = interval above 0, tie = it contains 0):\n\n"
            + comp
        )
    flat = flattening(cells)
    if flat:
        text += (
            "\nHas SAC flattened? What the last quarter of each run added: success rate over its last two "
            "evaluations minus over the two ending at 3/4 of the steps, paired by seed (mean gain, 95 % bootstrap "
            "interval; rising = interval above 0 and a gain of at least one episode in 50):\n\n" + flat
        )
    scales = state_scales(cells)
    if scales:
        text += (
            "\nScale of the state SAC learned from (median per-dimension standard deviation in each run's replay "
            "buffer; runs that recorded it):\n\n" + scales
        )
    out.mkdir(parents=True, exist_ok=True)
    (out / "table1.md").write_text(text)
    plot_curves(cells, out / "curves.png")
    plot_pretraining(results, out / "pretraining.png")
    if cards:
        command = f"srlfd reproduce reacher --budget {budget}"
        if timesteps is not None and timesteps != BUDGETS[budget].timesteps:
            command += f" --timesteps {timesteps}"
        names, held_back = update_cards(cells, budget, command, cards)
        if names:
            text += f"\ntransfer results written on {len(names)} cards: {', '.join(sorted(set(names)))}\n"
        if held_back:
            text += (
                f"\nshipped cards left as they are for {len(held_back)} configuration(s): their runs use SAC "
                "settings other than the zoo budget's (shipped cards hold its SAC only, at any length)\n"
            )
    return text


CARD_PATH_FIELDS = ("command", "config", "checkpoint")
"""Card fields that name files of the run: its command line, its resolved config, its best checkpoint."""


def portable_card(card: dict[str, Any], checkout: Path | None = None) -> dict[str, Any]:
    """``card`` as a clone reads it from its root: in :data:`CARD_PATH_FIELDS`, every path under ``checkout`` (the
    run's repository) made relative to it (``/home/me/srlfd/runs/x`` → ``runs/x``) and any config path cut to its
    repo-relative ``configs/reacher/…``, so a shipped card names no folder of the machine that exported it."""
    card = dict(card)
    prefix = None if checkout is None else str(checkout.resolve()).rstrip("/") + "/"
    for key in CARD_PATH_FIELDS:
        if isinstance(card.get(key), str):
            text = card[key] if prefix is None else card[key].replace(prefix, "")
            card[key] = re.sub(r"\S*/(configs/reacher/[\w.-]+\.yaml)", r"\1", text)
    return card


def ship_to_zoo(registry: Path) -> list[str]:
    """Copy every Reacher entry of ``registry`` into the shipped zoo (``srlfd.checkpoints``), weights first and the
    card last, each by an atomic rename; returns the names. Entries are checked (sha256) before they are copied."""
    zoo = shipped_zoo()
    names = []
    for card in list_encoders(registry=registry):
        if card.get("experiment") not in EXPERIMENTS:
            continue
        name = card["name"]
        # An entry caught mid-overwrite names its weights file on the card; the shipped copy is plain.
        weights = registry / str(card.get("weights") or f"{name}.safetensors")
        card = {k: v for k, v in card.items() if k != "weights"}
        # The class under its defining module's name (an entry exported by an older checkout may name a re-export,
        # e.g. srlfd.models.pca.PCAEncoder for srlfd.nn.PCAEncoder, which would pull in the training extra).
        cls = load_encoder(name, registry=registry).__class__
        card["class_path"] = f"{cls.__module__}.{cls.__qualname__}"
        # The command on the card names its config by the repo-relative path a clone has, not the run's checkout.
        card = portable_card(card)
        for src, suffix in ((weights, ".safetensors"), (None, ".json")):
            tmp = zoo / f".{name}{suffix}.tmp"
            if src is None:
                tmp.write_text(card_text(card))
            else:
                shutil.copyfile(src, tmp)
            os.replace(tmp, zoo / f"{name}{suffix}")
        names.append(name)
    return names


def reproduce(
    budget: Budget,
    budget_name: str,
    *,
    seeds: int,
    jobs: int,
    runs: Path,
    results: Path,
    registry: Path,
    cards: list[Path] | None = None,
    report_only: bool = False,
    ship: bool = False,
    last: int = 1,
    fit_args: list[str] | None = None,
    dry_run: bool = False,
) -> int:
    """Run every stage of ``budget`` not done yet (``jobs`` at a time), then write the report under
    ``<runs>/report``; returns 0. ``cards``: registry folders whose cards get the transfer results (``None``: the
    reproduction's registry, and the shipped zoo for the ``zoo`` budget). ``ship``: copy the reproduction's
    Reacher encoders into the shipped zoo first (maintainers)."""
    if cards is None:
        cards = [registry] + ([shipped_zoo()] if budget_name == "zoo" else [])
    t_start = time.perf_counter()
    if not report_only:
        p = plan(budget, seeds, runs, jobs, fit_args or [], registry=registry, results=results)
        logs = runs / "logs"
        for title, items in (("oracles", p.oracle), ("demos", p.demos)):
            print(f"[{title}]", flush=True)
            for label, argv, skip in items:
                if dry_run or skip:
                    print(
                        f"  {label}: {'skip, ' + skip if skip else 'would run'}: {shlex.join(argv)}",
                        flush=True,
                    )
                    continue
                log = logs / (
                    oracle_log_name(label.split()[1])
                    if title == "oracles"
                    else f"{label.replace(' ', '-')}.log"
                )
                _run(label, argv, log, registry)
        todo = [j for j in p.jobs if not j.skip]
        n_fit = sum(j.kind == "fit" for j in todo)
        print(
            f"[methods + sac] {len(p.fits)} fits ({n_fit} to run), {len(p.sac)} SAC runs "
            f"({len(p.sac) - len(todo) + n_fit} done already, {len(todo) - n_fit} to run), {jobs} at a time",
            flush=True,
        )
        if dry_run:
            for j in p.jobs:
                holder = None if j.skip else claims.held_by(_claim_path(j))
                status = (
                    f"skip, {j.skip}"
                    if j.skip
                    else f"running in another invocation ({holder})"
                    if holder
                    else "would run"
                )
                print(f"  {j.label}: {status}: {shlex.join(j.argv)}")
            return 0
        for j in p.fits:
            if j.skip:
                print(f"  {j.label}: skip, {j.skip}", flush=True)
        errors = execute_jobs(p.jobs, jobs, registry, runs)
        if errors:
            raise SrlfdError(f"{len(errors)} jobs failed; first: {errors[0]}")
    if ship:
        shipped = ship_to_zoo(registry)
        print(f"shipped {len(shipped)} encoders into the zoo: {', '.join(shipped)}", flush=True)
    text = report(results, runs / "report", budget_name, last, budget.timesteps, cards)
    print("\n" + text, flush=True)
    print(f"wrote {runs / 'report'}/table1.md and curves.png ({time.perf_counter() - t_start:.0f} s)")
    return 0
