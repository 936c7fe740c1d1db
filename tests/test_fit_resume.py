"""An interrupted Reacher fit continues from its ``last.ckpt`` (``--ckpt_path last``) instead of starting again,
refuses a checkpoint of another configuration, and the runners pass the flag when there is one to resume."""

from __future__ import annotations

import time
from pathlib import Path

import pytest
import torch
from tiny_reacher import tiny_datamodule

from srlfd.datamodules.reacher import synthetic_demos
from srlfd.errors import SrlfdError

ROOT = Path(__file__).resolve().parent.parent
CONFIG = ROOT / "configs" / "reacher" / "srlfd-reacher-s16.yaml"
NAME = "srlfd-reacher-s16"


@pytest.fixture(scope="module")
def demos():
    return synthetic_demos(2, 2, 6, seed=0), synthetic_demos(2, 2, 6, seed=1)


def _fit(demos, tmp_path: Path, epochs: int, *extra: str, ckpt_path: str | None = None) -> dict:
    """The shipped SRLfD-16 config, 2 tasks, 2 steps per epoch, for ``epochs`` epochs; returns the card."""
    from srlfd.lightning_cli import SrlfdCLI
    from srlfd.registry import read_card

    torch.set_num_threads(1)
    args = [
        "--config",
        str(CONFIG),
        f"--trainer.logger.init_args.save_dir={tmp_path / 'runs'}",
        "--trainer.accelerator=cpu",
        "--trainer.devices=1",
        "--trainer.precision=32-true",
        "--trainer.enable_model_summary=false",
        "--trainer.enable_progress_bar=false",
        f"--trainer.max_epochs={epochs}",
        "--model.init_args.tasks=2",
        *extra,
    ]
    cli = SrlfdCLI(args=args, run=False)
    dm = tiny_datamodule(demos, cli.datamodule.mode)
    cli.trainer.fit(cli.model, datamodule=dm, ckpt_path=ckpt_path)
    return read_card(tmp_path / "registry" / f"{NAME}.json")


def _last(tmp_path: Path) -> Path:
    (last,) = (tmp_path / "runs").rglob("checkpoints/last.ckpt")
    return last


def test_reacher_fit_resumes_from_last_checkpoint(demos, tmp_path, monkeypatch):
    """The bug: the Reacher configs kept only best.ckpt, so a fit cut short (a session's end) started again from
    step 0. Now every validation writes last.ckpt, and the resumed fit's card counts both parts."""
    monkeypatch.setenv("SRLFD_REGISTRY", str(tmp_path / "registry"))
    first = _fit(demos, tmp_path, 2)  # stands for the interrupted part: 4 steps, then stopped
    assert first["global_step"] == 4 and "resumed_at_steps" not in first
    last = _last(tmp_path)
    saved = torch.load(last, weights_only=True)
    assert saved["global_step"] == 4
    wall_before = saved["callbacks"]["ExportEncoder"]["fit_wall_s"]
    assert wall_before > 0
    for f in (tmp_path / "registry").glob(f"{NAME}.*"):  # an interrupted fit exported nothing
        f.unlink()

    t0 = time.perf_counter()
    card = _fit(demos, tmp_path, 3, ckpt_path="last")
    second_part = time.perf_counter() - t0
    assert card["global_step"] == 6  # 2 more steps, not 6 from scratch
    assert card["resumed_at_steps"] == [4]
    assert wall_before <= card["fit_wall_s"] <= wall_before + second_part + 0.5
    # the best checkpoint is the fit's overall best, kept across the resume
    assert Path(card["checkpoint"]).name.startswith("best")


def test_resume_refuses_a_checkpoint_of_another_config(demos, tmp_path, monkeypatch):
    monkeypatch.setenv("SRLFD_REGISTRY", str(tmp_path / "registry"))
    _fit(demos, tmp_path, 1)
    for f in (tmp_path / "registry").glob(f"{NAME}.*"):
        f.unlink()
    with pytest.raises(SrlfdError, match=r"cannot resume: .*model\.lr_encoder 0\.001 → 0\.002"):
        _fit(demos, tmp_path, 2, "--model.init_args.lr_encoder=0.002", ckpt_path="last")


