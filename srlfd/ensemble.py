"""Seed ensembles for the ballistic experiment: N members trained in one Lightning run as one vectorised model.

A member is one run of the recurrent SRLfD pretraining (:class:`EnsembleSRLfD`) or of a tracker
(:class:`EnsembleTracker`): its own seed's data stream, its own initial weights, its own early stopping and best
weights, its own result. The members' parameters are stacked on a leading member axis ``M`` and every layer is one
batched matmul (``torch.baddbmm``) over the members, so a step costs one model's Python and Lightning overhead
instead of M: these models have ~1.4 k parameters and a lone step is overhead-bound (``python -m benchmarks
ballistic`` measures the gain).

Members of different sizes share one ensemble by zero padding: state size S (and the number of heads K, the
tracker's hidden width) are padded to the largest member's. A padded weight multiplies a zero input or feeds a
zero-weighted unit, so its gradient is exactly 0 and Adam leaves it at 0 (Adam is element-wise; with a zero
gradient its moments stay 0): a member computes what it computes alone, up to the summation order of the batched
kernels. Every member is built by the code that builds a lone run, under the same seeding, and then copied in; the
s_0 draws come from the batch's ``s0_seed`` (:func:`srlfd.datamodules.ballistic.draw_s0_seed`), so the lone run and
the member draw the same numbers. ``tests/test_ensemble.py`` checks that a member's validation curve and weights
equal the lone run's after a few hundred iterations (float32, relative 1e-4).

Shapes: ``M`` members, ``S`` the padded state size, ``T`` positions per path (12), ``N`` paths.
"""

from __future__ import annotations

import copy
import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import lightning as L
import torch
from torch import Tensor, nn
from torch.nn import functional as F
from torch.utils.data import DataLoader

from srlfd.datamodules.ballistic import (
    BallisticDataModule,
    BallisticTrackerDataModule,
    EpochIterations,
    _generator,
)
from srlfd.envs.ballistic import tracking_error, trajectories
from srlfd.errors import ConfigError
from srlfd.models.recurrent import RecurrentSRLfD
from srlfd.nn import HeadBank, LinearRecurrentEncoder
from srlfd.optim import adam_with_schedule

__all__ = [
    "EnsembleSRLfD",
    "EnsembleTracker",
    "MemberBook",
    "PretrainEnsembleData",
    "StackedMLP",
    "StackedPhi",
    "TrackerEnsembleData",
    "TrackerMember",
    "fit_ensemble",
]

LEAKY_SLOPE = 0.01
"""Negative slope of LeakyReLU (PyTorch's default, as in the lone heads and psi_new)."""


# ----------------------------------------------------------------------------------------------- stacked layers


class StackedPhi(nn.Module):
    """M linear recurrent encoders ``s_t = W [o_t, s_{t-1}] + b`` padded to state size ``S``.

    ``weight (M, 2 + S, S)`` (input rows: the 2 position coordinates, then the state), ``bias (M, 1, S)``.
    Trainable (parameters) or frozen (buffers, no gradient).
    """

    weight: Tensor
    bias: Tensor

    def __init__(self, encoders: Sequence[LinearRecurrentEncoder], trainable: bool) -> None:
        super().__init__()
        if not encoders:
            raise ConfigError("StackedPhi needs at least one encoder")
        self.sizes = [int(e.latent_dim) for e in encoders]
        self.s0_std = [float(e.s0_std) for e in encoders]
        obs_dim = int(encoders[0].obs_shape[0])
        s_max = max(self.sizes)
        w = torch.zeros(len(encoders), obs_dim + s_max, s_max)
        b = torch.zeros(len(encoders), 1, s_max)
        for m, enc in enumerate(encoders):
            s = self.sizes[m]
            lw = enc.linear.weight.detach()  # (S_m, obs_dim + S_m), nn.Linear's (out, in)
            w[m, :obs_dim, :s] = lw[:, :obs_dim].T
            w[m, obs_dim : obs_dim + s, :s] = lw[:, obs_dim:].T
            b[m, 0, :s] = enc.linear.bias.detach()
        self.obs_dim = obs_dim
        self.trainable = trainable
        if trainable:
            self.weight = nn.Parameter(w)
            self.bias = nn.Parameter(b)
        else:
            self.register_buffer("weight", w)
            self.register_buffer("bias", b)

    @property
    def state_size(self) -> int:
        return int(self.weight.shape[-1])

    def unroll(self, obs: Tensor, s0: Tensor) -> Tensor:
        """Every state ``(M, N, T, S)`` of ``obs (M, N, T, 2)`` from ``s0 (M, N, S)``."""
        s = s0
        states = []
        for t in range(obs.shape[2]):
            s = torch.baddbmm(self.bias, torch.cat([obs[:, :, t], s], dim=-1), self.weight)
            states.append(s)
        return torch.stack(states, dim=2)

    def encoder(self, m: int) -> LinearRecurrentEncoder:
        """Member ``m`` as a lone :class:`~srlfd.nn.LinearRecurrentEncoder` (unpadded copy of its weights)."""
        s = self.sizes[m]
        enc = LinearRecurrentEncoder(s, obs_dim=self.obs_dim, s0_var=self.s0_std[m] ** 2)
        d = self.obs_dim
        with torch.no_grad():
            w = self.weight[m]
            enc.linear.weight.copy_(torch.cat([w[:d, :s], w[d : d + s, :s]], dim=0).T)
            enc.linear.bias.copy_(self.bias[m, 0, :s])
        return enc


