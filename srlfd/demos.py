"""Demonstration datasets (paper §4, "Generating Demonstrations") in Minari format, and their in-memory loader.

K tasks = K goals drawn from the goal law with a seeded generator; for every task the oracle runs
``train_paths`` + ``val_paths`` episodes (at most 50 steps, ending early on success) from random starts. Each
split is one Minari dataset::

    srlfd/{experiment}-k{K}-train-v0      srlfd/{experiment}-k{K}-val-v0                 (the paper's 238 + 60)
    srlfd/{experiment}-k{K}-p{T}v{V}-train-v0   srlfd/{experiment}-k{K}-p{T}v{V}-val-v0   (any other T + V)
    srlfd/{experiment}-k{K}[-p{T}v{V}]-{oracle}-{split}-v0                                (any oracle but the analytic one)

(e.g. ``srlfd/reacher-k16-train-v0``; a smoke run's 2 + 1 paths per task are ``srlfd/reacher-k16-p2v1-train-v0``,
so a small dataset never sits under the paper's id; the SAC oracle's are ``srlfd/reacher-k16-sac-train-v0``, so
two oracles' demonstrations live side by side: :func:`oracle_slug`), under ``$MINARI_DATASETS_PATH`` (default ``~/.minari/datasets``). Every
step's observation is a ``Dict`` of ``pixels`` (uint8 H×W×3, stored losslessly: no JPEG), ``state`` (float32
(θ1, θ̇1, θ2, θ̇2)), ``goal`` (float32 (x, y) m) and ``task`` (int64 id in [0, K)); actions are the oracle's
float32 torques in [−1, 1]. The dataset metadata (``metadata["srlfd"]``) records the oracle, the seeds, the task
goals and the exact command.

Seeding: the goals depend on (seed, K) only, so both splits and both experiments share them; path p of task k in
split s is reset with ``SeedSequence([seed, s, k, p])``, so the data do not depend on ``--workers``.

Atomicity: a split is written under a hidden staging root (``$MINARI_DATASETS_PATH/.srlfd-staging``) and moved
to its final id with one ``os.rename`` once complete, so an interrupted run leaves a complete dataset or none;
re-running skips the splits that are complete (same arguments) and regenerates the rest.

CLI::

    srlfd demos reacher --experiment reacher --tasks 16 --train-paths 238 --val-paths 60 --workers 2
    srlfd demos info srlfd/reacher-k16-train-v0
"""

from __future__ import annotations

import contextlib
import os
import re
import shutil
import time
import uuid
import warnings
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from srlfd.errors import SrlfdError

__all__ = [
    "DemoArrays",
    "concat_demos",
    "demo_tasks",
    "load_demos",
    "dataset_id",
    "generate_demos",
    "task_goals",
    "demo_command",
    "dataset_info",
    "SPLITS",
    "PAPER_PATHS",
    "PAPER_TASKS",
    "parse_dataset_id",
    "minari_root",
    "oracle_slug",
    "oracle_from_slug",
    "id_command",
    "list_datasets",
    "check_dataset_metadata",
]

SPLITS = ("train", "val")
NAMESPACE = "srlfd"
EXPERIMENTS = ("reacher", "reacher-noisy")
#: paths per task (train, val) of the paper's datasets, the only sizes stored under the plain ids
PAPER_PATHS = (238, 60)
#: tasks K (goals) of the paper's datasets
PAPER_TASKS = 16
_ID_RE = re.compile(
    r"srlfd/(?P<experiment>reacher(?:-noisy)?)-k(?P<tasks>[0-9]+)"
    r"(?:-p(?P<train>[0-9]+)v(?P<val>[0-9]+))?(?:-(?P<oracle>(?!p[0-9])[A-Za-z][A-Za-z0-9_]*))?-(?P<split>train|val)-v0"
)
_POLE_SLUG = re.compile(r"analytic_([0-9]+)_([0-9]+)")
_STAGING = ".srlfd-staging"  # hidden: Minari's listing skips dot-folders


