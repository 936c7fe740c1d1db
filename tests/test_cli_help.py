"""``srlfd --help`` and every ``srlfd … --help`` print their help without importing torch or Lightning (issue 17:
they start in well under a second; ``benchmarks/bench_cli.py`` measures it). The LightningCLI subcommands serve a
pre-rendered help (:mod:`srlfd.lightning_help`) that must match the real parser's."""

from __future__ import annotations

import argparse
import importlib
import json
import re
import shlex
import subprocess
import sys
from pathlib import Path

import pytest

from srlfd import cli, lightning_help

ROOT = Path(__file__).resolve().parents[1]
HEAVY = ("torch", "lightning", "stable_baselines3", "pybullet", "minari")


COMMANDS = [list(c) for c in cli.command_paths()]


def _cache_state() -> str:
    """``fresh``, ``other-install`` (rendered with other package versions: the cache is not used here) or
    ``stale`` (this install's versions, but srlfd's sources changed since it was rendered)."""
    key = json.loads(lightning_help.CACHE_FILE.read_text(encoding="utf-8"))["fingerprint"]
    now = lightning_help.fingerprint(list(key["sources"]))
    if (now["python"], now["packages"]) != (key["python"], key["packages"]):
        return "other-install"
    return "fresh" if now == key else "stale"


def test_every_subcommand_is_covered():
    names = {tuple(c) for c in COMMANDS}
    assert {
        ("fit",),
        ("transfer", "sac"),
        ("reproduce", "reacher"),
        ("zoo", "list"),
        ("oracle", "train"),
    } <= names


@pytest.mark.parametrize("command", COMMANDS, ids=lambda c: " ".join(c) or "srlfd")
def test_help_does_not_import_torch(command):
    if command and command[0] in cli.LIGHTNING_COMMANDS:
        state = _cache_state()
        if state == "other-install":
            pytest.skip(
                "srlfd/lightning_help.json was rendered with other package versions: help builds the parser"
            )
        assert state == "fresh", "srlfd/lightning_help.json is stale: run `python -m srlfd.lightning_help`"
    code = (
        "import sys, json\n"
        "from srlfd.cli import main\n"
        "try:\n"
        f"    rc = main({[*command, '--help']!r})\n"
        "except SystemExit as e:\n"
        "    rc = e.code\n"
        f"print(json.dumps({{'rc': rc, 'heavy': [m for m in {HEAVY!r} if m in sys.modules]}}))\n"
    )
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    *help_lines, last = proc.stdout.rstrip("\n").split("\n")
    result = json.loads(last)
    assert result["rc"] in (0, None), proc.stderr
    assert "usage:" in "\n".join(help_lines)
    text = " ".join(" ".join(help_lines).split())  # argparse wraps lines anywhere
    assert "(default: None)" not in text, "an option without a default says so"
    assert "%%" not in text, "a percent sign shows as itself, not escaped"
    assert not re.search(r"\(default: [^)]*\) \(default:", text), "an option states its default twice"
    assert result["heavy"] == [], f"`srlfd {' '.join(command)} --help` imported {result['heavy']}"


def test_cached_lightning_help_matches_the_real_parser():
    """The stored help is what LightningCLI prints today (regenerate with `python -m srlfd.lightning_help`)."""
    if _cache_state() == "other-install":
        pytest.skip("srlfd/lightning_help.json was rendered with other package versions: it is not used here")
    proc = subprocess.run(
        [sys.executable, "-m", "srlfd.lightning_help", "--check"], capture_output=True, text=True, timeout=600
    )
    assert proc.returncode == 0, proc.stderr[-2000:]


def test_a_stale_cache_is_never_served(tmp_path):
    cache = json.loads(lightning_help.CACHE_FILE.read_text(encoding="utf-8"))
    key = cache["fingerprint"]
    fresh = {"fingerprint": lightning_help.fingerprint(list(key["sources"])), "help": {"fit": "usage: fit\n"}}
    path = tmp_path / "help.json"
    path.write_text(json.dumps(fresh))
    assert lightning_help.cached_help("fit", path) == "usage: fit\n"
    assert lightning_help.cached_help("validate", path) is None  # not stored
    for change in (
        {"sources": {**fresh["fingerprint"]["sources"], "srlfd.lightning_cli": "0" * 16}},  # an edited source
        {"packages": {**fresh["fingerprint"]["packages"], "lightning": "0.0.1"}},  # another Lightning
        {"python": "2.7"},
    ):
        path.write_text(json.dumps({**fresh, "fingerprint": {**fresh["fingerprint"], **change}}))
        assert lightning_help.cached_help("fit", path) is None, change
    path.write_text("{not json")
    assert lightning_help.cached_help("fit", path) is None


