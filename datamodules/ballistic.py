"""Ballistic demonstrations (paper §5), generated on the fly as whole tensors.

Two LightningDataModules:

* :class:`BallisticDataModule` — SRLfD pretraining. K analytic oracles (the law of
  :func:`srlfd.envs.ballistic.draw_oracles`: v0 ~ U[10, 30] m/s, alpha0 ~ U[20°, 70°], drawn once from
  ``oracle_seed``). Each training batch is one iteration: K' = min(K, 6) distinct tasks drawn uniformly, each with
  P = B // K' paths (y0 ~ U[0, 30] m). Validation: every oracle on y0 ∈ {0, 10, 20, 30}.
* :class:`BallisticTrackerDataModule` — the tracker's task, the distribution its validation set samples on a grid.
  Training paths: v0 = 20 m/s, alpha0 ~ U[25°, 55°], y0 ~ U[0, 30] m, drawn independently for every path.
  Validation (paper): v0 = 20 m/s, alpha0 ∈ {25, 30, …, 55}°, y0 ∈ {0, 10, 20, 30} m (28 paths).

Batches are dicts:

* pretraining: ``obs (K', P, T, 2)`` positions in m, ``heads (K',)`` long — the oracle of each group;
  training batches also carry ``s0_seed`` (0-dim int64), the seed of that iteration's s_0 draws;
* tracker: ``obs (N, T, 2)`` positions in m, ``vel (N, T, 2)`` velocities in m/s (for the ground-truth
  baseline), ``dt (N,)`` in s (for the Kalman filter); training batches also ``s0_seed``.

Determinism: iteration ``i`` of epoch ``e`` on rank ``r`` is generated from a generator seeded with
``(seed + r, e, i)``, so the data is a pure function of the seed, independent of worker scheduling, and DDP ranks
see different paths.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterator

import lightning as L
import torch
from torch import Tensor
from torch.utils.data import DataLoader, Dataset, IterableDataset

from srlfd.envs.ballistic import (
    ORACLE_ALPHA_DEG_RANGE,
    ORACLE_V0_RANGE,
    T_POSITIONS,
    Y0_RANGE,
    draw_oracles,
    trajectories,
)
from srlfd.errors import ConfigError

__all__ = [
    "BallisticDataModule",
    "EpochIterations",
    "BallisticTrackerDataModule",
    "tracker_validation_set",
    "random_paths",
]

VAL_Y0 = (0.0, 10.0, 20.0, 30.0)
"""Launch heights of every validation set, m."""
TRACKER_VAL_V0 = 20.0
"""Tracker validation launch speed, m/s."""
TRACKER_VAL_ALPHA_DEG = (25.0, 30.0, 35.0, 40.0, 45.0, 50.0, 55.0)
"""Tracker validation launch angles, degrees."""
TRACKER_V0_RANGE = (TRACKER_VAL_V0, TRACKER_VAL_V0)
"""The tracker's narrow ``validation`` training law: v0 = 20 m/s (the validation speed) ..."""
TRACKER_ALPHA_DEG_RANGE = (25.0, 55.0)
"""... and alpha0 ~ U[25°, 55°], the span of the validation angles."""
TEST_STREAM = -2
"""Generator key of every test split (training uses epochs ≥ 0, the tracker's standardiser −1): held-out paths."""
TEST_PATHS = 16
"""Test paths per oracle (pretraining) / per tracker test set, drawn once from the test stream."""
TRACKER_TRAIN_LAWS: dict[str, tuple[tuple[float, float], tuple[float, float]]] = {
    "validation": (TRACKER_V0_RANGE, TRACKER_ALPHA_DEG_RANGE),
    "oracles": (ORACLE_V0_RANGE, ORACLE_ALPHA_DEG_RANGE),
}
"""The tracker's training laws, ``name -> (v0 range m/s, alpha0 range °)`` (:class:`BallisticTrackerDataModule`)."""


def _generator(*keys: int) -> torch.Generator:
    """A CPU generator seeded from integer keys (a stable mix, not Python's randomised ``hash``)."""
    seed = 0
    for k in keys:
        seed = (seed * 1_000_003 + int(k)) % (2**62)
    return torch.Generator().manual_seed(seed)


