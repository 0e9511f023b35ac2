"""The package's structure, read from its source with `ast` (nothing is imported):

- no import circle among the modules of `telesar` (imports inside functions count; those
  under `if TYPE_CHECKING:` do not, since they never run);
- the layers: arms -> kinematics, control -> sim -> recording, experiments, viz -> api ->
  cli; a module imports only from its own layer or below, and the domain (arms/,
  kinematics/, control/, sim/) imports neither recording/, viz/, api/ nor a web or viewer
  library;
- routes import no other route (only the app assembles them);
- no module is longer than 400 lines unless its docstring says why: "(long because ...)".
"""

from __future__ import annotations

import ast
import re
from collections.abc import Iterator
from dataclasses import dataclass
from functools import cache
from pathlib import Path

PACKAGE = Path(__file__).resolve().parents[1] / "backend" / "telesar"
MAX_LINES = 400
REASON = re.compile(r"\(long because [^)]+\)")

#: Layer of each subpackage (top-level modules such as errors, config: 0). A module may
#: import from its own layer and those below.
LAYERS = {
    "arms": 1,
    "kinematics": 2,
    "control": 2,
    "sim": 3,
    "engine": 3,  # the compiled tick: a second engine of the sim layer (issue 7)
    "recording": 4,
    "experiments": 4,
    "viz": 4,
    "api": 5,
    "cli": 6,
    "__main__": 6,
}
DOMAIN = ("arms", "kinematics", "control", "sim")
#: What the domain never imports: the layers above it and the web and viewer libraries.
NOT_IN_DOMAIN = (
    "telesar.recording",
    "telesar.viz",
    "telesar.api",
    "fastapi",
    "starlette",
    "uvicorn",
    "viser",
)


@dataclass(frozen=True)
class Import:
    target: str  # a module of the package (resolved), or the imported name (third party)
    line: int
    type_only: bool  # under `if TYPE_CHECKING:`


def _module_name(path: Path) -> str:
    parts = list(path.relative_to(PACKAGE.parent).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


@cache
def modules() -> dict[str, Path]:
    return {_module_name(p): p for p in sorted(PACKAGE.rglob("*.py"))}


def _is_type_checking(test: ast.expr) -> bool:
    return (isinstance(test, ast.Name) and test.id == "TYPE_CHECKING") or (
        isinstance(test, ast.Attribute) and test.attr == "TYPE_CHECKING"
    )


def _walk(node: ast.AST, type_only: bool = False) -> Iterator[tuple[ast.AST, bool]]:
    """Every node below `node`, with whether it sits under `if TYPE_CHECKING:`."""
    for child in ast.iter_child_nodes(node):
        if isinstance(child, ast.If) and _is_type_checking(child.test):
            for stmt in child.body:
                yield stmt, True
                yield from _walk(stmt, True)
            for stmt in child.orelse:
                yield stmt, type_only
                yield from _walk(stmt, type_only)
            continue
        yield child, type_only
        yield from _walk(child, type_only)


def _resolve(name: str) -> str:
    """The most specific module of the package that `name` (a dotted path) names."""
    mods = modules()
    while name and name not in mods:
        name = name.rpartition(".")[0]
    return name


@cache
def imports(module: str) -> tuple[Import, ...]:
    path = modules()[module]
    tree = ast.parse(path.read_text(), str(path))
    package = module if path.name == "__init__.py" else module.rpartition(".")[0]
    out: list[Import] = []
    for node, type_only in _walk(tree):
        if isinstance(node, ast.Import):
            for alias in node.names:
                name = alias.name
                target = _resolve(name) if name.split(".")[0] == "telesar" else name
                out.append(Import(target, node.lineno, type_only))
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                base = base[: len(base) - node.level + 1]
                name = ".".join(base + ([node.module] if node.module else []))
            else:
                name = node.module or ""
            if name.split(".")[0] != "telesar":
                out.append(Import(name, node.lineno, type_only))
                continue
            for alias in node.names:
                out.append(Import(_resolve(f"{name}.{alias.name}"), node.lineno, type_only))
    return tuple(out)


def _layer(module: str) -> int:
    parts = module.split(".")
    return LAYERS.get(parts[1], 0) if len(parts) > 1 else 0


def _cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """Strongly connected components with more than one module, or a self-import (Tarjan)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    out: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in sorted(graph[v]):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1 or v in graph[v]:
                out.append(sorted(comp))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return out


def test_the_package_is_found() -> None:
    mods = modules()
    assert {"telesar.sim.session", "telesar.api.app", "telesar.control.registry"} <= set(mods)
    assert any(i.target == "telesar.sim.session" for i in imports("telesar.api.manager"))


def test_no_import_circle() -> None:
    mods = modules()
    graph = {
        m: {i.target for i in imports(m) if not i.type_only and i.target in mods and i.target != m}
        for m in mods
    }
    assert _cycles(graph) == []


def test_the_cycle_finder_finds_a_cycle() -> None:
    graph = {"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}
    assert _cycles(graph) == [["a", "b", "c"]]


def test_imports_go_down_the_layers() -> None:
    wrong = [
        f"{m}:{i.line} imports {i.target}"
        for m in modules()
        for i in imports(m)
        if i.target.startswith("telesar") and _layer(i.target) > _layer(m)
    ]
    assert wrong == []


def test_the_domain_imports_no_recording_viewer_or_web_code() -> None:
    wrong = [
        f"{m}:{i.line} imports {i.target}"
        for m in modules()
        if m.split(".")[1:2] and m.split(".")[1] in DOMAIN
        for i in imports(m)
        if any(i.target == p or i.target.startswith(p + ".") for p in NOT_IN_DOMAIN)
    ]
    assert wrong == []


def test_routes_import_no_route() -> None:
    routes = [m for m in modules() if m.startswith("telesar.api.routes.")]
    assert len(routes) >= 6
    wrong = [
        f"{m}:{i.line} imports {i.target}"
        for m in routes
        for i in imports(m)
        if i.target.startswith("telesar.api.routes") or i.target == "telesar.api.app"
    ]
    assert wrong == []


def test_long_modules_say_why() -> None:
    long = []
    for m, path in modules().items():
        text = path.read_text()
        lines = text.count("\n") + (not text.endswith("\n"))
        if lines > MAX_LINES and not REASON.search(ast.get_docstring(ast.parse(text)) or ""):
            long.append(f"{m}: {lines} lines")
    assert long == []
