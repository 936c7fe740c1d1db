"""Representation quality against the Reacher ground truth, measured at export and stored on the card.

Targets ``y`` (6 per sample): ``(cos θ1, sin θ1, cos θ2, sin θ2, θ̇1, θ̇2)`` from the ground-truth state
``(θ1, θ̇1, θ2, θ̇2)`` (radians, rad/s); angles go through cos/sin because they wrap. The representation ``z`` is the
policy state ``[φ(o_{t-1}), φ(o_t)]`` (``2 × latent_dim``), the same input a transfer learner sees.

* ``linear_probe_r2``: ridge regression ``z → y`` (features standardised, α = 1) fitted on a bounded sample of the
  TRAINING demonstrations and scored on the VALIDATION demonstrations; R² averaged uniformly over the 6 targets
  (1 = every target is a linear function of the state; 0 = no better than the mean; can be negative).
* ``knn_mse``: for each validation sample, the mean over its ``k = 5`` nearest neighbours in representation space
  (Euclidean, itself excluded) of the squared distance between their targets, each target standardised to unit
  variance on the validation set; averaged over samples. 0 = neighbours in z are neighbours in the ground truth;
  an uninformative representation gives ≈ 2 × 6 = 12.
* ``knn_mse_per_target``: the same quantity split by target (they sum to ``knn_mse``; each ≈ 2 when uninformative),
  which shows whether the state holds the joint velocities as well as the angles.
* ``knn_probe_r2``: a nonlinear read-out: a 5-nearest-neighbour regressor ``z → y`` fitted on the training sample,
  R² on the validation sample, per target (``knn_probe_r2_per_target``) and averaged. Unlike the linear probe it
  credits information a policy network can read through any smooth function of the state.
* ``mlp_probe_r2``: a trained nonlinear read-out, a small MLP ``z → y`` fitted on the training sample (early
  stopping on a tenth of it), R² per target on the validation sample. What the state holds, whatever its layout: an
  invertible linear map of ``z`` leaves it (nearly) unchanged, while it can move ``knn_mse`` a lot. Not on the
  cards (a study's read-out: ``python -m benchmarks.state_geometry``).
* ``gt_correlation``: for each target, the largest absolute Pearson correlation with any single state dimension,
  on the validation set; the card stores their mean and the per-target values (``gt_correlation_per_target``).
"""

from __future__ import annotations

import copy
from typing import Any

import numpy as np
import torch
from torch import Tensor

from srlfd.errors import ConfigError
from srlfd.nn import FrameEncoder, mlp

__all__ = [
    "TARGET_NAMES",
    "probe_targets",
    "linear_probe_r2",
    "knn_mse",
    "knn_mse_per_target",
    "knn_probe_r2",
    "mlp_probe_r2",
    "gt_correlation",
    "encode_states",
    "representation_quality",
    "quality_from_module",
    "quality_on_dataset",
    "dataset_quality_data",
    "BALLISTIC_TARGETS",
    "ballistic_probe_r2",
]

TARGET_NAMES = ("cos_theta1", "sin_theta1", "cos_theta2", "sin_theta2", "dtheta1", "dtheta2")


def probe_targets(state: np.ndarray | Tensor) -> np.ndarray:
    """``(N, 4)`` ground truth ``(θ1, θ̇1, θ2, θ̇2)`` → ``(N, 6)`` ``(cos θ1, sin θ1, cos θ2, sin θ2, θ̇1, θ̇2)``."""
    s = np.asarray(state, dtype=np.float64)
    if not (s.ndim == 2 and s.shape[1] == 4):
        raise ConfigError(f"state must be (N, 4) = (θ1, θ̇1, θ2, θ̇2), got {s.shape}")
    return np.stack(
        [np.cos(s[:, 0]), np.sin(s[:, 0]), np.cos(s[:, 2]), np.sin(s[:, 2]), s[:, 1], s[:, 3]], axis=1
    )


def linear_probe_r2(
    z_fit: np.ndarray, y_fit: np.ndarray, z_eval: np.ndarray, y_eval: np.ndarray, alpha: float = 1.0
) -> tuple[float, list[float]]:
    """Ridge probe fitted on ``(z_fit, y_fit)``, R² on ``(z_eval, y_eval)``: (uniform mean, per-target list)."""
    from sklearn.linear_model import Ridge
    from sklearn.metrics import r2_score
    from sklearn.pipeline import make_pipeline
    from sklearn.preprocessing import StandardScaler

    probe = make_pipeline(StandardScaler(), Ridge(alpha=alpha)).fit(z_fit, y_fit)
    pred = probe.predict(z_eval)
    per = r2_score(y_eval, pred, multioutput="raw_values")
    return float(np.mean(per)), [float(v) for v in per]


