"""Issue 16: the LightningCLI paths a new user touches first.

`srlfd export` on the checkpoints `srlfd fit` writes (every method), a fit from a checkout that never writes the
shipped zoo, a name collision refused before training, fast_dev_run exporting nothing, predict and test.
"""

from __future__ import annotations

import hashlib
import shutil
import sys
from pathlib import Path

import lightning as L
import pytest
import torch
from tiny_reacher import tiny_datamodule

import srlfd.registry
from srlfd.callbacks import ExportEncoder
from srlfd.cli import main
from srlfd.datamodules.ballistic import VAL_Y0, BallisticDataModule
from srlfd.datamodules.reacher import synthetic_demos
from srlfd.errors import SrlfdError
from srlfd.models.recurrent import RecurrentSRLfD
from srlfd.registry import load_encoder, registry_paths, user_registry

REPO = Path(__file__).resolve().parent.parent
QUICK = REPO / "configs" / "ballistic" / "srlfd-quick.yaml"
REACHER = REPO / "configs" / "reacher"
SHIPPED = "srlfd-ballistic-s4-k6"
TINY_FIT = [
    "--trainer.max_epochs=2",
    "--data.init_args.iterations_per_epoch=3",
    "--trainer.enable_model_summary=false",
]


def _fit_args(tmp_path: Path, *extra: str) -> list[str]:
    return [
        "fit",
        "--config",
        str(QUICK),
        f"--trainer.logger.init_args.save_dir={tmp_path / 'runs'}",
        *TINY_FIT,
        *extra,
    ]


def _digest(folder: Path) -> dict[str, str]:
    return {
        p.name: hashlib.sha256(p.read_bytes()).hexdigest() for p in sorted(folder.rglob("*")) if p.is_file()
    }


