"""``$SRLFD_REGISTRY`` is read in one place (:mod:`srlfd.paths`, issue 17) and means the same everywhere."""

from __future__ import annotations

import os
import re
from pathlib import Path

from srlfd import oracles, paths, registry

ROOT = Path(__file__).resolve().parents[1]
PRODUCT = ("srlfd", "models", "datamodules")


def test_folders_in_order_without_empty_entries(tmp_path):
    a, b = tmp_path / "a", tmp_path / "b"
    env = {"SRLFD_REGISTRY": os.pathsep.join(["", str(a), "", str(b), ""])}
    assert paths.registry_env_folders(env) == [a, b]
    assert paths.registry_env_folders({}) == [] and paths.registry_env_folders({"SRLFD_REGISTRY": ""}) == []
    assert paths.prepend_registry_folder(tmp_path / "r", env) == os.pathsep.join(
        map(str, [tmp_path / "r", a, b])
    )
    assert paths.prepend_registry_folder("r", {}) == "r"


def test_the_registry_and_the_oracles_search_the_same_folders_first(tmp_path, monkeypatch):
    a, b = tmp_path / "a", tmp_path / "b"
    monkeypatch.setenv("SRLFD_REGISTRY", os.pathsep.join([str(a), str(b)]))
    assert registry.registry_paths()[:2] == [a, b] and registry.default_write_path() == a
    assert oracles.oracle_paths()[:2] == [a, b] and oracles.default_oracle_folder() == a
    monkeypatch.delenv("SRLFD_REGISTRY")
    assert registry.default_write_path() == registry.user_registry()


def test_no_other_product_module_reads_the_variable():
    """Only srlfd/paths.py names the variable in code (docstrings and messages may mention ``$SRLFD_REGISTRY``)."""
    readers = []
    for folder in PRODUCT:
        for path in (ROOT / folder).rglob("*.py"):
            if path.name == "paths.py" and path.parent.name == "srlfd":
                continue
            if re.search(r"""environ(\.get)?[\[(]\s*["']SRLFD_REGISTRY""", path.read_text(encoding="utf-8")):
                readers.append(str(path.relative_to(ROOT)))
    assert readers == [], f"read $SRLFD_REGISTRY through srlfd.paths instead: {readers}"
