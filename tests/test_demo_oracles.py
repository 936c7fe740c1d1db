"""The demonstration study's committed results (``results/demo-oracles/``) and its table in the notes."""

from __future__ import annotations

import json
import os
import shutil
import sys
from pathlib import Path
from typing import Any

import pytest
import yaml

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from doc_blocks import doc_block  # noqa: E402

from benchmarks import demo_oracles  # noqa: E402
from benchmarks.demo_oracles import Study  # noqa: E402
from srlfd.reproduce import reacher  # noqa: E402

RESULTS = sorted(demo_oracles.RESULTS.glob("*-s*-*.json"))


@pytest.mark.skipif(not RESULTS, reason="no committed demo-oracle results")
def test_notes_table_is_the_reports_output():
    """docs/notes/reacher-pretraining.md shows ``python -m benchmarks.demo_oracles --report`` (after a new result
    lands, ``python tools/update_docs.py`` pastes it between the ``<!-- demo-oracles -->`` markers)."""
    notes = ROOT / "docs" / "notes" / "reacher-pretraining.md"
    assert doc_block(notes, "demo-oracles") == demo_oracles.report()


@pytest.mark.parametrize("path", RESULTS, ids=[p.stem for p in RESULTS])
def test_each_result_is_measured_on_the_zoo_frames_and_named_by_its_run(path):
    r = json.loads(path.read_text())
    recipe, method = r.get("recipe", "zoo"), r.get("method", "srlfd")  # results before --method are SRLfD's
    study = demo_oracles.Study(r["experiment"], r["oracle"], r["state_dim"], r["steps"], recipe, method)
    assert path == study.result == demo_oracles.Study.of(r).result
    assert r["command"] == study.command
    assert (f" --method {method}" in r["command"]) == (method != "srlfd")
    assert r["common_dataset"] == demo_oracles.common_dataset(r["experiment"])
    for q in (r["common_quality"], r["own_dataset_quality"], r["pca_own_dataset_quality"]):
        assert sum(q["knn_mse_per_target"].values()) == pytest.approx(q["knn_mse"])
    assert r["command"].startswith("python -m benchmarks.demo_oracles --oracle ")


def _fit_call(monkeypatch, tmp_path, study) -> tuple[list[str], dict[str, str]]:
    """The ``srlfd fit`` command and environment ``demo_oracles.study(study, out)`` runs (stopped there)."""
    monkeypatch.setattr(demo_oracles, "RESULTS", tmp_path / "results")
    calls: list[tuple[list[str], dict[str, str]]] = []

    class Stop(Exception):
        pass

    def fake_run(cmd, env):
        calls.append((cmd, env))
        if "fit" in cmd:
            raise Stop

    monkeypatch.setattr(demo_oracles, "_run", fake_run)
    with pytest.raises(Stop):
        demo_oracles.study(study, tmp_path / "runs")
    return calls[-1]


def test_a_recipe_adds_its_fit_overrides_and_gets_its_own_files(tmp_path, monkeypatch):
    """``--recipe ema``: the fit gets the recipe's ``srlfd fit`` overrides and writes to its own registry and
    result file, so it never collides with the zoo recipe's study of the same oracle and size."""
    fit, env = _fit_call(monkeypatch, tmp_path, Study("reacher", "analytic", 48, 1000, "ema"))
    assert env["SRLFD_REGISTRY"].endswith("registry-reacher-s48-1000-ema")
    assert fit[-2:] == list(demo_oracles.RECIPES["ema"].overrides)
    assert Study("reacher", "analytic", 48, 1000, "ema").result.name == "reacher-analytic-s48-1000-ema.json"
    assert Study("reacher", "analytic", 48, 1000).result.name == "reacher-analytic-s48-1000.json"
    with pytest.raises(SystemExit, match="unknown recipe 'swa'"):
        demo_oracles.study(Study("reacher", "analytic", 48, 1000, "swa"), tmp_path / "runs")


@pytest.mark.parametrize(
    "recipe, method",
    [(r, m) for r, v in demo_oracles.RECIPES.items() for m in (v.methods or ("srlfd",))],
)
def test_every_recipe_parses_on_the_config_it_is_for(recipe, method):
    """Each recipe's overrides, laid over the zoo config of a method it is for, are arguments that config takes
    (a typo in a recipe would otherwise only show up an hour into a study)."""
    from srlfd.lightning_cli import SrlfdCLI

    name = demo_oracles._zoo_name(method, "reacher", 16)
    config = ROOT / "configs" / "reacher" / f"{name}.yaml"
    cli = SrlfdCLI(args=["--config", str(config), *demo_oracles.RECIPES[recipe].overrides], run=False)
    for override in demo_oracles.RECIPES[recipe].overrides:
        key, value = override.removeprefix("--").split("=", 1)
        if key.startswith("model.init_args."):
            got = cli.model.hparams[key.removeprefix("model.init_args.")]
            assert got == (value if isinstance(got, str) else type(got)(value))


def test_a_vae_recipe_sets_beta_and_is_refused_for_other_methods(tmp_path, monkeypatch):
    """``--method vae --recipe beta0.1`` fits the VAE's config with β = 0.1; ``--recipe beta0.1`` on SRLfD (whose
    config has no β) stops with one line before anything runs."""
    fit, env = _fit_call(monkeypatch, tmp_path, Study("reacher", "analytic", 16, 1000, "beta0.1", "vae"))
    assert "--model.init_args.beta=0.1" in fit and "configs/reacher/vae-reacher-s16.yaml" in fit
    assert env["SRLFD_REGISTRY"].endswith("registry-reacher-s16-1000-vae-beta0.1")
    with pytest.raises(SystemExit, match="--recipe beta0.1 is for --method vae only"):
        demo_oracles.study(Study("reacher", "analytic", 16, 1000, "beta0.1"), tmp_path / "runs")


