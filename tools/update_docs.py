"""Rewrite the README's and the notes' generated blocks from the committed results (for maintainers).

``python tools/update_docs.py`` rebuilds, from what is committed under ``results/`` and ``checkpoints/``:

* the README's Reacher Table 1 blocks (``srlfd reproduce reacher --budget zoo --report-only`` of
  ``results/reacher-zoo``, of ``results/reacher-zoo-40k`` at 40 000 SAC steps and of
  ``results/reacher-sac-normalised``), with their learning-curve figures copied to ``docs/``, and the shipped
  cards' transfer fields (the zoo budget's SAC only, as ``--report-only`` writes them);
* the README's zoo table (``srlfd zoo list --markdown`` of the shipped cards, after the cards are updated);
* the notes' study tables (``python -m benchmarks.state_geometry --report``, ``python -m benchmarks.demo_oracles
  --report``).

``--check`` writes nothing and exits 1 naming each stale block (the tests check the same blocks). The ballistic
Table 2 block is not rebuilt here: paste ``srlfd reproduce ballistic --budget quick --out results/ballistic-quick
--report-only``. Under a minute on one core.
"""

from __future__ import annotations

import argparse
import re
import shutil
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))  # `benchmarks` is a folder of the checkout, not an installed package

from benchmarks import demo_oracles, state_geometry  # noqa: E402
from srlfd.registry import scan_cards, shipped_zoo  # noqa: E402
from srlfd.reproduce.reacher import BUDGETS, report  # noqa: E402
from srlfd.zoo import markdown_table  # noqa: E402

README = ROOT / "README.md"
PRETRAINING_NOTES = ROOT / "docs" / "notes" / "reacher-pretraining.md"

TABLE1 = (  # README marker, results folder, SAC steps, curves figure (None: no figure), whether cards get it
    ("table1:zoo", "reacher-zoo", BUDGETS["zoo"].timesteps, "docs/reacher_zoo_curves.png", True),
    ("table1:zoo-40k", "reacher-zoo-40k", 40_000, "docs/reacher_zoo_40k_curves.png", True),
    # other SAC settings never go on the shipped cards
    ("table1:normalised", "reacher-sac-normalised", BUDGETS["zoo"].timesteps, None, False),
)
PRETRAINING_FIGURE = "docs/reacher_zoo_pretraining.png"
"""The zoo report's pretraining curves (``pretraining.png``: the shipped fits' ``results/reacher-zoo/pretrain/``)."""
CARD_LINES = ("transfer results written", "shipped cards left")
"""Lines :func:`srlfd.reproduce.reacher.report` appends about the cards: not part of the README's block."""


def table1_block(text: str) -> str:
    """The README's block of a Reacher report: from its first table line, without the header paragraph (which
    names the results folder's path) and without the lines about the cards."""
    lines = text.splitlines()
    start = next(i for i, line in enumerate(lines) if line.startswith("|"))
    body = []
    for line in lines[start:]:
        if line.startswith(CARD_LINES):
            break
        body.append(line)
    while body and not body[-1].strip():
        body.pop()
    return "\n".join(body) + "\n"


def replace_block(text: str, marker: str, block: str) -> str:
    """``text`` with the body of its ``<!-- marker -->`` … ``<!-- /marker -->`` block replaced by ``block``."""
    pattern = rf"(<!-- {re.escape(marker)} -->\n).*?(<!-- /{re.escape(marker)} -->)"
    new, n = re.subn(pattern, lambda m: m.group(1) + block + m.group(2), text, flags=re.S)
    if n != 1:
        raise SystemExit(f"expected one <!-- {marker} --> block, found {n}")
    return new


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python tools/update_docs.py", description=__doc__.split("\n")[0])
    parser.add_argument("--check", action="store_true", help="write nothing; exit 1 naming each stale block")
    args = parser.parse_args(argv)
    stale: list[str] = []
    notes: list[str] = []  # what the reports say they did to the cards
    docs: dict[Path, str] = {README: README.read_text(), PRETRAINING_NOTES: PRETRAINING_NOTES.read_text()}

    def update(path: Path, marker: str, block: str) -> None:
        new = replace_block(docs[path], marker, block)
        if new != docs[path]:
            stale.append(f"{path.relative_to(ROOT)}: <!-- {marker} -->")
        docs[path] = new

    with tempfile.TemporaryDirectory() as tmp:
        for marker, folder, steps, figure, on_cards in TABLE1:
            out = Path(tmp) / marker.replace(":", "-")
            cards = [shipped_zoo()] if on_cards and not args.check else []
            text = report(ROOT / "results" / folder, out, "zoo", timesteps=steps, cards=cards)
            update(README, marker, table1_block(text))
            notes += [f"{folder}: {line}" for line in text.splitlines() if line.startswith(CARD_LINES)]
            if figure and not args.check:
                shutil.copyfile(out / "curves.png", ROOT / figure)
            if folder == "reacher-zoo" and not args.check and (out / "pretraining.png").is_file():
                shutil.copyfile(out / "pretraining.png", ROOT / PRETRAINING_FIGURE)
    cards, _ = scan_cards(None, registry=shipped_zoo())
    update(README, "zoo:list", markdown_table(cards))
    update(PRETRAINING_NOTES, "state-geometry", state_geometry.report() + "\n")
    update(PRETRAINING_NOTES, "demo-oracles", demo_oracles.report())
    if args.check:
        for item in stale:
            print(f"stale: {item}")
        return 1 if stale else 0
    for path, text in docs.items():
        path.write_text(text)
    print(f"rewrote {len(stale)} block(s)" + (": " + ", ".join(stale) if stale else ""))
    print("\n".join(notes))
    return 0


if __name__ == "__main__":
    sys.exit(main())
