"""Nested subcommands (``srlfd transfer tracker``…): each lives in its own module, which either adds its flags to
an argparse parser (``add_arguments(parser)`` and ``run(args)``) or owns its parser (``main(argv) -> int``, e.g.
the jsonargparse parser of :mod:`srlfd.transfer.sac_cli`; :func:`own_parser` finds it, ``srlfd.cli`` hands it
the rest of the command line). Modules must stay import-light (heavy imports inside ``run`` / ``main``)."""

from __future__ import annotations

import argparse
import importlib
import sys
from collections.abc import Sequence
from types import ModuleType
from typing import Any


class HelpFormatter(argparse.ArgumentDefaultsHelpFormatter):
    """``(default: X)`` after an option's help, except where it says nothing: no default (``None``), an off
    switch (``store_true``), or a help text that already states its default."""

    def _get_help_string(self, action: argparse.Action) -> str | None:
        text = action.help or ""
        if (
            action.default is None
            or "default" in text.lower()
            or isinstance(action, argparse._StoreTrueAction)
        ):
            return text
        return super()._get_help_string(action)


class ArgumentParser(argparse.ArgumentParser):
    """argparse, except that an option taking one value takes the next word as its value even when that word
    starts with ``-`` (``--sac-args --normalize-state``), unless the word is one of the command's own options.
    Plain argparse refuses it ("expected one argument") unless written ``--sac-args=--normalize-state``.
    Subparsers made by :func:`add_subcommands` are of this class too; a parser with subcommands leaves its
    words alone (they belong to the subcommand's parser, which glues its own)."""

    def parse_known_args(  # type: ignore[override]
        self, args: Sequence[str] | None = None, namespace: argparse.Namespace | None = None
    ) -> tuple[argparse.Namespace, list[str]]:
        words = list(sys.argv[1:] if args is None else args)
        if not any(isinstance(a, argparse._SubParsersAction) for a in self._actions):
            words = self._glue_values(words)
        return super().parse_known_args(words, namespace)

    def _glue_values(self, words: list[str]) -> list[str]:
        out: list[str] = []
        i = 0
        while i < len(words):
            word = words[i]
            if word == "--":  # everything after is positional: leave it as written
                return out + words[i:]
            action: Any = self._option_string_actions.get(word)
            nxt = words[i + 1] if i + 1 < len(words) else None
            if (
                isinstance(action, argparse._StoreAction)
                and action.nargs is None
                and nxt is not None
                and nxt.startswith("-")
                and nxt != "--"
                and not self._names_an_option(nxt)
            ):
                out.append(f"{word}={nxt}")
                i += 2
                continue
            out.append(word)
            i += 1
        return out

    def _names_an_option(self, word: str) -> bool:
        """Whether argparse would read ``word`` as one of this parser's options (exactly, or abbreviated)."""
        name = word.split("=", 1)[0]
        return any(
            o == name or (self.allow_abbrev and o.startswith(name)) for o in self._option_string_actions
        )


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
        if _owns_parser(
            module
        ):  # listed in the help only: `srlfd.cli` routes its command line to module.main
            sub.add_parser(name, help=help_, add_help=False)
            continue
        p = sub.add_parser(name, help=help_, description=help_, formatter_class=HelpFormatter)
        module.add_arguments(p)
        p.set_defaults(_run=module.run)


def run(args: argparse.Namespace) -> int:
    return int(args._run(args) or 0)


def _owns_parser(module: ModuleType) -> bool:
    return callable(getattr(module, "main", None)) and not hasattr(module, "add_arguments")


def own_parser(command_module: ModuleType, argv: Sequence[str]) -> ModuleType | None:
    """The subcommand module named by ``argv[0]`` if it owns its parser (``main(argv)``), else ``None``."""
    table: dict[str, tuple[str, str]] | None = getattr(command_module, "SUBCOMMANDS", None)
    if not table or not argv or argv[0] not in table:
        return None
    module = importlib.import_module(table[argv[0]][0])
    return module if _owns_parser(module) else None


def print_table(header: list[str], rows: list[list[str]]) -> None:
    """Print ``rows`` under ``header`` as left-aligned columns two spaces apart (the CLI's plain tables)."""
    widths = [max(len(x) for x in col) for col in zip(header, *rows, strict=False)]
    for r in [header, *rows]:
        print("  ".join(x.ljust(w) for x, w in zip(r, widths, strict=True)))