def test_a_study_started_twice_fits_once(tmp_path, monkeypatch):
    """The same study in two terminals: while the first one's fit runs (its claim held), the second stops with one
    line instead of fitting into the same folders; the claim is gone once the first fit ends."""
    monkeypatch.setattr(demo_oracles, "RESULTS", tmp_path / "results")
    study = Study("reacher", "analytic", 48, 1000, "seed1")
    second: list[str] = []

    class Stop(Exception):
        pass

    def fake_run(cmd, env):
        if "fit" in cmd:
            with pytest.raises(SystemExit) as e:
                demo_oracles.study(study, tmp_path / "runs")  # the second invocation, meanwhile
            second.append(str(e.value))
            raise Stop

    monkeypatch.setattr(demo_oracles, "_run", fake_run)
    with pytest.raises(Stop):
        demo_oracles.study(study, tmp_path / "runs")
    assert len(second) == 1 and "this study's fit runs in another invocation" in second[0]
    assert not list((tmp_path / "runs").rglob("*.claim"))


def test_a_data_recipe_generates_and_fits_its_own_demonstrations(tmp_path, monkeypatch):
    """``--recipe paths2x``: the demonstrations are generated with twice the paper's training paths per task and
    the validation split unchanged, the fit reads that dataset (its validation split is the zoo's); ``--recipe
    tasks32`` generates 32 tasks and fits 32 heads on them; the zoo recipe keeps the paper's 16 × (238 + 60)."""
    monkeypatch.setattr(demo_oracles, "RESULTS", tmp_path / "results")
    calls: list[list[str]] = []

    class Stop(Exception):
        pass

    def fake_run(cmd, env):
        calls.append(cmd)
        if "fit" in cmd:
            raise Stop

    monkeypatch.setattr(demo_oracles, "_run", fake_run)
    for recipe, tasks, paths, dataset in (
        ("paths2x", 16, 476, "srlfd/reacher-k16-p476v60-train-v0"),
        ("tasks32", 32, 238, "srlfd/reacher-k32-train-v0"),
        ("zoo", 16, 238, "srlfd/reacher-k16-train-v0"),
    ):
        calls.clear()
        with pytest.raises(Stop):
            demo_oracles.study(Study("reacher", "analytic", 48, 1000, recipe), tmp_path / "runs")
        demos, fit = calls
        assert demos[demos.index("--tasks") + 1 :][:5] == [
            str(tasks),
            "--train-paths",
            str(paths),
            "--val-paths",
            "60",
        ]
        assert f"--data.init_args.dataset={dataset}" in fit
        assert (f"--model.init_args.tasks={tasks}" in fit) == (tasks != 16)
    assert (
        demo_oracles.own_dataset("reacher-noisy", "analytic", 476)
        == "srlfd/reacher-noisy-k16-p476v60-train-v0"
    )
    assert Study("reacher", "analytic", 48, 6000, "paths2x").result.name.endswith("-paths2x.json")
    # --recipe mixsac: the SAC oracle's demonstrations of the same 16 goals too, their 16 tasks after the
    # analytic oracle's, 32 heads
    calls.clear()
    with pytest.raises(Stop):
        demo_oracles.study(Study("reacher-noisy", "analytic", 48, 1000, "mixsac"), tmp_path / "runs")
    analytic, sac, fit = calls
    assert analytic[analytic.index("--oracle") + 1] == "analytic" and sac[sac.index("--oracle") + 1] == "sac"
    assert all(c[c.index("--tasks") + 1] == "16" for c in (analytic, sac))
    assert "--data.init_args.dataset=srlfd/reacher-noisy-k16-train-v0" in fit
    assert '--data.init_args.extra_datasets=["srlfd/reacher-noisy-k16-sac-train-v0"]' in fit
    assert "--model.init_args.tasks=32" in fit and "--data.init_args.tasks=32" in fit


def test_a_method_fits_its_own_zoo_config_into_its_own_files(tmp_path, monkeypatch):
    """``--method ae``: the study fits the autoencoder's zoo config on the oracle's frames, into a registry, result
    file and SAC folders of its own, so it never collides with SRLfD's study of the same oracle, size and length."""
    fit, env = _fit_call(monkeypatch, tmp_path, Study("reacher-noisy", "analytic", 16, 6000, method="ae"))
    assert env["SRLFD_REGISTRY"].endswith("registry-reacher-noisy-s16-6000-ae")
    assert fit[fit.index("--config") + 1] == "configs/reacher/ae-reacher-noisy-s16.yaml"
    assert "--data.init_args.dataset=srlfd/reacher-noisy-k16-train-v0" in fit
    assert "--trainer.max_epochs=24" in fit
    assert f"--trainer.logger.init_args.save_dir={tmp_path.resolve() / 'runs'}" in " ".join(fit)
    assert (ROOT / fit[fit.index("--config") + 1]).is_file()
    ae = Study("reacher", "analytic", 16, 6000, method="ae")
    assert ae.result.name == "reacher-analytic-s16-6000-ae.json"
    assert ae.result != Study("reacher", "analytic", 16, 6000).result
    assert ae.sac_results(40_000).name == "reacher-analytic-s16-6000-ae-sac40k"
    assert ae.sac_results().name == "reacher-analytic-s16-6000-ae"
    assert ae._replace(method="vae").name == "vae-reacher-s16"
    with pytest.raises(SystemExit, match="unknown method 'pca': a study fits one of srlfd, ae, vae"):
        demo_oracles.study(ae._replace(method="pca"), tmp_path / "runs")


def test_a_method_study_is_reported_beside_the_shipped_encoder_of_its_method(tmp_path, monkeypatch):
    """The report names an AE study's row by its method and adds the shipped AE of that size to the rows the study
    is set against (results written before ``--method`` are SRLfD's)."""
    monkeypatch.setattr(demo_oracles, "RESULTS", tmp_path)
    q = {"knn_mse": 1.0, "knn_mse_per_target": {t: 1 / 6 for t in ("cos_theta1", "sin_theta1", "cos_theta2",
         "sin_theta2", "dtheta1", "dtheta2")}, "knn_probe_r2_per_target": {"dtheta1": 0.5, "dtheta2": 0.4}}  # fmt: skip
    for method in ("ae", None):
        r = {"experiment": "reacher", "oracle": "analytic", "state_dim": 16, "steps": 6000, "fit_wall_s": 1.0,
             "val_loss": 0.1, "common_quality": q, "own_dataset_quality": q, "pca_own_dataset_quality": q}  # fmt: skip
        if method:
            r["method"] = method
        Study("reacher", "analytic", 16, 6000, method=method or "srlfd").result.write_text(json.dumps(r))
    lines = demo_oracles.report().splitlines()
    rows = [
        line.split(" | ")[0].lstrip("| ") for line in lines if "| analytic |" in line or "(shipped)" in line
    ]
    assert rows[:5] == [
        "srlfd-reacher-s16",
        "ae-reacher-s16",
        "srlfd-reacher-s16 (shipped)",
        "pca-reacher-s16 (shipped)",
        "ae-reacher-s16 (shipped)",
    ]


