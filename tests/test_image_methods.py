"""Every Reacher config fits and exports on tiny synthetic demonstrations; exported encoders reload by name."""

from __future__ import annotations

from pathlib import Path

import pytest
import torch

from srlfd.datamodules.reacher import ReacherDemoDataModule, synthetic_demos
from srlfd.registry import load_encoder

CONFIG_DIR = Path(__file__).resolve().parent.parent / "configs" / "reacher"
TASKS = 2


@pytest.fixture(scope="module")
def demos():
    return synthetic_demos(TASKS, 2, 6, seed=0), synthetic_demos(TASKS, 2, 6, seed=1)


def _datamodule(demos, **kw) -> ReacherDemoDataModule:
    train, val = demos
    return ReacherDemoDataModule.from_arrays(
        train, val, dataset="synthetic/reacher-k2-train-v0", tasks=TASKS, **kw
    )


def _quiet_trainer(**kw):
    """A CPU Lightning Trainer that writes and prints nothing."""
    import lightning as L

    return L.Trainer(
        logger=False,
        enable_checkpointing=False,
        enable_progress_bar=False,
        enable_model_summary=False,
        accelerator="cpu",
        **kw,
    )


def test_config_files_match_generator():
    from srlfd.configs.reacher.generate import all_configs

    expected = all_configs()  # the shipped methods only (not the toy one registered below)
    assert len(expected) == 20
    for name, text in expected.items():
        path = CONFIG_DIR / name
        assert path.is_file(), f"{path} missing: run `python -m srlfd.configs.reacher.generate`"
        assert path.read_text() == text, f"{path} differs from the generator: rerun it"


@pytest.mark.parametrize("name", sorted(p.name for p in CONFIG_DIR.glob("*.yaml")))
def test_config_parses_alone(name):
    from srlfd.lightning_cli import SrlfdCLI
    from srlfd.models.registry import get_method

    cli = SrlfdCLI(args=["--config", str(CONFIG_DIR / name), "--trainer.logger=false"], run=False)
    method, rest = name.split("-", 1)
    assert cli.model.method == method
    experiment, s = rest.removesuffix(".yaml").rsplit("-s", 1)
    assert cli.model.export_name() == f"{method}-{experiment}-s{s}"
    schedule = get_method(method, experiment).schedule(experiment, int(s))
    dataset, extra = schedule.datasets(experiment) if schedule else (f"srlfd/{experiment}-k16-train-v0", [])
    assert cli.datamodule.dataset_id == dataset and list(cli.datamodule.extra_datasets) == extra
    assert cli.datamodule.val_dataset_id == dataset.replace("-train-", "-val-")


def _fit_cases() -> list[tuple[str, str, int]]:
    """(method, experiment, S): every registered Reacher method once (the toy one of ``toy_method.py`` too), the
    experiment / size cycling so both experiments and both sizes are fitted (the variants only change two
    numbers of the config, checked above)."""
    from srlfd.models.registry import PAPER_STATE_DIMS, REACHER_EXPERIMENTS, method_specs

    combos = [(e, s) for s in PAPER_STATE_DIMS["reacher"] for e in REACHER_EXPERIMENTS]
    specs = [s for s in method_specs() if set(s.experiments) & set(REACHER_EXPERIMENTS)]
    return [(spec.name, *combos[i % len(combos)]) for i, spec in enumerate(specs)]


import toy_method  # noqa: E402,F401  (registers the toy method, so the parametrised tests below cover it)

FIT_CASES = _fit_cases()


def test_fit_cases_cover_every_method():
    from srlfd.models.registry import list_methods

    assert (
        {m for m, _, _ in FIT_CASES}
        == set(list_methods("reacher"))
        >= {"srlfd", "ae", "vae", "pca", "random"}
    )
    assert "toy" in {m for m, _, _ in FIT_CASES}


