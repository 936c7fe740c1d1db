"""The demonstration study's committed results (``results/demo-oracles/``) and its table in the notes."""

from __future__ import annotations

import json
import re
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from benchmarks import demo_oracles  # noqa: E402

RESULTS = sorted(demo_oracles.RESULTS.glob("*-s*-*.json"))


@pytest.mark.skipif(not RESULTS, reason="no committed demo-oracle results")
def test_notes_table_is_the_reports_output():
    """docs/notes/reacher-pretraining.md shows ``python -m benchmarks.demo_oracles --report`` (paste it between
    the ``<!-- demo-oracles -->`` markers after a new result lands)."""
    notes = (ROOT / "docs" / "notes" / "reacher-pretraining.md").read_text()
    block = re.search(r"<!-- demo-oracles -->\n(.*?)<!-- /demo-oracles -->", notes, re.S)
    assert block is not None, "the notes lack the <!-- demo-oracles --> block"
    assert block.group(1) == demo_oracles.report()


@pytest.mark.parametrize("path", RESULTS, ids=[p.stem for p in RESULTS])
def test_each_result_is_measured_on_the_zoo_frames_and_named_by_its_run(path):
    r = json.loads(path.read_text())
    assert path == demo_oracles.result_path(r["experiment"], r["oracle"], r["state_dim"], r["steps"])
    assert r["common_dataset"] == demo_oracles.common_dataset(r["experiment"])
    for q in (r["common_quality"], r["own_dataset_quality"], r["pca_own_dataset_quality"]):
        assert sum(q["knn_mse_per_target"].values()) == pytest.approx(q["knn_mse"])
    assert r["command"].startswith("python -m benchmarks.demo_oracles --oracle ")


def test_slug_is_a_folder_name():
    assert demo_oracles.slug("analytic:0.8") == "analytic-0.8"
    assert demo_oracles.slug("sac") == "sac"
