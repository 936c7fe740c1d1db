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
    assert small == ["srlfd/reacher-k4-p3v2-train-v0", "srlfd/reacher-k4-p3v2-val-v0"]  # not the paper's size
    assert demos.dataset_id("reacher-noisy", 16, "val") == "srlfd/reacher-noisy-k16-val-v0"
    assert demos.dataset_id("reacher-noisy", 16, "val", 238, 60) == "srlfd/reacher-noisy-k16-val-v0"
    assert (minari_root / "srlfd" / "reacher-k4-p3v2-train-v0" / "data").is_dir()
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
    data = minari_root / "srlfd" / "reacher-k4-p3v2-train-v0" / "data" / "main_data.hdf5"
    before = data.stat().st_mtime_ns
    assert demos.generate_demos("reacher", 4, 3, 2, seed=0) == small
    assert data.stat().st_mtime_ns == before
    with pytest.raises(SrlfdError, match="--overwrite"):
        demos.generate_demos("reacher", 4, 3, 2, seed=1)
    demos.generate_demos("reacher", 4, 3, 0, seed=1, overwrite=True)  # 3 + 0 paths: another id
    assert demos.load_demos(small[0]).metadata["seed"] == 0
    demos.generate_demos("reacher", 4, 3, 2, seed=1, overwrite=True)
    assert demos.load_demos(small[0]).metadata["seed"] == 1 and demos.load_demos(small[0]).n_paths == 12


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
    assert not (minari_root / "srlfd" / "reacher-k2-p2v1-train-v0").exists()
    assert not (minari_root / ".srlfd-staging").exists()
    monkeypatch.setattr(demos, "_rollout", real)
    ids = demos.generate_demos("reacher", 2, 2, 1, seed=1)
    assert [demos.load_demos(i).n_paths for i in ids] == [4, 2]


def test_two_writers_of_one_id_at_once_both_succeed(minari_root, monkeypatch):
    """Two ``srlfd demos`` of the same id side by side (two studies started together): the one that finishes
    second finds the first's dataset under the final id and keeps it instead of failing."""
    real, raced = demos._ensure_namespace, {"done": False}

    def other_writer_finishes_first(root):
        real(root)
        if not raced["done"]:  # the other invocation's whole generation lands before this one's move
            raced["done"] = True
            demos.generate_demos("reacher", 2, 2, 0, seed=3)

    monkeypatch.setattr(demos, "_ensure_namespace", other_writer_finishes_first)
    assert demos.generate_demos("reacher", 2, 2, 0, seed=3) == ["srlfd/reacher-k2-p2v0-train-v0"]
    assert raced["done"]
    assert demos.load_demos("srlfd/reacher-k2-p2v0-train-v0").n_paths == 4
    assert not (minari_root / ".srlfd-staging").exists()

    # A dataset of other arguments that lands under the id first is still an error: it is not this one.
    def other_seed_finishes_first(root):
        real(root)
        if not raced["done"]:
            raced["done"] = True
            demos.generate_demos("reacher", 2, 1, 0, seed=5)

    monkeypatch.setattr(demos, "_ensure_namespace", other_seed_finishes_first)
    raced["done"] = False
    with pytest.raises(SrlfdError, match="is another `srlfd demos` writing the same id"):
        demos.generate_demos("reacher", 2, 1, 0, seed=6)
    assert demos.load_demos("srlfd/reacher-k2-p1v0-train-v0").n_paths == 2  # the first writer's, intact


def test_missing_dataset_names_the_command(minari_root):
    with pytest.raises(SrlfdError, match=r"srlfd demos reacher --experiment reacher-noisy --tasks 16"):
        demos.load_demos("srlfd/reacher-noisy-k16-train-v0")
    with pytest.raises(SrlfdError, match=r"--tasks 16 --train-paths 2 --val-paths 1`"):
        demos.load_demos("srlfd/reacher-k16-p2v1-val-v0")
    with pytest.raises(SrlfdError, match=r"--tasks 16 --oracle analytic:0.8`"):
        demos.load_demos("srlfd/reacher-k16-analytic_0_8-train-v0")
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
    assert capsys.readouterr().out.split() == [
        "srlfd/reacher-k2-p1v1-train-v0",
        "srlfd/reacher-k2-p1v1-val-v0",
    ]
    assert main(["demos", "info", "srlfd/reacher-k2-p1v1-val-v0"]) == 0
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


