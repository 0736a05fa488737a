"""The packages depend one way: sim <- design <- optimize <- reports, the CLI on top."""
from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
ORDER = ["sim", "design", "optimize", "reports", "gainbench"]
PROJECT = set(ORDER)


def _imports(path: Path) -> set[str]:
    tree = ast.parse(path.read_text())
    found = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            found |= {a.name.split(".")[0] for a in node.names}
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            found.add(node.module.split(".")[0])
    return found


@pytest.mark.parametrize("package", ORDER)
def test_imports_point_down_only(package):
    allowed = set(ORDER[: ORDER.index(package) + 1])
    files = sorted((ROOT / package).glob("*.py"))
    assert files, f"{package} has no modules"
    for path in files:
        bad = (_imports(path) & PROJECT) - allowed
        assert not bad, f"{path.relative_to(ROOT)} imports {sorted(bad)}"


def test_sim_needs_only_numpy_casadi_and_scipy():
    for path in (ROOT / "sim").glob("*.py"):
        third_party = _imports(path) - PROJECT - {"__future__", "abc", "ast", "dataclasses", "functools", "hashlib",
                                                  "math", "os", "shutil", "subprocess", "tempfile", "time", "typing",
                                                  "warnings", "pathlib"}
        assert third_party <= {"numpy", "casadi", "scipy"}, f"{path.name}: {third_party}"
