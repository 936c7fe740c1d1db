"""Demonstration datasets: generation in Minari format, exact round trip, atomicity, resume, clear errors."""

from __future__ import annotations

import numpy as np
import pytest

from srlfd import demos
from srlfd.errors import SrlfdError
from srlfd.oracles import AnalyticOracle


@pytest.fixture
def minari_root(tmp_path, monkeypatch):
    monkeypatch.setenv("MINARI_DATASETS_PATH", str(tmp_path))
    return tmp_path


@pytest.fixture
def small(minari_root):
    """K = 4 tasks, 3 training and 2 validation paths each."""
    ids = demos.generate_demos("reacher", tasks=4, train_paths=3, val_paths=2, seed=0)
    return ids


def test_ids_and_layout(small, minari_root):
    assert small == ["srlfd/reacher-k4-train-v0", "srlfd/reacher-k4-val-v0"]
    assert demos.dataset_id("reacher-noisy", 16, "val") == "srlfd/reacher-noisy-k16-val-v0"
    assert (minari_root / "srlfd" / "reacher-k4-train-v0" / "data").is_dir()
    assert not (minari_root / ".srlfd-staging").exists()  # nothing left behind


def test_round_trip_equals_what_the_oracle_produced(small):
    train = demos.load_demos(small[0])
    assert train.n_paths == 12 and train.pixels.shape[1:] == (64, 64, 3) and train.pixels.dtype == np.uint8
    goals = demos.task_goals(4, 0).astype(np.float32)
    # Paths are task-major: 3 paths of task 0, then task 1, ...
    np.testing.assert_array_equal(train.task[train.episode_start], np.repeat(np.arange(4), 3))
    np.testing.assert_array_equal(train.goal, goals[train.task])
    # Every stored action is the oracle's output on the stored ground truth and goal.
    acts = AnalyticOracle().act(train.state[train.has_action], train.goal[train.has_action])
    np.testing.assert_array_equal(train.actions[train.has_action], acts)
    assert np.all(train.actions[~train.has_action] == 0)
    # Last observation of each path has no action; starts and ends line up.
    ends = np.r_[train.episode_start[1:], len(train)] - 1
    assert np.array_equal(np.flatnonzero(~train.has_action), ends)
    # Replaying path (task 2, path 1) from its seed gives the very same frames, states and actions.
    p = 2 * 3 + 1
    job = (
        "reacher",
        "analytic",
        None,
        64,
        2,
        tuple(goals[2].astype(np.float64)),
        demos._path_seed(0, "train", 2, 1),
    )
    replay = demos._rollout(job)
    sl = slice(train.episode_start[p], ends[p] + 1)
    np.testing.assert_array_equal(train.pixels[sl], replay["pixels"])
    np.testing.assert_array_equal(train.state[sl], replay["state"])
    np.testing.assert_array_equal(train.actions[sl][:-1], replay["actions"])
    assert train.metadata["oracle"] == "analytic" and train.metadata["seed"] == 0
    assert "srlfd demos reacher" in train.metadata["command"]


def test_val_split_same_goals_other_starts(small):
    train, val = demos.load_demos(small[0]), demos.load_demos(small[1])
    assert val.n_paths == 8
    np.testing.assert_array_equal(np.unique(val.goal, axis=0), np.unique(train.goal, axis=0))
    assert not np.isin(val.state[val.episode_start, 0], train.state[train.episode_start, 0]).any()


def test_rerun_is_a_no_op_and_other_args_need_overwrite(small, minari_root):
    data = minari_root / "srlfd" / "reacher-k4-train-v0" / "data" / "main_data.hdf5"
    before = data.stat().st_mtime_ns
    assert demos.generate_demos("reacher", 4, 3, 2, seed=0) == small
    assert data.stat().st_mtime_ns == before
    with pytest.raises(SrlfdError, match="--overwrite"):
        demos.generate_demos("reacher", 4, 2, 2, seed=0)
    demos.generate_demos("reacher", 4, 2, 0, seed=0, overwrite=True)
    assert demos.load_demos(small[0]).n_paths == 8


def test_interrupted_run_leaves_nothing_and_rerun_finishes(minari_root, monkeypatch):
    real, calls = demos._rollout, {"n": 0}

    def flaky(job):
        calls["n"] += 1
        if calls["n"] == 3:
            raise KeyboardInterrupt
        return real(job)

    monkeypatch.setattr(demos, "_rollout", flaky)
    with pytest.raises(KeyboardInterrupt):
        demos.generate_demos("reacher", 2, 2, 1, seed=1)
    assert not (minari_root / "srlfd" / "reacher-k2-train-v0").exists()
    assert not (minari_root / ".srlfd-staging").exists()
    monkeypatch.setattr(demos, "_rollout", real)
    ids = demos.generate_demos("reacher", 2, 2, 1, seed=1)
    assert [demos.load_demos(i).n_paths for i in ids] == [4, 2]


def test_missing_dataset_names_the_command(minari_root):
    with pytest.raises(SrlfdError, match=r"srlfd demos reacher --experiment reacher-noisy --tasks 16"):
        demos.load_demos("srlfd/reacher-noisy-k16-train-v0")
    with pytest.raises(SrlfdError, match="srlfd demos"):
        demos.load_demos("someone/else-v0")


def test_workers_give_the_same_data_noisy(minari_root, tmp_path, monkeypatch):
    one = demos.load_demos(demos.generate_demos("reacher-noisy", 2, 2, 0, seed=3)[0])
    monkeypatch.setenv("MINARI_DATASETS_PATH", str(tmp_path / "two"))
    two = demos.load_demos(demos.generate_demos("reacher-noisy", 2, 2, 0, seed=3, workers=2)[0])
    for name in ("pixels", "state", "actions", "task", "goal", "episode_start"):
        np.testing.assert_array_equal(getattr(one, name), getattr(two, name))


def test_cli_generates_and_reports(minari_root, capsys):
    from srlfd.cli import main

    assert (
        main(["demos", "reacher", "--tasks", "2", "--train-paths", "1", "--val-paths", "1", "--no-progress"])
        == 0
    )
    assert capsys.readouterr().out.split() == ["srlfd/reacher-k2-train-v0", "srlfd/reacher-k2-val-v0"]
    assert main(["demos", "info", "srlfd/reacher-k2-val-v0"]) == 0
    assert '"split": "val"' in capsys.readouterr().out
    assert main(["demos", "info", "srlfd/reacher-k3-val-v0"]) == 2  # missing: one-line error, exit 2


def test_sac_oracle_demos_from_registry(minari_root, tmp_path):
    """``--oracle sac`` runs a registry SAC actor (here an untrained one, saved without any training)."""
    import torch

    from srlfd.oracles import SacActor, load
    from srlfd.registry import save_encoder

    torch.manual_seed(0)
    registry = tmp_path / "registry"
    save_encoder(
        SacActor(hidden=(16,)),
        "reacher-sac",
        {"method": "sac-oracle", "experiment": "reacher", "state_dim": 4},
        registry=registry,
    )
    (did,) = demos.generate_demos("reacher", 1, 2, 0, oracle="sac", registry=str(registry))
    arrays = demos.load_demos(did)
    assert arrays.metadata["oracle"] == "sac"
    acts = load("sac", registry=str(registry)).act(
        arrays.state[arrays.has_action], arrays.goal[arrays.has_action]
    )
    np.testing.assert_allclose(arrays.actions[arrays.has_action], acts, atol=1e-6)
