"""The package's import graph runs one way: nothing imports the CLI, the core imports none of the
application, and there are no import circles (package ``__init__`` re-exports left out of circles)."""

from __future__ import annotations

import ast
from pathlib import Path

import qpik

ROOT = Path(qpik.__file__).resolve().parent

#: the core: what a user composes in a control loop of their own
CORE = (
    "robot",
    "state",
    "geometry",
    "distances",
    "collision",
    "closest_points",
    "support",
    "self_pairs",
    "broadphase",
    "potentials",
    "planar",
    "kernels",
    "solvers",
    "paths",
    "exceptions",
    "vecmath",
    "tasks",
    "constraints",
    "problem",
    "controllers",
    "result",
    "validation",
    "rigid",
)
#: the application: built on the core, never imported by it
APPLICATION = (
    "presets",
    "scenarios",
    "simulation",
    "trajectory",
    "metrics",
    "runs",
    "outputs",
    "progress",
    "studies",
    "plots",
    "viewer",
    "cli",
)


def module_name(path: Path) -> str:
    parts = list(path.relative_to(ROOT.parent).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def imported(path: Path, name: str, modules: set[str]) -> set[str]:
    """The package's modules ``path`` imports (anywhere in the file, function bodies included)."""
    package = name if path.name == "__init__.py" else name.rsplit(".", 1)[0]
    found: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.Import):
            found |= {a.name for a in node.names}
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")[: len(package.split(".")) - node.level + 1]
                module = ".".join(base + ([node.module] if node.module else []))
            else:
                module = node.module or ""
            found.add(module)
            found |= {f"{module}.{a.name}" for a in node.names}
    return {m for m in found if m in modules and m != name}


def graph() -> tuple[dict[str, set[str]], dict[str, Path]]:
    paths = {module_name(p): p for p in ROOT.rglob("*.py")}
    return {name: imported(path, name, set(paths)) for name, path in paths.items()}, paths


def layer(name: str) -> str:
    top = name.split(".")[1] if "." in name else ""
    if top in CORE:
        return "core"
    if top in APPLICATION:
        return "application"
    return "package"


def test_every_module_has_a_layer():
    edges, _ = graph()
    assert [m for m in edges if m != "qpik" and layer(m) == "package"] == []


def test_nothing_imports_the_cli():
    edges, _ = graph()
    assert [(a, b) for a, deps in edges.items() for b in deps if b == "qpik.cli" and a != "qpik.__main__"] == []


def test_the_core_imports_no_application_module():
    edges, _ = graph()
    wrong = [(a, b) for a, deps in edges.items() for b in deps if layer(a) == "core" and layer(b) == "application"]
    assert wrong == []


def circles(edges: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components of more than one module (Tarjan)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    found: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in edges.get(v, ()):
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
                found.append(sorted(component))

    for v in edges:
        if v not in index:
            visit(v)
    return found


def test_no_import_circles():
    edges, paths = graph()
    plain = {a: {b for b in deps if paths[b].name != "__init__.py"} for a, deps in edges.items()}
    assert circles(plain) == []


def test_the_circle_finder_finds_a_circle():
    assert circles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]