@dataclass
class DemoArrays:
    """One split, all in memory; paths are concatenated in dataset order (task-major).

    ``N`` is the total number of observations (a path of T steps has T + 1 observations).
    """

    pixels: np.ndarray  #: (N, H, W, 3) uint8, every observation o_t of every path
    state: np.ndarray  #: (N, 4) float32 ground truth (θ1, θ̇1, θ2, θ̇2), rad and rad/s
    actions: np.ndarray  #: (N, 2) float32, a_t executed after o_t; zeros where ``has_action`` is False
    has_action: np.ndarray  #: (N,) bool, False for each path's final observation
    task: np.ndarray  #: (N,) int64 task id in [0, K)
    goal: np.ndarray  #: (N, 2) float32 goal (m)
    episode_start: np.ndarray  #: (n_paths,) int64 index of each path's first observation
    metadata: dict[str, Any] = field(default_factory=dict)  #: the dataset's ``srlfd`` metadata

    def __len__(self) -> int:
        return len(self.pixels)

    @property
    def n_paths(self) -> int:
        return len(self.episode_start)

    @property
    def nbytes(self) -> int:
        """Memory held by the arrays, in bytes."""
        return sum(
            a.nbytes
            for a in (
                self.pixels,
                self.state,
                self.actions,
                self.has_action,
                self.task,
                self.goal,
                self.episode_start,
            )
        )


# ---------------------------------------------------------------------------------------------- names
def oracle_slug(oracle: str) -> str:
    """The id segment naming ``oracle`` (Minari ids allow ``[-_A-Za-z0-9]`` only): ``""`` for the analytic oracle
    (the plain ids), ``"sac"`` for ``sac`` / ``reacher-sac``, ``"analytic_0_8"`` for ``analytic:0.8``; any other
    registry name with its non-alphanumeric characters as ``_``."""
    name = str(oracle).strip()
    if name.startswith("analytic:"):  # the pole as AnalyticOracle names it: analytic:0.80 = analytic:0.8
        with contextlib.suppress(ValueError):
            pole = float(name.split(":", 1)[1])
            name = "analytic" if pole == 0.5 else f"analytic:{pole:g}"
    if name in ("", "analytic"):
        return ""
    if name in ("sac", "reacher-sac"):
        return "sac"
    slug = re.sub(r"[^A-Za-z0-9]+", "_", name).strip("_")
    if not slug or not slug[0].isalpha() or re.match(r"p[0-9]", slug):
        raise SrlfdError(
            f"oracle {oracle!r}: an oracle name must start with a letter, and not p<digit> (it names the dataset "
            "id, where -p<T>v<V> is the size)"
        )
    return slug


def oracle_from_slug(slug: str | None) -> str:
    """The ``--oracle`` value an id segment stands for (the inverse of :func:`oracle_slug` for ``analytic``,
    ``analytic:POLE`` and ``sac``; other registry names come back with ``_`` where they may have had ``-``)."""
    if not slug:
        return "analytic"
    m = _POLE_SLUG.fullmatch(slug)
    if m:
        return f"analytic:{m[1]}.{m[2]}"
    return slug


def dataset_id(
    experiment: str,
    tasks: int,
    split: str,
    train_paths: int = PAPER_PATHS[0],
    val_paths: int = PAPER_PATHS[1],
    oracle: str = "analytic",
) -> str:
    """The Minari id of one split: ``srlfd/{experiment}-k{tasks}-{split}-v0`` for the paper's 238 + 60 paths per
    task of the analytic oracle, with ``-p{train_paths}v{val_paths}`` for any other sizes (both splits carry both
    sizes, so the validation id follows from the training one) and ``-{oracle_slug(oracle)}`` for any other
    oracle (``srlfd/reacher-k16-sac-train-v0``)."""
    if experiment not in EXPERIMENTS:
        raise SrlfdError(f"unknown experiment {experiment!r}: demonstrations exist for {list(EXPERIMENTS)}")
    if split not in SPLITS:
        raise SrlfdError(f"unknown split {split!r}: use one of {list(SPLITS)}")
    if int(tasks) < 1:
        raise SrlfdError(f"tasks={tasks}: need at least one task (the paper uses 16)")
    if int(train_paths) < 0 or int(val_paths) < 0:
        raise SrlfdError(f"paths per task must be >= 0, got {train_paths} + {val_paths}")
    size = (
        "" if (int(train_paths), int(val_paths)) == PAPER_PATHS else f"-p{int(train_paths)}v{int(val_paths)}"
    )
    by = oracle_slug(oracle)
    return f"{NAMESPACE}/{experiment}-k{int(tasks)}{size}{'-' + by if by else ''}-{split}-v0"


