"""Ballistic SRLfD pretraining throughput: Lightning ``RecurrentSRLfD`` vs a plain PyTorch loop, and seed ensembles
(:mod:`srlfd.ensemble`) against both, in the same run.

Both train the same model class from the same initial weights with the same Adam (lr 1e-4) on the same batches
(K = 6, S_d = 4, B = 252 paths of 12 positions from :class:`BallisticDataModule`, generated once beforehand). The
Lightning run is ``Trainer.fit`` with logging, checkpointing, validation and progress bar off — what a budget run
adds on top is one validation per epoch (a single 24-path batch) — and, for reference, ``Trainer(barebones=True)``
(Lightning's minimal-overhead mode, which also skips some hooks). Iterations/s excludes warm-up steps; runs
alternate (plain, Lightning, …) and the median of the repeats is reported. ratio = Lightning / plain (target ≥ 0.9).

Also: iterations/s of the datamodule's on-the-fly generation alone (it runs inside every Lightning step of a real
run), and of Lightning fed by the datamodule instead of the prepared list.
Ensembles (``M`` members, K = 6, S_d = 4, each on its own seed's batches, prepared beforehand): model-iterations/s
= M x ensemble steps/s, for the stacked model (:class:`~srlfd.ensemble.EnsembleSRLfD`: batched matmuls) in a plain
loop and under ``Trainer.fit``, against ``torch.func`` (``stack_module_state`` + ``vmap`` over the lone model) and
the stacked step under ``torch.compile``; ratio = model-iterations/s / the plain single-model loop's (target ≥ 3).
One torch thread (``torch.set_num_threads(1)``), CPU: the model is ~1.4 k parameters.
"""

from __future__ import annotations

import copy
import statistics
import time

import torch


def _batches(n: int) -> list[dict[str, torch.Tensor]]:
    from srlfd.datamodules.ballistic import BallisticDataModule

    return list(BallisticDataModule(iterations_per_epoch=n, seed=0).train_dataloader())


def _timed_steps(batches, warm: int, opt, loss_of) -> float:  # type: ignore[no-untyped-def]
    """Optimizer steps/s of ``loss_of(i, batch)`` over ``batches``, the first ``warm`` steps untimed."""
    t0 = 0.0
    for i, batch in enumerate(batches):
        if i == warm:
            t0 = time.perf_counter()
        loss = loss_of(i, batch)
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
    return (len(batches) - warm) / (time.perf_counter() - t0)


def _plain(model, batches, warm: int) -> float:  # type: ignore[no-untyped-def]
    model.train()
    opt = torch.optim.Adam(model.param_groups())
    return _timed_steps(batches, warm, opt, lambda i, b: model._shared_step(b, "train")["loss"])


def _lightning(model, loader, steps: int, warm: int, barebones: bool = False) -> float:  # type: ignore[no-untyped-def]
    import lightning as L

    class Clock(L.Callback):
        t0 = 0.0

        def on_train_batch_start(self, trainer, pl_module, batch, batch_idx):  # type: ignore[no-untyped-def]
            if batch_idx == warm:
                self.t0 = time.perf_counter()

    clock = Clock()
    flags = (
        {"barebones": True}
        if barebones
        else {
            "logger": False,
            "enable_checkpointing": False,
            "enable_progress_bar": False,
            "enable_model_summary": False,
        }
    )
    trainer = L.Trainer(
        max_steps=steps,
        max_epochs=1,
        accelerator="cpu",
        devices=1,
        limit_val_batches=0,
        num_sanity_val_steps=0,
        callbacks=[clock],
        **flags,
    )
    trainer.fit(model, train_dataloaders=loader)
    return (steps - warm) / (time.perf_counter() - clock.t0)


ENSEMBLE_SIZES = (10, 30)
"""Members of the measured ensembles (Table 2a has 10 seeds; the quick reproduction's largest ensemble has 40)."""


def _ensemble_batches(m: int, n: int) -> tuple[object, list[dict[str, torch.Tensor]]]:
    from srlfd.ensemble import EnsembleSRLfD, PretrainEnsembleData, PretrainMember

    members = [PretrainMember(seed, 6, 4) for seed in range(m)]
    data = PretrainEnsembleData(members, n)
    return EnsembleSRLfD(members, lr=1e-4), [data.stacked_batch(0, i) for i in range(n)]


def _ensemble_plain(ens, batches, warm: int, compiled: bool = False) -> float:  # type: ignore[no-untyped-def]
    """Stacked ensemble steps/s in a plain loop (optionally the loss under ``torch.compile``)."""
    params = [p for p, _ in ens.stacked_tensors()]
    opt = torch.optim.Adam(params, lr=1e-4)
    step = torch.compile(ens.training_step) if compiled else ens.training_step
    return _timed_steps(batches, warm, opt, lambda i, b: step(b, i))


def _ensemble_lightning(ens, batches, warm: int) -> float:  # type: ignore[no-untyped-def]
    """Stacked ensemble steps/s under ``Trainer.fit`` (no validation, logger or checkpoint)."""
    from torch.utils.data import DataLoader

    return _lightning(ens, DataLoader(batches, batch_size=None), len(batches), warm)


