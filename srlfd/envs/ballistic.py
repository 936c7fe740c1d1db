"""Ballistic projectile (paper §5): trajectory equations, the oracle law, and the Kalman filter baseline.

Units: metres, seconds, radians (degrees only where a name says ``_deg``). Everything is a whole-tensor
operation over a batch of paths; nothing loops over paths in Python.

Trajectory of a path launched from ``(0, y0)`` at speed ``v0`` and angle ``alpha0``::

    x(t) = v0 cos(alpha0) t                       vx(t) = v0 cos(alpha0)
    y(t) = -g t² / 2 + v0 sin(alpha0) t + y0      vy(t) = -g t + v0 sin(alpha0)
    x_max = v0 cos(alpha0) / g · (v0 sin(alpha0) + sqrt((v0 sin(alpha0))² + 2 g y0))
    t_max = x_max / (v0 cos(alpha0)),  dt = t_max / (T - 1)

so the ``T`` positions run from the launch to the landing point, one every ``dt``.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import Tensor

from srlfd.errors import ConfigError

__all__ = [
    "G",
    "T_POSITIONS",
    "Trajectories",
    "flight_time",
    "max_range",
    "trajectories",
    "draw_oracles",
    "ORACLE_V0_RANGE",
    "ORACLE_ALPHA_DEG_RANGE",
    "Y0_RANGE",
    "kalman_predictions",
    "tracking_error",
]

G = 9.81
"""Gravity, m/s²."""
T_POSITIONS = 12
"""Positions per path: 2 initialise the state, 10 are supervised (predict o_{t+1} from s_t, t = 1..10)."""
ORACLE_V0_RANGE = (10.0, 30.0)
"""Oracle law: each of the K oracles has v0 ~ U[10, 30] m/s ..."""
ORACLE_ALPHA_DEG_RANGE = (20.0, 70.0)
"""... and alpha0 ~ U[20°, 70°], drawn once from ``oracle_seed``."""
Y0_RANGE = (0.0, 30.0)
"""Every path starts at x0 = 0, y0 ~ U[0, 30] m."""


def max_range(v0: Tensor, alpha0: Tensor, y0: Tensor, g: float = G) -> Tensor:
    """Horizontal distance ``x_max`` (m) until the projectile is back at y = 0; inputs broadcast (m/s, rad, m)."""
    vs = v0 * torch.sin(alpha0)
    return v0 / g * torch.cos(alpha0) * (vs + torch.sqrt(vs * vs + 2.0 * g * y0))


def flight_time(v0: Tensor, alpha0: Tensor, y0: Tensor, g: float = G) -> Tensor:
    """Time of flight ``t_max = x_max / (v0 cos alpha0)`` (s)."""
    return max_range(v0, alpha0, y0, g) / (v0 * torch.cos(alpha0))


@dataclass
class Trajectories:
    """A batch of sampled paths; leading dims ``(*batch)`` are those of the broadcast inputs.

    Attributes:
        pos: ``(*batch, T, 2)`` positions ``o_t = (x_t, y_t)`` in m — the observations.
        vel: ``(*batch, T, 2)`` velocities ``(vx_t, vy_t)`` in m/s — the ground-truth state's other half.
        dt: ``(*batch,)`` time step in s.
    """

    pos: Tensor
    vel: Tensor
    dt: Tensor


def trajectories(
    v0: Tensor, alpha0: Tensor, y0: Tensor, n_positions: int = T_POSITIONS, g: float = G
) -> Trajectories:
    """Sample ``n_positions`` points of each path, launch to landing (``dt = t_max / (T - 1)``).

    Args:
        v0: launch speeds, m/s; ``alpha0``: launch angles, rad; ``y0``: launch heights, m (all broadcast together).
        n_positions: T (paper: 12).
    """
    if n_positions < 3:
        raise ConfigError(f"need at least 3 positions (2 to initialise, 1 to predict), got {n_positions}")
    v0, alpha0, y0 = torch.broadcast_tensors(v0, alpha0, y0)
    dt = flight_time(v0, alpha0, y0, g) / (n_positions - 1)
    steps = torch.arange(n_positions, dtype=dt.dtype, device=dt.device)
    t = dt.unsqueeze(-1) * steps  # (*batch, T)
    vx = (v0 * torch.cos(alpha0)).unsqueeze(-1).expand_as(t)
    vy0 = (v0 * torch.sin(alpha0)).unsqueeze(-1)
    x = vx * t
    y = -0.5 * g * t * t + vy0 * t + y0.unsqueeze(-1)
    vy = -g * t + vy0
    return Trajectories(pos=torch.stack([x, y], dim=-1), vel=torch.stack([vx, vy], dim=-1), dt=dt)


def draw_oracles(tasks: int, seed: int) -> tuple[Tensor, Tensor]:
    """The oracle law: ``(v0 (K,) m/s, alpha0 (K,) rad)``, v0 ~ U[10, 30], alpha0 ~ U[20°, 70°], from ``seed``.

    The oracles of ``tasks = K`` are the first K of any larger ``tasks`` with the same seed.
    """
    if tasks <= 0:
        raise ConfigError(f"tasks must be positive, got {tasks}")
    gen = torch.Generator().manual_seed(int(seed))
    # (K, 2), drawn row by row: the first K oracles of a larger K are the same, so the K sweep's sets are nested.
    u = torch.rand(tasks, 2, generator=gen, dtype=torch.float64)
    v0 = ORACLE_V0_RANGE[0] + (ORACLE_V0_RANGE[1] - ORACLE_V0_RANGE[0]) * u[:, 0]
    lo, hi = ORACLE_ALPHA_DEG_RANGE
    alpha0 = torch.deg2rad(lo + (hi - lo) * u[:, 1])
    return v0.float(), alpha0.float()


def tracking_error(pred: Tensor, target: Tensor, keep_dims: int = 0) -> Tensor:
    """The paper's metric: mean over predictions of the squared L2 distance (m²); shapes ``(..., 2)``.

    The one definition of the tracking error (pretraining loss, tracker loss and validation metric, Kalman
    baseline, ensembles). ``keep_dims`` leading axes are kept (not averaged): ``keep_dims=1`` on ``(M, ..., 2)``
    gives one error per ensemble member, ``(M,)``; ``0`` gives the scalar.
    """
    sq = ((pred - target) ** 2).sum(-1)
    if keep_dims == 0:
        return sq.mean()
    return sq.flatten(keep_dims).mean(-1)


def kalman_predictions(
    pos: Tensor,
    dt: Tensor,
    position_var: float = 0.0,
    velocity_var: float = 100.0,
    q: float = 0.0,
    r: float = 0.0,
    g: float = G,
) -> Tensor:
    """Predicted next positions of the paper's Kalman filter, ``(N, T - 2, 2)``: ô_{t+1} for t = 1..T-2.

    The filter (paper §5, eqs. of the "Kalman filter" paragraph): state ``(x, y, vx, vy)``, transition
    ``s_t = A s_{t-1} + B u`` with the known per-path ``dt`` and ``u = -g`` (gravity through B), measurement
    ``o_t = H s_t``. It is initialised from the first measurement: ``s_0 = (x_0, y_0, 0, 0)``,
    ``P_0 = diag(position_var, position_var, velocity_var, velocity_var)``; then, for t = 1..T-1, predict and
    update with ``o_t``. The prediction scored at step t is ``H (A ŝ_t + B u)`` against ``o_{t+1}``, the same
    10 predictions per path the learned trackers are scored on.

    Our convention (``position_var = 0``, ``Q = R = 0``, the literal reading of the paper) makes the filter exact
    after two measurements, so its error is ~1e-28 m²; with ``position_var = 1`` the first prediction is off and
    the mean error is a few 1e-2. The innovation covariance is inverted with a pseudo-inverse, because once the
    filter is exact ``P`` is 0 and so is ``H P Hᵀ + R``.

    Args:
        pos: ``(N, T, 2)`` measured positions, m.
        dt: ``(N,)`` time steps, s.
        position_var, velocity_var: initial variances of the position (m²) and velocity ((m/s)²) estimates.
        q, r: process / measurement noise variances (``Q = q I``, ``R = r I``).
    """
    if pos.dim() != 3 or pos.shape[-1] != 2:
        raise ConfigError(f"pos must be (N, T, 2), got {tuple(pos.shape)}")
    if dt.shape != pos.shape[:1]:
        raise ConfigError(f"dt must be (N,) = ({pos.shape[0]},), got {tuple(dt.shape)}")
    if min(position_var, velocity_var, q, r) < 0:
        raise ConfigError(
            f"variances must be non-negative, got position_var={position_var}, velocity_var={velocity_var}, "
            f"q={q}, r={r}"
        )
    out_dtype = pos.dtype
    pos = pos.double()
    dt = dt.double()
    n, n_t, _ = pos.shape
    eye4 = torch.eye(4, dtype=torch.float64)
    a = eye4.repeat(n, 1, 1)
    a[:, 0, 2] = dt
    a[:, 1, 3] = dt
    bu = torch.zeros(n, 4, dtype=torch.float64)
    bu[:, 1] = -0.5 * g * dt * dt
    bu[:, 3] = -g * dt
    h = eye4[:2]  # (2, 4)
    qm = q * eye4
    rm = r * torch.eye(2, dtype=torch.float64)
    s = torch.zeros(n, 4, dtype=torch.float64)
    s[:, :2] = pos[:, 0]
    p = torch.diag(
        torch.tensor([position_var, position_var, velocity_var, velocity_var], dtype=torch.float64)
    )
    p = p.repeat(n, 1, 1)
    preds = []
    for t in range(1, n_t):
        s_prior = torch.einsum("nij,nj->ni", a, s) + bu
        p_prior = a @ p @ a.transpose(1, 2) + qm
        innov_cov = h @ p_prior @ h.T + rm  # (N, 2, 2)
        gain = p_prior @ h.T @ torch.linalg.pinv(innov_cov, hermitian=True, atol=1e-12)
        s = s_prior + torch.einsum("nij,nj->ni", gain, pos[:, t] - s_prior[:, :2])
        p = (eye4 - gain @ h) @ p_prior
        if t < n_t - 1:
            preds.append((torch.einsum("nij,nj->ni", a, s) + bu)[:, :2])
    return torch.stack(preds, dim=1).to(out_dtype)