def parse_dataset_id(did: str) -> dict[str, Any] | None:
    """What a demonstration id promises: ``{"experiment", "tasks", "train_paths", "val_paths", "split",
    "oracle"}``, or None if ``did`` is not an ``srlfd demos`` id (the inverse of :func:`dataset_id`)."""
    m = _ID_RE.fullmatch(did)
    if m is None:
        return None
    sized = m["train"] is not None
    return {
        "experiment": m["experiment"],
        "tasks": int(m["tasks"]),
        "train_paths": int(m["train"]) if sized else PAPER_PATHS[0],
        "val_paths": int(m["val"]) if sized else PAPER_PATHS[1],
        "split": m["split"],
        "oracle": oracle_from_slug(m["oracle"]),
    }


def id_command(did: str) -> str | None:
    """The shortest ``srlfd demos reacher …`` command that creates ``did`` (defaults left out), or None if ``did``
    is not an ``srlfd demos`` id."""
    spec = parse_dataset_id(did)
    if spec is None:
        return None
    cmd = f"srlfd demos reacher --experiment {spec['experiment']} --tasks {spec['tasks']}"
    if (spec["train_paths"], spec["val_paths"]) != PAPER_PATHS:
        cmd += f" --train-paths {spec['train_paths']} --val-paths {spec['val_paths']}"
    if spec["oracle"] != "analytic":
        cmd += f" --oracle {spec['oracle']}"
    return cmd


def check_dataset_metadata(did: str, metadata: dict[str, Any] | None) -> None:
    """Refuse a dataset whose ``srlfd`` metadata (experiment, tasks, split, paths per task, oracle) is not what its
    id ``did`` promises (e.g. a 2-path smoke dataset, or the SAC oracle's demonstrations, written under the
    paper's id by an older srlfd). Ids that are not ``srlfd demos`` ids, and datasets without that metadata
    (in-memory arrays), are not checked."""
    spec = parse_dataset_id(did)
    if spec is None or not metadata or "paths_per_task" not in metadata:
        return
    promised = {
        "experiment": spec["experiment"],
        "tasks": spec["tasks"],
        "split": spec["split"],
        "paths_per_task": spec[f"{spec['split']}_paths"],
    }
    wrong = {k: v for k, v in promised.items() if k in metadata and metadata[k] != v}
    if "oracle" in metadata and oracle_slug(metadata["oracle"]) != oracle_slug(spec["oracle"]):
        wrong["oracle"] = spec["oracle"]
    if not wrong:
        return
    label = {"paths_per_task": "paths per task"}
    found = ", ".join(f"{metadata[k]!r} {label.get(k, k)}" for k in wrong)
    expected = ", ".join(f"{v!r}" for v in wrong.values())
    paper = (
        " (the paper's 238 + 60)"
        if "paths_per_task" in wrong and (spec["train_paths"], spec["val_paths"]) == PAPER_PATHS
        else ""
    )
    fix = f"regenerate it with `{id_command(did)} --overwrite`"
    if "oracle" in wrong:  # keep those demonstrations: write them again under the id that names their oracle
        own = dataset_id(
            spec["experiment"], spec["tasks"], spec["split"], spec["train_paths"], spec["val_paths"],
            str(metadata["oracle"]),
        )  # fmt: skip
        fix = f"write them under their own id ({own}) with `{id_command(own)}`, then delete {did!r} or {fix}"
    raise SrlfdError(
        f"dataset {did!r} holds {found} but its id promises {expected}{paper}, so it was written under the wrong "
        f"id (by an older srlfd): {fix} (datasets of other sizes and oracles now get ids of their own, "
        "srlfd/<experiment>-k<K>[-p<T>v<V>][-<oracle>]-<split>-v0)"
    )


