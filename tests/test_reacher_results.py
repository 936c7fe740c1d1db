"""The README's Reacher Table 1 is exactly what `srlfd reproduce reacher --report-only` rebuilds from the committed
results, and the committed results are well-formed."""

from __future__ import annotations

import json
import time
from pathlib import Path

import pytest
from doc_blocks import doc_block

from srlfd.reproduce.reacher import BUDGETS, load_results, report

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "results" / "reacher-zoo"
# README blocks that are `srlfd reproduce reacher --report-only` output: (results folder, marker, SAC steps)
README_TABLES = (
    ("reacher-zoo", "table1:zoo", BUDGETS["zoo"].timesteps),
    ("reacher-zoo-40k", "table1:zoo-40k", 40_000),
    ("reacher-sac-normalised", "table1:normalised", BUDGETS["zoo"].timesteps),
)


def _summaries() -> list[Path]:
    return sorted(RESULTS.glob("*/*/seed*.json"))


@pytest.mark.parametrize("folder, marker, timesteps", README_TABLES)
def test_readme_table1_is_the_report_of_the_committed_results(tmp_path, folder, marker, timesteps):
    results = ROOT / "results" / folder
    assert sorted(results.glob("*/*/seed*.json")), f"no committed results under {results}"
    t0 = time.perf_counter()
    text = report(results, tmp_path, "zoo", timesteps=timesteps)
    assert time.perf_counter() - t0 < 60  # the --report-only promise: under a minute on a fresh clone
    # the table and comparison lines, without the header line that names the results folder's path
    ours = [line for line in text.splitlines() if line.startswith("|")]
    readme = [line for line in doc_block(ROOT / "README.md", marker).splitlines() if line.startswith("|")]
    assert readme == ours, (
        f"README's <!-- {marker} --> table is stale: run `python tools/update_docs.py` (it pastes `srlfd "
        f"reproduce reacher --budget zoo --results results/{folder} --timesteps {timesteps} --report-only`)"
    )


@pytest.mark.skipif(not _summaries(), reason="no committed Reacher results")
def test_committed_results_are_finished_runs_of_the_zoo_budget():
    budget = BUDGETS["zoo"]
    for path in _summaries():
        s = json.loads(path.read_text())
        assert s["status"] == "done" and s["timesteps_done"] >= budget.timesteps, path
        assert path.stem == f"seed{s['seed']}" and path.parts[-3] == s["experiment"], path
        assert len(s["eval"]) == budget.timesteps // budget.eval_every, path
    cells = load_results(RESULTS, timesteps=budget.timesteps)
    assert all(len(c.finals) == len(c.curves) >= 1 for c in cells)


def test_the_zoo_budget_transfers_every_shipped_reacher_encoder():
    """Every Reacher card of the shipped zoo is a SAC configuration of ``--budget zoo``, on its experiment: a
    reproduction leaves no shipped card without its transfer result."""
    from srlfd.registry import list_encoders, shipped_zoo

    budget = BUDGETS["zoo"]
    shipped = {
        (c["experiment"], c["method"], c["state_dim"])
        for c in list_encoders(registry=shipped_zoo())
        if c["experiment"] in budget.experiments
    }
    assert shipped, "no shipped Reacher encoders"
    planned = {(e, m, s) for e in budget.experiments for m, s in budget.sac}
    assert shipped - planned == set()


@pytest.mark.parametrize("folder, marker, timesteps", README_TABLES)
def test_shipped_cards_carry_the_committed_results_of_their_own_encoder(folder, marker, timesteps):
    """Each configuration of the zoo budget's SAC (at its length: ``sac``; run longer: ``sac-40k``) is on the
    shipped card of the very encoder it used, with the committed seeds and mean; other SAC settings are not."""
    from srlfd.registry import list_encoders, shipped_zoo
    from srlfd.reproduce.reacher import shipped_transfer_key

    cards = {c["sha256"]: c for c in list_encoders(registry=shipped_zoo())}
    for cell in load_results(ROOT / "results" / folder, timesteps=timesteps):
        key = shipped_transfer_key(cell)
        for sha in cell.encoder_sha256 & cards.keys():
            card = cards[sha]
            if key is None:
                assert all(v.get("timesteps") != timesteps or k == "sac" for k, v in card["transfer"].items())
                continue
            got = card["transfer"][key]
            assert got["seeds"] == sorted(cell.finals), (card["name"], key)
            assert got["success_rate"] == pytest.approx(sum(cell.finals.values()) / len(cell.finals))
            assert got["timesteps"] == timesteps and got["experiment"] == cell.experiment


