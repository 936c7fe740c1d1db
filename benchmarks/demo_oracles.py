"""Which demonstrations make SRLfD's φ keep the joint velocities? One oracle per call, then one report.

``python -m benchmarks.demo_oracles --oracle analytic:0.8`` generates the clean Reacher demonstrations of that
oracle (K = 16, 238 + 60 paths per task, in its own ``$MINARI_DATASETS_PATH`` under ``--out``), fits SRLfD at
state size ``--state-dim`` for ``--steps`` optimisation steps (the zoo config's recipe, its cosine schedule
shortened to the run) and measures the exported encoder's read-outs of the arm **on the same frames for every
oracle**: the default analytic oracle's dataset ``srlfd/reacher-k16-train-v0`` in the user's
``$MINARI_DATASETS_PATH`` (where ``srlfd demos reacher`` writes it), and its own dataset. Each step is skipped
when its output exists, so calls accumulate; ``--report`` prints the table of every finished oracle beside the
shipped PCA encoder of the same size, and writes it to ``results/demo-oracles/``.

Not part of ``python -m benchmarks`` (no ``bench_`` prefix): one oracle costs ~5 min of demonstrations and
~1.6 s per SRLfD-48 step in fp32 on one core of a 2-core AMD EPYC (1 000 steps ≈ 27 min).
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
COMMON = "srlfd/reacher-k16-train-v0"
RESULTS = ROOT / "results" / "demo-oracles"
STEPS_PER_EPOCH = 250  # the zoo configs' data.steps_per_epoch


def slug(oracle: str) -> str:
    """``analytic:0.8`` → ``analytic-0.8`` (a folder name)."""
    return oracle.replace(":", "-").replace("/", "-")


def _env(**extra: str) -> dict[str, str]:
    return {**os.environ, "OMP_NUM_THREADS": os.environ.get("OMP_NUM_THREADS", "1"), **extra}


def _run(cmd: list[str], env: dict[str, str]) -> None:
    print("+", " ".join(cmd), flush=True)
    subprocess.run(cmd, env=env, cwd=ROOT, check=True)


@contextlib.contextmanager
def _datasets_root(path: Path) -> Iterator[None]:
    """Minari reads ``$MINARI_DATASETS_PATH`` at every call: point it at ``path`` for the block."""
    old = os.environ.get("MINARI_DATASETS_PATH")
    os.environ["MINARI_DATASETS_PATH"] = str(path)
    try:
        yield
    finally:
        if old is None:
            del os.environ["MINARI_DATASETS_PATH"]
        else:
            os.environ["MINARI_DATASETS_PATH"] = old


def _pca_on_own_frames(result: dict[str, Any], datasets: Path) -> dict[str, Any]:
    """The shipped PCA of the same size (fitted on :data:`COMMON`'s frames) measured on this oracle's frames,
    so the oracle's own-frame read-outs have a reference too."""
    from srlfd.quality import quality_on_dataset
    from srlfd.registry import load_encoder

    with _datasets_root(datasets):
        pca = load_encoder(f"pca-reacher-s{result['state_dim']}")
        return quality_on_dataset(pca, COMMON)


def study(oracle: str, steps: int, state_dim: int, out: Path) -> dict[str, Any]:
    """Demonstrations → fit → read-outs for one oracle; returns (and writes) ``out/{slug}/result.json``."""
    from srlfd.quality import quality_on_dataset
    from srlfd.registry import load_encoder

    if steps % STEPS_PER_EPOCH:
        raise SystemExit(f"--steps must be a multiple of {STEPS_PER_EPOCH} (one validation per epoch)")
    folder = out / slug(oracle)
    result_path = RESULTS / f"{slug(oracle)}-s{state_dim}-{steps}.json"
    datasets = folder / "minari"
    if result_path.is_file():  # committed: only fill what an older version of this study did not measure
        result = json.loads(result_path.read_text())
        if "pca_own_dataset_quality" not in result and (datasets / COMMON).is_dir():
            result["pca_own_dataset_quality"] = _pca_on_own_frames(result, datasets)
            result_path.write_text(json.dumps(result, indent=2) + "\n")
        return result
    demo_env = _env(MINARI_DATASETS_PATH=str(datasets))
    _run(
        [sys.executable, "-m", "srlfd.cli", "demos", "reacher", "--experiment", "reacher", "--oracle", oracle,
         "--no-progress"],
        demo_env,
    )  # fmt: skip
    registry = folder / f"registry-s{state_dim}-{steps}"
    name = f"srlfd-reacher-s{state_dim}"
    if not (registry / f"{name}.json").is_file():
        _run(
            [sys.executable, "-m", "srlfd.cli", "fit", "--config", f"configs/reacher/{name}.yaml",
             f"--trainer.max_epochs={steps // STEPS_PER_EPOCH}",
             f"--trainer.logger.init_args.save_dir={folder / f'pretrain-s{state_dim}-{steps}'}"],
            {**demo_env, "SRLFD_REGISTRY": str(registry)},
        )  # fmt: skip
    encoder = load_encoder(name, registry=registry)
    common = quality_on_dataset(encoder, COMMON)
    result = {
        "oracle": oracle,
        "state_dim": state_dim,
        "steps": steps,
        "fit_wall_s": encoder.card.get("fit_wall_s"),
        "val_loss": encoder.card.get("metrics", {}).get("val/loss"),
        "own_dataset_quality": encoder.card.get("quality", {}),
        "common_dataset": COMMON,
        "common_quality": common,
        "command": f"python -m benchmarks.demo_oracles --oracle {oracle} --steps {steps} --state-dim {state_dim}",
    }
    result["pca_own_dataset_quality"] = _pca_on_own_frames(result, datasets)
    RESULTS.mkdir(parents=True, exist_ok=True)
    result_path.write_text(json.dumps(result, indent=2) + "\n")
    return result


#: read-outs in the report: (header, quality key, target)
COLUMNS = (
    ("KNN-MSE", "knn_mse", None),
    ("KNN-MSE θ1 (cos+sin)", "knn_mse_per_target", ("cos_theta1", "sin_theta1")),
    ("KNN-MSE θ2 (cos+sin)", "knn_mse_per_target", ("cos_theta2", "sin_theta2")),
    ("KNN-MSE θ̇1", "knn_mse_per_target", ("dtheta1",)),
    ("KNN-MSE θ̇2", "knn_mse_per_target", ("dtheta2",)),
    ("KNN R² θ̇1", "knn_probe_r2_per_target", ("dtheta1",)),
    ("KNN R² θ̇2", "knn_probe_r2_per_target", ("dtheta2",)),
)


def _cells(q: dict[str, Any]) -> list[str]:
    out = []
    for _, key, targets in COLUMNS:
        v = q[key] if targets is None else sum(q[key][t] for t in targets)
        out.append(f"{v:.3f}")
    return out


def _row(cells: list[str]) -> str:
    return "| " + " | ".join(cells) + " |"


def report() -> str:
    """Two Markdown tables. (1) On :data:`COMMON`'s frames: every committed oracle result, then the shipped
    SRLfD and PCA of each size (the shipped cards' quality is measured on that dataset). (2) On each oracle's own
    frames: its SRLfD beside the shipped PCA of the same size measured there."""
    from srlfd.registry import find_entry, read_card

    results = sorted(
        (json.loads(p.read_text()) for p in RESULTS.glob("*-s*-*.json")),
        key=lambda r: (r["state_dim"], r["steps"], r["oracle"]),
    )
    metrics = [h for h, _, _ in COLUMNS]
    header = ["encoder", "demonstrations", "steps", "fit wall (s)", "val/loss (own)", *metrics]
    lines = [
        f"On the frames of `{COMMON}` (analytic oracle, pole 0.5):",
        "",
        _row(header),
        _row(["---"] * len(header)),
    ]
    for r in results:
        vl = r["val_loss"]
        cells = [f"srlfd-reacher-s{r['state_dim']}", r["oracle"], str(r["steps"]), f"{r['fit_wall_s']:.0f}",
                 f"{vl:.3f}" if vl is not None else "—", *_cells(r["common_quality"])]  # fmt: skip
        lines.append(_row(cells))
    for size in sorted({r["state_dim"] for r in results}):
        for method in ("srlfd", "pca"):
            card = read_card(find_entry(f"{method}-reacher-s{size}"))
            vl = card.get("metrics", {}).get("val/loss")
            cells = [f"{card['name']} (shipped)", "analytic" if method == "srlfd" else "— (frames only)",
                     str(card.get("global_step", "—")), f"{card.get('fit_wall_s') or 0:.0f}",
                     f"{vl:.3f}" if vl is not None else "—", *_cells(card["quality"])]  # fmt: skip
            lines.append(_row(cells))
    own = [r for r in results if "pca_own_dataset_quality" in r]
    if own:
        header = ["demonstrations (their own frames)", "steps", "encoder", *metrics]
        lines += ["", "On each oracle's own frames (same goals and start seeds):", "", _row(header)]
        lines.append(_row(["---"] * len(header)))
        for r in own:
            for label, q in (
                (f"srlfd-reacher-s{r['state_dim']}", r["own_dataset_quality"]),
                (f"pca-reacher-s{r['state_dim']} (shipped)", r["pca_own_dataset_quality"]),
            ):
                lines.append(_row([r["oracle"], str(r["steps"]), label, *_cells(q)]))
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m benchmarks.demo_oracles", description=__doc__.split("\n\n")[0]
    )
    parser.add_argument(
        "--oracle", action="append", default=[], help="analytic, analytic:POLE, sac, … (repeatable)"
    )
    parser.add_argument("--steps", type=int, default=1000, help="SRLfD optimisation steps (multiple of 250)")
    parser.add_argument("--state-dim", type=int, default=48, choices=(16, 48), help="state size S")
    parser.add_argument(
        "--out", type=Path, default=ROOT / "runs" / "demo-oracles", help="datasets, fits, logs"
    )
    parser.add_argument(
        "--report", action="store_true", help="print the table and write results/demo-oracles/table.md"
    )
    args = parser.parse_args(argv)
    if not args.oracle and not args.report:
        parser.error("give --oracle NAME (one study) and/or --report")
    for oracle in args.oracle:
        r = study(oracle, args.steps, args.state_dim, args.out)
        print(f"{oracle}: KNN-MSE {r['common_quality']['knn_mse']:.3f} on {COMMON}", flush=True)
    if args.report:
        table = report()
        (RESULTS / "table.md").write_text(table)
        print(table, end="")
    return 0


if __name__ == "__main__":
    sys.exit(main())
