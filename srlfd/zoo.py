"""``srlfd zoo list [PATTERN] [--markdown]``, ``srlfd zoo show NAME``: the registry's cards;
``srlfd zoo quality NAME… [--dataset ID]``: re-measure Reacher encoders' read-outs of the arm on any demonstrations."""

from __future__ import annotations

import argparse
import json
import sys
from typing import Any

from srlfd._subcommands import print_table
from srlfd.budgets import steps_tag

#: quality / metric keys shown in the table, in order (absent ones print as "—"; a column no listed card has is
#: left out)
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
RATE_KEYS = ("success_rate",)
"""Transfer results that are rates in [0, 1]: printed with three decimals (``0.800``, not ``0.8``), so a column of
them lines up and reads like the README's tables."""


def add_arguments(parser: argparse.ArgumentParser) -> None:
    sub = parser.add_subparsers(dest="action", required=True)
    ls = sub.add_parser("list", help="one line per encoder")
    ls.add_argument("pattern", nargs="?", default=None, help="glob or substring of names, e.g. 'srlfd-*-s16'")
    ls.add_argument("--markdown", action="store_true", help="print a Markdown table (the README's zoo table)")
    ls.add_argument("--registry", default=None, help="only this folder instead of the search path")
    show = sub.add_parser("show", help="print one card as JSON")
    show.add_argument("name", help="registry name, e.g. srlfd-reacher-s16 (`srlfd zoo list` prints them)")
    show.add_argument("--registry", default=None, help="only this folder instead of the search path")
    q = sub.add_parser(
        "quality",
        help="re-measure Reacher encoders' KNN-MSE and read-outs per target on one demonstration dataset",
        description="Measure each encoder's state [phi(o_{t-1}), phi(o_t)] against the ground truth on the same "
        "frames (the card's metrics: KNN-MSE per target, nearest-neighbour and linear read-outs), so that encoders "
        "trained on different demonstrations compare fairly. Probes are fitted on the training split and scored on "
        "the matching validation split; datasets are looked up under $MINARI_DATASETS_PATH.",
    )
    q.add_argument("names", nargs="+", help="registry names, e.g. srlfd-reacher-s48 pca-reacher-s48")
    q.add_argument(
        "--dataset",
        default=None,
        help="training dataset id, e.g. srlfd/reacher-k16-train-v0 (default: the frames each card's quality was "
        "measured on: its quality_dataset, else its dataset_id)",
    )
    q.add_argument("--max-fit", type=int, default=20_000, help="training pairs the read-outs are fitted on")
    q.add_argument("--max-eval", type=int, default=10_000, help="validation pairs they are scored on")
    q.add_argument("--registry", default=None, help="only this folder instead of the search path")
    q.add_argument("--json", action="store_true", help="print the metrics as JSON instead of a table")


def _fmt(v: Any) -> str:
    if v is None:
        return "—"
    if isinstance(v, float):
        return f"{v:.4g}"
    if isinstance(v, dict):  # e.g. transfer: {"tracking_error_mean": …}
        return ", ".join(f"{k}={_fmt(x)}" for k, x in v.items())
    return str(v)


def _fmt_rate(v: Any) -> str:
    return f"{v:.3f}" if isinstance(v, (int, float)) and not isinstance(v, bool) else _fmt(v)


def _fmt_transfer(transfer: Any) -> str:
    """``{"tracker": {"tracking_error_x1e3": 57.1, "seeds": [0, 1]}}`` → ``tracker 57.1e-3 (2 seeds)``;
    ``{"sac": {"success_rate": 0.8, "seeds": [0, 1], "timesteps": 20000}}`` → ``sac 0.800 (2 seeds, 20k steps)``."""
    if not isinstance(transfer, dict):
        return _fmt(transfer)
    parts = []
    for runner, result in transfer.items():
        if not isinstance(result, dict):
            continue
        for key, suffix in TRANSFER_KEYS:
            if key in result:
                seeds = result.get("seeds")
                about = [f"{len(seeds)} seed{'s' * (len(seeds) != 1)}"] if isinstance(seeds, list) else []
                # a SAC result's length: the README's longer runs end higher, and the card must say which it is
                steps = result.get("timesteps")
                if isinstance(steps, int):
                    about.append(f"{steps_tag(steps).removesuffix('steps')} steps")
                n = f" ({', '.join(about)})" if about else ""
                ci = result.get(f"{key}_ci95")
                fmt = _fmt_rate if key in RATE_KEYS else _fmt
                # the interval carries the value's unit suffix too, so `1.49e-3 [0.874e-3, 2.69e-3]` is unambiguous
                band = (
                    f" [{fmt(ci[0])}{suffix}, {fmt(ci[1])}{suffix}]"
                    if isinstance(ci, list) and len(ci) == 2
                    else ""
                )
                parts.append(f"{runner} {fmt(result[key])}{suffix}{band}{n}")
                break
    return "; ".join(parts) or "—"


