"""Reacher demonstrations in memory, served as whole batches for the image representation methods.

Two modes:

* ``"pairs"`` (SRLfD): each training step is ONE batch holding a mini-batch of ``batch_per_task`` transitions for
  EVERY head (paper §4: "for each optimization iteration, we uniformly sample for every head a mini-batch of 64
  demonstrations"): ``{"prev": (K, B, H, W, 3) uint8, "obs": (K, B, H, W, 3) uint8, "action": (K, B, 2) float32,
  "task": (K,) int64}``. ``prev`` is ``o_{t-1}``; a path's first step uses ``o_0`` twice.
* ``"images"`` (AE, VAE, PCA): ``{"obs": (B, H, W, 3) uint8}``, actions ignored; one epoch is one pass over every
  training frame in a seeded random order (unless ``steps_per_epoch`` caps it).

Validation runs on the validation split in a fixed order (pairs: task by task, ``{"prev", "obs", "action"}`` of
shape ``(1, n, …)`` and ``task`` ``(1,)``, so the same model code handles both; images: ``(n, H, W, 3)``).
Images stay uint8 HWC: normalisation happens inside the encoder (:class:`srlfd.nn.ConvEncoder`).

Training frames can be randomly shifted (``shift``: each transition moved by up to ± that many pixels, edges
replicated; both frames of a pair by the same offset, so the motion between them is kept): the standard
regulariser of pixel RL encoders (DrQ), off by default (the paper has none). Validation frames are never shifted.

Batches are built by indexing whole in-memory tensors (one gather per step), not per-sample ``__getitem__`` plus
collate. Sampling uses a generator seeded with ``seed + global_rank`` (and the worker id), so DDP ranks draw
different batches.
"""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from typing import Any

import lightning as L
import numpy as np
import torch
from torch import Tensor
from torch.utils.data import DataLoader, IterableDataset, get_worker_info

from srlfd.demos import DemoArrays, check_dataset_metadata, concat_demos, id_command
from srlfd.errors import SrlfdError

__all__ = [
    "ReacherDemoDataModule",
    "val_dataset_id",
    "demos_command",
    "check_dataset_metadata",
    "synthetic_demos",
    "SyntheticDemos",
]

MODES = ("pairs", "images")


def val_dataset_id(train_id: str) -> str:
    """``srlfd/reacher-k16-train-v0`` → ``srlfd/reacher-k16-val-v0`` (``…-k16-p2v1-train-v0`` →
    ``…-k16-p2v1-val-v0``)."""
    if "-train-" not in train_id:
        raise SrlfdError(
            f"cannot derive the validation dataset from {train_id!r} (no '-train-' in it); "
            "pass val_dataset= explicitly"
        )
    return train_id.replace("-train-", "-val-")


def demos_command(dataset_id: str) -> str:
    """The ``srlfd demos`` command that creates ``dataset_id`` (:func:`srlfd.demos.id_command`; ``srlfd demos
    reacher --help`` for an id it did not write)."""
    return id_command(dataset_id) or "srlfd demos reacher --help"