def _heads_weights(banks: Sequence[HeadBank]) -> tuple[list[Tensor], list[Tensor]]:
    """HeadBank layers stacked over members, each padded to the largest K and layer widths: weights
    ``(M, K, d_in, d_out)``, biases ``(M, K, 1, d_out)``."""
    n_layers = len(banks[0].weights)
    ws, bs = [], []
    k_max = max(b.tasks for b in banks)
    for i in range(n_layers):
        d_in = max(int(b.weights[i].shape[1]) for b in banks)
        d_out = max(int(b.weights[i].shape[2]) for b in banks)
        w = torch.zeros(len(banks), k_max, d_in, d_out)
        bias = torch.zeros(len(banks), k_max, 1, d_out)
        for m, bank in enumerate(banks):
            bw, bb = bank.weights[i].detach(), bank.biases[i].detach()
            w[m, : bw.shape[0], : bw.shape[1], : bw.shape[2]] = bw
            bias[m, : bb.shape[0], :, : bb.shape[2]] = bb
        ws.append(w)
        bs.append(bias)
    return ws, bs


class StackedMLP(nn.Module):
    """M MLPs ``Linear → LeakyReLU → … → Linear`` (:func:`srlfd.nn.mlp`), padded to the largest widths.

    ``forward(x: (M, N, d_in)) -> (M, N, d_out)``; weights ``(M, d_in, d_out)``, biases ``(M, 1, d_out)``.
    """

    def __init__(self, mlps: Sequence[nn.Sequential]) -> None:
        super().__init__()
        layers = [[m for m in seq if isinstance(m, nn.Linear)] for seq in mlps]
        n_layers = len(layers[0])
        if any(len(ls) != n_layers for ls in layers):
            raise ConfigError("StackedMLP members must have the same number of layers")
        self.weights = nn.ParameterList()
        self.biases = nn.ParameterList()
        self.out_sizes = [int(ls[-1].out_features) for ls in layers]
        for i in range(n_layers):
            d_in = max(int(ls[i].in_features) for ls in layers)
            d_out = max(int(ls[i].out_features) for ls in layers)
            w = torch.zeros(len(mlps), d_in, d_out)
            b = torch.zeros(len(mlps), 1, d_out)
            for m, ls in enumerate(layers):
                lin = ls[i]
                w[m, : lin.in_features, : lin.out_features] = lin.weight.detach().T
                b[m, 0, : lin.out_features] = lin.bias.detach()
            self.weights.append(nn.Parameter(w))
            self.biases.append(nn.Parameter(b))

    def forward(self, x: Tensor) -> Tensor:
        n = len(self.weights)
        for i, (w, b) in enumerate(zip(self.weights, self.biases, strict=True)):
            x = torch.baddbmm(b, x, w)
            if i < n - 1:
                x = F.leaky_relu(x, LEAKY_SLOPE)
        return x


