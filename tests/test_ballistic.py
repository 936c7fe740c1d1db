"""Ballistic experiment: trajectory equations, oracle law, datamodules, Kalman filter, recurrent SRLfD."""

from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np
import pytest
import torch

from srlfd.datamodules.ballistic import (
    TRACKER_VAL_ALPHA_DEG,
    VAL_Y0,
    BallisticDataModule,
    BallisticTrackerDataModule,
    tracker_validation_set,
)
from srlfd.envs.ballistic import (
    G,
    draw_oracles,
    flight_time,
    kalman_predictions,
    max_range,
    tracking_error,
    trajectories,
)
from srlfd.models.recurrent import RecurrentSRLfD

D = torch.float64


def test_flat_ground_closed_forms() -> None:
    """From y0 = 0: x_max = v0² sin(2α) / g and t_max = 2 v0 sin(α) / g."""
    v0 = torch.tensor([10.0, 20.0, 30.0], dtype=D)
    alpha = torch.deg2rad(torch.tensor([20.0, 45.0, 70.0], dtype=D))
    y0 = torch.zeros(3, dtype=D)
    torch.testing.assert_close(max_range(v0, alpha, y0), v0**2 * torch.sin(2 * alpha) / G)
    torch.testing.assert_close(flight_time(v0, alpha, y0), 2 * v0 * torch.sin(alpha) / G)


def test_trajectory_lands_at_x_max_with_dt() -> None:
    v0, alpha, y0 = (
        torch.tensor([20.0], dtype=D),
        torch.tensor([math.radians(35.0)], dtype=D),
        torch.tensor([17.0], dtype=D),
    )
    tr = trajectories(v0, alpha, y0)
    vs = 20.0 * math.sin(math.radians(35.0))
    t_max = (vs + math.sqrt(vs * vs + 2 * G * 17.0)) / G  # positive root of y(t) = 0
    assert tr.pos.shape == (1, 12, 2) and tr.vel.shape == (1, 12, 2)
    assert tr.dt.item() == pytest.approx(t_max / 11, rel=1e-12)
    assert tr.pos[0, 0].tolist() == pytest.approx([0.0, 17.0])
    assert tr.pos[0, -1, 0].item() == pytest.approx(max_range(v0, alpha, y0).item(), rel=1e-12)
    assert tr.pos[0, -1, 1].item() == pytest.approx(0.0, abs=1e-9)
    # velocities: vx constant, vy the derivative of y (exact central difference for a parabola)
    central = (tr.pos[0, 2:, 1] - tr.pos[0, :-2, 1]) / (2 * tr.dt)
    torch.testing.assert_close(central, tr.vel[0, 1:-1, 1])
    torch.testing.assert_close(
        tr.vel[0, :, 0], torch.full((12,), 20.0 * math.cos(math.radians(35.0)), dtype=D)
    )


def test_oracle_law_is_seeded_and_in_range() -> None:
    v0, alpha = draw_oracles(50, seed=3)
    v0b, alphab = draw_oracles(50, seed=3)
    assert torch.equal(v0, v0b) and torch.equal(alpha, alphab)
    assert not torch.equal(v0, draw_oracles(50, seed=4)[0])
    v6, a6 = draw_oracles(6, seed=3)  # nested sets for the K sweep
    assert torch.equal(v6, v0[:6]) and torch.equal(a6, alpha[:6])
    assert (v0 >= 10).all() and (v0 <= 30).all()
    deg = torch.rad2deg(alpha)
    assert (deg >= 20 - 1e-4).all() and (deg <= 70 + 1e-4).all()