def draw_s0_seed(gen: torch.Generator) -> Tensor:
    """The seed (a 0-dim int64 tensor) of a training iteration's s_0 draws, drawn from the iteration's generator
    after its paths: the s_0 noise is part of the seed's data stream, so a model trained alone and the same seed
    inside an ensemble (:mod:`srlfd.ensemble`) draw the same s_0."""
    return torch.randint(0, 2**62, (), generator=gen)


def _uniform(shape: tuple[int, ...], lo: float, hi: float, gen: torch.Generator) -> Tensor:
    return lo + (hi - lo) * torch.rand(shape, generator=gen)


def random_paths(
    n: int,
    gen: torch.Generator,
    n_positions: int = T_POSITIONS,
    v0_range: tuple[float, float] = TRACKER_V0_RANGE,
    alpha_deg_range: tuple[float, float] = TRACKER_ALPHA_DEG_RANGE,
) -> dict[str, Tensor]:
    """``n`` paths with v0 ~ U[v0_range] m/s, alpha0 ~ U[alpha_deg_range]°, y0 ~ U[0, 30] m, each drawn per path.

    The defaults are the narrow ``validation`` law (v0 = 20, alpha0 ~ U[25°, 55°]); ``TRACKER_TRAIN_LAWS["oracles"]``
    gives the oracles' whole family (the tracker's default).
    """
    v0 = _uniform((n,), *v0_range, gen)
    alpha0 = torch.deg2rad(_uniform((n,), *alpha_deg_range, gen))
    y0 = _uniform((n,), *Y0_RANGE, gen)
    tr = trajectories(v0, alpha0, y0, n_positions)
    return {"obs": tr.pos, "vel": tr.vel, "dt": tr.dt}


def tracker_validation_set(
    n_positions: int = T_POSITIONS, dtype: torch.dtype = torch.float32
) -> dict[str, Tensor]:
    """The paper's fixed tracker validation paths (28 = 7 angles × 4 heights), as one batch."""
    alpha = torch.tensor(TRACKER_VAL_ALPHA_DEG, dtype=dtype).repeat_interleave(len(VAL_Y0))
    y0 = torch.tensor(VAL_Y0, dtype=dtype).repeat(len(TRACKER_VAL_ALPHA_DEG))
    v0 = torch.full_like(alpha, TRACKER_VAL_V0)
    tr = trajectories(v0, torch.deg2rad(alpha), y0, n_positions)
    return {"obs": tr.pos, "vel": tr.vel, "dt": tr.dt}


class EpochIterations(IterableDataset):
    """One item = one whole training batch, ``batch_at(epoch, i)`` for i < ``iterations``; each pass is the next
    epoch, so every epoch sees fresh paths that are still a pure function of (seed, epoch, i).

    The single-model datamodules and the seed ensembles (:mod:`srlfd.ensemble`, which stack their members'
    batches of the same (epoch, i)) share it.
    """

    def __init__(self, batch_at: Callable[[int, int], dict[str, Tensor]], iterations: int) -> None:
        self.batch_at = batch_at
        self.iterations = iterations
        self.epoch = 0

    def __len__(self) -> int:
        return self.iterations

    def __iter__(self) -> Iterator[dict[str, Tensor]]:
        epoch = self.epoch
        self.epoch += 1
        for i in range(self.iterations):
            yield self.batch_at(epoch, i)


class _Fixed(Dataset):
    """A dataset holding one fixed batch (the validation sets are small enough for a single batch)."""

    def __init__(self, batch: dict[str, Tensor]) -> None:
        self.batch = batch

    def __len__(self) -> int:
        return 1

    def __getitem__(self, index: int) -> dict[str, Tensor]:
        return self.batch