def demo_command(
    experiment: str = "reacher",
    tasks: int = PAPER_TASKS,
    train_paths: int = PAPER_PATHS[0],
    val_paths: int = PAPER_PATHS[1],
    oracle: str = "analytic",
    workers: int = 1,
    seed: int = 0,
) -> str:
    """The ``srlfd demos reacher …`` command line that generates these arguments' datasets."""
    return (
        f"srlfd demos reacher --experiment {experiment} --tasks {tasks} --train-paths {train_paths} "
        f"--val-paths {val_paths} --oracle {oracle} --workers {workers} --seed {seed}"
    )


def task_goals(tasks: int, seed: int = 0) -> np.ndarray:
    """The K task goals (m), shape ``(tasks, 2)``, from the goal law with a generator seeded by (seed, K)."""
    from srlfd.envs.reacher import sample_goals

    return sample_goals(np.random.default_rng(np.random.SeedSequence([seed, 1_000_003, tasks])), tasks)


def _path_seed(seed: int, split: str, task: int, path: int) -> int:
    return int(np.random.SeedSequence([seed, SPLITS.index(split), task, path]).generate_state(1)[0])


# ---------------------------------------------------------------------------------------------- loading
def _datasets_root() -> Path:
    from minari.storage.datasets_root_dir import get_dataset_path

    return Path(get_dataset_path())


def _dataset_dir(did: str, root: Path | None = None) -> Path:
    return (root or _datasets_root()) / did


def _missing_message(did: str) -> str:
    where = os.environ.get("MINARI_DATASETS_PATH", "~/.minari/datasets")
    cmd = id_command(did)
    if cmd:
        return f"no demonstration dataset {did!r} under {where}: create it with `{cmd}`"
    return (
        f"no dataset {did!r} under {where}; demonstration ids read "
        f"srlfd/<experiment>-k<K>[-p<T>v<V>][-<oracle>]-<train|val>-v0, created by `{demo_command()}`"
    )


def load_demos(did: str) -> DemoArrays:
    """Load one split into memory (bulk per-episode reads through Minari's API).

    Raises :class:`SrlfdError` naming the ``srlfd demos`` command that creates ``did`` if it does not exist.
    """
    import minari

    path = _dataset_dir(did)
    if not (path / "data").is_dir():
        raise SrlfdError(_missing_message(did))
    ds = minari.load_dataset(did)
    meta = ds.storage.metadata.get("srlfd")
    if not isinstance(meta, dict):
        raise SrlfdError(
            f"dataset {did!r} was not written by `srlfd demos` (no 'srlfd' metadata); regenerate it"
        )
    check_dataset_metadata(
        did, meta
    )  # before reading a frame: a wrong id fails in a second, not after the load
    n_paths, n_obs = ds.total_episodes, ds.total_steps + ds.total_episodes
    h = w = int(meta["image_size"])
    out = DemoArrays(
        pixels=np.empty((n_obs, h, w, 3), np.uint8),
        state=np.empty((n_obs, 4), np.float32),
        actions=np.zeros((n_obs, 2), np.float32),
        has_action=np.ones(n_obs, bool),
        task=np.empty(n_obs, np.int64),
        goal=np.empty((n_obs, 2), np.float32),
        episode_start=np.empty(n_paths, np.int64),
        metadata=meta,
    )
    i = 0
    for p, ep in enumerate(ds.iterate_episodes()):
        obs = ep.observations
        n = len(obs["pixels"])
        sl = slice(i, i + n)
        out.episode_start[p] = i
        out.pixels[sl] = obs["pixels"]
        out.state[sl] = obs["state"]
        out.task[sl] = obs["task"]
        out.goal[sl] = obs["goal"]
        out.actions[i : i + n - 1] = ep.actions
        out.has_action[i + n - 1] = False
        i += n
    if i != n_obs:
        raise SrlfdError(f"dataset {did!r} holds {i} observations, its metadata says {n_obs}: regenerate it")
    return out


def demo_tasks(arrays: DemoArrays) -> int:
    """The number of tasks K of ``arrays``: its metadata's ``tasks``, else one more than its largest task id."""
    meta = arrays.metadata.get("tasks") if arrays.metadata else None
    return int(meta) if meta is not None else int(np.max(arrays.task)) + 1


