"""PyBullet Reacher from pixels (paper §4), a gymnasium environment built on ``pybullet`` directly.

The world is pybullet_data's ``mjcf/reacher.xml``: a planar two-link arm (links of 0.10 m and 0.11 m from the
shoulder to the fingertip) torque-controlled at both joints. Following the authors' environment:

* physics step 0.0165 s, no gravity (the arm moves in the horizontal plane), one physics step per env step;
* torque = 0.05 × clip(a, −1, 1) N·m per joint;
* start θ1 ~ U(−π, π), θ2 ~ U(−2.65, 2.65), zero velocities; goal at angle U(0, 2π) and radius U(0.05, 0.20) m;
* success when the fingertip is within 0.015 m of the goal: reward 1 and ``terminated``; otherwise reward 0;
  ``truncated`` after 50 steps, so the mean return is the success rate;
* camera straight down on the origin at 0.5 m, field of view 60°, 64×64 RGB, rendered with TinyRenderer (a CPU
  rasteriser, identical on every machine). The goal is not drawn: one task = one goal.

``ReacherNoisy`` adds Gaussian pixel noise (σ = 10 on the 0–255 scale) and a ball distractor that starts at a
random position (the goal's radius law) with a random velocity and bounces inside a disc of radius 0.25 m.

Note (``docs/notes/environment.md``): pybullet does not apply the MJCF ``armature``/``damping``, so the arm is light and fast
(its mass matrix is ~1e-3 kg·m²; full torque reaches pybullet's 100 rad/s joint-velocity cap within a second).
:func:`mass_matrix` gives the exact inertia the analytic oracle needs.

The ground-truth state is (θ1, θ̇1, θ2, θ̇2): rad, rad/s, rad, rad/s, with θ1 wrapped to [−π, π) (the shoulder
joint is unlimited, so its raw angle grows without bound) and θ2 in the elbow's range [−3, 3].
"""

from __future__ import annotations

import atexit
import contextlib
import math
import weakref
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from srlfd.extras import require

__all__ = [
    "ReacherEnv",
    "LINK_LENGTHS",
    "SUCCESS_RADIUS",
    "MAX_STEPS",
    "TIMESTEP",
    "MAX_TORQUE",
    "fingertip",
    "inverse_kinematics",
    "mass_matrix",
    "sample_goals",
    "wrap_angle",
]

#: Shoulder→elbow and elbow→fingertip lengths (m), from ``mjcf/reacher.xml``.
LINK_LENGTHS = (0.10, 0.11)
#: Fingertip-to-goal distance (m) below which the task is solved.
SUCCESS_RADIUS = 0.015
#: Episode length cap (steps).
MAX_STEPS = 50
#: Physics step (s).
TIMESTEP = 0.0165
#: Torque (N·m) for an action of 1.
MAX_TORQUE = 0.05
#: Goal law: radius (m) and the start law of θ2 (rad).
GOAL_RADIUS = (0.05, 0.20)
THETA2_START = 2.65
#: Mass-matrix constants of the arm under pybullet (kg·m²): M = [[a + 2b cos θ2, c + b cos θ2], [c + b cos θ2, c]].
#: Measured with ``calculateMassMatrix`` (``tests/test_reacher_env.py`` checks them against pybullet).
INERTIA_ABC = (0.00092352, 0.00022410, 0.00028822)

_ARM_BODY = 6  # body index of the arm in loadMJCF's result (ground, 4 sides, root, arm, target)
_TARGET_BODY = 7
_JOINTS = (0, 2)  # joint0 (shoulder) and joint1 (elbow); 1, 3, 4 are fixed joints
_FINGERTIP_LINK = 4
_DISTRACTOR_RADIUS = 0.012  # m, a little larger than the fingertip (0.01 m) so it competes for attention
_DISTRACTOR_DISC = 0.25  # m, the distractor bounces inside this disc (always in view: half-width 0.289 m)
_DISTRACTOR_SPEED = (0.005, 0.015)  # m per step