def test_a_result_written_before_the_spread_gets_it_while_its_encoder_is_there(tmp_path, monkeypatch):
    """A committed result is never refitted; a missing near-twin spread is measured on the encoder if its registry
    is still there, and stays missing (— in the report) if it is not."""
    monkeypatch.setattr(demo_oracles, "RESULTS", tmp_path / "results")
    s = Study("reacher", "sac", 48, 1000)
    path = s.result
    path.parent.mkdir(parents=True)
    path.write_text(json.dumps({"experiment": "reacher", "oracle": "sac"}))
    monkeypatch.setattr(demo_oracles, "_run", lambda cmd, env: pytest.fail(f"ran {cmd}"))
    monkeypatch.setattr(demo_oracles, "_common_spread", lambda encoder, experiment: 0.25)
    monkeypatch.setattr("srlfd.registry.load_encoder", lambda name, registry: (name, registry))
    assert demo_oracles.SPREAD not in demo_oracles.study(s, tmp_path / "runs")
    registry = s.registry(tmp_path / "runs")
    registry.mkdir(parents=True)
    (registry / f"{s.name}.json").write_text("{}")
    assert demo_oracles.study(s, tmp_path / "runs")[demo_oracles.SPREAD] == 0.25
    assert json.loads(path.read_text())[demo_oracles.SPREAD] == 0.25


def test_slug_is_a_folder_name():
    assert demo_oracles.slug("analytic:0.8") == "analytic-0.8"
    assert demo_oracles.slug("sac") == "sac"


def test_transfer_runs_each_missing_seed_once_and_keeps_its_summary(tmp_path, monkeypatch):
    """``--sac-seeds N``: one ``srlfd transfer sac`` per seed whose summary is not under results yet, made by the
    reproduction's own job (the study's registry only); a finished summary is copied there (the layout
    ``load_results`` reads), a run that did not finish is an error and is not copied."""
    monkeypatch.setattr(demo_oracles, "RESULTS", tmp_path / "results")
    out = tmp_path / "runs"
    s = Study("reacher", "sac", 48, 3000)
    registry, name = s.registry(out), s.name
    with pytest.raises(SystemExit, match="not in .*registry-reacher-s48-3000"):
        demo_oracles.transfer(s, out, 1)
    registry.mkdir(parents=True)
    (registry / f"{name}.json").write_text("{}")
    calls: list[list[str]] = []

    def fake_run(label, argv, log, reg):
        calls.append(argv)
        assert reg == registry and argv[argv.index("--registry") + 1] == str(registry)
        seed = argv[argv.index("--seed") + 1]
        run = Path(argv[argv.index("--out") + 1]) / "transfer" / "reacher" / name / f"seed{seed}"
        run.mkdir(parents=True)
        status = "done" if seed != "2" else "interrupted"
        summary = {"status": status, "timesteps_done": 20_000, "encoder": name, "experiment": "reacher",
                   "seed": int(seed), "state_dim": 48, "encoder_card": {"method": "srlfd", "sha256": "x"},
                   "eval": [{"timesteps": 20_000, "success_rate": 0.5 + 0.1 * int(seed)}]}  # fmt: skip
        (run / "summary.json").write_text(json.dumps(summary))
        return 1.0

    monkeypatch.setattr(reacher, "_run", fake_run)
    results = demo_oracles.transfer(s, out, 2)
    assert sorted(p.name for p in (results / "reacher" / name).iterdir()) == ["seed0.json", "seed1.json"]
    assert [c[c.index("--timesteps") + 1] for c in calls] == ["20000", "20000"]
    demo_oracles.transfer(s, out, 2)  # both committed: nothing runs
    assert len(calls) == 2
    with pytest.raises(SystemExit, match="seed2: exited, but its summary says interrupted"):
        demo_oracles.transfer(s, out, 3)
    assert not (results / "reacher" / name / "seed2.json").exists()
    (cell,) = demo_oracles.load_results(results)
    assert cell.finals == {0: 0.5, 1: 0.6}


def test_transfer_at_another_sac_length_keeps_its_own_folders(tmp_path, monkeypatch):
    """``--sac-timesteps 40000``: runs of that length, in results and runs folders of their own (``-sac40k``), so
    the zoo-length summaries of the same seeds are neither skipped for them nor overwritten."""
    monkeypatch.setattr(demo_oracles, "RESULTS", tmp_path / "results")
    out = tmp_path / "runs"
    s = Study("reacher", "sac", 48, 3000)
    registry, name = s.registry(out), s.name
    registry.mkdir(parents=True)
    (registry / f"{name}.json").write_text("{}")
    short = s.sac_results() / "reacher" / name
    short.mkdir(parents=True)
    (short / "seed0.json").write_text(json.dumps({"status": "done", "timesteps_done": 20_000}))
    calls: list[list[str]] = []

    def fake_run(label, argv, log, reg):
        calls.append(argv)
        run = Path(argv[argv.index("--out") + 1]) / "transfer" / "reacher" / name / "seed0"
        run.mkdir(parents=True)
        summary = {"status": "done", "timesteps_done": 40_000, "encoder": name, "experiment": "reacher",
                   "seed": 0, "state_dim": 48, "encoder_card": {"method": "srlfd", "sha256": "x"},
                   "eval": [{"timesteps": 40_000, "success_rate": 0.9}]}  # fmt: skip
        (run / "summary.json").write_text(json.dumps(summary))
        return 1.0

    monkeypatch.setattr(reacher, "_run", fake_run)
    results = demo_oracles.transfer(s, out, 1, timesteps=40_000)
    assert results.name.endswith("-s48-3000-sac40k")
    (argv,) = calls
    assert argv[argv.index("--timesteps") + 1] == "40000"
    assert Path(argv[argv.index("--out") + 1]).name == "transfer-reacher-s48-3000-sac40k"
    (cell,) = demo_oracles.load_results(results)
    assert cell.timesteps == 40_000 and cell.finals == {0: 0.9}
    assert json.loads((short / "seed0.json").read_text())["timesteps_done"] == 20_000