@pytest.mark.parametrize(("method", "experiment", "state_dim"), FIT_CASES)
def test_config_fits_and_exports(method, experiment, state_dim, demos, tmp_path, monkeypatch):
    """The method's generated config (the file under configs/reacher/ for a shipped method) fits a few steps on
    synthetic demonstrations and exports an encoder whose card has the validation loss and quality read-outs."""
    from srlfd.configs.reacher.generate import render
    from srlfd.lightning_cli import SrlfdCLI
    from srlfd.models.registry import get_method

    torch.set_num_threads(1)
    spec = get_method(method, experiment)
    config = tmp_path / f"{method}-{experiment}-s{state_dim}.yaml"
    config.write_text(render(spec, experiment, state_dim))
    registry = tmp_path / "zoo"
    monkeypatch.setenv("SRLFD_REGISTRY", str(registry))
    args = [
        "--config",
        str(config),
        f"--trainer.logger.init_args.save_dir={tmp_path / 'runs'}",
        "--trainer.accelerator=cpu",
        "--trainer.devices=1",
    ]
    if spec.training != "none":
        args += ["--trainer.max_epochs=1"]
    if "tasks" in spec.config(experiment, state_dim)["model"]["init_args"]:
        args += [f"--model.init_args.tasks={TASKS}"]
    cli = SrlfdCLI(args=args, run=False)
    for callback in cli.trainer.callbacks:  # the synthetic frames stand in for the zoo's here
        if getattr(callback, "quality_dataset", None):
            callback.quality_dataset = None
    dm = _datamodule(
        demos,
        mode=cli.datamodule.mode,
        batch_per_task=4,
        image_batch_size=24,
        val_batch_size=16,
        steps_per_epoch=2,
    )
    cli.trainer.fit(cli.model, datamodule=dm)
    module = cli.model
    exported = module.export_name()
    assert exported == f"{method}-{experiment}-s{state_dim}"
    card_path = registry / f"{exported}.json"
    assert card_path.is_file(), f"ExportEncoder did not write {card_path}"

    enc = load_encoder(exported)
    card = enc.card
    assert card["method"] == module.method == method
    assert card["dataset_id"] == "synthetic/reacher-k2-train-v0"
    assert card["state_dim"] == state_dim
    for key in ("linear_probe_r2", "knn_mse", "gt_correlation"):
        assert isinstance(card["quality"][key], float), f"{key} missing from the card's quality"
    if spec.training != "none":
        assert "val/loss" in card["metrics"]
    if spec.training == "steps":
        assert card["global_step"] == 2
    if method == "pca":  # fitted (global_step counts optimiser steps; PCA has none)
        assert 0 < card["quality"]["explained_variance"] <= 1
        assert float(enc.components.abs().sum()) > 0
    if method in ("ae", "vae"):  # a grid of originals vs reconstructions went to TensorBoard
        from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

        events = EventAccumulator(str(cli.trainer.logger.log_dir))
        events.Reload()
        assert "val/reconstructions" in events.Tags()["images"]
    # Exported weights reproduce the trained module's encoder exactly.
    batch = torch.from_numpy(demos[1].pixels[:5])
    phi = module.encoder().eval()
    with torch.no_grad():
        torch.testing.assert_close(enc(batch), phi(batch))
    assert not any(p.requires_grad for p in enc.parameters())


def test_srlfd_learns_and_validates_per_head(demos):
    """Imitation loss goes down on the demonstrations it fits; validation reports one loss per head and their mean."""

    from srlfd.models.srlfd import MultiHeadSRLfD

    torch.set_num_threads(1)
    dm = _datamodule((demos[0], demos[0]), batch_per_task=8, steps_per_epoch=30, val_batch_size=7)
    model = MultiHeadSRLfD(state_dim=16, tasks=TASKS, init_seed=0)
    dm.setup("fit")
    before = model.evaluate(dm.val_dataloader())
    trainer = _quiet_trainer(max_epochs=1)
    trainer.fit(model, dm)
    after = model.evaluate(dm.val_dataloader())
    assert set(after) == {"val/loss", *(f"val/loss_head{k}" for k in range(TASKS))}
    assert after["val/loss"] == pytest.approx(sum(after[f"val/loss_head{k}"] for k in range(TASKS)) / TASKS)
    assert after["val/loss"] < before["val/loss"]
    assert float(trainer.callback_metrics["val/loss"]) == pytest.approx(after["val/loss"], rel=1e-5)