@pytest.fixture
def checkout(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    """The cwd is a checkout whose ./checkpoints *is* the shipped zoo (one real entry copied), no $SRLFD_REGISTRY,
    and a private per-user data folder."""
    zoo = tmp_path / "checkpoints"
    zoo.mkdir()
    for suffix in (".json", ".safetensors"):
        shutil.copy(REPO / "checkpoints" / f"{SHIPPED}{suffix}", zoo)
    monkeypatch.setattr(srlfd.registry, "shipped_zoo", lambda: zoo)
    monkeypatch.delenv("SRLFD_REGISTRY")
    monkeypatch.setenv("XDG_DATA_HOME", str(tmp_path / "data"))
    monkeypatch.chdir(tmp_path)
    return zoo


# --- item 2: the shipped zoo is never a default target ---------------------------------------------------------
def test_default_write_path_and_search_order(checkout: Path, tmp_path: Path) -> None:
    from srlfd.nn import LinearRecurrentEncoder
    from srlfd.registry import save_encoder

    mine = tmp_path / "data" / "srlfd" / "registry"
    assert user_registry() == mine
    assert registry_paths() == [
        mine,
        tmp_path / "checkpoints",
    ]  # ./checkpoints and the zoo are one folder here
    path = save_encoder(LinearRecurrentEncoder(4), SHIPPED, {"method": "mine"})
    assert path.parent == mine  # the old default: ./checkpoints, i.e. into the shipped zoo
    assert load_encoder(SHIPPED).card["method"] == "mine"  # the user's entry comes first on the search path


def test_fit_from_a_checkout_never_writes_the_zoo(checkout: Path, tmp_path: Path, capsys) -> None:
    before = _digest(checkout)
    assert main(_fit_args(tmp_path)) == 0  # the quick config says overwrite: true
    assert _digest(checkout) == before, "srlfd fit wrote into the shipped zoo"
    exported = tmp_path / "data" / "srlfd" / "registry" / f"{SHIPPED}.json"
    assert exported.is_file()
    assert "also the name of a shipped zoo entry" in capsys.readouterr().out


def test_fast_dev_run_exports_nothing_unless_asked(checkout: Path, tmp_path: Path, capsys) -> None:
    before = _digest(checkout)
    assert main(_fit_args(tmp_path, "--trainer.fast_dev_run=true")) == 0
    assert "no encoder exported" in capsys.readouterr().out
    assert not (tmp_path / "data").exists() and _digest(checkout) == before
    assert main(_fit_args(tmp_path, "--trainer.fast_dev_run=true", "--export.fast_dev_run=true")) == 0
    assert (tmp_path / "data" / "srlfd" / "registry" / f"{SHIPPED}.json").is_file()


def test_fit_without_a_logger_keeps_checkpoints_out_of_the_zoo(checkout: Path, tmp_path: Path) -> None:
    assert main(_fit_args(tmp_path, "--trainer.logger=false")) == 0
    assert not list(checkout.glob("*.ckpt")), "last.ckpt / best.ckpt landed in ./checkpoints"
    assert list((tmp_path / "runs" / "checkpoints").glob("*.ckpt"))


# --- item 3: a collision is refused before the first step, naming the real flag -------------------------------
def test_collision_is_refused_before_training(tmp_path: Path, capsys) -> None:
    assert main(_fit_args(tmp_path)) == 0
    card = tmp_path / "registry" / f"{SHIPPED}.json"
    before = card.read_bytes()
    capsys.readouterr()
    assert (
        main(_fit_args(tmp_path, "--export.overwrite=false", "--trainer.logger.init_args.version=again")) == 2
    )
    err = capsys.readouterr().err
    assert "already exists" in err and "--export.overwrite=true" in err and "Traceback" not in err
    assert not (tmp_path / "runs" / "ballistic" / "srlfd-s4-k6" / "again").exists(), "it trained first"
    assert card.read_bytes() == before
    # the flag it names works
    assert main(_fit_args(tmp_path, "--export.overwrite=true", "--export.name=srlfd-ballistic-s4-k6")) == 0


def test_export_callback_checks_before_the_first_step(tmp_path: Path) -> None:
    from srlfd.nn import LinearRecurrentEncoder
    from srlfd.registry import save_encoder

    save_encoder(LinearRecurrentEncoder(3), "srlfd-ballistic-s3-k2", {}, registry=tmp_path / "zoo")
    model = RecurrentSRLfD(tasks=2, state_dim=3)
    trainer = L.Trainer(
        max_steps=3,
        logger=False,
        enable_checkpointing=False,
        enable_progress_bar=False,
        enable_model_summary=False,
        callbacks=[ExportEncoder(registry=str(tmp_path / "zoo"))],
    )
    with pytest.raises(SrlfdError, match="--export.overwrite=true"):
        trainer.fit(model, datamodule=BallisticDataModule(tasks=2, iterations_per_epoch=3))
    assert trainer.global_step == 0


def test_export_flags_without_an_export_callback_are_refused(tmp_path: Path, capsys) -> None:
    args = _fit_args(tmp_path, "--trainer.callbacks=[]", "--export.overwrite=true")
    assert main(args) == 2
    assert "has no srlfd.callbacks.ExportEncoder" in capsys.readouterr().err


# --- item 1: `srlfd export` of what `srlfd fit` wrote, every method ----------------------------------------------
def _assert_same_encoder(exported: torch.nn.Module, module: torch.nn.Module, obs: torch.Tensor) -> None:
    phi = module.encoder().eval()  # type: ignore[operator]
    with torch.no_grad():
        if getattr(exported, "recurrent", False):
            gen = lambda: torch.Generator().manual_seed(0)  # noqa: E731
            torch.testing.assert_close(
                exported.unroll(obs, generator=gen()), phi.unroll(obs, generator=gen()), rtol=0, atol=0
            )
        else:
            torch.testing.assert_close(exported(obs), phi(obs), rtol=0, atol=0)


def test_export_of_ballistic_fit_checkpoints(tmp_path: Path, capsys) -> None:
    assert main(_fit_args(tmp_path)) == 0
    ckpts = tmp_path / "runs" / "ballistic" / "srlfd-s4-k6" / "seed0-quick" / "checkpoints"
    obs = BallisticDataModule().val_dataloader().dataset[0]["obs"].reshape(-1, 12, 2)
    for which in ("best", "last"):
        ckpt = ckpts / f"{which}.ckpt"
        assert (
            "_class_path" in torch.load(ckpt, weights_only=True)["hyper_parameters"]
        )  # what LightningCLI writes
        name = f"my-ballistic-{which}"
        assert main(["export", str(ckpt), "--name", name, "--registry", str(tmp_path / "myreg")]) == 0
        exported = load_encoder(name, registry=tmp_path / "myreg")
        model = RecurrentSRLfD(tasks=6, state_dim=4)
        model.load_state_dict(torch.load(ckpt, weights_only=True)["state_dict"])
        _assert_same_encoder(exported, model, obs)
        assert exported.card["checkpoint"] == str(ckpt)


REACHER_CONFIGS = [
    "srlfd-reacher-s16.yaml",
    "ae-reacher-s16.yaml",
    "vae-reacher-s16.yaml",
    "pca-reacher-s16.yaml",
    "random-reacher-s16.yaml",
]


@pytest.fixture(scope="module")
def demos():
    return synthetic_demos(2, 2, 6, seed=0), synthetic_demos(2, 2, 6, seed=1)


@pytest.mark.parametrize("config", REACHER_CONFIGS)
def test_export_of_reacher_fit_checkpoints(config: str, demos, tmp_path: Path) -> None:
    """The module and trainer LightningCLI builds from the shipped config (so the checkpoint's hyperparameters
    carry ``_class_path`` / ``_instantiator``), fitted on tiny synthetic demonstrations."""
    from srlfd.lightning_cli import SrlfdCLI

    args = [
        "--config",
        str(REACHER / config),
        f"--trainer.logger.init_args.save_dir={tmp_path / 'runs'}",
        "--trainer.accelerator=cpu",
        "--trainer.devices=1",
        "--trainer.precision=32-true",
        "--trainer.enable_model_summary=false",
    ]
    if not config.startswith("random"):
        args.append("--trainer.max_epochs=1")
    if config.startswith("srlfd"):
        args.append("--model.init_args.tasks=2")
    cli = SrlfdCLI(args=args, run=False)
    dm = tiny_datamodule(demos, cli.datamodule.mode)
    cli.trainer.fit(cli.model, datamodule=dm)
    last = tmp_path / "last.ckpt"
    cli.trainer.save_checkpoint(last)
    best = getattr(cli.trainer.checkpoint_callback, "best_model_path", "")
    obs = torch.from_numpy(demos[1].pixels[:5])
    for ckpt in [last, *([Path(best)] if best else [])]:
        hparams = torch.load(ckpt, weights_only=True)["hyper_parameters"]
        assert "_class_path" in hparams
        name = f"mine-{ckpt.stem}"
        assert main(["export", str(ckpt), "--name", name, "--registry", str(tmp_path / "myreg")]) == 0
        exported = load_encoder(name, registry=tmp_path / "myreg")
        cli.model.load_state_dict(torch.load(ckpt, weights_only=True)["state_dict"])
        _assert_same_encoder(exported, cli.model, obs)


@pytest.mark.parametrize(
    ("payload", "message"),
    [
        (b"", "cannot read checkpoint"),
        ({"srlfd_class_path": "srlfd.nn.ConvEncoder", "state_dict": {}, "hyper_parameters": {}}, "not a"),
        (
            {
                "srlfd_class_path": "srlfd.models.recurrent.RecurrentSRLfD",
                "state_dict": {},
                "hyper_parameters": {"tasks": 2},
            },
            "weights do not fit",
        ),
        (
            {
                "srlfd_class_path": "srlfd.models.recurrent.RecurrentSRLfD",
                "state_dict": {},
                "hyper_parameters": {"no_such_arg": 2},
            },
            "cannot build",
        ),
    ],
    ids=["empty-file", "not-a-method", "missing-keys", "unknown-hparam"],
)
def test_export_of_a_bad_checkpoint_is_one_line(payload, message: str, tmp_path: Path, capsys) -> None:
    ckpt = tmp_path / "bad.ckpt"
    if isinstance(payload, bytes):
        ckpt.write_bytes(payload)
    else:
        torch.save(payload, ckpt)
    assert main(["export", str(ckpt), "--registry", str(tmp_path / "r")]) == 2
    err = capsys.readouterr().err
    assert message in err and "Traceback" not in err and len(err.strip().splitlines()) == 1


# --- item 5: predict emits states, test uses a held-out split --------------------------------------------------
def test_predict_writes_encoder_states(tmp_path: Path, capsys) -> None:
    assert main(_fit_args(tmp_path)) == 0
    best = tmp_path / "runs" / "ballistic" / "srlfd-s4-k6" / "seed0-quick" / "checkpoints" / "best.ckpt"
    capsys.readouterr()
    args = [
        "predict",
        "--config",
        str(QUICK),
        f"--trainer.logger.init_args.save_dir={tmp_path / 'runs'}",
        "--trainer.logger.init_args.version=predict",
        f"--ckpt_path={best}",
    ]
    assert main(args) == 0  # the old code: "Trainer.predict requires forward"
    path = tmp_path / "runs" / "ballistic" / "srlfd-s4-k6" / "predict" / "predictions.pt"
    assert f"wrote predictions to {path}" in capsys.readouterr().out
    out = torch.load(path, weights_only=True)
    n = 6 * 16  # every oracle on the test split's launch heights
    assert out["states"].shape == (n, 12, 4) and out["obs"].shape == (n, 12, 2) and out["heads"].shape == (n,)
    model = RecurrentSRLfD(tasks=6, state_dim=4)
    model.load_state_dict(torch.load(best, weights_only=True)["state_dict"])
    expected = model.phi.unroll(out["obs"], generator=torch.Generator().manual_seed(0))
    torch.testing.assert_close(out["states"], expected)


def test_ballistic_test_split_is_held_out() -> None:
    dm = BallisticDataModule(tasks=3, iterations_per_epoch=2)
    val = next(iter(dm.val_dataloader()))
    test = next(iter(dm.test_dataloader()))  # the old code returned the validation set
    assert test["obs"].shape[1] != val["obs"].shape[1] or not torch.equal(test["obs"], val["obs"])
    y0 = test["obs"][:, :, 0, 1]
    assert not any(torch.isclose(y0, torch.tensor(v)).any() for v in VAL_Y0), (
        "test paths start on the val grid"
    )
    train = next(iter(dm.train_dataloader()))
    assert not torch.isin(y0.flatten(), train["obs"][:, :, 0, 1].flatten()).any()
    again = next(iter(BallisticDataModule(tasks=3, iterations_per_epoch=2).test_dataloader()))
    assert torch.equal(again["obs"], test["obs"])  # a fixed split: a function of the seed


def test_srlfd_test_on_ballistic_reports_test_metrics(tmp_path: Path) -> None:
    from srlfd.lightning_cli import SrlfdCLI

    cli = SrlfdCLI(
        args=["--config", str(QUICK), "--trainer.logger=false", "--trainer.enable_model_summary=false"],
        run=False,
    )
    test = cli.trainer.test(cli.model, datamodule=cli.datamodule, verbose=False)[0]
    val = cli.trainer.validate(cli.model, datamodule=cli.datamodule, verbose=False)[0]
    assert set(test) == {"test/loss", "test/tracking_error"}
    assert test["test/tracking_error"] != pytest.approx(val["val/tracking_error"], rel=1e-6)


def test_srlfd_test_on_reacher_says_there_is_no_test_split(tmp_path: Path, capsys) -> None:
    args = [
        "test",
        "--config",
        str(REACHER / "srlfd-reacher-s16.yaml"),
        f"--trainer.logger.init_args.save_dir={tmp_path / 'runs'}",
    ]
    assert main(args) == 2  # the old code re-ran validation and called it test
    err = capsys.readouterr().err
    assert "no test split" in err and "srlfd validate" in err and "Traceback" not in err


# --- item 6: a model/data mismatch is one line naming the fix --------------------------------------------------
def test_tasks_mismatch_is_one_line(tmp_path: Path, capsys) -> None:
    args = [
        "fit",
        "--config",
        str(REACHER / "srlfd-reacher-s16.yaml"),
        "--data.init_args.tasks=2",
        f"--trainer.logger.init_args.save_dir={tmp_path / 'runs'}",
    ]
    assert main(args) == 2
    err = capsys.readouterr().err
    assert "--model.init_args.tasks=2" in err and "Traceback" not in err
    assert not (tmp_path / "registry").exists()


@pytest.mark.parametrize(
    ("extra", "named"),
    [
        (["--model.init_args.bogus=3"], "Option 'bogus' is not accepted"),
        (["--trainer.max_epochs=abc"], 'Parser key "trainer.max_epochs"'),
        (["--no-such-flag=1"], "unrecognized arguments: --no-such-flag"),
        (["--config", "missing.yaml"], "File does not exist"),
        (["--model=srlfd.models.NoSuchMethod"], "NoSuchMethod"),
    ],
    ids=["unknown-init-arg", "bad-type", "unknown-flag", "missing-config", "unknown-class"],
)
def test_a_bad_fit_key_is_one_line(extra: list[str], named: str, tmp_path: Path, capsys) -> None:
    """A mistyped key, value or path is one line naming it and the reason, not jsonargparse's 40-line usage
    and nested union report (what `srlfd fit` printed before)."""
    args = ["fit", "--config", str(REACHER / "srlfd-reacher-s16.yaml"), *extra]
    with pytest.raises(SystemExit) as stop:
        main(args)
    assert stop.value.code == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1, err
    assert err.startswith("srlfd fit: error: ") and named in err and "usage:" not in err
    assert "Expected a <class 'NoneType'>" not in err  # the union's None branch is noise


@pytest.mark.parametrize(
    ("build", "message"),
    [
        (lambda: RecurrentSRLfD(lr_schedule="nope"), "lr_schedule"),
        (lambda: __import__("srlfd.models.srlfd", fromlist=["x"]).MultiHeadSRLfD(state_dim=5), "even"),
        (lambda: __import__("srlfd.models.autoencoder", fromlist=["x"]).VAE(beta=-1.0), "beta"),
        (lambda: BallisticDataModule(iterations_per_epoch=0), "iterations_per_epoch"),
    ],
    ids=["lr-schedule", "odd-state", "negative-beta", "no-iterations"],
)
def test_bad_values_raise_the_projects_error(build, message: str) -> None:
    with pytest.raises(SrlfdError, match=message):
        build()


def test_batch_for_a_missing_head_raises_the_projects_error() -> None:
    model = RecurrentSRLfD(tasks=2, state_dim=3)
    batch = next(iter(BallisticDataModule(tasks=3, iterations_per_epoch=1).val_dataloader()))
    with pytest.raises(SrlfdError, match="tasks"):
        model._shared_step(batch, "val")


# --- item 13 (part): a closed pipe is not a traceback ----------------------------------------------------------
def test_zoo_show_into_a_closed_pipe(tmp_path: Path) -> None:
    import os
    import subprocess
    import sys

    from srlfd.nn import LinearRecurrentEncoder
    from srlfd.registry import save_encoder

    # a card larger than a pipe's buffer, so the writer is still writing when `head` leaves
    save_encoder(LinearRecurrentEncoder(2), "big-card-s2", {"note": "x" * 300_000}, registry=tmp_path / "big")
    cmd = f"{sys.executable} -m srlfd.cli zoo show big-card-s2 --registry {tmp_path / 'big'} | head -c 5"
    proc = subprocess.run(
        cmd,
        shell=True,
        capture_output=True,
        text=True,
        timeout=120,
        env={**os.environ, "OMP_NUM_THREADS": "1"},
    )
    assert proc.stdout == '{\n  "'
    assert "Traceback" not in proc.stderr and "BrokenPipeError" not in proc.stderr, proc.stderr


def test_the_recorded_command_is_what_main_received(monkeypatch, tmp_path, capsys) -> None:
    """Cards, datasets and oracles record ``srlfd.runs.invocation()``: the arguments ``srlfd.cli.main`` got, not
    the host process's ``sys.argv`` (under pytest or ``python -m srlfd.cli`` that is not an srlfd command line;
    the oracle command used to write ``srlfd <sys.argv[2:]>`` whatever ran it)."""
    import srlfd.runs
    from srlfd.cli import main
    from srlfd.runs import invocation

    monkeypatch.setattr(srlfd.runs, "_INVOKED", None)
    monkeypatch.setattr(sys, "argv", ["/usr/bin/myscript.py", "--flag", "a b"])
    assert invocation() == "myscript.py --flag 'a b'"  # a script calling the library: its own command line
    assert main(["zoo", "list", "--registry", str(tmp_path / "my zoo")]) == 0
    assert invocation() == f"srlfd zoo list --registry '{tmp_path / 'my zoo'}'"


# --- the README's `srlfd fit --config configs/…` from any folder ------------------------------------------------


def test_fit_config_of_the_readme_runs_from_another_folder(tmp_path: Path, monkeypatch, capsys) -> None:
    """`--config configs/…` names the checkout's folder; run elsewhere (a pip install, another cwd), it is the copy
    installed with the package, said on stderr; a config of this folder, or an absolute path, is used as given, and
    a name the package lacks is left for LightningCLI's own error. No LightningCLI warning about ``args=``."""
    import warnings

    from srlfd.cli import installed_config_args

    monkeypatch.chdir(tmp_path)
    monkeypatch.setattr(sys, "argv", ["srlfd", "fit", "--config", "configs/ballistic/srlfd-quick.yaml"])
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # any warning fails, the `args=` one among them
        with pytest.raises(SystemExit) as exit_:
            main(["fit", "--config", "configs/ballistic/srlfd-quick.yaml", "--print_config"])
    assert exit_.value.code in (0, None)
    out, err = capsys.readouterr()
    assert "seed_everything: 0" in out and "using the installed copy" in err
    installed = Path(installed_config_args(["fit", "--config=configs/reacher/srlfd-reacher-s16.yaml"])[1][9:])
    assert installed.is_file() and installed.read_bytes() == (REACHER / "srlfd-reacher-s16.yaml").read_bytes()
    assert installed_config_args(["fit", "-c", "configs/nope.yaml"]) == ["fit", "-c", "configs/nope.yaml"]
    own = tmp_path / "configs" / "ballistic" / "srlfd-quick.yaml"
    own.parent.mkdir(parents=True)
    own.write_text("seed_everything: 7\n")
    args = ["fit", "--config", "configs/ballistic/srlfd-quick.yaml"]
    assert installed_config_args(args) == args