def test_ids_round_trip_and_only_the_paper_size_is_plain():
    for args in (
        ("reacher", 16, "train", 238, 60),
        ("reacher-noisy", 4, "val", 2, 1),
        ("reacher", 2, "train", 40, 0),
    ):
        did = demos.dataset_id(*args)
        assert demos.parse_dataset_id(did) == dict(
            zip(("experiment", "tasks", "split", "train_paths", "val_paths"), args, strict=True),
            oracle="analytic",
        )
    assert demos.dataset_id("reacher", 16, "train", 2, 1) == "srlfd/reacher-k16-p2v1-train-v0"
    assert demos.dataset_id("reacher", 16, "train", 238, 59) == "srlfd/reacher-k16-p238v59-train-v0"
    for bad in ("srlfd/reacher-k16-train-v0\n", "srlfd/reacher-k16-p2-train-v0", "x/reacher-k16-train-v0"):
        assert demos.parse_dataset_id(bad) is None


def test_ids_name_every_oracle_but_the_analytic_one():
    """Two oracles' demonstrations get two ids, so they live side by side under one ``$MINARI_DATASETS_PATH``."""
    assert demos.dataset_id("reacher", 16, "train", oracle="analytic") == "srlfd/reacher-k16-train-v0"
    assert demos.dataset_id("reacher", 16, "train", oracle="analytic:0.5") == "srlfd/reacher-k16-train-v0"
    assert demos.dataset_id("reacher", 16, "train", oracle="sac") == "srlfd/reacher-k16-sac-train-v0"
    assert demos.dataset_id("reacher", 16, "val", oracle="reacher-sac") == "srlfd/reacher-k16-sac-val-v0"
    pole = demos.dataset_id("reacher-noisy", 16, "train", 2, 1, oracle="analytic:0.80")
    assert pole == "srlfd/reacher-noisy-k16-p2v1-analytic_0_8-train-v0"
    for oracle in ("analytic", "sac", "analytic:0.8"):
        for size in ((238, 60), (2, 1)):
            did = demos.dataset_id("reacher", 4, "train", *size, oracle=oracle)
            assert demos.parse_dataset_id(did)["oracle"] == oracle
            assert minari_id_ok(did)
    assert demos.id_command("srlfd/reacher-k16-sac-train-v0") == (
        "srlfd demos reacher --experiment reacher --tasks 16 --oracle sac"
    )
    assert demos.id_command("srlfd/other-k16-train-v0") is None
    for bad in ("9lives", "p2v1"):
        with pytest.raises(SrlfdError, match="must start with a letter"):
            demos.dataset_id("reacher", 16, "train", oracle=bad)


def minari_id_ok(did: str) -> bool:
    from minari.dataset.minari_dataset import parse_dataset_id

    namespace, name, version = parse_dataset_id(did)
    return (namespace, version) == ("srlfd", 0) and "/" not in name


def test_smoke_reproduction_trains_on_its_own_small_dataset(tmp_path):
    """Issue 16 item 4: the smoke budget's 2 + 1 paths per task land under their own id, and its fits read that id."""
    from srlfd.reproduce.reacher import BUDGETS, plan

    smoke = BUDGETS["smoke"]
    expected = demos.dataset_id("reacher", 16, "train", *smoke.demo_paths)
    assert expected == "srlfd/reacher-k16-p2v1-train-v0"
    assert f"--data.init_args.dataset={expected}" in smoke.fit_args["*"]
    p = plan(smoke, 1, tmp_path / "r", 1, [], registry=tmp_path / "reg")
    (_, argv, _), *_ = p.demos
    assert argv[argv.index("--train-paths") + 1 :][:3] == ["2", "--val-paths", "1"]
    assert all(f"--data.init_args.dataset={expected}" in j.argv for j in p.fits)
    for name in ("quick", "zoo", "paper"):  # the paper's sizes: the configs' plain ids
        assert BUDGETS[name].demo_paths == demos.PAPER_PATHS
        assert not any("--data.init_args.dataset" in a for v in BUDGETS[name].fit_args.values() for a in v)


