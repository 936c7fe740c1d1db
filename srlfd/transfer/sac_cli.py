"""``srlfd transfer sac``: the command line of the SAC transfer runner, a jsonargparse parser built from
:class:`~srlfd.transfer.sac_config.SacConfig`.

Every field of the dataclass is one flag, spelled with dashes (``learning_starts`` -> ``--learning-starts``), typed
by its annotation and documented by its docstring (read by ``docstring_parser``, jsonargparse's docstring reader):
integers also take a whole number written ``1e5``, lists take their items after the flag (``--net-arch 32 32``),
``False`` booleans are switches (``--overwrite``) and ``True`` ones are turned off with ``--no-<name>``
(``--no-progress``, also ``--quiet``). ``--config run.yaml`` reads any of the fields from a YAML file (keys as in
the dataclass: ``learning_starts: 100``), flags after it override it, and ``--print_config`` prints the resolved
configuration — as ``srlfd fit`` does with LightningCLI's. Import-light: :func:`main` imports the runner
(:mod:`srlfd.transfer.sac`: torch, SB3) only once the flags are valid.
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import typing
from collections.abc import Sequence
from typing import Any

import docstring_parser
from jsonargparse import ActionConfigFile, ArgumentParser, DefaultHelpFormatter

from srlfd.transfer.sac_config import EXPERIMENTS, SacConfig

__all__ = ["build_parser", "parse", "main", "flag", "count", "real"]

PROG = "srlfd transfer sac"
#: fields whose values are one of a few strings
CHOICES: dict[str, tuple[str, ...]] = {"experiment": EXPERIMENTS, "reward": ("sparse", "dense")}
#: extra spellings of a flag
ALIASES: dict[str, tuple[str, ...]] = {"progress": ("--quiet",)}
ENCODER_HELP = (
    "registry name of a frozen image encoder (e.g. srlfd-reacher-s16), or ground-truth | raw-pixels; in a --config "
    "file, the key encoder"
)


def flag(name: str) -> str:
    """The flag of a :class:`SacConfig` field: ``learning_starts`` -> ``--learning-starts``."""
    return "--" + name.replace("_", "-")


def count(text: str) -> int:
    """An integer flag; ``1e5`` style is accepted when it is a whole number (range checks: :class:`SacConfig`)."""
    try:
        return int(text)
    except ValueError:
        pass
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"invalid integer {text!r}") from None
    if not (math.isfinite(value) and value == int(value)):
        raise argparse.ArgumentTypeError(f"invalid integer {text!r}")
    return int(value)


def real(text: str) -> float:
    """A float flag, ``nan`` and ``inf`` included, so that :class:`SacConfig` reports them with its range."""
    try:
        return float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"invalid number {text!r}") from None


class HelpFormatter(DefaultHelpFormatter):
    """jsonargparse's help (type and default of each flag), naming :func:`count` and :func:`real` as the types
    they convert to."""

    TYPE_NAMES: typing.ClassVar[dict[Any, str]] = {count: "int", real: "float"}

    def _get_type_str(self, action: argparse.Action) -> str | None:
        return self.TYPE_NAMES.get(action.type) or super()._get_type_str(action)


def _docs() -> dict[str, str]:
    """Field name -> its docstring on one line (jsonargparse expands ``%(name)s`` templates only, so a ``%`` is
    printed as written)."""
    params = docstring_parser.parse_from_object(SacConfig).params
    return {p.arg_name: " ".join((p.description or "").split()) for p in params}


def _default(f: dataclasses.Field[Any]) -> Any:
    if f.default_factory is not dataclasses.MISSING:
        return f.default_factory()
    return f.default


def _add_field(parser: ArgumentParser, f: dataclasses.Field[Any], hint: Any, doc: str) -> None:
    """One flag for field ``f`` (annotation ``hint``, resolved)."""
    default = _default(f)
    options: list[str] = [flag(f.name)]
    kwargs: dict[str, Any] = {"dest": f.name, "help": doc}
    base = {a for a in typing.get_args(hint) if a is not type(None)} or {hint}
    if hint is bool:
        options = [f"--no-{flag(f.name)[2:]}"] if default else options
        kwargs.update(action="store_false" if default else "store_true", default=default)
    elif typing.get_origin(hint) is list:
        (item,) = typing.get_args(hint)
        kwargs.update(nargs="+", type=count if item is int else item, default=default)
    elif base == {int}:
        kwargs.update(type=count, default=default)
    elif base == {float}:
        kwargs.update(type=real, default=default)
    elif base == {str}:
        kwargs.update(default=default)
        if f.name in CHOICES:  # the choices are the type: the help shows them in the metavar
            kwargs["choices"] = CHOICES[f.name]
        else:
            kwargs["type"] = str
    else:
        raise TypeError(f"SacConfig.{f.name}: no command-line type for {hint!r}; give it one in {__name__}")
    parser.add_argument(*options, *ALIASES.get(f.name, ()), **kwargs)


def build_parser(prog: str = PROG) -> ArgumentParser:
    """The parser of ``srlfd transfer sac``: ``--encoder`` (required), ``--config``, one flag per other field."""
    parser = ArgumentParser(
        prog=prog,
        formatter_class=HelpFormatter,
        description="Reacher: SB3 SAC on a frozen encoder's state [phi(o_{t-1}), phi(o_t)] "
        "(srlfd.transfer.sac; every flag is a field of srlfd.transfer.sac_config.SacConfig)",
    )
    parser.add_argument("--config", action=ActionConfigFile, help="a YAML file of SacConfig fields")
    parser.add_argument("--encoder", required=True, type=str, help=ENCODER_HELP)
    hints = typing.get_type_hints(SacConfig)
    docs = _docs()
    for f in dataclasses.fields(SacConfig):
        if f.name != "encoder":
            _add_field(parser, f, hints[f.name], docs.get(f.name, ""))
    return parser


def parse(argv: Sequence[str], prog: str = PROG) -> SacConfig:
    """The :class:`SacConfig` of a command line (raises :class:`~srlfd.errors.SrlfdError` on an invalid value;
    exits with the usage on an unknown flag or a malformed value, as argparse does)."""
    namespace = build_parser(prog).parse_args(list(argv))
    return SacConfig(**{f.name: namespace[f.name] for f in dataclasses.fields(SacConfig)})


def main(argv: Sequence[str]) -> int:
    """``srlfd transfer sac ARGV``: parse, train, print the final success rate."""
    cfg = parse(argv)
    from srlfd.transfer import sac  # torch, SB3: only once the flags are valid

    summary = sac.train(cfg)
    rate = summary["final_success_rate"]
    print(
        f"{summary['encoder']} on {summary['experiment']} seed {summary['seed']}: success rate {rate:.3f} after "
        f"{summary['timesteps_done']} steps ({summary['env_steps_per_s']:.1f} steps/s) -> {sac.run_dir_for(cfg)}"
    )
    return 0
