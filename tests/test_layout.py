"""The root folders ``models/``, ``datamodules/``, ``configs/``, ``checkpoints/`` import only as ``srlfd.…`` (issue
17): from the repository root their bare names would be second copies of the same modules."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from srlfd.layout import INSTALLED_AS

ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.parametrize("folder", sorted(INSTALLED_AS))
def test_the_bare_folder_name_fails_loudly_from_the_repository_root(folder):
    assert (ROOT / folder / "__init__.py").is_file()
    proc = subprocess.run(
        [sys.executable, "-c", f"import {folder}"], cwd=ROOT, capture_output=True, text=True, timeout=60
    )
    assert proc.returncode != 0
    last = proc.stderr.strip().splitlines()[-1]
    assert last.startswith("ImportError:") and f"import {INSTALLED_AS[folder]} instead" in last


def test_the_installed_names_import_from_the_repository_root():
    code = (
        "import srlfd.models.base as b, srlfd.models.srlfd as m, srlfd.datamodules, srlfd.configs.reacher, "
        "srlfd.checkpoints\n"
        "assert issubclass(m.MultiHeadSRLfD, b.RepresentationModule)\n"
        "import sys; assert not any(k == 'models' or k.startswith('models.') for k in sys.modules)\n"
    )
    proc = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
