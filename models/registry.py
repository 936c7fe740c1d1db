"""The method registry: ``@register_method`` on a method's class declares what the pipelines need to know.

A representation method is one file in ``models/`` (installed as ``srlfd.models``): a
:class:`~srlfd.models.base.RepresentationModule` subclass under the decorator,

>>> @register_method("ae", experiments=("reacher", "reacher-noisy"), data="images", label="AE",
...                  description="Autoencoder baseline")
... class AutoEncoder(RepresentationModule): ...

and the config generator (``configs/reacher/generate.py``), the reproductions and the tests find it through
:func:`list_methods` / :func:`get_method`. A method is keyed by its name *and* an experiment: the card's
``method`` field (``"srlfd"``) names the multi-head image SRLfD on the Reacher experiments and the recurrent
SRLfD on the ballistic one, two classes.

This module is import-light (no torch): :func:`list_methods` imports every module of ``srlfd.models`` (torch,
Lightning) the first time it is called, which registers the shipped methods; a method defined elsewhere (a test's
module, a user's package) is registered when its module is imported.
"""

from __future__ import annotations

import importlib
import inspect
import pkgutil
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, Literal, TypeVar, get_args

from srlfd.budgets import REACHER_PRETRAIN, REACHER_PRETRAIN_NAME, ReacherPretrain, reacher_pretrain
from srlfd.errors import ConfigError

if TYPE_CHECKING:
    from srlfd.models.base import RepresentationModule

__all__ = [
    "DataMode",
    "Training",
    "MethodSpec",
    "register_method",
    "list_methods",
    "method_specs",
    "get_method",
    "method_labels",
    "EXPERIMENTS",
    "REACHER_EXPERIMENTS",
    "PAPER_STATE_DIMS",
    "REACHER_TASKS",
]

DataMode = Literal["pairs", "images", "ballistic"]
"""What a method trains on: ``pairs`` (Reacher transitions ``(o_{t-1}, o_t, a_t)`` with a mini-batch per oracle,
``ReacherDemoDataModule(mode="pairs")``), ``images`` (Reacher frames, actions ignored, ``mode="images"``) or
``ballistic`` (ballistic paths, ``BallisticDataModule``)."""

Training = Literal["steps", "one-pass", "none"]
"""How a method trains: ``steps`` (gradient steps on a schedule: :data:`srlfd.budgets.REACHER_PRETRAIN` for the
Reacher), ``one-pass`` (one epoch over the training data, e.g. incremental PCA) or ``none`` (nothing to fit: the
random network; ``srlfd fit`` runs ``max_steps: 0`` and exports at fit end)."""

REACHER_EXPERIMENTS = ("reacher", "reacher-noisy")
EXPERIMENTS = (*REACHER_EXPERIMENTS, "ballistic")
PAPER_STATE_DIMS: dict[str, tuple[int, ...]] = {
    "reacher": (16, 48),
    "reacher-noisy": (16, 48),
    "ballistic": (4,),
}
"""The state sizes of the paper's tables, per experiment (the configs shipped under ``configs/``)."""
REACHER_TASKS = 16
"""K, the Reacher oracles (one head per oracle; the demonstration datasets ``srlfd/<experiment>-k16-*``)."""

LAST_EVERY = 50
"""Optimisation steps between two ``last.ckpt`` of a Reacher fit (a few MB each; ~30 s of fit on one thread)."""

#: mini-batch of a Reacher data mode, per (data mode, training): (``ReacherDemoDataModule`` argument, value)
_BATCH: dict[tuple[str, str], tuple[str, int]] = {
    ("pairs", "steps"): ("batch_per_task", 64),
    ("pairs", "one-pass"): ("batch_per_task", 64),
    ("images", "steps"): ("image_batch_size", 256),
    ("images", "one-pass"): ("image_batch_size", 512),
}

M = TypeVar("M", bound="type[RepresentationModule]")


