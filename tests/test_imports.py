"""Imports flow one way: core <- the command line <- Blender's command-line entry, with no
cycles. Read from the source (every import statement, function-level ones included), so
a lazy import cannot hide a cycle."""

from __future__ import annotations

import ast

import pytest
from testkit import REPO

PACKAGE = REPO / "posecontrol"


def _module_name(path) -> str:
    parts = list(path.relative_to(REPO).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


MODULES = {_module_name(p): p for p in sorted(PACKAGE.rglob("*.py"))}


def _resolve(module: str, node: ast.ImportFrom | ast.Import) -> list[str]:
    """The posecontrol modules an import statement in ``module`` loads."""
    if isinstance(node, ast.Import):
        return [a.name for a in node.names if a.name.split(".")[0] == "posecontrol"]
    if node.level:
        package = module.split(".")
        if MODULES[module].name != "__init__.py":
            package = package[:-1]
        base = package[:len(package) - node.level + 1]
        target = ".".join(base + ([node.module] if node.module else []))
    else:
        target = node.module or ""
    if target.split(".")[0] != "posecontrol":
        return []
    found = []
    for alias in node.names:  # `from . import bake` loads the module posecontrol.<...>.bake
        sub = f"{target}.{alias.name}"
        found.append(sub if sub in MODULES else target)
    return found


def _graph() -> dict[str, set[str]]:
    graph = {}
    for name, path in MODULES.items():
        tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
        graph[name] = {t for node in ast.walk(tree) if isinstance(node, ast.Import | ast.ImportFrom)
                       for t in _resolve(name, node) if t != name}
    return graph


GRAPH = _graph()


def test_the_graph_reads_real_imports():
    """The check sees what it should: a known edge of each kind is there."""
    assert "posecontrol.core.synthesis" in GRAPH["posecontrol.core.blend"]
    assert "posecontrol.cli" in GRAPH["posecontrol.blender.cli"]
    assert "posecontrol.blender.bake" in GRAPH["posecontrol.blender.synthesis"]


@pytest.mark.parametrize("name", sorted(n for n in MODULES if n.startswith("posecontrol.core")))
def test_core_imports_only_core(name):
    outside = {t for t in GRAPH[name] if not t.startswith("posecontrol.core")}
    assert not outside, f"{name} imports {sorted(outside)}"


def _is_command_line(name: str) -> bool:
    return name == "posecontrol.cli" or name.startswith("posecontrol.cli.")


COMMAND_LINE = sorted(n for n in MODULES if _is_command_line(n))


def test_the_command_line_is_a_package_of_modules():
    assert {"posecontrol.cli", "posecontrol.cli.flags", "posecontrol.cli.results"} <= set(
        COMMAND_LINE)


@pytest.mark.parametrize("name", COMMAND_LINE)
def test_command_line_imports_no_blender_module(name):
    blender = {t for t in GRAPH[name] if t.startswith("posecontrol.blender")}
    assert not blender, f"{name} imports {sorted(blender)}"


def test_only_blenders_command_line_entry_imports_the_command_line():
    importers = {n for n, targets in GRAPH.items()
                 if not _is_command_line(n) and any(map(_is_command_line, targets))}
    assert importers <= {"posecontrol.__main__", "posecontrol.blender.cli"}, importers


def test_no_import_cycles():
    done, path, cycles = set(), [], []

    def visit(name):
        if name in path:
            cycles.append(path[path.index(name):] + [name])
            return
        if name in done:
            return
        path.append(name)
        for target in sorted(GRAPH.get(name, ())):
            visit(target)
        path.pop()
        done.add(name)

    for name in sorted(GRAPH):
        visit(name)
    assert not cycles, "import cycles: " + "; ".join(" -> ".join(c) for c in cycles)
