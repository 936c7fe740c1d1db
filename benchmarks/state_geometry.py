"""Does the KNN-MSE of a Reacher state measure what it holds, or how it is laid out? One study, one report.

The cards' KNN-MSE (``srlfd.quality.knn_mse``) is measured on the paper's state ``s_t = [φ(o_{t−1}), φ(o_t)]``.
In that layout a joint velocity is the small difference of two nearly equal halves, so Euclidean neighbours are
chosen mostly by where the arm is. ``python -m benchmarks.state_geometry`` measures every shipped Reacher encoder
of an experiment twice on the same frames: on ``s_t`` as the cards do, and on ``[φ(o_t), φ(o_t) − φ(o_{t−1})]``,
an invertible linear map of the same numbers (same information, other distances). Beside each it puts the
encoder's SAC result of the zoo budget (``results/reacher-zoo/``, final success rate over its seeds) and the
Spearman rank correlation of each KNN-MSE with SAC over the encoders.

What the state holds, whatever the layout, is a fourth number: the R² of a trained MLP read-out of each velocity
(``srlfd.quality.mlp_probe_r2``, fitted on the card's 20 000 training pairs, scored on the validation pairs). An MLP
can undo any invertible linear map, so where the two layouts' KNN-MSE disagree it says whether the velocity is in
the state at all.

A third number per encoder, the **near-twin spread** (:func:`near_twin_spread`), says how noisy φ is at the scale
of one step: the φ distance between two frames of almost the same arm, in units of a one-step move. A velocity is
read from ``φ(o_t) − φ(o_{t−1})``, so whatever moves φ between near-identical arms blurs it.

Two reference rows put a floor under the metric: the ground truth of each frame laid out the same way, as the
joint angles ``(cos θ1, sin θ1, cos θ2, sin θ2)`` and as what the pixels show, the elbow's and fingertip's
``(x, y)``. Both know each frame's arm exactly and nothing else, so what they lose on the velocities is the
layout's own cost, not missing information.

Frames: the zoo's validation split of ``srlfd/{experiment}-k16-train-v0`` (the card's seeded 10 000 pairs;
``srlfd demos reacher --experiment E`` creates it, ~5 min per experiment on one core). Results go to
``results/state-geometry/{experiment}.json``; ``--report`` prints the tables of the committed ones
(``docs/notes/reacher-pretraining.md`` shows them). Not part of ``python -m benchmarks`` (no ``bench_`` prefix):
~6 min per experiment on one core, after the frames (most of it the MLP read-outs, ~20 s per encoder).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

import numpy as np

from srlfd.envs.reacher import LINK_LENGTHS, fingertip
from srlfd.quality import (
    TARGET_NAMES,
    dataset_quality_data,
    encode_states,
    knn_mse_per_target,
    mlp_probe_r2,
    probe_targets,
)
from srlfd.registry import list_encoders, load_encoder
from srlfd.reproduce.reacher import load_results

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "results" / "state-geometry"
ZOO_RESULTS = ROOT / "results" / "reacher-zoo"
"""The zoo budget's SAC summaries (``srlfd reproduce reacher --budget zoo``): each encoder's transfer result."""
EXPERIMENTS = ("reacher", "reacher-noisy")
LAYOUTS = {
    "prev_obs": "[φ(o_{t−1}), φ(o_t)] (the cards')",
    "obs_delta": "[φ(o_t), φ(o_t) − φ(o_{t−1})]",
}
VELOCITIES = ("dtheta1", "dtheta2")


def relayout(state: np.ndarray) -> np.ndarray:
    """``(N, S)`` states ``[φ(o_{t−1}), φ(o_t)]`` → ``[φ(o_t), φ(o_t) − φ(o_{t−1})]``, same shape."""
    half = state.shape[1] // 2
    prev, obs = state[:, :half], state[:, half:]
    return np.concatenate([obs, obs - prev], axis=1)


def _angles(state: np.ndarray) -> np.ndarray:
    """``(N, 4)`` ground truth ``(θ1, θ̇1, θ2, θ̇2)`` → ``(N, 4)`` ``(cos θ1, sin θ1, cos θ2, sin θ2)``."""
    t1, t2 = state[:, 0], state[:, 2]
    return np.stack([np.cos(t1), np.sin(t1), np.cos(t2), np.sin(t2)], axis=1)


def _elbow_fingertip(state: np.ndarray) -> np.ndarray:
    """``(N, 4)`` ground truth → ``(N, 4)`` elbow and fingertip ``(x, y)`` in m (forward kinematics)."""
    t1, t2 = state[:, 0], state[:, 2]
    elbow = LINK_LENGTHS[0] * np.stack([np.cos(t1), np.sin(t1)], axis=1)
    return np.concatenate([elbow, fingertip(t1, t2)], axis=1)


REFERENCES = {
    "ground truth (cos θ, sin θ) of both joints": _angles,
    "ground truth elbow and fingertip (x, y)": _elbow_fingertip,
}
"""Per-frame ground-truth embeddings, laid out like an encoder's state ``[g(o_{t−1}), g(o_t)]``."""


