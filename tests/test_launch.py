"""Issue 18 item 6: `--launcher local|slurm` runs the plan through submitit; the local executor is the same path."""

from __future__ import annotations

import json
import os
import sys
from pathlib import Path

import pytest

from srlfd.cli import main
from srlfd.launch import LaunchError, launch, make_executor

pytest.importorskip("submitit")


def _write(path: Path, text: str) -> list[str]:
    return [sys.executable, "-c", f"from pathlib import Path; Path({str(path)!r}).write_text({text!r})"]


def test_launch_runs_every_command_through_submitit_local(tmp_path: Path) -> None:
    commands = [_write(tmp_path / f"out{i}.txt", str(i)) for i in range(5)]
    outcomes = launch(commands, tmp_path / "submitit", "local", parallel=2, poll_s=0.1, progress=False)
    assert [(tmp_path / f"out{i}.txt").read_text() for i in range(5)] == ["0", "1", "2", "3", "4"]
    # 2 submitit jobs share the 5 commands round-robin (the local executor starts every job at once)
    assert len(outcomes) == 2 and [len(o.commands) for o in outcomes] == [3, 2]
    assert all(o.error is None and o.stdout.is_file() for o in outcomes)
    assert "[1/3]" in outcomes[0].stdout.read_text()  # the job's log has each command's progress


def test_launch_reports_failed_commands_after_the_others_ran(tmp_path: Path) -> None:
    bad = [sys.executable, "-c", "import sys; sys.exit(3)"]
    good = _write(tmp_path / "ok.txt", "ok")
    with pytest.raises(LaunchError, match=r"1 of 2 local job\(s\) failed:\n.*exit status 3.*sys.exit\(3\)"):
        launch([bad, good], tmp_path / "submitit", "local", parallel=2, poll_s=0.1, progress=False)
    assert (tmp_path / "ok.txt").read_text() == "ok"
    with pytest.raises(LaunchError, match="unknown launcher 'ray'"):
        launch([good], tmp_path / "submitit", "ray")


def test_slurm_executor_gets_the_resources_and_extra_parameters(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    with pytest.raises(LaunchError, match="srun and sbatch on PATH"):  # no SLURM here
        make_executor(tmp_path, "slurm")
    fake = tmp_path / "bin"
    fake.mkdir()
    (fake / "srun").write_text("#!/bin/sh\nexit 0\n")
    (fake / "srun").chmod(0o755)
    monkeypatch.setenv("PATH", f"{fake}:{os.environ['PATH']}")
    ex = make_executor(
        tmp_path, "slurm", parallel=8, timeout_min=90, slurm={"partition": "cpu", "slurm_account": "abc"}
    )
    p = ex._executor.parameters
    assert p["array_parallelism"] == 8 and p["cpus_per_task"] == 1 and p["time"] == 90
    text = ex._executor._make_submission_file_text("python -m srlfd.cli", "uid")
    assert "#SBATCH --partition=cpu" in text and "#SBATCH --account=abc" in text
    assert "#SBATCH --time=90" in text and "#SBATCH --job-name=srlfd" in text


def _reproduce(tmp_path: Path, name: str, *extra: str) -> tuple[str, dict]:
    out, report = tmp_path / f"runs-{name}", tmp_path / f"report-{name}"
    argv = ["reproduce", "ballistic", "--budget", "smoke", "--seeds", "1", "--sweep-seeds", "0"]
    assert main([*argv, "--out", str(out), "--report", str(report), *extra]) == 0
    table = (report / "table2a" / "table.md").read_text().replace(str(out), "RUNS")
    return table, json.loads((report / "summaries.json").read_text())


def _numbers(summary: dict, out: str) -> list[tuple[str, float]]:
    """(run folder relative to --out, its error) of every run of a summaries.json, sorted."""
    return sorted(
        (r["run_dir"].split(out, 1)[1], r.get("tracking_error", r.get("val_tracking_error_best")))
        for r in summary["runs"]
    )


def test_launcher_local_gives_the_same_table_as_jobs_1(tmp_path: Path) -> None:
    """The whole submitit path (one `--job I` process per job, 2 at once), as on SLURM; same numbers."""
    sequential, seq_summary = _reproduce(tmp_path, "seq", "--jobs", "1")
    launched, launch_summary = _reproduce(tmp_path, "local", "--launcher", "local", "--jobs", "2")
    assert "`srlfd-s4-k6` | 1 |" in sequential
    assert launched == sequential
    # every job's summaries came back from its process (<out>/jobs/job<I>.json)
    assert launch_summary["launcher"] == "local" and len(launch_summary["runs"]) == len(seq_summary["runs"])
    assert _numbers(launch_summary, "runs-local") == _numbers(seq_summary, "runs-seq")
    # --report-only (the last line of --dry-run, after a cluster ran the jobs) gathers the same summaries
    again, again_summary = _reproduce(tmp_path, "local", "--report-only")
    assert again == launched and _numbers(again_summary, "runs-local") == _numbers(seq_summary, "runs-seq")
    logs = list((tmp_path / "runs-local" / "launch" / "ballistic").glob("*_log.out"))
    # submitit's logs hold the `--job I` commands (one phase after the other; a job id is a pid, so the count of
    # files is not the number of jobs)
    assert logs and all("--job" in p.read_text() for p in logs)


def test_launcher_flags_are_checked(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    base = ["reproduce", "ballistic", "--budget", "smoke", "--out", str(tmp_path)]
    assert main([*base, "--launcher", "local", "--job", "0"]) == 2
    assert "does not go with --dry-run, --job or --report-only" in capsys.readouterr().err
    assert main([*base, "--launcher", "slurm", "--slurm", "partition"]) == 2
    assert "--slurm takes KEY=VALUE" in capsys.readouterr().err
