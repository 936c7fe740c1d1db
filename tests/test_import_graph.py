"""The layers point one way: no import cycle among ``srlfd.*`` modules, and the library layers (transfer, envs,
models, datamodules) never import the orchestration above them (``srlfd.reproduce``).

Read from the source with :mod:`ast` (nothing is imported): a module-level import is an edge of the import-time
graph (imports under ``if TYPE_CHECKING:`` are not: they never run); for the layering rule every import counts,
function-level ones included.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
# package folder -> the name it installs as (pyproject.toml [tool.setuptools] package-dir)
PACKAGES = {
    "srlfd": "srlfd",
    "models": "srlfd.models",
    "datamodules": "srlfd.datamodules",
    "configs": "srlfd.configs",
}
LIBRARY = ("srlfd.transfer", "srlfd.envs", "srlfd.models", "srlfd.datamodules")


def _modules() -> dict[str, Path]:
    out: dict[str, Path] = {}
    for folder, package in PACKAGES.items():
        for path in sorted((ROOT / folder).rglob("*.py")):
            parts = list(path.relative_to(ROOT / folder).with_suffix("").parts)
            if parts[-1] == "__init__":
                parts = parts[:-1]
            out[".".join([package, *parts])] = path
    return out


MODULES = _modules()


def _is_type_checking(node: ast.If) -> bool:
    test = node.test
    return (isinstance(test, ast.Name) and test.id == "TYPE_CHECKING") or (
        isinstance(test, ast.Attribute) and test.attr == "TYPE_CHECKING"
    )


def _targets(node: ast.Import | ast.ImportFrom, module: str, is_package: bool) -> set[str]:
    """The srlfd modules an import statement loads (``from srlfd.x import y`` is ``srlfd.x.y`` if y is one)."""
    if isinstance(node, ast.Import):
        names = [a.name for a in node.names]
    else:
        base = node.module or ""
        if node.level:  # relative import
            anchor = module.split(".") if is_package else module.split(".")[:-1]
            anchor = anchor[: len(anchor) - (node.level - 1)]
            base = ".".join([*anchor, *([base] if base else [])])
        names = [f"{base}.{a.name}" if f"{base}.{a.name}" in MODULES else base for a in node.names]
    out = set()
    for name in names:
        while name and name not in MODULES:  # `import srlfd.models.base as b`, a name inside a module
            name = name.rpartition(".")[0]
        if name.startswith("srlfd"):
            out.add(name)
    return out


def _imports(module: str, path: Path, top_level_only: bool) -> set[str]:
    tree = ast.parse(path.read_text(), str(path))
    is_package = path.name == "__init__.py"
    found: set[str] = set()

    def visit(nodes: list[ast.stmt]) -> None:
        for node in nodes:
            if isinstance(node, (ast.Import, ast.ImportFrom)):
                found.update(_targets(node, module, is_package))
            elif isinstance(node, ast.If):
                if not _is_type_checking(node):
                    visit(node.body)
                visit(node.orelse)
            elif isinstance(node, ast.Try):
                for block in (node.body, node.orelse, node.finalbody, *(h.body for h in node.handlers)):
                    visit(block)
            elif isinstance(node, (ast.With,)):
                visit(node.body)
            elif not top_level_only:
                visit([n for n in ast.iter_child_nodes(node) if isinstance(n, ast.stmt)])

    visit(tree.body)
    # a package importing its own submodules (or a submodule its parent package) is not a cycle to report
    return {
        m for m in found if m != module and not module.startswith(m + ".") and not m.startswith(module + ".")
    }


def test_modules_found():
    assert {"srlfd", "srlfd.models.base", "srlfd.models.registry", "srlfd.reproduce.ballistic"} <= set(
        MODULES
    )


def test_no_import_cycle_among_srlfd_modules():
    graph = {m: _imports(m, p, top_level_only=True) for m, p in MODULES.items()}
    state: dict[str, int] = {}  # 1: on the current path, 2: done
    stack: list[str] = []

    def dfs(m: str) -> list[str] | None:
        state[m] = 1
        stack.append(m)
        for n in sorted(graph.get(m, ())):
            if state.get(n) == 1:
                return [*stack[stack.index(n) :], n]
            if n not in state:
                cycle = dfs(n)
                if cycle:
                    return cycle
        stack.pop()
        state[m] = 2
        return None

    for m in sorted(graph):
        if m not in state:
            cycle = dfs(m)
            assert cycle is None, "import cycle: " + " -> ".join(cycle)


@pytest.mark.parametrize("layer", LIBRARY)
def test_library_layers_never_import_the_reproductions(layer):
    bad = {
        m: sorted(t for t in _imports(m, p, top_level_only=False) if t.startswith("srlfd.reproduce"))
        for m, p in MODULES.items()
        if m == layer or m.startswith(layer + ".")
    }
    bad = {m: t for m, t in bad.items() if t}
    assert not bad, f"{layer} imports the orchestration layer above it: {bad}"


def test_no_product_file_mentions_design_md():
    """The facts the docstrings cite live in docs/ (e.g. docs/notes/environment.md), not in an absent DESIGN.md."""
    offenders = [str(p.relative_to(ROOT)) for p in MODULES.values() if "DESIGN.md" in p.read_text()]
    assert not offenders