class _BaseBallistic(L.LightningDataModule):
    def __init__(self, seed: int, iterations_per_epoch: int, n_positions: int) -> None:
        super().__init__()
        if iterations_per_epoch <= 0:
            raise ConfigError(f"iterations_per_epoch must be positive, got {iterations_per_epoch}")
        if n_positions < 3:
            raise ConfigError(
                f"n_positions must be at least 3 (2 initialise, 1 to predict), got {n_positions}"
            )
        self.seed = int(seed)
        self.iterations_per_epoch = int(iterations_per_epoch)
        self.n_positions = int(n_positions)
        self._train: EpochIterations | None = None

    def _rank(self) -> int:
        trainer = getattr(self, "trainer", None)
        return int(trainer.global_rank) if trainer is not None else 0

    def _make_train_batch(self, gen: torch.Generator) -> dict[str, Tensor]:
        raise NotImplementedError

    def train_dataloader(self) -> DataLoader:
        if self._train is None:
            seed = self.seed + self._rank()
            self._train = EpochIterations(
                lambda epoch, i: self._make_train_batch(_generator(seed, epoch, i)), self.iterations_per_epoch
            )
        # batch_size=None: the dataset already yields whole batches; generation is µs-cheap, so no workers.
        return DataLoader(self._train, batch_size=None)

    def _val_batch(self) -> dict[str, Tensor]:
        raise NotImplementedError

    def val_dataloader(self) -> DataLoader:
        return DataLoader(_Fixed(self._val_batch()), batch_size=None)

    def _test_batch(self) -> dict[str, Tensor]:
        raise NotImplementedError

    def test_dataloader(self) -> DataLoader:
        """Held-out paths: drawn from the training law with their own generator stream (:data:`TEST_STREAM`), so
        they are neither the validation grid nor any training iteration."""
        return DataLoader(_Fixed(self._test_batch()), batch_size=None)

    def predict_dataloader(self) -> DataLoader:
        """The test paths (``srlfd predict`` emits the encoder's states on them)."""
        return self.test_dataloader()


class BallisticDataModule(_BaseBallistic):
    """SRLfD pretraining demonstrations from K ballistic oracles.

    Args:
        tasks: K, the number of oracles (tasks, heads).
        batch_size: B, paths per iteration, split evenly over the K' tasks (``P = B // K'``; 256 // 6 = 42).
        max_tasks_per_batch: cap on K' (paper: 6); ``K' = min(K, max_tasks_per_batch)``.
        iterations_per_epoch: iterations per "epoch" (paper: 10 000).
        seed: seed of the training paths (the rank is added under DDP).
        oracle_seed: seed of the oracles' (v0, alpha0); fixed by default so every run imitates the same K tasks.
        n_positions: T, positions per path (paper: 12).
    """

    def __init__(
        self,
        tasks: int = 6,
        batch_size: int = 256,
        max_tasks_per_batch: int = 6,
        iterations_per_epoch: int = 10_000,
        seed: int = 0,
        oracle_seed: int = 0,
        n_positions: int = T_POSITIONS,
    ) -> None:
        super().__init__(seed, iterations_per_epoch, n_positions)
        if tasks <= 0 or max_tasks_per_batch <= 0:
            raise ConfigError(
                f"tasks and max_tasks_per_batch must be positive, got {tasks}, {max_tasks_per_batch}"
            )
        self.tasks = int(tasks)
        self.tasks_per_batch = min(self.tasks, int(max_tasks_per_batch))
        self.paths_per_task = int(batch_size) // self.tasks_per_batch
        if self.paths_per_task < 1:
            raise ConfigError(
                f"batch_size {batch_size} is smaller than K' = {self.tasks_per_batch}; raise batch_size"
            )
        self.oracle_seed = int(oracle_seed)
        self.v0, self.alpha0 = draw_oracles(self.tasks, self.oracle_seed)
        # "generated:": no stored dataset; the demonstrations are drawn on the fly (see dataset_description).
        self.dataset_id = f"generated:ballistic-oracles-k{self.tasks}-seed{self.oracle_seed}"

    def dataset_description(self) -> str:
        """One line saying how the on-the-fly demonstrations are generated (recorded on registry cards)."""
        return (
            f"generated on the fly by srlfd.datamodules.ballistic.BallisticDataModule: K = {self.tasks} "
            f"ballistic oracles with v0 ~ U[10, 30] m/s, alpha0 ~ U[20, 70] deg drawn from oracle_seed = "
            f"{self.oracle_seed}; per iteration K' = {self.tasks_per_batch} oracles x {self.paths_per_task} "
            f"paths, y0 ~ U[0, 30] m, T = {self.n_positions} positions, path seed = {self.seed} (+ rank)"
        )

    def draw_iteration(self, gen: torch.Generator) -> tuple[Tensor, Tensor, Tensor]:
        """The random draws of one training iteration, in order: ``heads (K',)`` (the iteration's oracles),
        ``y0 (K', P)`` launch heights in m, and the s_0 seed (:func:`draw_s0_seed`)."""
        heads = torch.randperm(self.tasks, generator=gen)[: self.tasks_per_batch]
        y0 = _uniform((self.tasks_per_batch, self.paths_per_task), *Y0_RANGE, gen)
        return heads, y0, draw_s0_seed(gen)

    def _make_train_batch(self, gen: torch.Generator) -> dict[str, Tensor]:
        heads, y0, s0_seed = self.draw_iteration(gen)
        tr = trajectories(self.v0[heads, None], self.alpha0[heads, None], y0, self.n_positions)
        return {"obs": tr.pos, "heads": heads, "s0_seed": s0_seed}

    def _val_batch(self) -> dict[str, Tensor]:
        y0 = torch.tensor(VAL_Y0).expand(self.tasks, len(VAL_Y0))
        tr = trajectories(self.v0[:, None], self.alpha0[:, None], y0, self.n_positions)
        return {"obs": tr.pos, "heads": torch.arange(self.tasks)}

    def _test_batch(self) -> dict[str, Tensor]:
        """Every oracle on :data:`TEST_PATHS` launch heights y0 ~ U[0, 30] m from the test stream:
        ``obs (K, TEST_PATHS, T, 2)``, ``heads (K,)``."""
        y0 = _uniform((self.tasks, TEST_PATHS), *Y0_RANGE, _generator(self.seed, TEST_STREAM, 0))
        tr = trajectories(self.v0[:, None], self.alpha0[:, None], y0, self.n_positions)
        return {"obs": tr.pos, "heads": torch.arange(self.tasks)}

    def oracle_table(self) -> list[tuple[float, float]]:
        """The oracles as ``(v0 m/s, alpha0 degrees)`` pairs, for cards and reports."""
        return [(float(v), math.degrees(float(a))) for v, a in zip(self.v0, self.alpha0, strict=True)]