def stacked_heads(x: Tensor, heads: Tensor, weights: Sequence[Tensor], biases: Sequence[Tensor]) -> Tensor:
    """K heads per member on grouped samples: ``x (M, K', N, S)``, ``heads (M, K')`` long → ``(M, K', N, out)``.

    Group ``(m, k)`` goes through head ``heads[m, k]`` of member ``m`` (weights ``(M, K, d_in, d_out)``).
    """
    m, kp, n, _ = x.shape
    rows = torch.arange(m, device=x.device).unsqueeze(1)
    h = x.reshape(m * kp, n, -1)
    last = len(weights) - 1
    for i, (w, b) in enumerate(zip(weights, biases, strict=True)):
        h = torch.baddbmm(b[rows, heads].flatten(0, 1), h, w[rows, heads].flatten(0, 1))
        if i < last:
            h = F.leaky_relu(h, LEAKY_SLOPE)
    return h.reshape(m, kp, n, -1)


def _pad_last(x: Tensor, size: int) -> Tensor:
    return x if x.shape[-1] == size else F.pad(x, (0, size - x.shape[-1]))


def _s0(seeds: Sequence[int], n: int, sizes: Sequence[int], stds: Sequence[float], s_max: int) -> Tensor:
    """s_0 of every member ``(M, n, s_max)``: member m draws ``randn(n, sizes[m]) * stds[m]`` from a generator
    seeded with ``seeds[m]`` — what its lone run's ``initial_state(n, generator)`` draws — zero padded."""
    cache: dict[tuple[int, int, float], Tensor] = {}
    rows = []
    for seed, s, std in zip(seeds, sizes, stds, strict=True):
        key = (int(seed), int(s), float(std))
        if key not in cache:
            gen = torch.Generator().manual_seed(int(seed))
            cache[key] = _pad_last(torch.randn(n, s, generator=gen) * std, s_max)
        rows.append(cache[key])
    return torch.stack(rows)


# ------------------------------------------------------------------------------------ per-member bookkeeping


class MemberBook:
    """Per-member early stopping and best epoch, with Lightning's rules (``EarlyStopping`` and
    ``ModelCheckpoint`` on a metric to minimise, ``min_delta = 0``).

    After each validation, :meth:`update` with the active members' errors: a member improves when its error is
    finite and below its best (the first finite value always); its patience counter resets; else it grows, and
    the member stops when the counter reaches ``patience`` or the error is not finite. A stopped member keeps its
    weights (:class:`_Frozen`), its history ends, and ``epochs`` records where (the ``trainer.current_epoch`` its
    lone run ends at).
    """

    def __init__(self, n: int, patience: int) -> None:
        self.patience = int(patience)
        self.active = [True] * n
        self.best = [math.inf] * n
        self.best_epoch: list[int | None] = [None] * n
        self.wait = [0] * n
        self.history: list[list[float]] = [[] for _ in range(n)]
        self.epochs = [0] * n

    def update(self, errors: Sequence[float], epoch: int) -> tuple[list[int], list[int]]:
        """Record one validation; returns ``(improved, stopped)`` member indices."""
        improved, stopped = [], []
        for m, err in enumerate(errors):
            if not self.active[m]:
                continue
            self.history[m].append(float(err))
            self.epochs[m] = epoch + 1
            if not math.isfinite(err):  # EarlyStopping(check_finite=True)
                self.active[m] = False
            elif err < self.best[m]:
                self.best[m] = float(err)
                self.best_epoch[m] = epoch
                self.wait[m] = 0
                improved.append(m)
            else:
                self.wait[m] += 1
                if self.wait[m] >= self.patience:
                    self.active[m] = False
            if not self.active[m]:
                stopped.append(m)
        return improved, stopped

    @property
    def any_active(self) -> bool:
        return any(self.active)


