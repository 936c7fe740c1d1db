"""Run a list of independent job commands on this machine or on a SLURM cluster, through submitit, and wait.

``srlfd reproduce ballistic --launcher local|slurm`` uses it; any runner whose plan is a list of command lines
(``argv`` lists, each runnable alone, e.g. the ``--job I`` lines that ``--dry-run`` prints) can call it::

    from srlfd.launch import launch

    launch([["srlfd", "reproduce", "ballistic", "--job", "0"], ...], folder="runs/launch", launcher="slurm",
           parallel=32, slurm={"partition": "cpu"})

* ``launcher="slurm"``: one SLURM array of ``len(commands)`` tasks, at most ``parallel`` running at once
  (``slurm_array_parallelism``); ``timeout_min``, ``cpus_per_task``, ``mem_gb`` and any ``slurm_*`` parameter of
  submitit (``slurm={"partition": "cpu", "additional_parameters": {...}}``) are passed through.
* ``launcher="local"``: submitit's local executor, the same submission path as SLURM with local processes
  instead of nodes (what the tests run). It starts every job at once, so the commands are dealt round-robin
  into ``parallel`` jobs, each running its share one after another (keep a plan sorted longest first).

submitit's files (pickled jobs, one ``*_log.out`` / ``*_log.err`` per job with the commands' output) go under
``folder``. :func:`launch` returns when every job has ended; it raises :class:`LaunchError` naming each failed
command and its log when any failed (the others still ran to the end).

Needs ``submitit`` (the ``train`` extra).
"""

from __future__ import annotations

import os
import subprocess
import sys
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from srlfd.errors import SrlfdError

__all__ = [
    "LAUNCHERS",
    "JobOutcome",
    "LaunchError",
    "launch",
    "make_executor",
    "python_command",
    "run_commands",
]

LAUNCHERS = ("local", "slurm")
"""The submitit executors :func:`launch` drives (``AutoExecutor(cluster=...)``)."""
DEFAULT_TIMEOUT_MIN = 24 * 60
"""Per-job wall-clock limit (minutes). submitit's own local default is 2 minutes, far too short for training."""


class LaunchError(SrlfdError):
    """One or more launched jobs failed; the message lists them with their logs."""


@dataclass(frozen=True)
class JobOutcome:
    """What one submitit job did: its commands, its id, where its output is, and the error if it failed."""

    job_id: str
    commands: list[list[str]]
    stdout: Path
    stderr: Path
    error: str | None = None


def run_commands(commands: Sequence[Sequence[str]], env: Mapping[str, str] | None = None) -> int:
    """Run ``commands`` one after another in this process's working folder; stop at the first failure.

    What each submitit job executes: output goes to the job's own log. Returns the number of commands run.

    Raises:
        subprocess.CalledProcessError: a command exited non-zero (submitit marks the job failed).
    """
    full_env = {**os.environ, **(env or {})}
    for i, argv in enumerate(commands, start=1):
        print(f"[{i}/{len(commands)}] {subprocess.list2cmdline(list(argv))}", flush=True)
        t0 = time.perf_counter()
        subprocess.run(list(argv), check=True, env=full_env)
        print(f"[{i}/{len(commands)}] done in {time.perf_counter() - t0:.1f} s", flush=True)
    return len(commands)


def _shares(commands: list[list[str]], n: int) -> list[list[list[str]]]:
    """Deal ``commands`` round-robin into at most ``n`` non-empty lists (longest-first plans stay balanced)."""
    n = max(1, min(n, len(commands)))
    return [commands[i::n] for i in range(n)]


def _reason(e: BaseException) -> str:
    """One line for a failed job: the command's exit status when submitit's traceback has it."""
    lines = [ln.strip() for ln in str(e).splitlines() if ln.strip()]
    for ln in reversed(lines):
        if "returned non-zero exit status" in ln or "timed out" in ln.lower():
            return ln
    return f"{type(e).__name__}: {lines[0] if lines else ''}"


def make_executor(
    folder: str | Path,
    launcher: str,
    *,
    parallel: int = 1,
    name: str = "srlfd",
    timeout_min: int = DEFAULT_TIMEOUT_MIN,
    cpus_per_task: int = 1,
    mem_gb: float | None = None,
    slurm: Mapping[str, Any] | None = None,
) -> Any:
    """The ``submitit.AutoExecutor`` :func:`launch` submits to, its parameters set (see :func:`launch`)."""
    if launcher not in LAUNCHERS:
        raise LaunchError(f"unknown launcher {launcher!r}; choose one of {', '.join(LAUNCHERS)}")
    from srlfd.extras import require

    submitit: Any = require("submitit", f"--launcher {launcher}")
    try:
        executor = submitit.AutoExecutor(folder=Path(folder), cluster=launcher)
    except RuntimeError as e:  # SLURM's tools are not on PATH
        raise LaunchError(
            f"--launcher {launcher}: {e} (submit from a machine with SLURM's srun and sbatch on PATH, or use "
            "--launcher local)"
        ) from None
    params: dict[str, Any] = {
        "name": name,
        "timeout_min": timeout_min,
        "cpus_per_task": cpus_per_task,
        "slurm_array_parallelism": parallel,
    }
    if mem_gb is not None:
        params["mem_gb"] = mem_gb
    params.update({f"slurm_{k.removeprefix('slurm_')}": v for k, v in (slurm or {}).items()})
    executor.update_parameters(**params)
    return executor