# Colours (RGBA). MJCF colours do not survive TinyRenderer, so they are set explicitly; chosen for contrast at
# 64×64 on a mid-grey floor that keeps pixel values away from 0/255 (so σ = 10 noise is rarely clipped).
_FLOOR_RGBA = (0.55, 0.55, 0.55, 1.0)
_LINK0_RGBA = (0.05, 0.15, 0.85, 1.0)
_LINK1_RGBA = (0.85, 0.10, 0.10, 1.0)
_TIP_RGBA = (0.10, 0.90, 0.10, 1.0)
_ROOT_RGBA = (0.1, 0.1, 0.1, 1.0)
_DISTRACTOR_RGBA = (0.95, 0.85, 0.10, 1.0)


def wrap_angle(x: np.ndarray | float) -> np.ndarray:
    """Wrap angles (rad) to [−π, π)."""
    return (np.asarray(x) + np.pi) % (2 * np.pi) - np.pi


def fingertip(theta1: np.ndarray | float, theta2: np.ndarray | float) -> np.ndarray:
    """Forward kinematics: fingertip (x, y) in m, shape ``(..., 2)``, from joint angles (rad) of any shape."""
    t1, t2 = np.asarray(theta1, dtype=np.float64), np.asarray(theta2, dtype=np.float64)
    l1, l2 = LINK_LENGTHS
    return np.stack([l1 * np.cos(t1) + l2 * np.cos(t1 + t2), l1 * np.sin(t1) + l2 * np.sin(t1 + t2)], axis=-1)


def inverse_kinematics(goal: np.ndarray, elbow: np.ndarray | float = 1.0) -> np.ndarray:
    """Joint angles (θ1, θ2) in rad, shape ``(..., 2)``, that put the fingertip on ``goal`` (``(..., 2)``, m).

    ``elbow`` (broadcast with the batch) picks the branch: θ2 ≥ 0 where ``elbow >= 0``, else θ2 < 0. Goals out of
    reach are projected onto the reachable annulus [|l1 − l2|, l1 + l2].
    """
    goal = np.asarray(goal, dtype=np.float64)
    l1, l2 = LINK_LENGTHS
    r = np.clip(np.linalg.norm(goal, axis=-1), abs(l1 - l2) + 1e-9, l1 + l2 - 1e-9)
    cos2 = np.clip((r**2 - l1**2 - l2**2) / (2 * l1 * l2), -1.0, 1.0)
    t2 = np.arccos(cos2) * np.where(np.asarray(elbow) >= 0, 1.0, -1.0)
    t1 = np.arctan2(goal[..., 1], goal[..., 0]) - np.arctan2(l2 * np.sin(t2), l1 + l2 * np.cos(t2))
    return np.stack([wrap_angle(t1), t2], axis=-1)


def mass_matrix(theta2: np.ndarray | float) -> np.ndarray:
    """The arm's joint-space inertia (kg·m²), shape ``(..., 2, 2)``, as pybullet simulates it (no armature)."""
    a, b, c = INERTIA_ABC
    cos2 = np.cos(np.asarray(theta2, dtype=np.float64))
    m = np.empty((*cos2.shape, 2, 2))
    m[..., 0, 0] = a + 2 * b * cos2
    m[..., 0, 1] = m[..., 1, 0] = c + b * cos2
    m[..., 1, 1] = c
    return m


def sample_goals(rng: np.random.Generator, n: int | None = None) -> np.ndarray:
    """Goals from the paper's law (angle U(0, 2π), radius U(0.05, 0.20) m): shape ``(2,)`` or ``(n, 2)``, m."""
    angle = rng.uniform(0.0, 2 * np.pi, size=n)
    radius = rng.uniform(*GOAL_RADIUS, size=n)
    return np.stack([radius * np.cos(angle), radius * np.sin(angle)], axis=-1)


#: Open environments; closed at interpreter exit, before pybullet's module is torn down (BulletClient.__del__
#: would otherwise raise "catching classes that do not inherit from BaseException" during shutdown).
_LIVE_ENVS: weakref.WeakSet = weakref.WeakSet()


@atexit.register
def _close_live_envs() -> None:
    for env in list(_LIVE_ENVS):
        env.close()


