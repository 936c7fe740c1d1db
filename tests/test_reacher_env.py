"""The PyBullet Reacher: API conformance, seeding, kinematics, reward/termination, noise and distractor."""

from __future__ import annotations

import warnings

import gymnasium as gym
import numpy as np
import pytest

from srlfd.envs import REACHER_ID, REACHER_NOISY_ID, make_env
from srlfd.envs.reacher import (
    INERTIA_ABC,
    MAX_STEPS,
    SUCCESS_RADIUS,
    ReacherEnv,
    fingertip,
    inverse_kinematics,
    mass_matrix,
)
from srlfd.errors import SrlfdError

VARIANTS = [
    ("reacher", {}),
    ("reacher-noisy", {}),
    ("reacher", {"obs_mode": "state"}),
    ("reacher", {"obs_mode": "state+goal"}),
    ("reacher-noisy", {"obs_mode": "state+goal", "goal": (0.1, 0.08)}),
    ("reacher", {"image_size": 32, "noise_sigma": 5.0, "distractor": True}),
]


@pytest.mark.parametrize(("experiment", "kwargs"), VARIANTS)
def test_check_env_gymnasium_and_sb3(experiment, kwargs):
    from gymnasium.utils.env_checker import check_env as gym_check
    from stable_baselines3.common.env_checker import check_env as sb3_check

    env = make_env(experiment, render_mode="rgb_array", **kwargs)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # SB3 warns about unbounded state boxes; those are expected
        gym_check(env.unwrapped, skip_render_check=False)
        sb3_check(env.unwrapped, warn=False)
    env.close()


def test_registered_ids_and_unknown_experiment():
    assert gym.spec(REACHER_ID).kwargs == {}
    assert gym.spec(REACHER_NOISY_ID).kwargs == {"noise_sigma": 10.0, "distractor": True}
    with pytest.raises(SrlfdError, match="reacher"):
        make_env("cartpole")


def _rollout_bytes(experiment: str, seed: int, steps: int = 10) -> bytes:
    env = make_env(experiment)
    obs, _ = env.reset(seed=seed)
    env.action_space.seed(seed)
    chunks = [obs.tobytes()]
    for _ in range(steps):
        obs, *_ = env.step(env.action_space.sample())
        chunks.append(obs.tobytes())
    env.close()
    return b"".join(chunks)


@pytest.mark.parametrize("experiment", ["reacher", "reacher-noisy"])
def test_same_seed_same_bytes(experiment):
    assert _rollout_bytes(experiment, 3) == _rollout_bytes(experiment, 3)
    assert _rollout_bytes(experiment, 3) != _rollout_bytes(experiment, 4)


def test_envs_in_one_process_do_not_interfere():
    a, b = ReacherEnv(obs_mode="state"), ReacherEnv(obs_mode="state")
    a.reset(seed=0)
    sb, _ = b.reset(seed=1)
    for _ in range(5):
        a.step(np.ones(2, np.float32))
    assert np.array_equal(b._observe()[0], sb)  # b never moved while a was driven
    a.close()
    b.close()


def test_fingertip_agrees_with_forward_kinematics():
    env = ReacherEnv(obs_mode="state")
    rng = np.random.default_rng(0)
    env.reset(seed=0)
    for _ in range(20):
        _, _, _, _, info = env.step(rng.uniform(-1, 1, 2).astype(np.float32))
        q1, _, q2, _ = info["state"].astype(np.float64)
        np.testing.assert_allclose(info["fingertip"], fingertip(q1, q2), atol=2e-6)
    env.close()


def test_inverse_kinematics_round_trip():
    from srlfd.envs.reacher import sample_goals

    goals = sample_goals(np.random.default_rng(1), 100)
    for elbow in (1.0, -1.0):
        q = inverse_kinematics(goals, elbow)
        np.testing.assert_allclose(fingertip(q[:, 0], q[:, 1]), goals, atol=1e-9)
        assert np.all(np.sign(q[:, 1]) == elbow)


