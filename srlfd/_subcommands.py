"""Nested subcommands (``srlfd transfer tracker``…): each lives in its own module with
``add_arguments(parser)`` and ``run(args)``. Modules must stay import-light (heavy imports inside ``run``)."""

from __future__ import annotations

import argparse
import importlib


def add_subcommands(parser: argparse.ArgumentParser, table: dict[str, tuple[str, str]]) -> None:
    """``table``: name -> (module, help). The chosen module's ``run`` is stored as ``args._run``."""
    sub = parser.add_subparsers(dest="subcommand", required=True, metavar="SUBCOMMAND")
    for name, (module_name, help_) in table.items():
        try:
            module = importlib.import_module(module_name)
        except ModuleNotFoundError as e:
            if e.name != module_name:  # a real missing dependency: let it surface
                raise
            continue  # not built in this checkout
        p = sub.add_parser(
            name, help=help_, description=help_, formatter_class=argparse.ArgumentDefaultsHelpFormatter
        )
        module.add_arguments(p)
        p.set_defaults(_run=module.run)


def run(args: argparse.Namespace) -> int:
    return int(args._run(args) or 0)