class _Frozen:
    """Copies of some members' slices of stacked tensors (best weights, stopped members' weights).

    ``tensors``: ``(tensor, members)`` pairs, where axis 0 of ``tensor`` holds the members ``members`` (a slice of
    the ensemble's member indices: a stack of only some members, e.g. the end-to-end encoders, covers its own)."""

    def __init__(self, tensors: Sequence[tuple[Tensor, slice]]) -> None:
        self.copies = [t.detach().clone() for t, _ in tensors]

    @staticmethod
    def _local(members: Sequence[int], sl: slice) -> Tensor:
        return torch.as_tensor([m - sl.start for m in members if sl.start <= m < sl.stop], dtype=torch.long)

    @torch.no_grad()
    def store(self, tensors: Sequence[tuple[Tensor, slice]], members: Sequence[int]) -> None:
        for c, (t, sl) in zip(self.copies, tensors, strict=True):
            idx = self._local(members, sl)
            if idx.numel():
                c[idx] = t[idx]

    @torch.no_grad()
    def restore(self, tensors: Sequence[tuple[Tensor, slice]], members: Sequence[int]) -> None:
        for c, (t, sl) in zip(self.copies, tensors, strict=True):
            idx = self._local(members, sl)
            if idx.numel():
                t[idx] = c[idx]


class _EnsembleBase(L.LightningModule):
    """Shared plumbing: one Adam (element-wise, so per member) on the stacked parameters at the members' common
    rate and schedule, per-member early stopping and best weights, frozen stopped members."""

    def __init__(self, n_members: int, lr: float, lr_schedule: str, patience: int) -> None:
        super().__init__()
        self.lr = lr
        self.lr_schedule = lr_schedule
        self.book = MemberBook(n_members, patience)
        self.epoch_hooks: list[Any] = []
        """Callables ``(module, errors)`` run after each validation (e.g. per-member TensorBoard logging)."""
        self._best: _Frozen | None = None
        self._stopped: _Frozen | None = None

    def stacked_tensors(self) -> list[tuple[Tensor, slice]]:
        """Every tensor training changes, with the members its axis 0 holds (default: all of them)."""
        every = slice(0, len(self.book.active))
        return [(p, every) for p in self.parameters() if p.requires_grad]

    def configure_optimizers(self) -> Any:
        params = [p for p, _ in self.stacked_tensors()]
        return adam_with_schedule(self, params, self.lr, self.lr_schedule)

    def on_fit_start(self) -> None:
        self._best = _Frozen(self.stacked_tensors())
        self._stopped = _Frozen(self.stacked_tensors())

    def optimizer_step(self, *args: Any, **kwargs: Any) -> None:
        super().optimizer_step(*args, **kwargs)
        stopped = [m for m, a in enumerate(self.book.active) if not a]
        if stopped and self._stopped is not None:  # a stopped member's lone run has ended: keep its weights
            self._stopped.restore(self.stacked_tensors(), stopped)

    def member_errors(self) -> Tensor:
        """Validation error of every member ``(M,)``, m²."""
        raise NotImplementedError

    def validation_step(self, batch: Any, batch_idx: int) -> None:
        pass  # validation is whole-ensemble, in on_validation_epoch_end (the val sets are fixed tensors)

    def on_validation_epoch_end(self) -> None:
        if self.trainer.sanity_checking:
            return
        errors = [float(e) for e in self.member_errors()]
        improved, stopped = self.book.update(errors, self.current_epoch)
        assert self._best is not None and self._stopped is not None
        self._best.store(self.stacked_tensors(), improved)
        self._stopped.store(self.stacked_tensors(), stopped)
        for hook in self.epoch_hooks:
            hook(self, errors)
        if not self.book.any_active:
            self.trainer.should_stop = True

    def load_best(self) -> None:
        """Put every member's best weights (lowest validation error) into the stacked tensors."""
        if self._best is not None:
            self._best.restore(self.stacked_tensors(), list(range(len(self.book.active))))


class _OneEmptyBatch(torch.utils.data.Dataset):
    """One empty validation step: an ensemble validates all members at once in ``on_validation_epoch_end``."""

    def __len__(self) -> int:
        return 1

    def __getitem__(self, index: int) -> dict[str, Tensor]:
        return {}


_ONE_EMPTY_BATCH = _OneEmptyBatch()


# ------------------------------------------------------------------------------------- SRLfD pretraining


@dataclass(frozen=True)
class PretrainMember:
    """One SRLfD pretraining run: ``seed`` (data, init, s_0), K oracles / heads, state size S_d."""

    seed: int
    tasks: int
    state_dim: int