@dataclass
class _Split:
    """One split as tensors. ``pixels`` (N, H, W, 3) uint8; ``prev`` (N,) index of o_{t-1} (itself at a path start);
    ``pair_idx`` indices with an action, sorted by task; ``task_start``/``task_count`` (K,) slices of it."""

    pixels: Tensor
    state: Tensor
    actions: Tensor
    task: Tensor
    prev: Tensor
    pair_idx: Tensor
    task_start: Tensor
    task_count: Tensor

    @classmethod
    def from_arrays(cls, arrays: Any, tasks: int, name: str) -> _Split:
        pixels = torch.from_numpy(np.ascontiguousarray(arrays.pixels))
        n = pixels.shape[0]
        if pixels.dtype != torch.uint8 or pixels.dim() != 4:
            raise SrlfdError(
                f"{name}: pixels must be (N, H, W, 3) uint8, got {tuple(pixels.shape)} {pixels.dtype}"
            )
        task = torch.as_tensor(np.asarray(arrays.task), dtype=torch.long)
        has_action = torch.as_tensor(np.asarray(arrays.has_action), dtype=torch.bool)
        starts = torch.as_tensor(np.asarray(arrays.episode_start), dtype=torch.long)
        for field, t in (("task", task), ("has_action", has_action)):
            if t.shape != (n,):
                raise SrlfdError(f"{name}: {field} has shape {tuple(t.shape)}, expected ({n},) like pixels")
        if (
            n == 0
            or starts.numel() == 0
            or int(starts[0]) != 0
            or bool((starts.diff() <= 0).any())
            or int(starts[-1]) >= n
        ):
            raise SrlfdError(
                f"{name}: episode_start must be increasing indices starting at 0 and below N={n}"
            )
        if int(task.min()) < 0 or int(task.max()) >= tasks:
            raise SrlfdError(
                f"{name}: task ids span [{int(task.min())}, {int(task.max())}] but the config says "
                f"tasks={tasks}; set tasks to the dataset's task count"
            )
        present = torch.unique(task[has_action])
        if present.numel() != tasks:
            missing = sorted(set(range(tasks)) - set(present.tolist()))
            raise SrlfdError(
                f"{name}: the config says tasks={tasks} but tasks {missing} have no demonstrations; "
                "set tasks to the dataset's task count or regenerate it with more tasks"
            )
        prev = torch.arange(n) - 1
        prev[starts] = starts  # the first step of a path uses o_0 as o_{t-1}
        pair_idx = torch.nonzero(has_action).squeeze(1)
        pair_idx = pair_idx[torch.argsort(task[pair_idx], stable=True)]
        task_count = torch.bincount(task[pair_idx], minlength=tasks)
        task_start = torch.cumsum(task_count, 0) - task_count
        return cls(
            pixels=pixels,
            state=torch.as_tensor(np.asarray(arrays.state), dtype=torch.float32),
            actions=torch.as_tensor(np.asarray(arrays.actions), dtype=torch.float32),
            task=task,
            prev=prev,
            pair_idx=pair_idx,
            task_start=task_start,
            task_count=task_count,
        )


def _generator(seed: int, rank: int, n_iter: int) -> torch.Generator:
    """Independent stream per (seed, rank, dataloader worker, pass over the loader)."""
    info = get_worker_info()
    worker = info.id if info is not None else 0
    entropy = np.random.SeedSequence([seed, rank, worker, n_iter]).generate_state(1)[0]
    return torch.Generator().manual_seed(int(entropy))


def _worker_share(steps: int) -> int:
    info = get_worker_info()
    if info is None:
        return steps
    return steps // info.num_workers + (1 if info.id < steps % info.num_workers else 0)


def _shift_along(src: Tensor, d: int, dim: int) -> Tensor:
    """``src`` moved by ``d`` along ``dim`` (``out[i] = src[clamp(i + d)]``): the edge repeats where it runs out."""
    if d == 0:
        return src
    out = torch.empty_like(src)
    n, m = src.shape[dim], abs(d)
    kept, edge = (0, n - m) if d > 0 else (m, 0)  # where the kept part and the repeated edge go in ``out``
    out.narrow(dim, kept, n - m).copy_(src.narrow(dim, max(d, 0), n - m))
    fill = out.narrow(dim, edge, m)
    fill.copy_(src.narrow(dim, n - 1 if d > 0 else 0, 1).expand_as(fill))
    return out


