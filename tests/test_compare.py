"""``srlfd compare`` and the run layout: synthetic TensorBoard event files with known values."""

from __future__ import annotations

import csv
import math
import statistics
from pathlib import Path

import numpy as np
import pytest

from srlfd.cli import main
from srlfd.compare import Run, _fmt, align_curves, load_runs, report
from srlfd.errors import SrlfdError
from srlfd.runs import group_name, make_logger, run_dir, sb3_logger, summary_writer

METRIC = "val/tracking_error"
# Values exactly representable in float32 (event files store simple_value as float32): exact arithmetic below.
SERIES = {
    ("srlfd", 4, 6): {0: [4.0, 2.0, 1.0, 0.5], 1: [4.0, 3.0, 1.5, 1.0], 2: [8.0, 2.0, 2.0, 1.25]},
    ("random", 4, None): {0: [9.0, 8.0, 7.0, 6.0], 1: [9.0, 8.0, 6.5, 5.5]},
}


def _write(
    root: Path, method: str, s: int, k: int | None, seed: int, values: list[float], step0: int = 0
) -> Path:
    w = summary_writer(root, "transfer", "ballistic", method, s, k, seed, {"budget": "quick"})
    for i, v in enumerate(values):
        w.add_scalar(METRIC, v, global_step=step0 + 10 * i)
        w.add_scalar("train/loss", 2 * v, global_step=step0 + 10 * i)
    w.close()
    return run_dir(root, "transfer", "ballistic", method, s, k, seed)


@pytest.fixture
def runs_root(tmp_path: Path) -> Path:
    root = tmp_path / "runs"
    for (m, s, k), seeds in SERIES.items():
        for seed, vals in seeds.items():
            _write(root, m, s, k, seed, vals, step0=seed)  # seeds evaluate at slightly different steps
    return root


def _csv(out: Path) -> dict[str, dict[str, str]]:
    with (out / "table.csv").open() as fh:
        return {row["group"]: row for row in csv.DictReader(fh)}


def _event_file(path: Path) -> Path:
    (f,) = path.glob("events.out.tfevents.*")
    return f


def test_layout_names() -> None:
    assert group_name("srlfd", 4, 6) == "srlfd-s4-k6"
    assert group_name("kalman") == "kalman"
    assert run_dir("runs", "transfer", "reacher-noisy", "pca", 16, seed=3) == Path(
        "runs/transfer/reacher-noisy/pca-s16/seed3"
    )
    with pytest.raises(SrlfdError, match="valid run-folder name"):
        run_dir("runs", "transfer", "ballistic", "a/b")
    with pytest.raises(SrlfdError, match="contradicts"):
        summary_writer("runs", "transfer", "ballistic", "srlfd", 4, seed=0, hparams={"seed": 1})