def test_plot_draws_the_studies_sac_curves_or_nothing(tmp_path, monkeypatch):
    """``--plot PATH``: the learning curves of every study with SAC runs beside the shipped SRLfD and PCA; with
    no SAC runs it writes nothing and says so."""
    if any((demo_oracles.RESULTS / "sac").glob("*/*/*/seed*.json")):
        written = demo_oracles.plot(tmp_path / "curves.png")
        assert tmp_path / "curves.png" in written
        assert all(p.stat().st_size > 10_000 for p in written)
        longer = {p.name for p in written} - {"curves.png"}
        assert longer == {
            f"curves-sac{demo_oracles.steps_tag(t)}.png"
            for t in (
                demo_oracles.load_results(f)[0].timesteps
                for f in (demo_oracles.RESULTS / "sac").glob("*-sac[0-9]*")
            )
        }
    monkeypatch.setattr(demo_oracles, "RESULTS", tmp_path / "empty")
    assert demo_oracles.main(["--plot", str(tmp_path / "none.png")]) == 0
    assert not (tmp_path / "none.png").exists()


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["--oracle", "sac", "--sac-seeds", "1", "--sac-timesteps", "0"], "must be a positive number"),
        (["--oracle", "sac", "--sac-timesteps", "40000"], "give --sac-seeds N too"),
    ],
)
def test_bad_sac_length_is_a_one_line_error(argv, message, capsys):
    """A SAC length that cannot run, or one given without SAC seeds (it would be ignored), stops before any
    work with a usage error that says what to change."""
    with pytest.raises(SystemExit) as exc:
        demo_oracles.main(argv)
    assert exc.value.code == 2
    assert message in capsys.readouterr().err


def test_a_study_of_the_shipped_encoder_is_not_set_against_itself():
    """Once the zoo ships a study's encoder its SAC runs are the shipped row's: the report said 0.000 [−0.056,
    0.056] for them (a bootstrap of the runs against themselves); another encoder's runs get the interval."""
    from types import SimpleNamespace

    def cell(sha, finals):
        return SimpleNamespace(
            encoder_sha256={sha},
            finals=dict(enumerate(finals)),
            curves={k: ([10, 20], [f / 2, f]) for k, f in enumerate(finals)},
        )

    shipped = cell("a", [0.9, 0.8, 1.0])
    assert demo_oracles._diff_cells(cell("a", [0.9, 0.8, 1.0]), shipped) == [demo_oracles.SAME_ENCODER] * 2
    assert demo_oracles._diff_cells(shipped, shipped) == ["—", "—"]
    assert demo_oracles._diff_cells(shipped, None) == ["—", "—"]
    final, mean = demo_oracles._diff_cells(cell("b", [0.5, 0.6, 0.7]), shipped)
    assert final.startswith("-0.300 [") and mean.startswith(
        "-0.225 ["
    )  # each curve averages to 0.75 × its final


def _ship_tree(
    root: Path,
    study_seeds_40k: int = 2,
    oracle: str = "analytic",
    ran: dict[str, Any] | None = None,
    suffix: str = "",
) -> Path:
    """A zoo with ``srlfd-reacher-s48`` (6 000 steps, 2 SAC seeds at 20k and 40k, one normalised run, curves),
    its config as the zoo entry's recipe writes it now, and a 12 000-step study of it on ``oracle``'s
    demonstrations with its export (fitted by that config, with ``ran``'s changes) and SAC runs, its folders
    named with the recipe's ``suffix``; returns the study's ``--out``."""
    from srlfd.configs.reacher.generate import render

    def put(path: Path, payload: dict) -> None:
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(json.dumps(payload))

    name = "srlfd-reacher-s48"
    text = render("srlfd", "reacher", 48)
    (root / "configs" / "reacher").mkdir(parents=True)
    (root / "configs" / "reacher" / f"{name}.yaml").write_text(text)
    fit = yaml.safe_load(text)
    for key, value in (ran or {}).items():
        part, *keys, last = key.split(".")
        node = fit[part]
        for k in keys:
            node = node[k]
        node[last] = value
    put(
        root / "checkpoints" / f"{name}.json",
        {"sha256": "old", "global_step": 6000, "quality": {"knn_mse": 1}},
    )
    (root / "checkpoints" / f"{name}.safetensors").write_bytes(b"old")
    out = root / "runs"
    registry = out / oracle / f"registry-reacher-s48-12000{suffix}"
    put(
        registry / f"{name}.json",
        {"sha256": "new", "global_step": 12000, "command": f"srlfd fit --config {root}/configs/reacher/"
         f"{name}.yaml --trainer.logger.init_args.save_dir={root}/runs/{oracle}/pretrain-reacher-s48-12000",
         "checkpoint": f"{root}/runs/{oracle}/pretrain-reacher-s48-12000/best.ckpt", "config": yaml.safe_dump(fit),
         "quality": {"knn_mse": 2.0}},
    )  # fmt: skip
    (registry / f"{name}.safetensors").write_bytes(b"new")
    for folder in ("reacher-zoo", "reacher-zoo-40k"):
        for seed in range(2):
            put(root / "results" / folder / "reacher" / name / f"seed{seed}.json", {"encoder": "old"})
        put(root / "results" / folder / "reacher" / "pca-reacher-s48" / "seed0.json", {"encoder": "pca"})
    put(root / "results" / "reacher-sac-normalised" / "reacher" / name / "seed0.json", {"encoder": "old"})
    (root / "results" / "reacher-zoo" / "pretrain").mkdir(parents=True)
    (root / "results" / "reacher-zoo" / "pretrain" / f"{name}.csv").write_text("step,val/loss\n249,0.3\n")
    study = root / "results" / "demo-oracles" / "sac" / f"reacher-{oracle}-s48-12000{suffix}"
    for suffix, seeds in (("", 2), ("-sac40k", study_seeds_40k)):
        for seed in range(seeds):
            put(Path(f"{study}{suffix}") / "reacher" / name / f"seed{seed}.json", {"encoder": "new"})
    return out


