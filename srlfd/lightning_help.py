"""The ``--help`` of ``srlfd fit | validate | test | predict``, pre-rendered from the real LightningCLI parser.

Building the LightningCLI parser imports torch and Lightning and introspects the Trainer (5-13 s), which is too slow
for ``srlfd fit --help``. ``lightning_help.json`` (beside this module) holds the help text of each subcommand as
:class:`srlfd.lightning_cli.SrlfdCLI` prints it, rendered :data:`WIDTH` columns wide, with the fingerprint of what
produced it: the Python version, the versions of the packages the parser is built from (:data:`PACKAGES`) and a
hash of every srlfd source file imported while rendering. :func:`cached_help` returns the stored text only when
the fingerprint of the running install matches; otherwise ``srlfd fit --help`` builds the real parser as before,
so a stale cache is never shown. Only the bare ``srlfd <subcommand> --help`` (or ``-h``) is served from the
cache; any other argument (``--config``, ``--model.help``…) goes to LightningCLI.

Regenerate after changing the CLI (a test fails until then)::

    python -m srlfd.lightning_help           # rewrite srlfd/lightning_help.json
    python -m srlfd.lightning_help --check   # exit 1 if it is out of date
"""

from __future__ import annotations

import argparse
import contextlib
import hashlib
import importlib.metadata
import importlib.util
import io
import json
import os
import sys
from pathlib import Path
from typing import Any

CACHE_FILE = Path(__file__).with_name("lightning_help.json")
COMMANDS = ("fit", "validate", "test", "predict")
#: columns of the rendered help (argparse reads them from $COLUMNS)
WIDTH = 100
#: distributions whose code or docstrings make up the help text (each imports under the same name)
PACKAGES = ("lightning", "jsonargparse", "docstring_parser", "torch")


def _source_hash(module: str) -> str | None:
    """sha256 (16 hex digits) of a module's source file; ``None`` if it cannot be found. Imports only its parents
    (``srlfd``, ``srlfd.models``…), which are import-light."""
    try:
        spec = importlib.util.find_spec(module)
    except (ImportError, ValueError):
        return None
    if spec is None or spec.origin is None or not os.path.isfile(spec.origin):
        return None
    return hashlib.sha256(Path(spec.origin).read_bytes()).hexdigest()[:16]


def _version(dist: str) -> str | None:
    try:
        return importlib.metadata.version(dist)
    except importlib.metadata.PackageNotFoundError:
        return None


def fingerprint(modules: list[str]) -> dict[str, Any]:
    """What the help text depends on: the Python version, :data:`PACKAGES`' versions, ``modules``' sources."""
    return {
        "python": f"{sys.version_info.major}.{sys.version_info.minor}",
        "packages": {d: _version(d) for d in PACKAGES},
        "sources": {m: _source_hash(m) for m in sorted(modules)},
    }


def cached_help(command: str, path: Path = CACHE_FILE) -> str | None:
    """The stored help of ``command`` if it was rendered by this very install, else ``None``."""
    try:
        cache = json.loads(path.read_text(encoding="utf-8"))
        key = cache["fingerprint"]
        text = cache["help"][command]
    except (OSError, ValueError, KeyError, TypeError):
        return None
    if not isinstance(text, str) or fingerprint(list(key.get("sources", {}))) != key:
        return None
    if not all(
        _importable(m) for m in PACKAGES
    ):  # installed but unusable: let the real CLI say what to install
        return None
    return text


def _importable(module: str) -> bool:
    """Whether the top-level ``module`` can be imported, without importing it."""
    try:
        return importlib.util.find_spec(module) is not None
    except (ImportError, ValueError):
        return False


def render(commands: tuple[str, ...] = COMMANDS) -> dict[str, Any]:
    """Build the real LightningCLI parser for each command and capture its ``--help``; returns the cache's content
    (``{"fingerprint": …, "help": {command: text}}``). Run it in a fresh process (``python -m``), so the srlfd
    modules it records are the ones the parser needs."""
    from srlfd.lightning_cli import SrlfdCLI

    old_columns, old_argv = os.environ.get("COLUMNS"), sys.argv
    os.environ["COLUMNS"] = str(WIDTH)
    texts: dict[str, str] = {}
    try:
        for command in commands:
            sys.argv = ["srlfd"]  # the parser's prog, as the `srlfd` entry point shows it
            out = io.StringIO()
            with contextlib.redirect_stdout(out), contextlib.suppress(SystemExit):
                SrlfdCLI(args=[command, "--help"])
            texts[command] = out.getvalue()
    finally:
        sys.argv = old_argv
        if old_columns is None:
            del os.environ["COLUMNS"]
        else:
            os.environ["COLUMNS"] = old_columns
    modules = [m for m in sys.modules if m == "srlfd" or m.startswith("srlfd.")]
    return {"fingerprint": fingerprint(modules), "help": texts}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m srlfd.lightning_help", description=__doc__.split("\n")[0]
    )
    parser.add_argument("--check", action="store_true", help="exit 1 if the stored help is out of date")
    args = parser.parse_args(argv)
    fresh = render()
    text = json.dumps(fresh, indent=1, ensure_ascii=False, sort_keys=True) + "\n"
    if args.check:
        stored = CACHE_FILE.read_text(encoding="utf-8") if CACHE_FILE.is_file() else ""
        if stored != text:
            print(f"{CACHE_FILE} is out of date: run `python -m srlfd.lightning_help`", file=sys.stderr)
            return 1
        return 0
    CACHE_FILE.write_text(text, encoding="utf-8")
    print(f"wrote {CACHE_FILE} ({', '.join(fresh['help'])})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
