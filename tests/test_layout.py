"""The layout's rule: outside `tests/`, no module reaches into another's private names.

A module may use its own private names, and a package's private modules may use each other (the
package is one unit); from anywhere else only public names are used: no ``other._name``, no
``from other import _name`` and no import of another package's private module. `jaxtalk._checks`,
`jaxtalk._io` and `jaxtalk._cli` are the shared private helpers every module may use.
"""

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PROJECT = ("jaxtalk", "fitting")
SHARED = {"jaxtalk._checks", "jaxtalk._io", "jaxtalk._cli"}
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


# ------------------------------------------------------------------------------ layers and circles

METHOD = ROOT / "docs" / "method.md"


def layers() -> dict[str, int]:
    """docs/method.md's table of layers: module (or package) → its layer number."""
    import re

    text = METHOD.read_text(encoding="utf-8")
    table = text[text.index("| layer | modules |") :].split("\n\n")[0]
    out = {}
    for row in table.splitlines()[2:]:
        cells = [c.strip() for c in row.strip("|").split("|")]
        number = int(cells[0].split()[0])
        for name in re.findall(r"`([\w.]+)`", cells[1]):
            out[name] = number
    return out


def layer_unit(path: Path) -> str:
    """The unit whose layer a file has: its top-level module or package (``jaxtalk.render``),
    ``fitting``, or ``__main__`` for a command line's entry point (and the package facade)."""
    parts = path.relative_to(ROOT).with_suffix("").parts
    if parts[-1] == "__main__" or parts == ("jaxtalk", "__init__"):
        return "__main__"
    return "fitting" if parts[0] == "fitting" else ".".join(parts[:2])


def module_name(path: Path) -> str:
    parts = path.relative_to(ROOT).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


MODULES = {module_name(p): p for p in SOURCES if p.parts[len(ROOT.parts)] in PROJECT}


def imported(path: Path) -> set[str]:
    """The project modules `path` imports, anywhere in it: ``from a.b import c`` is ``a.b.c``
    where that is a module, else ``a.b``."""
    out = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.ImportFrom) and node.module and node.module.split(".")[0] in PROJECT:
            for alias in node.names:
                full = f"{node.module}.{alias.name}"
                out.add(full if full in MODULES else node.module)
        elif isinstance(node, ast.Import):
            out.update(a.name for a in node.names if a.name.split(".")[0] in PROJECT)
    return {m for m in out if m in MODULES} - {module_name(path)}


def test_the_layers_cover_every_module():
    table = layers()
    units = {layer_unit(p) for p in MODULES.values()} - {"__main__"}
    assert not units - set(table), f"modules docs/method.md's layers leave out: {sorted(units - set(table))}"
    assert table["jaxtalk.warp"] < table["jaxtalk.head"] < table["jaxtalk.render"] < table["jaxtalk.serve"]


@pytest.mark.parametrize("name", sorted(MODULES))
def test_imports_run_downward(name):
    table = {**layers(), "__main__": 99}
    own = table[layer_unit(MODULES[name])]
    targets = sorted(imported(MODULES[name]))
    up = [f"{m} (layer {table[layer_unit(MODULES[m])]})" for m in targets
          if table[layer_unit(MODULES[m])] > own]  # fmt: skip
    assert not up, f"{name} (layer {own}) imports a higher layer: {', '.join(up)}"


def test_no_two_modules_import_each_other():
    """No circle in the import graph of the project's modules (a package's ``__init__`` that
    re-exports its own modules is left out: importing them is what it is for)."""
    graph = {m: {t for t in imported(p) if not t.startswith(m + ".")} for m, p in MODULES.items()}
    # Tarjan's strongly connected components
    index, low, stack, on, circles = {}, {}, [], set(), []

    def visit(v):
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in graph[v]:
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = []
            while True:
                w = stack.pop()
                on.discard(w)
                component.append(w)
                if w == v:
                    break
            if len(component) > 1:
                circles.append(sorted(component))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    assert not circles, f"modules that import each other (round a circle): {circles}"
