"""Issue 11: parallel jobs give the same tables as a sequential run, and the plan can be handed to a scheduler."""

from __future__ import annotations

import shlex

from srlfd.cli import main


def _table(tmp_path, name, *extra):
    out, report = tmp_path / f"runs-{name}", tmp_path / f"report-{name}"
    argv = [
        "reproduce",
        "ballistic",
        "--budget",
        "smoke",
        "--seeds",
        "2",
        "--sweep-seeds",
        "0",
        "--out",
        str(out),
        "--report",
        str(report),
        *extra,
    ]
    assert main(argv) == 0
    return (report / "table2a" / "table.md").read_text()


def test_jobs_2_gives_the_same_table_as_jobs_1(tmp_path):
    sequential = _table(tmp_path, "seq", "--jobs", "1")
    parallel = _table(tmp_path, "par", "--jobs", "2")
    assert "`srlfd-s4-k6` | 2 |" in sequential
    assert parallel == sequential


def test_dry_run_commands_rebuild_the_same_table(tmp_path, capsys):
    """What a SLURM array would do: run every printed `--job I` line, then the `--report-only` line."""
    direct = _table(tmp_path, "direct")
    capsys.readouterr()
    out, report = tmp_path / "runs-array", tmp_path / "report-array"
    base = [
        "reproduce",
        "ballistic",
        "--budget",
        "smoke",
        "--seeds",
        "2",
        "--sweep-seeds",
        "0",
        "--out",
        str(out),
        "--report",
        str(report),
    ]
    assert main([*base, "--dry-run"]) == 0
    lines = [
        line.split("   #")[0] for line in capsys.readouterr().out.splitlines() if line.startswith("srlfd ")
    ]
    assert len(lines) > 2 and lines[-1].endswith("--report-only")
    for line in lines:
        assert main(shlex.split(line)[1:]) == 0
    assert (report / "table2a" / "table.md").read_text() == direct.replace(
        str(tmp_path / "runs-direct"), str(out)
    )