def reference_states(prev_state: np.ndarray, state: np.ndarray) -> dict[str, np.ndarray]:
    """Each :data:`REFERENCES` embedding of the ground truths of ``o_{t−1}`` and ``o_t`` (``(N, 4)`` each) as a
    ``(N, 8)`` state ``[g(o_{t−1}), g(o_t)]``."""
    prev_state, state = np.asarray(prev_state, np.float64), np.asarray(state, np.float64)
    return {name: np.concatenate([g(prev_state), g(state)], axis=1) for name, g in REFERENCES.items()}


NEAR_TWIN = 0.25
"""Two frames are near twins when their ground-truth joint angles (``(cos θ, sin θ)`` of both joints) are nearer
than this fraction of the median one-step move of those angles."""


def near_twin_spread(state: np.ndarray, prev_gt: np.ndarray, gt: np.ndarray) -> float:
    """How much φ moves between frames of almost the same arm, in units of how much it moves in one step.

    ``state``: ``(N, 2·L)`` states ``[φ(o_{t−1}), φ(o_t)]``; ``prev_gt``, ``gt``: ``(N, 4)`` ground truths
    ``(θ1, θ̇1, θ2, θ̇2)`` of ``o_{t−1}`` and ``o_t``. Each ``o_t`` is paired with the ``o_t`` of another pair whose
    joint angles are nearest (a near twin when nearer than :data:`NEAR_TWIN` of the median step of the angles);
    returns the median φ(o_t) distance of the near twins over the median one-step distance
    ``|φ(o_t) − φ(o_{t−1})|``. An exact, smooth function of the angles scores the twins' own angle distance in steps
    (~0.13 on the zoo's frames); pixel noise, a distractor or a jittery encoder add to it."""
    from sklearn.neighbors import NearestNeighbors

    ang, ang_prev = _angles(np.asarray(gt, np.float64)), _angles(np.asarray(prev_gt, np.float64))
    _, nbr = NearestNeighbors(n_neighbors=2).fit(ang).kneighbors(ang)
    # the nearest other sample (with exact duplicates the sample itself may not come first)
    idx = np.arange(len(ang))
    twin = np.where(nbr[:, 0] == idx, nbr[:, 1], nbr[:, 0])
    near = np.linalg.norm(ang - ang[twin], axis=1) < NEAR_TWIN * np.median(
        np.linalg.norm(ang - ang_prev, axis=1)
    )
    half = state.shape[1] // 2
    obs = state[:, half:]
    step = np.median(np.linalg.norm(obs - state[:, :half], axis=1))
    return float(np.median(np.linalg.norm(obs - obs[twin], axis=1)[near]) / step)


def _both_layouts(z: np.ndarray, y: np.ndarray) -> dict[str, dict[str, float]]:
    per = {"prev_obs": knn_mse_per_target(z, y), "obs_delta": knn_mse_per_target(relayout(z), y)}
    return {f"knn_mse_{k}": dict(zip(TARGET_NAMES, v, strict=True)) for k, v in per.items()}


def _mlp(z_fit: np.ndarray, y_fit: np.ndarray, z: np.ndarray, y: np.ndarray) -> dict[str, dict[str, float]]:
    """``{"mlp_r2": {target: R²}}`` of :func:`srlfd.quality.mlp_probe_r2` fitted on ``(z_fit, y_fit)``."""
    return {"mlp_r2": dict(zip(TARGET_NAMES, mlp_probe_r2(z_fit, y_fit, z, y)[1], strict=True))}


def _knn(row: dict[str, Any], layout: str) -> float:
    """A result row's total KNN-MSE in ``layout`` (a :data:`LAYOUTS` key)."""
    return float(sum(row[f"knn_mse_{layout}"].values()))


def _mlp_velocity(row: dict[str, Any]) -> float:
    """A result row's MLP read-out R², averaged over the two velocities."""
    return float(np.mean([row["mlp_r2"][v] for v in VELOCITIES]))


def _result_files(results: Path) -> list[Path]:
    """The committed results, in :data:`EXPERIMENTS` order (any other experiment after them, by name)."""
    order = {f"{e}.json": i for i, e in enumerate(EXPERIMENTS)}
    return sorted(results.glob("*.json"), key=lambda p: (order.get(p.name, len(order)), p.name))


