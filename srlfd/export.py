"""``srlfd export CKPT --name NAME``: export the encoder of a ``srlfd fit`` checkpoint to the registry."""

from __future__ import annotations

import argparse


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "checkpoint", help="Lightning checkpoint written by `srlfd fit` (read with weights_only)"
    )
    parser.add_argument(
        "--name", default=None, help="registry name (default: the method's own naming scheme)"
    )
    parser.add_argument(
        "--registry",
        default=None,
        help="target folder (default: the first $SRLFD_REGISTRY folder, else the per-user registry, "
        "e.g. ~/.local/share/srlfd/registry)",
    )
    parser.add_argument("--overwrite", action="store_true", help="replace an existing entry of that name")
    parser.add_argument(
        "--trust-class-path",
        action="store_true",
        help="allow a checkpoint whose class lives outside the srlfd packages",
    )


def run(args: argparse.Namespace) -> int:
    from srlfd.callbacks import export_checkpoint

    path = export_checkpoint(
        args.checkpoint,
        name=args.name,
        registry=args.registry,
        overwrite=args.overwrite,
        trust_class_path=args.trust_class_path,
    )
    print(f"exported {path}")
    return 0
