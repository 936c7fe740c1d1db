"""``srlfd compare RUNDIR --out DIR``: the paper's tables and figures from TensorBoard event files.

Every folder under ``RUNDIR`` that holds ``events.out.tfevents.*`` files is a run. Runs are grouped by their path
relative to ``RUNDIR`` without the ``seed{N}`` folder (the layout of :mod:`srlfd.runs`), so
``runs/transfer/ballistic/srlfd-s4-k6/seed3`` is seed 3 of group ``ballistic/srlfd-s4-k6`` when
``RUNDIR=runs/transfer``. For one scalar tag (``--metric``), each run's *final value* is the mean of its last
``N`` evaluations (``--last``; the paper uses the last 5 epochs), times ``--scale``. Written to ``--out``:

- ``table.md`` / ``table.csv`` — per group: number of seeds, mean ± **sample** standard deviation over seeds
  (``ddof=1``, the usual "± std over runs"; undefined for a single seed), the 95 % percentile-bootstrap
  confidence interval of the mean and the interquartile mean (IQM) as few-seed RL papers report them
  (Agarwal et al., 2021; computed by :mod:`srlfd.stats` with ``scipy.stats.bootstrap``: with one task the
  stratified bootstrap is the plain bootstrap over seeds), the paper's value where ``--paper`` gives one; the
  CSV adds median, min, max, the step range and the per-seed values;
- ``curves.png`` — learning curves: mean over seeds with a shaded ± std band (the paper's Figure 3);
- ``boxplot.png`` — the distribution of the final values over seeds, one box per group (the paper's Figure 4).

Event files are read with TensorBoard's own reader (``EventAccumulator``), after an integrity pass with its record
reader: runs whose files are empty, truncated (an unfinished write) or corrupt (CRC failure), or that lack the
metric or have a non-finite final value, are listed under "Skipped runs" with the reason, never a crash.
"""

from __future__ import annotations

import csv
import json
import logging
import math
import re
import warnings
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from srlfd.errors import SrlfdError
from srlfd.runs import SEED_DIR

__all__ = ["GroupStats", "Run", "aggregate", "load_runs", "read_scalars", "report"]

log = logging.getLogger(__name__)
EVENT_GLOB = "events.out.tfevents.*"
DEFAULT_METRIC = "val/tracking_error"


@dataclass
class Run:
    """One run's series for the metric. ``steps``/``values``: (T,) sorted by step, one value per step, scaled."""

    path: str  # relative to RUNDIR
    group: str
    seed: int | None
    steps: np.ndarray
    values: np.ndarray
    final: float  # mean of the last N values
    notes: list[str] = field(default_factory=list)


@dataclass
class GroupStats:
    """Aggregate over the seeds of one group; ``std`` is the sample std (ddof=1), NaN for one seed.

    ``ci_low``/``ci_high``: the 95 % percentile-bootstrap interval of the mean over seeds (NaN for one seed);
    ``iqm``: the interquartile mean of the seeds' final values (:func:`srlfd.stats.iqm`).
    """

    group: str
    runs: list[Run]
    mean: float
    std: float
    paper: tuple[float, float | None] | None = None  # (value, std or None)
    iqm: float = math.nan
    ci_low: float = math.nan
    ci_high: float = math.nan

    @property
    def finals(self) -> np.ndarray:
        return np.array([r.final for r in self.runs])


# --------------------------------------------------------------------------------------------- reading


def _group_and_seed(rel: Path) -> tuple[str, int | None]:
    """Group key = relative path without its last ``seed{N}`` component (so ``a/seed0/SAC_1`` -> ``a/SAC_1``)."""
    parts = list(rel.parts)
    for i in range(len(parts) - 1, -1, -1):
        m = SEED_DIR.match(parts[i])
        if m:
            seed = int(m.group(1))
            rest = parts[:i] + parts[i + 1 :]
            return ("/".join(rest) or "."), seed
    return ("/".join(parts) or "."), None