def test_srlfd_param_groups_and_task_mismatch(demos):
    from srlfd.models.srlfd import MultiHeadSRLfD

    model = MultiHeadSRLfD(state_dim=48, tasks=TASKS)
    groups = model.param_groups()
    assert [g["lr"] for g in groups] == [1e-4, 1e-3]
    assert model.phi.latent_dim == 24 and model.export_name() == "srlfd-reacher-s48"
    dm = _datamodule(demos, batch_per_task=4)
    dm.setup()
    batch = next(iter(dm.train_dataloader()))
    small = MultiHeadSRLfD(state_dim=16, tasks=1)
    from srlfd.errors import SrlfdError

    with pytest.raises(SrlfdError, match="--model.init_args.tasks"):  # the project's error, not an assert
        small.predict_actions(batch)


def test_decoder_shapes_and_vae_mean_export():
    from srlfd.models.autoencoder import VAE, ConvDecoder

    for shape in [(64, 64, 3), (48, 40, 3)]:
        dec = ConvDecoder(8, shape)
        assert dec(torch.zeros(2, 8)).shape == (2, *shape)
    vae = VAE(state_dim=16, init_seed=0).eval()
    obs = torch.randint(0, 256, (3, 64, 64, 3), dtype=torch.uint8)
    h = vae.phi.conv(obs.permute(0, 3, 1, 2).float() / 255)
    torch.testing.assert_close(vae.encoder()(obs), vae.phi.fc(h))  # the export is the posterior mean
    assert vae.hparams.beta == 1.0 and type(vae.encoder()).__name__ == "ConvEncoder"


def test_pca_layer_matches_sklearn(demos):
    """Fitted through Lightning, the PCA layer spans the same subspace as a batch PCA of the same frames."""
    import lightning as L
    import numpy as np
    from sklearn.decomposition import PCA as SkPCA

    from srlfd.models.pca import PCA

    train = demos[0]
    dm = _datamodule(demos, mode="images", image_batch_size=len(train.pixels))  # one batch = exact PCA
    model = PCA(state_dim=8)
    L.Trainer(
        max_epochs=1,
        logger=False,
        enable_checkpointing=False,
        enable_progress_bar=False,
        enable_model_summary=False,
        accelerator="cpu",
    ).fit(model, dm)
    x = train.pixels.reshape(len(train.pixels), -1).astype(np.float64) / 255
    ref = SkPCA(n_components=4, svd_solver="full").fit(x)
    comps = model.phi.components.double().numpy()
    np.testing.assert_allclose(np.abs(comps @ ref.components_.T), np.eye(4), atol=1e-3)
    np.testing.assert_allclose(model.phi.mean.double().numpy(), ref.mean_, atol=1e-5)
    z = model.phi(torch.from_numpy(train.pixels[:4])).double().numpy()
    np.testing.assert_allclose(np.abs(z), np.abs(ref.transform(x[:4])), atol=1e-3)


def test_streaming_pca_matches_sklearn_incremental_pca():
    import numpy as np
    from sklearn.decomposition import IncrementalPCA

    from srlfd.models.pca import StreamingPCA

    rng = np.random.default_rng(0)
    x = rng.normal(size=(300, 40)) @ rng.normal(size=(40, 40)) + rng.normal(size=40)  # correlated features
    ours, ref = StreamingPCA(5), IncrementalPCA(n_components=5)
    for a in range(0, 300, 64):
        ours.partial_fit(torch.from_numpy(x[a : a + 64]))
        ref.partial_fit(x[a : a + 64])
    np.testing.assert_allclose(ours.mean_.numpy(), ref.mean_, atol=1e-10)
    np.testing.assert_allclose(ours.singular_values_.numpy(), ref.singular_values_, rtol=1e-8)
    np.testing.assert_allclose(ours.components_.numpy(), ref.components_, atol=1e-7)
    np.testing.assert_allclose(
        ours.explained_variance_ratio_.numpy(), ref.explained_variance_ratio_, rtol=1e-8
    )


def _dead_after_first_step(model) -> None:
    """Kill φ the way a too-large early Adam step does: every last-conv ReLU off for every frame."""
    last = [m for m in model.phi.conv if isinstance(m, torch.nn.Conv2d)][-1]
    with torch.no_grad():
        last.bias.fill_(-1e4)