def knn_mse(z: np.ndarray, y: np.ndarray, k: int = 5) -> float:
    """Mean squared target distance (targets standardised) to the ``k`` nearest neighbours of each sample in ``z``."""
    return float(sum(knn_mse_per_target(z, y, k)))


def knn_mse_per_target(z: np.ndarray, y: np.ndarray, k: int = 5) -> list[float]:
    """:func:`knn_mse` split by target column of ``y`` (``(N, T)`` → ``T`` values summing to the total)."""
    from sklearn.neighbors import NearestNeighbors

    n = z.shape[0]
    if n <= k:
        raise ConfigError(f"knn_mse needs more than k={k} samples, got {n}")
    std = y.std(axis=0)
    y = (y - y.mean(axis=0)) / np.where(std > 0, std, 1.0)
    _, nbr = NearestNeighbors(n_neighbors=k + 1).fit(z).kneighbors(z)
    # Drop the sample itself (with exact duplicates it may not come first): keep the first k other indices.
    others = np.empty((n, k), dtype=np.int64)
    for i in range(n):
        row = nbr[i][nbr[i] != i]
        others[i] = row[:k]
    return [float(v) for v in ((y[others] - y[:, None, :]) ** 2).mean(axis=(0, 1))]


def knn_probe_r2(
    z_fit: np.ndarray, y_fit: np.ndarray, z_eval: np.ndarray, y_eval: np.ndarray, k: int = 5
) -> tuple[float, list[float]]:
    """``k``-nearest-neighbour regression ``z → y`` (features standardised on the fit set), R² on the eval set:
    (uniform mean, per-target list)."""
    from sklearn.metrics import r2_score
    from sklearn.neighbors import KNeighborsRegressor

    mu, sd = z_fit.mean(axis=0), z_fit.std(axis=0)
    sd = np.where(sd > 0, sd, 1.0)
    pred = KNeighborsRegressor(n_neighbors=k).fit((z_fit - mu) / sd, y_fit).predict((z_eval - mu) / sd)
    per = r2_score(y_eval, pred, multioutput="raw_values")
    return float(np.mean(per)), [float(v) for v in per]