def test_methods_flag_names_the_budgets_methods_on_a_typo(capsys):
    from srlfd.cli import main

    assert main(["reproduce", "reacher", "--budget", "zoo", "--methods", "srlfd", "pcaa", "--dry-run"]) != 0
    err = capsys.readouterr().err
    assert "--methods: pcaa not in the zoo budget; choose from ae, pca, random, raw-pixels, srlfd, vae" in err


def test_comparisons_put_srlfd_48_against_srlfd_16():
    """The issue's bar "SRLfD-48 at least as good as SRLfD-16" is a row of the comparisons, with its verdict."""
    from srlfd.reproduce.reacher import Cell, comparisons

    def cell(method: str, size: int, finals: list[float]) -> Cell:
        return Cell("reacher", method, size, dict(enumerate(finals)), {}, set(), 20000)

    text = comparisons(
        [
            cell("srlfd", 16, [0.8, 0.9, 0.85]),
            cell("srlfd", 48, [0.95, 1.0, 0.97]),
            cell("pca", 16, [0.5] * 3),
        ]
    )
    rows = [line.split(" | ") for line in text.splitlines()[2:]]
    assert [(r[1], r[2], r[-1]) for r in rows] == [("PCA", "16", "holds |"), ("SRLfD-16", "48", "holds |")]
    assert rows[1][3].startswith("0.123 ")  # mean(48) − mean(16)


def test_flattening_tells_a_rising_curve_from_a_flat_one():
    """The issue asks where the SAC curves flatten: the report pairs each seed's last quarter with its end."""
    from srlfd.reproduce.reacher import Cell, flattening

    steps = [2500 * (i + 1) for i in range(8)]

    def cell(method: str, curves: list[list[float]]) -> Cell:
        return Cell(
            "reacher",
            method,
            16,
            {s: c[-1] for s, c in enumerate(curves)},
            {s: (steps, c) for s, c in enumerate(curves)},
            set(),
            20_000,
        )

    rising = [[0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7 + d, 0.8 + d] for d in (0.0, 0.02, 0.04, 0.06, 0.08)]
    flat = [[0.1, 0.5, 0.9, 0.9, 0.9, 0.9 + d, 0.9, 0.9 + d] for d in (0.0, 0.02, -0.02, 0.04, -0.04)]
    ceiling = [[0.5, 0.9, 1.0, 1.0, 0.98, 0.98, 1.0, 1.0]] * 4 + [[0.5, 0.9, 1.0, 1.0, 0.98, 1.0, 1.0, 1.0]]
    rows = flattening([cell("srlfd", rising), cell("pca", flat), cell("ground-truth", ceiling)]).splitlines()[
        2:
    ]
    verdicts = {r.split(" | ")[1]: r.split(" | ")[-1] for r in rows}
    assert verdicts == {
        "SRLfD": "still rising (n=5) |",
        "PCA": "flat (n=5) |",
        "ground truth": "flat (n=5) |",
    }
    assert (
        "| 0.550 (15000) | 0.790 (20000) | 0.240 " in rows[0]
    )  # windows (12 500, 15 000) and (17 500, 20 000)
    # fewer than 3 seeds: no verdict at all
    assert flattening([cell("srlfd", rising[:2])]) == ""


def test_the_report_shows_the_scale_of_the_state_sac_saw(tmp_path):
    """The random network's features vary by ~1e-3 where SRLfD's vary by ~1: the report says so from the runs."""
    from srlfd.reproduce.reacher import report

    res = tmp_path / "res"
    for seed in range(3):
        for enc, method, std in (
            ("random-reacher-s16", "random", 6e-4),
            ("srlfd-reacher-s16", "srlfd", None),
        ):
            s = {
                "encoder": enc,
                "experiment": "reacher",
                "seed": seed,
                "state_dim": 16,
                "status": "done",
                "timesteps_done": 200,
                "encoder_card": {"method": method, "sha256": method[0] * 64},
                "eval": [{"timesteps": 100, "success_rate": 0.1}, {"timesteps": 200, "success_rate": 0.2}],
                "state_scale": {"std_median": std * (1 + seed), "std_min": 0, "std_max": 1, "samples": 200}
                if std
                else None,  # older runs did not record it
            }
            path = res / "reacher" / enc / f"seed{seed}.json"
            path.parent.mkdir(parents=True, exist_ok=True)
            path.write_text(json.dumps(s))
    text = report(res, tmp_path / "out", "zoo", timesteps=200)
    rows = [line for line in text.splitlines() if "state std" in line or "0.0012 [0.0006, 0.0018]" in line]
    assert rows == [
        "| experiment | SAC + | dim | state std (median over seeds) [range] | runs |",
        "| reacher | random network | 16 | 0.0012 [0.0006, 0.0018] | 3 |",
    ]


