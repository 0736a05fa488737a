"""Every module shows its public surface: a literal ``__all__`` of names it binds (none of them
numpy, casadi or scipy), a docstring on everything it lists, and numpydoc ``Parameters`` and
``Returns`` sections on the functions it lists; each sub-package says what it exports.

Read with ``ast`` only: nothing is imported, so a module that fails to import still gets checked.
"""
from __future__ import annotations

import ast
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ["sim", "design", "optimize", "reports", "gainbench"]
SUBPACKAGES = PACKAGES[:-1]
NUMERIC = {"numpy", "casadi", "scipy"}
NUMERIC_ALIASES = {"np", "ca", "sp", "scipy", "numpy", "casadi"}

# Modules being restructured on other branches of issue 18 while this test was written: their cases
# xfail (not strict) until those branches are merged, then this set must be emptied.
PENDING: set[str] = set()

MODULES = sorted(path.relative_to(ROOT).as_posix() for package in PACKAGES for path in (ROOT / package).glob("*.py"))


def _cases(names):
    return [pytest.param(name, id=name,
                         marks=[pytest.mark.xfail(reason="restructured on another branch", strict=False)]
                         if name in PENDING else [])
            for name in names]


# --- reading a module ------------------------------------------------------------------------

def _tree(module: str) -> ast.Module:
    return ast.parse((ROOT / module).read_text(), filename=module)


def _top_statements(body):
    """The module-level statements, looking inside ``if``/``try``/``with``/``for`` blocks (not defs)."""
    for node in body:
        yield node
        if isinstance(node, (ast.If, ast.For, ast.While, ast.With)):
            yield from _top_statements(node.body)
            yield from _top_statements(getattr(node, "orelse", []))
        elif isinstance(node, ast.Try) or type(node).__name__ == "TryStar":
            yield from _top_statements(node.body)
            for handler in node.handlers:
                yield from _top_statements(handler.body)
            yield from _top_statements(node.orelse)
            yield from _top_statements(node.finalbody)


def _target_names(target):
    if isinstance(target, ast.Name):
        yield target.id
    elif isinstance(target, (ast.Tuple, ast.List)):
        for element in target.elts:
            yield from _target_names(element)
    elif isinstance(target, ast.Starred):
        yield from _target_names(target.value)


class Bindings:
    """What a module's top level binds: definitions (name -> node) and imports (name -> origin)."""

    def __init__(self, tree: ast.Module):
        self.defined: dict[str, ast.AST] = {}
        self.imported: dict[str, str] = {}  # name -> top-level package it comes from ("." if relative)
        self.assigned: dict[str, ast.AST] = {}  # name -> the value assigned (the last one)
        for node in _top_statements(tree.body):
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)):
                self.defined[node.name] = node
            elif isinstance(node, ast.Assign):
                for target in node.targets:
                    for name in _target_names(target):
                        self.defined[name] = node
                        self.assigned[name] = node.value
            elif isinstance(node, (ast.AnnAssign, ast.AugAssign)):
                for name in _target_names(node.target):
                    self.defined[name] = node
                    if getattr(node, "value", None) is not None:
                        self.assigned[name] = node.value
            elif isinstance(node, ast.For):
                for name in _target_names(node.target):
                    self.defined[name] = node
            elif isinstance(node, ast.With):
                for item in node.items:
                    if item.optional_vars is not None:
                        for name in _target_names(item.optional_vars):
                            self.defined[name] = node
            elif isinstance(node, ast.Import):
                for alias in node.names:
                    self.imported[alias.asname or alias.name.split(".")[0]] = alias.name.split(".")[0]
            elif isinstance(node, ast.ImportFrom):
                origin = "." if node.level else (node.module or "").split(".")[0]
                for alias in node.names:
                    self.imported[alias.asname or alias.name] = origin

    def lazy(self) -> dict[str, str]:
        """Names a module-level ``__getattr__`` serves from a literal ``{name: "module", ...}`` table."""
        if "__getattr__" not in self.defined:
            return {}
        served = {}
        for value in self.assigned.values():
            if isinstance(value, ast.Dict) and value.keys and all(
                    isinstance(k, ast.Constant) and isinstance(k.value, str)
                    and isinstance(v, ast.Constant) and isinstance(v.value, str)
                    for k, v in zip(value.keys, value.values)):
                served |= {k.value: v.value for k, v in zip(value.keys, value.values)}
        return served


def _all(tree: ast.Module) -> list[str] | None:
    """The literal ``__all__`` of a module, or None if it has none or it is not a literal."""
    found = None
    for node in _top_statements(tree.body):
        targets = node.targets if isinstance(node, ast.Assign) else [node.target] if isinstance(node, ast.AnnAssign) else []
        if any(isinstance(t, ast.Name) and t.id == "__all__" for t in targets):
            value = node.value
            if not isinstance(value, (ast.List, ast.Tuple)) or not all(
                    isinstance(e, ast.Constant) and isinstance(e.value, str) for e in value.elts):
                return None
            found = [e.value for e in value.elts]
        elif isinstance(node, ast.AugAssign) and isinstance(node.target, ast.Name) and node.target.id == "__all__":
            return None  # built up, not a literal
    return found


