"""Representation-quality metrics on synthetic data whose answer is known."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from srlfd.quality import (
    TARGET_NAMES,
    encode_states,
    gt_correlation,
    knn_mse,
    knn_probe_r2,
    linear_probe_r2,
    mlp_probe_r2,
    probe_targets,
    quality_from_module,
    representation_quality,
)


def _states(n: int, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return np.stack(
        [rng.uniform(-np.pi, np.pi, n), rng.normal(0, 3, n), rng.uniform(-2.6, 2.6, n), rng.normal(0, 3, n)],
        1,
    )


def test_probe_targets_order():
    y = probe_targets(np.array([[0.0, 1.5, np.pi / 2, -2.0]]))
    np.testing.assert_allclose(y, [[1, 0, 0, 1, 1.5, -2.0]], atol=1e-12)
    assert len(TARGET_NAMES) == 6


def test_ground_truth_representation_scores_perfectly():
    y_fit, y_val = probe_targets(_states(2000, 0)), probe_targets(_states(1000, 1))
    rot = np.random.default_rng(2).normal(size=(6, 10))  # any injective linear map of the targets
    r2, per = linear_probe_r2(y_fit @ rot, y_fit, y_val @ rot, y_val)
    assert r2 > 0.999 and min(per) > 0.999
    assert gt_correlation(y_val, y_val) == pytest.approx([1.0] * 6)
    # 1000 samples in 6-D: neighbours are close but not identical; far below the ≈ 12 of an uninformative state
    assert knn_mse(y_val, y_val, k=5) < 0.25 * 12


def test_knn_mse_matches_brute_force():
    rng = np.random.default_rng(4)
    z, y = rng.normal(size=(60, 3)), rng.normal(size=(60, 2))
    ys = (y - y.mean(0)) / y.std(0)
    d = ((z[:, None] - z[None]) ** 2).sum(-1)
    np.fill_diagonal(d, np.inf)
    nbr = np.argsort(d, axis=1)[:, :4]
    expected = ((ys[nbr] - ys[:, None]) ** 2).sum(-1).mean()
    assert knn_mse(z, y, k=4) == pytest.approx(expected)


def test_uninformative_representation_scores_at_chance():
    y_fit, y_val = probe_targets(_states(2000, 0)), probe_targets(_states(1000, 1))
    rng = np.random.default_rng(3)
    r2, _ = linear_probe_r2(rng.normal(size=(2000, 8)), y_fit, rng.normal(size=(1000, 8)), y_val)
    assert abs(r2) < 0.03
    assert knn_mse(rng.normal(size=(1000, 8)), y_val, k=5) == pytest.approx(12.0, rel=0.1)  # 2 × 6 targets
    assert max(gt_correlation(rng.normal(size=(1000, 8)), y_val)) < 0.15


def test_knn_excludes_the_sample_itself_and_handles_duplicates():
    y = np.array([[0.0], [0.0], [10.0], [10.0]])
    z = np.array([[0.0], [0.0], [1.0], [1.0]])  # exact duplicates in z
    # Standardised y is ±1, so each sample's single neighbour (its duplicate) has the same target.
    assert knn_mse(z, y, k=1) == 0.0
    assert knn_mse(np.array([[0.0], [2.0], [3.0], [5.0]]), y, k=1) == pytest.approx(
        2.0
    )  # 2 of 4 cross: (±2)² / 2


def test_constant_dimension_has_zero_correlation():
    y = probe_targets(_states(100, 0))
    z = np.concatenate([np.ones((100, 1)), y[:, :1]], 1)
    corr = gt_correlation(z, y)
    assert corr[0] == pytest.approx(1.0) and all(np.isfinite(corr))


def test_representation_quality_through_an_encoder():
    """An encoder reading the (θ1, θ2) angles drawn into the frame gives a high probe R² for cos/sin of them."""
    from srlfd.nn import FrameEncoder

    class AngleReader(FrameEncoder):
        # Pixel (0, 0, 0..3) carries the 4 targets cos/sin θ1, θ2 in uint8: a representation = ground truth.
        def __init__(self) -> None:
            super().__init__()
            self.obs_shape, self.obs_dtype, self.latent_dim = (2, 2, 4), "uint8", 4
            self.register_buffer("dummy", torch.zeros(1))

        def forward(self, obs):
            return obs[:, 0, 0, :].float() / 127.5 - 1.0

    def frames(states):
        y = probe_targets(states)[:, :4]
        obs = np.zeros((len(states), 2, 2, 4), np.uint8)
        obs[:, 0, 0] = np.round((y + 1) * 127.5)
        t = torch.from_numpy(obs)
        return {"prev": t, "obs": t, "state": torch.from_numpy(states.astype(np.float32))}

    train, val = frames(_states(1500, 0)), frames(_states(600, 1))
    z = encode_states(AngleReader(), val["prev"], val["obs"], batch_size=128)
    assert z.shape == (600, 8)
    q = representation_quality(AngleReader(), train, val)
    per = q["linear_probe_r2_per_target"]
    assert min(per[n] for n in TARGET_NAMES[:4]) > 0.999  # the angles are read exactly (up to uint8 rounding)
    assert max(per["dtheta1"], per["dtheta2"]) < 0.05  # velocities are not in a single frame here
    assert q["gt_correlation_per_target"]["cos_theta1"] > 0.999
    assert q["quality_samples"] == {"fit": 1500, "eval": 600, "knn_k": 5}


def test_no_datamodule_gives_no_quality():
    from srlfd.models.srlfd import MultiHeadSRLfD

    assert quality_from_module(MultiHeadSRLfD(state_dim=4, tasks=2)) == {}


def test_ballistic_probe_sees_displacement_only_when_the_state_keeps_the_past() -> None:
    from srlfd.nn import LinearRecurrentEncoder
    from srlfd.quality import ballistic_probe_r2

    keeps = LinearRecurrentEncoder(4, s0_var=0.0)  # s_t = (o_t, o_{t-1}): [o, s] -> rows pick o and s[:2]
    position = LinearRecurrentEncoder(2, s0_var=0.0)  # s_t = o_t
    with torch.no_grad():
        keeps.linear.weight.zero_(), keeps.linear.bias.zero_()
        keeps.linear.weight[0, 0] = keeps.linear.weight[1, 1] = 1.0
        keeps.linear.weight[2, 2] = keeps.linear.weight[3, 3] = 1.0
        position.linear.weight.zero_(), position.linear.bias.zero_()
        position.linear.weight[0, 0] = position.linear.weight[1, 1] = 1.0
    full = ballistic_probe_r2(keeps, n_paths=512)
    only_now = ballistic_probe_r2(position, n_paths=512)
    assert min(full.values()) > 0.97  # dx = o_t - o_{t-1} is a small difference: the 1 % noise costs ~1.5 %
    assert only_now["probe_r2_x"] > 0.99 and only_now["probe_r2_dx"] < 0.9 and only_now["probe_r2_dy"] < 0.9


def test_mlp_probe_reads_a_velocity_the_layout_hides_and_nothing_from_noise():
    """A 1-D "arm" in the paper's layout ``[φ(o_{t−1}), φ(o_t)]``: its velocity is the small difference of two large
    halves. The nearest-neighbour read-out loses part of it; the MLP reads it (and a nonlinear function of the
    position) almost exactly, is deterministic for a seed, and reads nothing from pure noise."""
    rng = np.random.default_rng(0)

    def arm(n: int) -> tuple[np.ndarray, np.ndarray]:
        pos, vel = rng.uniform(-3, 3, size=(n, 1)), rng.normal(0, 0.05, size=(n, 1))
        return np.concatenate([pos - vel, pos], axis=1), np.concatenate([np.sin(2 * pos), vel], axis=1)

    (z_fit, y_fit), (z_val, y_val) = arm(4000), arm(2000)
    r2, per = mlp_probe_r2(z_fit, y_fit, z_val, y_val, epochs=30)
    _, knn_per = knn_probe_r2(z_fit, y_fit, z_val, y_val)
    assert per[1] > 0.98 and per[1] > knn_per[1] + 0.03  # measured: 0.999 vs 0.927 (60 epochs)
    assert per[0] > 0.98
    assert mlp_probe_r2(z_fit, y_fit, z_val, y_val, epochs=30) == (r2, per)
    noise, _ = mlp_probe_r2(rng.normal(size=(4000, 6)), y_fit, rng.normal(size=(2000, 6)), y_val, epochs=30)
    assert noise < 0.05
