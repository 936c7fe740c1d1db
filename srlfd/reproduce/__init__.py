"""Whole paper experiments in one command: ``srlfd reproduce ballistic | reacher``."""

from __future__ import annotations

import argparse

from srlfd import _subcommands

SUBCOMMANDS = {
    "ballistic": (
        "srlfd.reproduce.ballistic_cli",
        "paper §5 / Table 2: SRLfD vs baselines, K and S_d sweeps",
    ),
    "reacher": (
        "srlfd.reproduce.reacher_cli",
        "paper §4 / Table 1: oracles → demos → methods → SAC transfer",
    ),
}


def add_arguments(parser: argparse.ArgumentParser) -> None:
    _subcommands.add_subcommands(parser, SUBCOMMANDS)


run = _subcommands.run
