"""The package's structure, read from its source: no import cycles, no private names across modules.

Both are read from the syntax trees, so lazy imports inside functions count as much as those at the top
of a module; only imports under ``if TYPE_CHECKING:`` (never run) are left out.
"""

from __future__ import annotations

import ast
from pathlib import Path

SOURCE = Path(__file__).resolve().parent.parent / "src"


def _modules() -> dict[str, Path]:
    found = {}
    for path in sorted((SOURCE / "deepirl").rglob("*.py")):
        parts = path.relative_to(SOURCE).with_suffix("").parts
        found[".".join(parts[:-1] if parts[-1] == "__init__" else parts)] = path
    return found


MODULES = _modules()


def _is_type_checking(node: ast.If) -> bool:
    test = node.test
    return (isinstance(test, ast.Name) and test.id == "TYPE_CHECKING") or (
        isinstance(test, ast.Attribute) and test.attr == "TYPE_CHECKING")


def _imports(tree: ast.AST):
    """Every import statement of ``tree``, at any depth, but those under ``if TYPE_CHECKING:``."""
    for node in ast.iter_child_nodes(tree):
        if isinstance(node, ast.If) and _is_type_checking(node):
            yield from (n for child in node.orelse for n in _imports_of(child))
            continue
        yield from _imports_of(node)


def _imports_of(node: ast.AST):
    if isinstance(node, (ast.Import, ast.ImportFrom)):
        yield node
    else:
        yield from _imports(node)


def _base(module: str, is_package: bool, node: ast.ImportFrom) -> str:
    """The absolute name ``from ... import`` reads from."""
    if node.level == 0:
        return node.module or ""
    package = module.split(".") if is_package else module.split(".")[:-1]
    package = package[: len(package) - node.level + 1]
    return ".".join(package + ([node.module] if node.module else []))


def edges_of(module: str, source: str, modules, is_package: bool = False) -> set[str]:
    """The ``modules`` that ``module`` (its ``source``) imports. ``from P import name`` is an edge to
    ``P.name`` when that is a module, else to ``P`` itself (its ``__init__`` runs and hands the name
    over)."""
    edges = set()
    for node in _imports(ast.parse(source)):
        if isinstance(node, ast.Import):
            edges.update(a.name for a in node.names if a.name in modules)
            continue
        base = _base(module, is_package, node)
        submodules = {f"{base}.{a.name}" for a in node.names} & set(modules)
        edges.update(submodules)
        if len(submodules) < len(node.names) and base in modules:
            edges.add(base)
    return edges


def import_edges() -> dict[str, set[str]]:
    """``{module: the deepirl modules it imports}``."""
    return {module: edges_of(module, path.read_text(), MODULES, path.name == "__init__.py")
            for module, path in MODULES.items()}


def strongly_connected(edges: dict[str, set[str]]) -> list[list[str]]:
    """The graph's strongly connected components of more than one module (Tarjan, iteratively)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    found = []
    for root in sorted(edges):
        if root in index:
            continue
        work = [(root, iter(sorted(edges[root])))]
        index[root] = low[root] = len(index)
        stack.append(root)
        on_stack.add(root)
        while work:
            node, children = work[-1]
            child = next(children, None)
            if child is not None:
                if child not in index:
                    index[child] = low[child] = len(index)
                    stack.append(child)
                    on_stack.add(child)
                    work.append((child, iter(sorted(edges[child]))))
                elif child in on_stack:
                    low[node] = min(low[node], index[child])
                continue
            work.pop()
            if work:
                low[work[-1][0]] = min(low[work[-1][0]], low[node])
            if low[node] == index[node]:
                component = []
                while True:
                    member = stack.pop()
                    on_stack.discard(member)
                    component.append(member)
                    if member == node:
                        break
                if len(component) > 1:
                    found.append(sorted(component))
    return found


def test_the_cycle_finder_finds_a_cycle_and_only_cycles():
    assert strongly_connected({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]
    assert strongly_connected({"a": {"b"}, "b": set(), "c": {"b"}}) == []


def test_the_import_graph_sees_lazy_relative_and_package_imports_but_not_type_checking_ones():
    modules = {"p", "p.a", "p.b", "p.c", "p.d", "q"}
    source = """
from typing import TYPE_CHECKING
from . import b
from .c import name
import q
if TYPE_CHECKING:
    from .d import Type