def test_sizes_flag_narrows_the_plan_to_one_state_size(capsys):
    """`--methods ae --sizes 48` plans the AE-48 runs only, and a size the budget lacks is a one-line error."""
    from srlfd.cli import main
    from srlfd.reproduce.reacher_cli import resolve_budget

    budget = resolve_budget("zoo", ["ae"], None, sizes=[48])
    assert budget.sac == (("ae", 48),) and budget.encoders() == [("ae", 48)]
    assert main(["reproduce", "reacher", "--budget", "zoo", "--sizes", "32", "--dry-run"]) != 0
    assert "--sizes: 32 not among the state sizes" in capsys.readouterr().err


def test_sizes_flag_narrows_raw_pixels_too():
    """Raw pixels run at S = 16 and 48 (φ's latent 8 and 24): `--methods raw-pixels --sizes 16` was refused with
    an empty "choose from", and without --methods their S = 48 run stayed in a `--sizes 16` plan."""
    from srlfd.reproduce.reacher_cli import resolve_budget

    assert resolve_budget("zoo", ["raw-pixels"], None, sizes=[16]).sac == (("raw-pixels", 16),)
    narrowed = resolve_budget("zoo", None, None, sizes=[16]).sac
    assert ("raw-pixels", 16) in narrowed and all(size == 16 for _, size in narrowed)


def test_experiments_flag_narrows_the_plan_to_one_experiment(capsys):
    """`--experiments reacher` plans the clean images' runs only (ground truth with them), and an experiment the
    budget lacks is a one-line error."""
    from srlfd.cli import main
    from srlfd.reproduce.reacher_cli import resolve_budget

    clean = resolve_budget("zoo", ["pca"], None, sizes=[16], experiments=["reacher"])
    assert clean.experiments == ("reacher",) and clean.sac == (("pca", 16),)
    assert resolve_budget("zoo", None, None, experiments=["reacher-noisy"]).experiments == ("reacher-noisy",)
    assert main(["reproduce", "reacher", "--budget", "zoo", "--methods", "pca", "--sizes", "16",
                 "--experiments", "reacher", "--dry-run"]) == 0  # fmt: skip
    sac = [line for line in capsys.readouterr().out.splitlines() if line.lstrip().startswith("sac ")]
    assert sac and all(" reacher seed" in line and "noisy" not in line for line in sac)
    assert (
        main(["reproduce", "reacher", "--budget", "quick", "--experiments", "reacher-noisy", "--dry-run"])
        != 0
    )
    assert (
        "--experiments: reacher-noisy not in the quick budget; choose from reacher" in capsys.readouterr().err
    )


def test_every_curve_of_the_zoo_figure_has_a_line_of_its_own():
    """Eleven configurations (every method at 16 and 48, ground truth) ran past tab10's ten colors, and AE-16
    was drawn in SRLfD-48's: color is now the method, line style the size."""
    from srlfd.budgets import REACHER_BUDGETS
    from srlfd.reproduce.reacher import curve_styles

    keys = [*REACHER_BUDGETS["zoo"].sac, ("ground-truth", 4)]
    styles = curve_styles(keys)
    assert len(keys) > 10 and len(set(styles.values())) == len(keys)
    assert len({styles[k][0] for k in keys if k[0] == "srlfd"}) == 1  # one method, one color
    assert curve_styles([("ae", 48), ("pca", 16)])[("ae", 48)][0] == styles[("ae", 48)][0]  # in every figure