def test_table_numbers_grouping_and_last(runs_root: Path, tmp_path: Path) -> None:
    out = tmp_path / "out"
    md = report(
        runs_root / "transfer", out, metric=METRIC, last=2, paper={"ballistic/srlfd-s4-k6": [1.0, 0.5]}
    )
    rows = _csv(out)
    assert set(rows) == {
        "ballistic/srlfd-s4-k6",
        "ballistic/random-s4",
    }  # seeds grouped, seed folder stripped
    finals = [0.75, 1.25, 1.625]  # mean of the last 2 values of each seed
    srlfd = rows["ballistic/srlfd-s4-k6"]
    assert int(srlfd["n_seeds"]) == 3 and srlfd["seeds"] == "0;1;2"
    assert float(srlfd["mean"]) == pytest.approx(statistics.mean(finals), abs=1e-12)
    assert float(srlfd["std"]) == pytest.approx(statistics.stdev(finals), abs=1e-12)  # sample std, ddof=1
    assert [float(v) for v in srlfd["values"].split(";")] == finals
    assert float(srlfd["paper"]) == 1.0 and float(srlfd["paper_std"]) == 0.5
    rnd = rows["ballistic/random-s4"]
    assert float(rnd["mean"]) == 6.25 and float(rnd["std"]) == pytest.approx(statistics.stdev([6.5, 6.0]))
    assert int(rnd["last_step_min"]) == 30 and int(rnd["last_step_max"]) == 31
    # the markdown table carries the same numbers, 3 significant figures, and the paper column
    assert "| `ballistic/srlfd-s4-k6` | 3 | 1.21 ± 0.439 | [0.750, 1.62] | 1.21 | 1.00 ± 0.500 |" in md
    assert "| `ballistic/random-s4` | 2 | 6.25 ± 0.354 | [6.00, 6.50] | 6.25 |  |" in md
    assert "ddof = 1" in md and (out / "table.md").read_text() == md

    # --last 1: the last evaluation only; scale multiplies everything
    report(runs_root / "transfer", out, metric=METRIC, last=1, scale=1e3)
    assert float(_csv(out)["ballistic/srlfd-s4-k6"]["mean"]) == pytest.approx(1e3 * (0.5 + 1.0 + 1.25) / 3)
    # --last larger than the run: all evaluations averaged, and said so
    md = report(runs_root / "transfer" / "ballistic", out, metric=METRIC, last=10)
    assert float(_csv(out)["random-s4"]["mean"]) == pytest.approx(
        (7.5 + 7.25) / 2
    )  # group keys relative to RUNDIR
    assert "only 4 evaluations (< --last 10)" in md
    # a note every seed of a group shares is one line for the group, not one per seed
    notes = md.split("Notes:")[1].split("\n\n")[0].strip().splitlines()
    assert len(notes) == len(set(notes)) and len(notes) < sum(
        1 for _ in (runs_root / "transfer").rglob("seed*")
    )
    assert any(line.startswith("- `srlfd-s4-k6`: all 3 seeds: only") for line in notes), notes


def test_pngs_written(runs_root: Path, tmp_path: Path) -> None:
    out = tmp_path / "out"
    report(runs_root, out, metric=METRIC, last=2, unit="m²", title="synthetic")
    for name in ("curves.png", "boxplot.png"):
        data = (out / name).read_bytes()
        assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 10_000


def test_single_seed_has_no_std_and_unseeded_folder(tmp_path: Path) -> None:
    w = summary_writer(tmp_path, "fit", "ballistic", "kalman")
    w.add_scalar(METRIC, 0.25, 0)
    w.close()
    from torch.utils.tensorboard import SummaryWriter

    w = SummaryWriter(str(tmp_path / "fit" / "ballistic" / "handmade"))  # not in the layout: no seed folder
    w.add_scalar(METRIC, 0.5, 0)
    w.close()
    md = report(tmp_path / "fit", tmp_path / "out", metric=METRIC)
    rows = _csv(tmp_path / "out")
    assert rows["ballistic/kalman"]["std"] == "" and "| `ballistic/kalman` | 1 | 0.250 |" in md
    assert rows["ballistic/handmade"]["seeds"] == ""


def test_curves_align_seeds_on_different_steps() -> None:
    a = Run("a", "g", 0, np.array([0, 10, 20]), np.array([0.0, 1.0, 2.0]), 2.0)
    b = Run("b", "g", 1, np.array([5, 15, 25]), np.array([0.5, 1.5, 2.5]), 2.5)
    grid, mean, std, count = align_curves([a, b])
    assert grid.tolist() == [0, 5, 10, 15, 20, 25]
    assert count.tolist() == [1, 2, 2, 2, 2, 1]  # no extrapolation outside a seed's own range
    assert mean.tolist() == pytest.approx([0.0, 0.5, 1.0, 1.5, 2.0, 2.5])
    assert std[1:5] == pytest.approx([0.0] * 4) and math.isnan(std[0]) and math.isnan(std[-1])