def _line(name: str, row: dict[str, Any]) -> str:
    mlp = " / ".join(f"{row['mlp_r2'][v]:.3f}" for v in VELOCITIES)
    knn = ", ".join(f"{k} {_knn(row, k):.3f}" for k in LAYOUTS)
    return f"  {name}: {knn}, MLP R² θ̇1 / θ̇2 {mlp}"


def sac_finals(results: Path = ZOO_RESULTS) -> dict[str, list[float]]:
    """Encoder sha256 → the final success rates of its zoo-budget SAC seeds."""
    out: dict[str, list[float]] = {}
    for cell in load_results(results) if results.is_dir() else []:
        for sha in cell.encoder_sha256:
            out[sha] = list(cell.finals.values())
    return out


def measure(experiment: str, max_eval: int = 10_000, max_fit: int = 20_000) -> dict[str, Any]:
    """KNN-MSE per target in both layouts, the MLP read-out's R² and the near-twin spread, for every shipped
    Reacher encoder of ``experiment`` and for the :data:`REFERENCES` (``max_fit`` training pairs fit the MLP,
    ``max_eval`` validation pairs score everything: the cards' 20 000 and 10 000)."""
    fit, val = dataset_quality_data(f"srlfd/{experiment}-k16-train-v0", max_fit=max_fit, max_eval=max_eval)
    y, y_fit = probe_targets(val["state"]), probe_targets(fit["state"])
    rows, references = [], []
    for card in list_encoders(experiment=experiment):
        encoder = load_encoder(card["name"])
        z = encode_states(encoder, val["prev"], val["obs"])
        z_fit = encode_states(encoder, fit["prev"], fit["obs"])
        rows.append(
            {
                "encoder": card["name"],
                "method": card.get("method"),
                "state_dim": card.get("state_dim"),
                "sha256": card.get("sha256"),
                **_both_layouts(z, y),
                **_mlp(z_fit, y_fit, z, y),
                "near_twin_spread": near_twin_spread(z, val["prev_state"].numpy(), val["state"].numpy()),
            }
        )
        print(_line(card["name"], rows[-1]), flush=True)
    fit_refs = reference_states(fit["prev_state"].numpy(), fit["state"].numpy())
    for name, z in reference_states(val["prev_state"].numpy(), val["state"].numpy()).items():
        spread = near_twin_spread(z, val["prev_state"].numpy(), val["state"].numpy())
        references.append(
            {
                "reference": name,
                **_both_layouts(z, y),
                **_mlp(fit_refs[name], y_fit, z, y),
                "near_twin_spread": spread,
            }
        )
        print(_line(name, references[-1]), flush=True)
    return {
        "experiment": experiment,
        "dataset": f"srlfd/{experiment}-k16-train-v0",
        "pairs": len(y),
        "fit_pairs": len(y_fit),
        "rows": rows,
        "references": references,
    }


def spearman(a: list[float], b: list[float]) -> float:
    """Spearman's rank correlation of two equal-length lists (average ranks for ties)."""
    from scipy.stats import spearmanr

    return float(spearmanr(a, b).statistic)


def report(results: Path = RESULTS, zoo: Path = ZOO_RESULTS) -> str:
    """Markdown tables of every committed experiment, with SAC beside each encoder; the ground-truth references
    (italic, no SAC, outside the rank correlation) sit among them by their KNN-MSE."""
    finals = sac_finals(zoo)
    out = []
    for path in _result_files(results):
        r = json.loads(path.read_text())
        out.append(f"**{r['experiment']}**, {r['pairs']} validation pairs of `{r['dataset']}`:\n")
        out.append(
            "| encoder | KNN-MSE "
            + LAYOUTS["prev_obs"]
            + " | θ̇1 / θ̇2 | KNN-MSE "
            + LAYOUTS["obs_delta"]
            + " | θ̇1 / θ̇2 "
            "| MLP read-out R² θ̇1 / θ̇2 | near-twin spread (steps) | SAC final success (20k steps) |"
        )
        out.append("| --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: |")
        pairs: dict[str, list[tuple[float, float]]] = {k: [] for k in LAYOUTS}
        mlp_pairs: list[tuple[float, float]] = []
        rows = r["rows"] + r.get("references", [])
        for row in sorted(rows, key=lambda x: _knn(x, "prev_obs")):
            sac = finals.get(row.get("sha256") or "")
            cells = [row["encoder"] if "encoder" in row else f"*{row['reference']}*"]
            for k in LAYOUTS:
                t = row[f"knn_mse_{k}"]
                cells += [f"{_knn(row, k):.3f}", " / ".join(f"{t[v]:.3f}" for v in VELOCITIES)]
                if sac:
                    pairs[k].append((_knn(row, k), float(np.mean(sac))))
            mlp = row.get("mlp_r2")
            cells.append("—" if mlp is None else " / ".join(f"{mlp[v]:.3f}" for v in VELOCITIES))
            if mlp is not None and sac:
                mlp_pairs.append((_mlp_velocity(row), float(np.mean(sac))))
            spread = row.get("near_twin_spread")
            cells.append("—" if spread is None else f"{spread:.3f}")
            cells.append(f"{np.mean(sac):.3f} (n={len(sac)})" if sac else "—")
            out.append("| " + " | ".join(cells) + " |")
        rho = {k: spearman(*map(list, zip(*v, strict=True))) for k, v in pairs.items() if len(v) > 2}
        if rho:
            out.append(
                "\nSpearman rank correlation of KNN-MSE with SAC's final success over these encoders (−1: a lower "
                "KNN-MSE always goes with a higher success): "
                + "; ".join(f"{LAYOUTS[k]} {v:.2f}" for k, v in rho.items())
                + "\n"
            )
        if len(mlp_pairs) > 2:
            out.append(
                "Spearman rank correlation of the MLP read-out's mean velocity R² with SAC's final success (+1: a "
                f"higher R² always goes with a higher success): {spearman(*map(list, zip(*mlp_pairs, strict=True))):.2f}"
                "\n"
            )
    return "\n".join(out)