@pytest.fixture
def zoo_at_12000(monkeypatch, tmp_path):
    """The zoo entry srlfd-reacher-s48's recipe at 12 000 steps (its method's recipe otherwise)."""
    from dataclasses import replace

    from srlfd.budgets import REACHER_PRETRAIN, REACHER_PRETRAIN_ENTRIES

    monkeypatch.setattr(demo_oracles, "RESULTS", tmp_path / "results" / "demo-oracles")
    entry = replace(REACHER_PRETRAIN["srlfd"], max_epochs=48)
    monkeypatch.setitem(REACHER_PRETRAIN_ENTRIES, ("srlfd", "reacher", 48), entry)
    return tmp_path


def test_ship_puts_the_study_in_the_zoo_and_archives_the_old_entry(zoo_at_12000, monkeypatch):
    """The study's encoder, SAC summaries and fit curves replace the shipped entry's; the old runs (every
    results folder, the normalised ones too) and curves move to the archive; other encoders' runs stay."""
    root = zoo_at_12000
    out = _ship_tree(root)
    fit_run = out / "analytic" / "pretrain-reacher-s48-12000" / "reacher" / "srlfd-s48" / "seed0"
    fit_run.mkdir(parents=True)
    curves: list[tuple[Path, Path]] = []
    monkeypatch.setattr(
        demo_oracles, "write_fit_curves", lambda run, dest: curves.append((run, dest)) or True
    )
    archive = demo_oracles.ship(Study("reacher", "analytic", 48, 12000), out, root=root)
    name = "srlfd-reacher-s48"
    assert archive == root / "results" / "archive" / f"{name}-6000-steps"
    shipped = json.loads((root / "checkpoints" / f"{name}.json").read_text())
    assert shipped["sha256"] == "new"
    assert shipped["command"] == (  # as a clone runs it from its root, not this machine's checkout
        f"srlfd fit --config configs/reacher/{name}.yaml "
        "--trainer.logger.init_args.save_dir=runs/analytic/pretrain-reacher-s48-12000"
    )
    assert shipped["checkpoint"] == "runs/analytic/pretrain-reacher-s48-12000/best.ckpt"
    assert (root / "checkpoints" / f"{name}.safetensors").read_bytes() == b"new"
    for folder in ("reacher-zoo", "reacher-zoo-40k"):
        runs = sorted((root / "results" / folder / "reacher" / name).glob("seed*.json"))
        assert [json.loads(p.read_text())["encoder"] for p in runs] == ["new", "new"]
        assert len(list((archive / folder / "reacher" / name).glob("seed*.json"))) == 2
        assert (root / "results" / folder / "reacher" / "pca-reacher-s48" / "seed0.json").is_file()
    assert not (root / "results" / "reacher-sac-normalised" / "reacher" / name).exists()
    assert (archive / "reacher-sac-normalised" / "reacher" / name / "seed0.json").is_file()
    assert (archive / "reacher-zoo" / "pretrain" / f"{name}.csv").is_file()
    assert "git show" in (archive / "README.md").read_text()
    assert curves == [(fit_run, root / "results" / "reacher-zoo" / "pretrain" / f"{name}.csv")]


@pytest.mark.parametrize(
    ("steps", "seeds_40k", "message"),
    [
        (6000, 2, "for 12000 steps on the analytic oracle's demonstrations, the study 6000"),
        (12000, 1, "--sac-seeds 2 --sac-timesteps 40000"),
        (12000, 2, "exists"),
    ],
)
def test_ship_refuses_what_the_zoo_could_not_report_and_changes_nothing(
    zoo_at_12000, steps, seeds_40k, message
):
    """A study the zoo's budget does not train, or one with fewer SAC seeds than the shipped entry at a length
    the zoo reports, is refused with the step to take; no file moves."""
    root = zoo_at_12000
    out = _ship_tree(root, study_seeds_40k=seeds_40k)
    if message == "exists":  # an earlier ship of the same steps left its archive
        (root / "results" / "archive" / "srlfd-reacher-s48-6000-steps").mkdir(parents=True)
    before = sorted(p.relative_to(root) for p in root.rglob("*"))
    with pytest.raises(SystemExit, match=message.replace("[", r"\[").replace("]", r"\]")):
        demo_oracles.ship(Study("reacher", "analytic", 48, steps), out, root=root)
    assert sorted(p.relative_to(root) for p in root.rglob("*")) == before
    assert json.loads((root / "checkpoints" / "srlfd-reacher-s48.json").read_text())["sha256"] == "old"


def test_ship_of_an_entry_on_other_demonstrations_puts_its_zoo_frame_read_outs_on_the_card(
    zoo_at_12000, monkeypatch
):
    """An entry whose recipe names the SAC oracle's demonstrations: its config measures the card on the zoo's
    frames (``quality_dataset``), so the shipped card carries the study's read-outs on them, not the export's
    on its own frames; a study fitted otherwise than the entry's config is refused, naming the key."""
    from dataclasses import replace

    from srlfd.budgets import REACHER_PRETRAIN, REACHER_PRETRAIN_ENTRIES

    entry = replace(REACHER_PRETRAIN["srlfd"], max_epochs=48, oracle="sac", lr_schedule="warmup-cosine")
    monkeypatch.setitem(REACHER_PRETRAIN_ENTRIES, ("srlfd", "reacher", 48), entry)
    monkeypatch.setattr(demo_oracles, "write_fit_curves", lambda run, dest: True)
    root = zoo_at_12000
    s = Study("reacher", "sac", 48, 12000, "warmup")
    s.result.parent.mkdir(parents=True, exist_ok=True)
    common = {"knn_mse": 0.5, "knn_mse_per_target": {"dtheta1": 0.25}}
    s.result.write_text(
        json.dumps({"common_dataset": "srlfd/reacher-k16-train-v0", "common_quality": common})
    )
    other = root / "fitted-otherwise"
    out = _ship_tree(other, oracle="sac", ran={"model.init_args.lr_schedule": "cosine"}, suffix="-warmup")
    with pytest.raises(
        SystemExit, match=r"is not configs/reacher/srlfd-reacher-s48.yaml \(model.init_args.lr_schedule"
    ):
        demo_oracles.ship(s, out, root=other)
    out = _ship_tree(root, oracle="sac", suffix="-warmup")
    demo_oracles.ship(s, out, root=root)
    shipped = json.loads((root / "checkpoints" / "srlfd-reacher-s48.json").read_text())
    assert shipped["sha256"] == "new" and shipped["quality"] == common
    assert shipped["quality_dataset"] == "srlfd/reacher-k16-train-v0"
    readme = (root / "results" / "archive" / "srlfd-reacher-s48-6000-steps" / "README.md").read_text()
    assert "--oracle sac --recipe warmup`" in readme