def lone_srlfd(member: PretrainMember, **model_args: Any) -> RecurrentSRLfD:
    """The model a lone pretraining of ``member`` starts from: built right after ``seed_everything(seed)``."""
    L.seed_everything(member.seed, workers=True, verbose=False)
    return RecurrentSRLfD(tasks=member.tasks, state_dim=member.state_dim, **model_args)


class EnsembleSRLfD(_EnsembleBase):
    """M recurrent SRLfD pretrainings (:class:`srlfd.models.recurrent.RecurrentSRLfD`) as one model.

    Members share the batch shape ``(K', P)`` (tasks per batch, paths per task: :class:`PretrainEnsembleData`
    checks it); K and S_d may differ (zero padded). Training loss: the sum of the members' tracking errors, so
    each member's gradient is its own loss's.

    Args:
        members: the runs.
        lr, lr_schedule, s0_var, hidden: the lone model's arguments, common to all members.
        patience: early-stopping patience in epochs (per member).
    """

    def __init__(
        self,
        members: Sequence[PretrainMember],
        lr: float = 1e-4,
        lr_schedule: str = "constant",
        patience: int = 10**9,
        hidden: int = 32,
        s0_var: float = 0.02,
        val_seed: int = 0,
    ) -> None:
        super().__init__(len(members), lr, lr_schedule, patience)
        self.members = list(members)
        self.model_args = {"hidden": hidden, "lr": lr, "s0_var": s0_var, "lr_schedule": lr_schedule}
        self.val_seed = val_seed
        lones = [lone_srlfd(m, **self.model_args) for m in self.members]
        self.phi = StackedPhi([lone.phi for lone in lones], trainable=True)
        ws, bs = _heads_weights([lone.heads for lone in lones])
        self.head_w = nn.ParameterList(nn.Parameter(w) for w in ws)
        self.head_b = nn.ParameterList(nn.Parameter(b) for b in bs)
        self._val: dict[int, Tensor] = {}

    def _predict(self, obs: Tensor, heads: Tensor, s0: Tensor, idx: Tensor | None = None) -> Tensor:
        """Predictions ``(M', K', P, T - 2, 2)`` for ``obs (M', K', P, T, 2)``, ``heads (M', K')``, ``s0 (M', K'P,
        S)``; ``idx`` selects members (default: all)."""
        m, kp, p, n_t, _ = obs.shape
        phi_w, phi_b = self.phi.weight, self.phi.bias
        ws, bs = list(self.head_w), list(self.head_b)
        if idx is not None:
            phi_w, phi_b = phi_w[idx], phi_b[idx]
            ws, bs = [w[idx] for w in ws], [b[idx] for b in bs]
        s = s0
        x = obs.reshape(m, kp * p, n_t, 2)
        states = []
        for t in range(n_t - 1):  # s_{T-1} predicts nothing
            s = torch.baddbmm(phi_b, torch.cat([x[:, :, t], s], dim=-1), phi_w)
            if t >= 1:
                states.append(s)
        st = torch.stack(states, dim=2).reshape(m, kp, p * (n_t - 2), -1)
        return stacked_heads(st, heads, ws, bs).reshape(m, kp, p, n_t - 2, 2)

    def training_step(self, batch: dict[str, Tensor], batch_idx: int) -> Tensor:
        obs = batch["obs"]  # (M, K', P, T, 2)
        m, kp, p, _, _ = obs.shape
        s0 = _s0(batch["s0_seed"].tolist(), kp * p, self.phi.sizes, self.phi.s0_std, self.phi.state_size)
        pred = self._predict(obs, batch["heads"], s0)
        return tracking_error(pred, obs[..., 2:, :], keep_dims=1).sum()

    @torch.no_grad()
    def member_errors(self) -> Tensor:
        """Each member's validation tracking error on its K oracles × the 4 launch heights (the lone
        ``val/tracking_error``: s_0 from ``Generator(val_seed)``)."""
        out = torch.empty(len(self.members))
        for k in sorted({mb.tasks for mb in self.members}):
            idx = [i for i, mb in enumerate(self.members) if mb.tasks == k]
            if k not in self._val:
                dm = BallisticDataModule(tasks=k, iterations_per_epoch=1)
                self._val[k] = dm._val_batch()["obs"]
            obs = self._val[k]  # (K, 4, T, 2)
            n = obs.shape[0] * obs.shape[1]
            s0 = _s0(
                [self.val_seed] * len(idx),
                n,
                [self.phi.sizes[i] for i in idx],
                [self.phi.s0_std[i] for i in idx],
                self.phi.state_size,
            )
            it = torch.as_tensor(idx)
            heads = torch.arange(k).expand(len(idx), k)
            pred = self._predict(obs.expand(len(idx), *obs.shape), heads, s0, it)
            out[it] = tracking_error(pred, obs[..., 2:, :].expand_as(pred), keep_dims=1)
        return out

    def member_model(self, m: int) -> RecurrentSRLfD:
        """Member ``m``'s current weights (after :meth:`load_best`: its best) as a lone ``RecurrentSRLfD``."""
        mb = self.members[m]
        model = RecurrentSRLfD(tasks=mb.tasks, state_dim=mb.state_dim, **self.model_args)
        model.phi = self.phi.encoder(m)
        with torch.no_grad():
            for i, (w, b) in enumerate(zip(self.head_w, self.head_b, strict=True)):
                tw, tb = model.heads.weights[i], model.heads.biases[i]
                tw.copy_(w[m, : tw.shape[0], : tw.shape[1], : tw.shape[2]])
                tb.copy_(b[m, : tb.shape[0], :, : tb.shape[2]])
        return model


