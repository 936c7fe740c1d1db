"""ReacherDemoDataModule: batch shapes, pair construction, seeding, validation order, clear errors."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest
import torch

from srlfd.datamodules.reacher import (
    ReacherDemoDataModule,
    demos_command,
    random_shift,
    synthetic_demos,
    val_dataset_id,
)
from srlfd.errors import SrlfdError

K = 3


@pytest.fixture(scope="module")
def demos():
    return synthetic_demos(K, 2, 5, size=32, seed=0), synthetic_demos(K, 1, 5, size=32, seed=1)


def _dm(demos, **kw) -> ReacherDemoDataModule:
    kw.setdefault("image_shape", (32, 32, 3))
    dm = ReacherDemoDataModule.from_arrays(*demos, tasks=K, **kw)
    dm.setup("fit")
    return dm


def test_pairs_batch_shapes_and_content(demos):
    train = demos[0]
    dm = _dm(demos, batch_per_task=6, steps_per_epoch=4)
    batches = list(dm.train_dataloader())
    assert len(batches) == 4 == len(dm.train_dataloader())
    b = batches[0]
    assert b["prev"].shape == b["obs"].shape == (K, 6, 32, 32, 3) and b["obs"].dtype == torch.uint8
    assert b["action"].shape == (K, 6, 2) and b["action"].dtype == torch.float32
    assert b["task"].tolist() == list(range(K))
    # Every served (prev, obs, action) is a real transition of task k, o_{t-1} being o_0 at a path start.
    pix = torch.from_numpy(train.pixels)
    starts = set(train.episode_start.tolist())
    for k in range(K):
        for j in range(6):
            i = int(torch.nonzero((pix == b["obs"][k, j]).flatten(1).all(1))[0])
            assert train.has_action[i] and train.task[i] == k
            torch.testing.assert_close(b["action"][k, j], torch.from_numpy(train.actions[i]))
            torch.testing.assert_close(b["prev"][k, j], pix[i if i in starts else i - 1])


def test_pairs_seeding_per_rank_and_epoch(demos):
    def first(dm):
        return next(iter(dm.train_dataloader()))["obs"]

    a, b = _dm(demos, seed=5), _dm(demos, seed=5)
    torch.testing.assert_close(first(a), first(b))  # same seed, same batches
    assert not torch.equal(first(_dm(demos, seed=6)), first(a))
    loader = a.train_dataloader()
    e1, e2 = next(iter(loader))["obs"], next(iter(loader))["obs"]
    assert not torch.equal(e1, e2), "each pass over the loader (epoch) must draw new batches"

    class FakeTrainer:
        global_rank = 1

    r1 = _dm(demos, seed=5)
    r1.trainer = FakeTrainer()
    assert not torch.equal(first(r1), first(_dm(demos, seed=5))), "DDP ranks must see different batches"


def test_images_mode_one_pass_and_validation_order(demos):
    train, val = demos
    dm = _dm(demos, mode="images", image_batch_size=4, val_batch_size=4)
    seen = torch.cat([b["obs"] for b in dm.train_dataloader()])
    assert seen.shape == ((len(train.pixels) // 4) * 4, 32, 32, 3)
    # one pass without replacement: no frame index repeats (frames are distinct images here)
    assert torch.unique(seen.flatten(1), dim=0).shape[0] == seen.shape[0]
    v1 = torch.cat([b["obs"] for b in dm.val_dataloader()])
    v2 = torch.cat([b["obs"] for b in dm.val_dataloader()])
    torch.testing.assert_close(v1, torch.from_numpy(val.pixels))  # fixed order, every frame
    torch.testing.assert_close(v1, v2)


def test_pairs_validation_covers_every_transition_task_by_task(demos):
    val = demos[1]
    dm = _dm(demos, val_batch_size=3)
    batches = list(dm.val_dataloader())
    assert all(b["obs"].shape[0] == 1 and b["task"].shape == (1,) for b in batches)
    assert sum(b["obs"].shape[1] for b in batches) == int(val.has_action.sum())
    assert [int(b["task"]) for b in batches] == sorted(int(b["task"]) for b in batches)


def test_quality_data_bounded_and_aligned(demos):
    train = demos[0]
    dm = _dm(demos)
    q = dm.quality_data("train", max_samples=7, seed=0)
    assert q["obs"].shape == (7, 32, 32, 3) and q["state"].shape == (7, 4)
    full = dm.quality_data("train")
    assert full["obs"].shape[0] == len(train.pixels)
    torch.testing.assert_close(full["state"], torch.from_numpy(train.state))
    # o_{t-1}'s ground truth is the previous step of the same path; a path's first step repeats o_0
    prev = np.arange(len(train.pixels)) - 1
    prev[train.episode_start] = train.episode_start
    torch.testing.assert_close(full["prev_state"], torch.from_numpy(train.state[prev]))
    assert q["prev_state"].shape == q["state"].shape


def test_extra_datasets_tasks_follow_the_first_datasets(demos):
    """Two datasets, 3 + 2 tasks: the second one's tasks are served as heads 3 and 4, with its own transitions
    (its paths kept whole: a path's first step still uses its own o_0 as o_{t-1}); validation covers both."""
    other = synthetic_demos(2, 2, 4, size=32, seed=7), synthetic_demos(2, 1, 4, size=32, seed=8)
    dm = ReacherDemoDataModule.from_arrays(
        *demos, extra=[other], tasks=K + 2, image_shape=(32, 32, 3), batch_per_task=5, steps_per_epoch=2
    )
    dm.setup("fit")
    b = next(iter(dm.train_dataloader()))
    assert b["obs"].shape == (K + 2, 5, 32, 32, 3) and b["task"].tolist() == list(range(K + 2))
    train2 = other[0]
    pix2 = torch.from_numpy(train2.pixels)
    starts2 = set(train2.episode_start.tolist())
    for k in (K, K + 1):
        for j in range(5):
            hits = torch.nonzero((pix2 == b["obs"][k, j]).flatten(1).all(1)).squeeze(1).tolist()
            i = next(i for i in hits if train2.task[i] == k - K and train2.has_action[i])
            torch.testing.assert_close(b["action"][k, j], torch.from_numpy(train2.actions[i]))
            torch.testing.assert_close(b["prev"][k, j], pix2[i if i in starts2 else i - 1])
    val_tasks = [int(v["task"]) for v in dm.val_dataloader()]
    assert set(val_tasks) == set(range(K + 2))
    assert sum(v["obs"].shape[1] for v in dm.val_dataloader()) == int(
        demos[1].has_action.sum() + other[1].has_action.sum()
    )
    assert dm.describe()["extra_dataset_ids"] == ["arrays/extra0-train-v0"]
    with pytest.raises(
        SrlfdError, match=r"3 \(arrays/reacher-train\) \+ 2 .* = 5 tasks .* tasks=3; set data.tasks"
    ):
        ReacherDemoDataModule.from_arrays(*demos, extra=[other], tasks=K, image_shape=(32, 32, 3)).setup()


def test_concat_demos_numbers_tasks_and_paths_one_after_the_other(demos):
    from srlfd.demos import concat_demos

    a, b = demos[0], synthetic_demos(2, 1, 4, size=32, seed=9)
    c = concat_demos([a, b])
    assert len(c) == len(a) + len(b) and c.n_paths == a.n_paths + b.n_paths
    np.testing.assert_array_equal(c.task[len(a) :], b.task + K)
    np.testing.assert_array_equal(c.episode_start[a.n_paths :], b.episode_start + len(a))
    np.testing.assert_array_equal(c.pixels[len(a) :], b.pixels)
    assert c.metadata["tasks"] == K + 2 and len(c.metadata["parts"]) == 2
    with pytest.raises(SrlfdError, match="different shapes"):
        concat_demos([a, synthetic_demos(2, 1, 4, size=16, seed=9)])


def test_errors_name_the_fix(demos):
    train, val = demos
    with pytest.raises(SrlfdError, match=r"image_shape"):
        _dm(demos, image_shape=(64, 64, 3))
    with pytest.raises(SrlfdError, match="tasks"):
        ReacherDemoDataModule.from_arrays(train, val, tasks=K + 1, image_shape=(32, 32, 3)).setup()
    bad = dataclasses.replace(train, task=np.where(train.task == 1, 0, train.task))
    with pytest.raises(SrlfdError, match=r"tasks \[1\] have no demonstrations"):
        ReacherDemoDataModule.from_arrays(
            dataclasses.replace(bad, metadata={}), val, tasks=K, image_shape=(32, 32, 3)
        ).setup()
    with pytest.raises(SrlfdError, match="mode must be"):
        ReacherDemoDataModule(mode="frames")
    assert val_dataset_id("srlfd/reacher-noisy-k16-train-v0") == "srlfd/reacher-noisy-k16-val-v0"
    assert (
        demos_command("srlfd/reacher-noisy-k4-train-v0")
        == "srlfd demos reacher --experiment reacher-noisy --tasks 4"
    )


def test_dataset_metadata_must_match_what_its_id_promises(demos):
    """Issue 16 item 4: the paths per task (and experiment, tasks, split) in a dataset's metadata are checked
    against its id: the plain id promises the paper's 238 + 60, a ``-p{T}v{V}`` id its own sizes."""
    train, val = demos  # 2 training and 1 validation path per task

    def meta(arrays, split, paths):
        return dataclasses.replace(
            arrays,
            metadata={"experiment": "reacher", "tasks": K, "split": split, "paths_per_task": paths},
        )

    def dm(did, tr, va):
        return ReacherDemoDataModule.from_arrays(
            tr, va, dataset=did, val_dataset=val_dataset_id(did), tasks=K, image_shape=(32, 32, 3)
        )

    small = f"srlfd/reacher-k{K}-p2v1-train-v0"
    dm(small, meta(train, "train", 2), meta(val, "val", 1)).setup("fit")  # what the id promises
    with pytest.raises(SrlfdError, match=r"holds 2 paths per task but its id promises 238 \(the paper's"):
        dm(f"srlfd/reacher-k{K}-train-v0", meta(train, "train", 2), meta(val, "val", 1)).setup("fit")
    with pytest.raises(SrlfdError, match=r"p2v1-val-v0' holds 3 paths per task but its id promises 1"):
        dm(small, meta(train, "train", 2), meta(val, "val", 3)).setup("fit")
    with pytest.raises(SrlfdError, match=r"holds 'val' split but its id promises 'train'"):
        dm(small, meta(train, "val", 2), meta(val, "val", 1)).setup("fit")
    assert demos_command(small) == (
        f"srlfd demos reacher --experiment reacher --tasks {K} --train-paths 2 --val-paths 1"
    )
    assert val_dataset_id(small) == f"srlfd/reacher-k{K}-p2v1-val-v0"


def test_dataset_of_another_oracle_is_refused_under_the_analytic_id(demos):
    """Demonstrations of the SAC oracle written under the plain id (as srlfd wrote them before ids named their
    oracle) are refused with the command that rewrites them under ``-sac-``; under their own id they load."""
    train, val = demos

    def meta(arrays, split, paths, oracle):
        fields = {
            "experiment": "reacher",
            "tasks": K,
            "split": split,
            "paths_per_task": paths,
            "oracle": oracle,
        }
        return dataclasses.replace(arrays, metadata=fields)

    def dm(did, oracle):
        return ReacherDemoDataModule.from_arrays(
            meta(train, "train", 2, oracle),
            meta(val, "val", 1, oracle),
            dataset=did,
            val_dataset=val_dataset_id(did),
            tasks=K,
            image_shape=(32, 32, 3),
        )

    own = f"srlfd/reacher-k{K}-p2v1-sac-train-v0"
    dm(own, "sac").setup("fit")
    dm(own, "reacher-sac").setup("fit")  # the registry name of the same oracle
    dm(f"srlfd/reacher-k{K}-p2v1-train-v0", "analytic").setup("fit")
    with pytest.raises(
        SrlfdError, match=r"holds 'sac' oracle but its id promises 'analytic'.*--oracle sac|--train-paths 2"
    ):
        dm(f"srlfd/reacher-k{K}-p2v1-train-v0", "sac").setup("fit")
    with pytest.raises(SrlfdError, match=r"holds 'analytic' oracle but its id promises 'sac'"):
        dm(own, "analytic").setup("fit")
    assert val_dataset_id(own) == f"srlfd/reacher-k{K}-p2v1-sac-val-v0"
    assert demos_command(own).endswith("--train-paths 2 --val-paths 1 --oracle sac")


def test_missing_dataset_names_the_demos_command(tmp_path, monkeypatch):
    monkeypatch.setenv("MINARI_DATASETS_PATH", str(tmp_path))
    dm = ReacherDemoDataModule(dataset="srlfd/reacher-noisy-k5-train-v0", tasks=5)
    with pytest.raises(SrlfdError, match="srlfd demos reacher --experiment reacher-noisy --tasks 5"):
        dm.setup("fit")


def test_generated_dataset_fits_and_exports_end_to_end(tmp_path, monkeypatch):
    """A tiny dataset made by `srlfd.demos` (pybullet), then `srlfd fit` on a shipped config, then load by name;
    `srlfd fit` checks at every validation that φ is not dead (:class:`srlfd.callbacks.DeadEncoderStop`)."""
    pytest.importorskip("pybullet")
    from srlfd.callbacks import DeadEncoderStop
    from srlfd.cli import main
    from srlfd.demos import generate_demos, load_demos
    from srlfd.registry import load_encoder

    torch.set_num_threads(1)
    monkeypatch.setenv("MINARI_DATASETS_PATH", str(tmp_path / "minari"))
    monkeypatch.setenv("SRLFD_REGISTRY", str(tmp_path / "zoo"))
    checked: list[int] = []
    check = DeadEncoderStop.on_validation_batch_end

    def spy(self, trainer, *args, **kwargs):
        checked.append(trainer.global_step)
        return check(self, trainer, *args, **kwargs)

    monkeypatch.setattr(DeadEncoderStop, "on_validation_batch_end", spy)
    ids = generate_demos("reacher", tasks=2, train_paths=2, val_paths=1, seed=0)
    assert ids == ["srlfd/reacher-k2-p2v1-train-v0", "srlfd/reacher-k2-p2v1-val-v0"]
    config = Path(__file__).resolve().parent.parent / "configs" / "reacher" / "srlfd-reacher-s16.yaml"
    rc = main(
        [
            "fit",
            "--config",
            str(config),
            "--data.init_args.dataset=srlfd/reacher-k2-p2v1-train-v0",
            "--data.init_args.tasks=2",
            "--data.init_args.batch_per_task=4",
            "--data.init_args.steps_per_epoch=2",
            "--model.init_args.tasks=2",
            "--trainer.max_epochs=1",
            "--trainer.accelerator=cpu",
            f"--trainer.logger.init_args.save_dir={tmp_path / 'runs'}",
        ]
    )
    assert rc == 0
    assert 2 in checked, "srlfd fit adds the dead-encoder check to every fit"
    enc = load_encoder("srlfd-reacher-s16")
    assert enc.card["dataset_id"] == "srlfd/reacher-k2-p2v1-train-v0"
    assert "MultiHeadSRLfD" in enc.card["config"]
    assert set(enc.card["quality"]) >= {"linear_probe_r2", "knn_mse", "gt_correlation"}
    val = load_demos("srlfd/reacher-k2-p2v1-val-v0")
    z = enc(torch.from_numpy(val.pixels[:3]))
    assert z.shape == (3, 8) and torch.isfinite(z).all()


def test_synthetic_demos_are_demo_arrays():
    """Issue 17: one type for in-memory demonstrations, so the synthetic ones have DemoArrays' methods too."""
    from srlfd.datamodules.reacher import synthetic_demos
    from srlfd.demos import DemoArrays

    demos = synthetic_demos(tasks=2, paths_per_task=1, steps=3, size=16)
    assert type(demos) is DemoArrays
    assert (len(demos), demos.n_paths) == (6, 2) and demos.nbytes > 6 * 16 * 16 * 3


def _reference_shift(img: torch.Tensor, dy: int, dx: int) -> torch.Tensor:
    """One HWC image moved by (dy, dx) px, edges repeated: out[i, j] = img[clamp(i + dy), clamp(j + dx)]."""
    h, w = img.shape[:2]
    return img[(torch.arange(h) + dy).clamp(0, h - 1)][:, (torch.arange(w) + dx).clamp(0, w - 1)]


def test_random_shift_moves_each_sample_by_one_offset_in_every_tensor():
    gen = torch.Generator().manual_seed(0)
    a = torch.randint(0, 256, (4, 5, 9, 9, 3), dtype=torch.uint8)
    b = torch.randint(0, 256, (4, 5, 9, 9, 3), dtype=torch.uint8)
    sa, sb = random_shift((a, b), 2, gen)
    assert sa.shape == a.shape and sa.dtype == torch.uint8
    offsets = [(dy, dx) for dy in range(-2, 3) for dx in range(-2, 3)]
    seen = set()
    for i in range(4):
        for j in range(5):
            match = [o for o in offsets if torch.equal(sa[i, j], _reference_shift(a[i, j], *o))]
            assert match, "every sample is its frame moved by an offset of at most ±shift px"
            assert any(torch.equal(sb[i, j], _reference_shift(b[i, j], *o)) for o in match), (
                "both frames of a sample get the same offset"
            )
            seen.add(match[0])
    assert len(seen) > 3, "offsets are drawn per sample"
    assert random_shift((a,), 0, gen)[0] is a


def test_shift_augments_training_pairs_but_never_validation(demos):
    plain, shifted = _dm(demos, seed=3), _dm(demos, seed=3, shift=2)
    b0, b1 = next(iter(plain.train_dataloader())), next(iter(shifted.train_dataloader()))
    assert not torch.equal(b0["obs"], b1["obs"])
    torch.testing.assert_close(b0["action"], b1["action"])  # same transitions, only the pixels move
    for v0, v1 in zip(plain.val_dataloader(), shifted.val_dataloader(), strict=True):
        assert torch.equal(v0["obs"], v1["obs"])
    im0 = next(iter(_dm(demos, mode="images", seed=3).train_dataloader()))["obs"]
    im1 = next(iter(_dm(demos, mode="images", seed=3, shift=2).train_dataloader()))["obs"]
    assert im0.shape == im1.shape and not torch.equal(im0, im1)
    with pytest.raises(SrlfdError, match="shift must be between 0 and 15"):
        _dm(demos, shift=16)
