"""Oracle policies of the preliminary phase: goal-conditioned controllers on the ground truth + goal.

Every oracle exposes ``act(state, goal) -> action``, batched over numpy arrays: ``state`` is ``(B, 4)`` (or
``(4,)``) = (θ1, θ̇1, θ2, θ̇2) in rad and rad/s, ``goal`` is ``(B, 2)`` (or ``(2,)``) in m, and the action is
float32 ``(B, 2)`` (or ``(2,)``) in [−1, 1]. ``load(name)`` returns one:

* ``"analytic"`` — :class:`AnalyticOracle`: inverse kinematics + a discrete-time PD law on the arm's exact
  inertia (no training, deterministic); ``"analytic:POLE"`` sets its closed-loop pole (default 0.5: fast, 77 %
  of its action components saturated at ±1; 0.8: ~20 % saturated, the action a smooth function of the velocity);
* ``"reacher-sac"`` (or any registry name) — :class:`SacOracle`: the deterministic actor of SB3 SAC trained on
  ``state+goal`` (the paper's preliminary phase), stored in the registry as safetensors + JSON card, no pickle.

CLI (``srlfd oracle …``, parsed in :mod:`srlfd.oracle_cli`)::

    srlfd oracle eval --oracle analytic --episodes 500        # success rate within 50 steps (sparse, paper's)
    srlfd oracle train --steps 200000 --name reacher-sac       # SB3 SAC on state+goal, dense shaped reward
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any, Protocol

import numpy as np
import torch
from torch import nn

from srlfd.errors import SrlfdError
from srlfd.nn import Encoder
from srlfd.paths import registry_env_folders

__all__ = [
    "Oracle",
    "AnalyticOracle",
    "SacOracle",
    "SacActor",
    "load",
    "evaluate",
    "train_sac",
    "featurize",
    "save_frame_strip",
]

ORACLES = ("analytic", "reacher-sac")


class Oracle(Protocol):
    name: str

    def act(self, state: np.ndarray, goal: np.ndarray) -> np.ndarray: ...


def _batch(state: np.ndarray, goal: np.ndarray) -> tuple[np.ndarray, np.ndarray, bool]:
    state = np.asarray(state, dtype=np.float64)
    goal = np.asarray(goal, dtype=np.float64)
    single = state.ndim == 1
    state, goal = np.atleast_2d(state), np.atleast_2d(goal)
    if state.shape[-1] != 4 or goal.shape[-1] != 2:
        raise ValueError(f"oracle.act takes state (B, 4) and goal (B, 2); got {state.shape} and {goal.shape}")
    goal = np.broadcast_to(goal, (state.shape[0], 2))
    return state, goal, single


class AnalyticOracle:
    """Inverse kinematics + PD torque control, with the arm's exact inertia (``srlfd.envs.reacher.mass_matrix``).

    Of the two IK solutions (elbow up/down) it heads for the one closer in joint space (θ1 wrapped). The desired
    joint acceleration is the PD law ``kp·e − kd·θ̇`` whose gains place both poles of the discretised double
    integrator (semi-implicit Euler, as Bullet integrates) at ``pole``; the torque is ``M(θ2)·θ̈* + h(θ, θ̇)``
    (Coriolis/centrifugal terms included) scaled to the action unit and clipped to [−1, 1]. The arm is so light
    (pybullet ignores the MJCF armature and damping: ``docs/notes/environment.md``) that a plain hand-tuned PD either crawls or
    oscillates; with the inertia model the same gains work everywhere.
    """

    def __init__(self, pole: float = 0.5) -> None:
        """
        Args:
            pole: closed-loop pole of each joint per step, in [0, 1): 0 = deadbeat (fastest, overshoots once the
                torque saturates), larger = gentler. 0.5 reaches 0.999 success (``srlfd oracle eval``).
        """
        if not 0.0 <= pole < 1.0:
            raise ValueError(f"pole={pole} must be in [0, 1)")
        from srlfd.envs.reacher import TIMESTEP

        self.pole = float(pole)
        self.name = "analytic" if self.pole == 0.5 else f"analytic:{self.pole:g}"
        self.kp = (1.0 - pole) ** 2 / TIMESTEP**2  # 1/s²
        self.kd = (1.0 - pole**2) / TIMESTEP  # 1/s

    def act(self, state: np.ndarray, goal: np.ndarray) -> np.ndarray:
        from srlfd.envs.reacher import INERTIA_ABC, MAX_TORQUE, inverse_kinematics, mass_matrix, wrap_angle

        s, g, single = _batch(state, goal)
        q, v = s[:, [0, 2]], s[:, [1, 3]]
        errors = []
        for elbow in (1.0, -1.0):
            target = inverse_kinematics(g, elbow)
            errors.append(np.stack([wrap_angle(target[:, 0] - q[:, 0]), target[:, 1] - q[:, 1]], axis=-1))
        closer = np.abs(errors[0]).sum(-1) <= np.abs(errors[1]).sum(-1)
        e = np.where(closer[:, None], errors[0], errors[1])
        acc = self.kp * e - self.kd * v  # rad/s²
        tau = np.einsum("bij,bj->bi", mass_matrix(q[:, 1]), acc)
        b, s2 = INERTIA_ABC[1], np.sin(q[:, 1])
        tau[:, 0] += -b * s2 * (2 * v[:, 0] * v[:, 1] + v[:, 1] ** 2)
        tau[:, 1] += b * s2 * v[:, 0] ** 2
        action = np.clip(tau / MAX_TORQUE, -1.0, 1.0).astype(np.float32)
        return action[0] if single else action


# ---------------------------------------------------------------------------------------------- SAC oracle
def featurize(obs: np.ndarray) -> np.ndarray:
    """``state+goal`` observations ``(..., 6)`` -> SAC inputs ``(..., 8)``: (cos θ1, sin θ1, cos θ2, sin θ2,
    θ̇1/20, θ̇2/20, x_goal/0.2, y_goal/0.2). Angles as cos/sin avoid the ±π wrap; the scales bring velocities
    (up to pybullet's 100 rad/s cap) and goals (≤ 0.2 m) to order 1."""
    obs = np.asarray(obs, dtype=np.float32)
    q1, v1, q2, v2, gx, gy = np.moveaxis(obs, -1, 0)
    return np.stack(
        [np.cos(q1), np.sin(q1), np.cos(q2), np.sin(q2), v1 / 20, v2 / 20, gx / 0.2, gy / 0.2], axis=-1
    ).astype(np.float32)


class SacActor(Encoder):
    """SB3 SAC's deterministic actor, ``tanh(mu(latent_pi(featurize(state+goal))))``, as a plain module.

    Follows the registry's encoder contract so it is stored like any zoo entry: ``obs_shape`` (6,) = state + goal,
    ``latent_dim`` = the action size. Parameter names equal SB3's ``policy.actor`` ones (``latent_pi.*``, ``mu.*``).
    """

    obs_dtype = "float32"

    def __init__(
        self, hidden: tuple[int, ...] | list[int] = (256, 256), obs_dim: int = 6, act_dim: int = 2
    ) -> None:
        """
        Args:
            hidden: widths of the hidden ReLU layers (SB3 ``net_arch``; the paper's SAC: 256-256).
            obs_dim: size of ``state+goal`` (6).
            act_dim: number of joint torques (2).
        """
        super().__init__()
        self.obs_shape = (obs_dim,)
        self.latent_dim = act_dim
        layers: list[nn.Module] = []
        d = 8  # featurize()'s output size
        for h in hidden:
            layers += [nn.Linear(d, h), nn.ReLU()]
            d = h
        self.latent_pi = nn.Sequential(*layers)
        self.mu = nn.Linear(d, act_dim)

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        """``obs`` (B, 6) state+goal -> actions (B, 2) in [-1, 1] (same features as :func:`featurize`)."""
        q1, v1, q2, v2, gx, gy = obs.float().unbind(-1)
        x = torch.stack([q1.cos(), q1.sin(), q2.cos(), q2.sin(), v1 / 20, v2 / 20, gx / 0.2, gy / 0.2], -1)
        return torch.tanh(self.mu(self.latent_pi(x)))


class SacOracle:
    """A trained SAC actor (:class:`SacActor`) behind the oracle interface; deterministic (tanh of the mean)."""

    def __init__(self, actor: Any, name: str = "reacher-sac") -> None:
        self.actor = actor
        self.name = name
        self.card: dict[str, Any] = getattr(actor, "card", {})

    def act(self, state: np.ndarray, goal: np.ndarray) -> np.ndarray:
        s, g, single = _batch(state, goal)
        with torch.no_grad():
            a = self.actor(torch.from_numpy(np.concatenate([s, g], -1).astype(np.float32))).numpy()
        return a[0] if single else a


ORACLE_FOLDER = "oracles"


def oracle_paths() -> list[Path]:
    """Folders searched for SAC oracles, in order: each ``$SRLFD_REGISTRY`` folder, ``./checkpoints/oracles``,
    the shipped ``checkpoints/oracles``, then the encoder registry's own search path. Oracles live in an
    ``oracles/`` sub-folder so that ``srlfd zoo list`` (the encoders) does not list them."""
    from srlfd.registry import registry_paths, shipped_zoo

    return [
        *registry_env_folders(),
        Path.cwd() / "checkpoints" / ORACLE_FOLDER,
        shipped_zoo() / ORACLE_FOLDER,
        *registry_paths(),
    ]


def default_oracle_folder() -> Path:
    """Where ``srlfd oracle train`` writes without ``--registry``: the first ``$SRLFD_REGISTRY`` folder, else
    ``./checkpoints/oracles``."""
    env = registry_env_folders()
    return env[0] if env else Path.cwd() / "checkpoints" / ORACLE_FOLDER


def load(name: str = "analytic", registry: str | None = None) -> Oracle:
    """The oracle ``name``: ``"analytic"``, ``"sac"`` (= ``"reacher-sac"``) or the registry name of a SAC actor,
    looked up in ``registry`` if given, else along :func:`oracle_paths`. ``"analytic:0.8"`` is the analytic
    oracle with ``pole=0.8``."""
    if name == "analytic":
        return AnalyticOracle()
    if name.startswith("analytic:"):
        text = name.split(":", 1)[1]
        try:
            pole = float(text)
        except ValueError:
            pole = float("nan")
        if not 0.0 <= pole < 1.0:
            raise SrlfdError(
                f"oracle {name!r}: the pole after 'analytic:' must be a number in [0, 1), e.g. analytic:0.8"
            )
        return AnalyticOracle(pole)
    if name == "sac":
        name = "reacher-sac"
    from srlfd.registry import load_encoder

    folders = [Path(registry)] if registry is not None else oracle_paths()
    folder = next((f for f in folders if (f / f"{name}.json").is_file()), None)
    if folder is None:
        where = ", ".join(str(f) for f in folders)
        raise SrlfdError(
            f"no SAC oracle named {name!r} in {where}: train it with "
            f"`srlfd oracle train --name {name}`, or use --oracle analytic"
        )
    actor = load_encoder(name, registry=folder)
    if actor.card.get("method") != "sac-oracle":
        raise SrlfdError(f"registry entry {name!r} is a {actor.card.get('method')!r}, not a SAC oracle")
    return SacOracle(actor, name)


# ---------------------------------------------------------------------------------------------- evaluation
def evaluate(
    oracle: Oracle, episodes: int = 500, seed: int = 0, experiment: str = "reacher", n_envs: int = 16
) -> dict[str, float]:
    """Sparse success rate of ``oracle`` within 50 steps over ``episodes`` random starts and goals.

    Runs ``n_envs`` state-mode environments side by side so one batched ``act`` serves them all; episode ``i``
    is reset with seed ``seed + i``, so the result is reproducible and independent of ``n_envs``.
    Returns ``success_rate``, ``mean_steps`` (steps to success, or 50 on failure) and ``episodes``.
    """
    from srlfd.envs import make_env

    envs = [make_env(experiment, obs_mode="state+goal") for _ in range(min(n_envs, episodes))]
    successes, steps = [], []
    try:
        for start in range(0, episodes, len(envs)):
            batch = envs[: min(len(envs), episodes - start)]
            obs = np.stack([env.reset(seed=seed + start + i)[0] for i, env in enumerate(batch)])
            alive = np.ones(len(batch), bool)
            done_steps = np.full(len(batch), 0)
            won = np.zeros(len(batch), bool)
            t = 0
            while alive.any():
                actions = oracle.act(obs[:, :4], obs[:, 4:])
                t += 1
                for i in np.flatnonzero(alive):
                    o, _, term, trunc, info = batch[i].step(actions[i])
                    obs[i] = o
                    if term or trunc:
                        alive[i], won[i], done_steps[i] = False, bool(info["is_success"]), t
            successes += won.tolist()
            steps += done_steps.tolist()
    finally:
        for env in envs:
            env.close()
    return {
        "success_rate": float(np.mean(successes)),
        "mean_steps": float(np.mean(steps)),
        "episodes": episodes,
    }


# ---------------------------------------------------------------------------------------------- SAC training
def _dense_env(experiment: str, seed: int):
    """``state+goal`` Reacher with SAC features as observations and a dense training reward
    ``−distance/0.1 + 10·success`` (per step; the paper's sparse success is what :func:`evaluate` reports)."""
    import gymnasium as gym

    from srlfd.envs import make_env

    class DenseReacher(gym.Wrapper):
        def __init__(self, env: gym.Env) -> None:
            super().__init__(env)
            self.observation_space = gym.spaces.Box(-np.inf, np.inf, shape=(8,), dtype=np.float32)

        def reset(self, **kwargs):
            obs, info = self.env.reset(**kwargs)
            return featurize(obs), info

        def step(self, action):
            obs, _, term, trunc, info = self.env.step(action)
            reward = -info["distance"] / 0.1 + 10.0 * float(info["is_success"])
            return featurize(obs), reward, term, trunc, info

    env = DenseReacher(make_env(experiment, obs_mode="state+goal"))
    env.reset(seed=seed)
    return env


def train_sac(
    steps: int = 200_000,
    seed: int = 0,
    name: str = "reacher-sac",
    registry: str | None = None,
    learning_rate: float = 1e-3,
    batch_size: int = 256,
    learning_starts: int = 1000,
    gradient_steps: int = 1,
    eval_episodes: int = 200,
    overwrite: bool = False,
    command: str | None = None,
    device: str = "auto",
) -> dict[str, Any]:
    """Train SB3 SAC (MLP 256-256) on ``state+goal`` with a dense shaped reward, evaluate its sparse success
    rate and save the deterministic actor to the registry as ``name`` (safetensors + card, no pickle).

    Args:
        steps: environment steps of training.
        seed: seeds SB3, torch and the training env (evaluation uses seeds 10⁶ + i, disjoint from training).
        learning_rate: Adam step size of actor, critics and entropy coefficient (paper: 1e-3).
        batch_size: SAC mini-batch (transitions).
        learning_starts: random-action steps before the first update.
        gradient_steps: gradient steps per env step (update-to-data ratio).
        eval_episodes: episodes of the final sparse-success evaluation (recorded on the card).
    Returns the card fields written (``metrics.success_rate`` etc.) plus ``path``.
    """
    from stable_baselines3 import SAC

    from srlfd.registry import save_encoder

    torch.manual_seed(seed)
    env = _dense_env("reacher", seed)
    model = SAC(
        "MlpPolicy",
        env,
        learning_rate=learning_rate,
        batch_size=batch_size,
        seed=seed,
        learning_starts=learning_starts,
        gradient_steps=gradient_steps,
        policy_kwargs={"net_arch": [256, 256]},
        device=device,
        verbose=0,
    )
    t0 = time.perf_counter()
    model.learn(total_timesteps=steps, progress_bar=False)
    train_s = time.perf_counter() - t0
    env.close()

    actor = SacActor(hidden=(256, 256))
    sb3 = model.policy.actor.state_dict()
    mine = {k: sb3[k].detach().cpu() for k in actor.state_dict()}  # same key names: latent_pi.{0,2}, mu
    actor.load_state_dict(mine, strict=True)
    actor.eval()
    result = evaluate(SacOracle(actor, name), episodes=eval_episodes, seed=1_000_000)
    fields = {
        "method": "sac-oracle",
        "experiment": "reacher",
        "state_dim": 4,
        "dataset_id": None,
        "metrics": {
            "success_rate": result["success_rate"],
            "mean_steps": result["mean_steps"],
            "eval_episodes": eval_episodes,
            "train_steps": steps,
            "train_seconds": round(train_s, 1),
        },
        "quality": {},
        "command": command,
        "sac": {
            "learning_rate": learning_rate,
            "batch_size": batch_size,
            "learning_starts": learning_starts,
            "gradient_steps": gradient_steps,
            "seed": seed,
            "net_arch": [256, 256],
            "reward": "-distance/0.1 + 10*success (training only)",
        },
    }
    folder = registry if registry is not None else default_oracle_folder()
    path = save_encoder(actor, name, fields, registry=folder, overwrite=overwrite)
    return {**fields, "path": str(path)}


def save_frame_strip(path: str, seed: int = 0, n_frames: int = 8, scale: int = 4) -> np.ndarray:
    """Save a PNG of one analytic-oracle episode as the agent sees it: clean frames (top row) and the noisy
    variant (bottom row, σ = 10 noise + distractor) of the same episode, every few steps, upscaled ``scale``×
    with nearest-neighbour so the 64×64 pixels stay visible. Returns the image array (uint8 H×W×3)."""
    from PIL import Image

    from srlfd.envs.reacher import ReacherEnv

    oracle = AnalyticOracle()
    rows = []
    variants: tuple[dict[str, Any], ...] = ({}, {"noise_sigma": 10.0, "distractor": True})
    for kwargs in variants:
        env = ReacherEnv(**kwargs)
        obs, info = env.reset(seed=seed)
        frames = [obs]
        done = False
        while not done:
            obs, _, term, trunc, info = env.step(oracle.act(info["state"], info["goal"]))
            frames.append(obs)
            done = term or trunc
        env.close()
        picks = np.linspace(0, len(frames) - 1, n_frames).round().astype(int)
        pad = np.full((frames[0].shape[0], 2, 3), 255, np.uint8)  # white gutter between frames
        rows.append(np.concatenate([x for i in picks for x in (frames[i], pad)][:-1], axis=1))
    strip = np.concatenate([rows[0], np.full((2, rows[0].shape[1], 3), 255, np.uint8), rows[1]], axis=0)
    Image.fromarray(strip).resize(
        (strip.shape[1] * scale, strip.shape[0] * scale), Image.Resampling.NEAREST
    ).save(path)
    return strip