def test_an_ae_study_row_says_how_the_shipped_srlfd_fares_against_it(monkeypatch):
    """A report with an AE study adds the column Table 1 asks for, shipped SRLfD − this row (final success rate,
    bootstrap interval), beside the difference to the AE's own shipped encoder; SRLfD rows get —."""
    from types import SimpleNamespace

    def cell(method, sha, finals):
        return SimpleNamespace(
            method=method,
            size=16,
            timesteps=20000,
            encoder_sha256={sha},
            finals=dict(enumerate(finals)),
            curves={k: ([10, 20], [f / 2, f]) for k, f in enumerate(finals)},
        )

    study = cell("ae", "new", [1.0, 1.0, 1.0])
    shipped = {
        ("srlfd", 16, 20000): ("srlfd-reacher-s16 (shipped)", "6000", cell("srlfd", "s", [0.8, 0.8, 0.8])),
        ("ae", 16, 20000): ("ae-reacher-s16 (shipped)", "3000", cell("ae", "old", [0.5, 0.5, 0.5])),
    }
    monkeypatch.setattr(
        demo_oracles, "_transfer_cells", lambda experiment, rs: ([("ae study", "6000", study)], shipped)
    )
    lines = demo_oracles._transfer_rows("reacher", [{"method": "ae"}])
    assert lines[3].endswith("| shipped SRLfD − this, final |")
    rows = {line.split(" | ")[0].lstrip("| "): line.rstrip(" |").split(" | ") for line in lines[5:]}
    assert rows["ae study"][-3:] == [
        "0.500 [0.500, 0.500]",
        "0.375 [0.375, 0.375]",
        "-0.200 [-0.200, -0.200]",
    ]
    assert rows["ae-reacher-s16 (shipped)"][-1] == "0.300 [0.300, 0.300]"
    assert rows["srlfd-reacher-s16 (shipped)"][-1] == "—"


def test_a_difference_needs_as_many_seeds_as_an_interval():
    """Two seeds get no bootstrap interval in a Table 1 cell, so none in a difference either (the report printed
    −0.066 [−0.140, −0.008] for a 2-seed study)."""
    assert demo_oracles._diff([1.0, 0.9], [0.8, 0.8, 0.8]) == "— (n < 3)"
    assert demo_oracles._diff([1.0, 0.9, 0.8], [0.8, 0.8, 0.8]).startswith("0.100 [")


def test_checkpoint_is_measured_on_the_zoo_frames_of_its_experiment(tmp_path, monkeypatch, capsys):
    """``--checkpoint``: a fit's checkpoint (say mid-run) measured like a study's encoder, with its step."""
    import lightning as L
    import torch

    from srlfd.datamodules.reacher import ReacherDemoDataModule, synthetic_demos
    from srlfd.models.srlfd import MultiHeadSRLfD

    torch.set_num_threads(1)
    train, val = synthetic_demos(2, 3, 8, seed=0), synthetic_demos(2, 2, 8, seed=1)
    dm = ReacherDemoDataModule.from_arrays(train, val, tasks=2, batch_per_task=4, steps_per_epoch=3)
    trainer = L.Trainer(
        max_epochs=1, logger=False, enable_checkpointing=False, enable_progress_bar=False, accelerator="cpu"
    )
    trainer.fit(MultiHeadSRLfD(state_dim=8, tasks=2, init_seed=0), dm)
    ckpt = tmp_path / "best.ckpt"
    trainer.save_checkpoint(ckpt)
    images = ReacherDemoDataModule.from_arrays(train, val, tasks=2, mode="images")
    images.setup("fit")
    asked = []

    def frames(dataset):
        asked.append(dataset)
        return images.quality_data("train", 40, seed=0), images.quality_data("val", 30, seed=1)

    monkeypatch.setattr("srlfd.quality.dataset_quality_data", frames)
    assert demo_oracles.main(["--checkpoint", str(ckpt), "--experiment", "reacher-noisy"]) == 0
    out = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert asked == ["srlfd/reacher-noisy-k16-train-v0"] and out["step"] == 3
    assert out["knn_mse"] == pytest.approx(sum(out["knn_mse_per_target"].values()))
    assert demo_oracles.SPREAD in out  # NaN here: synthetic frames have no near twins
    with pytest.raises(SystemExit):
        demo_oracles.main(["--checkpoint", str(tmp_path / "missing.ckpt")])


def test_knn_plot_has_one_bar_per_srlfd_fit_of_the_size_with_stopped_fits_marked(tmp_path, monkeypatch):
    """``--plot-knn``: every committed SRLfD study of the size (not other sizes, not AE / VAE studies) and every
    fit stopped mid-run become a bar of their experiment's panel, labelled by demonstrations, recipe and steps."""
    monkeypatch.setattr(demo_oracles, "RESULTS", tmp_path)
    monkeypatch.setattr(demo_oracles, "STOPPED", tmp_path / "stopped")
    (tmp_path / "stopped").mkdir()
    base = {"oracle": "analytic", "steps": 6000, "common_quality": {"knn_mse": 1.0}}
    studies = {
        "reacher-analytic-s48-6000.json": {"experiment": "reacher", "state_dim": 48},
        "reacher-sac-s48-3000.json": {
            "experiment": "reacher",
            "state_dim": 48,
            "oracle": "sac",
            "steps": 3000,
        },
        "reacher-analytic-s48-6000-paths2x.json": {
            "experiment": "reacher",
            "state_dim": 48,
            "recipe": "paths2x",
        },
        "reacher-analytic-s16-6000.json": {"experiment": "reacher", "state_dim": 16},
        "reacher-analytic-s48-6000-ae.json": {"experiment": "reacher", "state_dim": 48, "method": "ae"},
        "reacher-noisy-analytic-s48-6000.json": {"experiment": "reacher-noisy", "state_dim": 48},
    }
    for name, r in studies.items():
        (tmp_path / name).write_text(json.dumps({**base, **r}))
    (tmp_path / "stopped" / "reacher-analytic-s48-6000-shift3.json").write_text(json.dumps({
        "experiment": "reacher", "oracle": "analytic", "state_dim": 48, "recipe": "shift3", "planned_steps": 6000,
        "stopped_at_step": 3000, "knn_mse": 1.2}))  # fmt: skip
    rows = demo_oracles._knn_rows("reacher", 48)
    assert sorted((label, kind) for label, _, kind in rows) == [
        ("analytic, 6000 steps", "analytic"),
        ("analytic, paths2x recipe, 6000 steps", "analytic"),
        ("analytic, shift3 recipe, stopped at 3000 of 6000", "stopped"),
        ("sac, 3000 steps", "other"),
    ]
    assert [label for label, _, _ in demo_oracles._knn_rows("reacher-noisy", 48)] == ["analytic, 6000 steps"]
    out = demo_oracles.plot_knn(tmp_path / "fig" / "knn.png", 48)
    assert out.is_file() and out.stat().st_size > 10_000


