"""Reacher env throughput: pixel-observation steps/s vs a raw pybullet loop, and SB3 SubprocVecEnv 1 vs 2 envs.

``python -m benchmarks reacher_env [--quick]``. The raw loop is the floor the env cannot beat: the same MJCF
world, ``setJointMotorControlArray`` + ``stepSimulation`` + a 64×64 TinyRenderer ``getCameraImage`` per step; the
env adds reading the joint/fingertip state, the reward, ``info`` and the uint8 conversion (target ≥ 0.9×).
"""

from __future__ import annotations

import time

import numpy as np


def _actions(n: int, seed: int = 0) -> np.ndarray:
    return np.random.default_rng(seed).uniform(-1, 1, (n, 2)).astype(np.float32)


def _env_rate(steps: int, **kwargs) -> float:
    from srlfd.envs.reacher import ReacherEnv

    env = ReacherEnv(**kwargs)
    env.reset(seed=0)
    acts = _actions(steps)
    t0 = time.perf_counter()
    for a in acts:
        _, _, term, trunc, _ = env.step(a)
        if term or trunc:
            env.reset()
    rate = steps / (time.perf_counter() - t0)
    env.close()
    return rate


def _raw_rate(steps: int) -> float:
    from srlfd.envs.reacher import _quiet_c_stdout

    with _quiet_c_stdout():
        import pybullet as p
        import pybullet_data
        from pybullet_utils import bullet_client

        c = bullet_client.BulletClient(connection_mode=p.DIRECT)
    c.setAdditionalSearchPath(pybullet_data.getDataPath())
    c.loadMJCF("mjcf/reacher.xml")
    c.setGravity(0, 0, 0)
    c.setTimeStep(0.0165)
    for j in (0, 2):
        c.setJointMotorControl2(6, j, p.VELOCITY_CONTROL, force=0)
    view = c.computeViewMatrix([0, 0, 0.5], [0, 0, 0], [0, 1, 0])
    proj = c.computeProjectionMatrixFOV(60, 1.0, 0.1, 1.0)
    acts = 0.05 * _actions(steps)
    t0 = time.perf_counter()
    for i, a in enumerate(acts):
        c.setJointMotorControlArray(6, [0, 2], p.TORQUE_CONTROL, forces=a.tolist())
        c.stepSimulation()
        c.getCameraImage(
            64, 64, view, proj, renderer=p.ER_TINY_RENDERER, shadow=0, flags=p.ER_NO_SEGMENTATION_MASK
        )
        if i % 50 == 49:  # same reset cadence as the env's 50-step episodes
            c.resetJointState(6, 0, 0.0, 0.0)
            c.resetJointState(6, 2, 0.0, 0.0)
    rate = steps / (time.perf_counter() - t0)
    c.disconnect()
    return rate


def _make(rank: int):
    def thunk():
        from srlfd.envs import make_env

        return make_env("reacher")

    return thunk


def _subproc_rate(n_envs: int, steps: int) -> float:
    from stable_baselines3.common.vec_env import SubprocVecEnv

    venv = SubprocVecEnv([_make(i) for i in range(n_envs)], start_method="spawn")
    venv.seed(0)
    venv.reset()
    acts = _actions(steps * n_envs).reshape(steps, n_envs, 2)
    t0 = time.perf_counter()
    for a in acts:
        venv.step(a)
    rate = steps * n_envs / (time.perf_counter() - t0)
    venv.close()
    return rate


def run(quick: bool = False) -> list[dict]:
    steps = 600 if quick else 4000
    reps = 1 if quick else 3
    # Interleave env and raw measurements so machine-load drift hits both alike; keep the best of each.
    env_r, raw_r, noisy_r = [], [], []
    for _ in range(reps):
        raw_r.append(_raw_rate(steps))
        env_r.append(_env_rate(steps))
        noisy_r.append(_env_rate(steps, noise_sigma=10.0, distractor=True))
    raw, env, noisy = max(raw_r), max(env_r), max(noisy_r)
    state = _env_rate(steps * 4, obs_mode="state")
    one = _subproc_rate(1, steps // 2)
    two = _subproc_rate(2, steps // 2)
    return [
        {"name": "raw pybullet step + 64x64 TinyRenderer", "value": raw, "unit": "steps/s"},
        {"name": "ReacherEnv pixels (clean)", "value": env, "unit": "steps/s", "ratio": env / raw},
        {
            "name": "ReacherEnv pixels (noise + distractor)",
            "value": noisy,
            "unit": "steps/s",
            "ratio": noisy / raw,
        },
        {"name": "ReacherEnv state obs (no rendering)", "value": state, "unit": "steps/s"},
        {"name": "SubprocVecEnv 1 env, pixels", "value": one, "unit": "steps/s"},
        {"name": "SubprocVecEnv 2 envs, pixels", "value": two, "unit": "steps/s", "ratio": two / one},
    ]
