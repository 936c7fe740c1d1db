"""Transfer phase: learn a new task on a frozen registry encoder (``srlfd transfer tracker | sac``)."""

from __future__ import annotations

import argparse

from srlfd import _subcommands

SUBCOMMANDS = {
    "tracker": (
        "srlfd.transfer.tracker",
        "ballistic: train the tracker psi_new on a frozen encoder's states",
    ),
    "sac": (
        "srlfd.transfer.sac_cli",
        "Reacher: SB3 SAC on a frozen encoder's state [phi(o_{t-1}), phi(o_t)]",
    ),
}


def add_arguments(parser: argparse.ArgumentParser) -> None:
    _subcommands.add_subcommands(parser, SUBCOMMANDS)


run = _subcommands.run
