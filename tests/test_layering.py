"""The packages depend one way: sim <- design <- optimize <- reports, the CLI on top.

Every import between them is relative or ``gainbench.``-qualified; the test resolves both to
the sub-package they name.
"""
from __future__ import annotations

import ast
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