def _row(card: dict[str, Any]) -> list[str]:
    vals = {**card.get("metrics", {}), **card.get("quality", {})}
    cells = [
        _fmt_transfer(card.get("transfer")) if k == "transfer" else _fmt(vals.get(k)) for k in TABLE_METRICS
    ]
    return [card["name"], card["method"], card["experiment"], str(card["state_dim"]), *cells]


def table(cards: list[dict[str, Any]]) -> tuple[list[str], list[list[str]]]:
    """The header and rows of ``srlfd zoo list``: every :data:`TABLE_METRICS` column that at least one of
    ``cards`` fills (a Reacher listing has no ballistic tracking error, and the reverse)."""
    header = ["name", "method", "experiment", "state", *TABLE_METRICS]
    rows = [_row(c) for c in cards]
    keep = [i for i in range(len(header)) if i < 4 or any(r[i] != "—" for r in rows)]
    return [header[i] for i in keep], [[r[i] for i in keep] for r in rows]


def markdown_table(cards: list[dict[str, Any]]) -> str:
    """The cards as the README's zoo table (``srlfd zoo list --markdown``), one row per card, newline-terminated."""
    header, rows = table(cards)
    lines = ["| " + " | ".join(header) + " |", "|" + "|".join(" --- " for _ in header) + "|"]
    lines += ["| " + " | ".join(r) + " |" for r in rows]
    return "\n".join(lines) + "\n"


#: columns of ``srlfd zoo quality``: (header, quality key, target or None)
QUALITY_COLUMNS = (
    ("knn_mse", "knn_mse", None),
    *(
        (f"knn_mse {t}", "knn_mse_per_target", t)
        for t in ("cos_theta1", "sin_theta1", "cos_theta2", "sin_theta2")
    ),
    ("knn_mse dtheta1", "knn_mse_per_target", "dtheta1"),
    ("knn_mse dtheta2", "knn_mse_per_target", "dtheta2"),
    ("knn_r2 dtheta1", "knn_probe_r2_per_target", "dtheta1"),
    ("knn_r2 dtheta2", "knn_probe_r2_per_target", "dtheta2"),
    ("linear_r2", "linear_probe_r2", None),
)


def quality_rows(results: list[tuple[str, str, dict[str, Any]]]) -> tuple[list[str], list[list[str]]]:
    """``(name, dataset, quality)`` triples → the header and rows of ``srlfd zoo quality``'s table."""
    header = ["name", "dataset", *(h for h, _, _ in QUALITY_COLUMNS)]
    rows = []
    for name, dataset, q in results:
        cells = [q[key] if target is None else q[key][target] for _, key, target in QUALITY_COLUMNS]
        rows.append([name, dataset, *(f"{v:.3f}" for v in cells)])
    return header, rows


def _quality(args: argparse.Namespace) -> int:
    from srlfd import registry
    from srlfd.errors import SrlfdError
    from srlfd.nn import FrameEncoder
    from srlfd.quality import dataset_quality_data, representation_quality

    if args.max_fit <= 5 or args.max_eval <= 5:
        raise SrlfdError("--max-fit and --max-eval must exceed the 5 neighbours the read-outs use")
    results = []
    samples: dict[tuple[str, tuple[int, ...]], tuple[dict[str, Any], dict[str, Any]]] = {}
    for name in args.names:
        encoder = registry.load_encoder(name, registry=args.registry)
        card = getattr(encoder, "card", {})
        if not isinstance(encoder, FrameEncoder) or card.get("experiment") not in (
            "reacher",
            "reacher-noisy",
        ):
            raise SrlfdError(
                f"{name} is not a Reacher frame encoder; `srlfd zoo quality` measures Reacher encoders"
            )
        dataset = args.dataset or card.get("quality_dataset") or card.get("dataset_id")
        if not dataset:
            raise SrlfdError(f"{name}'s card names no dataset_id; pass --dataset srlfd/reacher-k16-train-v0")
        key = (dataset, tuple(encoder.obs_shape))
        if key not in samples:  # several encoders on one dataset: load it once
            samples[key] = dataset_quality_data(dataset, key[1], args.max_fit, args.max_eval)
        results.append((name, dataset, representation_quality(encoder, *samples[key])))
    if args.json:
        print(json.dumps({name: {"dataset": d, **q} for name, d, q in results}, indent=2))
    else:
        print_table(*quality_rows(results))
    return 0


def run(args: argparse.Namespace) -> int:
    from srlfd import registry  # torch: only once a command runs, so `srlfd zoo --help` stays fast

    if args.action == "quality":
        return _quality(args)
    if args.action == "show":
        print(json.dumps(registry.read_card(registry.find_entry(args.name, args.registry)), indent=2))
        return 0
    cards, skipped = registry.scan_cards(args.pattern, registry=args.registry)
    for path, reason in skipped:  # one bad card never hides the others
        print(f"srlfd zoo: skipped {path}: {reason}", file=sys.stderr)
    if args.markdown:
        print(markdown_table(cards), end="")
        return 0
    header, rows = table(cards)
    if not rows:
        print("no encoders found (search path: $SRLFD_REGISTRY, ./checkpoints, the shipped zoo)")
        return 0
    print_table(header, rows)
    return 0
