"""The state-layout study (``python -m benchmarks.state_geometry``): its re-layout, its committed results, its
table in the notes."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from doc_blocks import doc_block  # noqa: E402

from benchmarks import state_geometry  # noqa: E402
from srlfd.quality import knn_mse  # noqa: E402

RESULTS = sorted(state_geometry.RESULTS.glob("*.json"))


def test_relayout_keeps_the_information_and_changes_the_distances():
    """``[prev, obs]`` → ``[obs, obs − prev]`` is invertible, yet a velocity hidden as a small difference of two
    large halves becomes visible to nearest neighbours."""
    rng = np.random.default_rng(0)
    pos = rng.uniform(-3, 3, size=(2000, 1))
    vel = rng.normal(0, 0.05, size=(2000, 1))
    state = np.concatenate([pos - vel, pos], axis=1)  # φ(o_{t−1}), φ(o_t) of a 1-D "arm"
    z = state_geometry.relayout(state)
    assert np.allclose(z[:, :1], pos) and np.allclose(z[:, 1:], vel)
    assert np.allclose(np.concatenate([z[:, :1] - z[:, 1:], z[:, :1]], axis=1), state)  # the inverse
    y = np.concatenate([pos, vel], axis=1)
    assert knn_mse(z, y) < 0.7 * knn_mse(state, y)  # measured: 0.14 vs 0.27


def _synthetic_results(folder: Path, monkeypatch) -> None:
    """Three encoders and one reference in ``folder/reacher.json``, SAC finals 0.6 / 0.9 / 0.1 for them."""

    def row(name: str, sha: str, card: float, delta: float) -> dict:
        per = lambda total: {t: total / 6 for t in ("c1", "s1", "c2", "s2", "dtheta1", "dtheta2")}  # noqa: E731
        return {
            "encoder": name,
            "sha256": sha,
            "knn_mse_prev_obs": per(card),
            "knn_mse_obs_delta": per(delta),
        }

    rows = [row("a", "1", 1.0, 0.9), row("b", "2", 2.0, 0.5), row("c", "3", 3.0, 3.0)]
    for r, (v1, v2) in zip(rows, [(0.7, 0.7), (0.81, 0.725), (0.3, 0.1)], strict=True):
        r["mlp_r2"] = {"dtheta1": v1, "dtheta2": v2}
    ref = {k: v for k, v in row("ground truth", "", 1.5, 0.1).items() if k not in ("encoder", "sha256")}
    ref["reference"] = "ground truth"
    (folder / "reacher.json").write_text(
        json.dumps(
            {
                "experiment": "reacher",
                "dataset": "srlfd/reacher-k16-train-v0",
                "pairs": 10,
                "rows": rows,
                "references": [ref],
            }
        )
    )
    monkeypatch.setattr(state_geometry, "sac_finals", lambda zoo: {"1": [0.6], "2": [0.9, 0.9], "3": [0.1]})


def test_report_ranks_the_layouts_against_sac(tmp_path, monkeypatch):
    _synthetic_results(tmp_path, monkeypatch)
    text = state_geometry.report(tmp_path)
    lines = [
        ln for ln in text.splitlines() if ln.startswith("| ") and not ln.startswith(("| encoder", "| ---"))
    ]
    # sorted by the cards' KNN-MSE, the reference among the encoders, in italics and without SAC
    assert [ln.split(" | ")[0] for ln in lines] == ["| a", "| *ground truth*", "| b", "| c"]
    assert lines[1].endswith("| — |") and lines[2].endswith("| 0.900 (n=2) |")
    assert (
        "| 0.810 / 0.725 |" in lines[2] and "| 0.810 / 0.725 |" not in lines[0]
    )  # the MLP read-out's column
    # the reference is outside the rank correlation: the encoders alone give these
    assert "(the cards') -0.50; [φ(o_t), φ(o_t) − φ(o_{t−1})] -1.00" in text
    assert (
        "mean velocity R² with SAC's final success (+1: a higher R² always goes with a higher success): 1.00"
        in text
    )


def test_plot_draws_sac_against_every_readout(tmp_path, monkeypatch):
    _synthetic_results(tmp_path, monkeypatch)
    out = state_geometry.plot(tmp_path / "fig" / "geometry.png", tmp_path)
    assert out == tmp_path / "fig" / "geometry.png" and out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_references_are_exact_per_frame_ground_truth_in_the_papers_layout():
    from srlfd.envs.reacher import LINK_LENGTHS, fingertip
    from srlfd.quality import probe_targets

    rng = np.random.default_rng(1)
    state = rng.uniform(-3, 3, size=(50, 4))
    prev = state + rng.normal(0, 0.1, size=(50, 4))
    refs = state_geometry.reference_states(prev, state)
    assert set(refs) == set(state_geometry.REFERENCES)
    angles = refs["ground truth (cos θ, sin θ) of both joints"]
    assert np.allclose(angles[:, 4:], probe_targets(state)[:, :4])  # o_t's half: the probe's angle targets
    assert np.allclose(angles[:, :4], probe_targets(prev)[:, :4])  # o_{t−1}'s half
    xy = refs["ground truth elbow and fingertip (x, y)"]
    assert np.allclose(np.linalg.norm(xy[:, 4:6], axis=1), LINK_LENGTHS[0])
    assert np.allclose(xy[:, 6:], fingertip(state[:, 0], state[:, 2]))


def test_near_twin_spread_sees_jitter_and_not_scale():
    """An exact function of the arm scores the near twins' own distance (below :data:`NEAR_TWIN` steps by their
    definition); noise in φ of a fifth of a step raises it; scaling the state changes nothing."""
    rng = np.random.default_rng(2)
    n = 4000
    gt = np.stack(
        [rng.uniform(-np.pi, np.pi, n), rng.normal(0, 7, n), rng.uniform(-2.6, 2.6, n), rng.normal(0, 7, n)],
        1,
    )
    prev = gt.copy()
    prev[:, 0] -= 0.02 * gt[:, 1]  # one 0.02 s step back
    prev[:, 2] -= 0.02 * gt[:, 3]
    mix = rng.normal(size=(4, 16))  # a smooth, exact 16-d code of the arm
    code = lambda g: state_geometry._angles(g) @ mix  # noqa: E731
    exact = np.concatenate([code(prev), code(gt)], axis=1)
    clean = state_geometry.near_twin_spread(exact, prev, gt)
    assert 0 < clean < state_geometry.NEAR_TWIN
    assert state_geometry.near_twin_spread(3.0 * exact, prev, gt) == pytest.approx(clean)
    step = np.median(np.linalg.norm(exact[:, 16:] - exact[:, :16], axis=1))
    jitter = exact + rng.normal(0, 0.2 * step / np.sqrt(16), size=exact.shape)
    assert state_geometry.near_twin_spread(jitter, prev, gt) > 1.5 * clean


@pytest.mark.skipif(not RESULTS, reason="no committed state-geometry results")
def test_notes_table_is_the_reports_output():
    """docs/notes/reacher-pretraining.md shows ``python -m benchmarks.state_geometry --report`` (after a new result
    lands, ``python tools/update_docs.py`` pastes it between the ``<!-- state-geometry -->`` markers)."""
    notes = ROOT / "docs" / "notes" / "reacher-pretraining.md"
    assert doc_block(notes, "state-geometry") == state_geometry.report() + "\n"


@pytest.mark.parametrize("path", RESULTS, ids=[p.stem for p in RESULTS])
def test_each_result_measures_every_shipped_encoder_of_its_experiment(path):
    from srlfd.registry import list_encoders

    r = json.loads(path.read_text())
    assert path.stem == r["experiment"]
    shipped = {c["name"]: c["sha256"] for c in list_encoders(experiment=r["experiment"])}
    assert {x["encoder"]: x["sha256"] for x in r["rows"]} == shipped
    # every row and reference carries the MLP read-out (session 38), a velocity R² in [−∞, 1]
    assert all(set(x["mlp_r2"]) == set(state_geometry.TARGET_NAMES) for x in r["rows"] + r["references"])
    assert all(x["mlp_r2"]["dtheta1"] <= 1.0 for x in r["rows"] + r["references"])
