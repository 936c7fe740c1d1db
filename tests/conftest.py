"""Shared test fixtures: every test gets its own registry, run folder and Minari folder, and one torch thread."""

from __future__ import annotations

import pytest
import torch


@pytest.fixture(autouse=True)
def _isolate(tmp_path, monkeypatch):
    # Nothing a test writes may land in the repo's checkpoints/, runs/ or the user's ~/.minari.
    monkeypatch.setenv("SRLFD_REGISTRY", str(tmp_path / "registry"))
    monkeypatch.setenv("MINARI_DATASETS_PATH", str(tmp_path / "minari"))
    monkeypatch.chdir(tmp_path)
    torch.set_num_threads(1)
    yield
