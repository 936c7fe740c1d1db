"""``srlfd zoo quality``: an encoder's read-outs of the arm re-measured on any demonstration dataset, and the
``analytic:POLE`` oracles whose demonstrations the study in ``benchmarks/demo_oracles.py`` compares."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from srlfd import oracles
from srlfd.cli import main
from srlfd.errors import SrlfdError

CONFIG = Path(__file__).resolve().parent.parent / "configs" / "reacher" / "srlfd-reacher-s16.yaml"


def test_analytic_pole_is_parsed_and_a_gentler_pole_saturates_less():
    default, gentle = oracles.load("analytic"), oracles.load("analytic:0.8")
    assert (default.pole, default.name) == (0.5, "analytic")
    assert (gentle.pole, gentle.name) == (0.8, "analytic:0.8")
    rng = np.random.default_rng(0)
    state = np.stack([rng.uniform(-np.pi, np.pi, 512), rng.normal(0, 5, 512)] * 2, axis=1)[:, [0, 1, 2, 3]]
    goal = rng.uniform(-0.15, 0.15, (512, 2))
    saturated = [np.mean(np.abs(o.act(state, goal)) > 0.999) for o in (default, gentle)]
    assert saturated[1] < saturated[0]


@pytest.mark.parametrize("name", ["analytic:fast", "analytic:1", "analytic:-0.1"])
def test_bad_pole_says_what_is_allowed(name):
    with pytest.raises(SrlfdError, match=r"\[0, 1\)"):
        oracles.load(name)


@pytest.fixture
def tiny_fit(tmp_path):
    """Two goals x (2 + 1) paths of the analytic oracle, one SRLfD-16 fit of 2 steps exported to the registry."""
    pytest.importorskip("pybullet")
    from srlfd.demos import generate_demos

    generate_demos("reacher", tasks=2, train_paths=2, val_paths=1, seed=0)
    rc = main(
        ["fit", "--config", str(CONFIG), "--data.init_args.dataset=srlfd/reacher-k2-p2v1-train-v0",
         "--data.init_args.tasks=2", "--data.init_args.batch_per_task=4", "--data.init_args.steps_per_epoch=2",
         "--model.init_args.tasks=2", "--trainer.max_epochs=1", "--trainer.accelerator=cpu",
         f"--trainer.logger.init_args.save_dir={tmp_path / 'runs'}"]
    )  # fmt: skip
    assert rc == 0
    return "srlfd-reacher-s16"


def test_zoo_quality_on_the_cards_own_dataset_reproduces_the_card(tiny_fit, capsys):
    from srlfd.registry import load_encoder

    card = load_encoder(tiny_fit, registry="registry").card
    assert main(["zoo", "quality", tiny_fit, "--registry", "registry", "--json"]) == 0
    measured = json.loads(capsys.readouterr().out)[tiny_fit]
    assert measured["dataset"] == card["dataset_id"] == "srlfd/reacher-k2-p2v1-train-v0"
    for key in ("knn_mse", "linear_probe_r2", "knn_probe_r2"):
        assert measured[key] == pytest.approx(card["quality"][key], rel=1e-6)
    assert measured["knn_mse_per_target"] == pytest.approx(card["quality"]["knn_mse_per_target"], rel=1e-6)


def test_zoo_quality_on_other_demonstrations_and_as_a_table(tiny_fit, capsys):
    from srlfd.demos import generate_demos

    (did, _) = generate_demos("reacher", tasks=2, train_paths=3, val_paths=1, seed=5, oracle="analytic:0.8")
    assert did == "srlfd/reacher-k2-p3v1-analytic_0_8-train-v0"  # the id names its oracle
    assert (
        main(
            [
                "zoo",
                "quality",
                tiny_fit,
                "--registry",
                "registry",
                "--dataset",
                did,
            ]
        )
        == 0
    )
    header, row = capsys.readouterr().out.splitlines()
    assert header.split()[:3] == ["name", "dataset", "knn_mse"]
    cells = row.split()
    assert cells[:2] == [tiny_fit, did]
    values = [float(c) for c in cells[2:]]
    assert values[0] == pytest.approx(sum(values[1:7]), abs=4e-3)  # per-target KNN-MSE sums to the total


def test_zoo_quality_refuses_a_validation_id(tiny_fit, capsys):
    assert main(
        ["zoo", "quality", tiny_fit, "--registry", "registry", "--dataset", "srlfd/reacher-k2-p2v1-val-v0"]
    )
    err = capsys.readouterr().err
    assert (
        "not a demonstration training id" in err
        and "srlfd/reacher-k16-train-v0" in err
        and len(err.splitlines()) == 1
    )


def test_zoo_quality_refuses_a_ballistic_encoder(capsys):
    assert main(["zoo", "quality", "srlfd-ballistic-s4-k6"])
    err = capsys.readouterr().err
    assert "not a Reacher frame encoder" in err and len(err.splitlines()) == 1


def test_export_measures_the_card_on_its_quality_dataset(tmp_path, capsys):
    """``ExportEncoder(quality_dataset=…)`` (the zoo entries fitted on other demonstrations than the zoo's frames):
    the card's read-outs are those of ``srlfd zoo quality --dataset`` on that dataset, and the card names it."""
    pytest.importorskip("pybullet")
    from srlfd.demos import generate_demos
    from srlfd.registry import load_encoder

    generate_demos("reacher", tasks=2, train_paths=2, val_paths=1, seed=0)
    (other, _) = generate_demos("reacher", tasks=2, train_paths=3, val_paths=1, seed=5, oracle="analytic:0.8")
    rc = main(
        ["fit", "--config", str(CONFIG), "--data.init_args.dataset=srlfd/reacher-k2-p2v1-train-v0",
         "--data.init_args.tasks=2", "--data.init_args.batch_per_task=4", "--data.init_args.steps_per_epoch=2",
         "--model.init_args.tasks=2", "--trainer.max_epochs=1", "--trainer.accelerator=cpu",
         f"--trainer.callbacks.quality_dataset={other}",  # the config's last callback: ExportEncoder
         f"--trainer.logger.init_args.save_dir={tmp_path / 'runs'}"]
    )  # fmt: skip
    assert rc == 0
    card = load_encoder("srlfd-reacher-s16", registry="registry").card
    assert card["dataset_id"] == "srlfd/reacher-k2-p2v1-train-v0" and card["quality_dataset"] == other
    capsys.readouterr()
    assert (
        main(["zoo", "quality", "srlfd-reacher-s16", "--registry", "registry", "--dataset", other, "--json"])
        == 0
    )
    measured = json.loads(capsys.readouterr().out)["srlfd-reacher-s16"]
    assert measured["knn_mse"] == pytest.approx(card["quality"]["knn_mse"], rel=1e-6)
    assert main(["zoo", "quality", "srlfd-reacher-s16", "--registry", "registry", "--json"]) == 0
    assert (
        json.loads(capsys.readouterr().out)["srlfd-reacher-s16"]["dataset"] == other
    )  # the card's, by default
    own = "srlfd/reacher-k2-p2v1-train-v0"
    assert (
        main(["zoo", "quality", "srlfd-reacher-s16", "--registry", "registry", "--dataset", own, "--json"])
        == 0
    )
    on_own = json.loads(capsys.readouterr().out)["srlfd-reacher-s16"]
    assert on_own["knn_mse"] != pytest.approx(
        card["quality"]["knn_mse"], rel=1e-6
    )  # not the fit's own frames