def test_a_study_encoder_is_kept_under_results_and_used_once_runs_is_gone(tmp_path, monkeypatch):
    """A study's exported encoder (weights and card) and its fit's curves are copied under
    ``results/demo-oracles/encoders/{result stem}/``; once ``runs/`` has lost the export (a fresh clone), the study's
    registry is that copy, so its SAC runs and ``--ship`` still find the encoder the committed summaries used."""
    monkeypatch.setattr(demo_oracles, "RESULTS", tmp_path / "results")
    out = tmp_path / "runs"
    s = Study("reacher", "analytic", 16, 6000, method="ae")
    registry, name = s.registry(out), s.name
    assert demo_oracles.keep_encoder(s, out) is None  # nothing yet
    registry.mkdir(parents=True)
    card = {"sha256": "abc", "checkpoint": f"{ROOT}/runs/x/best.ckpt"}
    for suffix, text in ((".safetensors", "weights"), (".json", json.dumps(card))):
        (registry / f"{name}{suffix}").write_text(text)
    fit_run = s.folder(out) / f"pretrain-{s.tag}" / "reacher" / "ae-s16" / "seed0"
    fit_run.mkdir(parents=True)
    monkeypatch.setattr(
        demo_oracles, "write_fit_curves", lambda run, dest: dest.write_text(f"from {run.name}")
    )
    kept = demo_oracles.keep_encoder(s, out)
    assert kept == s.kept == tmp_path / "results" / "encoders" / "reacher-analytic-s16-6000-ae"
    assert (kept / f"{name}.safetensors").read_text() == "weights"
    # the committed copy names no folder of this machine
    assert json.loads((kept / f"{name}.json").read_text()) == {
        "sha256": "abc",
        "checkpoint": "runs/x/best.ckpt",
    }
    assert (kept / "pretrain.csv").read_text() == "from seed0"
    assert s.fit_run(out) == fit_run
    assert s.registry(out) == registry  # runs/ first
    shutil.rmtree(out)
    assert s.registry(out) == kept and s.fit_run(out) is None
    (kept / f"{name}.safetensors").write_text("kept")  # an existing copy is never overwritten
    assert demo_oracles.keep_encoder(s, out) == kept
    assert (kept / f"{name}.safetensors").read_text() == "kept"


@pytest.mark.parametrize("extra", [["--oracle", "sac", "--state-dim", "16"], ["--steps", "1000"]])
def test_ship_of_a_study_the_zoo_does_not_train_is_refused_before_any_work(capsys, monkeypatch, extra):
    """``--ship`` with another oracle's demonstrations or another length than the zoo entry's recipe stops at
    the parser, before a study runs."""
    monkeypatch.setattr(demo_oracles, "study", lambda *a: pytest.fail("a study ran"))
    with pytest.raises(SystemExit) as stop:
        demo_oracles.main(["--ship", *extra])
    assert stop.value.code == 2
    assert demo_oracles.NOT_SHIPPABLE in capsys.readouterr().err
    with pytest.raises(SystemExit, match=r"the zoo trains srlfd-reacher-s16 for 6000 steps on the analytic"):
        demo_oracles.ship(Study("reacher", "sac", 16, 6000), Path("runs"))


def test_a_failed_step_stops_the_study_with_one_line():
    """A fit that stops itself (a dead encoder at peak rate 2e-3) printed its error and then a traceback of the
    benchmark's own subprocess call; the study now ends on one line naming the exit status."""
    with pytest.raises(SystemExit, match="the step above exited 3"):
        demo_oracles._run([sys.executable, "-c", "raise SystemExit(3)"], dict(os.environ))


def test_help_lists_every_recipe(capsys):
    # a recipe's description with a "%" once crashed argparse's help formatting
    with pytest.raises(SystemExit) as stop:
        demo_oracles.main(["--help"])
    assert stop.value.code == 0
    out = " ".join(capsys.readouterr().out.split())
    for name in demo_oracles.RECIPES:
        assert f"{name}:" in out
    assert "first 5 % of the steps" in out


def test_fit_curves_plot_every_analytic_srlfd_fit_of_the_size_and_length(tmp_path, monkeypatch):
    """``--plot-fits``: the committed curves of the analytic oracle's SRLfD fits at the size and length, one per
    recipe, labelled with the fit's KNN-MSE; other sizes, lengths, oracles and methods, and fits that kept no
    curves, are left out."""
    monkeypatch.setattr(demo_oracles, "RESULTS", tmp_path)
    base = {"experiment": "reacher", "oracle": "analytic", "state_dim": 48, "steps": 6000, "val_loss": 0.05}
    studies = {
        "zoo": {},
        "lr2e-3-warmup": {"recipe": "lr2e-3-warmup"},
        "other size": {"state_dim": 16},
        "other oracle": {"oracle": "sac"},
        "ae": {"method": "ae"},
        "no curves": {"recipe": "seed1"},
    }
    for i, (name, extra) in enumerate(studies.items()):
        r = {**base, **extra, "common_quality": {"knn_mse": 1.0 + i / 10}}
        s = Study.of(r)
        s.result.write_text(json.dumps(r))
        if name != "no curves":
            s.kept.mkdir(parents=True)
            (s.kept / "pretrain.csv").write_text("step,time/wall_s,val/loss\n249,1.0,0.3\n499,2.0,0.2\n")
    curves = demo_oracles._fit_curves("reacher", 48, 6000)
    assert sorted((label, x, y, zoo) for label, x, y, zoo in curves) == [
        ("lr2e-3-warmup: val/loss 0.050, KNN-MSE 1.100", [250, 500], [0.3, 0.2], False),
        ("zoo: val/loss 0.050, KNN-MSE 1.000", [250, 500], [0.3, 0.2], True),
    ]
    assert demo_oracles._fit_curves("reacher-noisy", 48, 6000) == []
    out = demo_oracles.plot_fits(tmp_path / "fig" / "fits.png", 48, 6000)
    assert out.is_file() and out.stat().st_size > 10_000