def concat_demos(parts: Sequence[DemoArrays]) -> DemoArrays:
    """One split made of several datasets' splits, their tasks numbered one after the other: the tasks of
    ``parts[i]`` get the ids that follow those of ``parts[:i]`` (e.g. the analytic and the SAC oracle's
    demonstrations of the same 16 goals give 32 tasks, the SAC ones 16–31), each path kept whole.

    The metadata is the first part's with ``tasks`` the total and ``parts`` every part's own metadata."""
    if not parts:
        raise SrlfdError("concat_demos needs at least one dataset")
    if len(parts) == 1:
        return parts[0]
    shapes = {p.pixels.shape[1:] for p in parts}
    if len(shapes) > 1:
        raise SrlfdError(
            f"the datasets hold frames of different shapes {sorted(shapes)}: regenerate them alike"
        )
    counts = [demo_tasks(p) for p in parts]
    task_offsets = np.cumsum([0, *counts[:-1]])
    frame_offsets = np.cumsum([0, *(len(p) for p in parts[:-1])])
    return DemoArrays(
        pixels=np.concatenate([p.pixels for p in parts]),
        state=np.concatenate([p.state for p in parts]),
        actions=np.concatenate([p.actions for p in parts]),
        has_action=np.concatenate([p.has_action for p in parts]),
        task=np.concatenate([p.task + o for p, o in zip(parts, task_offsets, strict=True)]),
        goal=np.concatenate([p.goal for p in parts]),
        episode_start=np.concatenate(
            [p.episode_start + o for p, o in zip(parts, frame_offsets, strict=True)]
        ),
        metadata={**parts[0].metadata, "tasks": int(sum(counts)), "parts": [dict(p.metadata) for p in parts]},
    )


# ---------------------------------------------------------------------------------------------- generation
_WORKER_ENVS: dict[tuple, Any] = {}
_WORKER_ORACLES: dict[tuple, Any] = {}


def _rollout(job: tuple) -> dict[str, np.ndarray]:
    """One path: reset the pixel env with ``seed`` on ``goal``, run the oracle on the ground truth until success
    or 50 steps. Envs and oracles are cached per process (pool workers reuse them)."""
    experiment, oracle_name, registry, image_size, task, goal, seed = job
    from srlfd import oracles
    from srlfd.envs import make_env

    key = (experiment, image_size)
    if key not in _WORKER_ENVS:
        _WORKER_ENVS[key] = make_env(experiment, obs_mode="pixels", image_size=image_size)
    if (oracle_name, registry) not in _WORKER_ORACLES:
        _WORKER_ORACLES[(oracle_name, registry)] = oracles.load(oracle_name, registry=registry)
    env, oracle = _WORKER_ENVS[key], _WORKER_ORACLES[(oracle_name, registry)]
    obs, info = env.reset(seed=seed, options={"goal": goal})
    pixels, states, actions, rewards, terms, truncs, success = [obs], [info["state"]], [], [], [], [], [False]
    done = False
    while not done:
        action = oracle.act(info["state"], info["goal"])
        obs, reward, term, trunc, info = env.step(action)
        pixels.append(obs)
        states.append(info["state"])
        actions.append(action)
        rewards.append(reward)
        terms.append(term)
        truncs.append(trunc)
        success.append(info["is_success"])
        done = term or trunc
    n = len(pixels)
    return {
        "pixels": np.stack(pixels),
        "state": np.stack(states).astype(np.float32),
        "goal": np.broadcast_to(np.asarray(goal, np.float32), (n, 2)).copy(),
        "task": np.full(n, task, np.int64),
        "actions": np.stack(actions).astype(np.float32),
        "rewards": np.asarray(rewards, np.float64),
        "terminations": np.asarray(terms, bool),
        "truncations": np.asarray(truncs, bool),
        "is_success": np.asarray(success, bool),
        "seed": seed,
    }