class BallisticTrackerDataModule(_BaseBallistic):
    """The tracker's task: random paths for training, the paper's 28 fixed paths for validation.

    Args:
        batch_size: paths per iteration (paper: 256).
        iterations_per_epoch: iterations per "epoch" (paper: 10 000).
        seed: seed of the training paths (the rank is added under DDP).
        n_positions: T, positions per path (paper: 12).
        train_law: where the training paths' (v0, alpha0) come from: ``"oracles"`` (v0 ~ U[10, 30] m/s, alpha0 ~
            U[20°, 70°], the whole family the pretraining oracles are drawn from; the default, under which the
            position baseline matches the paper) or ``"validation"`` (v0 = 20 m/s, alpha0 ~ U[25°, 55°], the span
            of the validation paths). y0 ~ U[0, 30] m in both.
    """

    def __init__(
        self,
        batch_size: int = 256,
        iterations_per_epoch: int = 10_000,
        seed: int = 0,
        n_positions: int = T_POSITIONS,
        train_law: str = "oracles",
    ) -> None:
        super().__init__(seed, iterations_per_epoch, n_positions)
        if batch_size <= 0:
            raise ConfigError(f"batch_size must be positive, got {batch_size}")
        if train_law not in TRACKER_TRAIN_LAWS:
            raise ConfigError(f"train_law must be one of {sorted(TRACKER_TRAIN_LAWS)}, got {train_law!r}")
        self.batch_size = int(batch_size)
        self.train_law = train_law
        self.dataset_id = f"generated:ballistic-tracker-{train_law}"

    def _make_train_batch(self, gen: torch.Generator) -> dict[str, Tensor]:
        batch = random_paths(self.batch_size, gen, self.n_positions, *TRACKER_TRAIN_LAWS[self.train_law])
        batch["s0_seed"] = draw_s0_seed(gen)
        return batch

    def standardizer_batch(self, n_paths: int = 4096) -> dict[str, Tensor]:
        """``n_paths`` paths of the training law, from their own stream of the seed, for the tracker's state
        standardisation (:meth:`srlfd.transfer._tracker_impl.TrackerModule.fit_standardizer`)."""
        return random_paths(
            n_paths, _generator(self.seed, -1, 0), self.n_positions, *TRACKER_TRAIN_LAWS[self.train_law]
        )

    def _val_batch(self) -> dict[str, Tensor]:
        return tracker_validation_set(self.n_positions)

    def _test_batch(self) -> dict[str, Tensor]:
        """:data:`TEST_PATHS` × 16 paths of the training law from the test stream (not the validation grid)."""
        return random_paths(
            TEST_PATHS * 16,
            _generator(self.seed, TEST_STREAM, 0),
            self.n_positions,
            *TRACKER_TRAIN_LAWS[self.train_law],
        )