@contextlib.contextmanager
def _quiet_c_stdout():
    """Silence C-level writes to stdout and stderr (fds 1, 2) inside the block: pybullet prints its build time
    and ``argv[0]=`` on every import/connect, which would pollute CLI output and progress bars."""
    import ctypes
    import os
    import sys

    try:
        fds = [sys.stdout.fileno(), sys.stderr.fileno()]
    except (AttributeError, OSError, ValueError):  # pytest capture or no real std streams: nothing to silence
        yield
        return
    libc = ctypes.CDLL(None)
    sys.stdout.flush()
    sys.stderr.flush()
    saved = [os.dup(fd) for fd in fds]
    try:
        with open(os.devnull, "wb") as devnull:
            for fd in fds:
                os.dup2(devnull.fileno(), fd)
        yield
    finally:
        libc.fflush(None)  # C stdio buffers what it printed; flush it into /dev/null before restoring
        for fd, old in zip(fds, saved, strict=True):
            os.dup2(old, fd)
            os.close(old)


class ReacherEnv(gym.Env):
    """Goal reaching with a two-link arm, observed as pixels or as the ground-truth state.

    Every episode's ``info`` carries ``state`` (θ1, θ̇1, θ2, θ̇2), ``fingertip`` and ``goal`` (m, shape (2,)),
    ``distance`` (m) and ``is_success``. Each instance owns its own pybullet client (``p.DIRECT``), so several
    environments in one process never interfere; :meth:`close` disconnects it.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": int(round(1 / TIMESTEP))}

    def __init__(
        self,
        obs_mode: str = "pixels",
        goal: tuple[float, float] | np.ndarray | None = None,
        image_size: int = 64,
        noise_sigma: float = 0.0,
        distractor: bool = False,
        max_steps: int = MAX_STEPS,
        render_mode: str | None = None,
    ) -> None:
        """
        Args:
            obs_mode: ``"pixels"`` (uint8 ``(image_size, image_size, 3)``), ``"state"`` (float32 (θ1, θ̇1, θ2, θ̇2))
                or ``"state+goal"`` (float32, the state then the goal's (x, y) in m).
            goal: a fixed goal (x, y) in m (one task), or ``None`` for a new goal from the goal law at every reset.
                ``reset(options={"goal": (x, y)})`` overrides it for one episode.
            image_size: side of the square RGB observation, in pixels (the paper uses 64).
            noise_sigma: standard deviation of the Gaussian pixel noise on the 0–255 scale (0 = clean, paper: 10).
            distractor: add the moving ball distractor.
            max_steps: truncation horizon in steps (the paper: 50).
            render_mode: ``"rgb_array"`` or ``None``; :meth:`render` returns the clean frame.
        """
        if obs_mode not in ("pixels", "state", "state+goal"):
            raise ValueError(f"obs_mode={obs_mode!r}: use 'pixels', 'state' or 'state+goal'")
        if image_size < 8:
            raise ValueError(
                f"image_size={image_size} is too small: use at least 8 pixels (the paper uses 64)"
            )
        if noise_sigma < 0:
            raise ValueError(
                f"noise_sigma={noise_sigma} must be >= 0 (0 = no noise, the paper's noisy variant: 10)"
            )
        if render_mode not in (None, "rgb_array"):
            raise ValueError(f"render_mode={render_mode!r}: only 'rgb_array' (or None) is supported")
        self.obs_mode = obs_mode
        self.fixed_goal = None if goal is None else np.asarray(goal, dtype=np.float64).reshape(2)
        self.image_size = int(image_size)
        self.noise_sigma = float(noise_sigma)
        self.distractor = bool(distractor)
        self.max_steps = int(max_steps)
        self.render_mode = render_mode

        self.action_space = spaces.Box(-1.0, 1.0, shape=(2,), dtype=np.float32)
        if obs_mode == "pixels":
            self.observation_space = spaces.Box(
                0, 255, shape=(self.image_size, self.image_size, 3), dtype=np.uint8
            )
        else:
            dim = 4 if obs_mode == "state" else 6
            self.observation_space = spaces.Box(-np.inf, np.inf, shape=(dim,), dtype=np.float32)

        self._client: Any = None
        _LIVE_ENVS.add(self)
        self._goal = np.zeros(2)
        self._ball_pos = np.zeros(2)
        self._ball_vel = np.zeros(2)
        self._steps = 0
        self._connect()

    # ------------------------------------------------------------------ pybullet world
    def _connect(self) -> None:
        with _quiet_c_stdout():  # pybullet prints its build time and "argv[0]=" from C, polluting CLI output
            p = require("pybullet", "the Reacher env")  # the `envs` extra; a one-line error without it
            import pybullet_data
            from pybullet_utils import bullet_client

            c = bullet_client.BulletClient(connection_mode=p.DIRECT)
        self._p = p
        self._client = c
        c.setAdditionalSearchPath(pybullet_data.getDataPath())
        bodies = c.loadMJCF("mjcf/reacher.xml")
        if len(bodies) != 8:
            raise RuntimeError(
                f"mjcf/reacher.xml loaded {len(bodies)} bodies, expected 8: pybullet_data changed?"
            )
        c.setGravity(0, 0, 0)
        c.setTimeStep(TIMESTEP)
        # Disable the default velocity motors, otherwise they fight the torques we apply.
        for j in _JOINTS:
            c.setJointMotorControl2(_ARM_BODY, j, p.VELOCITY_CONTROL, force=0)
        # Colours: TinyRenderer ignores the MJCF rgba, so set every visual explicitly.
        c.changeVisualShape(0, -1, rgbaColor=_FLOOR_RGBA, textureUniqueId=-1)  # drop the checker texture
        c.changeVisualShape(5, -1, rgbaColor=_ROOT_RGBA)
        c.changeVisualShape(_ARM_BODY, 1, rgbaColor=_LINK0_RGBA)
        c.changeVisualShape(_ARM_BODY, 3, rgbaColor=_LINK1_RGBA)
        c.changeVisualShape(_ARM_BODY, 4, rgbaColor=_TIP_RGBA)
        c.changeVisualShape(_TARGET_BODY, 2, rgbaColor=(0, 0, 0, 0))  # the goal is not drawn
        self._ball = -1
        if self.distractor:
            vis = c.createVisualShape(p.GEOM_SPHERE, radius=_DISTRACTOR_RADIUS, rgbaColor=_DISTRACTOR_RGBA)
            self._ball = c.createMultiBody(baseMass=0, baseVisualShapeIndex=vis, basePosition=[0, 0, 0.01])
        self._view = c.computeViewMatrix(
            cameraEyePosition=[0, 0, 0.5], cameraTargetPosition=[0, 0, 0], cameraUpVector=[0, 1, 0]
        )
        self._proj = c.computeProjectionMatrixFOV(fov=60, aspect=1.0, nearVal=0.1, farVal=1.0)

    def render_frame(self, size: int | None = None) -> np.ndarray:
        """The current clean frame (no pixel noise): uint8 ``(size, size, 3)``, ``size`` defaults to ``image_size``."""
        size = self.image_size if size is None else int(size)
        _, _, rgba, _, _ = self._client.getCameraImage(
            size,
            size,
            self._view,
            self._proj,
            renderer=self._p.ER_TINY_RENDERER,
            shadow=0,
            flags=self._p.ER_NO_SEGMENTATION_MASK,
        )
        return np.asarray(rgba, dtype=np.uint8).reshape(size, size, 4)[:, :, :3]

    def _joint_state(self) -> np.ndarray:
        (q1, v1, *_), (q2, v2, *_) = self._client.getJointStates(_ARM_BODY, _JOINTS)
        return np.array([wrap_angle(q1), v1, q2, v2], dtype=np.float64)

    def _fingertip(self) -> np.ndarray:
        pos = self._client.getLinkState(_ARM_BODY, _FINGERTIP_LINK, computeForwardKinematics=True)[4]
        return np.array(pos[:2], dtype=np.float64)

    def _move_ball(self) -> None:
        pos = self._ball_pos + self._ball_vel
        r = np.linalg.norm(pos)
        if r > _DISTRACTOR_DISC:  # specular bounce off the disc's edge
            n = pos / r
            self._ball_vel = self._ball_vel - 2 * np.dot(self._ball_vel, n) * n
            pos = n * (2 * _DISTRACTOR_DISC - r)
        self._ball_pos = pos
        self._client.resetBasePositionAndOrientation(self._ball, [pos[0], pos[1], 0.012], [0, 0, 0, 1])

    def _observe(self) -> tuple[np.ndarray, dict[str, Any]]:
        state = self._joint_state()
        tip = self._fingertip()
        dist = float(np.linalg.norm(tip - self._goal))
        info = {
            "state": state.astype(np.float32),
            "fingertip": tip,
            "goal": self._goal.copy(),
            "distance": dist,
            "is_success": dist < SUCCESS_RADIUS,
        }
        if self.distractor:
            info["distractor"] = self._ball_pos.copy()
        if self.obs_mode == "pixels":
            obs = self.render_frame()
            if self.noise_sigma > 0:  # float32 and in-place: keeps the noisy env within ~10% of the clean one
                noisy = self.np_random.standard_normal(obs.shape, dtype=np.float32)
                noisy *= self.noise_sigma
                noisy += obs
                np.rint(noisy, out=noisy)
                np.clip(noisy, 0, 255, out=noisy)
                obs = noisy.astype(np.uint8)
        elif self.obs_mode == "state":
            obs = state.astype(np.float32)
        else:
            obs = np.concatenate([state, self._goal]).astype(np.float32)
        return obs, info

    # ------------------------------------------------------------------ gymnasium API
    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        """Random start (θ1 ~ U(−π, π), θ2 ~ U(−2.65, 2.65), at rest) and goal; ``options`` may hold ``goal``
        (x, y in m) and/or ``state`` (θ1, θ2) to start from, for reproducible evaluations."""
        super().reset(seed=seed)
        options = options or {}
        rng = self.np_random
        if "goal" in options:
            self._goal = np.asarray(options["goal"], dtype=np.float64).reshape(2)
        elif self.fixed_goal is not None:
            self._goal = self.fixed_goal.copy()
        else:
            self._goal = sample_goals(rng)
        if "state" in options:
            q1, q2 = np.asarray(options["state"], dtype=np.float64).reshape(-1)[:2]
        else:
            q1, q2 = rng.uniform(-np.pi, np.pi), rng.uniform(-THETA2_START, THETA2_START)
        self._client.resetJointState(_ARM_BODY, _JOINTS[0], float(q1), 0.0)
        self._client.resetJointState(_ARM_BODY, _JOINTS[1], float(q2), 0.0)
        if self.distractor:
            self._ball_pos = sample_goals(rng)
            angle, speed = rng.uniform(0, 2 * np.pi), rng.uniform(*_DISTRACTOR_SPEED)
            self._ball_vel = speed * np.array([math.cos(angle), math.sin(angle)])
            self._move_ball()
        self._steps = 0
        return self._observe()

    def step(self, action):
        a = np.asarray(action, dtype=np.float64).reshape(-1)
        if a.shape != (2,):
            raise ValueError(f"action has shape {np.shape(action)}: the Reacher takes 2 torques in [-1, 1]")
        if not np.all(np.isfinite(a)):
            raise ValueError(
                f"action {a.tolist()} is not finite: check the policy's outputs (NaN/inf torques)"
            )
        torque = MAX_TORQUE * np.clip(a, -1.0, 1.0)
        self._client.setJointMotorControlArray(
            _ARM_BODY, _JOINTS, self._p.TORQUE_CONTROL, forces=torque.tolist()
        )
        self._client.stepSimulation()
        if self.distractor:
            self._move_ball()
        self._steps += 1
        obs, info = self._observe()
        terminated = bool(info["is_success"])
        truncated = (not terminated) and self._steps >= self.max_steps
        return obs, float(terminated), terminated, truncated, info

    def render(self):
        if self.render_mode == "rgb_array":
            return self.render_frame()
        return None

    def close(self) -> None:
        if self._client is not None:
            # Already disconnected (e.g. at interpreter exit): nothing left to free.
            with contextlib.suppress(Exception):
                self._client.disconnect()
            self._client = None

    def __del__(self) -> None:
        self.close()