def _check_event_file(path: Path) -> tuple[int, str | None]:
    """Read every record with TensorBoard's record reader: (number of records, problem or None).

    ``EventAccumulator`` silently stops at a truncated or corrupt record (it logs at debug level only), so the
    integrity check is done here with the same reader, which raises ``DataLossError`` on either.
    """
    from tensorboard.backend.event_processing import event_file_loader
    from tensorboard.compat import tf

    if path.stat().st_size == 0:
        return 0, "empty event file (0 bytes)"
    n = 0
    try:
        # The loader's own record iterator: the stub reader without TensorFlow, TF's reader with it.
        it = event_file_loader._make_tf_record_iterator(str(path))
        for _ in it:
            n += 1
    except tf.errors.DataLossError as e:
        msg = str(getattr(e, "message", e))
        for spelled in (repr(str(path).encode()), str(path)):  # the stub reader names the file as bytes
            msg = msg.replace(spelled, "it")
        kind = "truncated (unfinished write?)" if "truncat" in msg.lower() else "corrupt"
        return n, f"{kind} event file {path.name} after {n} records: {msg}"
    except Exception as e:  # noqa: BLE001 - anything else the reader throws is a broken file, not our crash
        return n, f"unreadable event file {path.name} after {n} records: {type(e).__name__}: {e}"
    return n, None


def read_scalars(run_path: Path) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """All scalar series of a run folder (all its event files), deduplicated by step keeping the latest write."""
    from tensorboard.backend.event_processing import event_accumulator as ea

    acc = ea.EventAccumulator(str(run_path), size_guidance={ea.SCALARS: 0})  # 0 = keep every point
    acc.Reload()
    out: dict[str, tuple[np.ndarray, np.ndarray]] = {}
    for tag in acc.Tags().get(ea.SCALARS, []):
        by_step: dict[int, float] = {}
        for ev in sorted(acc.Scalars(tag), key=lambda e: e.wall_time):
            by_step[int(ev.step)] = float(ev.value)  # a resumed run rewrites steps: the latest wins
        steps = np.array(sorted(by_step), dtype=np.int64)
        out[tag] = steps, np.array([by_step[s] for s in steps], dtype=np.float64)
    return out


def scalar_wall_times(run_path: Path, tag: str) -> dict[int, float]:
    """Seconds of run from a run folder's first event to each write of ``tag``, by step (the latest write wins;
    ``{}`` without it): the wall time of runs that did not log one.

    Each process writes its own event file. A run resumed from a checkpoint has one file per part: a part that
    starts at step ``s`` continues from the earlier parts' last event before ``s``, so neither the time the run lay
    stopped nor the steps it redid are counted; a part that starts again from the first step (a fresh run in the
    same folder) replaces the earlier ones.
    """
    from tensorboard.backend.event_processing import event_accumulator as ea

    parts = []
    for f in sorted(run_path.glob(EVENT_GLOB)):
        if not f.is_file():
            continue
        acc = ea.EventAccumulator(str(f), size_guidance={ea.SCALARS: 0})
        acc.Reload()
        try:
            first = acc.FirstEventTimestamp()
        except ValueError:  # an empty file: no event at all
            continue
        tags = acc.Tags().get(ea.SCALARS, [])
        events = [
            (int(ev.step), float(ev.wall_time - first), t == tag) for t in tags for ev in acc.Scalars(t)
        ]
        if events:
            parts.append((first, sorted(events, key=lambda e: e[1])))
    # (step, seconds of run, whether it is a write of tag) of every part so far
    timeline: list[tuple[int, float, bool]] = []
    for _, events in sorted(parts, key=lambda p: p[0]):
        start = min(step for step, _, _ in events)
        before = max((w for step, w, _ in timeline if step < start), default=0.0)
        timeline = [e for e in timeline if e[0] < start]  # the steps this part redid
        timeline += [(step, before + w, is_tag) for step, w, is_tag in events]
    return {step: w for step, w, is_tag in sorted(timeline, key=lambda e: e[1]) if is_tag}


def find_run_dirs(rundir: Path) -> list[Path]:
    """Folders under (or equal to) ``rundir`` that directly contain TensorBoard event files, sorted."""
    dirs = {p.parent for p in rundir.rglob(EVENT_GLOB) if p.is_file()}
    return sorted(dirs, key=lambda p: _natural_key(str(p)))


def _natural_key(s: str) -> list[Any]:
    """Sort ``s4 < s8 < s20`` and ``seed2 < seed10``."""
    return [int(t) if t.isdigit() else t for t in re.split(r"(\d+)", s)]


