"""Which demonstrations make SRLfD's φ keep the joint velocities? One oracle per call, then one report.

``python -m benchmarks.demo_oracles --oracle sac [--experiment reacher-noisy]`` generates the Reacher
demonstrations of that oracle (K = 16, 238 + 60 paths per task, the zoo's goals and start seeds; ``srlfd demos
reacher --oracle sac`` writes them under their own id, ``srlfd/{experiment}-k16-sac-train-v0``, in
``$MINARI_DATASETS_PATH``), fits SRLfD at state size ``--state-dim`` for ``--steps`` optimisation steps (the zoo
config, its cosine schedule spread over the run) and measures the exported encoder's read-outs of the arm **on
the same frames for every oracle**: the zoo's own dataset (the analytic oracle's, ``srlfd/{experiment}-k16-train-v0``),
and on its own demonstrations beside the shipped PCA of the same size. ``--sac-seeds N`` then trains SAC on that
encoder (the zoo budget's SAC: 20 000 steps, or ``--sac-timesteps``; seeds 0 … N−1), so the read-outs can be set
against transfer. ``--method ae`` (or ``vae``) runs the same study for that representation (its zoo config,
fitted on the oracle's frames alone), so its length can be set against SRLfD's. Each step is skipped when its
output exists, so calls accumulate; results go to
``results/demo-oracles/{experiment}-{oracle}-s{S}-{steps}.json`` (``…-{steps}-ae.json`` for ``--method ae``; SAC
summaries under
``results/demo-oracles/sac/{experiment}-{oracle}-s{S}-{steps}/``, ``…-sac40k/`` for 40 000 SAC steps; the fitted
encoder itself, ~0.3 MB, and its fit's curves under ``results/demo-oracles/encoders/{result stem}/``, so the SAC
runs and ``--ship`` do not depend on ``runs/`` surviving) and ``--report`` prints the tables of every committed result (``docs/notes/reacher-pretraining.md`` shows them).
``--ship`` puts a study's encoder in the zoo in place of the shipped one of its name (weights, card, SAC
summaries, curves; the old entry's runs move to ``results/archive/``), once the zoo entry's recipe
(``srlfd.budgets.REACHER_PRETRAIN_ENTRIES``, else ``REACHER_PRETRAIN``) is the study's (oracle, length, config)
and the study has the shipped entry's SAC seeds.

Not part of ``python -m benchmarks`` (no ``bench_`` prefix): one oracle costs ~4–6 min of demonstrations; on one
thread of an Intel Xeon with AMX-BF16 (bf16 autocast), two processes side by side, an SRLfD-48 fit takes ~0.3–0.5 s
per step (6 000 steps ≈ 33–52 min; ~1 s per step in fp32 on a 2-core AMD EPYC) and a SAC seed 5–8 min at the
zoo's 20 000 steps, 12–20 min at 40 000.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
from dataclasses import replace
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np
import yaml

from srlfd import claims
from srlfd.budgets import REACHER_BUDGETS, REACHER_PRETRAIN, ReacherPretrain, reacher_pretrain, steps_tag
from srlfd.demos import PAPER_PATHS, PAPER_TASKS, dataset_id
from srlfd.registry import card_text, config_differences
from srlfd.reproduce.reacher import (
    MIN_SEEDS_FOR_INTERVALS,
    execute_jobs,
    format_cell,
    load_results,
    plot_curves,
    portable_card,
    sac_job,
    write_fit_curves,
)
from srlfd.reproduce.reacher_cli import folder_tag
from srlfd.runs import resume_args
from srlfd.stats import bootstrap_diff

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "results" / "demo-oracles"
ZOO_SAC_STEPS = REACHER_BUDGETS["zoo"].timesteps
"""The zoo budget's SAC length: a study's SAC runs default to it."""

EXPERIMENTS = ("reacher", "reacher-noisy")
STEPS_PER_EPOCH = 250  # the zoo configs' data.steps_per_epoch


class Recipe(NamedTuple):
    """One ``--recipe``: what it is, the ``srlfd fit`` overrides it adds to the zoo config, the training
    demonstrations' paths per task (the paper's 238 unless the recipe changes the data), the number of tasks K
    (goals, the paper's 16 unless the recipe changes them), the methods whose config takes its overrides (every
    method unless it names some: ``beta`` is the VAE's alone) and the oracles of more demonstrations of the same
    goals whose tasks follow the study oracle's (``data.extra_datasets``; their heads come after its heads)."""

    about: str
    overrides: tuple[str, ...]
    train_paths: int = PAPER_PATHS[0]
    methods: tuple[str, ...] = ()
    tasks: int = PAPER_TASKS
    extra_oracles: tuple[str, ...] = ()


RECIPES: dict[str, Recipe] = {
    "zoo": Recipe("the zoo config", ()),
    "ema": Recipe(
        "the zoo config plus an exponential moving average of the weights (decay 0.99, a ~100-step horizon; "
        "Lightning's EMAWeightAveraging), which is what is validated, checkpointed and exported",
        (
            "--trainer.callbacks+=lightning.pytorch.callbacks.EMAWeightAveraging",
            "--trainer.callbacks.decay=0.99",
        ),
    ),
    "shift3": Recipe(
        "the zoo config plus random-shift augmentation of the training frames (each transition moved by up to "
        "±3 px in y and x, edges repeated, both frames of a pair alike; DrQ's ±4 px of 84 scaled to 64)",
        ("--data.init_args.shift=3",),
    ),
    "wd0.5": Recipe(
        "the zoo config with decoupled weight decay 0.5 on φ and the heads (AdamW; over the 6 000-step cosine "
        "the decay alone would shrink the weights to exp(−1.5) ≈ 0.22 of their size)",
        ("--model.init_args.weight_decay=0.5",),
    ),
    "shift3-seed1": Recipe(
        "shift3 from seed 1 (the clean images' seed-0 fit of shift3 died in its first 250 steps: every ReLU of φ "
        "off, a constant state, val/loss stuck at the mean action's 0.824)",
        ("--data.init_args.shift=3", "--seed_everything=1"),
    ),
    "seed1": Recipe(
        "the zoo config from seed 1 instead of 0 (φ's and the heads' initialisation and the batches' order; the "
        "same demonstrations): how far a fit's read-outs move with its seed alone",
        ("--seed_everything=1", "--data.init_args.seed=1"),
    ),
    "warmup": Recipe(
        "the zoo config with lr2e-3-warmup's linear warm-up over the first 5 % of the steps before the zoo's 1e-3 "
        "cosine (mixsac's schedule on one oracle's demonstrations): the SAC oracle's seed-1 fit of the zoo "
        "config died in its first 250 steps",
        ("--model.init_args.lr_schedule=warmup-cosine",),
    ),
    "warmup-seed1": Recipe(
        "warmup from seed 1 (φ's and the heads' initialisation and the batches' order; the same demonstrations)",
        ("--model.init_args.lr_schedule=warmup-cosine", "--seed_everything=1", "--data.init_args.seed=1"),
    ),
    "lr3e-4": Recipe(
        "the zoo config with φ's and the heads' peak learning rate 3e-4 instead of 1e-3 (the same cosine decay "
        "over the fit): between the paper's 1e-4 and the zoo's rate",
        ("--model.init_args.lr_encoder=0.0003", "--model.init_args.lr_heads=0.0003"),
    ),
    "lr2e-3": Recipe(
        "the zoo config with φ's and the heads' peak learning rate 2e-3 instead of 1e-3 (the same cosine decay "
        "over the fit): the other side of the zoo's rate, since 3e-4 slowed the imitation and the velocities alike",
        ("--model.init_args.lr_encoder=0.002", "--model.init_args.lr_heads=0.002"),
    ),
    "lr2e-3-warmup": Recipe(
        "lr2e-3 with a linear warm-up over the first 5 % of the steps (from 1 % of the peak; then the cosine): "
        "lr2e-3 alone killed φ in its first 250 steps",
        (
            "--model.init_args.lr_encoder=0.002",
            "--model.init_args.lr_heads=0.002",
            "--model.init_args.lr_schedule=warmup-cosine",
        ),
    ),
    "lr4e-3-warmup": Recipe(
        "lr2e-3-warmup at twice the peak, 4e-3 (the same warm-up and cosine): whether the gain of 2e-3 over 1e-3 "
        "goes on",
        (
            "--model.init_args.lr_encoder=0.004",
            "--model.init_args.lr_heads=0.004",
            "--model.init_args.lr_schedule=warmup-cosine",
        ),
    ),
    "paths2x": Recipe(
        "the zoo config on twice the paper's training demonstrations (476 paths per task instead of 238: the "
        "zoo's 238 plus 238 more of the same oracle and goals, from other starts; the validation split unchanged)",
        (),
        train_paths=2 * PAPER_PATHS[0],
    ),
    "fp32": Recipe(
        "the zoo config in full float32 instead of bf16 autocast where the CPU runs bf16 natively: the state's "
        "velocity is the small difference of two frames' codes, and bf16 keeps ~3 significant digits of each",
        ("--trainer.precision=32-true",),
    ),
    "tasks32": Recipe(
        "SRLfD's zoo config on 32 tasks (goals) instead of the paper's 16, 238 paths each, with 32 instead of 64 "
        "transitions per task per step (the same 1 024 per step, the paper's rule that a step's batch does not "
        "grow with K): the bang-bang oracle needs the velocity near each goal's switching surface, and twice "
        "the goals put twice as many of them in the arm's space",
        (
            f"--model.init_args.tasks={2 * PAPER_TASKS}",
            f"--data.init_args.tasks={2 * PAPER_TASKS}",
            "--data.init_args.batch_per_task=32",
        ),
        methods=("srlfd",),
        tasks=2 * PAPER_TASKS,
    ),
    "mixsac": Recipe(
        "SRLfD's zoo config on the study oracle's demonstrations of the paper's 16 goals plus the SAC oracle's of "
        "the same goals, 32 heads (the SAC ones 16–31), 32 transitions per task per step (the same 1 024 per step "
        "as tasks32), and lr2e-3-warmup's warm-up before the zoo's 1e-3 cosine (without it the noisy images' "
        "seed-0 fit died in its first 250 steps): the SAC oracle's unsaturated actions make φ keep the speed, "
        "the analytic oracle's keep the frames and the state the zoo's SAC transfers best from",
        (
            f"--model.init_args.tasks={2 * PAPER_TASKS}",
            f"--data.init_args.tasks={2 * PAPER_TASKS}",
            "--data.init_args.batch_per_task=32",
            "--model.init_args.lr_schedule=warmup-cosine",
        ),
        methods=("srlfd",),
        extra_oracles=("sac",),
    ),
    "mixsac-seed1": Recipe(
        "mixsac from seed 1 (φ's and the heads' initialisation and the batches' order; the same demonstrations): "
        "how far the noisy SRLfD-48 entry's KNN-MSE moves with its fit's seed",
        (
            f"--model.init_args.tasks={2 * PAPER_TASKS}",
            f"--data.init_args.tasks={2 * PAPER_TASKS}",
            "--data.init_args.batch_per_task=32",
            "--model.init_args.lr_schedule=warmup-cosine",
            "--seed_everything=1",
            "--data.init_args.seed=1",
        ),
        methods=("srlfd",),
        extra_oracles=("sac",),
    ),
    "beta0.1": Recipe(
        "the VAE's zoo config with the KL term weighted 0.1 instead of 1 (a β-VAE with β < 1): at β = 1 the "
        "fitted posterior carries ~3 nats per frame, too few to place the elbow, and a smaller β lets it carry more",
        ("--model.init_args.beta=0.1",),
        methods=("vae",),
    ),
    "beta0.01": Recipe(
        "beta0.1 with the KL term weighted 0.01: nearer the plain autoencoder, which the zoo also ships",
        ("--model.init_args.beta=0.01",),
        methods=("vae",),
    ),
}
"""``--recipe`` name → :class:`Recipe`."""

METHODS = tuple(REACHER_PRETRAIN)
"""The methods a study can fit: those the zoo trains by gradient steps (PCA and the random network have none)."""


def zoo_results(timesteps: int = ZOO_SAC_STEPS) -> Path:
    """The SAC summaries of the shipped zoo at ``timesteps`` (``srlfd reproduce reacher --budget zoo
    [--timesteps N]``'s default results folder), for the shipped rows."""
    return ROOT / "results" / f"reacher-{folder_tag('zoo', timesteps)}"


def slug(oracle: str) -> str:
    """``analytic:0.8`` → ``analytic-0.8`` (a folder name)."""
    return oracle.replace(":", "-").replace("/", "-")


def _zoo_name(method: str, experiment: str, state_dim: int) -> str:
    return f"{method}-{experiment}-s{state_dim}"


def _sac_suffix(timesteps: int) -> str:
    return "" if timesteps == ZOO_SAC_STEPS else f"-sac{steps_tag(timesteps)}"


def _recipe(r: dict[str, Any]) -> str:
    return r.get("recipe", "zoo")


def _method(r: dict[str, Any]) -> str:
    return r.get("method", "srlfd")  # results written before --method are SRLfD's


class Study(NamedTuple):
    """One study: ``method`` fitted at state size ``state_dim`` for ``steps`` optimisation steps with ``recipe``
    on ``oracle``'s demonstrations of ``experiment``. Every file of the study is named from these six fields, so
    studies that differ in any of them never share one."""

    experiment: str
    oracle: str
    state_dim: int
    steps: int
    recipe: str = "zoo"
    method: str = "srlfd"

    @classmethod
    def of(cls, r: dict[str, Any]) -> Study:
        """The study that wrote result ``r`` (results from before ``--recipe`` / ``--method``: the zoo's SRLfD)."""
        return cls(r["experiment"], r["oracle"], r["state_dim"], r["steps"], _recipe(r), _method(r))

    @property
    def suffix(self) -> str:
        """The file-name tail of a study that is not SRLfD's (``-ae``) or not the zoo recipe's (``-ema``)."""
        return ("" if self.method == "srlfd" else f"-{self.method}") + (
            "" if self.recipe == "zoo" else f"-{self.recipe}"
        )

    @property
    def entry(self) -> ReacherPretrain | None:
        """The recipe of the zoo entry this study would replace (:func:`srlfd.budgets.reacher_pretrain`)."""
        return reacher_pretrain(self.method, self.experiment, self.state_dim)

    @property
    def shippable(self) -> bool:
        """Whether :func:`ship` may promote it as far as its name says: the zoo entry's oracle and length (the
        rest of its recipe is checked on the fit's recorded config, :func:`ship`)."""
        entry = self.entry
        return entry is not None and (entry.oracle, entry.steps) == (self.oracle, self.steps)

    @property
    def name(self) -> str:
        """The zoo name of the encoder it fits (``srlfd-reacher-s48``)."""
        return _zoo_name(self.method, self.experiment, self.state_dim)

    @property
    def tag(self) -> str:
        """Its runs' tag below ``{out}/{oracle}/``: the fit logs to ``pretrain-{tag}``, exports to
        ``registry-{tag}``, SAC runs go to ``transfer-{tag}``."""
        return f"{self.experiment}-s{self.state_dim}-{self.steps}{self.suffix}"

    @property
    def result(self) -> Path:
        """Its committed result file, ``results/demo-oracles/{experiment}-{oracle}-s{S}-{steps}{suffix}.json``."""
        return (
            RESULTS
            / f"{self.experiment}-{slug(self.oracle)}-s{self.state_dim}-{self.steps}{self.suffix}.json"
        )

    @property
    def kept(self) -> Path:
        """The committed copy of its encoder: ``results/demo-oracles/encoders/{result stem}/`` holds the weights
        and card (a registry folder, ~0.3 MB) and the fit's curves (``pretrain.csv``). The study's SAC summaries
        are runs of this very encoder (by sha256) and ``--ship`` puts it in the zoo, so neither needs the
        ``runs/`` folder the fit wrote to."""
        return RESULTS / "encoders" / self.result.stem

    def sac_results(self, timesteps: int = ZOO_SAC_STEPS) -> Path:
        """Where its SAC summaries of ``timesteps`` SAC steps go (a folder of its own per length, ``-sac40k``
        beyond the zoo's): ``{experiment}/{encoder}/seed{N}.json`` below it, the layout
        :func:`srlfd.reproduce.reacher.load_results` reads."""
        return RESULTS / "sac" / f"{self.result.stem}{_sac_suffix(timesteps)}"

    def sac_folders(self) -> list[Path]:
        """Its SAC results folders of every length that exists (the zoo's first, then ``-sac40k`` etc.)."""
        base = self.sac_results()
        return [f for f in [base, *sorted(base.parent.glob(f"{base.name}-sac[0-9]*"))] if f.is_dir()]

    def folder(self, out: Path) -> Path:
        """Its oracle's folder below ``out`` (the runs of every study of that oracle)."""
        return out / slug(self.oracle)

    def registry(self, out: Path) -> Path:
        """The registry folder its fit exports to, or the committed copy (:attr:`kept`) when ``runs/`` lost the
        export (a fresh clone, another machine)."""
        registry = self.folder(out) / f"registry-{self.tag}"
        if not (registry / f"{self.name}.json").is_file() and (self.kept / f"{self.name}.json").is_file():
            return self.kept
        return registry

    def fit_run(self, out: Path) -> Path | None:
        """The TensorBoard run folder of its fit (the last version), ``None`` when ``runs/`` has none."""
        logs = (
            self.folder(out) / f"pretrain-{self.tag}" / self.experiment / f"{self.method}-s{self.state_dim}"
        )
        runs = sorted(logs.glob("seed*"))
        return runs[-1] if runs else None

    @property
    def command(self) -> str:
        """The command that runs it."""
        return (
            f"python -m benchmarks.demo_oracles --oracle {self.oracle} --experiment {self.experiment} "
            f"--steps {self.steps} --state-dim {self.state_dim}"
            + (f" --method {self.method}" if self.method != "srlfd" else "")
            + (f" --recipe {self.recipe}" if self.recipe != "zoo" else "")
        )


def common_dataset(experiment: str) -> str:
    """The zoo's training dataset of ``experiment`` (analytic oracle): the frames every encoder is measured on."""
    return own_dataset(experiment, "analytic")


def own_dataset(
    experiment: str, oracle: str, train_paths: int = PAPER_PATHS[0], tasks: int = PAPER_TASKS
) -> str:
    """The training id of ``oracle``'s demonstrations of ``tasks`` goals with ``train_paths`` paths per task (the
    paper's 16 × 238 and the analytic oracle: the common one)."""
    return dataset_id(experiment, tasks, "train", train_paths, PAPER_PATHS[1], oracle)


def _env(**extra: str) -> dict[str, str]:
    return {**os.environ, "OMP_NUM_THREADS": os.environ.get("OMP_NUM_THREADS", "1"), **extra}


def _run(cmd: list[str], env: dict[str, str]) -> None:
    """Run one step of a study; a failed step stops the study with one line (the step printed its own error)."""
    print("+", " ".join(cmd), flush=True)
    rc = subprocess.run(cmd, env=env, cwd=ROOT).returncode
    if rc:
        raise SystemExit(f"demo_oracles: the step above exited {rc}; its error is printed above")


def _pca_on_own_frames(
    experiment: str, oracle: str, state_dim: int, dataset: str | None = None
) -> dict[str, Any]:
    """The shipped PCA of the same size (fitted on the zoo's frames) measured on the study's own frames
    (``dataset``, default this oracle's demonstrations of the paper's size), so the own-frame read-outs have a
    reference too."""
    from srlfd.quality import quality_on_dataset
    from srlfd.registry import load_encoder

    pca = load_encoder(_zoo_name("pca", experiment, state_dim))
    return quality_on_dataset(pca, dataset or own_dataset(experiment, oracle))


def keep_encoder(s: Study, out: Path) -> Path | None:
    """Copy study ``s``'s exported encoder and its fit's curves from ``out`` to :attr:`Study.kept` (once; an
    existing copy is kept). Returns the copy, or ``None`` when neither exists."""
    if (s.kept / f"{s.name}.json").is_file():
        return s.kept
    registry = s.registry(out)
    if not all((registry / f"{s.name}{suffix}").is_file() for suffix in (".safetensors", ".json")):
        return None
    s.kept.mkdir(parents=True, exist_ok=True)
    _copy_encoder(registry, s.kept, s.name)
    fit_run = s.fit_run(out)
    if fit_run is not None:
        write_fit_curves(fit_run, s.kept / "pretrain.csv")
    return s.kept


def _copy_encoder(src: Path, dest: Path, name: str, root: Path = ROOT) -> None:
    """Copy encoder ``name``'s weights and card from registry folder ``src`` to ``dest``; the copied card's paths
    are made relative to checkout ``root`` (:func:`portable_card`), so a committed card names no folder of this
    machine."""
    shutil.copy2(src / f"{name}.safetensors", dest / f"{name}.safetensors")
    card = json.loads((src / f"{name}.json").read_text())
    (dest / f"{name}.json").write_text(card_text(portable_card(card, root)))


SPREAD = "common_near_twin_spread"
"""Result key: :func:`benchmarks.state_geometry.near_twin_spread` of the encoder on the zoo's frames."""


def _spread_on(encoder: Any, val: dict[str, Any]) -> float:
    """The near-twin spread of ``encoder`` on validation pairs ``val`` (``dataset_quality_data``'s second item)."""
    from benchmarks.state_geometry import near_twin_spread
    from srlfd.quality import encode_states

    z = encode_states(encoder, val["prev"], val["obs"])
    return near_twin_spread(z, val["prev_state"].numpy(), val["state"].numpy())


def _common_spread(encoder: Any, experiment: str) -> float:
    """The near-twin spread of ``encoder`` on the zoo's validation frames (the 10 000 pairs of the cards and of
    ``python -m benchmarks.state_geometry``, whose column it matches)."""
    from srlfd.quality import dataset_quality_data

    return _spread_on(
        encoder, dataset_quality_data(common_dataset(experiment), encoder.obs_shape, max_fit=2_000)[1]
    )


def _shipped_spread(name: str, experiment: str) -> float | None:
    """A shipped encoder's near-twin spread from the committed ``results/state-geometry/{experiment}.json``."""
    from benchmarks.state_geometry import RESULTS as GEOMETRY

    path = GEOMETRY / f"{experiment}.json"
    rows = json.loads(path.read_text())["rows"] if path.is_file() else []
    return next((r.get("near_twin_spread") for r in rows if r["encoder"] == name), None)


def study(s: Study, out: Path) -> dict[str, Any]:
    """Demonstrations → fit of ``s.method`` (its zoo config plus :data:`RECIPES` ``[s.recipe]``) → read-outs, for
    one study whose runs go below ``out``; returns (and writes) its result file."""
    from srlfd.quality import dataset_quality_data, representation_quality
    from srlfd.registry import load_encoder

    if s.steps % STEPS_PER_EPOCH:
        raise SystemExit(f"--steps must be a multiple of {STEPS_PER_EPOCH} (one validation per epoch)")
    if s.recipe not in RECIPES:
        raise SystemExit(f"unknown recipe {s.recipe!r}: use one of {', '.join(RECIPES)}")
    if s.method not in METHODS:
        raise SystemExit(f"unknown method {s.method!r}: a study fits one of {', '.join(METHODS)}")
    if (only := RECIPES[s.recipe].methods) and s.method not in only:
        raise SystemExit(
            f"--recipe {s.recipe} is for --method {' or '.join(only)} only (it overrides what {s.method}'s "
            "config does not have)"
        )
    registry = s.registry(out)
    if s.result.is_file():  # committed: nothing to do but fill in a spread measured after it was written
        result = json.loads(s.result.read_text())
        if SPREAD not in result and (registry / f"{s.name}.json").is_file():
            result[SPREAD] = _common_spread(load_encoder(s.name, registry=registry), s.experiment)
            s.result.write_text(json.dumps(result, indent=2) + "\n")
        keep_encoder(s, out)  # results from before the copy
        return result
    recipe = RECIPES[s.recipe]
    train_paths, tasks = recipe.train_paths, recipe.tasks
    dataset = own_dataset(s.experiment, s.oracle, train_paths, tasks)
    extra = [own_dataset(s.experiment, o, train_paths, tasks) for o in recipe.extra_oracles]
    for oracle in (s.oracle, *recipe.extra_oracles):
        _run(
            [sys.executable, "-m", "srlfd.cli", "demos", "reacher", "--experiment", s.experiment, "--oracle",
             oracle, "--tasks", str(tasks), "--train-paths", str(train_paths), "--val-paths", str(PAPER_PATHS[1]),
             "--no-progress"],
            _env(),
        )  # fmt: skip
    data_args = [f"--data.init_args.dataset={dataset}"] + (
        [f"--data.init_args.extra_datasets={json.dumps(extra)}"] if extra else []
    )
    if not (registry / f"{s.name}.json").is_file():
        lock = s.folder(out) / f"pretrain-{s.tag}.claim"  # the same study started twice fits once
        if (holder := claims.claim(lock)) is not None:
            raise SystemExit(
                f"this study's fit runs in another invocation ({holder}); rerun when it has ended"
            )
        logs = (s.folder(out) / f"pretrain-{s.tag}").resolve()
        try:
            _run(
                [sys.executable, "-m", "srlfd.cli", "fit", "--config", f"configs/reacher/{s.name}.yaml",
                 *data_args, f"--trainer.max_epochs={s.steps // STEPS_PER_EPOCH}",
                 f"--trainer.logger.init_args.save_dir={logs}", *recipe.overrides,
                 *resume_args(logs)],  # an interrupted fit continues from its last.ckpt
                _env(SRLFD_REGISTRY=str(registry)),
            )  # fmt: skip
        finally:
            claims.release(lock)
    encoder = load_encoder(s.name, registry=registry)
    common = dataset_quality_data(common_dataset(s.experiment), encoder.obs_shape)  # loaded once for both
    result = {
        "experiment": s.experiment,
        "method": s.method,
        "oracle": s.oracle,
        "state_dim": s.state_dim,
        "steps": s.steps,
        "recipe": s.recipe,
        "fit_wall_s": encoder.card.get("fit_wall_s"),
        "val_loss": encoder.card.get("metrics", {}).get("val/loss"),
        "own_dataset_quality": encoder.card.get("quality", {}),
        "common_dataset": common_dataset(s.experiment),
        "common_quality": representation_quality(encoder, *common),
        SPREAD: _spread_on(encoder, common[1]),
        "own_dataset": dataset,
        **({"extra_datasets": extra} if extra else {}),
        "pca_own_dataset_quality": _pca_on_own_frames(s.experiment, s.oracle, s.state_dim, dataset),
        "command": s.command,
    }
    RESULTS.mkdir(parents=True, exist_ok=True)
    s.result.write_text(json.dumps(result, indent=2) + "\n")
    keep_encoder(s, out)
    return result


def checkpoint_quality(checkpoint: Path, experiment: str) -> dict[str, Any]:
    """KNN-MSE (total and per target) and near-twin spread of the encoder in a fit's Lightning ``checkpoint``
    (e.g. the ``best.ckpt`` of a fit still running, or of one stopped early) on the zoo's frames of
    ``experiment``, the frames a study's ``common_quality`` is measured on; with the checkpoint's step."""
    from srlfd.callbacks import load_checkpoint_module_and_step
    from srlfd.quality import dataset_quality_data, representation_quality

    module, step = load_checkpoint_module_and_step(checkpoint)
    encoder = module.encoder().eval()
    common = dataset_quality_data(common_dataset(experiment))
    q = representation_quality(encoder, *common)
    return {
        "checkpoint": str(checkpoint),
        "step": step,
        "common_dataset": common_dataset(experiment),
        "knn_mse": q["knn_mse"],
        "knn_mse_per_target": q["knn_mse_per_target"],
        SPREAD: _spread_on(encoder, common[1]),
    }


def transfer(s: Study, out: Path, seeds: int, jobs: int = 1, timesteps: int = ZOO_SAC_STEPS) -> Path:
    """SAC on study ``s``'s encoder at the zoo budget's settings but ``timesteps`` steps, seeds ``0 … seeds−1``,
    ``jobs`` at a time (one thread each); a seed whose summary is committed is skipped (the reproduction's own
    jobs: :func:`srlfd.reproduce.reacher.sac_job`). Returns the results folder."""
    registry = s.registry(out)
    results = s.sac_results(timesteps)
    runs = s.folder(out) / f"transfer-{s.tag}{_sac_suffix(timesteps)}"
    budget = replace(REACHER_BUDGETS["zoo"], timesteps=timesteps)
    sac_jobs = [
        sac_job(budget, runs, results, s.experiment, s.method, s.state_dim, seed, None, registry)
        for seed in range(seeds)
    ]
    if any(not j.skip for j in sac_jobs) and not (registry / f"{s.name}.json").is_file():
        raise SystemExit(
            f"the encoder of this study is not in {registry} (its fit is not committed): delete {s.result} "
            "and rerun to fit it again"
        )
    errors = execute_jobs(sac_jobs, jobs, registry, runs)
    if errors:
        raise SystemExit("\n".join(errors))
    return results


def _seeds(folder: Path) -> set[str]:
    return {f.stem for f in folder.glob("seed*.json")} if folder.is_dir() else set()


def _zoo_length(folder: str) -> int | None:
    """The SAC length of a zoo results folder's name (:func:`zoo_results`' inverse); ``None`` for other names."""
    tag = folder.removeprefix("reacher-zoo").removeprefix("-")
    for length in (ZOO_SAC_STEPS, int(tag[:-1]) * 1000 if tag[:-1].isdigit() and tag.endswith("k") else 0):
        if length and zoo_results(length).name == folder:
            return length
    if tag.endswith("steps") and tag.removesuffix("steps").isdigit():
        return int(tag.removesuffix("steps"))
    return None


NOT_SHIPPABLE = (
    "--ship promotes a study fitted as its zoo entry's recipe says (srlfd.budgets.REACHER_PRETRAIN_ENTRIES, else "
    "REACHER_PRETRAIN): its oracle (--oracle), length (--steps) and config (--recipe); set the entry's recipe "
    "there and run `python -m srlfd.configs.reacher.generate` first"
)
"""Why a study is refused by :func:`ship` (see :attr:`Study.shippable`)."""


def ship(s: Study, out: Path, root: Path = ROOT) -> Path:
    """Promote study ``s`` into the zoo, in place of the shipped entry of its name, when it was fitted as that
    entry's recipe says.

    Copies the study's exported encoder (weights and card) into ``{root}/checkpoints/``, its SAC summaries into
    the zoo's results folders of the same SAC length (``results/reacher-zoo``, ``…-zoo-40k``) and its fit curves
    to ``results/reacher-zoo/pretrain/{name}.csv``; the shipped entry's runs in every ``results/*`` folder (and
    its curves) move to ``results/archive/{name}-{old steps}-steps/`` with a README that says how to get the old
    weights back from git. Where the entry's config measures its card on the zoo's frames
    (``ExportEncoder.quality_dataset``), the shipped card's ``quality`` is the study's read-outs on them
    (``common_quality``). Refuses (one line, nothing changed) when the study's oracle or length is not the entry's
    (``srlfd.budgets.REACHER_PRETRAIN_ENTRIES``: set it and regenerate the configs first), when the fit's recorded
    config differs from ``configs/reacher/{name}.yaml``, when the study has fewer SAC seeds than the shipped entry
    at a length the zoo reports, or when that archive folder exists. Returns the archive folder; then run
    ``python tools/update_docs.py`` to rebuild the cards' transfer fields, tables and figures."""
    experiment, state_dim, steps, method, name = s.experiment, s.state_dim, s.steps, s.method, s.name
    entry = s.entry
    if entry is None or (entry.oracle, entry.steps) != (s.oracle, steps):
        said = (
            "no recipe"
            if entry is None
            else f"{entry.steps} steps on the {entry.oracle} oracle's demonstrations"
        )
        raise SystemExit(
            f"the zoo trains {name} for {said}, the study {steps} on the {s.oracle} oracle's: set "
            f"srlfd.budgets.REACHER_PRETRAIN_ENTRIES[({method!r}, {experiment!r}, {state_dim})] to its recipe and "
            "run `python -m srlfd.configs.reacher.generate` first"
        )
    registry = s.registry(out)
    card_path = registry / f"{name}.json"
    if not card_path.is_file():
        raise SystemExit(f"the study's encoder is not in {registry}: run the study first")
    card = json.loads(card_path.read_text())
    config_path = root / "configs" / "reacher" / f"{name}.yaml"
    config = yaml.safe_load(config_path.read_text())
    differ = config_differences(card, config)
    if differ:
        said = "; ".join(f"{k}: {ran!r}, the config {want!r}" for k, (ran, want) in sorted(differ.items()))
        raise SystemExit(
            f"the study's fit is not {config_path.relative_to(root)} ({said}): set the entry's recipe in "
            "srlfd.budgets.REACHER_PRETRAIN_ENTRIES and run `python -m srlfd.configs.reacher.generate` first"
        )
    checkpoints = root / "checkpoints"
    old_path = checkpoints / f"{name}.json"
    old_card = json.loads(old_path.read_text()) if old_path.is_file() else {}
    old_steps = old_card.get("global_step")
    if old_steps == steps and old_card.get("sha256") == card.get("sha256"):
        raise SystemExit(f"{name} is already this study's encoder")
    results_root = root / "results"
    moves: list[tuple[Path, Path]] = []  # (shipped study runs, zoo folder)
    for sac_folder in sorted(results_root.glob("reacher-zoo*")):
        shipped = sac_folder / experiment / name
        if not _seeds(shipped):
            continue
        length = _zoo_length(sac_folder.name)
        if length is None:  # not a zoo length's folder (e.g. the zoo on other demonstrations)
            continue
        study_runs = s.sac_results(length)
        if len(_seeds(study_runs / experiment / name)) < len(_seeds(shipped)):
            raise SystemExit(
                f"the zoo has {len(_seeds(shipped))} SAC seeds of {name} at {length} steps, the study "
                f"{len(_seeds(study_runs / experiment / name))}: run `{s.command} --sac-seeds "
                f"{len(_seeds(shipped))} --sac-timesteps {length}` first"
            )
        moves.append((study_runs / experiment / name, shipped))
    archive = results_root / "archive" / f"{name}-{old_steps}-steps"
    if archive.exists():
        raise SystemExit(f"{archive} exists (an earlier ship?): move it away first, nothing was changed")
    for old in sorted(results_root.glob(f"*/{experiment}/{name}")):
        if old.parts[-3] in ("archive", "demo-oracles"):
            continue
        dest = archive / old.relative_to(results_root)
        dest.parent.mkdir(parents=True, exist_ok=True)
        shutil.move(old, dest)
    curves = results_root / "reacher-zoo" / "pretrain" / f"{name}.csv"
    if curves.is_file():
        (archive / "reacher-zoo" / "pretrain").mkdir(parents=True, exist_ok=True)
        shutil.move(curves, archive / "reacher-zoo" / "pretrain" / curves.name)
    for study_runs, zoo in moves:
        shutil.copytree(study_runs, zoo)
    fit_run = s.fit_run(out)
    kept_curves = s.kept / "pretrain.csv"
    if fit_run is not None:
        write_fit_curves(fit_run, curves)
    elif kept_curves.is_file():  # runs/ is gone: the committed copy of the fit's curves
        shutil.copy2(kept_curves, curves)
    _copy_encoder(registry, checkpoints, name, root)
    export = next(
        (
            c["init_args"]
            for c in config["trainer"]["callbacks"]
            if c["class_path"].endswith(".ExportEncoder")
        ),
        {},
    )
    if (quality_dataset := export.get("quality_dataset")) is not None:
        result = json.loads(s.result.read_text())
        if result["common_dataset"] != quality_dataset:
            raise SystemExit(
                f"the study measured {result['common_dataset']}, the entry's card {quality_dataset}"
            )
        shipped = json.loads(old_path.read_text())
        shipped.update(quality=result["common_quality"], quality_dataset=quality_dataset)
        old_path.write_text(card_text(shipped))
    commit = subprocess.run(
        ["git", "rev-parse", "--short", "HEAD"], cwd=root, capture_output=True, text=True, check=False
    ).stdout.strip()
    archive.mkdir(parents=True, exist_ok=True)
    (archive / "README.md").write_text(
        f"# SAC summaries of the previous {name} ({old_steps} pretraining steps)\n\n"
        f"The zoo shipped `{name}` (sha256 `{str(old_card.get('sha256', '?'))[:8]}…`, val/loss "
        f"{old_card.get('metrics', {}).get('val/loss', '?')}, KNN-MSE "
        f"{old_card.get('quality', {}).get('knn_mse', '?')}) until it was replaced by the {steps}-step fit "
        f"(`python -m benchmarks.demo_oracles --ship --experiment {experiment} --steps {steps} --state-dim "
        f"{state_dim}"
        + (f" --method {method}" if method != "srlfd" else "")
        + (f" --oracle {s.oracle}" if s.oracle != "analytic" else "")
        + (f" --recipe {s.recipe}" if s.recipe != "zoo" else "")
        + "`). Its runs are kept here in "
        "the folders they had under `results/`, so those folders' reports only hold runs of the shipped "
        f"encoders. The old weights: `git show {commit or 'HEAD~1'}:checkpoints/{name}.safetensors` (and "
        "`.json`). Nothing reads this folder.\n"
    )
    return archive


#: read-outs in the report: (header, quality key, targets summed; None = the key itself)
COLUMNS = (
    ("KNN-MSE", "knn_mse", None),
    ("KNN-MSE θ1 (cos+sin)", "knn_mse_per_target", ("cos_theta1", "sin_theta1")),
    ("KNN-MSE θ2 (cos+sin)", "knn_mse_per_target", ("cos_theta2", "sin_theta2")),
    ("KNN-MSE θ̇1", "knn_mse_per_target", ("dtheta1",)),
    ("KNN-MSE θ̇2", "knn_mse_per_target", ("dtheta2",)),
    ("KNN R² θ̇1", "knn_probe_r2_per_target", ("dtheta1",)),
    ("KNN R² θ̇2", "knn_probe_r2_per_target", ("dtheta2",)),
)


def _cells(q: dict[str, Any]) -> list[str]:
    return [
        f"{q[key] if targets is None else sum(q[key][t] for t in targets):.3f}" for _, key, targets in COLUMNS
    ]


def _row(cells: list[str]) -> str:
    return "| " + " | ".join(cells) + " |"


def _num(v: float | None) -> str:
    return f"{v:.3f}" if v is not None else "—"


def _shipped_methods(rs: list[dict[str, Any]], size: int) -> list[str]:
    """The shipped encoders a study table sets beside its results of state size ``size``: SRLfD, PCA, and the
    method of each study of that size."""
    return list(dict.fromkeys(["srlfd", "pca", *(_method(r) for r in rs if r["state_dim"] == size)]))


def _demos(r: dict[str, Any]) -> str:
    """The demonstrations cell of a result: its oracle, and its recipe when it is not the zoo's."""
    return r["oracle"] + ("" if _recipe(r) == "zoo" else f", {_recipe(r)} recipe")


def results() -> list[dict[str, Any]]:
    """Every committed result, ordered by experiment, state size, steps and oracle."""
    found = [json.loads(p.read_text()) for p in RESULTS.glob("*-s*-*.json")]
    return sorted(
        found,
        key=lambda r: (
            EXPERIMENTS.index(r["experiment"]),
            r["state_dim"],
            r["steps"],
            METHODS.index(_method(r)),
            r["oracle"],
            _recipe(r),
        ),
    )


def report() -> str:
    """Per experiment, two Markdown tables. (1) On the zoo's frames: every committed oracle result, then the
    shipped SRLfD and PCA of each size (the shipped cards' quality is measured on those frames). (2) On each
    oracle's own frames: its SRLfD beside the shipped PCA of the same size measured there."""
    from srlfd.registry import find_entry, read_card

    metrics = [h for h, _, _ in COLUMNS]
    lines: list[str] = []
    for experiment in EXPERIMENTS:
        rs = [r for r in results() if r["experiment"] == experiment]
        if not rs:
            continue
        header = ["encoder", "demonstrations", "steps", "fit wall (s)", "val/loss (own)", *metrics,
                  "near-twin spread (steps)"]  # fmt: skip
        lines += [
            f"**{experiment}**, on the frames of `{common_dataset(experiment)}` (analytic oracle, pole 0.5):"
        ]
        lines += ["", _row(header), _row(["---"] * len(header))]
        for r in rs:
            lines.append(
                _row([_zoo_name(_method(r), experiment, r["state_dim"]), _demos(r), str(r["steps"]),
                      f"{r['fit_wall_s']:.0f}", _num(r["val_loss"]), *_cells(r["common_quality"]),
                      _num(r.get(SPREAD))])
            )  # fmt: skip
        for size in sorted({r["state_dim"] for r in rs}):
            for method in _shipped_methods(rs, size):
                card = read_card(find_entry(_zoo_name(method, experiment, size)))
                lines.append(
                    _row([f"{card['name']} (shipped)", "analytic" if method == "srlfd" else "— (frames only)",
                          str(card.get("global_step", "—")), f"{card.get('fit_wall_s') or 0:.0f}",
                          _num(card.get("metrics", {}).get("val/loss")), *_cells(card["quality"]),
                          _num(_shipped_spread(card["name"], experiment))])
                )  # fmt: skip
        header = ["demonstrations (their own frames)", "steps", "encoder", *metrics]
        lines += ["", f"**{experiment}**, on each oracle's own frames (same goals and start seeds):", ""]
        lines += [_row(header), _row(["---"] * len(header))]
        for r in rs:
            for label, q in (
                (_zoo_name(_method(r), experiment, r["state_dim"]), r["own_dataset_quality"]),
                (_zoo_name("pca", experiment, r["state_dim"]) + " (shipped)", r["pca_own_dataset_quality"]),
            ):
                lines.append(_row([_demos(r), str(r["steps"]), label, *_cells(q)]))
        lines += _transfer_rows(experiment, rs)
        lines.append("")
    return "\n".join(lines)


def _per_seed(cell: Any) -> tuple[list[float], list[float]]:
    """(final success rate, mean success rate over every evaluation of the run) per seed of a result cell; the
    second is the area under the learning curve, which separates encoders that learn faster but end level."""
    seeds = sorted(cell.finals)
    return [cell.finals[k] for k in seeds], [float(np.mean(cell.curves[k][1])) for k in seeds]


def _transfer_cells(experiment: str, rs: list[dict[str, Any]]) -> tuple[list[tuple[str, str, Any]], dict]:
    """The studies' SAC cells ``(label, fit steps, cell)`` of ``experiment`` (every SAC length they were run at,
    shortest first) and the shipped SRLfD / PCA cells (and those of the studies' methods) of their sizes and
    lengths, ``{(method, size, SAC steps): (label, fit steps, cell)}`` (runs of the shipped encoder only, by
    sha256)."""
    from srlfd.registry import find_entry, read_card

    studies = []
    for r in rs:
        for folder in Study.of(r).sac_folders():
            for cell in load_results(folder):
                label = f"{_zoo_name(_method(r), experiment, r['state_dim'])} on {_demos(r)} demonstrations"
                studies.append((label, str(r["steps"]), cell))
    shipped = {}
    for size, timesteps in sorted({(c.size, c.timesteps) for _, _, c in studies}):
        folder = zoo_results(timesteps)
        zoo = {(c.experiment, c.method, c.size): c for c in load_results(folder)} if folder.is_dir() else {}
        for method in _shipped_methods(rs, size):
            card = read_card(find_entry(_zoo_name(method, experiment, size)))
            run = zoo.get((experiment, method, size))
            if run is not None and run.encoder_sha256 == {card.get("sha256")}:
                label = f"{card['name']} (shipped)"
                shipped[(method, size, timesteps)] = (label, str(card.get("global_step") or "—"), run)
    return studies, shipped


def _by_length(studies: list[tuple[str, str, Any]], shipped: dict) -> list[tuple[str, str, Any]]:
    """The studies' cells then the shipped ones, per SAC length (shortest first)."""
    return [
        row
        for t in sorted({c.timesteps for _, _, c in studies})
        for row in [
            *(s for s in studies if s[2].timesteps == t),
            *(v for k, v in shipped.items() if k[2] == t),
        ]
    ]


def plot(path: Path, state_dim: int | None = None, method: str | None = None) -> list[Path]:
    """SAC learning curves of every study with SAC runs beside the shipped SRLfD and PCA of its size (one panel
    per experiment, mean and 95 % bootstrap band over seeds), one figure per SAC length: ``path`` for the zoo's,
    ``{stem}-sac40k.png`` beside it for 40 000 steps. ``state_dim`` / ``method`` keep only the studies of that
    size / method (and the shipped encoders they are set against), so that a figure stays readable. Returns the
    files written (none if no study has SAC runs)."""
    by_length: dict[int, tuple[list[Any], list[str]]] = {}
    for experiment in EXPERIMENTS:
        rs = [
            r
            for r in results()
            if r["experiment"] == experiment
            and state_dim in (None, r["state_dim"])
            and method in (None, _method(r))
        ]
        studies, shipped = _transfer_cells(experiment, rs)
        study_cells = {id(c) for _, _, c in studies}
        for label, steps, cell in _by_length(studies, shipped):
            cells, names = by_length.setdefault(cell.timesteps, ([], []))
            cells.append(cell)
            fit = (
                f", {steps} fit steps" if id(cell) in study_cells else ""
            )  # studies of one recipe differ in it
            names.append(f"{label}{fit}, SAC {steps_tag(cell.timesteps)}")
    written = []
    for timesteps, (cells, names) in sorted(by_length.items()):
        out = path.with_name(f"{path.stem}{_sac_suffix(timesteps)}{path.suffix}")
        plot_curves(cells, out, names=names)
        written.append(out)
    return written


STOPPED = RESULTS / "stopped"
"""Fits stopped mid-run, measured at their best checkpoint (``--checkpoint``): one JSON each, with
``stopped_at_step`` and the common-frame ``knn_mse``."""


def _knn_rows(experiment: str, state_dim: int) -> list[tuple[str, float, str]]:
    """``(label, KNN-MSE on the zoo's frames, kind)`` of every SRLfD fit of ``experiment`` at ``state_dim``: the
    committed studies (kind ``analytic`` for the analytic oracle's demonstrations at any gain, else ``other``: the
    SAC oracle's) and the fits
    stopped mid-run (kind ``stopped``)."""
    rows = []
    for r in results():
        if r["experiment"] != experiment or r["state_dim"] != state_dim or _method(r) != "srlfd":
            continue
        kind = "analytic" if r["oracle"].startswith("analytic") else "other"
        rows.append((f"{_demos(r)}, {r['steps']} steps", r["common_quality"]["knn_mse"], kind))
    for path in sorted(STOPPED.glob(f"{experiment}-*-s{state_dim}-*.json")):
        r = json.loads(path.read_text())
        if r["experiment"] == experiment:
            label = f"{_demos(r)}, stopped at {r['stopped_at_step']} of {r['planned_steps']}"
            rows.append((label, r["knn_mse"], "stopped"))
    return rows


def plot_knn(path: Path, state_dim: int = 48) -> Path:
    """KNN-MSE on the zoo's frames of every SRLfD fit at ``state_dim`` (the levers measured: demonstrations,
    length, recipes, fits stopped mid-run), one panel per experiment, lowest first, with the shipped SRLfD and
    PCA of that size as vertical lines (their cards' KNN-MSE). Writes and returns ``path``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from srlfd.registry import find_entry, read_card

    panels = [(e, sorted(_knn_rows(e, state_dim), key=lambda row: -row[1])) for e in EXPERIMENTS]
    height = max(len(rows) for _, rows in panels)
    fig, axes = plt.subplots(1, len(panels), figsize=(13, 0.42 * height + 1.6), squeeze=False)
    colours = {"analytic": "tab:blue", "other": "tab:orange", "stopped": "tab:gray"}
    for ax, (experiment, rows) in zip(axes[0], panels, strict=True):
        y = np.arange(len(rows))
        ax.barh(y, [v for _, v, _ in rows], color=[colours[k] for *_, k in rows])
        ax.set_yticks(y, [label for label, _, _ in rows], fontsize=8)
        for v, yy in zip([v for _, v, _ in rows], y, strict=True):
            ax.text(v, yy, f" {v:.3f}", va="center", fontsize=7)
        for method, style in (("srlfd", "-"), ("pca", "--")):
            card = read_card(find_entry(_zoo_name(method, experiment, state_dim)))
            knn = card.get("quality", {}).get("knn_mse")
            if knn is not None:
                ax.axvline(knn, color="k", ls=style, lw=1, label=f"{card['name']} (shipped): {knn:.3f}")
        ax.set_xlim(0.8, max(v for _, v, _ in rows) * 1.08)
        ax.set_ylim(-0.6, len(rows) + 0.6)  # a free row on top for the legend of the two lines
        ax.set_title(f"{experiment}: SRLfD-{state_dim} fits", fontsize=10)
        ax.set_xlabel("KNN-MSE on the zoo's frames (lower is better)")
        ax.legend(fontsize=7, loc="upper right")
    handles = [plt.Rectangle((0, 0), 1, 1, color=c) for c in colours.values()]
    fig.legend(handles, ["the analytic oracle's demonstrations", "the SAC oracle's", "stopped mid-run (best checkpoint)"],
               loc="lower center", ncol=3, fontsize=8)  # fmt: skip
    fig.tight_layout(rect=(0, 0.05, 1, 1))
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def _fit_curves(
    experiment: str, state_dim: int, steps: int
) -> list[tuple[str, list[int], list[float], bool]]:
    """``(label, steps, validation losses, is the zoo config)`` of every committed SRLfD fit of the analytic
    oracle's demonstrations of ``experiment`` at ``state_dim`` and ``steps`` that kept its curves
    (``pretrain.csv``), labelled with its recipe, final val/loss and KNN-MSE on the zoo's frames."""
    import csv

    out = []
    for r in results():
        key = (r["experiment"], r["oracle"], r["state_dim"], r["steps"], _method(r))
        curves = Study.of(r).kept / "pretrain.csv"
        if key != (experiment, "analytic", state_dim, steps, "srlfd") or not curves.is_file():
            continue
        with curves.open() as f:
            rows = [row for row in csv.DictReader(f) if row.get("val/loss")]
        label = f"{_recipe(r)}: val/loss {r['val_loss']:.3f}, KNN-MSE {r['common_quality']['knn_mse']:.3f}"
        x = [int(row["step"]) + 1 for row in rows]  # Lightning logs the step before it, 249 for the 250th
        out.append((label, x, [float(row["val/loss"]) for row in rows], _recipe(r) == "zoo"))
    return out


def plot_fits(path: Path, state_dim: int = 48, steps: int = 6000) -> Path:
    """Validation loss against the step of every committed SRLfD fit of the analytic oracle's demonstrations at
    ``state_dim`` and ``steps`` (the zoo config, bold, and each recipe: rate, schedule, seed, data,
    regularisation), one panel per experiment, log scale (:func:`_fit_curves`). Writes and returns ``path``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, len(EXPERIMENTS), figsize=(13, 4.6), squeeze=False, sharey=True)
    for ax, experiment in zip(axes[0], EXPERIMENTS, strict=True):
        curves = _fit_curves(experiment, state_dim, steps)
        for label, x, y, zoo in curves:
            ax.plot(x, y, color="k" if zoo else None, lw=2.2 if zoo else 1.2, label=label)
        if not curves:
            ax.text(0.5, 0.5, "no committed fit", ha="center", transform=ax.transAxes)
            continue
        ax.set_yscale("log")
        ax.set_xlabel("optimisation step")
        ax.set_title(f"{experiment}: SRLfD-{state_dim}, {steps} steps, analytic demonstrations", fontsize=10)
        ax.grid(alpha=0.3, which="both")
        ax.legend(fontsize=7)
    axes[0][0].set_ylabel("validation loss (imitation MSE)")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


SAME_ENCODER = "= shipped (same encoder)"
"""Difference cell of a study whose encoder is the shipped one (the zoo shipped it): its runs are not set against
themselves."""


def _diff_cells(cell: Any, base: Any | None) -> list[str]:
    """(final, mean over the run) differences of ``cell`` to the shipped cell ``base``, 95 % bootstrap intervals:
    ``—`` without a base or for the base itself, :data:`SAME_ENCODER` when both are runs of one encoder."""
    if base is None or base is cell:
        return ["—", "—"]
    if cell.encoder_sha256 and cell.encoder_sha256 == base.encoder_sha256:
        return [SAME_ENCODER, SAME_ENCODER]
    (finals, means), (b_finals, b_means) = _per_seed(cell), _per_seed(base)
    return [_diff(finals, b_finals), _diff(means, b_means)]


def _diff(a: list[float], b: list[float]) -> str:
    """``mean(a) − mean(b)`` with its 95 % bootstrap interval; ``—`` while either side has fewer seeds than an
    interval needs (:data:`MIN_SEEDS_FOR_INTERVALS`, as Table 1's cells)."""
    if min(len(a), len(b)) < MIN_SEEDS_FOR_INTERVALS:
        return f"— (n < {MIN_SEEDS_FOR_INTERVALS})"
    return str(bootstrap_diff(a, b))


def _transfer_rows(experiment: str, rs: list[dict[str, Any]]) -> list[str]:
    """SAC on the studies' encoders that have SAC runs, beside the shipped SRLfD and PCA of the same size (their
    runs under :func:`zoo_results`, the summaries their cards' transfer fields come from) at the same SAC length,
    as Table 1 prints a cell, with each row's difference to the shipped SRLfD (bootstrap interval); a study of
    another method is set against the shipped encoder of its own method instead."""
    studies, shipped = _transfer_cells(experiment, rs)
    if not studies:
        return []
    rows = []
    study_cells = {id(c) for _, _, c in studies}
    other_methods = any(_method(r) != "srlfd" for r in rs)
    for label, steps, cell in _by_length(studies, shipped):
        finals, means = _per_seed(cell)
        against = cell.method if id(cell) in study_cells else "srlfd"
        base = shipped.get((against, cell.size, cell.timesteps))
        diffs = _diff_cells(cell, None if base is None else base[2])
        if other_methods:  # how the shipped SRLfD fares against this AE / VAE (Table 1's question)
            srlfd = shipped.get(("srlfd", cell.size, cell.timesteps))
            diffs.append(
                "—" if srlfd is None or cell.method == "srlfd" else _diff(_per_seed(srlfd[2])[0], finals)
            )
        rows.append(
            _row([label, steps, str(cell.timesteps), format_cell(finals), format_cell(means), *diffs])
        )
    header = ["encoder", "fit steps", "SAC steps", "final success rate", "mean over the run",
              "final − shipped SRLfD", "mean over the run − shipped SRLfD"]  # fmt: skip
    if other_methods:
        header[-2:] = [f"{h} (a study of AE / VAE: − its own shipped encoder)" for h in header[-2:]]
        header.append("shipped SRLfD − this, final")
    return ["", f"**{experiment}**, SAC on the frozen encoder (the zoo's SAC; mean over the run = mean success "
            "rate of every evaluation, the area under the learning curve):", "",
            _row(header), _row(["---"] * len(header)), *rows, *_knn_against_sac(experiment, rs)]  # fmt: skip


MIN_RANKED = 4
"""Encoders a rank correlation of :func:`knn_against_sac` needs (fewer say nothing)."""

MLP_R2 = "common_mlp_r2"
"""Result key: the MLP read-out's R² per target on the zoo's frames (``--probe``; the state-geometry column)."""


class Ranked(NamedTuple):
    """One encoder of :func:`knn_against_sac`: its KNN-MSE and mean MLP velocity R² on the zoo's frames (``None``
    where not measured) and its mean final SAC success."""

    knn_mse: float
    mlp_velocity_r2: float | None
    success: float


def _velocity_r2(mlp: dict[str, float] | None) -> float | None:
    from benchmarks.state_geometry import VELOCITIES

    return None if mlp is None else float(np.mean([mlp[v] for v in VELOCITIES]))


def knn_against_sac(experiment: str, rs: list[dict[str, Any]]) -> list[tuple[int, int, list[Ranked]]]:
    """Within SRLfD alone: ``(state size, SAC steps, [Ranked])`` over the distinct encoders (by sha256: a study of
    the shipped encoder counts once) of the studies ``rs`` of ``experiment`` and the shipped SRLfD of that size,
    each with SAC runs of that length (:data:`MIN_SEEDS_FOR_INTERVALS` seeds or more), sorted by KNN-MSE. KNN-MSE on the zoo's frames (the studies'
    ``common_quality``, the shipped card's ``quality``: the same 10 000 pairs); the MLP read-out from
    :data:`MLP_R2` (a study) or ``results/state-geometry/`` (a shipped encoder)."""
    from benchmarks.state_geometry import RESULTS as GEOMETRY
    from srlfd.registry import find_entry, read_card

    _, shipped = _transfer_cells(experiment, rs)
    geometry = GEOMETRY / f"{experiment}.json"
    mlp = (
        {r.get("sha256"): r.get("mlp_r2") for r in json.loads(geometry.read_text())["rows"]}
        if geometry.is_file()
        else {}
    )
    found: dict[tuple[Any, ...], tuple[float, dict[str, float] | None, Any]] = {}
    for r in rs:
        if _method(r) == "srlfd":
            for folder in Study.of(r).sac_folders():
                for cell in load_results(folder):
                    key = (cell.size, cell.timesteps, *sorted(cell.encoder_sha256))
                    found[key] = (r["common_quality"]["knn_mse"], r.get(MLP_R2), cell)
    for (method, size, timesteps), (_, _, cell) in shipped.items():
        if method == "srlfd":
            card = read_card(find_entry(_zoo_name(method, experiment, size)))
            key = (size, timesteps, *sorted(cell.encoder_sha256))
            found[key] = (card["quality"]["knn_mse"], mlp.get(card.get("sha256")), cell)
    groups: dict[tuple[int, int], list[Ranked]] = {}
    for (size, timesteps, *_), (knn, r2, cell) in found.items():
        if len(cell.finals) < MIN_SEEDS_FOR_INTERVALS:  # one or two seeds' mean is too noisy to rank
            continue
        success = float(np.mean(list(cell.finals.values())))
        groups.setdefault((size, timesteps), []).append(Ranked(float(knn), _velocity_r2(r2), success))
    return [(size, t, sorted(ranked)) for (size, t), ranked in sorted(groups.items())]


def _knn_against_sac(experiment: str, rs: list[dict[str, Any]]) -> list[str]:
    """The lines of :func:`knn_against_sac` with :data:`MIN_RANKED` encoders or more: Spearman's ρ of each
    read-out with SAC and the encoders' numbers."""
    from benchmarks.state_geometry import spearman

    lines = []
    for size, timesteps, ranked in knn_against_sac(experiment, rs):
        if len(ranked) < MIN_RANKED:
            continue
        rho = spearman([e.knn_mse for e in ranked], [e.success for e in ranked])
        line = (
            f"\nWithin SRLfD-{size} ({len(ranked)} encoders with SAC {steps_tag(timesteps)}): Spearman's ρ of "
            f"KNN-MSE with the final success **{rho:+.2f}** (−1: a lower KNN-MSE always goes with a higher success)"
        )
        probed = [e for e in ranked if e.mlp_velocity_r2 is not None]
        if len(probed) >= MIN_RANKED:
            rho_mlp = spearman([e.mlp_velocity_r2 for e in probed], [e.success for e in probed])
            line += (
                f"; of the MLP read-out's mean velocity R² over the {len(probed)} probed **{rho_mlp:+.2f}** (+1: a "
                "higher R² always goes with a higher success)"
            )
        line += "; KNN-MSE (MLP R²) → success, by KNN-MSE: " + ", ".join(
            f"{e.knn_mse:.3f}"
            + ("" if e.mlp_velocity_r2 is None else f" ({e.mlp_velocity_r2:.3f})")
            + f" → {e.success:.3f}"
            for e in ranked
        )
        lines.append(line)
    return lines


def _has_sac(r: dict[str, Any]) -> bool:
    """Whether study result ``r`` has SAC summaries of any length."""
    return bool(Study.of(r).sac_folders())


def probe(r: dict[str, Any], out: Path) -> dict[str, float] | None:
    """Fill in result ``r``'s :data:`MLP_R2` (the MLP read-out of ``python -m benchmarks.state_geometry``, fitted
    on the zoo's 20 000 training pairs and scored on its 10 000 validation pairs) from its kept or exported
    encoder, and write the result file; ``None`` when neither is there. A result that has it is left alone."""
    from benchmarks.state_geometry import _mlp
    from srlfd.quality import dataset_quality_data, encode_states, probe_targets
    from srlfd.registry import load_encoder

    if MLP_R2 in r:
        return r[MLP_R2]
    s = Study.of(r)
    registry = s.registry(out)
    if not (registry / f"{s.name}.json").is_file():
        return None
    encoder = load_encoder(s.name, registry=registry)
    fit, val = dataset_quality_data(common_dataset(s.experiment), encoder.obs_shape)
    z_fit = encode_states(encoder, fit["prev"], fit["obs"])
    z = encode_states(encoder, val["prev"], val["obs"])
    r[MLP_R2] = _mlp(z_fit, probe_targets(fit["state"]), z, probe_targets(val["state"]))["mlp_r2"]
    s.result.write_text(json.dumps(r, indent=2) + "\n")
    return r[MLP_R2]


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m benchmarks.demo_oracles", description=__doc__.split("\n\n")[0]
    )
    parser.add_argument(
        "--oracle", action="append", default=[], help="analytic, analytic:POLE, sac, … (repeatable)"
    )
    parser.add_argument("--experiment", default="reacher", choices=EXPERIMENTS, help="clean or noisy frames")
    parser.add_argument(
        "--method",
        default="srlfd",
        choices=METHODS,
        help="the representation to fit (ae / vae: the same study for the autoencoders, on the oracle's frames)",
    )
    parser.add_argument(
        "--steps", type=int, default=1000, help="optimisation steps of the fit (multiple of 250)"
    )
    parser.add_argument("--state-dim", type=int, default=48, choices=(16, 48), help="state size S")
    parser.add_argument(
        "--recipe",
        default="zoo",
        choices=list(RECIPES),
        # argparse %-formats help strings: a recipe that says "5 %" must not break --help
        help="; ".join(f"{k}: {v.about}" for k, v in RECIPES.items()).replace("%", "%%"),
    )
    parser.add_argument(
        "--out", type=Path, default=ROOT / "runs" / "demo-oracles", help="datasets, fits, logs"
    )
    parser.add_argument(
        "--sac-seeds",
        type=int,
        default=0,
        help="then SAC on the encoder, seeds 0 … N-1 (the zoo's SAC settings, --sac-timesteps steps)",
    )
    parser.add_argument(
        "--sac-timesteps",
        type=int,
        default=ZOO_SAC_STEPS,
        help=f"SAC steps per run (default the zoo budget's {ZOO_SAC_STEPS}; another length gets its own results "
        "folder and is set against the shipped zoo's runs of that length)",
    )
    parser.add_argument("--jobs", type=int, default=1, help="SAC runs at a time (one thread each)")
    parser.add_argument(
        "--checkpoint",
        type=Path,
        default=None,
        help="measure a fit's Lightning checkpoint (e.g. a running fit's best.ckpt) on the zoo's frames of "
        "--experiment: its step, KNN-MSE per target and near-twin spread, as one JSON line",
    )
    parser.add_argument("--report", action="store_true", help="print the tables of every committed result")
    parser.add_argument(
        "--probe",
        action="store_true",
        help="first measure the MLP read-out (the state-geometry column) of every committed SRLfD study at "
        "--state-dim with SAC runs whose encoder is kept, once each (~1 min per encoder on one thread)",
    )
    parser.add_argument(
        "--ship",
        action="store_true",
        help="put the analytic study of --experiment/--steps/--state-dim/--method in the zoo in place of the "
        "shipped entry (its encoder, SAC summaries and curves; the old entry's runs go to results/archive/); "
        "needs the zoo budget at that length and as many SAC seeds as the shipped entry",
    )
    parser.add_argument(
        "--plot",
        type=Path,
        default=None,
        help="write the SAC learning curves of the studies of --state-dim and --method with SAC runs, beside "
        "the shipped encoders they are set against (PNG; another SAC length than the zoo's goes to PATH's stem "
        "plus -sac40k etc.)",
    )
    parser.add_argument(
        "--plot-knn",
        type=Path,
        default=None,
        help="write the KNN-MSE on the zoo's frames of every SRLfD fit at --state-dim (studies and fits stopped "
        "mid-run) beside the shipped SRLfD and PCA of that size, one panel per experiment (PNG)",
    )
    parser.add_argument(
        "--plot-fits",
        type=Path,
        default=None,
        help="write the validation-loss curves of every SRLfD fit of the analytic demonstrations at --state-dim "
        "and --steps (the zoo config and every recipe), each labelled with its KNN-MSE, one panel per "
        "experiment (PNG)",
    )
    args = parser.parse_args(argv)
    if (
        not args.oracle
        and not args.report
        and args.plot is None
        and args.plot_knn is None
        and args.plot_fits is None
        and not args.ship
        and args.checkpoint is None
        and not args.probe
    ):
        parser.error(
            "give --oracle NAME (one study), --ship, --checkpoint PATH, --probe, --report, --plot PATH, "
            "--plot-knn PATH and/or --plot-fits PATH"
        )
    if args.checkpoint is not None:
        if not args.checkpoint.is_file():
            parser.error(f"--checkpoint {args.checkpoint}: no such file (a fit's checkpoints/best.ckpt)")
        print(json.dumps(checkpoint_quality(args.checkpoint, args.experiment)), flush=True)
    if args.ship and (
        len(args.oracle) > 1
        or not Study(
            args.experiment,
            (args.oracle or ["analytic"])[0],
            args.state_dim,
            args.steps,
            args.recipe,
            args.method,
        ).shippable
    ):
        parser.error(NOT_SHIPPABLE)
    if args.sac_timesteps <= 0:
        parser.error(f"--sac-timesteps must be a positive number of SAC steps, not {args.sac_timesteps}")
    if args.sac_timesteps != ZOO_SAC_STEPS and args.sac_seeds <= 0:
        parser.error("--sac-timesteps sets the length of the SAC runs: give --sac-seeds N too")
    for oracle in args.oracle:
        s = Study(args.experiment, oracle, args.state_dim, args.steps, args.recipe, args.method)
        r = study(s, args.out)
        print(f"{oracle}: KNN-MSE {r['common_quality']['knn_mse']:.3f} on {r['common_dataset']}", flush=True)
        if args.sac_seeds > 0:
            folder = transfer(s, args.out, args.sac_seeds, args.jobs, args.sac_timesteps)
            for cell in load_results(folder):
                finals = [cell.finals[k] for k in sorted(cell.finals)]
                print(f"{oracle}: SAC final success rate {format_cell(finals)}", flush=True)
    if args.ship:
        oracle = (args.oracle or ["analytic"])[0]
        archive = ship(
            Study(args.experiment, oracle, args.state_dim, args.steps, args.recipe, args.method), args.out
        )
        print(f"shipped; the previous entry's runs are in {archive}. Now run: python tools/update_docs.py")
    if args.probe:
        from benchmarks.state_geometry import VELOCITIES

        for r in results():
            if _method(r) == "srlfd" and r["state_dim"] == args.state_dim and _has_sac(r):
                r2 = probe(r, args.out)
                said = (
                    "not measured (no encoder kept)"
                    if r2 is None
                    else ", ".join(f"{v} {r2[v]:.3f}" for v in VELOCITIES)
                )
                print(f"{Study.of(r).result.stem}: MLP read-out R² {said}", flush=True)
    if args.report:
        print(report(), end="")
    if args.plot is not None:
        written = plot(args.plot, args.state_dim, args.method)
        print(", ".join(f"wrote {p}" for p in written) or "no study has SAC runs yet: nothing to plot")
    if args.plot_knn is not None:
        print(f"wrote {plot_knn(args.plot_knn, args.state_dim)}")
    if args.plot_fits is not None:
        print(f"wrote {plot_fits(args.plot_fits, args.state_dim, args.steps)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