@dataclass(frozen=True)
class MethodSpec:
    """What the pipelines know about one registered method class (see :func:`register_method`)."""

    name: str
    """Short name: the card's ``method`` and the first part of registry names (``srlfd-reacher-s16``)."""
    cls: type[RepresentationModule]
    experiments: tuple[str, ...]
    """The experiments it applies to (from :data:`EXPERIMENTS`)."""
    data: DataMode
    training: Training
    monitor: str
    """Validation metric (``mode="min"``) that selects the checkpoint to export."""
    label: str
    """Its name in the paper's tables (``"SRLfD"``, ``"random network"``)."""
    description: str
    """One line for the header of its generated configs."""
    pretrain: ReacherPretrain | None = None
    """Its own Reacher schedule, for a method without an entry in :data:`srlfd.budgets.REACHER_PRETRAIN`."""

    @property
    def class_path(self) -> str:
        """``module.Class``, the ``model.class_path`` of a LightningCLI config."""
        return f"{self.cls.__module__}.{self.cls.__qualname__}"

    @property
    def shipped(self) -> bool:
        """Whether the class is one of the package's (``srlfd.models.*``), i.e. has configs under ``configs/``."""
        return self.cls.__module__.startswith("srlfd.models.")

    def schedule(self, experiment: str | None = None, state_dim: int | None = None) -> ReacherPretrain | None:
        """The Reacher pretraining recipe of a ``steps`` method on Reacher data (``None`` otherwise): that of its
        zoo entry ``{name}-{experiment}-s{state_dim}`` when both are given (:func:`srlfd.budgets.reacher_pretrain`),
        else the method's own."""
        if self.training != "steps" or self.data == "ballistic":
            return None
        schedule = REACHER_PRETRAIN.get(self.name, self.pretrain)
        if schedule is None:  # register_method refuses this; a spec built by hand may still get here
            raise ConfigError(
                f"method {self.name!r} trains by steps but has no Reacher schedule: add "
                f"REACHER_PRETRAIN[{self.name!r}] in srlfd/budgets.py or pass pretrain=ReacherPretrain(...) "
                "to @register_method"
            )
        if experiment is None or state_dim is None:
            return schedule
        return reacher_pretrain(self.name, experiment, state_dim, schedule)

    def budget_name(self) -> str:
        """The ``budget`` its default config writes on the card: the zoo's recipe name, or ``<name>-default``
        for a method that brings its own schedule (``pretrain=``)."""
        return f"{self.name}-default" if self.pretrain is not None else REACHER_PRETRAIN_NAME

    def config(
        self, experiment: str, state_dim: int, schedule: ReacherPretrain | None = None
    ) -> dict[str, Any]:
        """The method's default ``srlfd fit --config`` config (a LightningCLI dict) for ``experiment`` and state
        size ``state_dim`` (S, the size of the exported state); ``schedule``: another Reacher recipe than the
        zoo entry's.

        Reacher experiments: the zoo recipe (schedule from :meth:`schedule`, the demonstrations
        ``srlfd/<experiment>-k16-train-v0``, best checkpoint on :attr:`monitor`, export at fit end). Ballistic:
        the shipped paper-budget config ``configs/ballistic/<name>.yaml`` at state size ``state_dim``.
        """
        if experiment not in self.experiments:
            raise ConfigError(
                f"method {self.name!r} ({self.class_path}) applies to {', '.join(self.experiments)}, not "
                f"{experiment!r}; pick one of those or add it to experiments= in its @register_method"
            )
        if self.data == "ballistic":
            return self._ballistic_config(state_dim)
        if schedule is None:
            schedule = self.schedule(experiment, state_dim)
        # the entry's demonstrations: the analytic oracle's 16 goals unless its recipe names others
        dataset, extra = schedule.datasets(experiment) if schedule is not None else (None, [])
        tasks = schedule.tasks if schedule is not None else REACHER_TASKS
        model_args = self.cls.default_init_args(
            experiment=experiment, state_dim=state_dim, schedule=schedule, tasks=tasks
        )
        common = f"srlfd/{experiment}-k{REACHER_TASKS}-train-v0"  # the zoo's frames
        data_args: dict[str, Any] = {
            "dataset": dataset or common,
            **({"extra_datasets": extra} if extra else {}),
            "tasks": tasks,
            "seed": 0,
            "mode": self.data,
        }
        # No enable_progress_bar: `srlfd fit` draws the bar on a terminal, not under CI or --quiet.
        trainer: dict[str, Any] = {"log_every_n_steps": 50}
        callbacks: list[dict[str, Any]] = [
            {
                "class_path": "lightning.pytorch.callbacks.ModelCheckpoint",
                "init_args": {"monitor": self.monitor, "mode": "min", "filename": "best"},
            }
        ]
        if self.training == "steps":
            assert schedule is not None  # schedule() raised otherwise
            key, value = _BATCH[(self.data, self.training)]
            if key == "batch_per_task" and schedule.batch_per_task is not None:
                value = schedule.batch_per_task
            data_args.update({key: value, "steps_per_epoch": schedule.steps_per_epoch})
            # A fixed cosine budget, no early stopping: the schedule itself ends the run on the plateau.
            trainer["max_epochs"] = schedule.max_epochs
            # A periodic last.ckpt: `--ckpt_path last` resumes an interrupted fit within LAST_EVERY steps.
            callbacks.append(
                {
                    "class_path": "lightning.pytorch.callbacks.ModelCheckpoint",
                    "init_args": {"save_last": True, "save_top_k": 0, "every_n_train_steps": LAST_EVERY},
                }
            )
        elif self.training == "one-pass":
            key, value = _BATCH[(self.data, self.training)]
            data_args[key] = value
            trainer["max_epochs"] = 1  # one pass over the data; no early stopping to do
        else:
            # Nothing to train or select: no ModelCheckpoint (it would never save), the final weights are exported.
            trainer.update(max_steps=0, num_sanity_val_steps=0)
            callbacks = []
        export: dict[str, Any] = {"budget": self.budget_name()}
        if data_args["dataset"] != common or extra:
            export["quality_dataset"] = common  # every zoo card's read-outs on the same frames
        callbacks.append({"class_path": "srlfd.callbacks.ExportEncoder", "init_args": export})
        trainer["logger"] = {
            "class_path": "lightning.pytorch.loggers.TensorBoardLogger",
            "init_args": {
                "save_dir": "runs/pretrain",
                "name": f"{experiment}/{self.name}-s{state_dim}",
                "default_hp_metric": False,
            },
        }
        trainer["callbacks"] = callbacks
        return {
            "seed_everything": 0,
            "model": {"class_path": self.class_path, "init_args": model_args},
            "data": {"class_path": "srlfd.datamodules.reacher.ReacherDemoDataModule", "init_args": data_args},
            "trainer": trainer,
        }

    def _ballistic_config(self, state_dim: int) -> dict[str, Any]:
        """``configs/ballistic/<name>.yaml`` (the paper budget) at ``state_dim``; a method with nothing to train
        gets that file's data with ``max_steps: 0`` and the export alone (``configs/ballistic/srlfd.yaml``'s
        data when it has no file of its own)."""
        import yaml

        import srlfd.configs

        folder = Path(srlfd.configs.__file__).parent / "ballistic"
        path = folder / f"{self.name}.yaml"
        if self.training == "none" and not path.is_file():
            base = yaml.safe_load((folder / "srlfd.yaml").read_text())
            return {
                "seed_everything": 0,
                "model": {
                    "class_path": self.class_path,
                    "init_args": {"experiment": "ballistic", "state_dim": state_dim},
                },
                "data": base["data"],
                "trainer": {
                    "max_steps": 0,
                    "num_sanity_val_steps": 0,
                    "enable_progress_bar": False,
                    "logger": False,
                    "callbacks": [
                        {"class_path": "srlfd.callbacks.ExportEncoder", "init_args": {"budget": "paper"}}
                    ],
                },
            }
        if not path.is_file():
            raise ConfigError(
                f"no ballistic config for method {self.name!r}: write {path} (see configs/ballistic/srlfd.yaml)"
            )
        config = yaml.safe_load(path.read_text())
        config["model"]["class_path"] = self.class_path
        config["model"].setdefault("init_args", {})["state_dim"] = state_dim
        return config


