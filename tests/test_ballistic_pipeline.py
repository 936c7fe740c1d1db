"""Ballistic pipeline: configs through the CLI, fit + export + load round trip, tracker baselines, reproduce."""

from __future__ import annotations

import json
from pathlib import Path

import lightning as L
import pytest
import torch

from srlfd.ballistic_budgets import PretrainBudget
from srlfd.callbacks import ExportEncoder
from srlfd.cli import main
from srlfd.datamodules.ballistic import BallisticDataModule
from srlfd.errors import SrlfdError
from srlfd.models.recurrent import RecurrentSRLfD
from srlfd.registry import load_encoder
from srlfd.transfer.tracker import BASELINES, TrackerBudget, train_tracker

CONFIGS = sorted((Path(__file__).resolve().parent.parent / "configs" / "ballistic").glob("*.yaml"))
TINY = TrackerBudget(iterations_per_epoch=3, max_epochs=2, patience=1, lr=1e-3)


@pytest.fixture
def registry(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    reg = tmp_path / "registry"
    monkeypatch.setenv("SRLFD_REGISTRY", str(reg))
    monkeypatch.chdir(tmp_path)  # configs log under ./runs
    return reg


def test_there_are_ballistic_configs() -> None:
    assert {p.name for p in CONFIGS} >= {"srlfd.yaml", "srlfd-quick.yaml"}


@pytest.mark.parametrize("config", CONFIGS, ids=lambda p: p.name)
def test_config_parses(config: Path, registry: Path) -> None:
    from srlfd.lightning_cli import SrlfdCLI

    cli = SrlfdCLI(args=["--config", str(config)], run=False)
    assert isinstance(cli.model, RecurrentSRLfD)
    assert isinstance(cli.datamodule, BallisticDataModule)
    assert cli.model.tasks == cli.datamodule.tasks


@pytest.mark.parametrize("config", CONFIGS, ids=lambda p: p.name)
def test_config_fast_dev_run_exports(config: Path, registry: Path) -> None:
    # a fast_dev_run exports only when asked (issue 16)
    assert (
        main(["fit", "--config", str(config), "--trainer.fast_dev_run", "true", "--export.fast_dev_run=true"])
        == 0
    )
    encoder = load_encoder("srlfd-ballistic-s4-k6", registry=registry)
    assert encoder.card["method"] == "srlfd" and encoder.card["recurrent"] is True
    assert encoder.card["tasks"] == 6 and len(encoder.card["oracles_v0_alpha_deg"]) == 6


def test_fit_export_load_round_trip(registry: Path) -> None:
    L.seed_everything(0, verbose=False)
    model = RecurrentSRLfD(tasks=2, state_dim=3, lr=1e-2)
    data = BallisticDataModule(tasks=2, iterations_per_epoch=5, seed=0)
    trainer = L.Trainer(
        max_epochs=1,
        logger=False,
        enable_checkpointing=False,
        enable_progress_bar=False,
        enable_model_summary=False,
        callbacks=[ExportEncoder(registry=str(registry))],
    )
    trainer.fit(model, datamodule=data)
    loaded = load_encoder("srlfd-ballistic-s3-k2", registry=registry)
    obs = next(iter(data.val_dataloader()))["obs"].reshape(-1, 12, 2)
    gen = lambda: torch.Generator().manual_seed(1)  # noqa: E731
    with torch.no_grad():
        torch.testing.assert_close(
            loaded.unroll(obs, generator=gen()), model.phi.unroll(obs, generator=gen()), rtol=0, atol=0
        )
    assert not any(p.requires_grad for p in loaded.parameters())
    assert loaded.card["metrics"]["val/tracking_error"] > 0


@pytest.mark.parametrize("encoder", [*BASELINES, "srlfd-ballistic-s3-k2"])
def test_tracker_on_every_baseline(encoder: str, registry: Path, tmp_path: Path) -> None:
    if encoder.startswith("srlfd-"):
        from srlfd.nn import LinearRecurrentEncoder
        from srlfd.registry import save_encoder

        save_encoder(
            LinearRecurrentEncoder(3),
            encoder,
            {"method": "srlfd", "experiment": "ballistic", "tasks": 2},
            registry=registry,
        )
    summary = train_tracker(encoder, seed=0, budget=TINY, out=tmp_path / "runs")
    run_dir = Path(summary["run_dir"])
    assert run_dir.parent.parent == tmp_path / "runs" / "transfer" / "ballistic"
    expected = {
        "ground-truth": "ground-truth",
        "position": "position",
        "kalman": "kalman",
        "random": "random-s4",
        "end-to-end": "end-to-end-s4",
        "srlfd-ballistic-s3-k2": "srlfd-s3-k2",
    }
    assert run_dir.parent.name == expected[encoder] and run_dir.name == "seed0"
    assert list(run_dir.glob("events.out.tfevents.*"))
    on_disk = json.loads((run_dir / "summary.json").read_text())
    assert on_disk["tracking_error"] == summary["tracking_error"] > 0
    assert len(on_disk["val_history"]) == (1 if encoder == "kalman" else 2)
    if encoder != "kalman":  # the same seed gives the same run
        again = train_tracker(encoder, seed=0, budget=TINY, out=tmp_path / "runs")
        assert again["val_history"] == summary["val_history"]


@pytest.mark.parametrize("encoder", ["random", "srlfd-ballistic-s4-k3"])
def test_tracker_frozen_encoders_stay_frozen(
    encoder: str, registry: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """The phi that train_tracker itself builds (spied on, not a local copy) keeps its weights, and the optimiser
    holds psi_new's parameters only."""
    from srlfd.nn import LinearRecurrentEncoder
    from srlfd.registry import save_encoder
    from srlfd.transfer import _tracker_impl

    if encoder == "random":
        reference = LinearRecurrentEncoder(4, init_std=0.02, seed=0)  # what the baseline builds for seed 0
    else:
        torch.manual_seed(0)
        reference = LinearRecurrentEncoder(4)
        save_encoder(reference, encoder, {"method": "srlfd", "experiment": "ballistic", "tasks": 2})
    before = {k: v.clone() for k, v in reference.state_dict().items()}
    used: list = []
    real = _tracker_impl.TrackerModule

    class Spy(real):  # type: ignore[misc, valid-type]
        def __init__(self, *args, **kwargs) -> None:
            super().__init__(*args, **kwargs)
            used.append(self)

    monkeypatch.setattr(_tracker_impl, "TrackerModule", Spy)
    train_tracker(encoder, seed=0, budget=TINY, out=tmp_path / "runs")
    (module,) = used
    phi = module.states.encoder
    assert phi.state_dict().keys() == before.keys()
    assert all(torch.equal(before[k], v) for k, v in phi.state_dict().items())
    assert not any(p.requires_grad for p in phi.parameters())
    optimised = {id(p) for g in module.optimizers().optimizer.param_groups for p in g["params"]}
    assert optimised and not optimised & {id(p) for p in phi.parameters()}
    assert len(optimised) == 4  # psi_new: 2 weights + 2 biases


def test_tracker_cli_validates_inputs(registry: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["transfer", "tracker", "--encoder", "srlfd-balistic-s4-k6"]) == 2
    assert "no encoder named" in capsys.readouterr().err
    assert main(["transfer", "tracker", "--encoder", "random", "--iterations", "0"]) == 2
    assert "must be positive" in capsys.readouterr().err
    assert main(["transfer", "tracker", "--encoder", "kalman", "--kalman-position-var", "-1"]) == 2
    with pytest.raises(SrlfdError, match="state-dim"):
        train_tracker("end-to-end", state_dim=0, budget=TINY)
    assert main(["transfer", "tracker", "--encoder", "ground-truth", "--hidden", "0"]) == 2
    assert "--hidden must be positive" in capsys.readouterr().err


def test_tracker_cli_kalman(registry: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "k"
    assert (
        main(["transfer", "tracker", "--encoder", "kalman", "--kalman-position-var", "1", "--out", str(out)])
        == 0
    )
    summary = json.loads((out / "transfer" / "ballistic" / "kalman" / "seed0" / "summary.json").read_text())
    assert summary["kalman_position_var"] == 1.0 and 1e-3 < summary["tracking_error"] < 1.0


def test_reproduce_small_plan_is_deterministic(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    import srlfd.reproduce.ballistic as rb
    import srlfd.transfer.tracker as tr

    monkeypatch.setitem(
        rb.PRETRAIN_BUDGETS,
        "quick",
        PretrainBudget(iterations_per_epoch=4, max_epochs=2, patience=1, lr=1e-2),
    )
    monkeypatch.setitem(tr.TRACKER_BUDGETS, "quick", TINY)
    monkeypatch.setattr(rb, "K_SWEEP", (2, 6))
    monkeypatch.setattr(rb, "SD_SWEEP", (3, 4))
    monkeypatch.chdir(tmp_path)
    repo_zoo = (
        Path(__file__).resolve().parent.parent / "checkpoints"
    )  # ships srlfd-ballistic-*: must stay untouched
    zoo_before = [p.stat().st_mtime_ns for p in repo_zoo.glob("*ballistic*")]
    tables = [
        rb.reproduce(
            "quick",
            seeds=2,
            sweep_seeds=1,
            wide_seeds=1,
            out=tmp_path / f"runs{i}",
            report=tmp_path / f"rep{i}",
        )
        for i in range(2)
    ]
    assert tables[0] == tables[1], "the same command twice must give identical tables"
    assert set(tables[0]) == {"table2a", "table2a-wide", "table2b", "table2c"}
    assert "| `ground-truth` < `srlfd-s4-k6` |" in tables[0]["table2a"]  # the orderings, with a verdict
    assert any(v in tables[0]["table2a"] for v in ("**holds**", "**tie**", "**reversed**"))
    for key in (
        "srlfd-s4-k6",
        "kalman",
        "kalman-pvar1",
        "ground-truth",
        "position",
        "random-s4",
        "end-to-end-s4",
    ):
        assert f"`{key}`" in tables[0]["table2a"]
    assert "`srlfd-s4-k2`" in tables[0]["table2b"] and "`srlfd-s4-k6`" in tables[0]["table2b"]
    assert "`srlfd-s3-k6`" in tables[0]["table2c"]
    for name in ("table.md", "table.csv", "boxplot.png"):
        assert (tmp_path / "rep0" / "table2a" / name).is_file()
    assert (tmp_path / "runs0" / "registry" / "seed0" / "srlfd-ballistic-s4-k6.json").is_file()
    assert (tmp_path / "runs0" / "pretrain" / "ballistic" / "srlfd-s4-k6" / "seed0").is_dir()
    assert [p.stat().st_mtime_ns for p in repo_zoo.glob("*ballistic*")] == zoo_before, (
        "reproduce wrote into the repo's checkpoints/; it must write under <out>/registry only"
    )
    # Each exported card says how to reproduce it and what its tracker measured.
    reg = tmp_path / "runs0" / "registry" / "seed0"
    for name in (
        "srlfd-ballistic-s4-k6",
        "srlfd-ballistic-s3-k6",
        "srlfd-ballistic-s4-k2",
        "random-ballistic-s4",
    ):
        card = json.loads((reg / f"{name}.json").read_text())
        assert card["command"] == (
            "srlfd reproduce ballistic --budget quick --seeds 2 --sweep-seeds 1 --wide-seeds 1"
        )
        assert card["budget"] == "quick" and card["config"] and card["seed"] == 0
        tracker = card["transfer"]["tracker"]
        seeds = [0, 1] if name in ("srlfd-ballistic-s4-k6", "random-ballistic-s4") else [0]
        assert tracker["seeds"] == seeds and tracker["command"] == card["command"]
        assert tracker["this_encoder"]["seeds"] == [0]  # seed 0's own run, on these very weights
        summary_dir = {
            "srlfd-ballistic-s4-k6": "ballistic/srlfd-s4-k6",
            "srlfd-ballistic-s3-k6": "ballistic-sweep-sd/srlfd-s3-k6",
            "srlfd-ballistic-s4-k2": "ballistic-sweep-k/srlfd-s4-k2",
            "random-ballistic-s4": "ballistic/random-s4",
        }[name]
        summary = json.loads(
            (tmp_path / "runs0" / "transfer" / summary_dir / "seed0" / "summary.json").read_text()
        )
        assert tracker["this_encoder"]["tracking_error"] == summary["tracking_error"]
        assert tracker["per_seed"]["0"] == pytest.approx(summary["tracking_error"] * 1e3)
        if len(seeds) > 1:  # the mean over seeds, with its interval (as the SAC cards)
            assert tracker["tracking_error_x1e3"] == pytest.approx(sum(tracker["per_seed"].values()) / 2)
            assert len(tracker["tracking_error_x1e3_ci95"]) == 2
    assert json.loads((reg / "srlfd-ballistic-s4-k6.json").read_text())["dataset_id"] == (
        "generated:ballistic-oracles-k6-seed0"
    )

    # An interrupted reproduction resumes: the same command on the same --out reruns only the jobs that did not
    # record their runs (here: none, then the one whose record is deleted), and gives the same tables.
    calls: list[str] = []
    real_run_job = rb.run_job

    def counting_run_job(job, *args, **kwargs):  # type: ignore[no-untyped-def]
        calls.append(job["kind"])
        return real_run_job(job, *args, **kwargs)

    monkeypatch.setattr(rb, "run_job", counting_run_job)
    again = dict(seeds=2, sweep_seeds=1, wide_seeds=1, out=tmp_path / "runs0", report=tmp_path / "rep-again")
    assert rb.reproduce("quick", **again) == tables[0] and calls == []
    (tmp_path / "runs0" / rb.JOB_SUMMARY.format(i=0)).unlink()
    assert rb.reproduce("quick", **again) == tables[0] and len(calls) == 1
    assert rb.reproduce("quick", **again, restart=True) == tables[0] and len(calls) == 1 + len(
        [j for ph in rb.plan(2, 1, 1) for j in ph]
    )


def test_exported_random_baseline_is_the_trackers(tmp_path: Path) -> None:
    """``random-ballistic-s4`` in the registry holds exactly the phi ``--encoder random`` trains on (same seed)."""
    from srlfd.reproduce.ballistic import export_random_baseline
    from srlfd.transfer.tracker import _build_states

    name = export_random_baseline(
        4, seed=3, registry=tmp_path / "reg", command="srlfd reproduce ballistic", budget_name="quick"
    )
    loaded = load_encoder(name, registry=tmp_path / "reg")
    built = _build_states("random", 4, seed=3, registry=None)[0].encoder
    for key, value in built.state_dict().items():
        assert torch.equal(loaded.state_dict()[key], value), key
    assert loaded.card["method"] == "random" and loaded.card["init_args"]["init_std"] == 0.02


def test_cosine_schedule_anneals_to_zero(tmp_path: Path) -> None:
    """The quick budget's ``cosine`` schedule starts at ``lr`` and reaches 0 at the run's last step."""
    model = RecurrentSRLfD(tasks=2, state_dim=3, lr=1e-2, lr_schedule="cosine")
    data = BallisticDataModule(tasks=2, batch_size=8, iterations_per_epoch=5, seed=0)
    seen: list[float] = []

    class Record(L.Callback):
        def on_train_batch_start(self, trainer, pl_module, batch, batch_idx):  # type: ignore[no-untyped-def]
            seen.append(trainer.optimizers[0].param_groups[0]["lr"])

    trainer = L.Trainer(
        max_epochs=2,
        accelerator="cpu",
        logger=False,
        enable_checkpointing=False,
        enable_progress_bar=False,
        enable_model_summary=False,
        callbacks=[Record()],
    )
    trainer.fit(model, datamodule=data)
    assert len(seen) == 10 and seen[0] == pytest.approx(1e-2)
    assert all(a > b for a, b in zip(seen, seen[1:], strict=False)) and seen[-1] < 1e-3
    assert trainer.optimizers[0].param_groups[0]["lr"] == pytest.approx(0.0, abs=1e-12)
    with pytest.raises(ValueError, match="lr_schedule"):
        RecurrentSRLfD(lr_schedule="step")


def test_tracker_standardizer_whitens_states_and_keeps_constant_dims() -> None:
    from torch import nn

    from srlfd.datamodules.ballistic import BallisticTrackerDataModule
    from srlfd.transfer._tracker_impl import GroundTruthStates, TrackerModule

    batch = BallisticTrackerDataModule(iterations_per_epoch=1, seed=3).standardizer_batch(512)
    module = TrackerModule(GroundTruthStates(), 4, standardize=True)
    module.fit_standardizer(batch)
    s = (GroundTruthStates()(batch)[:, 1:-1].reshape(-1, 4) - module.state_mean) / module.state_std
    torch.testing.assert_close(s.mean(0), torch.zeros(4), atol=1e-4, rtol=0)
    torch.testing.assert_close(s.std(0), torch.ones(4), atol=1e-4, rtol=0)

    class WithConstant(nn.Module):  # a dimension equal to 7 everywhere carries nothing to rescale
        def forward(
            self, b: dict[str, torch.Tensor], generator: torch.Generator | None = None
        ) -> torch.Tensor:
            return torch.cat([b["obs"], torch.full_like(b["obs"][..., :1], 7.0)], dim=-1)

    module = TrackerModule(WithConstant(), 3, standardize=True)
    module.fit_standardizer(batch)
    assert module.state_std[2] == 1.0 and module.state_mean[2] == 7.0
    assert {"state_mean", "state_std"} <= set(module.state_dict())  # saved with the tracker


def test_tracker_standardize_and_train_law_are_wired(registry: Path, tmp_path: Path) -> None:
    from dataclasses import replace

    raw = train_tracker("ground-truth", seed=0, budget=TINY, out=tmp_path / "a")
    std = train_tracker("ground-truth", seed=0, budget=replace(TINY, standardize=True), out=tmp_path / "b")
    assert raw["standardize"] is False and std["standardize"] is True
    assert std["val_history"] != raw["val_history"]
    narrow = train_tracker(
        "ground-truth", seed=0, budget=replace(TINY, train_law="validation"), out=tmp_path / "c"
    )
    assert raw["train_law"] == "oracles" and narrow["train_law"] == "validation"
    assert narrow["val_history"] != raw["val_history"]


def test_tracker_train_laws() -> None:
    from srlfd.datamodules.ballistic import BallisticTrackerDataModule

    def launch_speeds(law: str) -> torch.Tensor:
        dm = BallisticTrackerDataModule(iterations_per_epoch=1, seed=0, train_law=law)
        return next(iter(dm.train_dataloader()))["vel"][:, 0].norm(dim=-1)

    torch.testing.assert_close(launch_speeds("validation"), torch.full((256,), 20.0))
    wide = launch_speeds("oracles")
    assert float(wide.min()) >= 10.0 and float(wide.max()) <= 30.0 and float(wide.std()) > 3.0
    with pytest.raises(ValueError, match="train_law"):
        BallisticTrackerDataModule(train_law="everything")
    from srlfd.datamodules.ballistic import TRACKER_TRAIN_LAWS
    from srlfd.transfer.tracker import TRAIN_LAWS

    assert set(TRAIN_LAWS) == set(TRACKER_TRAIN_LAWS)  # the CLI's choices are the datamodule's laws


def test_quiet_lightning_silences_trainer_banners_in_a_fresh_process() -> None:
    import subprocess
    import sys

    code = (
        "from srlfd.runs import quiet_lightning\nquiet_lightning()\n"
        "import lightning as L\nL.Trainer(accelerator='cpu', logger=False, enable_progress_bar=False)\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert "GPU available" not in out.stdout + out.stderr


@pytest.mark.parametrize(
    "flags, match",
    [
        (["--seed", "-1"], r"--seed must be an integer in \[0, 2147483647\], got -1"),
        (["--seed", str(2**40)], "--seed must be an integer"),
        (["--seed", str(2**64)], "--seed must be an integer"),
        (["--lr", "nan"], "--lr must be positive .*got nan"),
        (["--lr", "inf"], "--lr must be positive .*got inf"),
        (["--lr", "1e30"], "--lr must be at most 1.0"),
        (["--iterations", "0"], "--iterations must be positive"),
        (["--epochs", str(10**12)], "--epochs must be at most"),
        (
            ["--encoder", "kalman", "--kalman-position-var", "-1"],
            "--kalman-position-var must be non-negative",
        ),
        (
            ["--encoder", "kalman", "--kalman-position-var", "nan"],
            "--kalman-position-var must be non-negative",
        ),
        (["--hidden", "0"], "--hidden must be positive"),
    ],
)
def test_tracker_flags_are_refused_before_anything_is_written(
    flags: list[str], match: str, registry: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """Issue 16 item 13 and "tests that cannot catch what they claim": a bad flag is one line and exit 2, and the
    run folder of an earlier run is left as it was (the tracker used to delete it and write events first)."""
    import re

    encoder = flags[flags.index("--encoder") + 1] if "--encoder" in flags else "random"
    flags = [f for i, f in enumerate(flags) if f != "--encoder" and (i == 0 or flags[i - 1] != "--encoder")]
    folder = "kalman" if encoder == "kalman" else "random-s4"
    earlier = tmp_path / "runs" / "transfer" / "ballistic" / folder / "seed0" / "summary.json"
    earlier.parent.mkdir(parents=True)
    earlier.write_text("{}")
    argv = ["transfer", "tracker", "--encoder", encoder, "--budget", "smoke", "--out", str(tmp_path / "runs")]
    assert main([*argv, *flags]) == 2
    err = capsys.readouterr().err
    assert re.search(match, err) and len(err.strip().splitlines()) == 1 and "Traceback" not in err
    files = sorted(p.relative_to(tmp_path / "runs") for p in (tmp_path / "runs").rglob("*") if p.is_file())
    assert files == [earlier.relative_to(tmp_path / "runs")] and earlier.read_text() == "{}"


def test_a_diverged_tracker_writes_strict_json_and_fails(
    registry: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    """Issue 16 item 13: a non-finite tracking error is null in summary.json (NaN is not JSON), and the CLI says
    the run diverged in one line instead of exiting 0 with "tracking error nan"."""
    from srlfd.transfer import tracker

    monkeypatch.setattr(tracker, "_kalman_error", lambda var: float("nan"))
    out = tmp_path / "runs"
    assert main(["transfer", "tracker", "--encoder", "kalman", "--out", str(out)]) == 2
    assert "training diverged" in capsys.readouterr().err
    text = (out / "transfer" / "ballistic" / "kalman" / "seed0" / "summary.json").read_text()

    def refuse(name: str) -> float:
        raise AssertionError(f"{name} in summary.json")

    summary = json.loads(text, parse_constant=refuse)
    assert summary["tracking_error"] is None and summary["diverged"] is True
    assert summary["val_history"] == [None] and summary["tracking_error_best"] is None


def test_tracker_summary_says_which_encoder_file_was_loaded(registry: Path, tmp_path: Path) -> None:
    """Issue 16 item 11: a run on a registry encoder records the card's path and sha256, and the shipped entry it
    shadows, if any (a shadowed srlfd-ballistic-s4-k6 gave 1545 m² and the summary named only the encoder)."""
    from srlfd.nn import LinearRecurrentEncoder
    from srlfd.registry import ShadowedEntryWarning, save_encoder, shipped_zoo

    name = "srlfd-ballistic-s4-k6"
    path = save_encoder(
        LinearRecurrentEncoder(4), name, {"method": "srlfd", "experiment": "ballistic", "tasks": 6}
    )
    with pytest.warns(ShadowedEntryWarning):
        summary = train_tracker(name, seed=0, budget=TINY, out=tmp_path / "runs")
    card = json.loads(path.read_text())
    on_disk = json.loads((Path(summary["run_dir"]) / "summary.json").read_text())
    assert (
        on_disk["encoder_card"]["path"] == str(path) and on_disk["encoder_card"]["sha256"] == card["sha256"]
    )
    assert on_disk["encoder_card"]["shadows"] == str(shipped_zoo() / f"{name}.json")
    shipped = train_tracker(name, seed=0, budget=TINY, out=tmp_path / "zoo-runs", registry=str(shipped_zoo()))
    assert shipped["encoder_card"]["path"] == str(shipped_zoo() / f"{name}.json")
    assert "shadows" not in shipped["encoder_card"]


def test_quick_config_is_the_reproductions_quick_budget():
    """One quick budget: `srlfd fit --config configs/ballistic/srlfd-quick.yaml` trains what the quick reproduction
    (and so the shipped ballistic zoo) trains: the file is generated from srlfd.ballistic_budgets, and its values
    are the budget's."""
    import yaml

    from srlfd.ballistic_budgets import PRETRAIN_BUDGETS, quick_config_yaml

    path = next(p for p in CONFIGS if p.name == "srlfd-quick.yaml")
    assert path.read_text() == quick_config_yaml(), (
        "configs/ballistic/srlfd-quick.yaml is stale: python -m srlfd.ballistic_budgets > "
        "configs/ballistic/srlfd-quick.yaml"
    )
    budget = PRETRAIN_BUDGETS["quick"]
    cfg = yaml.safe_load(path.read_text())
    stop = next(c for c in cfg["trainer"]["callbacks"] if c["class_path"].endswith("EarlyStopping"))
    assert cfg["data"]["init_args"]["iterations_per_epoch"] == budget.iterations_per_epoch
    assert cfg["trainer"]["max_epochs"] == budget.max_epochs
    assert stop["init_args"]["patience"] == budget.patience
    assert cfg["model"]["init_args"]["lr"] == budget.lr
    assert cfg["model"]["init_args"]["lr_schedule"] == budget.lr_schedule


def test_tracker_config_file_through_jsonargparse(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """`srlfd transfer tracker --config FILE` reads TrackerConfig from YAML (flags override it); an unknown key or a
    wrong type is one line naming it; the flags' help comes from the dataclass's docstring."""
    from srlfd.transfer.tracker import TrackerConfig, _field_help

    cfg = tmp_path / "tracker.yaml"
    cfg.write_text(f"encoder: kalman\nseed: 3\nout: {tmp_path / 'runs'}\nkalman_position_var: 5.0\n")
    assert main(["transfer", "tracker", "--config", str(cfg), "--kalman-position-var", "1"]) == 0
    summary = json.loads(
        (tmp_path / "runs" / "transfer" / "ballistic" / "kalman" / "seed3" / "summary.json").read_text()
    )
    assert summary["seed"] == 3 and summary["kalman_position_var"] == 1.0  # the flag beat the file
    bad = tmp_path / "bad.yaml"
    bad.write_text("encoder: kalman\nbogus: 1\n")
    capsys.readouterr()
    assert main(["transfer", "tracker", "--config", str(bad)]) == 2
    err = capsys.readouterr().err
    assert "bogus" in err and len(err.strip().splitlines()) == 1
    helps = _field_help()
    assert set(helps) == {f for f in TrackerConfig.__dataclass_fields__}
    assert helps["hidden"] == "psi_new's hidden width (paper: 32)."


def test_paper_config_is_the_paper_budget():
    """`configs/ballistic/srlfd.yaml` trains at srlfd.ballistic_budgets PRETRAIN_BUDGETS["paper"]."""
    import yaml

    from srlfd.ballistic_budgets import PRETRAIN_BUDGETS

    budget = PRETRAIN_BUDGETS["paper"]
    cfg = yaml.safe_load(next(p for p in CONFIGS if p.name == "srlfd.yaml").read_text())
    stop = next(c for c in cfg["trainer"]["callbacks"] if c["class_path"].endswith("EarlyStopping"))
    assert cfg["data"]["init_args"]["iterations_per_epoch"] == budget.iterations_per_epoch
    assert cfg["trainer"]["max_epochs"] == budget.max_epochs
    assert stop["init_args"]["patience"] == budget.patience
    assert cfg["model"]["init_args"]["lr"] == budget.lr
    assert cfg["model"]["init_args"].get("lr_schedule", "constant") == budget.lr_schedule


def test_report_flags_tracker_runs_that_have_not_ended(tmp_path: Path) -> None:
    """A report written while jobs still run (or after an interrupt) must say which rows are partial."""
    from srlfd.reproduce.ballistic import _unfinished_runs

    for name, done in (("srlfd-s4-k6/seed0", True), ("srlfd-s4-k6/seed1", False), ("position/seed0", False)):
        d = tmp_path / "transfer" / "ballistic" / name
        d.mkdir(parents=True)
        (d / "events.out.tfevents.1.host.1.0").write_bytes(b"")
        if done:
            (d / "summary.json").write_text("{}")
    (tmp_path / "transfer" / "ballistic" / "kalman" / "seed0").mkdir(parents=True)  # no events: not a run yet
    assert _unfinished_runs(tmp_path, ["ballistic", "ballistic-wide"]) == [
        "ballistic/position/seed0",
        "ballistic/srlfd-s4-k6/seed1",
    ]


def test_tracker_takes_every_learning_rate_schedule(tmp_path: Path) -> None:
    """`srlfd transfer tracker --lr-schedule` offers every schedule srlfd.optim builds (it used to list only
    constant and cosine, so warmup-cosine was refused by argparse), and the run records the one it used."""
    from srlfd.schedules import LR_SCHEDULES

    for schedule in LR_SCHEDULES:
        out = tmp_path / schedule
        argv = ["transfer", "tracker", "--encoder", "ground-truth", "--budget", "smoke", "--out", str(out)]
        assert main([*argv, "--lr-schedule", schedule]) == 0, schedule
        summary = json.loads(next(out.rglob("summary.json")).read_text())
        assert summary["lr_schedule"] == schedule