def _episode_buffer(path: dict[str, np.ndarray], episode_id: int):
    from minari.data_collector import EpisodeBuffer

    obs = {k: path[k] for k in ("pixels", "state", "goal", "task")}
    return EpisodeBuffer(
        id=episode_id,
        seed=int(path["seed"]),
        observations=obs,
        actions=path["actions"],
        rewards=list(path["rewards"]),
        terminations=list(path["terminations"]),
        truncations=list(path["truncations"]),
        infos={"is_success": path["is_success"]},
    )


def _spaces(tasks: int, image_size: int):
    from gymnasium import spaces

    obs = spaces.Dict(
        {
            "pixels": spaces.Box(0, 255, (image_size, image_size, 3), np.uint8),
            "state": spaces.Box(-np.inf, np.inf, (4,), np.float32),
            "goal": spaces.Box(-1.0, 1.0, (2,), np.float32),
            "task": spaces.Box(0, tasks - 1, (), np.int64),
        }
    )
    return obs, spaces.Box(-1.0, 1.0, (2,), np.float32)


@contextlib.contextmanager
def minari_root(root: Path) -> Iterator[None]:
    """Point Minari (``$MINARI_DATASETS_PATH``) at ``root`` inside the block (it reads the variable on each call)."""
    old = os.environ.get("MINARI_DATASETS_PATH")
    os.environ["MINARI_DATASETS_PATH"] = str(root)
    try:
        yield
    finally:
        if old is None:
            os.environ.pop("MINARI_DATASETS_PATH", None)
        else:
            os.environ["MINARI_DATASETS_PATH"] = old


def _ensure_namespace(root: Path) -> None:
    from minari.namespace import create_namespace, list_local_namespaces

    with minari_root(root):
        if NAMESPACE not in list_local_namespaces():
            create_namespace(
                NAMESPACE,
                description="State Representation Learning from Demonstration "
                "(Merckling et al., LOD 2020): Reacher demonstrations, see `srlfd demos`",
            )


def _generation_args(meta: dict[str, Any]) -> dict[str, Any]:
    keys = ("experiment", "split", "tasks", "paths_per_task", "oracle", "seed", "image_size")
    return {k: meta.get(k) for k in keys}


def _iter_paths(jobs: list[tuple], workers: int) -> Iterator[dict[str, np.ndarray]]:
    if workers <= 1:
        for job in jobs:
            yield _rollout(job)
        return
    import multiprocessing as mp

    # spawn, not fork: the parent may hold torch / pybullet state that is unsafe to fork.
    with mp.get_context("spawn").Pool(workers, initializer=_worker_init) as pool:
        yield from pool.imap(_rollout, jobs, chunksize=4)


def _worker_init() -> None:
    import torch

    torch.set_num_threads(1)  # one thread per worker process: the workers are the parallelism


def _stored_meta(did: str) -> dict[str, Any]:
    """The ``srlfd`` metadata of stored dataset ``did`` (``{}`` when it is missing or unreadable)."""
    import minari

    try:
        return minari.load_dataset(did).storage.metadata.get("srlfd", {})
    except Exception:  # missing or unreadable: compares as other arguments
        return {}


