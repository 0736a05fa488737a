"""The packages depend one way: sim <- design <- optimize <- reports, the CLI on top.

Every import between them is relative or ``gainbench.``-qualified; the test resolves both to
the sub-package they name. Module by module, no import (function-level ones included) closes a
cycle, and no module imports another's private ``_name``.
"""
from __future__ import annotations

import ast
import collections
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
ORDER = ["sim", "design", "optimize", "reports", "gainbench"]
SUBPACKAGES = set(ORDER[:-1])


def _imports(path: Path, package: str) -> tuple[set[str], set[str]]:
    """(project sub-packages imported, third-party top-level modules imported) by one file."""
    tree = ast.parse(path.read_text())
    project, other = set(), set()

    def project_name(parts: list[str]) -> str:
        return parts[0] if parts and parts[0] in SUBPACKAGES else "gainbench"

    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for alias in node.names:
                parts = alias.name.split(".")
                if parts[0] == "gainbench":
                    project.add(project_name(parts[1:]))
                else:
                    other.add(parts[0])
        elif isinstance(node, ast.ImportFrom):
            module = (node.module or "").split(".") if node.module else []
            if node.level == 0:
                if module[0] == "gainbench":
                    names = module[1:] or [a.name for a in node.names]
                    project |= {project_name([n]) if not module[1:] else project_name(module[1:]) for n in names}
                else:
                    other.add(module[0])
            else:
                # level 1 inside a sub-package is that sub-package; level 2 is gainbench itself
                inside = package if package != "gainbench" else None
                if node.level == 1 and inside is not None:
                    project.add(inside)
                else:
                    names = module or [a.name for a in node.names]
                    project.add(project_name(names[:1]))
    return project, other


@pytest.mark.parametrize("package", ORDER)
def test_imports_point_down_only(package):
    allowed = set(ORDER[: ORDER.index(package) + 1])
    files = sorted((ROOT / package).glob("*.py"))
    assert files, f"{package} has no modules"
    for path in files:
        project, _ = _imports(path, package)
        bad = project - allowed
        if package == "gainbench" and path.name == "__init__.py":
            continue  # the public API re-exports from every layer
        assert not bad, f"{path.relative_to(ROOT)} imports {sorted(bad)}"


@pytest.mark.parametrize("package", ORDER[:-1])
def test_no_bare_top_level_imports_of_our_folders(package):
    """`import sim` or `from design.x import` would only work with the repository on sys.path."""
    for path in sorted((ROOT / package).glob("*.py")):
        _, other = _imports(path, package)
        assert not (other & SUBPACKAGES), f"{path.relative_to(ROOT)} imports {sorted(other & SUBPACKAGES)} bare"


def test_sim_needs_only_numpy_casadi_and_scipy():
    allowed = set(sys.stdlib_module_names) | {"__future__", "pydantic"}  # pydantic declares the files
    for path in (ROOT / "sim").glob("*.py"):
        _, third_party = _imports(path, "sim")
        third_party -= allowed
        assert third_party <= {"numpy", "casadi", "scipy"}, f"{path.name}: {third_party}"


# -- the module graph: no cycles, no private names taken from another module ---------------------

FOLDERS = {"gainbench": "gainbench", "sim": "gainbench.sim", "design": "gainbench.design",
           "optimize": "gainbench.optimize", "reports": "gainbench.reports"}


def _modules() -> dict[str, Path]:
    """Every module of the project by its dotted name (a package by its ``__init__``)."""
    out = {}
    for folder, package in FOLDERS.items():
        for path in sorted((ROOT / folder).glob("*.py")):
            out[package if path.stem == "__init__" else f"{package}.{path.stem}"] = path
    return out


MODULES = _modules()


def _package_of(module: str) -> str:
    """The package a module's relative imports start from."""
    return module if MODULES[module].stem == "__init__" else module.rsplit(".", 1)[0]


