"""Issue 10: untrusted files, interruption and bad input — each case a test."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import torch

from srlfd.cli import main

REPO = Path(__file__).resolve().parent.parent
QUICK = REPO / "configs" / "ballistic" / "srlfd-quick.yaml"


class Payload:
    """Anything that is not a tensor/primitive: unpickling it would mean running code from the file."""

    def __reduce__(self):
        return (os.system, ("echo pwned > pwned.txt",))


def test_export_never_unpickles_code(tmp_path, capsys):
    evil = tmp_path / "evil.ckpt"
    torch.save(
        {"state_dict": {}, "srlfd_class_path": "srlfd.models.recurrent.RecurrentSRLfD", "x": Payload()}, evil
    )
    assert main(["export", str(evil)]) == 2
    assert "weights_only" in capsys.readouterr().err
    assert not (tmp_path / "pwned.txt").exists()


def test_export_refuses_a_class_outside_srlfd(tmp_path, capsys):
    ckpt = tmp_path / "foreign.ckpt"
    torch.save({"state_dict": {}, "srlfd_class_path": "os.path.join", "hyper_parameters": {}}, ckpt)
    assert main(["export", str(ckpt)]) == 2
    assert "outside the srlfd packages" in capsys.readouterr().err


def _fit_cmd(tmp_path: Path, *extra: str) -> list[str]:
    return [
        sys.executable,
        "-m",
        "srlfd.cli",
        "fit",
        "--config",
        str(QUICK),
        "--trainer.enable_progress_bar=false",
        "--trainer.enable_model_summary=false",
        f"--trainer.logger.init_args.save_dir={tmp_path / 'runs'}",
        *extra,
    ]


def test_killed_fit_resumes_from_last_checkpoint(tmp_path):
    """SIGKILL mid-epoch, then `--ckpt_path last` continues from the periodic last.ckpt, not from scratch."""
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    args = ["--data.init_args.iterations_per_epoch=100000", "--trainer.max_epochs=1"]
    ckpt_dir = tmp_path / "runs" / "ballistic" / "srlfd-s4-k6" / "seed0-quick" / "checkpoints"
    proc = subprocess.Popen(
        _fit_cmd(tmp_path, *args),
        cwd=tmp_path,
        env=env,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
    )
    _kill_when(proc, lambda: (ckpt_dir / "last.ckpt").exists())
    step_killed = torch.load(ckpt_dir / "last.ckpt", weights_only=True)["global_step"]
    assert step_killed > 0
    # Resume with a short remaining budget: the run must start from step_killed, then finish and export.
    resumed = subprocess.run(
        _fit_cmd(
            tmp_path,
            f"--trainer.max_steps={step_killed + 10}",
            "--data.init_args.iterations_per_epoch=100000",
            "--trainer.max_epochs=1",
            "--ckpt_path=last",
        ),
        cwd=tmp_path,
        env=env,
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert resumed.returncode == 0, resumed.stderr[-3000:]
    assert "Restoring states from the checkpoint" in resumed.stderr + resumed.stdout
    assert torch.load(ckpt_dir / "last.ckpt", weights_only=True)["global_step"] == step_killed + 10
    assert (tmp_path / "registry" / "srlfd-ballistic-s4-k6.json").exists()


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["transfer", "tracker", "--encoder", "srlfd-balistic-s4-k6"], "no encoder named"),
        (["zoo", "show", "no-such-encoder"], "no encoder named"),
        (["export", "does-not-exist.ckpt"], "does not exist"),
    ],
)
def test_bad_input_is_one_clear_line(argv, message, capsys):
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert message in err and "Traceback" not in err


def test_unknown_config_key_fails_before_training(tmp_path):
    proc = subprocess.run(
        _fit_cmd(tmp_path, "--model.init_args.no_such_key=1"),
        cwd=tmp_path,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert proc.returncode != 0
    assert "no_such_key" in proc.stderr
    assert not (tmp_path / "runs").exists() and not (tmp_path / "registry").exists()


def _kill_when(proc: subprocess.Popen, ready, timeout: float = 240) -> None:
    """SIGKILL ``proc`` as soon as ``ready()`` is true (the job is mid-way); fail if it never gets there."""
    deadline = time.time() + timeout
    try:
        while not ready():
            assert proc.poll() is None, (
                f"the job ended before it could be killed: {proc.stderr.read()[-2000:]}"
            )
            assert time.time() < deadline, "the job never reached the point where it should be killed"
            time.sleep(0.05)
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()


def test_killed_demos_leave_no_dataset_and_rerun_finishes(tmp_path):
    pytest.importorskip("pybullet")
    from srlfd.demos import load_demos

    env = {**os.environ, "MINARI_DATASETS_PATH": str(tmp_path / "minari"), "OMP_NUM_THREADS": "1"}
    cmd = [
        sys.executable,
        "-m",
        "srlfd.cli",
        "demos",
        "reacher",
        "--experiment",
        "reacher",
        "--tasks",
        "2",
        "--train-paths",
        "40",
        "--val-paths",
        "1",
        "--workers",
        "1",
        "--seed",
        "0",
    ]
    final = tmp_path / "minari" / "srlfd" / "reacher-k2-p40v1-train-v0"
    staging = tmp_path / "minari" / ".srlfd-staging"
    proc = subprocess.Popen(
        cmd, cwd=tmp_path, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True
    )
    _kill_when(proc, lambda: staging.exists() and any(staging.rglob("*")))
    assert not final.exists(), "a killed `srlfd demos` left a dataset under the final id"
    rerun = subprocess.run(cmd, cwd=tmp_path, env=env, capture_output=True, text=True, timeout=600)
    assert rerun.returncode == 0, rerun.stderr[-3000:]
    assert load_demos("srlfd/reacher-k2-p40v1-train-v0").n_paths == 80


def test_killed_sac_keeps_logs_and_last_agent(tmp_path):
    pytest.importorskip("pybullet")
    from stable_baselines3 import SAC

    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    cmd = [
        sys.executable,
        "-m",
        "srlfd.cli",
        "transfer",
        "sac",
        "--encoder",
        "ground-truth",
        "--timesteps",
        "100000",
        "--eval-every",
        "150",
        "--eval-episodes",
        "2",
        "--learning-starts",
        "50",
        "--batch-size",
        "32",
        "--buffer-size",
        "5000",
        "--seed",
        "0",
        "--out",
        str(tmp_path / "runs"),
    ]
    run = tmp_path / "runs" / "transfer" / "reacher" / "ground-truth" / "seed0"
    proc = subprocess.Popen(
        cmd, cwd=tmp_path, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True
    )

    def checkpointed() -> bool:
        try:
            return "checkpoint" in json.loads((run / "summary.json").read_text())
        except (OSError, ValueError):
            return False

    _kill_when(proc, checkpointed)
    events = list(run.rglob("events.out.tfevents.*"))
    assert events and all(e.stat().st_size > 0 for e in events)
    agent = SAC.load(run / "agent_last.zip", device="cpu")
    assert agent.num_timesteps >= 150
    # the same command (here: with fewer steps to go) continues from the last checkpoint
    at = json.loads((run / "summary.json").read_text())["checkpoint"]["timesteps"]
    done = subprocess.run(
        [*cmd[: cmd.index("100000")], str(at + 100), *cmd[cmd.index("100000") + 1 :]],
        cwd=tmp_path,
        env=env,
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert done.returncode == 0, done.stderr[-2000:]
    assert f"resuming the interrupted run at step {at}" in done.stderr
    summary = json.loads((run / "summary.json").read_text())
    assert summary["status"] == "done" and summary["resumed_from"] == [at]
    assert summary["timesteps_done"] == at + 100 and summary["eval"][-1]["timesteps"] == at + 100


def test_missing_dataset_in_fit_is_one_line_and_writes_nothing(tmp_path, capsys):
    config = REPO / "configs" / "reacher" / "srlfd-reacher-s16.yaml"
    rc = main(
        [
            "fit",
            "--config",
            str(config),
            "--data.init_args.dataset=srlfd/reacher-k16-train-v0",
            f"--trainer.logger.init_args.save_dir={tmp_path / 'runs'}",
        ]
    )
    assert rc == 2
    err = capsys.readouterr().err
    assert "srlfd demos reacher --experiment reacher --tasks 16" in err
    # Our error is one line, not a traceback. (Lightning's logging may print "--- Logging error ---" tracebacks
    # about stream handlers left by earlier in-process tests under pytest's capture: not ours, so not checked.)
    assert "SrlfdError" not in err and "srlfd fit: error:" in err
    assert not (tmp_path / "registry").exists()


def test_killed_exports_never_leave_a_broken_entry(tmp_path):
    """SIGKILL a process that exports encoder after encoder: every entry the registry shows still loads."""
    from srlfd.registry import list_encoders, load_encoder

    reg = tmp_path / "zoo"
    script = (
        "import sys, torch\n"
        "from srlfd.nn import ConvEncoder\n"
        "from srlfd.registry import save_encoder\n"
        "enc = ConvEncoder(24)\n"
        "for i in range(100000):\n"
        "    save_encoder(enc, f'srlfd-test-s{i}', {'method': 'srlfd', 'experiment': 'test'}, registry=sys.argv[1])\n"
    )
    proc = subprocess.Popen(
        [sys.executable, "-c", script, str(reg)],
        stderr=subprocess.PIPE,
        text=True,
        env={**os.environ, "OMP_NUM_THREADS": "1"},
    )
    _kill_when(proc, lambda: len(list(reg.glob("*.json"))) >= 5)
    cards = list_encoders(registry=reg)
    assert len(cards) >= 5
    # Every card file on disk loads (list_encoders would hide an unreadable one), not just the listed ones.
    on_disk = sorted(p.stem for p in reg.glob("*.json"))
    assert on_disk == sorted(c["name"] for c in cards)
    for name in on_disk:
        load_encoder(name, registry=reg)  # hash, shapes and strict load all pass
    # Debris of the one write in flight (temp files, weights without a card) is only ever of the next name,
    # and re-running that export removes it (issue 16).
    from srlfd.nn import ConvEncoder
    from srlfd.registry import save_encoder

    in_flight = f"srlfd-test-s{len(on_disk)}"
    debris = sorted(p.name for p in reg.iterdir() if p.stem not in on_disk and not p.name.endswith(".json"))
    assert all(in_flight in d for d in debris), debris
    save_encoder(ConvEncoder(24), in_flight, {"method": "srlfd", "experiment": "test"}, registry=reg)
    leftovers = [p.name for p in reg.iterdir() if p.name.startswith(".")]
    assert leftovers == [], leftovers
    weights = {p.stem for p in reg.glob("*.safetensors")}
    assert weights == {p.stem for p in reg.glob("*.json")}, "weights without a card"