def _write_split(
    did: str, jobs: list[tuple], meta: dict[str, Any], workers: int, progress: bool, root: Path
) -> dict[str, Any]:
    import minari
    from tqdm import tqdm

    from srlfd.envs import EXPERIMENTS as ENV_IDS

    staging_root = root / _STAGING / f"{uuid.uuid4().hex[:8]}"
    final = _dataset_dir(did, root)
    obs_space, act_space = _spaces(meta["tasks"], meta["image_size"])
    t0 = time.perf_counter()
    frames, successes, dataset, buffers = 0, 0, None, []
    try:
        with minari_root(staging_root):
            bar = tqdm(total=len(jobs), desc=did, unit="path", disable=not progress, dynamic_ncols=True)
            for i, path in enumerate(_iter_paths(jobs, workers)):
                buffers.append(_episode_buffer(path, i))
                frames += len(path["pixels"])
                successes += bool(path["is_success"][-1])
                bar.update(1)
                if len(buffers) >= 64 or i == len(jobs) - 1:  # write in chunks: bounded memory
                    if dataset is None:
                        with (
                            warnings.catch_warnings()
                        ):  # Minari nags about code_permalink/author_email/eval_env
                            warnings.simplefilter("ignore", UserWarning)
                            dataset = minari.create_dataset_from_buffers(
                                did,
                                buffers,
                                env=ENV_IDS[meta["experiment"]],
                                observation_space=obs_space,
                                action_space=act_space,
                                algorithm_name=f"{meta['oracle']} oracle (srlfd.oracles)",
                                author="srlfd",
                                description=meta["description"],
                                code_permalink=f"srlfd git {meta['git_commit']}",
                                jpeg_encoding=False,
                            )  # lossless frames
                    else:
                        dataset.update_dataset_from_buffer(buffers)
                    buffers = []
            bar.close()
            seconds = time.perf_counter() - t0
            meta = {
                **meta,
                "frames": frames,
                "paths": len(jobs),
                "success_rate": successes / len(jobs),
                "generation_seconds": round(seconds, 2),
                "frames_per_second": round(frames / seconds, 1),
            }
            assert dataset is not None  # jobs is non-empty: the loop created it
            dataset.storage.update_metadata({"srlfd": meta})
        _ensure_namespace(root)
        try:  # the one atomic step: the finished dataset appears under its final id
            os.replace(staging_root / did, final)
        except OSError as e:
            # Two `srlfd demos` of one id at once (two studies side by side): the first to finish wins, and
            # the other keeps its dataset when it was generated from the same arguments.
            if _generation_args(_stored_meta(did)) == _generation_args(meta):
                return meta
            raise SrlfdError(
                f"could not move the finished dataset to {final} ({e}); is another "
                "`srlfd demos` writing the same id?"
            ) from None
        return meta
    finally:
        shutil.rmtree(staging_root, ignore_errors=True)
        with contextlib.suppress(OSError):  # drop the staging folder once no run uses it
            staging_root.parent.rmdir()


