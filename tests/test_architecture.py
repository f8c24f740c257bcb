"""The folders' import rules (STYLE.md): core/ imports numpy, scipy and osqp only; hardware/ adds
pyserial, cyclonedds (ROS 2 over DDS) and pylsl (Lab Streaming Layer); only app/ imports
viser. Read from the source, so a new import cannot slip in.

The module import graph of app/, core/ and hardware/ (every import statement, inside functions
too) has no cycle; imports sit at the top of a module unless FUNCTION_LEVEL_IMPORTS lists them
with the reason; nothing imports through importlib; only the command line imports app.cli."""

from __future__ import annotations

import ast
import functools
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
STDLIB = set(sys.stdlib_module_names)
ALLOWED = {
    "core": {"numpy", "scipy", "osqp", "core"},
    "hardware": {"numpy", "scipy", "osqp", "serial", "cyclonedds", "pylsl", "core", "hardware"},
}


def top_level_imports(path: Path) -> set[str]:
    tree = ast.parse(path.read_text(encoding="utf-8"))
    names: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names.update(alias.name.split(".")[0] for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            names.add(node.module.split(".")[0])
    return names - STDLIB - {"__future__"}


@pytest.mark.parametrize("package", sorted(ALLOWED))
def test_imports_point_one_way(package: str) -> None:
    offenders = {}
    for path in sorted((ROOT / package).rglob("*.py")):
        extra = top_level_imports(path) - ALLOWED[package]
        if extra:
            offenders[str(path.relative_to(ROOT))] = sorted(extra)
    assert offenders == {}


def test_core_does_no_io_and_starts_no_threads() -> None:
    forbidden = {"threading", "socket", "subprocess", "serial", "asyncio"}
    for path in sorted((ROOT / "core").rglob("*.py")):
        tree = ast.parse(path.read_text(encoding="utf-8"))
        for node in ast.walk(tree):
            if isinstance(node, ast.Call) and getattr(node.func, "id", None) == "open":
                pytest.fail(f"{path.name} calls open()")
            if isinstance(node, ast.Import | ast.ImportFrom):
                mods = (
                    [a.name for a in node.names] if isinstance(node, ast.Import) else [node.module]
                )
                for mod in mods:
                    assert (mod or "").split(".")[0] not in forbidden, (path.name, mod)


# -- the module import graph ------------------------------------------------------------------

PRODUCT = ("app", "core", "hardware")

FUNCTION_LEVEL_IMPORTS: dict[tuple[str, str], str] = {
    ("app/bench/mpc.py", "cvxpy"): "the optional `bench` extra; importing it takes seconds, "
    "which every `semg` command would pay",
    ("app/study/executor.py", "dask.distributed"): "the optional `study` extra, needed only "
    "by `semg study --executor dask:ADDRESS`; importing it takes seconds",
}
"""(file, imported module) -> why this import sits inside a function."""


def _module_name(path: Path) -> str:
    parts = list(path.relative_to(ROOT).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


@functools.cache
def _product_files() -> dict[str, Path]:
    return {
        _module_name(p): p for package in PRODUCT for p in sorted((ROOT / package).rglob("*.py"))
    }


def _imports(path: Path, module: str) -> list[tuple[ast.stmt, str, bool]]:
    """Every import statement of a file: (node, imported name, inside a function). A `from X
    import Y` names X.Y when Y is a module, else X."""
    tree = ast.parse(path.read_text(encoding="utf-8"))
    package = module if path.name == "__init__.py" else module.rpartition(".")[0]
    known = _product_files()
    found: list[tuple[ast.stmt, str, bool]] = []

    def visit(node: ast.AST, in_function: bool) -> None:
        for child in ast.iter_child_nodes(node):
            if isinstance(child, ast.Import):
                found.extend((child, alias.name, in_function) for alias in child.names)
            elif isinstance(child, ast.ImportFrom):
                base = child.module or ""
                if child.level:
                    anchor = package.split(".")[: len(package.split(".")) - (child.level - 1)]
                    base = ".".join([*anchor, *([base] if base else [])])
                if base == "__future__":
                    continue
                for alias in child.names:
                    sub = f"{base}.{alias.name}"
                    found.append((child, sub if sub in known else base, in_function))
            visit(
                child,
                in_function or isinstance(child, ast.FunctionDef | ast.AsyncFunctionDef),
            )

    visit(tree, False)
    return found


def _import_graph() -> dict[str, set[str]]:
    """module -> the product modules it imports (at any depth: module, class or function)."""
    files = _product_files()
    graph: dict[str, set[str]] = {m: set() for m in files}
    for module, path in files.items():
        for _, name, _ in _imports(path, module):
            target = name
            while target and target not in files:  # `import a.b.c.d` of a name: its module
                target = target.rpartition(".")[0]
            if target and target != module:
                graph[module].add(target)
    return graph


def _cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components with more than one module (Tarjan)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    out: list[list[str]] = []

    def strongconnect(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in sorted(graph[v]):
            if w not in index:
                strongconnect(w)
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
                out.append(sorted(component))

    for v in sorted(graph):
        if v not in index:
            strongconnect(v)
    return out


def test_cycle_finder_finds_a_cycle() -> None:
    graph = {"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}, "e": set()}
    assert _cycles(graph) == [["a", "b", "c"]]
    assert _cycles({"a": {"b"}, "b": set()}) == []


def test_no_import_cycles() -> None:
    graph = _import_graph()
    assert graph["app.cli"], "the graph reads the imports"  # a sanity check on the reader
    assert _cycles(graph) == []


def test_no_function_level_imports() -> None:
    found = {}
    for module, path in _product_files().items():
        for node, name, in_function in _imports(path, module):
            if in_function:
                key = (str(path.relative_to(ROOT)), name)
                found[key] = node.lineno
    unlisted = [
        f"{f}:{line} imports {name}"
        for (f, name), line in sorted(found.items())
        if (f, name) not in FUNCTION_LEVEL_IMPORTS
    ]
    assert unlisted == []
    stale = sorted(set(FUNCTION_LEVEL_IMPORTS) - set(found))
    assert stale == [], "listed function-level imports that no longer exist"


def test_no_dynamic_imports() -> None:
    """importlib / __import__ would hide an edge from the graph above."""
    offenders = []
    for path in _product_files().values():
        tree = ast.parse(path.read_text(encoding="utf-8"))
        for node in ast.walk(tree):
            if isinstance(node, ast.Call):
                f = node.func
                name = f.attr if isinstance(f, ast.Attribute) else getattr(f, "id", "")
                if name in ("import_module", "__import__"):
                    offenders.append(f"{path.relative_to(ROOT)}:{node.lineno}")
    assert offenders == []


def test_only_the_command_line_imports_command_modules() -> None:
    """app.cli.* parse, print and exit; the services they call never reach back into them."""
    graph = _import_graph()
    offenders = {
        module: sorted(t for t in targets if t == "app.cli" or t.startswith("app.cli."))
        for module, targets in graph.items()
        if not (module == "app.cli" or module.startswith("app.cli.") or module == "app.__main__")
    }
    assert {m: t for m, t in offenders.items() if t} == {}