# --- reading a numpydoc docstring ------------------------------------------------------------

def _sections(doc: str) -> dict[str, list[str]]:
    """Section title -> its lines, for the numpydoc sections (a title underlined with dashes)."""
    lines = doc.splitlines()
    starts = [i for i in range(len(lines) - 1)
              if lines[i].strip() and re.fullmatch(r"\s*-{3,}\s*", lines[i + 1])
              and len(lines[i + 1].strip()) >= len(lines[i].strip())]
    sections = {}
    for k, start in enumerate(starts):
        end = starts[k + 1] if k + 1 < len(starts) else len(lines)
        sections[lines[start].strip()] = lines[start + 2:end]
    return sections


def _documented_parameters(lines: list[str]) -> set[str]:
    """The names a ``Parameters`` section documents (``a, b : float`` documents a and b)."""
    entries = [line for line in lines if line.strip()]
    if not entries:
        return set()
    indent = min(len(line) - len(line.lstrip()) for line in entries)
    names = set()
    for line in entries:
        if len(line) - len(line.lstrip()) == indent:
            head = line.strip().split(" :")[0].split(":")[0]
            names |= {part.strip().lstrip("*") for part in head.split(",") if part.strip()}
    return names


def _returns_value(function: ast.FunctionDef | ast.AsyncFunctionDef) -> bool:
    """Whether the function returns something other than None (by annotation, else by its body)."""
    annotation = function.returns
    if annotation is not None:
        if isinstance(annotation, ast.Constant) and annotation.value in (None, "None"):
            return False
        if isinstance(annotation, ast.Name) and annotation.id in ("NoReturn", "Never"):
            return False
        return True

    def walk(node):
        for child in ast.iter_child_nodes(node):
            if isinstance(child, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef, ast.Lambda)):
                continue
            yield child
            yield from walk(child)

    return any(isinstance(n, (ast.Yield, ast.YieldFrom)) or (isinstance(n, ast.Return) and n.value is not None)
               for n in walk(function))


def _parameters(function: ast.FunctionDef | ast.AsyncFunctionDef) -> list[str]:
    args = function.args
    names = [a.arg for a in [*args.posonlyargs, *args.args, *args.kwonlyargs]]
    return [name for name in names if name not in ("self", "cls")]


def docstring_problems(function: ast.FunctionDef | ast.AsyncFunctionDef) -> list[str]:
    """What a public function's docstring lacks, as sentences (empty when it is complete)."""
    doc = ast.get_docstring(function)
    if not doc:
        return [f"{function.name} has no docstring"]
    sections = _sections(doc)
    problems = []
    wanted = _parameters(function)
    if wanted:
        if "Parameters" not in sections:
            problems.append(f"{function.name} has no Parameters section")
        else:
            missing = [name for name in wanted if name not in _documented_parameters(sections["Parameters"])]
            if missing:
                problems.append(f"{function.name}: Parameters does not name {missing}")
    if _returns_value(function) and not any(
            any(line.strip() for line in sections.get(title, [])) for title in ("Returns", "Yields")):
        problems.append(f"{function.name} has no Returns section")
    return problems


# --- the checks -------------------------------------------------------------------------------

@pytest.mark.parametrize("module", _cases(MODULES))
def test_module_has_a_docstring(module):
    assert ast.get_docstring(_tree(module)), f"{module} has no module docstring"


@pytest.mark.parametrize("module", _cases(MODULES))
def test_all_is_a_literal_of_names_the_module_binds(module):
    tree = _tree(module)
    names = _all(tree)
    assert names is not None, f"{module} has no literal __all__ (a list or tuple of strings)"
    assert len(names) == len(set(names)), f"{module}: __all__ repeats {sorted({n for n in names if names.count(n) > 1})}"
    bindings = Bindings(tree)
    unbound = [name for name in names
               if name not in bindings.defined and name not in bindings.imported and name not in bindings.lazy()]
    assert not unbound, f"{module}: __all__ lists {unbound}, which the module neither defines nor imports"


@pytest.mark.parametrize("module", _cases(MODULES))
def test_all_lists_every_public_function_and_class(module):
    """A function or class without a leading underscore is public, so ``__all__`` lists it."""
    tree = _tree(module)
    names = set(_all(tree) or [])
    unlisted = [node.name for node in tree.body
                if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef))
                and not node.name.startswith("_") and node.name not in names]
    assert not unlisted, f"{module}: public but not in __all__: {unlisted}"


