"""``srlfd oracle eval | train``: the parser of the oracle commands (import-light; :mod:`srlfd.oracles` does the
work and is imported by :func:`run` only)."""

from __future__ import annotations

import argparse
import json
import time
from typing import Any

from srlfd._subcommands import HelpFormatter
from srlfd.errors import SrlfdError
from srlfd.runs import invocation


def add_arguments(parser: argparse.ArgumentParser) -> None:
    sub = parser.add_subparsers(dest="action", required=True, metavar="ACTION")
    ev = sub.add_parser(
        "eval",
        help="success rate of an oracle within 50 steps (sparse reward, paper's metric)",
        formatter_class=HelpFormatter,
    )
    ev.add_argument(
        "--oracle",
        default="analytic",
        help="analytic | analytic:POLE (closed-loop pole in [0, 1), default 0.5) | sac | a registry name",
    )
    ev.add_argument("--episodes", type=int, default=500, help="random starts and goals")
    ev.add_argument("--seed", type=int, default=0, help="episode i is reset with seed + i")
    ev.add_argument(
        "--experiment",
        default="reacher",
        choices=["reacher", "reacher-noisy"],
        help="which Reacher the oracle acts in (it observes the true state and goal, not the pixels)",
    )
    ev.add_argument("--registry", default=None, help="only this registry folder")
    tr = sub.add_parser(
        "train",
        help="train the SAC oracle on state+goal (SB3) and save it to the registry",
        formatter_class=HelpFormatter,
    )
    tr.add_argument("--steps", type=int, default=200_000, help="environment steps")
    tr.add_argument("--seed", type=int, default=0, help="seeds SB3, torch and the training env")
    tr.add_argument("--name", default="reacher-sac", help="registry name")
    tr.add_argument(
        "--registry", default=None, help="target folder (default: $SRLFD_REGISTRY or ./checkpoints/oracles)"
    )
    tr.add_argument("--lr", type=float, default=1e-3, help="learning rate")
    tr.add_argument("--batch-size", type=int, default=256, help="transitions per gradient step")
    tr.add_argument(
        "--learning-starts", type=int, default=1000, help="random-action env steps before the first update"
    )
    tr.add_argument("--gradient-steps", type=int, default=1, help="gradient steps per env step")
    tr.add_argument(
        "--eval-episodes", type=int, default=200, help="episodes of the success-rate check after training"
    )
    tr.add_argument("--device", default="auto", help="torch device for SAC (auto = cuda if available)")
    tr.add_argument("--overwrite", action="store_true", help="replace a registry entry of the same name")


def run(args: argparse.Namespace) -> int:
    if args.episodes <= 0 if args.action == "eval" else args.steps <= 0:
        raise SrlfdError("--episodes / --steps must be positive")
    import torch

    from srlfd import oracles  # torch, pybullet: only once a command runs

    if args.action == "eval":
        oracle = oracles.load(args.oracle, registry=args.registry)
        t0 = time.perf_counter()
        result = oracles.evaluate(oracle, episodes=args.episodes, seed=args.seed, experiment=args.experiment)
        result["seconds"] = round(time.perf_counter() - t0, 2)
        print(json.dumps({"oracle": oracle.name, **result}))
        return 0
    torch.set_num_threads(1)  # 2 shared cores: one thread per run, parallelise over seeds instead
    command = invocation()
    result = oracles.train_sac(
        steps=args.steps,
        seed=args.seed,
        name=args.name,
        registry=args.registry,
        learning_rate=args.lr,
        batch_size=args.batch_size,
        learning_starts=args.learning_starts,
        gradient_steps=args.gradient_steps,
        eval_episodes=args.eval_episodes,
        overwrite=args.overwrite,
        command=command,
        device=args.device,
    )
    metrics: dict[str, Any] = result["metrics"]  # type: ignore[assignment]
    print(json.dumps({"name": args.name, **metrics, "path": result["path"]}))
    return 0
