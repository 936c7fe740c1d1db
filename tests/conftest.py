"""Shared test fixtures: every test gets its own registry, run folder and Minari folder, and one torch thread."""

from __future__ import annotations

import lightning.pytorch  # noqa: F401  (see below)
import pytest
import torch

# Lightning adds a StreamHandler bound to the sys.stderr of the moment it is first imported. Imported here, that is
# pytest's session-wide capture; imported first inside a test using capsys, it would be that test's stream, closed
# afterwards, and every later in-process `srlfd fit` would print "--- Logging error ---" tracebacks to stderr.


@pytest.fixture(autouse=True)
def _isolate(tmp_path, monkeypatch):
    # Nothing a test writes may land in the repo's checkpoints/, runs/ or the user's ~/.minari.
    monkeypatch.setenv("SRLFD_REGISTRY", str(tmp_path / "registry"))
    monkeypatch.setenv("MINARI_DATASETS_PATH", str(tmp_path / "minari"))
    monkeypatch.chdir(tmp_path)
    torch.set_num_threads(1)
    yield