def mlp_probe_r2(
    z_fit: np.ndarray,
    y_fit: np.ndarray,
    z_eval: np.ndarray,
    y_eval: np.ndarray,
    hidden: int = 256,
    epochs: int = 60,
    batch_size: int = 256,
    lr: float = 1e-3,
    seed: int = 0,
) -> tuple[float, list[float]]:
    """An MLP read-out ``z → y`` (``(N, D)`` → ``(N, T)``; two ReLU layers of ``hidden`` units, Adam at ``lr``,
    ``epochs`` passes of ``batch_size``), features and targets standardised on the fit set. A tenth of the fit set
    is held out and the weights of its lowest MSE are kept (early stopping). Returns the R² on the eval set:
    (uniform mean, per-target list). Seeded by ``seed`` on a private generator: the same inputs give the same
    numbers; one thread takes ~10–20 s for 20 000 × 48 inputs."""
    from sklearn.metrics import r2_score

    gen = torch.Generator().manual_seed(seed)
    mu, sd = z_fit.mean(axis=0), z_fit.std(axis=0)
    sd = np.where(sd > 0, sd, 1.0)
    y_mu, y_sd = y_fit.mean(axis=0), y_fit.std(axis=0)
    y_sd = np.where(y_sd > 0, y_sd, 1.0)
    x = torch.as_tensor((z_fit - mu) / sd, dtype=torch.float32)
    t = torch.as_tensor((y_fit - y_mu) / y_sd, dtype=torch.float32)
    perm = torch.randperm(len(x), generator=gen)
    n_hold = max(1, len(x) // 10)
    hold, train = perm[:n_hold], perm[n_hold:]
    net = mlp(x.shape[1], (hidden, hidden), t.shape[1])
    for lin in (m for m in net if isinstance(m, torch.nn.Linear)):
        bound = 1.0 / np.sqrt(lin.in_features)  # PyTorch's default init, drawn from the private generator
        torch.nn.init.uniform_(lin.weight, -bound, bound, generator=gen)
        torch.nn.init.uniform_(lin.bias, -bound, bound, generator=gen)
    opt = torch.optim.Adam(net.parameters(), lr=lr)
    best, best_state = float("inf"), copy.deepcopy(net.state_dict())
    for _ in range(epochs):
        order = train[torch.randperm(len(train), generator=gen)]
        for i in range(0, len(order), batch_size):
            idx = order[i : i + batch_size]
            loss = torch.nn.functional.mse_loss(net(x[idx]), t[idx])
            opt.zero_grad()
            loss.backward()
            opt.step()
        with torch.no_grad():
            held = float(torch.nn.functional.mse_loss(net(x[hold]), t[hold]))
        if held < best:
            best, best_state = held, copy.deepcopy(net.state_dict())
    net.load_state_dict(best_state)
    with torch.no_grad():
        pred = net(torch.as_tensor((z_eval - mu) / sd, dtype=torch.float32)).numpy() * y_sd + y_mu
    per = r2_score(y_eval, pred, multioutput="raw_values")
    return float(np.mean(per)), [float(v) for v in per]


def gt_correlation(z: np.ndarray, y: np.ndarray) -> list[float]:
    """For each target column of ``y``, max over columns of ``z`` of the absolute Pearson correlation (0 if constant)."""
    zc = z - z.mean(axis=0)
    yc = y - y.mean(axis=0)
    zn = np.linalg.norm(zc, axis=0)
    yn = np.linalg.norm(yc, axis=0)
    with np.errstate(divide="ignore", invalid="ignore"):
        corr = (zc.T @ yc) / np.outer(zn, yn)
    corr = np.nan_to_num(corr, nan=0.0, posinf=0.0, neginf=0.0)
    return [float(v) for v in np.abs(corr).max(axis=0)]


@torch.no_grad()
def encode_states(encoder: FrameEncoder, prev: Tensor, obs: Tensor, batch_size: int = 1024) -> np.ndarray:
    """``[φ(o_{t-1}), φ(o_t)]`` for uint8 frame batches ``prev``, ``obs`` ``(N, H, W, 3)`` → ``(N, 2·latent)``."""
    was_training = encoder.training
    encoder.eval()
    device = next(iter(encoder.buffers()), next(iter(encoder.parameters()), torch.empty(0))).device
    out = []
    for a in range(0, obs.shape[0], batch_size):
        p, o = prev[a : a + batch_size].to(device), obs[a : a + batch_size].to(device)
        out.append(encoder.encode_pair(p, o).float().cpu())
    encoder.train(was_training)
    return torch.cat(out).numpy().astype(np.float64)


def representation_quality(
    encoder: FrameEncoder, train: dict[str, Tensor], val: dict[str, Tensor], k: int = 5
) -> dict[str, Any]:
    """Every metric above; ``train`` / ``val`` are ``{"prev", "obs", "state"}`` as ``quality_data`` returns them."""
    z_fit, z_val = (
        encode_states(encoder, train["prev"], train["obs"]),
        encode_states(encoder, val["prev"], val["obs"]),
    )
    y_fit, y_val = probe_targets(train["state"]), probe_targets(val["state"])
    r2, r2_per = linear_probe_r2(z_fit, y_fit, z_val, y_val)
    corr = gt_correlation(z_val, y_val)
    knn_per = knn_mse_per_target(z_val, y_val, k=k)
    knn_r2, knn_r2_per = knn_probe_r2(z_fit, y_fit, z_val, y_val, k=k)
    return {
        "linear_probe_r2": r2,
        "linear_probe_r2_per_target": dict(zip(TARGET_NAMES, r2_per, strict=True)),
        "knn_mse": float(sum(knn_per)),
        "knn_mse_per_target": dict(zip(TARGET_NAMES, knn_per, strict=True)),
        "knn_probe_r2": knn_r2,
        "knn_probe_r2_per_target": dict(zip(TARGET_NAMES, knn_r2_per, strict=True)),
        "gt_correlation": float(np.mean(corr)),
        "gt_correlation_per_target": dict(zip(TARGET_NAMES, corr, strict=True)),
        "quality_samples": {"fit": int(z_fit.shape[0]), "eval": int(z_val.shape[0]), "knn_k": k},
    }


def quality_from_module(module: Any, max_fit: int = 20_000, max_eval: int = 10_000) -> dict[str, Any]:
    """Quality of ``module.encoder()`` on its trainer's datamodule (``{}`` when there is none, e.g. ``srlfd export``).

    The probe is fitted on at most ``max_fit`` training samples and scored on at most ``max_eval`` validation
    samples (seeded uniform subsets), which bounds memory and time on the full dataset.
    """
    trainer = getattr(module, "_trainer", None)
    dm = getattr(trainer, "datamodule", None) if trainer is not None else None
    if dm is None or not hasattr(dm, "quality_data"):
        return {}
    return representation_quality(
        module.encoder(), dm.quality_data("train", max_fit, seed=0), dm.quality_data("val", max_eval, seed=1)
    )


def dataset_quality_data(
    dataset: str, image_shape: tuple[int, ...] = (64, 64, 3), max_fit: int = 20_000, max_eval: int = 10_000
) -> tuple[dict[str, Tensor], dict[str, Tensor]]:
    """The ``(train, val)`` samples :func:`representation_quality` takes, from the demonstration dataset
    ``dataset`` (its training id, ``srlfd/{experiment}-k{K}[-p{T}v{V}][-{oracle}]-train-v0``; the validation split is the
    matching ``-val-`` id): the same bounded seeded subsets as the card's, ``max_fit`` training and ``max_eval``
    validation pairs. Load once, measure several encoders on it."""
    from srlfd.datamodules.reacher import ReacherDemoDataModule
    from srlfd.demos import parse_dataset_id

    info = parse_dataset_id(dataset)
    if info is None or info["split"] != "train":
        raise ConfigError(
            f"{dataset!r} is not a demonstration training id; use e.g. srlfd/reacher-k16-train-v0 "
            "(`srlfd demos reacher` creates it)"
        )
    dm = ReacherDemoDataModule(dataset=dataset, tasks=info["tasks"], mode="images", image_shape=image_shape)
    dm.setup("fit")
    return dm.quality_data("train", max_fit, seed=0), dm.quality_data("val", max_eval, seed=1)


def quality_on_dataset(
    encoder: FrameEncoder, dataset: str, max_fit: int = 20_000, max_eval: int = 10_000
) -> dict[str, Any]:
    """:func:`representation_quality` of ``encoder`` on :func:`dataset_quality_data`'s samples of ``dataset``.
    Lets encoders trained on different demonstrations be compared on the same frames."""
    return representation_quality(
        encoder, *dataset_quality_data(dataset, encoder.obs_shape, max_fit, max_eval)
    )


BALLISTIC_TARGETS = ("x", "y", "dx", "dy")
"""What :func:`ballistic_probe_r2` looks for in a ballistic state: the position and the displacement per step
``o_t - o_{t-1}`` (velocity × Δt, the part of the next position a state must carry beyond the position)."""


def ballistic_probe_r2(
    encoder: Any, n_paths: int = 4096, seed: int = 12345, noise: float = 1e-2
) -> dict[str, float]:
    """R² of least-squares linear probes from a recurrent ballistic encoder's states ``s_1 .. s_{T-2}`` to
    :data:`BALLISTIC_TARGETS`, fitted on ``n_paths`` paths of the oracles' family and scored on as many others.

    Each state dimension gets Gaussian noise of ``noise`` × its standard deviation first: information carried
    only by a combination that cancels the dominant components to better than that (a random network's tiny
    recurrent weights keep o_{t-1} exactly, but ~1e-2 below o_t: 0.999 without the noise, 0.79 with it) is hard
    for a tracker trained by SGD to read, and an exact float64 fit would credit it fully. 1 = the quantity is a
    robust linear function of the state; the heads and the tracker are nonlinear, so this is a lower bound on what
    they can read. ``dx`` well below 1 means the
    state has lost part of the horizontal velocity that tracking unseen launches needs.
    Returns ``{"probe_r2_x": …, "probe_r2_y": …, "probe_r2_dx": …, "probe_r2_dy": …}``.
    """
    from srlfd.datamodules.ballistic import TRACKER_TRAIN_LAWS, _generator, random_paths
    from srlfd.envs.ballistic import T_POSITIONS

    def states_and_targets(key: int) -> tuple[np.ndarray, np.ndarray]:
        paths = random_paths(n_paths, _generator(seed, key), T_POSITIONS, *TRACKER_TRAIN_LAWS["oracles"])
        obs = paths["obs"]
        with torch.no_grad():
            s = encoder.unroll(obs, generator=torch.Generator().manual_seed(seed + key))[:, 1:-1]
        y = torch.cat([obs[:, 1:-1], obs[:, 1:-1] - obs[:, :-2]], dim=-1)
        z = s.reshape(-1, s.shape[-1]).double().numpy()
        z = z + np.random.default_rng(seed + key).normal(size=z.shape) * noise * z.std(axis=0)
        return np.hstack([z, np.ones((len(z), 1))]), y.reshape(-1, 4).double().numpy()  # bias column

    z_fit, y_fit = states_and_targets(0)
    z_eval, y_eval = states_and_targets(1)
    w, *_ = np.linalg.lstsq(z_fit, y_fit, rcond=None)
    pred = z_eval @ w
    r2 = 1.0 - ((pred - y_eval) ** 2).mean(0) / y_eval.var(0)
    return {f"probe_r2_{name}": float(v) for name, v in zip(BALLISTIC_TARGETS, r2, strict=True)}