@pytest.mark.parametrize("module", _cases(MODULES))
def test_all_reexports_nothing_numeric(module):
    tree = _tree(module)
    names = _all(tree) or []
    bindings = Bindings(tree)
    numeric = [name for name in names
               if name in NUMERIC_ALIASES or bindings.imported.get(name) in NUMERIC]
    assert not numeric, f"{module}: __all__ re-exports {numeric} from numpy/casadi/scipy"


@pytest.mark.parametrize("module", _cases(MODULES))
def test_listed_functions_and_classes_are_documented(module):
    tree = _tree(module)
    bindings = Bindings(tree)
    problems = []
    for name in _all(tree) or []:
        node = bindings.defined.get(name)
        if isinstance(node, ast.ClassDef):
            if not ast.get_docstring(node):
                problems.append(f"class {name} has no docstring")
        elif isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)) and not name.startswith("_"):
            problems += docstring_problems(node)
    assert not problems, f"{module}:\n  " + "\n  ".join(problems)


@pytest.mark.parametrize("package", SUBPACKAGES)
def test_subpackage_says_what_it_exports(package):
    """The ``__init__`` docstring names every module of the sub-package, and ``__all__`` is literal."""
    tree = _tree(f"{package}/__init__.py")
    doc = ast.get_docstring(tree)
    assert doc, f"{package}/__init__.py has no docstring"
    assert _all(tree) is not None, f"{package}/__init__.py has no literal __all__"
    modules = sorted(p.stem for p in (ROOT / package).glob("*.py") if not p.stem.startswith("_"))
    unnamed = [m for m in modules if not re.search(rf"\b{m}\b", doc)]
    assert not unnamed, f"{package}/__init__.py's docstring does not name its modules {unnamed}"


def test_the_public_api_is_listed_and_found():
    """``gainbench/__init__.py`` lists every name it offers in its docstring, and each lazily served
    name is bound by the module the table points to."""
    tree = _tree("gainbench/__init__.py")
    doc = ast.get_docstring(tree) or ""
    names = _all(tree) or []
    assert names, "gainbench/__init__.py has no literal __all__"
    unlisted = [n for n in names if not n.startswith("__") and f"``{n}``" not in doc]
    assert not unlisted, f"the gainbench docstring does not list {unlisted}"
    lazy = Bindings(tree).lazy()
    assert lazy, "gainbench/__init__.py serves no names lazily"
    assert not set(lazy) - set(names), f"served but not in __all__: {sorted(set(lazy) - set(names))}"
    for name, target in lazy.items():
        parts = target.split(".")
        assert parts[0] == "gainbench", f"{name} is served from {target}, outside the package"
        path = ROOT.joinpath(*parts[1:]).with_suffix(".py")
        assert path.is_file(), f"{name} is served from {target}, which has no file {path.relative_to(ROOT)}"
        bindings = Bindings(ast.parse(path.read_text()))
        assert name in bindings.defined or name in bindings.imported, f"{target} does not bind {name}"


# --- the checks can fail ----------------------------------------------------------------------

def test_the_docstring_check_finds_what_is_missing():
    source = '''
def good(a: int, b: float, *rest, flag: bool = False) -> float:
    """Add.

    Parameters
    ----------
    a, b : number
        Terms.
    flag : bool
        Ignored.

    Returns
    -------
    float
        The sum.
    """

def nothing_back(x) -> None:
    """Do.

    Parameters
    ----------
    x : int
        A thing.
    """

def undocumented_parameter(a, b) -> int:
    """Half.

    Parameters
    ----------
    a : int
        One.

    Returns
    -------
    int
        A number.
    """

def no_returns(a: int) -> int:
    """Summary only.

    Parameters
    ----------
    a : int
        One.
    """

def implicit_return(a):
    """Summary.

    Parameters
    ----------
    a : int
        One.
    """
    return a
'''
    functions = {node.name: node for node in ast.parse(source).body}
    assert docstring_problems(functions["good"]) == []
    assert docstring_problems(functions["nothing_back"]) == []
    assert docstring_problems(functions["undocumented_parameter"]) == [
        "undocumented_parameter: Parameters does not name ['b']"]
    assert docstring_problems(functions["no_returns"]) == ["no_returns has no Returns section"]
    assert docstring_problems(functions["implicit_return"]) == ["implicit_return has no Returns section"]


def test_the_all_checks_find_unbound_and_numeric_names():
    tree = ast.parse("import numpy as np\nfrom scipy.linalg import solve\nfrom .x import y\n"
                     "z = 1\n__all__ = ['np', 'solve', 'y', 'z', 'w']\n")
    bindings = Bindings(tree)
    assert _all(tree) == ["np", "solve", "y", "z", "w"]
    assert [n for n in _all(tree) if n not in bindings.defined and n not in bindings.imported] == ["w"]
    assert {n for n in _all(tree) if bindings.imported.get(n) in NUMERIC} == {"np", "solve"}
    assert _all(ast.parse("_E = {'a': 'm'}\n__all__ = ['b', *_E]\n")) is None