def load_runs(
    rundir: str | Path,
    metric: str = DEFAULT_METRIC,
    last: int = 1,
    scale: float = 1.0,
) -> tuple[list[Run], list[tuple[str, str]]]:
    """Read every run under ``rundir``: (usable runs, skipped runs as ``(relative path, reason)``).

    Raises:
        SrlfdError: ``rundir`` missing, no event files at all, or no run has ``metric`` (the message lists the
            tags that exist).
    """
    root = Path(rundir)
    if not root.is_dir():
        raise SrlfdError(
            f"run directory {root} does not exist; pass the folder your runs log to, e.g. runs/transfer"
        )
    if last < 1:
        raise SrlfdError(f"--last must be >= 1 (number of final evaluations to average), got {last}")
    dirs = find_run_dirs(root)
    if not dirs:
        raise SrlfdError(
            f"no TensorBoard event files ({EVENT_GLOB}) under {root}; "
            "point RUNDIR at the folder given to the runs' loggers (e.g. runs/transfer)"
        )
    runs: list[Run] = []
    skipped: list[tuple[str, str]] = []
    tags_seen: dict[str, int] = {}
    for d in dirs:
        rel = d.relative_to(root)
        name = rel.as_posix() if str(rel) != "." else root.name
        group, seed = _group_and_seed(rel)
        if group == ".":
            group = root.name
        notes: list[str] = []
        problems = []
        records = 0
        for f in sorted(d.glob(EVENT_GLOB)):
            n, problem = _check_event_file(f)
            records += n
            if problem and n == 0 and "empty" in problem:
                notes.append(problem)  # e.g. a stale file from a crashed start beside a good one
            elif problem:
                problems.append(problem)
        if problems:
            skipped.append((name, "; ".join(problems)))
            continue
        if records == 0:
            skipped.append((name, "; ".join(notes) or "no records"))
            continue
        try:
            scalars = read_scalars(d)
        except Exception as e:  # noqa: BLE001 - a reader failure on one run must not sink the report
            skipped.append((name, f"TensorBoard could not read it: {type(e).__name__}: {e}"))
            continue
        for tag in scalars:
            tags_seen[tag] = tags_seen.get(tag, 0) + 1
        if not scalars:
            skipped.append(
                (name, "no scalars logged (the run started but logged nothing: still starting or crashed?)")
            )
            continue
        if metric not in scalars:
            skipped.append((name, f"no scalar {metric!r}; its tags: {', '.join(sorted(scalars))}"))
            continue
        steps, values = scalars[metric]
        values = values * scale
        tail = values[-last:]
        if len(values) < last:
            notes.append(
                f"only {len(values)} evaluation{'' if len(values) == 1 else 's'} (< --last {last}): averaged them all"
            )
        if not np.all(np.isfinite(tail)):
            skipped.append(
                (
                    name,
                    f"non-finite {metric} in its last {len(tail)} evaluations ({tail.tolist()}): "
                    "the run diverged",
                )
            )
            continue
        runs.append(Run(name, group, seed, steps, values, float(np.mean(tail)), notes))
    if not runs and metric not in tags_seen:
        listing = ", ".join(f"{t} ({n} runs)" for t, n in sorted(tags_seen.items())) or "none"
        detail = "" if tags_seen else " (" + "; ".join(f"{p}: {r}" for p, r in skipped[:5]) + ")"
        raise SrlfdError(
            f"no run under {root} has the scalar {metric!r}; tags found: {listing}{detail}. "
            "Choose one with --metric"
        )
    for path, reason in skipped:
        log.warning("skipped run %s: %s", path, reason)
    return runs, skipped


# --------------------------------------------------------------------------------------------- aggregating


def _paper_entry(value: Any, key: str) -> tuple[float, float | None]:
    if isinstance(value, (int, float)) and not isinstance(value, bool):
        return float(value), None
    if isinstance(value, Sequence) and not isinstance(value, str) and len(value) == 2:
        return float(value[0]), float(value[1])
    if isinstance(value, Mapping) and "mean" in value:
        return float(value["mean"]), (float(value["std"]) if value.get("std") is not None else None)
    raise SrlfdError(
        f'paper value for {key!r} must be a number, [mean, std] or {{"mean": m, "std": s}}; got {value!r}'
    )


def _load_paper(paper: Mapping[str, Any] | str | Path | None) -> dict[str, tuple[float, float | None]]:
    if paper is None:
        return {}
    if isinstance(paper, (str, Path)):
        path = Path(paper)
        try:
            paper = json.loads(path.read_text())
        except FileNotFoundError:
            raise SrlfdError(f"--paper file {path} does not exist") from None
        except json.JSONDecodeError as e:
            raise SrlfdError(
                f'--paper file {path} is not valid JSON ({e}); expected {{"group key": value}}'
            ) from None
    if not isinstance(paper, Mapping):
        raise SrlfdError("paper values must be a JSON object mapping group key -> value")
    return {str(k): _paper_entry(v, str(k)) for k, v in paper.items()}


