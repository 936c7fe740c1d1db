"""The committed ballistic quick runs (`results/ballistic-quick/`, the `--out` of `srlfd reproduce ballistic
--budget quick`) are what the reproduction resumes from: every job record matches today's plan, command and budget
(so a re-run skips it), its runs are there with every seed, and its encoders' cards hold the config the
reproduction writes today."""

from __future__ import annotations

import json
import re
from pathlib import Path

import pytest
import yaml
from doc_blocks import doc_block
from test_zoo import _leaves  # one flattening of a nested config, shared with the zoo's card tests

import srlfd.ballistic_budgets as bb
import srlfd.reproduce.ballistic as rb

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "results" / "ballistic-quick"
SEEDS = (bb.DEFAULT_SEEDS["quick"], bb.DEFAULT_SWEEP_SEEDS["quick"], bb.DEFAULT_WIDE_SEEDS["quick"])
COMMAND = rb.reproduce_command("quick", SEEDS[0], SEEDS[1], 0.0, SEEDS[2])
JOBS = [job for phase in rb.plan(*SEEDS) for job in phase]
RECORDS = sorted(RESULTS.glob("jobs/job*.json"))


def test_there_are_committed_records() -> None:
    assert RECORDS, f"no job records under {RESULTS}/jobs"


@pytest.mark.parametrize("record", RECORDS, ids=[p.stem for p in RECORDS])
def test_a_committed_job_is_skipped_by_a_rerun_and_has_its_runs(record: Path) -> None:
    i = int(record.stem.removeprefix("job"))
    runs = rb._job_record(RESULTS, i, COMMAND, JOBS[i], "quick")
    assert runs is not None, (
        f"{record.name} is not job {i} of `{COMMAND}` at today's budget: a re-run would redo it"
    )
    assert len(runs) == len(JOBS[i]["members"])
    for run in runs:
        if run.get("run_dir"):  # <out>/{pretrain,transfer}/…/seed<N>, committed with its TensorBoard file
            parts = Path(run["run_dir"]).parts
            k = max(j for j, part in enumerate(parts) if part in ("pretrain", "transfer"))
            folder = RESULTS.joinpath(*parts[k:])
            assert list(folder.glob("events.out.tfevents.*")), (
                f"{folder}: missing or without a TensorBoard file"
            )
        if run.get("phase") != "pretrain":
            assert run["budget"] == "quick"


SRLFD_CARDS = sorted(RESULTS.glob("registry/seed*/srlfd-ballistic-*.json"))


@pytest.mark.parametrize("card_path", SRLFD_CARDS, ids=[f"{p.parent.name}-{p.stem}" for p in SRLFD_CARDS])
def test_an_exported_card_holds_the_config_the_reproduction_writes_today(card_path: Path) -> None:
    card = json.loads(card_path.read_text())
    match = re.fullmatch(r"srlfd-ballistic-s(\d+)-k(\d+)", card_path.stem)
    assert match and card["command"] == COMMAND and card["budget"] == "quick"
    ours = rb.fit_config(int(match.group(2)), int(match.group(1)), card["seed"], "quick")
    assert _leaves(yaml.safe_load(card["config"])) == _leaves(ours), (
        f"{card_path}: config differs from today's"
    )
    assert card["tasks"] == int(match.group(2)) and card["state_dim"] == int(match.group(1))


@pytest.mark.skipif(len(RECORDS) < len(JOBS), reason="the committed quick reproduction is not complete")
def test_readme_table2_is_the_report_of_the_committed_runs(tmp_path: Path) -> None:
    tables, _ = rb._tables(RESULTS, tmp_path, *SEEDS)
    ours = [line for table in tables.values() for line in table.splitlines() if line.startswith("|")]
    readme = [
        line for line in doc_block(ROOT / "README.md", "table2:quick").splitlines() if line.startswith("|")
    ]
    assert readme == ours, (
        "README's Table 2 is stale: paste `srlfd reproduce ballistic --budget quick --out results/ballistic-quick "
        "--report-only`"
    )


def test_report_only_on_a_folder_without_runs_is_one_line_not_a_traceback(
    tmp_path, monkeypatch, capsys
) -> None:
    """`srlfd reproduce ballistic --report-only` where no job of the plan finished used to die in a
    FileNotFoundError traceback (copying the main runs into the sweep folders); now it is a one-line error naming
    the fix. Without --out on a checkout that has the committed quick run, it reports that run instead."""
    from srlfd.cli import main

    monkeypatch.chdir(tmp_path)
    assert main(["reproduce", "ballistic", "--out", "empty", "--report-only"]) != 0
    err = capsys.readouterr().err
    assert "no finished job of `srlfd reproduce ballistic --budget quick" in err and "under empty/jobs" in err
    assert rb.COMMITTED_REPORT in err and "Traceback" not in err
    seen: list[str] = []
    monkeypatch.setattr(
        rb, "reproduce", lambda budget, seeds, sweep, out, *a, **kw: seen.append(str(out)) or {}
    )
    assert main(["reproduce", "ballistic", "--report-only"]) == 0  # nothing committed here: runs
    jobs = tmp_path / rb.COMMITTED_OUT / "jobs"
    jobs.mkdir(parents=True)
    (jobs / "job0.json").write_text("{}")
    assert main(["reproduce", "ballistic", "--report-only"]) == 0
    assert (
        main(["reproduce", "ballistic", "--budget", "smoke", "--report-only"]) == 0
    )  # not the committed budget
    assert main(["reproduce", "ballistic", "--out", "mine", "--report-only"]) == 0
    assert seen == ["runs", rb.COMMITTED_OUT, "runs", "mine"]
    assert f"reporting the committed quick run in {rb.COMMITTED_OUT}" in capsys.readouterr().err