@pytest.mark.parametrize(("k", "k_prime", "paths"), [(1, 1, 256), (4, 4, 64), (6, 6, 42), (8, 6, 42)])
def test_pretrain_batch_shapes(k: int, k_prime: int, paths: int) -> None:
    dm = BallisticDataModule(tasks=k, iterations_per_epoch=3, seed=0)
    batches = list(dm.train_dataloader())
    assert len(batches) == 3
    b = batches[0]
    assert b["obs"].shape == (k_prime, paths, 12, 2) and b["obs"].dtype == torch.float32
    assert b["heads"].shape == (k_prime,) and len(set(b["heads"].tolist())) == k_prime
    assert int(b["heads"].max()) < k
    assert (b["obs"][..., 0, 0] == 0).all()  # x0 = 0
    assert (b["obs"][..., 0, 1] >= 0).all() and (b["obs"][..., 0, 1] <= 30).all()  # y0 ~ U[0, 30]
    val = next(iter(dm.val_dataloader()))
    assert val["obs"].shape == (k, len(VAL_Y0), 12, 2)
    torch.testing.assert_close(val["obs"][0, :, 0, 1], torch.tensor(VAL_Y0))


def test_pretrain_data_seeding_epochs_and_ranks() -> None:
    def first(seed: int, rank: int = 0) -> dict[str, torch.Tensor]:
        dm = BallisticDataModule(iterations_per_epoch=2, seed=seed)
        dm.trainer = SimpleNamespace(global_rank=rank)  # what DDP sets
        return next(iter(dm.train_dataloader()))

    a, b = first(0), first(0)
    assert torch.equal(a["obs"], b["obs"]) and torch.equal(a["heads"], b["heads"])
    assert not torch.equal(a["obs"], first(1)["obs"])
    assert not torch.equal(a["obs"], first(0, rank=1)["obs"])  # ranks see different paths
    dm = BallisticDataModule(iterations_per_epoch=2, seed=0)
    loader = dm.train_dataloader()
    e0, e1 = list(loader), list(loader)
    assert not torch.equal(e0[0]["obs"], e1[0]["obs"])  # each epoch is fresh data
    assert torch.equal(e0[0]["obs"], a["obs"])


def test_tracker_datamodule_and_validation_set() -> None:
    dm = BallisticTrackerDataModule(batch_size=256, iterations_per_epoch=2, seed=0, train_law="validation")
    b = next(iter(dm.train_dataloader()))
    assert b["obs"].shape == (256, 12, 2) and b["vel"].shape == (256, 12, 2) and b["dt"].shape == (256,)
    speed0 = b["vel"][:, 0].norm(dim=-1)
    torch.testing.assert_close(speed0, torch.full((256,), 20.0))  # the validation law: v0 = 20 m/s
    angle = torch.rad2deg(torch.atan2(b["vel"][:, 0, 1], b["vel"][:, 0, 0]))
    assert (angle >= 25 - 1e-3).all() and (angle <= 55 + 1e-3).all()
    val = tracker_validation_set()
    assert val["obs"].shape == (len(TRACKER_VAL_ALPHA_DEG) * len(VAL_Y0), 12, 2)
    angles = torch.rad2deg(torch.atan2(val["vel"][:, 0, 1], val["vel"][:, 0, 0]))
    assert sorted({round(a) for a in angles.tolist()}) == [25, 30, 35, 40, 45, 50, 55]