CI_LEVEL = 0.95
"""Confidence level of the bootstrap intervals in the tables."""


def aggregate(runs: Sequence[Run], paper: Mapping[str, Any] | str | Path | None = None) -> list[GroupStats]:
    """Group runs by ``Run.group``: mean, sample std (ddof=1), IQM and the 95 % bootstrap interval of the mean of
    the final values (seeded: the same runs give the same digits); groups in natural order."""
    from srlfd.stats import bootstrap_mean, iqm

    papers = _load_paper(paper)
    by_group: dict[str, list[Run]] = {}
    for r in runs:
        by_group.setdefault(r.group, []).append(r)
    out = []
    for g in sorted(by_group, key=_natural_key):
        rs = sorted(by_group[g], key=lambda r: (r.seed is None, r.seed or 0, r.path))
        finals = np.array([r.final for r in rs])
        std = float(np.std(finals, ddof=1)) if len(finals) > 1 else math.nan
        lo = hi = math.nan
        if len(finals) > 1:  # one seed has no interval
            ci = bootstrap_mean(finals.tolist(), level=CI_LEVEL)
            lo, hi = ci.low, ci.high
        out.append(
            GroupStats(g, rs, float(np.mean(finals)), std, papers.get(g), iqm(finals.tolist()), lo, hi)
        )
    return out


def _fmt(x: float | None) -> str:
    """3 significant figures like the paper (17.1, 7.46, 0.992, 3000); scientific outside [1e-3, 1e5)."""
    if x is None or not math.isfinite(x):
        return "–"
    if x == 0:
        return "0"
    a = abs(x)
    if 1e-3 <= a < 1e5:
        return f"{x:.{max(0, 2 - math.floor(math.log10(a)))}f}"
    return f"{x:.2e}"


def _pm(mean: float, std: float | None) -> str:
    return _fmt(mean) if std is None or not math.isfinite(std) else f"{_fmt(mean)} ± {_fmt(std)}"


def _ci(low: float, high: float) -> str:
    return "–" if not (math.isfinite(low) and math.isfinite(high)) else f"[{_fmt(low)}, {_fmt(high)}]"


def _value_label(metric: str, scale: float, unit: str | None) -> str:
    label = metric
    if scale != 1.0 and not unit:
        label += f" × {scale:g}"
    if unit:
        label += f" ({unit})"
    return label


def markdown_table(
    stats: Sequence[GroupStats],
    metric: str,
    last: int,
    scale: float = 1.0,
    unit: str | None = None,
    skipped: Sequence[tuple[str, str]] = (),
    unmatched_paper: Sequence[str] = (),
) -> str:
    """The table as GitHub markdown, with a caption stating the final-value and std conventions."""
    has_paper = any(s.paper is not None for s in stats)
    head = [
        "group",
        "seeds",
        f"{_value_label(metric, scale, unit)}, mean ± std",
        f"{CI_LEVEL:.0%} CI of the mean",
        "IQM",
    ] + (["paper"] if has_paper else [])
    lines = [
        "| " + " | ".join(head) + " |",
        "| --- | ---: | ---: | ---: | ---: |" + (" ---: |" if has_paper else ""),
    ]
    for s in stats:
        row = [f"`{s.group}`", str(len(s.runs)), _pm(s.mean, s.std), _ci(s.ci_low, s.ci_high), _fmt(s.iqm)]
        if has_paper:
            row.append(_pm(*s.paper) if s.paper else "")
        lines.append("| " + " | ".join(row) + " |")
    scaled = f", × {scale:g}" if scale != 1.0 else ""
    lines += [
        "",
        f"Final value of a run: mean of its last {last} evaluation{'s' if last > 1 else ''} of "
        f"`{metric}`{scaled}. Mean ± sample standard deviation (ddof = 1) over seeds; "
        f"{CI_LEVEL:.0%} percentile-bootstrap confidence interval of the mean over seeds (10 000 resamples, "
        "seeded); IQM: interquartile mean of the seeds (Agarwal et al., 2021); no std or interval for a "
        "single seed.",
    ]
    notes = _grouped_notes(stats)
    if notes:
        lines += ["", "Notes:"] + [f"- `{p}`: {n}" for p, n in notes]
    if skipped:
        lines += ["", "Skipped runs:"] + [f"- `{p}`: {why}" for p, why in skipped]
    if unmatched_paper:
        lines += ["", "Paper values matching no group: " + ", ".join(f"`{k}`" for k in unmatched_paper)]
    return "\n".join(lines) + "\n"