@pytest.mark.parametrize("death", ["relu", "nan", None])
def test_dead_encoder_stops_the_fit_with_the_fix(demos, death):
    """A φ that gives every frame the same state (or NaN) stops the fit at its first validation, naming the fix."""
    import lightning as L

    from srlfd.callbacks import DeadEncoderStop
    from srlfd.errors import SrlfdError
    from srlfd.models.srlfd import MultiHeadSRLfD

    torch.set_num_threads(1)

    class Kill(L.Callback):
        def on_train_batch_end(self, trainer, pl_module, *args) -> None:
            if death == "relu":
                _dead_after_first_step(pl_module)
            elif death == "nan":
                with torch.no_grad():
                    pl_module.phi.fc.weight.fill_(float("nan"))

    dm = _datamodule(demos, batch_per_task=4, steps_per_epoch=2, val_batch_size=8)
    trainer = _quiet_trainer(max_epochs=2, callbacks=[Kill(), DeadEncoderStop()])
    model = MultiHeadSRLfD(state_dim=16, tasks=TASKS, init_seed=0)
    if death is None:
        trainer.fit(model, dm)
        assert trainer.current_epoch == 2
        return
    match = (
        "encoder died after 2 steps.*--seed_everything.*warmup-cosine"
        if death == "relu"
        else "not finite.*diverged"
    )
    with pytest.raises(SrlfdError, match=match):
        trainer.fit(model, dm)


def test_srlfd_weight_decay_makes_it_adamw_on_both_groups():
    from types import SimpleNamespace

    from srlfd.errors import ConfigError
    from srlfd.models.srlfd import MultiHeadSRLfD

    plain = MultiHeadSRLfD(state_dim=16, tasks=TASKS, lr_schedule="constant")
    assert type(plain.configure_optimizers()) is torch.optim.Adam  # the paper's optimiser, unchanged
    model = MultiHeadSRLfD(state_dim=16, tasks=TASKS, weight_decay=0.5, lr_schedule="cosine")
    model.trainer = SimpleNamespace(estimated_stepping_batches=10)  # what the cosine schedule reads
    opt = model.configure_optimizers()["optimizer"]
    assert type(opt) is torch.optim.AdamW
    assert [g["weight_decay"] for g in opt.param_groups] == [0.5, 0.5]
    assert [g["lr"] for g in opt.param_groups] == [1e-4, 1e-3]
    with pytest.raises(ConfigError, match="weight_decay must be >= 0"):
        MultiHeadSRLfD(state_dim=16, tasks=TASKS, weight_decay=-1.0)


def test_srlfd_warmup_cosine_ramps_both_rates_then_anneals_them():
    from types import SimpleNamespace

    from srlfd.models.srlfd import MultiHeadSRLfD
    from srlfd.optim import WARMUP_FRACTION

    model = MultiHeadSRLfD(
        state_dim=16, tasks=TASKS, lr_encoder=2e-3, lr_heads=2e-3, lr_schedule="warmup-cosine"
    )
    total = 400
    model.trainer = SimpleNamespace(estimated_stepping_batches=total)
    out = model.configure_optimizers()
    opt, sched = out["optimizer"], out["lr_scheduler"]["scheduler"]
    assert out["lr_scheduler"]["interval"] == "step"
    ramp = round(WARMUP_FRACTION * total)
    rates = []
    for _ in range(total):
        rates.append([g["lr"] for g in opt.param_groups])
        opt.step()
        sched.step()
    first, peak, last = rates[0][0], rates[ramp][0], rates[-1][0]
    assert first == pytest.approx(2e-5)  # starts at 1 % of the peak, not at the peak
    phi = [r[0] for r in rates]
    assert all(a < b for a, b in zip(phi[:ramp], phi[1 : ramp + 1], strict=True))  # rises every step
    assert peak == pytest.approx(2e-3) and max(r[0] for r in rates) == pytest.approx(2e-3)
    assert all(a >= b for a, b in zip(phi[ramp:-1], phi[ramp + 1 :], strict=True))  # then only falls
    assert last < 1e-6
    assert all(e == h for e, h in rates)  # φ and the heads share the schedule
    # the plain cosine starts at the peak: what the warm-up changes
    model.hparams.lr_schedule = "cosine"
    assert model.configure_optimizers()["optimizer"].param_groups[0]["lr"] == pytest.approx(2e-3)