def lazy():
    from p import c
"""
    assert edges_of("p.a", source, modules) == {"p.b", "p.c", "q"}
    assert edges_of("p", "from .a import thing\nfrom p import d, other\n", modules, is_package=True) == {"p.a", "p.d", "p"}


def test_no_module_imports_itself_round_a_cycle():
    cycles = strongly_connected(import_edges())
    assert cycles == [], "import cycles: " + "; ".join(" <-> ".join(c) for c in cycles)


def reachable(edges: dict[str, set[str]], start: str) -> set[str]:
    """Every module ``start`` imports, directly or through others."""
    seen, todo = set(), [start]
    while todo:
        for module in edges[todo.pop()] - seen:
            seen.add(module)
            todo.append(module)
    return seen


def is_the_papers_study(module: str) -> bool:
    return module.split(".")[:2] == ["deepirl", "paper"]


def is_above_the_library(module: str) -> bool:
    """The command line and the top-level package's exports, which sit above the library and the study."""
    return module == "deepirl" or module.split(".")[:2] == ["deepirl", "cli"]


def test_the_library_never_imports_the_papers_study():
    """Every module but the study, the command line and the top-level exports (the own-data package,
    the trainer, the methods, the planners ...) reaches no ``deepirl.paper`` module, even lazily."""
    edges = import_edges()
    assert reachable({"a": {"b"}, "b": {"c"}, "c": set()}, "a") == {"b", "c"}
    assert is_the_papers_study("deepirl.paper.benchmarks.objectworld") and not is_the_papers_study("deepirl.metrics")
    assert is_above_the_library("deepirl.cli.train") and not is_above_the_library("deepirl.methods")
    library = [module for module in MODULES if not (is_the_papers_study(module) or is_above_the_library(module))]
    assert {"deepirl.methods", "deepirl.saved", "deepirl.selection", "deepirl.train.loop", "deepirl.navigation.fit"} <= set(library)
    reached = {module: sorted(filter(is_the_papers_study, reachable(edges, module))) for module in library}
    assert reached == {module: [] for module in library}


def private_imports(module: str, source: str, is_package: bool = False) -> list[str]:
    """``"module imports other._name"`` for each private name ``module`` imports from a deepirl module."""
    found = []
    for node in _imports(ast.parse(source)):
        if isinstance(node, ast.ImportFrom):
            base = _base(module, is_package, node)
            if base.split(".")[0] == "deepirl":
                found += [f"{module} imports {base}.{a.name}" for a in node.names
                          if a.name.startswith("_") and not a.name.startswith("__")]
    return found


def test_the_private_name_finder_sees_relative_imports_and_leaves_dunders():
    source = "from .layers import _init, public\nfrom .. import __version__\nfrom numpy import _private\n"
    assert private_imports("deepirl.rewards.networks", source) == ["deepirl.rewards.networks imports deepirl.rewards.layers._init"]


def test_no_private_name_is_imported_from_another_module():
    found = [line for module, path in MODULES.items()
             for line in private_imports(module, path.read_text(), path.name == "__init__.py")]
    assert found == []


#: The most lines a module may have: about 400 (past that a module has held two ideas every time so
#: far), with room for a long module doc.
MAX_MODULE_LINES = 420


def test_no_module_is_longer_than_the_bound():
    long = {module: n for module, path in MODULES.items() if (n := len(path.read_text().splitlines())) > MAX_MODULE_LINES}
    assert long == {}, f"modules over {MAX_MODULE_LINES} lines (split them by idea): {long}"


#: Module names that several packages use for the same role, each its package's own: its config
#: dataclasses, its fit.
PACKAGE_ROLES = ("config", "fit")


def test_no_two_modules_share_a_name_but_a_packages_config_or_fit():
    """Outside ``cli/`` (one module per command, named after it), a module's name says what it holds:
    two modules of one name (``train``, ``figures``, ``checkpoints`` in both models, say) are two homes
    of one idea, or two ideas under one name."""
    by_name: dict[str, list[str]] = {}
    for module, path in MODULES.items():
        if path.name != "__init__.py" and module.split(".")[:2] != ["deepirl", "cli"]:
            by_name.setdefault(module.rsplit(".", 1)[-1], []).append(module)
    shared = {name: modules for name, modules in by_name.items() if len(modules) > 1 and name not in PACKAGE_ROLES}
    assert shared == {}