def _grouped_notes(stats: Sequence[GroupStats]) -> list[tuple[str, str]]:
    """The runs' notes, one line per (group, note) when every seed of a group has the same note (e.g. a Kalman
    filter evaluated once per seed), else one line per run."""
    out: list[tuple[str, str]] = []
    for s in stats:
        per_note: dict[str, list[str]] = {}
        for r in s.runs:
            for n in r.notes:
                per_note.setdefault(n, []).append(r.path)
        for note, paths in per_note.items():
            if len(paths) > 1 and len(paths) == len(s.runs):
                out.append((s.group, f"all {len(paths)} seeds: {note}"))
            else:
                out.extend((p, note) for p in paths)
    return out


def write_csv(path: Path, stats: Sequence[GroupStats], metric: str, last: int, scale: float) -> None:
    cols = [
        "group",
        "n_seeds",
        "mean",
        "std",
        "iqm",
        "ci_low",
        "ci_high",
        "median",
        "min",
        "max",
        "paper",
        "paper_std",
        "metric",
        "last",
        "scale",
        "last_step_min",
        "last_step_max",
        "seeds",
        "values",
    ]
    with path.open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(cols)
        for s in stats:
            f = s.finals
            last_steps = [int(r.steps[-1]) for r in s.runs]
            w.writerow(
                [
                    s.group,
                    len(f),
                    repr(s.mean),
                    "" if math.isnan(s.std) else repr(s.std),
                    repr(s.iqm),
                    "" if math.isnan(s.ci_low) else repr(s.ci_low),
                    "" if math.isnan(s.ci_high) else repr(s.ci_high),
                    repr(float(np.median(f))),
                    repr(float(f.min())),
                    repr(float(f.max())),
                    "" if s.paper is None else repr(s.paper[0]),
                    "" if s.paper is None or s.paper[1] is None else repr(s.paper[1]),
                    metric,
                    last,
                    repr(scale),
                    min(last_steps),
                    max(last_steps),
                    ";".join("" if r.seed is None else str(r.seed) for r in s.runs),
                    ";".join(repr(r.final) for r in s.runs),
                ]
            )


# --------------------------------------------------------------------------------------------- plotting


