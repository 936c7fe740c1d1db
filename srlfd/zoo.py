"""``srlfd zoo list [PATTERN] [--markdown]`` and ``srlfd zoo show NAME``: the registry's cards."""

from __future__ import annotations

import argparse
import json
import sys
from typing import Any

#: quality / metric keys shown in the table, in order (absent ones print as "—")
TABLE_METRICS = (
    "val/tracking_error",
    "val/loss",
    "linear_probe_r2",
    "knn_mse",
    "knn_probe_r2",
    "probe_r2_dx",
    "transfer",
)
#: the headline figure of each transfer result on a card, in order of preference
TRANSFER_KEYS = (("tracking_error_x1e3", "e-3"), ("success_rate", ""), ("tracking_error", ""))


def add_arguments(parser: argparse.ArgumentParser) -> None:
    sub = parser.add_subparsers(dest="action", required=True)
    ls = sub.add_parser("list", help="one line per encoder")
    ls.add_argument("pattern", nargs="?", default=None, help="glob or substring of names, e.g. 'srlfd-*-s16'")
    ls.add_argument("--markdown", action="store_true", help="print a Markdown table (the README's zoo table)")
    ls.add_argument("--registry", default=None, help="only this folder instead of the search path")
    show = sub.add_parser("show", help="print one card as JSON")
    show.add_argument("name", help="registry name, e.g. srlfd-reacher-s16 (`srlfd zoo list` prints them)")
    show.add_argument("--registry", default=None, help="only this folder instead of the search path")


def _fmt(v: Any) -> str:
    if v is None:
        return "—"
    if isinstance(v, float):
        return f"{v:.4g}"
    if isinstance(v, dict):  # e.g. transfer: {"tracking_error_mean": …}
        return ", ".join(f"{k}={_fmt(x)}" for k, x in v.items())
    return str(v)


def _fmt_transfer(transfer: Any) -> str:
    """``{"tracker": {"tracking_error_x1e3": 57.1, "seeds": [0, 1]}}`` → ``tracker 57.1e-3 (2 seeds)``."""
    if not isinstance(transfer, dict):
        return _fmt(transfer)
    parts = []
    for runner, result in transfer.items():
        if not isinstance(result, dict):
            continue
        for key, suffix in TRANSFER_KEYS:
            if key in result:
                seeds = result.get("seeds")
                n = f" ({len(seeds)} seed{'s' * (len(seeds) != 1)})" if isinstance(seeds, list) else ""
                ci = result.get(f"{key}_ci95")
                band = f" [{_fmt(ci[0])}, {_fmt(ci[1])}]" if isinstance(ci, list) and len(ci) == 2 else ""
                parts.append(f"{runner} {_fmt(result[key])}{suffix}{band}{n}")
                break
    return "; ".join(parts) or "—"


def _row(card: dict[str, Any]) -> list[str]:
    vals = {**card.get("metrics", {}), **card.get("quality", {})}
    cells = [
        _fmt_transfer(card.get("transfer")) if k == "transfer" else _fmt(vals.get(k)) for k in TABLE_METRICS
    ]
    return [card["name"], card["method"], card["experiment"], str(card["state_dim"]), *cells]


def markdown_table(cards: list[dict[str, Any]]) -> str:
    """The cards as the README's zoo table (``srlfd zoo list --markdown``), one row per card, newline-terminated."""
    header = ["name", "method", "experiment", "state", *TABLE_METRICS]
    lines = ["| " + " | ".join(header) + " |", "|" + "|".join(" --- " for _ in header) + "|"]
    lines += ["| " + " | ".join(_row(c)) + " |" for c in cards]
    return "\n".join(lines) + "\n"


def run(args: argparse.Namespace) -> int:
    from srlfd import registry  # torch: only once a command runs, so `srlfd zoo --help` stays fast

    if args.action == "show":
        print(json.dumps(registry.read_card(registry.find_entry(args.name, args.registry)), indent=2))
        return 0
    cards, skipped = registry.scan_cards(args.pattern, registry=args.registry)
    for path, reason in skipped:  # one bad card never hides the others
        print(f"srlfd zoo: skipped {path}: {reason}", file=sys.stderr)
    if args.markdown:
        print(markdown_table(cards), end="")
        return 0
    header = ["name", "method", "experiment", "state", *TABLE_METRICS]
    rows = [_row(c) for c in cards]
    if not rows:
        print("no encoders found (search path: $SRLFD_REGISTRY, ./checkpoints, the shipped zoo)")
        return 0
    widths = [max(len(x) for x in col) for col in zip(header, *rows, strict=False)]
    for r in [header, *rows]:
        print("  ".join(x.ljust(w) for x, w in zip(r, widths, strict=True)))
    return 0