class PretrainEnsembleData(L.LightningDataModule):
    """The members' :class:`~srlfd.datamodules.ballistic.BallisticDataModule` streams, stacked per iteration.

    Member m's batch at (epoch e, iteration i) is exactly what its own datamodule yields there (same generator
    ``(seed, e, i)``, same draws in the same order); the trajectories of all members are computed in one call.
    Batch: ``obs (M, K', P, T, 2)``, ``heads (M, K')``, ``s0_seed (M,)``.
    """

    def __init__(self, members: Sequence[PretrainMember], iterations_per_epoch: int) -> None:
        super().__init__()
        self.modules = [
            BallisticDataModule(tasks=m.tasks, iterations_per_epoch=iterations_per_epoch, seed=m.seed)
            for m in members
        ]
        shapes = {(d.tasks_per_batch, d.paths_per_task, d.n_positions) for d in self.modules}
        if len(shapes) != 1:
            raise ConfigError(
                f"ensemble members need the same batch shape (K', P, T), got {sorted(shapes)}; group members "
                "by min(K, 6)"
            )
        self.iterations_per_epoch = iterations_per_epoch
        self._train: EpochIterations | None = None

    def stacked_batch(self, epoch: int, i: int) -> dict[str, Tensor]:
        heads, y0, s0 = [], [], []
        for d in self.modules:
            h, y, s = d.draw_iteration(_generator(d.seed, epoch, i))
            heads.append(h)
            y0.append(y)
            s0.append(s)
        hs = torch.stack(heads)
        v0 = torch.stack([d.v0[h] for d, h in zip(self.modules, heads, strict=True)])
        alpha = torch.stack([d.alpha0[h] for d, h in zip(self.modules, heads, strict=True)])
        tr = trajectories(v0[..., None], alpha[..., None], torch.stack(y0), self.modules[0].n_positions)
        return {"obs": tr.pos, "heads": hs, "s0_seed": torch.stack(s0)}

    def train_dataloader(self) -> DataLoader:
        if self._train is None:
            self._train = EpochIterations(self.stacked_batch, self.iterations_per_epoch)
        return DataLoader(self._train, batch_size=None)

    def val_dataloader(self) -> DataLoader:
        return DataLoader(
            _ONE_EMPTY_BATCH, batch_size=None
        )  # one empty step: the ensemble validates in epoch-end


# --------------------------------------------------------------------------------------------- trackers


@dataclass
class TrackerMember:
    """One tracker run: its seed's data stream and a state source.

    ``kind``: ``ground-truth`` (s = (x, y, vx, vy)), ``position`` (s = (x, y)), ``frozen`` (a frozen recurrent
    ``encoder``: SRLfD, random) or ``end-to-end`` (``encoder`` trained with psi_new). ``tracker``: the lone
    :class:`~srlfd.transfer._tracker_impl.TrackerModule` its run starts from (initial psi_new and, after
    :meth:`~srlfd.transfer._tracker_impl.TrackerModule.fit_standardizer`, its standardisation).
    """

    kind: str
    seed: int
    tracker: Any
    encoder: LinearRecurrentEncoder | None = None
    key: Any = None
    """Free label for the caller (which run this member is)."""


