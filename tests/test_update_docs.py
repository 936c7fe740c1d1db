"""``tools/update_docs.py``: the maintainers' one command that rewrites every generated block of the docs."""

from __future__ import annotations

import importlib.util
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
_spec = importlib.util.spec_from_file_location("update_docs", ROOT / "tools" / "update_docs.py")
assert _spec is not None and _spec.loader is not None
update_docs = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(update_docs)


def test_table1_block_drops_the_header_and_the_card_lines():
    text = (
        "Reacher transfer (Table 1 form): … (from /somewhere/results)\n\n"
        "| a | b |\n|---|---|\n| 1 | 2 |\n\nSRLfD minus each baseline:\n\n| x |\n\n"
        "transfer results written on 2 cards: p, q\n"
    )
    assert (
        update_docs.table1_block(text)
        == "| a | b |\n|---|---|\n| 1 | 2 |\n\nSRLfD minus each baseline:\n\n| x |\n"
    )


def test_replace_block_rewrites_only_the_named_block():
    text = "x\n<!-- a -->\nold\n<!-- /a -->\n<!-- b -->\nkeep\n<!-- /b -->\n"
    assert update_docs.replace_block(text, "a", "new\n") == text.replace("old", "new")


def test_check_passes_on_the_committed_docs(capsys):
    """Every block the tool writes is what it would write now (a stale block names itself)."""
    assert update_docs.main(["--check"]) == 0, capsys.readouterr().out
