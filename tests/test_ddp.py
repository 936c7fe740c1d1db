"""Issue 11: configs train unchanged under DDP (2 CPU processes, gloo); ranks see different data; rank 0 alone exports."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parent.parent
TESTS = Path(__file__).resolve().parent
FIT_TIMEOUT_S = 600


def _fit_ddp(tmp_path: Path, config: Path, *overrides: str) -> Path:
    probe = tmp_path / "probe"
    env = {
        **os.environ,
        "PYTHONPATH": os.pathsep.join([str(TESTS), os.environ.get("PYTHONPATH", "")]),
        "OMP_NUM_THREADS": "1",
    }
    cmd = [
        sys.executable,
        "-m",
        "srlfd.cli",
        "fit",
        "--config",
        str(config),
        "--trainer.strategy=ddp",
        "--trainer.devices=2",
        "--trainer.accelerator=cpu",
        "--trainer.enable_progress_bar=false",
        "--trainer.enable_model_summary=false",
        f"--trainer.logger.init_args.save_dir={tmp_path / 'runs'}",
        "--trainer.callbacks+=ddp_probe.BatchProbe",
        f"--trainer.callbacks.out_dir={probe}",
        *overrides,
    ]
    # Its own session: on a timeout the whole group goes (Lightning's rank-1 process would outlive rank 0 and wait
    # on its collective forever).
    proc = subprocess.Popen(
        cmd,
        cwd=tmp_path,
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        start_new_session=True,
    )
    try:
        _, stderr = proc.communicate(timeout=FIT_TIMEOUT_S)
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)
        _, stderr = proc.communicate()
        pytest.fail(
            f"the DDP fit ran past {FIT_TIMEOUT_S} s (killed with its ranks); stderr tail:\n{stderr[-3000:]}"
        )
    assert proc.returncode == 0, stderr[-3000:]
    return probe


def _check_ranks(probe: Path, registry: Path, name: str) -> None:
    r0 = (probe / "rank0.txt").read_text().split("\n")[:-1]
    r1 = (probe / "rank1.txt").read_text().split("\n")[:-1]
    assert r0 and len(r0) == len(r1)
    assert all(line.startswith("2 ") for line in r0 + r1), "world size was not 2"
    assert not set(r0) & set(r1), "two ranks trained on an identical batch"
    entries = sorted(p.name for p in registry.iterdir())
    assert entries == [f"{name}.json", f"{name}.safetensors"]  # one entry, no temp files
    # ... written once, by rank 0: counted writes, since a rank-1 overwrite would leave the same two files
    writes = (probe / "writes.txt").read_text().split("\n")[:-1]
    assert writes == [f"0 {name}.safetensors", f"0 {name}.json"], writes


def test_ballistic_srlfd_under_ddp(tmp_path):
    _fit_ddp(
        tmp_path,
        REPO / "configs" / "ballistic" / "srlfd-quick.yaml",
        "--data.init_args.iterations_per_epoch=5",
        "--trainer.max_epochs=1",
    )
    _check_ranks(tmp_path / "probe", tmp_path / "registry", "srlfd-ballistic-s4-k6")


def test_image_srlfd_under_ddp(tmp_path, monkeypatch):
    pytest.importorskip("pybullet")
    from srlfd.demos import generate_demos

    generate_demos("reacher", tasks=2, train_paths=2, val_paths=1, seed=0)
    _fit_ddp(
        tmp_path,
        REPO / "configs" / "reacher" / "srlfd-reacher-s16.yaml",
        "--data.init_args.dataset=srlfd/reacher-k2-p2v1-train-v0",
        "--data.init_args.tasks=2",
        "--data.init_args.batch_per_task=4",
        "--data.init_args.steps_per_epoch=3",
        "--model.init_args.tasks=2",
        "--trainer.max_epochs=1",
    )
    _check_ranks(tmp_path / "probe", tmp_path / "registry", "srlfd-reacher-s16")