def random_shift(frames: Sequence[Tensor], shift: int, gen: torch.Generator) -> list[Tensor]:
    """Move every sample of ``frames`` (tensors of one shape ``(*batch, H, W, C)``) by a random offset of up to
    ``±shift`` pixels in each of y and x, the same offset for a sample in every tensor; pixels shifted in from
    outside repeat the edge. ``shift=0`` returns the tensors unchanged.

    Samples are grouped by offset and each group is moved with slice copies: per-pixel fancy indexing, or
    ``index_select`` along the inner dims, is several times slower on uint8 HWC here.
    """
    if shift <= 0:
        return list(frames)
    *batch, h, w, _ = frames[0].shape
    n = int(np.prod(batch))
    side = 2 * shift + 1
    code = torch.randint(0, side * side, (n,), generator=gen)  # offset (dy, dx) = divmod(code, side) - shift
    groups = [(divmod(c, side), (code == c).nonzero().squeeze(1)) for c in range(side * side)]
    out = []
    for f in frames:
        x = f.reshape(n, h, w, -1)
        y = torch.empty_like(x)
        for (dy, dx), sel in groups:
            if sel.numel():
                moved = _shift_along(_shift_along(x.index_select(0, sel), dy - shift, 1), dx - shift, 2)
                y.index_copy_(0, sel, moved)
        out.append(y.reshape(f.shape))
    return out


class _SeededBatches(IterableDataset):
    """``steps`` training batches per pass over ``split``; pass N draws from the generator keyed (seed, rank, N).

    ``shift``: random-shift augmentation of the frames in pixels (:func:`random_shift`; 0 = none).
    """

    def __init__(self, split: _Split, size: int, steps: int, seed: int, rank: int, shift: int = 0) -> None:
        self.split, self.size, self.steps, self.seed, self.rank = split, size, steps, seed, rank
        self.shift = shift
        self._n_iter = 0

    def __len__(self) -> int:
        return self.steps

    def _next_generator(self) -> torch.Generator:
        gen = _generator(self.seed, self.rank, self._n_iter)
        self._n_iter += 1
        return gen


class _PairBatches(_SeededBatches):
    """``steps`` batches of ``size`` transitions for every task, drawn uniformly with replacement."""

    def __iter__(self) -> Iterator[dict[str, Tensor]]:
        s = self.split
        gen = self._next_generator()
        k = s.task_count.numel()
        tasks = torch.arange(k)
        for _ in range(_worker_share(self.steps)):
            u = torch.rand(k, self.size, generator=gen)
            pos = s.task_start[:, None] + (u * s.task_count[:, None]).long()
            idx = s.pair_idx[pos]  # (K, B) indices into the split
            prev, obs = random_shift((s.pixels[s.prev[idx]], s.pixels[idx]), self.shift, gen)
            yield {
                "prev": prev,
                "obs": obs,
                "action": s.actions[idx],
                "task": tasks,
            }


class _ImageBatches(_SeededBatches):
    """Training frames in a seeded random order, ``size`` at a time; ``steps`` batches per pass."""

    def __iter__(self) -> Iterator[dict[str, Tensor]]:
        n = self.split.pixels.shape[0]
        gen = self._next_generator()
        perm = torch.randperm(n, generator=gen)
        pos = 0
        for _ in range(_worker_share(self.steps)):
            if pos + self.size > n:  # a new permutation when one pass is used up (steps_per_epoch > 1 pass)
                perm, pos = torch.randperm(n, generator=gen), 0
            (obs,) = random_shift((self.split.pixels[perm[pos : pos + self.size]],), self.shift, gen)
            yield {"obs": obs}
            pos += self.size


class _FixedBatches(IterableDataset):
    """Validation: deterministic, fixed order. Pairs: task by task in chunks of ``batch_size``; images: in order."""

    def __init__(self, split: _Split, mode: str, batch_size: int) -> None:
        self.split, self.mode, self.batch_size = split, mode, batch_size
        s = split
        if mode == "pairs":
            self.chunks = [
                (k, a, min(a + batch_size, int(s.task_start[k] + s.task_count[k])))
                for k in range(s.task_count.numel())
                for a in range(int(s.task_start[k]), int(s.task_start[k] + s.task_count[k]), batch_size)
            ]
        else:
            n = s.pixels.shape[0]
            self.chunks = [(-1, a, min(a + batch_size, n)) for a in range(0, n, batch_size)]

    def __len__(self) -> int:
        return len(self.chunks)

    def __iter__(self) -> Iterator[dict[str, Tensor]]:
        s = self.split
        info = get_worker_info()
        chunks = self.chunks if info is None else self.chunks[info.id :: info.num_workers]
        for k, a, b in chunks:
            if self.mode == "pairs":
                idx = s.pair_idx[a:b]
                yield {
                    "prev": s.pixels[s.prev[idx]][None],
                    "obs": s.pixels[idx][None],
                    "action": s.actions[idx][None],
                    "task": torch.tensor([k]),
                }
            else:
                yield {"obs": s.pixels[a:b]}