def generate_demos(
    experiment: str,
    tasks: int,
    train_paths: int,
    val_paths: int,
    oracle: str = "analytic",
    workers: int = 1,
    seed: int = 0,
    overwrite: bool = False,
    image_size: int = 64,
    registry: str | None = None,
    progress: bool = False,
    command: str | None = None,
) -> list[str]:
    """Generate (or finish generating) the train and val datasets of ``experiment``; returns their ids
    (:func:`dataset_id`: the plain ids for the paper's 238 + 60 paths per task of the analytic oracle, ``-p{T}v{V}``
    for other sizes, ``-{oracle}`` for other oracles).

    Args:
        experiment: ``"reacher"`` or ``"reacher-noisy"`` (pixel noise σ = 10 and the ball distractor).
        tasks: number of tasks K (goals); the paper: 16.
        train_paths: paths per task in the training split (paper: 238); 0 skips the split.
        val_paths: paths per task in the validation split (paper: 60); same goals, other starts; 0 skips it.
        oracle: ``"analytic"`` or ``"sac"`` / a registry name (:func:`srlfd.oracles.load`).
        workers: processes running episodes in parallel (1 = in this process).
        seed: seeds the task goals and every path's reset (see the module docstring).
        overwrite: regenerate splits that already exist (else a complete split with the same arguments is kept
            and one with different arguments is an error).
        image_size: pixel side of the observations (paper: 64).
        registry: registry folder for a SAC oracle.
        progress: show a tqdm bar over paths.
        command: recorded in the metadata (default: the equivalent ``srlfd demos`` command).
    """
    if experiment not in EXPERIMENTS:
        raise SrlfdError(f"unknown experiment {experiment!r}: use one of {list(EXPERIMENTS)}")
    if tasks < 1 or train_paths < 0 or val_paths < 0 or workers < 1:
        raise SrlfdError("--tasks and --workers must be >= 1, --train-paths/--val-paths >= 0")
    from srlfd import oracles
    from srlfd.registry import git_commit

    oracles.load(oracle, registry=registry)  # fail now, not in a worker, if the oracle is missing
    import minari

    # Rounded to float32 once, so the goal the env and oracle use is exactly the one stored (float32) per step.
    goals = task_goals(tasks, seed).astype(np.float32).astype(np.float64)
    command = command or demo_command(experiment, tasks, train_paths, val_paths, oracle, workers, seed)
    root = _datasets_root()
    ids = []
    for split, n_paths in (("train", train_paths), ("val", val_paths)):
        if n_paths == 0:
            continue
        did = dataset_id(experiment, tasks, split, train_paths, val_paths, oracle)
        meta = {
            "experiment": experiment,
            "split": split,
            "tasks": tasks,
            "paths_per_task": n_paths,
            "oracle": oracle,
            "seed": seed,
            "image_size": image_size,
            "goals": goals.tolist(),
            "command": command,
            "path_seed_law": "SeedSequence([seed, split_index (train=0, val=1), task, path]).generate_state(1)[0]",
            "goal_seed_law": "sample_goals(default_rng(SeedSequence([seed, 1000003, tasks])), tasks)",
            "git_commit": git_commit(),
            "minari_version": minari.__version__,
            "description": f"Reacher demonstrations ({experiment}, {split} split): {tasks} goals x {n_paths} "
            f"paths of the {oracle} oracle, <= 50 steps, 64x64 uint8 frames + ground truth",
        }
        final = _dataset_dir(did, root)
        if (final / "data").is_dir():
            old = _stored_meta(did)
            if not overwrite:
                if _generation_args(old) == _generation_args(meta):
                    ids.append(did)
                    continue
                raise SrlfdError(
                    f"dataset {did!r} already exists with other arguments ({_generation_args(old)}); "
                    "pass --overwrite to replace it"
                )
        jobs = [
            (experiment, oracle, registry, image_size, k, tuple(goals[k]), _path_seed(seed, split, k, p))
            for k in range(tasks)
            for p in range(n_paths)
        ]
        if (
            final.exists()
        ):  # overwrite: build the new one first, then swap, so the old stays until the new is done
            trash = root / _STAGING / f"old-{uuid.uuid4().hex[:8]}"
            trash.parent.mkdir(parents=True, exist_ok=True)
            new_root = root / _STAGING / f"new-{uuid.uuid4().hex[:8]}"
            try:
                _write_split(did, jobs, meta, workers, progress, new_root)
                os.replace(final, trash)
                os.replace(_dataset_dir(did, new_root), final)
            finally:
                shutil.rmtree(trash, ignore_errors=True)
                shutil.rmtree(new_root, ignore_errors=True)
                with contextlib.suppress(OSError):
                    trash.parent.rmdir()
        else:
            _write_split(did, jobs, meta, workers, progress, root)
        ids.append(did)
    return ids


#: columns of :func:`list_datasets` (``srlfd demos list``)
LIST_COLUMNS = (
    "id",
    "experiment",
    "split",
    "oracle",
    "tasks",
    "paths_per_task",
    "episodes",
    "steps",
    "size_mb",
)


def list_datasets() -> list[dict[str, Any]]:
    """Every ``srlfd demos`` dataset under ``$MINARI_DATASETS_PATH``, sorted by id: one row per split with
    :data:`LIST_COLUMNS` (``size_mb`` on disk; ``oracle`` as its metadata records it). Other folders are
    skipped."""
    root = _datasets_root() / NAMESPACE
    rows = []
    for folder in sorted(root.iterdir()) if root.is_dir() else []:
        did = f"{NAMESPACE}/{folder.name}"
        if parse_dataset_id(did) is None or not (folder / "data").is_dir():
            continue
        info = dataset_info(did)
        size = sum(f.stat().st_size for f in folder.rglob("*") if f.is_file()) / 2**20
        rows.append({**{k: info.get(k) for k in LIST_COLUMNS}, "size_mb": round(size, 1)})
    return rows


def dataset_info(did: str) -> dict[str, Any]:
    """A demonstration dataset's id, episode and step counts, size (MB) and ``srlfd`` metadata (``srlfd demos
    info``)."""
    import minari

    if not (_dataset_dir(did) / "data").is_dir():
        raise SrlfdError(_missing_message(did))
    ds = minari.load_dataset(did)
    meta = ds.storage.metadata
    return {
        "id": did,
        "episodes": ds.total_episodes,
        "steps": ds.total_steps,
        "dataset_size_mb": meta.get("dataset_size"),
        **meta.get("srlfd", {}),
    }