def _vmap(m: int, batches, warm: int) -> float:  # type: ignore[no-untyped-def]
    """``torch.func``: the lone model's loss vmapped over M stacked copies (``stack_module_state``; the heads through
    ``functional_call`` of the lone ``HeadBank``), on the same batches as the ensemble."""
    from torch.func import functional_call, stack_module_state

    from srlfd.ensemble import _s0
    from srlfd.envs.ballistic import tracking_error
    from srlfd.models.recurrent import RecurrentSRLfD, supervised_targets

    models = []
    for seed in range(m):
        torch.manual_seed(seed)
        models.append(RecurrentSRLfD(tasks=6, state_dim=4))
    params, _ = stack_module_state(models)  # type: ignore[arg-type]
    heads = copy.deepcopy(models[0].heads).to("meta")

    def loss_one(p, obs, group_heads, s0):  # type: ignore[no-untyped-def]
        k, n, n_t, _ = obs.shape
        x, s, states = obs.reshape(k * n, n_t, 2), s0, []
        for t in range(n_t - 1):
            s = torch.nn.functional.linear(
                torch.cat([x[:, t], s], -1), p["phi.linear.weight"], p["phi.linear.bias"]
            )
            states.append(s)
        st = torch.stack(states[1:], dim=1).reshape(k, n * (n_t - 2), -1)
        hp = {name[6:]: v for name, v in p.items() if name.startswith("heads.")}
        pred = functional_call(heads, hp, (st, group_heads)).reshape(k, n, n_t - 2, 2)
        return tracking_error(pred, supervised_targets(obs))

    batched = torch.vmap(loss_one)
    opt = torch.optim.Adam(list(params.values()), lr=1e-4)
    s0s = [_s0(b["s0_seed"].tolist(), 252, [4] * m, [0.02**0.5] * m, 4) for b in batches]
    return _timed_steps(batches, warm, opt, lambda i, b: batched(params, b["obs"], b["heads"], s0s[i]).sum())


def run(quick: bool) -> list[dict]:
    import logging

    from torch.utils.data import DataLoader

    from srlfd.datamodules.ballistic import BallisticDataModule
    from srlfd.models.recurrent import RecurrentSRLfD

    logging.getLogger("lightning.pytorch").setLevel(logging.ERROR)
    torch.set_num_threads(1)
    steps, warm, repeats = (300, 30, 3) if quick else (1500, 100, 5)
    batches = _batches(steps)
    torch.manual_seed(0)
    base = RecurrentSRLfD(tasks=6, state_dim=4, lr=1e-4)
    plain, light, light_dm, bare = [], [], [], []
    for _ in range(repeats):
        plain.append(_plain(copy.deepcopy(base), batches, warm))
        light.append(_lightning(copy.deepcopy(base), DataLoader(batches, batch_size=None), steps, warm))
        bare.append(_lightning(copy.deepcopy(base), DataLoader(batches, batch_size=None), steps, warm, True))
        dm = BallisticDataModule(iterations_per_epoch=steps, seed=0)
        light_dm.append(_lightning(copy.deepcopy(base), dm.train_dataloader(), steps, warm))
    dm = BallisticDataModule(iterations_per_epoch=steps, seed=0)
    t0 = time.perf_counter()
    n = sum(1 for _ in dm.train_dataloader())
    gen_rate = n / (time.perf_counter() - t0)
    p, lt, ld, lb = (statistics.median(x) for x in (plain, light, light_dm, bare))
    rows = [
        {"name": "plain PyTorch loop, iterations/s (B = 252 paths)", "value": p, "unit": "it/s"},
        {
            "name": "Lightning Trainer.fit, same batches, iterations/s",
            "value": lt,
            "unit": "it/s",
            "ratio": lt / p,
        },
        {
            "name": "Lightning Trainer(barebones=True), same batches, iterations/s",
            "value": lb,
            "unit": "it/s",
            "ratio": lb / p,
        },
        {
            "name": "Lightning fed by BallisticDataModule (on-the-fly paths), iterations/s",
            "value": ld,
            "unit": "it/s",
            "ratio": ld / p,
        },
        {
            "name": "BallisticDataModule batch generation alone, batches/s",
            "value": gen_rate,
            "unit": "batches/s",
        },
    ]
    # Seed ensembles: model-iterations/s (M members x steps/s), alternating with a fresh plain single-model run
    # so the ratio compares runs taken under the same load.
    e_steps, e_warm = (120, 20) if quick else (400, 50)
    for m in ENSEMBLE_SIZES:
        ens_base, eb = _ensemble_batches(m, e_steps)
        single, stacked, light_e, vm, comp = [], [], [], [], []
        for _ in range(repeats):
            single.append(_plain(copy.deepcopy(base), batches, warm))
            stacked.append(m * _ensemble_plain(copy.deepcopy(ens_base), eb, e_warm))
            light_e.append(m * _ensemble_lightning(copy.deepcopy(ens_base), eb, e_warm))
            vm.append(m * _vmap(m, eb, e_warm))
        comp.append(m * _ensemble_plain(copy.deepcopy(ens_base), eb, e_warm, compiled=True))
        ps, st, le, v, c = (statistics.median(x) for x in (single, stacked, light_e, vm, comp))
        rows += [
            {
                "name": f"ensemble M={m}: plain single-model loop beside it, iterations/s",
                "value": ps,
                "unit": "it/s",
            },
            {
                "name": f"ensemble M={m}: stacked (batched matmuls), plain loop, model-iterations/s",
                "value": st,
                "unit": "model-it/s",
                "ratio": st / ps,
            },
            {
                "name": f"ensemble M={m}: stacked under Lightning Trainer.fit, model-iterations/s",
                "value": le,
                "unit": "model-it/s",
                "ratio": le / ps,
            },
            {
                "name": f"ensemble M={m}: Lightning / plain loop of the same stacked model",
                "value": le / st,
                "unit": "",
            },
            {
                "name": f"ensemble M={m}: torch.func vmap over stacked lone models, model-iterations/s",
                "value": v,
                "unit": "model-it/s",
                "ratio": v / ps,
            },
            {
                "name": f"ensemble M={m}: stacked under torch.compile (one run), model-iterations/s",
                "value": c,
                "unit": "model-it/s",
                "ratio": c / ps,
            },
        ]
    return rows