def test_plot_keeps_only_the_studies_of_the_size_and_method_asked(tmp_path, monkeypatch):
    """``--plot PATH --state-dim S --method M`` draws the studies of that size and method and the shipped encoders
    they are set against, nothing of another size (the unfiltered figure had ~20 curves per panel)."""
    if not any((demo_oracles.RESULTS / "sac").glob("*-s16-*/*/*/seed*.json")):
        pytest.skip("no committed SAC runs of an S = 16 study")
    drawn: list[str] = []
    monkeypatch.setattr(demo_oracles, "plot_curves", lambda cells, out, names: drawn.extend(names))
    demo_oracles.plot(tmp_path / "curves.png", 48, "srlfd")
    assert drawn and all("-s48" in name for name in drawn)
    assert not any(name.startswith(("ae-", "vae-")) for name in drawn)
    # two studies of one oracle and recipe at other fit lengths had one legend label for two curves
    assert len(set(drawn)) == len(drawn)
    assert all(" fit steps, SAC " in name for name in drawn if "(shipped)" not in name)
    drawn.clear()
    demo_oracles.plot(tmp_path / "curves.png")
    assert any("-s16" in name for name in drawn)


def test_knn_against_sac_ranks_each_distinct_srlfd_encoder_once(tmp_path, monkeypatch):
    """Within SRLfD: every study encoder with SAC runs and the shipped one, each once (a study of the shipped
    encoder is the shipped row), paired with its KNN-MSE on the zoo's frames; other methods and encoders with
    fewer seeds than an interval needs stay out; the line gives Spearman's ρ over the pairs."""
    from types import SimpleNamespace

    monkeypatch.setattr(demo_oracles, "RESULTS", tmp_path / "results")

    def result(oracle, recipe, knn, method="srlfd"):
        return {"experiment": "reacher", "oracle": oracle, "state_dim": 48, "steps": 6000, "recipe": recipe,
                "method": method, "common_quality": {"knn_mse": knn}}  # fmt: skip

    def summaries(r, sha, finals):
        folder = Study.of(r).sac_results() / "reacher" / Study.of(r).name
        folder.mkdir(parents=True)
        for seed, f in enumerate(finals):
            summary = {"status": "done", "timesteps_done": 20_000, "encoder": Study.of(r).name,
                       "experiment": "reacher", "seed": seed, "state_dim": 48,
                       "encoder_card": {"method": r["method"], "sha256": sha},
                       "eval": [{"timesteps": 20_000, "success_rate": f}]}  # fmt: skip
            (folder / f"seed{seed}.json").write_text(json.dumps(summary))

    rs = [result("sac", "zoo", 0.88), result("analytic", "lr2e-3-warmup", 0.97),
          result("analytic", "zoo", 0.98), result("analytic", "zoo", 0.90, "ae"),
          result("analytic", "seed1", 0.70)]  # fmt: skip
    seeds = [[0.8, 0.9, 0.85], [0.9, 1.0, 0.95], [1.0, 1.0, 1.0], [1.0, 1.0, 1.0], [0.2, 0.3]]
    for r, sha, finals in zip(rs, ["a", "b", "shipped", "ae", "two seeds"], seeds, strict=True):
        summaries(r, sha, finals)
    shipped_cell = SimpleNamespace(encoder_sha256={"shipped"}, finals={0: 1.0, 1: 1.0, 2: 1.0})
    monkeypatch.setattr(
        demo_oracles,
        "_transfer_cells",
        lambda experiment, rs: (
            [],
            {("srlfd", 48, 20_000): ("srlfd-reacher-s48 (shipped)", "6000", shipped_cell)},
        ),
    )
    monkeypatch.setattr("srlfd.registry.find_entry", lambda name: name)
    monkeypatch.setattr("srlfd.registry.read_card", lambda entry: {"quality": {"knn_mse": 0.983}})
    ((size, timesteps, pairs),) = demo_oracles.knn_against_sac("reacher", rs)
    assert (size, timesteps) == (48, 20_000)
    assert [(e.knn_mse, e.success) for e in pairs] == [(0.88, pytest.approx(0.85)), (0.97, pytest.approx(0.95)),
                                                        (0.983, 1.0)]  # fmt: skip
    assert [e.mlp_velocity_r2 for e in pairs] == [
        None,
        None,
        None,
    ]  # none probed: the line ranks KNN-MSE only
    monkeypatch.setattr(demo_oracles, "MIN_RANKED", 3)
    (line,) = demo_oracles._knn_against_sac("reacher", rs)
    assert "SRLfD-48 (3 encoders with SAC 20k)" in line and "**+1.00**" in line
    monkeypatch.setattr(demo_oracles, "MIN_RANKED", 4)
    assert demo_oracles._knn_against_sac("reacher", rs) == []


def test_probe_keeps_a_measured_result_and_skips_a_study_without_its_encoder(tmp_path, monkeypatch):
    """``--probe``: a result that has its MLP read-out is returned as it is (nothing loaded); a study whose
    encoder is neither exported under ``--out`` nor kept gives ``None`` and its result file is not touched."""
    monkeypatch.setattr(demo_oracles, "RESULTS", tmp_path / "results")
    r = {"experiment": "reacher", "oracle": "sac", "state_dim": 48, "steps": 3000, "recipe": "warmup"}
    measured = {**r, demo_oracles.MLP_R2: {"dtheta1": 0.9, "dtheta2": 0.8}}
    assert demo_oracles.probe(measured, tmp_path / "runs") == {"dtheta1": 0.9, "dtheta2": 0.8}
    assert demo_oracles.probe(dict(r), tmp_path / "runs") is None
    assert not Study.of(r).result.exists()
    assert not demo_oracles._has_sac(r)
    (Study.of(r).sac_results() / "reacher").mkdir(parents=True)
    assert demo_oracles._has_sac(r)
