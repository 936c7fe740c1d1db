"""The method registry (srlfd.models.registry): every method, config, zoo entry and paper row is registered, the
decorator refuses what the pipelines could not run, and a method registered from its own module (tests/toy_method.py)
gets configs for every experiment and size with no other edit."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

from srlfd.budgets import ReacherPretrain
from srlfd.errors import ConfigError
from srlfd.models.registry import (
    PAPER_STATE_DIMS,
    REACHER_EXPERIMENTS,
    get_method,
    list_methods,
    method_labels,
    method_specs,
    register_method,
)

ROOT = Path(__file__).resolve().parent.parent
SHIPPED = {"srlfd", "ae", "vae", "pca", "random"}


def test_import_srlfd_stays_light_and_lists_every_method():
    code = (
        "import sys, srlfd\n"
        "assert 'torch' not in sys.modules, 'import srlfd imported torch'\n"
        "print(srlfd.list_methods())\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert set(eval(out)) == SHIPPED  # a fresh process: only the package's methods


def test_lookups_and_labels():
    assert set(list_methods("reacher")) >= SHIPPED and set(list_methods("ballistic")) == {"srlfd", "random"}
    assert get_method("srlfd", "reacher").class_path == "srlfd.models.srlfd.MultiHeadSRLfD"
    assert get_method("srlfd", "ballistic").class_path == "srlfd.models.recurrent.RecurrentSRLfD"
    assert get_method("srlfd", "ballistic").monitor == "val/tracking_error"
    labels = method_labels()
    assert labels["srlfd"] == "SRLfD" and labels["random"] == "random network" and labels["pca"] == "PCA"
    with pytest.raises(ConfigError, match="'ae' applies to reacher, reacher-noisy"):
        get_method("ae", "ballistic")
    with pytest.raises(ConfigError, match="unknown experiment"):
        list_methods("mujoco")
    for spec in method_specs():  # the decorator set the class attributes from the declaration
        assert (
            spec.cls.method == spec.name and spec.cls.monitor == spec.monitor and spec.cls.method_spec is spec
        )


def test_base_supplies_export_name_and_quality():
    """No shipped method but the recurrent one (its name has -k<K>) re-implements the base's export name, and the
    quality read-outs come from the base (PCA extends them) — a method cannot forget them."""
    for spec in method_specs():
        if spec.shipped:
            assert "quality_metrics" not in vars(spec.cls) or spec.name == "pca", spec.class_path
            assert "export_name" not in vars(spec.cls) or spec.class_path.endswith("RecurrentSRLfD")


def _shipped_config_files() -> list[Path]:
    return sorted((ROOT / "configs" / "reacher").glob("*.yaml")) + sorted(
        (ROOT / "configs" / "ballistic").glob("*.yaml")
    )


@pytest.mark.parametrize("path", _shipped_config_files(), ids=lambda p: f"{p.parent.name}/{p.name}")
def test_every_shipped_config_belongs_to_a_registered_method(path):
    config = yaml.safe_load(path.read_text())
    model = config["model"]
    experiment = model["init_args"]["experiment"]
    registered = {s.class_path: s for s in method_specs(experiment)}
    assert model["class_path"] in registered, (
        f"{path}: {model['class_path']} is not registered for {experiment}"
    )
    spec = registered[model["class_path"]]
    assert path.name.startswith(f"{spec.name}-" if experiment != "ballistic" else spec.name)


def test_every_zoo_entry_belongs_to_a_registered_method():
    cards = sorted((ROOT / "checkpoints").glob("*.json"))
    assert cards
    for card_path in cards:
        card = json.loads(card_path.read_text())
        spec = get_method(card["method"], card["experiment"])  # raises for an unregistered one
        assert card["experiment"] in spec.experiments


def test_every_paper_table_row_belongs_to_a_registered_method():
    from srlfd.reproduce.reacher import PAPER_TABLE1, SPECIAL, labels

    methods = {m for m, _ in PAPER_TABLE1 if m not in SPECIAL}
    assert methods <= set(list_methods("reacher"))
    assert all(
        labels()[m] == method_labels()[m] for m in methods
    )  # the reproduction's labels are the registry's


def _module_class():
    from srlfd.models.base import RepresentationModule

    class Tiny(RepresentationModule):
        def __init__(self, experiment: str = "reacher", state_dim: int = 16, lr: float = 1e-3) -> None:
            super().__init__(experiment=experiment, lr=lr)

    return Tiny


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"name": "Bad_Name"}, "lower case"),
        ({"experiments": ("mujoco",)}, "unknown experiment"),
        ({"experiments": "reacher"}, "non-empty tuple"),
        ({"data": "frames"}, "data must be one of"),
        ({"training": "forever"}, "training must be one of"),
        ({"experiments": ("ballistic",)}, "ballistic methods use data='ballistic'"),
        ({"pretrain": None}, "add REACHER_PRETRAIN"),
        ({"name": "ae"}, "keep one of them"),  # ae has a REACHER_PRETRAIN entry
    ],
)
def test_register_method_refuses_with_the_fix(kwargs, match):
    args = {
        "name": "tiny",
        "experiments": REACHER_EXPERIMENTS,
        "data": "images",
        "pretrain": ReacherPretrain(steps_per_epoch=1, max_epochs=1, lr=1e-3),
        **kwargs,
    }
    with pytest.raises(ConfigError, match=match):
        register_method(args.pop("name"), **args)(_module_class())


def test_register_method_refuses_bad_classes():
    pretrain = ReacherPretrain(steps_per_epoch=1, max_epochs=1, lr=1e-3)
    decorate = register_method("tiny2", experiments=("reacher",), data="images", pretrain=pretrain)
    with pytest.raises(ConfigError, match="not a subclass"):
        decorate(object)  # type: ignore[type-var]
    from srlfd.models.base import RepresentationModule

    class NoSize(RepresentationModule):
        def __init__(self, experiment: str = "reacher") -> None:
            super().__init__(experiment=experiment)

    with pytest.raises(ConfigError, match="must take state_dim"):
        decorate(NoSize)
    # a second class under a taken (name, experiment)
    taken = register_method("srlfd", experiments=("reacher",), data="pairs")
    with pytest.raises(ConfigError, match="already registered by srlfd.models.srlfd.MultiHeadSRLfD"):
        taken(_module_class())


def test_toy_method_gets_a_config_for_each_experiment_and_size():
    """tests/toy_method.py, imported, is a method: a parsed config per experiment and size, with its own budget."""
    import toy_method

    from srlfd.configs.reacher.generate import all_configs, render
    from srlfd.lightning_cli import SrlfdCLI

    spec = get_method("toy", "reacher")
    assert spec.cls is toy_method.MeanColour and not spec.shipped
    assert "toy" in list_methods() and "toy-reacher-s16.yaml" not in all_configs()  # no file under configs/
    texts = all_configs([spec])
    assert len(texts) == len(REACHER_EXPERIMENTS) * len(PAPER_STATE_DIMS["reacher"])
    for experiment in REACHER_EXPERIMENTS:
        for state_dim in PAPER_STATE_DIMS["reacher"]:
            text = render("toy", experiment, state_dim)
            assert text == texts[f"toy-{experiment}-s{state_dim}.yaml"]
            path = Path(f"toy-{experiment}-s{state_dim}.yaml")  # the test's own folder (conftest chdir)
            path.write_text(text)
            cli = SrlfdCLI(args=["--config", str(path), "--trainer.logger=false"], run=False)
            assert type(cli.model) is toy_method.MeanColour
            assert cli.model.export_name() == f"toy-{experiment}-s{state_dim}"
            assert cli.trainer.max_epochs == 2 and cli.datamodule.steps_per_epoch == 10  # its pretrain=
            assert cli.datamodule.mode == "images"
            config = yaml.safe_load(text)
            assert config["model"]["init_args"] == {
                "experiment": experiment,
                "state_dim": state_dim,
                "lr": 1e-3,
                "lr_schedule": "cosine",
            }
            assert config["trainer"]["callbacks"][-1]["init_args"]["budget"] == "toy-default"


def test_ballistic_default_configs():
    paper = yaml.safe_load((ROOT / "configs" / "ballistic" / "srlfd.yaml").read_text())
    assert get_method("srlfd", "ballistic").config("ballistic", 4) == paper
    assert get_method("srlfd", "ballistic").config("ballistic", 8)["model"]["init_args"]["state_dim"] == 8
    with pytest.raises(ConfigError, match="applies to ballistic, not 'reacher'"):
        get_method("srlfd", "ballistic").config("reacher", 16)


def test_ballistic_random_network_fits_and_exports_with_quality(tmp_path):
    """The registered ballistic random network: `srlfd fit` on its default config (tiny data) exports a card with
    the base's ballistic quality read-outs, and the weights are the reproduction's random baseline's."""
    import torch

    from srlfd.lightning_cli import SrlfdCLI
    from srlfd.nn import LinearRecurrentEncoder
    from srlfd.registry import load_encoder

    path = tmp_path / "random-ballistic.yaml"
    path.write_text(yaml.safe_dump(get_method("random", "ballistic").config("ballistic", 4), sort_keys=False))
    cli = SrlfdCLI(
        args=[
            "--config",
            str(path),
            "--data.init_args.iterations_per_epoch=1",
            "--trainer.accelerator=cpu",
        ],
        run=False,
    )
    cli.trainer.fit(cli.model, datamodule=cli.datamodule)
    assert (tmp_path / "registry" / "random-ballistic-s4.json").is_file()  # $SRLFD_REGISTRY (conftest)
    enc = load_encoder("random-ballistic-s4")
    assert enc.card["method"] == "random" and enc.card["experiment"] == "ballistic"
    assert set(enc.card["quality"]) >= {"probe_r2_x", "probe_r2_y", "probe_r2_dx", "probe_r2_dy"}
    ref = LinearRecurrentEncoder(4, init_std=0.02, seed=0)
    for a, b in zip(enc.state_dict().values(), ref.state_dict().values(), strict=True):
        torch.testing.assert_close(a, b)