def align_curves(
    runs: Sequence[Run], max_points: int = 1000
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Put seeds evaluated at slightly different steps on one grid: (grid, mean, std, count), each (G,).

    The grid is the union of the seeds' steps (a uniform grid of ``max_points`` if larger). Each seed is linearly
    interpolated inside its own step range and missing outside it (no extrapolation: an early-stopped seed does not
    count after its last evaluation); ``count`` says how many seeds cover each point; ``std`` (ddof=1) needs 2.
    """
    grid = np.unique(np.concatenate([r.steps for r in runs])).astype(np.float64)
    if len(grid) > max_points:
        grid = np.linspace(grid[0], grid[-1], max_points)
    ys = np.full((len(runs), len(grid)), np.nan)
    for i, r in enumerate(runs):
        ok = np.isfinite(r.values)
        if not ok.any():
            continue
        st, va = r.steps[ok].astype(np.float64), r.values[ok]
        inside = (grid >= st[0]) & (grid <= st[-1])
        ys[i, inside] = np.interp(grid[inside], st, va)
    count = np.isfinite(ys).sum(axis=0)
    with warnings.catch_warnings():  # all-NaN columns are expected where no seed covers a point
        warnings.simplefilter("ignore", RuntimeWarning)
        mean = np.where(count > 0, np.nanmean(ys, axis=0), np.nan)
        std = np.where(count > 1, np.nanstd(ys, axis=0, ddof=1), np.nan)
    return grid, mean, std, count


def _colors(n: int) -> list[Any]:
    from matplotlib import colormaps

    cmap = colormaps["tab10" if n <= 10 else "tab20"]
    return [cmap(i % cmap.N) for i in range(n)]


def _use_log(values: np.ndarray, logy: str) -> bool:
    if logy in ("on", "off"):
        return logy == "on"
    v = values[np.isfinite(values)]
    return bool(len(v) and v.min() > 0 and v.max() / v.min() > 50)  # spans ≥ ~2 decades: log reads better


def _short_labels(groups: Sequence[str]) -> tuple[list[str], str]:
    """Drop the folders all groups share (``ballistic/``) from the figure labels: (labels, shared prefix)."""
    parts = [g.split("/") for g in groups]
    n = 0
    while all(len(p) > n + 1 for p in parts) and len({p[n] for p in parts}) == 1:
        n += 1
    return ["/".join(p[n:]) for p in parts], "/".join(parts[0][:n])


def plot_curves(
    path: Path, stats: Sequence[GroupStats], ylabel: str, title: str, xlabel: str = "step", logy: str = "auto"
) -> None:
    """Mean over seeds, ± std band; dotted where only some seeds still run (early stopping, unequal budgets)."""
    from matplotlib.figure import Figure

    fig = Figure(figsize=(9.0, 4.8), layout="constrained")
    ax = fig.add_subplot()
    allv = np.concatenate([r.values for s in stats for r in s.runs])
    log_scale = _use_log(allv, logy)
    floor = np.nanmin(allv[allv > 0]) / 2 if log_scale else -np.inf
    labels, _ = _short_labels([s.group for s in stats])
    for s, c, label in zip(stats, _colors(len(stats)), labels, strict=True):
        grid, mean, std, count = align_curves(s.runs)
        n = len(s.runs)
        ax.plot(grid, mean, color=c, lw=1.0, ls=":", alpha=0.8)  # all points, under the solid line
        ax.plot(grid, np.where(count == n, mean, np.nan), color=c, lw=1.8, label=f"{label} (n={n})")
        band = np.isfinite(std)
        if band.any():
            lo = np.maximum(mean - std, floor)
            ax.fill_between(grid, lo, mean + std, where=band, color=c, alpha=0.2, lw=0)
    if log_scale:
        ax.set_yscale("log")
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.set_title(title)
    ax.grid(True, which="major", alpha=0.3)
    fig.legend(
        fontsize="small",
        loc="outside right upper",
        title="mean ± std over seeds\n(dotted: not all seeds)",
        title_fontsize="small",
        ncols=1 if len(stats) <= 12 else 2,
    )
    fig.savefig(path, dpi=150)


def _clip_log_floor(ax: Any, data: Sequence[Any], decades: float = 3.0) -> None:
    """Keep a log axis readable when a group sits many decades below the rest (an exact Kalman filter's ~1e-25):
    the axis stops ``decades`` below the smallest other group's median, and the far-off group is drawn as an
    arrow at the bottom edge labelled with its value."""
    medians = sorted(
        (float(np.median(d)), i) for i, d in enumerate(data, start=1) if len(d) and np.median(d) > 0
    )
    if len(medians) < 2:
        return
    floor = 10 ** (np.floor(np.log10(medians[1][0])) - decades)
    low = [(m, i) for m, i in medians if m < floor]
    if not low or len(low) == len(medians):
        return
    ax.set_ylim(bottom=floor)
    for m, i in low:
        ax.annotate(
            f"{m:.2g}",
            xy=(i, floor),
            xytext=(0, 14),
            textcoords="offset points",
            ha="center",
            fontsize="small",
            arrowprops={"arrowstyle": "->", "color": "black"},
        )


def plot_boxes(path: Path, stats: Sequence[GroupStats], ylabel: str, title: str, logy: str = "auto") -> None:
    """One box per group over the seeds' final values, seeds as dots, the paper's value as a red bar."""
    from matplotlib.figure import Figure

    width = max(6.0, 1.0 + 0.9 * len(stats))
    fig = Figure(figsize=(width, 4.8), layout="constrained")
    ax = fig.add_subplot()
    data = [s.finals for s in stats]
    labels, _ = _short_labels([s.group for s in stats])
    colors = _colors(len(stats))
    bp = ax.boxplot(
        data,
        tick_labels=labels,
        showmeans=True,
        patch_artist=True,
        widths=0.55,
        meanprops={"marker": "^", "markerfacecolor": "white", "markeredgecolor": "black"},
        medianprops={"color": "black"},
        flierprops={"marker": ""},
    )  # seeds are drawn as dots below
    for box, c in zip(bp["boxes"], colors, strict=True):
        box.set_facecolor((*c[:3], 0.35))
    rng = np.random.default_rng(0)  # fixed jitter: the figure is reproducible
    for i, (d, c) in enumerate(zip(data, colors, strict=True), start=1):
        ax.scatter(
            i + rng.uniform(-0.12, 0.12, len(d)),
            d,
            s=14,
            color=c,
            edgecolor="black",
            lw=0.4,
            zorder=3,
            label="seed" if i == 1 else None,
        )
    paper_done = False
    for i, s in enumerate(stats, start=1):
        if s.paper is not None:
            ax.hlines(
                s.paper[0],
                i - 0.35,
                i + 0.35,
                colors="red",
                lw=2,
                zorder=4,
                label="_nolegend_" if paper_done else "paper (± std)",
            )
            if s.paper[1] is not None:
                ax.errorbar(i + 0.35, s.paper[0], yerr=s.paper[1], color="red", lw=1, capsize=3, zorder=4)
            paper_done = True
    ax.plot([], [], ls="", marker="^", mfc="white", mec="black", label="mean")
    allv = np.concatenate([*data, [s.paper[0] for s in stats if s.paper is not None]])
    if _use_log(allv, logy):
        ax.set_yscale("log")
        _clip_log_floor(ax, data)
    ax.set_ylabel(ylabel)
    ax.set_title(title)
    ax.grid(True, axis="y", alpha=0.3)
    if max(len(lb) for lb in labels) * len(labels) > 60:
        ax.tick_params(axis="x", labelrotation=30)
        for t in ax.get_xticklabels():
            t.set_horizontalalignment("right")
    ax.legend(fontsize="small", loc="best")
    fig.savefig(path, dpi=150)


# --------------------------------------------------------------------------------------------- API + CLI


def report(
    rundir: str | Path,
    out: str | Path,
    metric: str = DEFAULT_METRIC,
    last: int = 1,
    paper: Mapping[str, Any] | str | Path | None = None,
    scale: float = 1.0,
    unit: str | None = None,
    title: str | None = None,
    xlabel: str = "step",
    logy: str = "auto",
) -> str:
    """Write ``table.md``, ``table.csv``, ``curves.png``, ``boxplot.png`` into ``out``; return the markdown.

    Args:
        rundir: folder holding the runs (any depth); group keys are relative to it.
        out: output folder (created).
        metric: scalar tag to compare, e.g. ``val/tracking_error``, ``eval/success_rate``.
        last: N, the number of final evaluations averaged into a run's final value (the paper: 5 epochs).
        paper: group key -> paper value in the same scaled units: a number, ``[mean, std]`` or
            ``{"mean": m, "std": s}``; a dict or a JSON file path.
        scale: multiplies every value (e.g. ``1e3`` to report tracking errors in 10⁻³ like Table 2).
        unit: unit of the scaled values for labels, e.g. ``"10⁻³ m²"``.
        title: figure title; default: the metric and RUNDIR's name.
        xlabel: x-axis label of the curves (``step`` = the logger's global step; SB3 logs environment steps).
        logy: ``auto`` (log when the values span more than ~2 decades), ``on`` or ``off``.
    """
    if logy not in ("auto", "on", "off"):
        raise SrlfdError(f"logy must be auto, on or off; got {logy!r}")
    runs, skipped = load_runs(rundir, metric, last, scale)
    if not runs:
        raise SrlfdError(
            f"every run under {rundir} was skipped: " + "; ".join(f"{p}: {r}" for p, r in skipped)
        )
    stats = aggregate(runs, paper)
    papers = _load_paper(paper)
    unmatched = sorted(set(papers) - {s.group for s in stats}, key=_natural_key)
    table = markdown_table(stats, metric, last, scale, unit, skipped, unmatched)
    outdir = Path(out)
    outdir.mkdir(parents=True, exist_ok=True)
    (outdir / "table.md").write_text(table)
    write_csv(outdir / "table.csv", stats, metric, last, scale)
    ylabel = _value_label(metric, scale, unit)
    name = Path(rundir).resolve().name
    shared = _short_labels([s.group for s in stats])[1]
    name = f"{name}/{shared}" if shared else name
    plot_curves(
        outdir / "curves.png", stats, ylabel, title or f"{metric}: learning curves ({name})", xlabel, logy
    )
    plot_boxes(
        outdir / "boxplot.png",
        stats,
        f"final {ylabel}",
        title or f"final {metric}, last {last} evaluation{'s' if last > 1 else ''} ({name})",
        logy,
    )
    return table
