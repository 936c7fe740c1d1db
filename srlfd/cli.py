"""The ``srlfd`` command line: one entry point for every phase.

``fit | validate | test | predict`` are LightningCLI subcommands in subclass mode (a config's
``model.class_path`` / ``data.class_path`` picks the classes). Every other command lives in the module named in
``COMMANDS``, which provides ``add_arguments(parser)`` and ``run(args) -> int | None``; it is imported only when
used, so ``srlfd --help`` stays fast.
"""

from __future__ import annotations

import argparse
import importlib
import os
import sys
from collections.abc import Sequence
from pathlib import Path

from srlfd._subcommands import ArgumentParser, HelpFormatter, own_parser
from srlfd.errors import SrlfdError
from srlfd.runs import record_invocation

LIGHTNING_COMMANDS = {
    "fit": "train a representation method from a config (LightningCLI): srlfd fit --config configs/...yaml",
    "validate": "run validation of a method on its datamodule (LightningCLI)",
    "test": "run the test loop (LightningCLI)",
    "predict": "run the predict loop (LightningCLI)",
}
#: command -> (module implementing it, one-line help)
COMMANDS: dict[str, tuple[str, str]] = {
    "zoo": ("srlfd.zoo", "list and show the encoders in the registry (the model zoo)"),
    "export": ("srlfd.export", "export the encoder of a Lightning checkpoint to the registry"),
    "transfer": (
        "srlfd.transfer",
        "learn a new task on a frozen encoder: tracker (ballistic) | sac (Reacher)",
    ),
    "reproduce": ("srlfd.reproduce", "run a whole paper experiment and print its table: ballistic | reacher"),
    "compare": (
        "srlfd.compare_cli",
        "tables (mean ± std, IQM, bootstrap CI over seeds) and plots from TensorBoard runs",
    ),
    "demos": ("srlfd.demos_cli", "generate demonstration datasets (Minari) from the oracles"),
    "oracle": ("srlfd.oracle_cli", "train / evaluate the oracle policies of the preliminary phase"),
}
EPILOG = """\
examples:
  srlfd reproduce ballistic --budget smoke         # the paper's Table 2 pipeline end to end in ~20 s
  srlfd reproduce ballistic --budget quick         # Table 2 over 10 seeds: ~2.5 h on 2 cores, resumable
  srlfd fit --config configs/ballistic/srlfd.yaml  # train one method (LightningCLI; --help for every key)
  srlfd zoo list                                   # encoders in the registry, with their cards
  srlfd transfer tracker --encoder srlfd-ballistic-s4-k6
  srlfd compare runs/transfer --out report/
  tensorboard --logdir runs/
"""