def test_a_zoo_entry_can_have_a_recipe_of_its_own(monkeypatch):
    """An entry of REACHER_PRETRAIN_ENTRIES (length, schedule, demonstrations) replaces its method's recipe at that
    experiment and size alone; the generated config follows it (model heads, datasets, batch, export's frames)."""
    from dataclasses import replace

    from srlfd.budgets import REACHER_PRETRAIN, REACHER_PRETRAIN_ENTRIES, reacher_pretrain

    base = REACHER_PRETRAIN["ae"]
    own = replace(base, max_epochs=12, lr_schedule="warmup-cosine", extra_oracles=("sac",))
    monkeypatch.setitem(REACHER_PRETRAIN_ENTRIES, ("ae", "reacher-noisy", 16), own)
    assert (
        reacher_pretrain("ae", "reacher-noisy", 16) is own and reacher_pretrain("ae", "reacher", 16) is base
    )
    assert own.steps == 3_000 and own.tasks == 32 and own.oracles == ("analytic", "sac")
    spec = get_method("ae", "reacher-noisy")
    assert spec.schedule("reacher-noisy", 16) is own and spec.schedule("reacher-noisy", 48) is base
    config = spec.config("reacher-noisy", 16)
    assert (
        config["trainer"]["max_epochs"] == 12
        and config["model"]["init_args"]["lr_schedule"] == "warmup-cosine"
    )
    data = config["data"]["init_args"]
    assert data["dataset"] == "srlfd/reacher-noisy-k16-train-v0" and data["tasks"] == 32
    assert data["extra_datasets"] == ["srlfd/reacher-noisy-k16-sac-train-v0"]
    (export,) = [c for c in config["trainer"]["callbacks"] if c["class_path"].endswith("ExportEncoder")]
    assert export["init_args"]["quality_dataset"] == "srlfd/reacher-noisy-k16-train-v0"
    plain = spec.config("reacher-noisy", 48)
    assert (
        plain["trainer"]["max_epochs"] == base.max_epochs
        and "extra_datasets" not in plain["data"]["init_args"]
    )
    (export,) = [c for c in plain["trainer"]["callbacks"] if c["class_path"].endswith("ExportEncoder")]
    assert "quality_dataset" not in export["init_args"]  # its own frames are the zoo's
    sac = get_method("srlfd", "reacher").config(
        "reacher", 16, replace(REACHER_PRETRAIN["srlfd"], oracle="sac")
    )
    assert sac["data"]["init_args"]["dataset"] == "srlfd/reacher-k16-sac-train-v0"
    assert get_method("srlfd", "reacher").config("reacher", 16)["trainer"]["max_epochs"] == 24
