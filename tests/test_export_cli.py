"""ExportEncoder on a tiny model, `srlfd export`, the top-level CLI and parsing of every shipped config."""

from __future__ import annotations

from pathlib import Path

import lightning as L
import pytest
import torch
from lightning.pytorch.callbacks import ModelCheckpoint
from torch.utils.data import DataLoader, TensorDataset

from srlfd.callbacks import ExportEncoder
from srlfd.cli import main
from srlfd.models.base import RepresentationModule
from srlfd.nn import ConvEncoder
from srlfd.registry import load_encoder

REPO = Path(__file__).resolve().parent.parent
SMALL = (36, 36, 3)


class TinyMethod(RepresentationModule):
    """Regresses a fixed target from one frame: enough to exercise training, checkpointing and export."""

    method = "tiny"
    monitor = "val/loss"

    def __init__(self, latent_dim: int = 4, experiment: str = "test", lr: float = 1e-3) -> None:
        super().__init__(experiment=experiment, lr=lr)
        self.save_hyperparameters()
        self.phi = ConvEncoder(latent_dim, obs_shape=SMALL)
        self.head = torch.nn.Linear(latent_dim, 2)

    def encoder(self):
        return self.phi

    def _shared_step(self, batch, stage):
        obs, target = batch
        return {"loss": torch.nn.functional.mse_loss(self.head(self.phi(obs)), target)}


def _loader(n=16, seed=0):
    g = torch.Generator().manual_seed(seed)
    obs = torch.randint(0, 256, (n, *SMALL), dtype=torch.uint8, generator=g)
    return DataLoader(TensorDataset(obs, torch.randn(n, 2, generator=g)), batch_size=8)


class TinyData(L.LightningDataModule):
    dataset_id = "synthetic/tiny-v0"

    def train_dataloader(self):
        return _loader(seed=0)

    def val_dataloader(self):
        return _loader(seed=1)


class SpoilAfterFirstEpoch(L.Callback):
    """Wrecks the weights at the start of every epoch after the first, so the best checkpoint is epoch 0 and the
    final weights are not it (the export must pick the best one, not the last)."""

    def on_train_epoch_start(self, trainer, pl_module):
        if trainer.current_epoch > 0:
            with torch.no_grad():
                for p in pl_module.parameters():
                    p.add_(torch.randn_like(p) * 10)

    def on_train_end(self, trainer, pl_module):
        self.final_phi = pl_module.phi.fc.weight.detach().clone()  # before ExportEncoder reloads the best


def _fit(tmp_path, max_epochs=3, spoil=False):
    L.seed_everything(0)
    model = TinyMethod()
    ckpt = ModelCheckpoint(dirpath=tmp_path / "ckpt", monitor="val/loss", mode="min", save_last=True)
    export = ExportEncoder(registry=str(tmp_path / "zoo"), budget="test")
    callbacks = [ckpt, export, *([SpoilAfterFirstEpoch()] if spoil else [])]
    trainer = L.Trainer(
        max_epochs=max_epochs,
        callbacks=callbacks,
        logger=False,
        enable_progress_bar=False,
        enable_model_summary=False,
    )
    trainer.fit(model, datamodule=TinyData())
    model.spoiler = callbacks[-1] if spoil else None
    return model, ckpt, export


def test_export_callback_exports_best_checkpoint(tmp_path):
    model, ckpt, export = _fit(tmp_path, spoil=True)
    assert export.exported_path == tmp_path / "zoo" / "tiny-test-s8.json"
    loaded = load_encoder("tiny-test-s8", registry=tmp_path / "zoo")
    best_ckpt = torch.load(ckpt.best_model_path, weights_only=True)
    best = best_ckpt["state_dict"]
    # the premise: the best epoch is not the last, so exporting the final weights would fail here
    assert best_ckpt["epoch"] == 0
    assert not torch.equal(model.spoiler.final_phi, best["phi.fc.weight"])
    assert torch.equal(loaded.fc.weight, best["phi.fc.weight"])  # the best epoch, not the last one
    card = loaded.card
    assert card["method"] == "tiny" and card["dataset_id"] == "synthetic/tiny-v0" and card["budget"] == "test"
    assert card["metrics"]["val/loss"] == pytest.approx(float(ckpt.best_model_score), rel=1e-5)
    obs = torch.randint(0, 256, (3, *SMALL), dtype=torch.uint8)
    model.load_state_dict(best)
    assert torch.allclose(model.phi.eval()(obs), loaded(obs))


def test_srlfd_export_command(tmp_path, capsys):
    _, ckpt, _ = _fit(tmp_path, max_epochs=1)
    args = [
        "export",
        ckpt.best_model_path,
        "--name",
        "tiny-test-exported-s8",
        "--registry",
        str(tmp_path / "r2"),
    ]
    # TinyMethod lives in this test file, outside the srlfd packages: refused unless the user opts in.
    assert main(args) == 2
    assert "outside the srlfd packages" in capsys.readouterr().err
    assert main([*args, "--trust-class-path"]) == 0
    assert (
        load_encoder("tiny-test-exported-s8", registry=tmp_path / "r2").card["checkpoint"]
        == ckpt.best_model_path
    )


def test_srlfd_export_refuses_a_non_srlfd_checkpoint(tmp_path, capsys):
    bad = tmp_path / "bad.ckpt"
    torch.save({"state_dict": {}}, bad)
    assert main(["export", str(bad)]) == 2
    assert "not written by `srlfd fit`" in capsys.readouterr().err


def test_top_level_help_and_unknown_command(capsys):
    with pytest.raises(SystemExit) as e:
        main(["--help"])
    assert e.value.code == 0
    out = capsys.readouterr().out
    for cmd in ("fit", "zoo", "transfer", "reproduce", "compare"):
        assert cmd in out
    assert main(["zooo"]) == 2
    assert "did you mean zoo" in capsys.readouterr().err


def test_zoo_list_show_and_markdown(tmp_path, capsys):
    _fit(tmp_path, max_epochs=1)
    assert main(["zoo", "list", "--registry", str(tmp_path / "zoo")]) == 0
    assert "tiny-test-s8" in capsys.readouterr().out
    assert main(["zoo", "list", "--markdown", "--registry", str(tmp_path / "zoo")]) == 0
    md = capsys.readouterr().out.splitlines()
    assert md[0].startswith("| name |") and md[2].startswith("| tiny-test-s8 |")
    assert main(["zoo", "show", "nope", "--registry", str(tmp_path / "zoo")]) == 2
    assert "no encoder named 'nope'" in capsys.readouterr().err


def test_fit_help():
    with pytest.raises(SystemExit) as e:
        main(["fit", "--help"])
    assert e.value.code == 0


# configs/overrides/ holds partial configs layered after a full one; every other YAML must parse alone.
CONFIGS = sorted(p for p in (REPO / "configs").rglob("*.yaml") if "overrides" not in p.parts)


def test_there_are_configs():
    assert CONFIGS, "configs/ holds no YAML"


@pytest.mark.parametrize("config", CONFIGS, ids=lambda p: str(p.relative_to(REPO / "configs")))
def test_every_config_parses(config):
    from srlfd.lightning_cli import SrlfdCLI

    cli = SrlfdCLI(args=["--config", str(config)], run=False)
    assert isinstance(cli.model, RepresentationModule)
    assert isinstance(cli.datamodule, L.LightningDataModule)