def _top_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="srlfd",
        description="State Representation Learning from Demonstration: train representations, load them by name "
        "from the model zoo, and transfer them to new tasks.",
        epilog=EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    from srlfd import __version__

    parser.add_argument("--version", action="version", version=f"srlfd {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name, help_ in {**LIGHTNING_COMMANDS, **{k: v[1] for k, v in COMMANDS.items()}}.items():
        sub.add_parser(name, help=help_, add_help=False)
    return parser


def command_paths() -> list[tuple[str, ...]]:
    """Every command and nested subcommand, e.g. ``("fit",)``, ``("transfer", "sac")`` (``()``: ``srlfd`` itself).
    Builds each command's parser, so it imports the (import-light) command modules."""
    paths: list[tuple[str, ...]] = [(), *((name,) for name in LIGHTNING_COMMANDS)]
    for name, (module, _) in COMMANDS.items():
        parser = argparse.ArgumentParser()
        importlib.import_module(module).add_arguments(parser)
        paths.append((name,))
        for action in parser._actions:
            if isinstance(action, argparse._SubParsersAction):
                paths += [(name, sub) for sub in action.choices]
    return paths


def installed_config_args(args: Sequence[str]) -> list[str]:
    """``args`` with each ``--config configs/…`` that is not in the current folder pointed at the copy installed
    with the package (``srlfd.configs``), so the README's commands run from any folder; says so on stderr."""
    out = list(args)
    for i, arg in enumerate(out):
        flag, eq, value = arg.partition("=")
        if flag not in ("--config", "-c"):
            continue
        at = i if eq else i + 1
        value = value if eq else (out[i + 1] if i + 1 < len(out) else "")
        rel = Path(value)
        if rel.is_absolute() or rel.exists() or rel.parts[:1] != ("configs",):
            continue
        installed = Path(importlib.import_module("srlfd.configs").__file__ or "").parent.joinpath(
            *rel.parts[1:]
        )
        if installed.is_file():
            print(
                f"srlfd: {value} is not in this folder: using the installed copy {installed}", file=sys.stderr
            )
            out[at] = f"{flag}={installed}" if eq else str(installed)
    return out


def lightning_main(args: Sequence[str]) -> None:
    """LightningCLI in subclass mode; TensorBoard under ``runs/`` is the default logger."""
    import warnings

    from srlfd.lightning_cli import SrlfdCLI

    with warnings.catch_warnings():
        # `srlfd fit …` passes LightningCLI the command line itself as args=; the warning about args= beside
        # sys.argv is meant for scripts that mix the two, and printed on every fit from a terminal.
        warnings.filterwarnings("ignore", message="LightningCLI's args parameter is intended")
        SrlfdCLI(args=installed_config_args(args))


def _cached_lightning_help(command: str) -> str | None:
    """The pre-rendered help of a LightningCLI subcommand (:mod:`srlfd.lightning_help`), if it fits this install."""
    from srlfd.lightning_help import cached_help

    return cached_help(command)


def command_parser(command: str) -> ArgumentParser:
    """The argparse parser of ``srlfd COMMAND`` (one of :data:`COMMANDS`), subcommands included."""
    parser = ArgumentParser(
        prog=f"srlfd {command}", description=COMMANDS[command][1], formatter_class=HelpFormatter
    )
    importlib.import_module(COMMANDS[command][0]).add_arguments(parser)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if not argv or argv[0] in ("-h", "--help", "--version"):
        _top_parser().parse_args(argv or ["--help"])
        return 0
    record_invocation(argv)
    command, rest = argv[0], argv[1:]
    try:
        if command in LIGHTNING_COMMANDS:
            if rest in (["--help"], ["-h"]) and (text := _cached_lightning_help(command)) is not None:
                sys.stdout.write(text)
                raise SystemExit(
                    0
                )  # as the parser it stands in for (argparse/jsonargparse exit after --help)
            lightning_main(argv)
            return 0
        if command not in COMMANDS:
            import difflib

            close = difflib.get_close_matches(command, [*LIGHTNING_COMMANDS, *COMMANDS], n=3)
            hint = f" (did you mean {', '.join(close)}?)" if close else ""
            print(f"srlfd: unknown command {command!r}{hint}; see `srlfd --help`", file=sys.stderr)
            return 2
        module = importlib.import_module(COMMANDS[command][0])
        if (
            owner := own_parser(module, rest)
        ) is not None:  # e.g. `srlfd transfer sac`: a jsonargparse parser
            return int(owner.main(rest[1:]) or 0)
        args = command_parser(command).parse_args(rest)
        return int(module.run(args) or 0)
    except KeyboardInterrupt:
        print(f"srlfd {command}: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:  # `srlfd zoo show NAME | head`: the reader left; no traceback
        _silence_stdout()
        return 1
    except Exception as e:
        # Libraries wrap our errors (jsonargparse turns one raised while building a datamodule into a ValueError):
        # find the user error in the chain and print it alone.
        user_error = _find_user_error(e)
        if user_error is None:
            raise
        print(f"srlfd {command}: error: {user_error}", file=sys.stderr)
        return 2


def _silence_stdout() -> None:
    """Point stdout at /dev/null so the interpreter's final flush does not fail again on the closed pipe."""
    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
    except (OSError, ValueError):
        pass


def _find_user_error(e: BaseException | None) -> SrlfdError | None:
    seen: set[int] = set()
    while e is not None and id(e) not in seen:
        if isinstance(e, SrlfdError):
            return e
        if isinstance(e, ModuleNotFoundError):  # an optional package: name the extra that installs it
            from srlfd.extras import missing_extra

            if (missing := missing_extra(e)) is not None:
                return missing
        seen.add(id(e))
        e = e.__cause__ or e.__context__
    return None


if __name__ == "__main__":
    sys.exit(main())