def test_only_the_bare_help_is_served_from_the_cache(monkeypatch, capsys):
    calls = []
    monkeypatch.setattr(cli, "lightning_main", lambda argv: calls.append(list(argv)))
    monkeypatch.setattr(cli, "_cached_lightning_help", lambda command: f"cached {command}\n")
    for argv, out in ((["fit", "--help"], "cached fit\n"), (["test", "-h"], "cached test\n")):
        with pytest.raises(SystemExit) as e:  # exits as the parser it stands in for does after --help
            cli.main(argv)
        assert e.value.code == 0 and capsys.readouterr().out == out
    assert calls == []
    cli.main(["fit", "--config", "x.yaml", "--help"])
    assert calls == [["fit", "--config", "x.yaml", "--help"]]


def _undocumented(parser: argparse.ArgumentParser, path: tuple[str, ...]) -> list[str]:
    out = []
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for name, sub in action.choices.items():
                out += _undocumented(sub, (*path, name))
        elif not action.help and action.dest != "help":
            out.append(f"srlfd {' '.join(path)} {'/'.join(action.option_strings) or action.dest}")
    return out


def test_every_option_says_what_it_does():
    """Every flag and positional of the argparse commands has a help text (``--help`` lists none bare)."""
    missing = []
    for name, (module, _) in cli.COMMANDS.items():
        parser = argparse.ArgumentParser()
        importlib.import_module(module).add_arguments(parser)
        missing += _undocumented(parser, (name,))
    assert missing == []


def _documented_commands() -> list[str]:
    """Every ``srlfd …`` command the README and ``docs/`` show as code (fenced shell blocks and inline spans),
    except schematic ones (placeholders such as ``{a,b}``, ``[--flag]``, ``…``, ``<runs>`` or a capitalised word
    like ``N`` / ``NAME`` standing for a value)."""
    schematic = re.compile(r"[{}\[\]<>|…]|(?<![\w.-])[A-Z][A-Z_]*(?![\w.-])")
    found: list[str] = []
    for path in [ROOT / "README.md", *sorted((ROOT / "docs").rglob("*.md"))]:
        text = path.read_text(encoding="utf-8")
        for block in re.findall(r"```(?:bash|sh|console)?\n(.*?)```", text, re.S):
            found += [line.split(" #")[0].strip() for line in block.replace("\\\n", " ").splitlines()]
        found += re.findall(r"`(srlfd [^`]+)`", text.replace("\n", " "))
    return sorted({c for c in found if c.startswith("srlfd ") and not schematic.search(c)})


DOCUMENTED = _documented_commands()


def test_the_docs_show_commands_to_check():
    assert len(DOCUMENTED) > 30 and any("--sac-args" in c for c in DOCUMENTED)


@pytest.mark.parametrize("command", DOCUMENTED)
def test_every_documented_command_parses(command):
    """What a reader copies from the README or the notes is accepted by the command's parser (parsed only,
    nothing runs; a bare command name, as prose mentions one, has nothing to parse). Bug: `srlfd reproduce
    reacher … --sac-args "--normalize-state"`, as the README showed it, was refused ("expected one argument")."""
    from srlfd._subcommands import own_parser
    from srlfd.transfer import sac_cli

    words = shlex.split(command)[1:]
    if words[0].startswith("-"):
        parser: argparse.ArgumentParser = cli._top_parser()
    else:
        name, rest = words[0], words[1:]
        if name in cli.LIGHTNING_COMMANDS:
            return  # LightningCLI's own parser: the configs' tests parse those
        assert name in cli.COMMANDS, f"{command!r}: no such command"
        if max(len(p) for p in COMMANDS if tuple(words[: len(p)]) == tuple(p)) == len(words):
            return  # a bare command name
        owner = own_parser(importlib.import_module(cli.COMMANDS[name][0]), rest)
        assert owner in (None, sac_cli), f"{command!r}: a parser this test does not know"
        if owner is sac_cli:
            # a flag the prose shows alone still needs the required --encoder; a --config file is the reader's
            words = [w for w in rest[1:] if w != "--print_config"]
            if "--config" in words:
                del words[words.index("--config") : words.index("--config") + 2]
            words = words if "--encoder" in words else ["--encoder", "srlfd-reacher-s16", *words]
            sac_cli.parse(words)
            return
        parser, words = cli.command_parser(name), rest
    try:
        parser.parse_args(words)
    except SystemExit as e:  # --help exits 0; anything else is the parser refusing the command
        assert e.code == 0, f"{command!r} is refused by its parser"