def test_fit_curves_of_a_run_without_a_logged_wall_time_get_it_from_the_events(tmp_path):
    """A fit without the QualityCurve callback (the zoo configs) logs no ``time/wall_s``, and its curve was left
    out of the pretraining figure, which plots against wall time: the events' own times stand in."""
    from torch.utils.tensorboard import SummaryWriter

    from srlfd.reproduce.reacher import Job, _save_fit_curves

    run = tmp_path / "pretrain" / "reacher" / "srlfd-s16" / "seed0"
    w = SummaryWriter(str(run))
    t0 = time.time()
    for k, (step, loss) in enumerate([(249, 0.3), (499, 0.2)]):
        w.add_scalar("val/loss", loss, step, walltime=t0 + 60.0 * (k + 1))
    w.close()
    out = tmp_path / "results" / "srlfd-reacher-s16.csv"
    job = Job("fit", "srlfd-reacher-s16", [], tmp_path / "log", experiment="reacher", method="srlfd", size=16,
              result=out)  # fmt: skip
    _save_fit_curves(job, tmp_path)
    rows = out.read_text().splitlines()
    assert rows[0] == "step,time/wall_s,val/loss"
    walls = [float(r.split(",")[1]) for r in rows[1:]]
    assert walls == pytest.approx([60.0, 120.0], abs=5.0)


def test_fit_curves_keep_the_terms_of_the_validation_loss(tmp_path):
    """A VAE's validation loss is its reconstruction error plus β times its KL term; the curve file kept only the
    sum, so how many nats the posterior carried over the fit was lost with the run folder. The per-head losses of
    SRLfD stay out (K columns of little use)."""
    from torch.utils.tensorboard import SummaryWriter

    from srlfd.reproduce.reacher import write_fit_curves

    run = tmp_path / "vae-s16" / "seed0"
    w = SummaryWriter(str(run))
    for step, (recon, kl) in [(249, (22.6, 0.4)), (499, (18.3, 6.8))]:
        w.add_scalar("val/recon", recon, step)
        w.add_scalar("val/kl", kl, step)
        w.add_scalar("val/loss", recon + 0.1 * kl, step)
        w.add_scalar("val/loss_head3", 1.0, step)
    w.close()
    assert write_fit_curves(run, tmp_path / "pretrain.csv")
    rows = (tmp_path / "pretrain.csv").read_text().splitlines()
    header = rows[0].split(",")
    assert {"val/recon", "val/kl", "val/loss", "time/wall_s"} <= set(header)
    assert not any("head" in h for h in header)
    last = dict(zip(header, rows[-1].split(","), strict=True))
    assert (int(last["step"]), float(last["val/kl"])) == (499, pytest.approx(6.8))


def test_pretraining_figure_draws_each_fit_in_one_colour_and_names_every_fit(tmp_path, monkeypatch):
    """Each panel restarted matplotlib's colour cycle and only the last panel had a legend, so a fit without
    read-outs had no name and the read-out panels' colours meant other fits than the loss panel's."""
    import matplotlib.pyplot as plt

    from srlfd.reproduce.reacher import plot_pretraining

    pre = tmp_path / "pretrain"
    pre.mkdir()
    (pre / "ae-reacher-s16.csv").write_text("step,time/wall_s,val/loss\n249,60,12.0\n499,120,11.0\n")
    q = "quality/knn_probe_r2_cos_theta1,quality/knn_probe_r2_dtheta1,quality/knn_probe_r2_dtheta2"
    (pre / "vae-reacher-s16.csv").write_text(f"step,{q},time/wall_s,val/loss\n249,0.9,0.5,0.3,60,22.0\n")
    figs = []
    monkeypatch.setattr(plt, "close", figs.append)
    assert plot_pretraining(tmp_path, tmp_path / "p.png") and (tmp_path / "p.png").is_file()
    (fig,) = figs
    assert [t.get_text() for t in fig.legends[0].get_texts()] == ["ae-reacher-s16", "vae-reacher-s16"]
    colours = {}
    for ax in fig.axes:
        for line in ax.get_lines():
            colours.setdefault(line.get_label(), set()).add(line.get_color())
    assert len(fig.axes[1].get_lines()) == 1  # only the VAE logged read-outs
    assert (
        all(len(c) == 1 for c in colours.values()) and colours["ae-reacher-s16"] != colours["vae-reacher-s16"]
    )