def test_mass_matrix_matches_pybullet():
    env = ReacherEnv(obs_mode="state")
    for q2 in (-2.5, 0.0, 0.7, 2.0):
        pb = np.array(env._client.calculateMassMatrix(6, [0.3, q2]))
        np.testing.assert_allclose(mass_matrix(q2), pb, rtol=1e-4, atol=1e-9)
    assert INERTIA_ABC[2] > 0
    env.close()


@pytest.mark.parametrize(
    ("offset", "success"), [(SUCCESS_RADIUS - 0.001, True), (SUCCESS_RADIUS + 0.001, False)]
)
def test_success_and_termination_at_radius(offset, success):
    env = ReacherEnv(obs_mode="state")
    tip = fingertip(0.4, 1.2)
    goal = tip + np.array([offset, 0.0])
    _, info = env.reset(seed=0, options={"state": (0.4, 1.2), "goal": goal})
    assert info["distance"] == pytest.approx(offset, abs=1e-6)
    _, reward, terminated, truncated, info = env.step(
        np.zeros(2, np.float32)
    )  # at rest, no torque: stays put
    assert (reward, terminated, info["is_success"]) == ((1.0, True, True) if success else (0.0, False, False))
    assert not truncated
    env.close()


def test_truncation_after_50_steps():
    env = ReacherEnv(obs_mode="state", goal=(0.0, 0.2))
    env.reset(seed=0, options={"state": (-np.pi / 2, 0.0)})  # pointing away from the goal, at rest
    for t in range(1, MAX_STEPS + 1):
        _, reward, terminated, truncated, _ = env.step(np.zeros(2, np.float32))
        assert reward == 0.0 and not terminated
        assert truncated == (t == MAX_STEPS)
    env.close()


def test_actions_are_clipped_and_nan_raises():
    def after(action):
        env = ReacherEnv(obs_mode="state")
        env.reset(seed=5)
        obs, *_ = env.step(np.asarray(action, np.float32))
        env.close()
        return obs

    np.testing.assert_array_equal(after([7.0, -3.0]), after([1.0, -1.0]))
    env = ReacherEnv(obs_mode="state")
    env.reset(seed=0)
    with pytest.raises(ValueError, match="not finite"):
        env.step(np.array([np.nan, 0.0], np.float32))
    env.close()


def test_distractor_moves_and_is_drawn():
    env = make_env("reacher", distractor=True).unwrapped
    _, info = env.reset(seed=2, options={"state": (0.0, 0.0)})
    frames, positions = [env.render_frame()], [info["distractor"]]
    for _ in range(10):
        _, _, _, _, info = env.step(np.zeros(2, np.float32))  # the arm stays still: only the ball moves
        frames.append(env.render_frame())
        positions.append(info["distractor"])
    steps = np.linalg.norm(np.diff(positions, axis=0), axis=-1)
    assert np.all(steps > 0.004)
    assert np.all(np.linalg.norm(positions, axis=-1) <= 0.25 + 1e-9)
    assert all(not np.array_equal(frames[0], f) for f in frames[1:])
    env.close()


@pytest.mark.parametrize("sigma", [10.0, 4.0])
def test_pixel_noise_has_requested_sigma(sigma):
    env = make_env("reacher", noise_sigma=sigma).unwrapped
    diffs = []
    for seed in range(3):
        obs, _ = env.reset(seed=seed)
        clean = env.render_frame()
        keep = (clean > 4 * sigma) & (clean < 255 - 4 * sigma)  # away from 0/255, where clipping would bias σ
        diffs.append((obs.astype(np.float64) - clean)[keep])
    d = np.concatenate(diffs)
    assert abs(d.mean()) < 0.2
    assert d.std() == pytest.approx(sigma, rel=0.03)
    env.close()


def test_clean_frames_show_the_arm():
    """The arm is visible at 64×64: both links' colours cover several pixels in every frame."""
    env = make_env("reacher").unwrapped
    for seed in range(5):
        obs, _ = env.reset(seed=seed)
        blue = (obs[..., 2] > 120) & (obs[..., 0] < 60)
        red = (obs[..., 0] > 120) & (obs[..., 2] < 60)
        assert blue.sum() >= 8 and red.sum() >= 8
    env.close()
