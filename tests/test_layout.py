"""The layout's rule: outside `tests/`, no module reaches into another's private names.

A module may use its own private names, and a package's private modules may use each other (the
package is one unit); from anywhere else only public names are used: no ``other._name``, no
``from other import _name`` and no import of another package's private module. `jaxtalk._checks`
and `jaxtalk._io` are the shared private helpers every module may use.
"""

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PROJECT = ("jaxtalk", "fitting")
SHARED = {"jaxtalk._checks", "jaxtalk._io"}
SOURCES = sorted(p for d in ("jaxtalk", "fitting", "benchmarks") for p in (ROOT / d).rglob("*.py"))


def package_of(path: Path) -> str:
    """The dotted package a file belongs to (benchmarks are scripts of no package)."""
    parts = path.relative_to(ROOT).with_suffix("").parts
    return ".".join(parts[:-1]) if parts[0] in PROJECT else "benchmarks"


def private_part(module: str, inside: str) -> str | None:
    """The first private component of `module` that lies outside the package `inside`."""
    if module in SHARED:
        return None
    parts = module.split(".")
    for k, part in enumerate(parts):
        if part.startswith("_") and not part.startswith("__") and ".".join(parts[: k + 1]) not in SHARED:
            owner = ".".join(parts[:k])
            if not (inside == owner or inside.startswith(owner + ".")):
                return part
    return None


def violations(path: Path) -> list[str]:
    tree = ast.parse(path.read_text(encoding="utf-8"))
    inside = package_of(path)
    found, modules = [], {}
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom) and node.module and node.module.split(".")[0] in PROJECT:
            if private_part(node.module, inside):
                found.append(f"line {node.lineno}: from {node.module} import …")
            for alias in node.names:
                full = f"{node.module}.{alias.name}"
                if private_part(full, inside) and full not in SHARED:
                    found.append(f"line {node.lineno}: from {node.module} import {alias.name}")
                modules[alias.asname or alias.name] = full
        elif isinstance(node, ast.Import):
            for alias in node.names:
                if alias.name.split(".")[0] in PROJECT:
                    if private_part(alias.name, inside):
                        found.append(f"line {node.lineno}: import {alias.name}")
                    modules[alias.asname or alias.name.split(".")[0]] = alias.asname and alias.name
    for node in ast.walk(tree):
        if isinstance(node, ast.Attribute) and isinstance(node.value, ast.Name) and node.value.id in modules:
            full = f"{modules[node.value.id] or node.value.id}.{node.attr}"
            if private_part(full, inside):
                found.append(f"line {node.lineno}: {node.value.id}.{node.attr}")
    return found


def test_the_rule_catches_what_it_should():
    assert private_part("jaxtalk.warp._rbf", "jaxtalk.warp") is None
    assert private_part("jaxtalk.warp._rbf", "jaxtalk.render") == "_rbf"
    assert private_part("jaxtalk.warp._fit", "jaxtalk") == "_fit"
    assert private_part("jaxtalk._checks", "fitting") is None
    assert private_part("jaxtalk._io.write_png", "benchmarks") is None
    assert private_part("jaxtalk._io._tmp", "benchmarks") == "_tmp"
    assert private_part("fitting.model._penalties", "benchmarks") == "_penalties"


@pytest.mark.parametrize("path", SOURCES, ids=lambda p: str(p.relative_to(ROOT)))
def test_no_private_names_of_other_modules(path):
    assert not violations(path), f"{path.relative_to(ROOT)}: {violations(path)}"