_SPECS: dict[tuple[str, str], MethodSpec] = {}  # (name, experiment) -> spec
_SHIPPED_LOADED = False


def register_method(
    name: str,
    *,
    experiments: tuple[str, ...],
    data: DataMode,
    training: Training = "steps",
    monitor: str = "val/loss",
    label: str | None = None,
    description: str = "",
    pretrain: ReacherPretrain | None = None,
) -> Callable[[M], M]:
    """Class decorator: register a :class:`~srlfd.models.base.RepresentationModule` subclass as method ``name``.

    Args:
        name: short name (lower case, ``[a-z0-9-]``): the card's ``method``, the registry names
            ``<name>-<experiment>-s<S>``, the config files ``configs/reacher/<name>-<experiment>-s<S>.yaml``.
        experiments: the experiments it applies to (:data:`EXPERIMENTS`); one class per (name, experiment).
        data: what it trains on (:data:`DataMode`).
        training: how it trains (:data:`Training`).
        monitor: the validation metric that selects the exported checkpoint (lower is better).
        label: its name in the paper's tables (default: ``name``).
        description: one line for the header of its generated configs.
        pretrain: the Reacher schedule of a ``steps`` method that has no entry in
            :data:`srlfd.budgets.REACHER_PRETRAIN` (not both: one source per budget).

    The decorator sets the class's ``method`` and ``monitor`` attributes from these, so they cannot disagree.
    """
    if not name or name != name.lower() or not all(c.isalnum() or c == "-" for c in name):
        raise ConfigError(f"method name must be lower case letters, digits and '-', got {name!r}")
    if isinstance(experiments, str) or not experiments:
        raise ConfigError(f"experiments must be a non-empty tuple of names, got {experiments!r}")
    unknown = [e for e in experiments if e not in EXPERIMENTS]
    if unknown:
        raise ConfigError(
            f"unknown experiment(s) {unknown} for method {name!r}; known: {', '.join(EXPERIMENTS)}"
        )
    if data not in get_args(DataMode):
        raise ConfigError(f"data must be one of {get_args(DataMode)}, got {data!r} (method {name!r})")
    if training not in get_args(Training):
        raise ConfigError(f"training must be one of {get_args(Training)}, got {training!r} (method {name!r})")
    wrong = [e for e in experiments if (e == "ballistic") != (data == "ballistic")]
    if wrong:
        raise ConfigError(
            f"method {name!r} trains on {data!r} data, which experiment(s) {wrong} do not provide: ballistic "
            "methods use data='ballistic', Reacher methods 'pairs' or 'images'"
        )
    if data != "ballistic" and training == "steps":
        if pretrain is not None and name in REACHER_PRETRAIN:
            raise ConfigError(
                f"method {name!r} has a schedule in srlfd/budgets.py (REACHER_PRETRAIN) and pretrain= in its "
                "@register_method: keep one of them"
            )
        if pretrain is None and name not in REACHER_PRETRAIN:
            raise ConfigError(
                f"method {name!r} trains by steps but has no Reacher schedule: add REACHER_PRETRAIN[{name!r}] "
                "in srlfd/budgets.py or pass pretrain=ReacherPretrain(...) to @register_method"
            )

    def decorate(cls: M) -> M:
        from srlfd.models.base import RepresentationModule

        if not (isinstance(cls, type) and issubclass(cls, RepresentationModule)):  # also at run time
            raise ConfigError(
                f"@register_method({name!r}) decorates {cls!r}, which is not a subclass of "
                "srlfd.models.base.RepresentationModule"
            )
        params = inspect.signature(cls.__init__).parameters
        missing = [p for p in ("experiment", "state_dim") if p not in params]
        if missing:
            raise ConfigError(
                f"{cls.__qualname__}.__init__ must take {' and '.join(missing)} (the configs set them) to be "
                f"registered as method {name!r}"
            )
        spec = MethodSpec(
            name=name,
            cls=cls,
            experiments=tuple(experiments),
            data=data,
            training=training,
            monitor=monitor,
            label=label or name,
            description=description,
            pretrain=pretrain,
        )
        for experiment in experiments:
            old = _SPECS.get((name, experiment))
            if old is not None and old.class_path != spec.class_path:
                raise ConfigError(
                    f"method {name!r} for experiment {experiment!r} is already registered by {old.class_path}; "
                    f"give {spec.class_path} another name"
                )
        for experiment in experiments:
            _SPECS[(name, experiment)] = spec  # a re-imported module replaces its own entry
        cls.method = name
        cls.monitor = monitor
        cls.method_spec = spec
        return cls

    return decorate