def _project_imports(module: str) -> list[tuple[str, list[str], int]]:
    """Every import of a project module by ``module``, at any depth of the file (function-level
    imports included): (the module imported from, the names imported, the line)."""
    tree = ast.parse(MODULES[module].read_text())
    found = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for alias in node.names:
                if alias.name.split(".")[0] == "gainbench":
                    found.append((alias.name, [], node.lineno))
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = _package_of(module).split(".")
                base = base[:len(base) - (node.level - 1)]
                source = ".".join(base + ([node.module] if node.module else []))
            else:
                source = node.module or ""
            if source.split(".")[0] == "gainbench":
                found.append((source, [a.name for a in node.names], node.lineno))
    return found


def _resolve(name: str) -> str | None:
    """The project module ``name`` is, or the deepest one it lies in (None: not ours)."""
    parts = name.split(".")
    while parts:
        candidate = ".".join(parts)
        if candidate in MODULES:
            return candidate
        parts.pop()
    return None


def _graph() -> dict[str, dict[str, int]]:
    """module -> {module it imports: the first line importing it}."""
    graph: dict[str, dict[str, int]] = {}
    for module in MODULES:
        edges = graph.setdefault(module, {})
        for source, names, line in _project_imports(module):
            targets = [_resolve(source)]
            targets += [f"{source}.{n}" for n in names if f"{source}.{n}" in MODULES]  # from pkg import module
            for target in targets:
                if target is not None and target != module:
                    edges.setdefault(target, line)
    return graph


def _cycles(graph: dict[str, dict[str, int]]) -> list[list[str]]:
    """One cycle through each strongly connected component of more than one module (Tarjan)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    components: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in graph.get(v, {}):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                component.append(w)
                if w == v:
                    break
            if len(component) > 1:
                components.append(component)

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return [_cycle_through(graph, component) for component in components]


def _cycle_through(graph: dict[str, dict[str, int]], component: list[str]) -> list[str]:
    """A shortest cycle from the first module of a strongly connected component back to it."""
    inside, start = set(component), min(component)
    parent: dict[str, str] = {}
    queue = collections.deque([start])
    while queue:
        v = queue.popleft()
        for w in sorted(graph[v]):
            if w == start:
                path = [v]
                while path[-1] != start:
                    path.append(parent[path[-1]])
                return path[::-1] + [start]
            if w in inside and w not in parent:
                parent[w] = v
                queue.append(w)
    raise AssertionError(f"no cycle through {component}")  # a strongly connected component always has one


def test_the_graph_sees_relative_function_level_and_package_imports():
    """The graph the cycle test walks: a relative import, a function-level one and a package's
    submodule are all edges (else a cycle through them would pass unseen)."""
    graph = _graph()
    assert "gainbench.sim.errors" in graph["gainbench.sim.compile"]  # from .errors import ...
    assert "gainbench.design.certificate" in graph["gainbench.cli"]  # inside a function
    assert not _cycles({"a": {"b": 1}, "b": {"c": 1}, "c": {}})
    assert _cycles({"a": {"b": 1}, "b": {"c": 1}, "c": {"a": 1}}) == [["a", "b", "c", "a"]]
    assert _cycles({"a": {"b": 1, "d": 1}, "b": {"a": 1}, "d": {"e": 1}, "e": {"d": 1}}) == [["d", "e", "d"],
                                                                                          ["a", "b", "a"]]


def test_no_import_cycles():
    """No module imports, at any depth, one that imports it back (function-level imports count:
    a late import that dodges a cycle is still one)."""
    graph = _graph()
    found = _cycles(graph)
    described = [" -> ".join(f"{a} (line {graph[a][b]})" for a, b in zip(cycle, cycle[1:])) + f" -> {cycle[-1]}"
                 for cycle in found]
    assert not found, "import cycles:\n" + "\n".join(described)


def test_no_module_takes_another_modules_private_names():
    """``from x import _name`` of a project module x: a private name is its module's own."""
    bad = []
    for module, path in MODULES.items():
        for source, names, line in _project_imports(module):
            if _resolve(source) is None:
                continue
            private = [n for n in names if n.startswith("_") and not (n.startswith("__") and n.endswith("__"))]
            if private:
                bad.append(f"{path.relative_to(ROOT)}:{line} imports {', '.join(private)} from {source}")
    assert not bad, "\n".join(bad)