def test_corrupt_truncated_empty_runs_are_skipped(runs_root: Path, tmp_path: Path) -> None:
    base = runs_root / "transfer" / "ballistic"
    trunc = _event_file(base / "srlfd-s4-k6" / "seed1")
    trunc.write_bytes(trunc.read_bytes()[:-7])  # a writer killed mid-record
    bad = _event_file(base / "srlfd-s4-k6" / "seed2")
    data = bytearray(bad.read_bytes())
    data[len(data) // 2] ^= 0xFF  # a flipped byte: CRC failure
    bad.write_bytes(bytes(data))
    empty = base / "srlfd-s4-k6" / "seed7"
    empty.mkdir()
    (empty / "events.out.tfevents.0.host.1.0").write_bytes(b"")
    garbage = base / "random-s4" / "seed9"
    garbage.mkdir()
    (garbage / "events.out.tfevents.0.host.2.0").write_bytes(b"not an event file at all" * 10)

    md = report(runs_root, tmp_path / "out", metric=METRIC, last=1)
    rows = _csv(tmp_path / "out")
    assert (
        rows["transfer/ballistic/srlfd-s4-k6"]["seeds"] == "0"
        and rows["transfer/ballistic/random-s4"]["n_seeds"] == "2"
    )
    skipped = md.split("Skipped runs:")[1]
    assert "`transfer/ballistic/srlfd-s4-k6/seed1`: truncated" in skipped
    assert "`transfer/ballistic/srlfd-s4-k6/seed2`: corrupt" in skipped and "crc" in skipped
    assert "`transfer/ballistic/srlfd-s4-k6/seed7`: empty event file" in skipped
    assert "`transfer/ballistic/random-s4/seed9`:" in skipped
    runs, skipped_list = load_runs(runs_root, METRIC)
    assert len(runs) == 3 and len(skipped_list) == 4


def test_unknown_metric_lists_tags(runs_root: Path, tmp_path: Path) -> None:
    with pytest.raises(
        SrlfdError,
        match=r"'eval/success_rate'.*tags found: train/loss \(5 runs\), "
        r"val/tracking_error \(5 runs\)",
    ):
        report(runs_root, tmp_path / "out", metric="eval/success_rate")
    # a metric that only some runs have: those without it are skipped, naming their tags
    w = summary_writer(runs_root, "transfer", "ballistic", "pca", 4, seed=0)
    w.add_scalar("other/tag", 1.0, 0)
    w.close()
    md = report(runs_root, tmp_path / "out", metric=METRIC)
    assert "`transfer/ballistic/pca-s4/seed0`: no scalar 'val/tracking_error'; its tags: other/tag" in md


def test_table_gives_iqm_and_bootstrap_interval(tmp_path: Path) -> None:
    """IQM and the 95 % bootstrap CI of the mean sit beside mean ± std (rliable's few-seed statistics)."""
    from srlfd.stats import bootstrap_mean, iqm

    root = tmp_path / "runs"
    finals = [1.0, 1.0, 1.0, 2.0, 100.0]  # one outlying seed: the IQM ignores it, the mean does not
    for seed, v in enumerate(finals):
        _write(root, "srlfd", 4, 6, seed, [v])
    _write(root, "kalman", 4, None, 0, [0.25])
    out = tmp_path / "out"
    md = report(root / "transfer", out, metric=METRIC, paper={"ballistic/srlfd-s4-k6": [17.1, 7.46]})
    row = _csv(out)["ballistic/srlfd-s4-k6"]
    ci = bootstrap_mean(finals)
    assert float(row["iqm"]) == pytest.approx(iqm(finals)) == pytest.approx(4 / 3)  # mean of 1, 1, 2
    assert float(row["ci_low"]) == pytest.approx(ci.low) and float(row["ci_high"]) == pytest.approx(ci.high)
    assert ci.low < float(row["mean"]) < ci.high and float(row["mean"]) == pytest.approx(21.0)
    assert f"| 5 | 21.0 ± 44.2 | [{_fmt(ci.low)}, {_fmt(ci.high)}] | 1.33 | 17.1 ± 7.46 |" in md
    one = _csv(out)["ballistic/kalman-s4"]  # one seed: no interval, the IQM is the value
    assert one["ci_low"] == one["ci_high"] == "" and float(one["iqm"]) == 0.25
    assert "| `ballistic/kalman-s4` | 1 | 0.250 | – | 0.250 |" in md
    assert "percentile-bootstrap" in md and "interquartile mean" in md


def test_cli(
    runs_root: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    paper = tmp_path / "paper.json"
    paper.write_text('{"ballistic/random-s4": 6.0, "ballistic/nope": 1}')
    rc = main(
        [
            "compare",
            str(runs_root / "transfer"),
            "--last",
            "2",
            "--out",
            str(tmp_path / "o"),
            "--paper",
            str(paper),
        ]
    )
    out = capsys.readouterr().out
    assert rc == 0 and "| `ballistic/random-s4` | 2 | 6.25 ± 0.354 | [6.00, 6.50] | 6.25 | 6.00 |" in out
    assert "95% CI of the mean | IQM | paper |" in out
    assert "Paper values matching no group: `ballistic/nope`" in out
    assert main(["compare", str(tmp_path / "missing"), "--out", str(tmp_path / "o")]) == 2
    assert "does not exist" in capsys.readouterr().err
    # without --out the report goes to report/<the run folder's name> under the working directory
    monkeypatch.chdir(tmp_path)
    assert main(["compare", str(runs_root / "transfer"), "--last", "2"]) == 0
    assert (tmp_path / "report" / "transfer" / "table.md").is_file()
    assert "to report/transfer" in capsys.readouterr().out


def _hparams_session(path: Path) -> tuple[str, dict[str, object]]:
    """The HParams session-start info written in a run folder: (group name, hparams)."""
    from tensorboard.backend.event_processing.event_file_loader import EventFileLoader
    from tensorboard.plugins.hparams import metadata

    for f in path.glob("events.out.tfevents.*"):
        for ev in EventFileLoader(str(f)).Load():
            for v in ev.summary.value:
                if v.tag == metadata.SESSION_START_INFO_TAG:
                    info = metadata.parse_session_start_info_plugin_data(v.metadata.plugin_data.content)
                    values = {
                        k: x.WhichOneof("kind") and getattr(x, x.WhichOneof("kind"))
                        for k, x in info.hparams.items()
                    }
                    return info.group_name, values
    raise AssertionError(f"no hparams session in {path}")


def test_lightning_and_sb3_loggers_write_in_the_layout(tmp_path: Path) -> None:
    logger = make_logger(
        tmp_path, "fit", "ballistic", "srlfd", 4, 6, seed=2, hparams={"budget": "quick", "lr": 1e-4}
    )
    expected = tmp_path / "fit" / "ballistic" / "srlfd-s4-k6" / "seed2"
    assert Path(logger.log_dir) == expected
    logger.log_metrics({METRIC: 0.5}, step=10)
    logger.finalize("success")
    group, hp = _hparams_session(expected)
    assert group == "srlfd-s4-k6"
    assert hp == {
        "phase": "fit",
        "experiment": "ballistic",
        "method": "srlfd",
        "state_dim": 4.0,
        "k": 6.0,
        "seed": 2.0,
        "budget": "quick",
        "lr": pytest.approx(1e-4),
    }

    sb3 = sb3_logger(tmp_path, "fit", "ballistic", "srlfd", 4, 6, seed=3, formats=("tensorboard",))
    sb3.record(METRIC, 1.5)
    sb3.dump(step=10)
    sb3.close()
    assert _hparams_session(expected.parent / "seed3")[1]["seed"] == 3.0
    report(tmp_path / "fit", tmp_path / "out", metric=METRIC)
    row = _csv(tmp_path / "out")["ballistic/srlfd-s4-k6"]
    assert row["n_seeds"] == "2" and float(row["mean"]) == 1.0


def test_log_box_axis_is_not_stretched_by_an_exact_baseline() -> None:
    from matplotlib.figure import Figure

    from srlfd.compare import _clip_log_floor

    ax = Figure().add_subplot()
    data = [np.array([2e-28, 2e-28]), np.array([0.02, 0.03]), np.array([3.0, 3.2])]
    ax.boxplot(data)
    ax.set_yscale("log")
    _clip_log_floor(ax, data)
    bottom = ax.get_ylim()[0]
    assert 1e-6 <= bottom <= 0.02  # three decades below the 0.02 group, not down at 1e-28
    assert [t.get_text() for t in ax.texts] == ["2e-28"]  # the clipped group is labelled at the edge
    ax2 = Figure().add_subplot()
    ax2.set_yscale("log")
    _clip_log_floor(ax2, data[1:])  # nothing far off: the axis is left alone
    assert not ax2.texts