def test_report_only_without_a_budget_reports_the_committed_results_on_a_fresh_clone(
    tmp_path, monkeypatch, capsys
):
    """Issue #15's promise, typed as written: `srlfd reproduce reacher --report-only` on a fresh clone (no quick
    results, the zoo's committed) reports the zoo's Table 1 instead of failing on the missing quick folder; once the
    user has quick results, or names a budget, that is what it reports."""
    import srlfd.reproduce.reacher as reacher
    from srlfd.cli import main

    seen: list[tuple[str, Path]] = []
    monkeypatch.setattr(
        reacher, "reproduce", lambda budget, name, **kw: seen.append((name, kw["results"])) or 0
    )
    monkeypatch.chdir(tmp_path)
    zoo = tmp_path / "results" / "reacher-zoo" / "reacher" / "srlfd-reacher-s16"
    zoo.mkdir(parents=True)
    (zoo / "seed0.json").write_text("{}")
    assert main(["reproduce", "reacher", "--report-only"]) == 0
    assert seen[-1] == ("zoo", Path("results/reacher-zoo"))
    assert "reporting the committed zoo results in results/reacher-zoo" in capsys.readouterr().err
    assert main(["reproduce", "reacher", "--budget", "quick", "--report-only"]) == 0
    assert seen[-1] == ("quick", Path("results/reacher-quick"))
    assert main(["reproduce", "reacher", "--dry-run"]) == 0  # a run (not a report) keeps the quick default
    assert seen[-1][0] == "quick"
    quick = tmp_path / "results" / "reacher-quick" / "reacher" / "srlfd-reacher-s16"
    quick.mkdir(parents=True)
    (quick / "seed0.json").write_text("{}")
    assert main(["reproduce", "reacher", "--report-only"]) == 0
    assert seen[-1] == ("quick", Path("results/reacher-quick"))


def test_report_only_outside_the_checkout_says_where_it_looked(tmp_path, monkeypatch, capsys):
    """Run from a folder that is not the checkout (the results are committed there, not installed), the report's
    one-line error names the folder it resolved and says to run from the checkout."""
    from srlfd.cli import main

    monkeypatch.chdir(tmp_path)
    assert main(["reproduce", "reacher", "--report-only"]) != 0
    err = capsys.readouterr().err
    assert "no finished SAC results under results/reacher-quick" in err
    assert f"{tmp_path / 'results' / 'reacher-quick'} does not exist: run from the checkout" in err
    assert "Traceback" not in err


def test_a_shipped_encoder_fitted_shorter_than_the_budget_is_refitted(monkeypatch, tmp_path):
    """The reproduction skips the fit of an encoder the zoo ships at this pretraining budget, but only at the length
    and on the demonstrations its entry's recipe names now: after the budget is lengthened for a method, or an
    entry gets demonstrations of its own, the shipped fits are refitted (the skip compared the budget's name only,
    so a 3 000-step card passed for a 6 000-step budget)."""
    from dataclasses import replace

    from srlfd.budgets import REACHER_BUDGETS, REACHER_PRETRAIN, REACHER_PRETRAIN_ENTRIES
    from srlfd.registry import find_entry, read_card, shipped_zoo
    from srlfd.reproduce.reacher import _fit_config, _fit_skip

    def skip(name: str) -> str | None:
        m, rest = name.split("-", 1)
        e, s = rest.rsplit("-s", 1)
        return _fit_skip(name, tmp_path, _fit_config(REACHER_BUDGETS["zoo"], m, e, int(s)))

    card = read_card(find_entry("vae-reacher-s16", registry=shipped_zoo()))
    assert card["global_step"] == REACHER_PRETRAIN["vae"].steps
    assert str(skip("vae-reacher-s16")).startswith("shipped in the zoo")
    assert _fit_skip("vae-reacher-s16", tmp_path, None) is None  # a budget of its own demonstrations
    longer = replace(REACHER_PRETRAIN["vae"], max_epochs=2 * REACHER_PRETRAIN["vae"].max_epochs)
    monkeypatch.setitem(REACHER_PRETRAIN_ENTRIES, ("vae", "reacher", 16), longer)
    assert skip("vae-reacher-s16") is None
    monkeypatch.setitem(
        REACHER_PRETRAIN_ENTRIES, ("vae", "reacher", 16), replace(REACHER_PRETRAIN["vae"], oracle="sac")
    )
    assert skip("vae-reacher-s16") is None  # the same length on other demonstrations
    assert str(skip("pca-reacher-s16")).startswith("shipped in the zoo")  # no gradient steps