def _load_shipped() -> None:
    """Import every module of ``srlfd.models`` once (their decorators register the shipped methods)."""
    global _SHIPPED_LOADED
    if _SHIPPED_LOADED:
        return
    import srlfd.models
    from srlfd.extras import missing_extra

    for info in pkgutil.iter_modules(srlfd.models.__path__):
        if info.name.startswith("_") or info.name in ("base", "registry"):
            continue
        try:
            importlib.import_module(f"srlfd.models.{info.name}")
        except ModuleNotFoundError as e:
            friendly = missing_extra(e, "the representation methods (srlfd.models)")
            if friendly is None:
                raise
            raise friendly from e
    _SHIPPED_LOADED = True


def method_specs(experiment: str | None = None) -> list[MethodSpec]:
    """Every registered method class (one entry per class), sorted by name, optionally those for ``experiment``."""
    _load_shipped()
    seen: dict[str, MethodSpec] = {}
    for spec in _SPECS.values():
        if experiment is None or experiment in spec.experiments:
            seen.setdefault(spec.class_path, spec)
    return sorted(seen.values(), key=lambda s: (s.name, s.experiments))


def list_methods(experiment: str | None = None) -> list[str]:
    """Names of the registered methods, sorted (``["ae", "pca", "random", "srlfd", "vae"]``), optionally only
    those that apply to ``experiment`` (``"reacher"``, ``"reacher-noisy"``, ``"ballistic"``)."""
    if experiment is not None and experiment not in EXPERIMENTS:
        raise ConfigError(f"unknown experiment {experiment!r}; known: {', '.join(EXPERIMENTS)}")
    return sorted({s.name for s in method_specs(experiment)})


def get_method(name: str, experiment: str) -> MethodSpec:
    """The method ``name`` registered for ``experiment`` (raises :class:`ConfigError` naming the known ones)."""
    _load_shipped()
    spec = _SPECS.get((name, experiment))
    if spec is None:
        known = sorted({n for n, e in _SPECS if e == experiment})
        elsewhere = sorted({e for n, e in _SPECS if n == name})
        hint = f"; {name!r} applies to {', '.join(elsewhere)}" if elsewhere else ""
        raise ConfigError(
            f"no method {name!r} for experiment {experiment!r} (registered: {', '.join(known) or 'none'}){hint}; "
            "a method registers with @register_method in its models/ file"
        )
    return spec


def method_labels() -> dict[str, str]:
    """Method name -> its label in the paper's tables (``{"srlfd": "SRLfD", "random": "random network", …}``)."""
    return {s.name: s.label for s in method_specs()}