def test_fit_refuses_a_small_dataset_under_the_paper_id(minari_root, tmp_path, monkeypatch, capsys):
    """Issue 16 item 4: a 2-path dataset an older srlfd wrote under ``srlfd/reacher-k2-train-v0`` (the id of
    238 paths per task) is refused by `srlfd fit` in one line naming the fix, before any training."""
    from pathlib import Path

    from srlfd.cli import main

    real = demos.dataset_id
    monkeypatch.setattr(demos, "dataset_id", lambda e, k, s, *sizes: real(e, k, s))  # the old ids
    assert demos.generate_demos("reacher", 2, 2, 1, seed=0) == [
        "srlfd/reacher-k2-train-v0",
        "srlfd/reacher-k2-val-v0",
    ]
    monkeypatch.setattr(demos, "dataset_id", real)
    config = Path(__file__).resolve().parent.parent / "configs" / "reacher" / "srlfd-reacher-s16.yaml"
    argv = [
        "fit",
        "--config",
        str(config),
        "--data.init_args.dataset=srlfd/reacher-k2-train-v0",
        "--data.init_args.tasks=2",
        "--data.init_args.batch_per_task=4",
        "--data.init_args.steps_per_epoch=1",
        "--model.init_args.tasks=2",
        "--trainer.max_epochs=1",
        "--trainer.accelerator=cpu",
        f"--trainer.logger.init_args.save_dir={tmp_path / 'runs'}",
    ]
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert "holds 2 paths per task but its id promises 238" in err
    assert "srlfd demos reacher --experiment reacher --tasks 2 --overwrite" in err
    assert "Traceback" not in err
    assert not list((tmp_path / "runs").rglob("*.ckpt"))


def test_demos_list_shows_each_oracles_datasets_side_by_side(minari_root, capsys):
    """``srlfd demos list``: one row per split under $MINARI_DATASETS_PATH, with the oracle each was made by; two
    oracles' datasets of the same size coexist because their ids differ."""
    from srlfd.cli import main

    assert main(["demos", "list"]) == 0
    assert "no demonstration datasets under" in capsys.readouterr().out
    demos.generate_demos("reacher", 2, 2, 1, seed=0)
    demos.generate_demos("reacher", 2, 2, 1, seed=0, oracle="analytic:0.8")
    (minari_root / "srlfd" / "not-ours-v0").mkdir(parents=True)  # other folders are skipped
    rows = demos.list_datasets()
    assert [(r["id"], r["oracle"], r["paths_per_task"]) for r in rows] == [
        ("srlfd/reacher-k2-p2v1-analytic_0_8-train-v0", "analytic:0.8", 2),
        ("srlfd/reacher-k2-p2v1-analytic_0_8-val-v0", "analytic:0.8", 1),
        ("srlfd/reacher-k2-p2v1-train-v0", "analytic", 2),
        ("srlfd/reacher-k2-p2v1-val-v0", "analytic", 1),
    ]
    assert all(r["episodes"] == 2 * r["paths_per_task"] and r["size_mb"] > 0 for r in rows)
    assert main(["demos", "list"]) == 0
    header, *lines = capsys.readouterr().out.splitlines()
    assert header.split() == list(demos.LIST_COLUMNS) and len(lines) == 4
    assert lines[2].split()[:4] == ["srlfd/reacher-k2-p2v1-train-v0", "reacher", "train", "analytic"]


def test_another_oracles_demos_under_the_plain_id_are_refused_on_load(minari_root, monkeypatch):
    """Before ids named their oracle, ``--oracle analytic:0.8`` wrote under the analytic oracle's id; loading it now
    fails at once (before any frame is read) and says how to keep those demonstrations under their own id."""
    real = demos.dataset_id
    monkeypatch.setattr(demos, "dataset_id", lambda e, k, s, *sizes: real(e, k, s, *sizes[:2]))  # the old ids
    (did, _) = demos.generate_demos("reacher", 2, 2, 1, seed=0, oracle="analytic:0.8")
    monkeypatch.setattr(demos, "dataset_id", real)
    assert did == "srlfd/reacher-k2-p2v1-train-v0"
    with pytest.raises(SrlfdError) as err:
        demos.load_demos(did)
    msg = str(err.value)
    assert "holds 'analytic:0.8' oracle but its id promises 'analytic'" in msg
    assert "srlfd/reacher-k2-p2v1-analytic_0_8-train-v0" in msg and "--oracle analytic:0.8`" in msg
    assert "238 + 60" not in msg  # the sizes are right: only the oracle is wrong