def launch(
    commands: Sequence[Sequence[str]],
    folder: str | Path,
    launcher: str = "local",
    *,
    parallel: int = 1,
    name: str = "srlfd",
    timeout_min: int = DEFAULT_TIMEOUT_MIN,
    cpus_per_task: int = 1,
    mem_gb: float | None = None,
    env: Mapping[str, str] | None = None,
    slurm: Mapping[str, Any] | None = None,
    poll_s: float = 1.0,
    progress: bool = True,
) -> list[JobOutcome]:
    """Run every command (an ``argv`` list) as submitit jobs of ``launcher`` and wait for all of them.

    Args:
        commands: the independent jobs, each a complete command line (``[sys.executable, "-m", ...]`` runs
            them with this interpreter, which a cluster node must also reach, e.g. on a shared file system).
        folder: submitit's folder (job pickles and logs), created.
        launcher: ``local`` (submitit's local executor: processes on this machine) or ``slurm``.
        parallel: at most this many jobs at once (local: processes; slurm: the array's parallelism).
        name: the job name (SLURM ``--job-name``).
        timeout_min, cpus_per_task, mem_gb: per job (``mem_gb`` SLURM only).
        env: variables added to each command's environment (e.g. ``{"OMP_NUM_THREADS": "1"}``).
        slurm: more submitit SLURM parameters without their ``slurm_`` prefix (``partition``, ``account``,
            ``qos``, ``additional_parameters``…); ignored by the local launcher.
        poll_s: how often to look at the jobs' states.
        progress: print one line each time a job ends.

    Returns:
        One :class:`JobOutcome` per submitit job, in submission order.

    Raises:
        LaunchError: an unknown launcher, or jobs that failed (after every job has ended).
    """
    if launcher not in LAUNCHERS:
        raise LaunchError(f"unknown launcher {launcher!r}; choose one of {', '.join(LAUNCHERS)}")
    if parallel < 1:
        raise LaunchError(f"parallel must be positive, got {parallel}")
    argvs = [[str(a) for a in c] for c in commands]
    if not argvs:
        return []
    executor = make_executor(
        folder,
        launcher,
        parallel=parallel,
        name=name,
        timeout_min=timeout_min,
        cpus_per_task=cpus_per_task,
        mem_gb=mem_gb,
        slurm=slurm,
    )
    folder = Path(folder)
    # SLURM: one array task per command. Local: every job starts at once, so `parallel` jobs share the commands.
    shares = [[c] for c in argvs] if launcher == "slurm" else _shares(argvs, parallel)
    jobs = executor.map_array(run_commands, shares, [dict(env or {})] * len(shares))
    if progress:
        print(
            f"submitted {len(argvs)} command(s) as {len(jobs)} {launcher} job(s) "
            f"(ids {jobs[0].job_id}…{jobs[-1].job_id}); logs under {folder}/",
            flush=True,
        )
    outcomes: dict[int, JobOutcome] = {}
    t0 = time.perf_counter()
    while len(outcomes) < len(jobs):
        for i, job in enumerate(jobs):
            if i in outcomes or not job.done():
                continue
            error = None
            try:
                job.result()
            except Exception as e:  # noqa: BLE001 - a failed job is reported below, with its log
                error = _reason(e)
            outcomes[i] = JobOutcome(
                str(job.job_id), shares[i], Path(job.paths.stdout), Path(job.paths.stderr), error
            )
            if progress:
                state = "failed" if error else "done"
                print(
                    f"[{len(outcomes)}/{len(jobs)} {time.perf_counter() - t0:6.1f} s] job {job.job_id} "
                    f"{state} ({len(shares[i])} command(s))",
                    flush=True,
                )
        if len(outcomes) < len(jobs):
            time.sleep(poll_s)
    ordered = [outcomes[i] for i in range(len(jobs))]
    failed = [o for o in ordered if o.error]
    if failed:
        lines = [
            f"- job {o.job_id} ({o.error}); log {o.stderr}: "
            + "; ".join(subprocess.list2cmdline(c) for c in o.commands)
            for o in failed
        ]
        raise LaunchError(f"{len(failed)} of {len(ordered)} {launcher} job(s) failed:\n" + "\n".join(lines))
    return ordered


def python_command(*args: str) -> list[str]:
    """``[sys.executable, "-m", "srlfd.cli", *args]``: an ``srlfd`` command line run by this interpreter."""
    return [sys.executable, "-m", "srlfd.cli", *args]