def test_check_resume_matches_ignores_runtime_knobs():
    from types import SimpleNamespace

    from srlfd.callbacks import check_resume_matches

    ckpt = {
        "hyper_parameters": {"lr": 1e-3, "_instantiator": "x"},
        "datamodule_hyper_parameters": {"dataset": "a", "num_workers": 0},
    }
    model = SimpleNamespace(hparams={"lr": 1e-3})
    check_resume_matches(ckpt, model, SimpleNamespace(hparams={"dataset": "a", "num_workers": 4}))
    with pytest.raises(SrlfdError, match=r"data\.dataset 'a' → 'b'"):
        check_resume_matches(ckpt, model, SimpleNamespace(hparams={"dataset": "b", "num_workers": 0}))


def test_runners_resume_only_an_interrupted_fit(tmp_path, monkeypatch):
    """``srlfd reproduce reacher`` passes ``--ckpt_path=last`` to a fit whose log folder holds a last.ckpt."""
    import srlfd.registry
    import srlfd.reproduce.reacher
    from srlfd.reproduce.reacher import BUDGETS, plan
    from srlfd.runs import resume_args

    assert resume_args(tmp_path / "nothing-here") == []
    (tmp_path / "empty-zoo").mkdir()  # the shipped zoo would skip every fit
    for module in (srlfd.registry, srlfd.reproduce.reacher):
        monkeypatch.setattr(module, "shipped_zoo", lambda: tmp_path / "empty-zoo")
    monkeypatch.chdir(tmp_path)
    runs = tmp_path / "r"
    sac = BUDGETS["smoke"]
    fresh = plan(sac, 1, runs, 1, [], registry=tmp_path / "reg")
    to_fit = [f for f in fresh.fits if f.skip is None]
    assert to_fit and not any("--ckpt_path=last" in f.argv for f in fresh.fits)
    j = to_fit[0]
    ckpt = runs / "pretrain" / j.experiment / f"{j.method}-s{j.size}" / "seed0" / "checkpoints" / "last.ckpt"
    ckpt.parent.mkdir(parents=True)
    ckpt.write_bytes(b"")
    assert resume_args(runs / "pretrain" / j.experiment / f"{j.method}-s{j.size}") == ["--ckpt_path=last"]
    again = {f.label: f for f in plan(sac, 1, runs, 1, [], registry=tmp_path / "reg").fits}
    assert "--ckpt_path=last" in again[j.label].argv
    assert all("--ckpt_path=last" not in f.argv for label, f in again.items() if label != j.label)


def _write_parts(folder: Path, parts: tuple[tuple[int, ...], ...], stop: float) -> None:
    """One event file per part (a process each), ``val/loss`` at its steps 0.2 s apart, ``stop`` s between parts."""
    from torch.utils.tensorboard import SummaryWriter

    for steps in parts:
        w = SummaryWriter(str(folder))
        for i, step in enumerate(steps):
            if i:
                time.sleep(0.2)
            w.add_scalar("val/loss", 1.0 / step, step)
        w.close()
        time.sleep(stop)


def test_wall_times_of_a_resumed_run_leave_out_the_stop(tmp_path):
    """A run without ``time/wall_s`` gets its wall time from the event files; a resumed run has one file per
    part, and the time it lay stopped between them is not fit time."""
    from srlfd.compare import scalar_wall_times

    _write_parts(tmp_path, ((1, 2), (3, 4)), stop=1.5)  # stopped after step 2, resumed for steps 3 and 4
    wall = scalar_wall_times(tmp_path, "val/loss")
    assert sorted(wall) == [1, 2, 3, 4]
    assert wall[2] - wall[1] >= 0.15 and wall[4] - wall[3] >= 0.15
    assert 0 <= wall[3] - wall[2] < 0.5  # not the 1.5 s stop


def test_wall_times_of_a_run_started_again_in_its_folder_are_its_own(tmp_path):
    """A fit killed before its first last.ckpt starts again from step 0 in the same folder: its curve's wall time
    must not include the dead run's."""
    from srlfd.compare import scalar_wall_times

    _write_parts(tmp_path, ((1, 2), (1, 2, 3)), stop=1.0)
    wall = scalar_wall_times(tmp_path, "val/loss")
    assert sorted(wall) == [1, 2, 3]
    assert wall[1] < 0.15 and 0.15 <= wall[2] < 0.6 and wall[3] - wall[2] >= 0.15
