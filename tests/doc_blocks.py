"""The generated blocks of the README and the notes: text between ``<!-- name -->`` and ``<!-- /name -->``, which
tests compare with the command that generates it."""

from __future__ import annotations

import re
from pathlib import Path

import pytest


def doc_block(path: Path, marker: str) -> str:
    """The text between ``path``'s ``<!-- marker -->`` line and its ``<!-- /marker -->``; fails the test when the
    file lacks the block."""
    block = re.search(
        rf"<!-- {re.escape(marker)} -->\n(.*?)<!-- /{re.escape(marker)} -->", path.read_text(), re.S
    )
    if block is None:
        pytest.fail(f"{path.name} lacks the <!-- {marker} --> block")
    return block.group(1)