KINDS = ("ground-truth", "position", "frozen", "end-to-end")


class EnsembleTracker(_EnsembleBase):
    """M trackers psi_new (:class:`~srlfd.transfer._tracker_impl.TrackerModule`) as one model.

    Members are ordered by kind (:data:`KINDS`, stable), their states padded to the largest size and
    standardised with each member's own statistics; psi_new is a :class:`StackedMLP`. ``members`` after
    construction is that order.

    Args:
        members: the runs; every ``tracker`` has the same lr, schedule and number of layers.
        patience: early-stopping patience in epochs.
    """

    data_index: Tensor
    state_mean: Tensor
    state_std: Tensor

    def __init__(self, members: Sequence[TrackerMember], lr: float, lr_schedule: str, patience: int) -> None:
        super().__init__(len(members), lr, lr_schedule, patience)
        for mb in members:
            if mb.kind not in KINDS:
                raise ConfigError(f"tracker member kind must be one of {KINDS}, got {mb.kind!r}")
        self.members = sorted(members, key=lambda mb: KINDS.index(mb.kind))
        self.seeds = sorted({mb.seed for mb in self.members})
        self.register_buffer("data_index", torch.tensor([self.seeds.index(mb.seed) for mb in self.members]))
        sizes = [int(mb.tracker.state_mean.shape[0]) for mb in self.members]
        self.s_max = max(sizes)
        self.sizes = sizes
        self.slices: dict[str, slice] = {}
        start = 0
        for kind in KINDS:
            n = sum(mb.kind == kind for mb in self.members)
            if n:
                self.slices[kind] = slice(start, start + n)
            start += n
        self.frozen_phi = self._phi("frozen", trainable=False)
        self.e2e_phi = self._phi("end-to-end", trainable=True)
        self.psi = StackedMLP([mb.tracker.psi for mb in self.members])
        mean = torch.zeros(len(self.members), 1, 1, self.s_max)
        std = torch.ones(len(self.members), 1, 1, self.s_max)
        for m, mb in enumerate(self.members):
            mean[m, 0, 0, : sizes[m]] = mb.tracker.state_mean
            std[m, 0, 0, : sizes[m]] = mb.tracker.state_std
        self.register_buffer("state_mean", mean)
        self.register_buffer("state_std", std)
        self.val_seed = int(self.members[0].tracker.val_seed)
        val = self._val_set()
        self._val_obs, self._val_vel = val["obs"], val["vel"]

    def stacked_tensors(self) -> list[tuple[Tensor, slice]]:
        out: list[tuple[Tensor, slice]] = [(p, slice(0, len(self.members))) for p in self.psi.parameters()]
        if self.e2e_phi is not None:
            out += [(p, self.slices["end-to-end"]) for p in self.e2e_phi.parameters()]
        return out

    @staticmethod
    def _val_set() -> dict[str, Tensor]:
        from srlfd.datamodules.ballistic import tracker_validation_set

        return tracker_validation_set()

    def _phi(self, kind: str, trainable: bool) -> StackedPhi | None:
        encs = [mb.encoder for mb in self.members if mb.kind == kind]
        if not encs:
            return None
        if any(e is None for e in encs):
            raise ConfigError(f"{kind} tracker members need an encoder")
        return StackedPhi([copy.deepcopy(e) for e in encs if e is not None], trainable=trainable)

    def _states(self, obs: Tensor, vel: Tensor, s0_seeds: Sequence[int], idx: Tensor) -> Tensor:
        """Supervised states ``(M, N, T - 2, S)`` (s_1 .. s_{T-2}) of every member, standardised.

        ``obs``/``vel``: ``(D, N, T, 2)`` per data stream; ``idx (M,)``: each member's stream; ``s0_seeds``: the
        seed of each member's s_0 draws."""
        parts = []
        for kind in KINDS:
            sl = self.slices.get(kind)
            if sl is None:
                continue
            o = obs[idx[sl]]
            if kind == "ground-truth":
                s = torch.cat([o, vel[idx[sl]]], dim=-1)[:, :, 1:-1]
            elif kind == "position":
                s = o[:, :, 1:-1]
            else:
                phi = self.frozen_phi if kind == "frozen" else self.e2e_phi
                assert phi is not None
                s0 = _s0(s0_seeds[sl], o.shape[1], phi.sizes, phi.s0_std, phi.state_size)
                if kind == "frozen":
                    with torch.no_grad():
                        s = phi.unroll(o[:, :, :-1], s0)[:, :, 1:]
                else:
                    s = phi.unroll(o[:, :, :-1], s0)[:, :, 1:]
            parts.append(_pad_last(s, self.s_max))
        st = torch.cat(parts, dim=0)
        return (st - self.state_mean) / self.state_std

    def _errors(self, obs: Tensor, vel: Tensor, s0_seeds: Sequence[int], idx: Tensor) -> Tensor:
        """Each member's tracking error ``(M,)`` (m²) on its stream ``idx[m]`` of ``obs``/``vel (D, N, T, 2)``."""
        st = self._states(obs, vel, s0_seeds, idx)
        m, n, t, s = st.shape
        pred = self.psi(st.reshape(m, n * t, s)).reshape(m, n, t, -1)
        return tracking_error(pred, obs[idx][:, :, 2:], keep_dims=1)

    def training_step(self, batch: dict[str, Tensor], batch_idx: int) -> Tensor:
        idx = self.data_index
        return self._errors(batch["obs"], batch["vel"], batch["s0_seed"][idx].tolist(), idx).sum()

    @torch.no_grad()
    def member_errors(self) -> Tensor:
        """Each member's ``val/tracking_error`` on the paper's 28 validation paths (s_0 from ``Generator(val_seed)``)."""
        obs, vel = self._val_obs.unsqueeze(0), self._val_vel.unsqueeze(0)
        every = torch.zeros_like(self.data_index)  # every member reads the one validation set
        return self._errors(obs, vel, [self.val_seed] * len(self.members), every)