NO_TEST_SPLIT = (
    "the Reacher demonstrations have no test split (`srlfd demos` writes train and val datasets "
    "only), and testing on the validation set would report validation numbers as test results; run "
    "`srlfd validate` with the same arguments for those"
)


class ReacherDemoDataModule(L.LightningDataModule):
    """Reacher demonstrations (``srlfd demos reacher``) loaded once into memory as uint8 tensors.

    Args:
        dataset: training dataset id, ``srlfd/{experiment}-k{K}-train-v0`` (Minari, see ``srlfd demos``; other
            sizes than the paper's 238 + 60 paths per task: ``srlfd/{experiment}-k{K}-p{T}v{V}-train-v0``; other
            oracles than the analytic one: ``srlfd/{experiment}-k{K}-{oracle}-train-v0``, e.g. ``-sac-``). The
            datasets' metadata (experiment, tasks, split, paths per task, oracle) must be what the id promises.
        val_dataset: validation dataset id; default: ``dataset`` with ``-train-`` replaced by ``-val-``.
        extra_datasets: more training dataset ids whose tasks follow ``dataset``'s, in order (each one's
            validation split is its id with ``-train-`` replaced by ``-val-``): e.g. ``dataset`` the analytic
            oracle's 16 goals and ``[srlfd/reacher-k16-sac-train-v0]`` the SAC oracle's, 32 heads in all, the SAC
            ones 16–31. Default: none (the paper: one dataset).
        tasks: K, the number of oracles / heads; must match the dataset (with ``extra_datasets``, their sum).
        batch_per_task: transitions per head in every pairs-mode step (paper: 64).
        mode: ``"pairs"`` (SRLfD, ``(o_{t-1}, o_t, a_t, k)``) or ``"images"`` (AE, VAE, PCA: frames only).
        steps_per_epoch: optimisation steps per epoch. Pairs mode: required length of an epoch (default 1000);
            images mode: default None = one pass over all training frames.
        image_batch_size: frames per step in images mode.
        val_batch_size: samples per validation batch.
        image_shape: ``(H, W, 3)`` the config expects; a dataset of another shape is refused before training.
        seed: base seed of the batch sampler (each DDP rank adds its ``global_rank``).
        shift: random-shift augmentation of the training frames, in pixels (each transition moved by up to
            ±``shift`` in y and x, edges repeated, both frames of a pair alike); 0 (default, the paper) = none.
        num_workers: DataLoader workers (0 is usually best: batches are plain tensor gathers in memory).
    """

    def __init__(
        self,
        dataset: str = "srlfd/reacher-k16-train-v0",
        val_dataset: str | None = None,
        extra_datasets: Sequence[str] = (),
        tasks: int = 16,
        batch_per_task: int = 64,
        mode: str = "pairs",
        steps_per_epoch: int | None = None,
        image_batch_size: int = 256,
        val_batch_size: int = 512,
        image_shape: Sequence[int] = (64, 64, 3),
        seed: int = 0,
        shift: int = 0,
        num_workers: int = 0,
    ) -> None:
        super().__init__()
        if mode not in MODES:
            raise SrlfdError(f"mode must be one of {MODES}, got {mode!r}")
        for label, v in (
            ("tasks", tasks),
            ("batch_per_task", batch_per_task),
            ("image_batch_size", image_batch_size),
            ("val_batch_size", val_batch_size),
        ):
            if v <= 0:
                raise SrlfdError(f"{label} must be positive, got {v}")
        if not 0 <= shift < min(image_shape[:2]) // 2:
            raise SrlfdError(
                f"shift must be between 0 and {min(image_shape[:2]) // 2 - 1} pixels (a few px, e.g. 3), got {shift}"
            )
        self.save_hyperparameters()
        self.dataset_id = dataset
        self.val_dataset_id = val_dataset or val_dataset_id(dataset)
        self.extra_datasets = tuple(extra_datasets)
        self.tasks = tasks
        self.batch_per_task = batch_per_task
        self.mode = mode
        self.steps_per_epoch = steps_per_epoch
        self.image_batch_size = image_batch_size
        self.val_batch_size = val_batch_size
        self.image_shape = tuple(int(s) for s in image_shape)
        self.seed = seed
        self.shift = shift
        self.num_workers = num_workers
        self._arrays: dict[str, Any] = {}
        self.train_split: _Split | None = None
        self.val_split: _Split | None = None

    @classmethod
    def from_arrays(
        cls,
        train: DemoArrays,
        val: DemoArrays,
        dataset: str = "arrays/reacher-train",
        extra: Sequence[tuple[DemoArrays, DemoArrays]] = (),
        **kwargs: Any,
    ) -> ReacherDemoDataModule:
        """Build from in-memory :class:`~srlfd.demos.DemoArrays` (tests, notebooks, :func:`synthetic_demos`);
        ``dataset`` is only the id put on the card; ``extra`` are more ``(train, val)`` pairs whose tasks follow
        (as ``extra_datasets``, under the ids ``arrays/extra<i>-train-v0``)."""
        extra_ids = [f"arrays/extra{i}-train-v0" for i in range(len(extra))]
        dm = cls(
            dataset=dataset,
            val_dataset=kwargs.pop("val_dataset", dataset + "-val"),
            extra_datasets=extra_ids,
            **kwargs,
        )
        dm._arrays = {dm.dataset_id: train, dm.val_dataset_id: val}
        for did, (tr, va) in zip(extra_ids, extra, strict=True):
            dm._arrays |= {did: tr, val_dataset_id(did): va}
        return dm

    # --- loading ------------------------------------------------------------------------------------------------
    def _load(self, dataset_id: str) -> Any:
        try:
            from srlfd.demos import load_demos
        except ImportError as e:
            raise SrlfdError(
                f"cannot load {dataset_id!r}: srlfd.demos is unavailable ({e}); "
                f"the dataset is created by `{demos_command(dataset_id)}`"
            ) from None
        try:
            return load_demos(dataset_id)
        except SrlfdError:
            raise
        except (FileNotFoundError, KeyError, ValueError) as e:  # minari raises these for unknown ids
            raise SrlfdError(
                f"demonstration dataset {dataset_id!r} not found ({e}); create it with "
                f"`{demos_command(dataset_id)}`"
            ) from None

    def _check(self, arrays: Any, name: str) -> None:
        check_dataset_metadata(name, getattr(arrays, "metadata", None))
        shape = tuple(np.asarray(arrays.pixels).shape[1:])
        if shape != self.image_shape:
            raise SrlfdError(
                f"{name} holds images of shape {shape} but the config expects {self.image_shape}; "
                "set data.image_shape (and the model's obs_shape) to match, or regenerate the dataset"
            )

    def _check_tasks(self, parts: Sequence[Any], names: Sequence[str]) -> None:
        """Refuse datasets whose task count (from their metadata) is not the config's ``tasks``."""
        found: list[Any] = [(getattr(a, "metadata", None) or {}).get("tasks") for a in parts]
        if any(t is None for t in found):
            return  # in-memory arrays without metadata: _Split checks the task ids themselves
        declared = [int(t) for t in found]
        total = sum(declared)
        if total == self.tasks:
            return
        if len(parts) == 1:
            raise SrlfdError(
                f"{names[0]} was generated with {total} tasks but the config says tasks={self.tasks}; "
                "set data.tasks and model.tasks to match"
            )
        held = " + ".join(f"{t} ({n})" for t, n in zip(declared, names, strict=True))
        raise SrlfdError(
            f"the datasets hold {held} = {total} tasks but the config says tasks={self.tasks}; "
            f"set data.tasks and model.tasks to {total}"
        )

    def setup(self, stage: str | None = None) -> None:
        if stage == "test":
            raise SrlfdError(NO_TEST_SPLIT)
        if self.train_split is not None:
            return  # loaded once, kept for every later fit/validate/test call
        ids = {
            "train": [self.dataset_id, *self.extra_datasets],
            "val": [self.val_dataset_id, *(val_dataset_id(d) for d in self.extra_datasets)],
        }
        arrays: dict[str, Any] = {}
        for split, names in ids.items():
            parts = [self._arrays[d] if d in self._arrays else self._load(d) for d in names]
            for a, d in zip(parts, names, strict=True):
                self._check(a, d)
            self._check_tasks(parts, names)
            arrays[split] = concat_demos(parts)  # one dataset: itself
        label = {split: " + ".join(names) for split, names in ids.items()}
        self.train_split = _Split.from_arrays(arrays["train"], self.tasks, label["train"])
        self.val_split = _Split.from_arrays(arrays["val"], self.tasks, label["val"])
        self.metadata = dict(getattr(arrays["train"], "metadata", None) or {})

    # --- loaders --------------------------------------------------------------------------------------------------
    @property
    def _rank(self) -> int:
        trainer = getattr(self, "trainer", None)
        return int(getattr(trainer, "global_rank", 0) or 0)

    def _loader(self, dataset: IterableDataset) -> DataLoader:
        # batch_size=None: the dataset already yields whole batches (no per-sample collate).
        return DataLoader(
            dataset,
            batch_size=None,
            num_workers=self.num_workers,
            persistent_workers=self.num_workers > 0,
            pin_memory=torch.cuda.is_available(),
        )

    def train_steps(self) -> int:
        """Batches in one training epoch."""
        if self.train_split is None:
            raise SrlfdError("ReacherDemoDataModule: call setup() before asking for batches")
        if self.steps_per_epoch is not None:
            return int(self.steps_per_epoch)
        if self.mode == "pairs":
            return 1000
        return max(1, self.train_split.pixels.shape[0] // self.image_batch_size)

    def train_dataloader(self) -> DataLoader:
        if self.train_split is None:
            raise SrlfdError("ReacherDemoDataModule: call setup() before asking for batches")
        seed = self.seed + self._rank
        if self.mode == "pairs":
            ds: IterableDataset = _PairBatches(
                self.train_split, self.batch_per_task, self.train_steps(), seed, self._rank, self.shift
            )
        else:
            batch = min(self.image_batch_size, self.train_split.pixels.shape[0])
            ds = _ImageBatches(self.train_split, batch, self.train_steps(), seed, self._rank, self.shift)
        return self._loader(ds)

    def val_dataloader(self) -> DataLoader:
        if self.val_split is None:
            raise SrlfdError("ReacherDemoDataModule: call setup() before asking for batches")
        return self._loader(_FixedBatches(self.val_split, self.mode, self.val_batch_size))

    def test_dataloader(self) -> DataLoader:
        raise SrlfdError(NO_TEST_SPLIT)

    def predict_dataloader(self) -> DataLoader:
        """The validation demonstrations, in this datamodule's mode (``srlfd predict`` emits their states)."""
        return self.val_dataloader()

    # --- ground truth for representation quality ---------------------------------------------------------------------
    def quality_data(self, split: str, max_samples: int | None = None, seed: int = 0) -> dict[str, Tensor]:
        """Every observation of ``split`` as ``{"prev", "obs": (N, H, W, 3) uint8, "state", "prev_state": (N, 4)}``
        (``prev_state`` is the ground truth of ``prev``, the frame ``o_{t-1}``).

        With ``max_samples``, a seeded uniform subset (sorted) of that size, so memory stays bounded.
        """
        s = self.train_split if split == "train" else self.val_split
        if s is None:
            raise SrlfdError("ReacherDemoDataModule: call setup() before asking for batches")
        idx = torch.arange(s.pixels.shape[0])
        if max_samples is not None and idx.numel() > max_samples:
            gen = torch.Generator().manual_seed(seed)
            idx = torch.sort(torch.randperm(idx.numel(), generator=gen)[:max_samples]).values
        return {
            "prev": s.pixels[s.prev[idx]],
            "obs": s.pixels[idx],
            "state": s.state[idx],
            "prev_state": s.state[s.prev[idx]],
        }

    def describe(self) -> dict[str, Any]:
        """Sizes for logs and notes."""
        out: dict[str, Any] = {"dataset_id": self.dataset_id, "val_dataset_id": self.val_dataset_id}
        if self.extra_datasets:
            out["extra_dataset_ids"] = list(self.extra_datasets)
        for name, s in (("train", self.train_split), ("val", self.val_split)):
            if s is not None:
                out[f"{name}_frames"] = int(s.pixels.shape[0])
                out[f"{name}_transitions"] = int(s.pair_idx.numel())
                out[f"{name}_mib"] = round(s.pixels.numel() / 2**20, 1)
        return out


SyntheticDemos = DemoArrays
"""The type :func:`synthetic_demos` returns: :class:`srlfd.demos.DemoArrays` itself (the name is kept for old
imports)."""


def synthetic_demos(
    tasks: int = 2, paths_per_task: int = 2, steps: int = 6, size: int = 64, seed: int = 0
) -> DemoArrays:
    """Small demonstrations without pybullet, for tests and benchmarks (NOT the paper's data).

    A two-link arm (link lengths 0.1 m + 0.11 m, like Reacher) seen from above: the elbow and fingertip are drawn as
    discs on a ``size × size`` black image, so the pixels are a deterministic function of (θ1, θ2). Each task k has a
    goal; the "oracle" action is a clipped proportional controller towards a task-specific joint target, so actions
    depend on the state and the task. Paths have ``steps`` observations (``steps - 1`` actions).
    """
    rng = np.random.default_rng(seed)
    n_paths = tasks * paths_per_task
    n = n_paths * steps
    yy, xx = np.mgrid[0:size, 0:size]
    scale = size / 0.5  # the camera sees about 0.5 m across
    pixels = np.zeros((n, size, size, 3), np.uint8)
    state = np.zeros((n, 4), np.float32)
    actions = np.zeros((n, 2), np.float32)
    has_action = np.zeros(n, bool)
    task = np.repeat(np.arange(tasks), paths_per_task * steps).astype(np.int64)
    targets = rng.uniform(-np.pi, np.pi, size=(tasks, 2))
    goal = np.stack([0.21 * np.cos(targets[:, 0]), 0.21 * np.sin(targets[:, 0])], 1).astype(np.float32)
    for p in range(n_paths):
        k = p // paths_per_task
        th = np.array([rng.uniform(-np.pi, np.pi), rng.uniform(-2.65, 2.65)])
        vel = np.zeros(2)
        for t in range(steps):
            i = p * steps + t
            state[i] = (th[0], vel[0], th[1], vel[1])
            elbow = 0.1 * np.array([np.cos(th[0]), np.sin(th[0])])
            tip = elbow + 0.11 * np.array([np.cos(th[0] + th[1]), np.sin(th[0] + th[1])])
            for point, colour in ((elbow, (255, 80, 0)), (tip, (0, 200, 255))):
                cx, cy = size / 2 + point[0] * scale, size / 2 - point[1] * scale
                pixels[i][(xx - cx) ** 2 + (yy - cy) ** 2 <= (size / 20) ** 2] = colour
            if t < steps - 1:
                err = np.angle(np.exp(1j * (targets[k] - th)))  # wrapped joint error
                a = np.clip(2.0 * err / np.pi - 0.1 * vel, -1, 1)
                actions[i], has_action[i] = a, True
                vel = 0.8 * vel + 1.5 * a
                th = th + 0.1 * vel
    return DemoArrays(
        pixels=pixels,
        state=state,
        actions=actions,
        has_action=has_action,
        task=task,
        goal=goal[task],
        episode_start=np.arange(0, n, steps, dtype=np.int64),
        metadata={"tasks": tasks, "synthetic": True, "seed": seed},
    )