def plot(path: Path, results: Path = RESULTS, zoo: Path = ZOO_RESULTS) -> Path:
    """SAC's final success (mean over seeds) against each read-out of every encoder, one row per committed
    experiment, one column per read-out (the cards' KNN-MSE, the second layout's, the MLP's mean velocity R²),
    each panel titled with its Spearman ρ. Writes and returns ``path``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import matplotlib.ticker

    finals = sac_finals(zoo)
    files = _result_files(results)
    readouts = [
        (f"KNN-MSE {LAYOUTS['prev_obs']}", lambda row: _knn(row, "prev_obs")),
        (f"KNN-MSE {LAYOUTS['obs_delta']}", lambda row: _knn(row, "obs_delta")),
        ("MLP read-out R², mean of θ̇1 and θ̇2", _mlp_velocity),
    ]
    fig, axes = plt.subplots(len(files), len(readouts), figsize=(15, 4.2 * len(files)), squeeze=False)
    for ax_row, file in zip(axes, files, strict=True):
        r = json.loads(file.read_text())
        rows = [row for row in r["rows"] if finals.get(row.get("sha256") or "") and "mlp_r2" in row]
        sac = [float(np.mean(finals[row["sha256"]])) for row in rows]
        for ax, (label, value) in zip(ax_row, readouts, strict=True):
            xs = [value(row) for row in rows]
            ax.scatter(xs, sac, color="tab:blue")
            for x, y, row in zip(xs, sac, rows, strict=True):
                ax.annotate(row["encoder"].replace("-reacher", ""), (x, y), fontsize=7, xytext=(3, 3),
                            textcoords="offset points")  # fmt: skip
            if label.startswith("KNN"):  # 0.6 to 10: a log axis keeps the good encoders apart
                ax.set_xscale("log")
                ax.xaxis.set_major_formatter(matplotlib.ticker.ScalarFormatter())
                ax.xaxis.set_minor_formatter(matplotlib.ticker.NullFormatter())
                ax.set_xticks([0.6, 1, 2, 4, 8])
            ax.set_xlabel(label)
            ax.set_ylabel("SAC final success rate (20k steps)")
            ax.set_title(
                f"{r['experiment']}: Spearman ρ {spearman(xs, sac):.2f}" if len(xs) > 2 else r["experiment"]
            )
            ax.grid(alpha=0.3)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m benchmarks.state_geometry", description=__doc__.split("\n")[0]
    )
    parser.add_argument("--experiment", nargs="+", choices=EXPERIMENTS, default=list(EXPERIMENTS))
    parser.add_argument("--max-eval", type=int, default=10_000, help="validation pairs (the cards': 10 000)")
    parser.add_argument(
        "--max-fit",
        type=int,
        default=20_000,
        help="training pairs the MLP read-out is fitted on (the cards': 20 000)",
    )
    parser.add_argument(
        "--report", action="store_true", help="print the tables of the committed results and stop"
    )
    parser.add_argument(
        "--plot",
        type=Path,
        metavar="PNG",
        help="also draw SAC's success against each read-out into this file",
    )
    args = parser.parse_args(argv)
    if not args.report:
        RESULTS.mkdir(parents=True, exist_ok=True)
        for e in args.experiment:
            print(f"[{e}]", flush=True)
            (RESULTS / f"{e}.json").write_text(
                json.dumps(measure(e, args.max_eval, args.max_fit), indent=1) + "\n"
            )
    print(report())
    if args.plot:
        print(f"wrote {plot(args.plot)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