def _kalman_reference(
    pos: np.ndarray, dt: float, position_var: float, velocity_var: float = 100.0
) -> np.ndarray:
    """Independent computation: with Q = R = 0 the state is a deterministic linear function of s_0, so the filter's
    estimate after o_1..o_t is the Gaussian conditional mean of s_0 given those exact measurements, pushed forward.
    """
    n_t = pos.shape[0]
    a = np.array([[1, 0, dt, 0], [0, 1, 0, dt], [0, 0, 1, 0], [0, 0, 0, 1]], dtype=float)
    bu = np.array([0.0, -0.5 * G * dt * dt, 0.0, -G * dt])
    h = np.eye(4)[:2]
    m0 = np.array([pos[0, 0], pos[0, 1], 0.0, 0.0])
    p0 = np.diag([position_var, position_var, velocity_var, velocity_var])
    # s_t = A^t s_0 + c_t
    powers, offsets = [np.eye(4)], [np.zeros(4)]
    for _ in range(1, n_t + 1):
        powers.append(a @ powers[-1])
        offsets.append(a @ offsets[-1] + bu)
    preds = []
    for t in range(1, n_t - 1):
        m = np.concatenate([h @ powers[i] for i in range(1, t + 1)])  # (2t, 4)
        c = np.concatenate([h @ offsets[i] for i in range(1, t + 1)])
        y = pos[1 : t + 1].reshape(-1)
        s0 = m0 + p0 @ m.T @ np.linalg.pinv(m @ p0 @ m.T, rcond=1e-10) @ (y - m @ m0 - c)
        preds.append(h @ (powers[t + 1] @ s0 + offsets[t + 1]))
    return np.array(preds)


def test_kalman_exact_convention_matches_two_point_closed_form() -> None:
    val = tracker_validation_set(dtype=D)
    pred = kalman_predictions(val["obs"], val["dt"], position_var=0.0)
    assert pred.shape == (28, 10, 2)
    # closed form from the first two points: v = (o_1 - o_0)/dt + (0, g dt / 2), then the known parabola
    o0, o1, dt = val["obs"][:, 0], val["obs"][:, 1], val["dt"][:, None]
    v = (o1 - o0) / dt + torch.stack([torch.zeros_like(dt[:, 0]), 0.5 * G * dt[:, 0]], -1)
    t = dt * torch.arange(2, 12, dtype=D)
    closed = torch.stack([o0[:, :1] + v[:, :1] * t, o0[:, 1:] + v[:, 1:] * t - 0.5 * G * t * t], -1)
    torch.testing.assert_close(pred, closed, rtol=0, atol=1e-9)
    err = tracking_error(pred, val["obs"][:, 2:]).item()
    assert err < 1e-20
    assert (
        err == tracking_error(kalman_predictions(val["obs"], val["dt"]), val["obs"][:, 2:]).item()
    )  # deterministic


@pytest.mark.parametrize("position_var", [0.0, 1.0, 4.0])
def test_kalman_matches_independent_conditional_gaussian(position_var: float) -> None:
    val = tracker_validation_set(dtype=D)
    pred = kalman_predictions(val["obs"], val["dt"], position_var=position_var).numpy()
    for i in range(0, 28, 5):
        ref = _kalman_reference(val["obs"][i].numpy(), float(val["dt"][i]), position_var)
        np.testing.assert_allclose(pred[i], ref, rtol=1e-7, atol=1e-7)
    if position_var > 0:  # the first prediction uses a single measurement: not exact any more
        err = tracking_error(torch.from_numpy(pred), val["obs"][:, 2:]).item()
        assert 1e-3 < err < 1.0


def test_recurrent_srlfd_loss_is_the_supervised_squared_error() -> None:
    torch.manual_seed(0)
    dm = BallisticDataModule(tasks=3, iterations_per_epoch=1, seed=0)
    model = RecurrentSRLfD(tasks=3, state_dim=5)
    val = next(iter(dm.val_dataloader()))
    out = model._shared_step(val, "val")
    # by hand: feed o_0..o_11 through phi from the validation s_0, predict o_{t+1} from s_t for t = 1..10
    obs = val["obs"].reshape(12, 12, 2)
    s = model.phi.initial_state(12, generator=torch.Generator().manual_seed(0))
    errs = []
    for t in range(11):
        s = model.phi(obs[:, t], s)
        if t >= 1:
            pred = model.heads(s.reshape(3, 4, 5), val["heads"]).reshape(12, 2)
            errs.append(((pred - obs[:, t + 1]) ** 2).sum(-1))
    assert len(errs) == 10
    torch.testing.assert_close(out["tracking_error"], torch.stack(errs).mean())
    assert model.export_name() == "srlfd-ballistic-s5-k3"
