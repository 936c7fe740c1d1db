"""Issue 18 item 7: progress bars (off with --quiet, under CI, off a terminal), HParams on every `srlfd fit`,
fit runs in seed{N} folders, test/validate events beside the fit's folder, SAC progress."""

from __future__ import annotations

import io
from pathlib import Path

import pytest
import yaml

from srlfd.cli import main
from srlfd.runs import progress_enabled

ROOT = Path(__file__).resolve().parent.parent
BALLISTIC = ROOT / "configs" / "ballistic" / "srlfd.yaml"
TINY = [
    "--data.init_args.iterations_per_epoch=3",
    "--trainer.max_epochs=2",
    "--trainer.limit_val_batches=1",
    "--trainer.limit_test_batches=1",
]


class _Stream(io.StringIO):
    def __init__(self, tty: bool) -> None:
        super().__init__()
        self.tty = tty

    def isatty(self) -> bool:
        return self.tty


def test_progress_enabled_only_on_a_terminal_outside_ci(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv("CI", raising=False)
    monkeypatch.delenv("SRLFD_PROGRESS", raising=False)
    assert progress_enabled(stream=_Stream(True)) and not progress_enabled(stream=_Stream(False))
    assert not progress_enabled(quiet=True, stream=_Stream(True))
    monkeypatch.setenv("CI", "true")
    assert not progress_enabled(stream=_Stream(True))
    monkeypatch.setenv("SRLFD_PROGRESS", "1")  # forced on, e.g. into a log file; --quiet still wins
    assert progress_enabled(stream=_Stream(False)) and not progress_enabled(quiet=True)
    monkeypatch.setenv("SRLFD_PROGRESS", "0")
    monkeypatch.delenv("CI")
    assert not progress_enabled(stream=_Stream(True))


def test_no_shipped_config_turns_the_progress_bar_off() -> None:
    """The configs leave the bar to `srlfd fit` (generated Reacher configs included)."""
    from srlfd.configs.reacher.generate import all_configs

    for path in sorted((ROOT / "configs").rglob("*.yaml")):
        trainer = (yaml.safe_load(path.read_text()) or {}).get("trainer") or {}
        assert "enable_progress_bar" not in trainer, path
    assert all("enable_progress_bar" not in text for text in all_configs().values())


@pytest.fixture
def workdir(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    monkeypatch.setenv("SRLFD_REGISTRY", str(tmp_path / "registry"))
    monkeypatch.chdir(tmp_path)  # the config logs under ./runs/pretrain
    return tmp_path


@pytest.mark.parametrize(
    ("env", "extra", "bar"),
    [
        ({"SRLFD_PROGRESS": "1"}, [], True),
        ({"SRLFD_PROGRESS": "1"}, ["--quiet"], False),
        ({"SRLFD_PROGRESS": "1"}, ["--no-progress"], False),
        ({"CI": "true"}, [], False),
        ({"CI": "true"}, ["--trainer.enable_progress_bar=true"], True),  # an explicit choice wins over auto
    ],
)
def test_fit_progress_bar(
    workdir: Path, monkeypatch: pytest.MonkeyPatch, env: dict[str, str], extra: list[str], bar: bool
) -> None:
    from srlfd.lightning_cli import SrlfdCLI

    monkeypatch.delenv("CI", raising=False)
    monkeypatch.delenv("SRLFD_PROGRESS", raising=False)
    for k, v in env.items():
        monkeypatch.setenv(k, v)
    cli = SrlfdCLI(args=["--config", str(BALLISTIC), *extra], run=False)
    assert (cli.trainer.progress_bar_callback is not None) is bar


def _session(run: Path) -> tuple[str, dict[str, object]]:
    """The HParams session-start record of a run folder: (group name, hparams)."""
    from tensorboard.backend.event_processing import event_file_loader
    from tensorboard.plugins.hparams import metadata

    for f in sorted(run.glob("events.out.tfevents.*")):
        for ev in event_file_loader.EventFileLoader(str(f)).Load():
            for v in ev.summary.value:
                if v.tag == metadata.SESSION_START_INFO_TAG:
                    info = metadata.parse_session_start_info_plugin_data(v.metadata.plugin_data.content)
                    values = {
                        k: (h.number_value if h.HasField("number_value") else h.string_value)
                        for k, h in info.hparams.items()
                    }
                    return info.group_name, values
    raise AssertionError(f"no HParams session in {run}")


def test_fit_logs_to_seed_folder_with_hparams_and_test_logs_beside(workdir: Path) -> None:
    from srlfd.compare import read_scalars

    assert main(["fit", "--config", str(BALLISTIC), "--seed_everything", "3", "--quiet", *TINY]) == 0
    group = workdir / "runs" / "pretrain" / "ballistic" / "srlfd-s4-k6"
    run = group / "seed3"
    assert sorted(p.name for p in group.iterdir()) == ["seed3"]  # no version_0
    name, hp = _session(run)
    assert name == "srlfd-s4-k6"
    assert {k: hp[k] for k in ("phase", "method", "experiment", "state_dim", "k", "seed", "budget")} == {
        "phase": "pretrain",
        "method": "srlfd",
        "experiment": "ballistic",
        "state_dim": 4.0,
        "k": 6.0,
        "seed": 3.0,
        "budget": "paper",
    }
    assert hp["lr"] == pytest.approx(1e-4)
    scalars = read_scalars(run)
    val = scalars["val/tracking_error"][1]
    assert scalars["final/val/tracking_error"][1][-1] == pytest.approx(val[-1])
    assert scalars["best/val/tracking_error"][1][-1] == pytest.approx(val.min())
    assert yaml.safe_load((run / "hparams.yaml").read_text())["budget"] == "paper"
    events = sorted(run.glob("events.out.tfevents.*"))

    ckpt = next((run / "checkpoints").glob("best*.ckpt"))
    args = ["--config", str(BALLISTIC), "--seed_everything", "3", "--quiet", *TINY, "--ckpt_path", str(ckpt)]
    assert main(["test", *args]) == 0
    assert main(["validate", *args]) == 0
    assert sorted(run.glob("events.out.tfevents.*")) == events  # nothing new inside the fit's folder
    assert "test/tracking_error" in read_scalars(group / "test" / "seed3")
    assert "val/tracking_error" in read_scalars(group / "validate" / "seed3")


def test_sac_prints_progress_unless_no_progress(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    from srlfd.transfer import sac

    monkeypatch.setenv("SRLFD_PROGRESS", "1")
    base = [
        "transfer",
        "sac",
        "--encoder",
        "ground-truth",
        "--timesteps",
        "120",
        "--learning-starts",
        "60",
        "--batch-size",
        "16",
        "--buffer-size",
        "500",
        "--eval-every",
        "100",
        "--eval-episodes",
        "2",
        "--net-arch",
        "32",
        "32",
        "--out",
        str(tmp_path / "runs"),
    ]
    assert main(base) == 0
    err = capsys.readouterr().err
    assert "sac ground-truth reacher seed 0" in err and "120/120" in err and "success=" in err
    assert main([*base, "--overwrite", "--no-progress"]) == 0
    assert "120/120" not in capsys.readouterr().err
    monkeypatch.delenv("SRLFD_PROGRESS")
    monkeypatch.setenv("CI", "true")  # quiet under CI
    assert main([*base, "--overwrite"]) == 0
    assert "120/120" not in capsys.readouterr().err
    assert sac.SacConfig().progress is True
