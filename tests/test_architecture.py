"""The folders' import rules (STYLE.md): core/ imports numpy, scipy and osqp only; hardware/ adds
pyserial, cyclonedds (ROS 2 over DDS) and pylsl (Lab Streaming Layer); only app/ imports
viser. Read from the source, so a new import cannot slip in."""

from __future__ import annotations

import ast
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