class TrackerEnsembleData(L.LightningDataModule):
    """The :class:`~srlfd.datamodules.ballistic.BallisticTrackerDataModule` stream of every distinct seed, stacked:
    ``obs (D, N, T, 2)``, ``vel (D, N, T, 2)``, ``s0_seed (D,)`` (D seeds, ascending)."""

    def __init__(self, seeds: Sequence[int], iterations_per_epoch: int, train_law: str) -> None:
        super().__init__()
        self.modules = [
            BallisticTrackerDataModule(iterations_per_epoch=iterations_per_epoch, seed=s, train_law=train_law)
            for s in sorted(set(seeds))
        ]
        self.iterations_per_epoch = iterations_per_epoch
        self._train: EpochIterations | None = None

    def stacked_batch(self, epoch: int, i: int) -> dict[str, Tensor]:
        batches = [d._make_train_batch(_generator(d.seed, epoch, i)) for d in self.modules]
        return {k: torch.stack([b[k] for b in batches]) for k in ("obs", "vel", "s0_seed")}

    def train_dataloader(self) -> DataLoader:
        if self._train is None:
            self._train = EpochIterations(self.stacked_batch, self.iterations_per_epoch)
        return DataLoader(self._train, batch_size=None)

    def val_dataloader(self) -> DataLoader:
        return DataLoader(_ONE_EMPTY_BATCH, batch_size=None)


# ------------------------------------------------------------------------------------------------- running


def fit_ensemble(module: _EnsembleBase, data: L.LightningDataModule, max_epochs: int) -> L.Trainer:
    """Train an ensemble: one ``Trainer.fit`` on CPU, no logger or checkpoint (results are per member:
    ``module.book``, ``module.load_best()``), validation once per epoch; stops when every member has stopped."""
    trainer = L.Trainer(
        max_epochs=max_epochs,
        accelerator="cpu",
        devices=1,
        logger=False,
        enable_checkpointing=False,
        enable_progress_bar=False,
        enable_model_summary=False,
        num_sanity_val_steps=0,
        deterministic=True,
    )
    trainer.fit(module, datamodule=data)
    return trainer
