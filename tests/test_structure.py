"""The package structure (docs/design/architecture.md section 2): the import graph of companion/ and
sitl/, function-level imports included, has no cycle; the control maths and the estimators import no
link, service or socket-side parameter module; companion never imports sitl; and no module imports
another module's private name."""

from __future__ import annotations

import ast
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
FORBIDDEN_FROM_CORE = ("companion.link", "companion.service", "companion.params")
CORE = ("companion.control", "companion.estimation")


def _modules() -> dict[str, Path]:
    out = {}
    for pkg in ("companion", "sitl"):
        for p in sorted((REPO / pkg).rglob("*.py")):
            parts = p.relative_to(REPO).with_suffix("").parts
            name = ".".join(parts[:-1] if parts[-1] == "__init__" else parts)
            out[name] = p
    return out


def _imports(name: str, path: Path, modules: dict[str, Path]) -> list[tuple[str, list[str]]]:
    """(module imported, names taken from it) for every import in the file, at any depth."""
    pkg = name if path.name == "__init__.py" else name.rpartition(".")[0]
    found = []
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            found += [(a.name, []) for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                up = pkg.split(".")[: len(pkg.split(".")) - node.level + 1]
                base = ".".join([*up, base] if base else up)
            names = [a.name for a in node.names]
            subs = [f"{base}.{n}" for n in names if f"{base}.{n}" in modules]
            found += [(base, [n for n in names if f"{base}.{n}" not in modules])] + [(s, []) for s in subs]
    return found


def _resolve(target: str, modules: dict[str, Path]) -> str | None:
    while target and target not in modules:
        target = target.rpartition(".")[0]
    return target or None


def import_graph() -> dict[str, set[str]]:
    modules = _modules()
    graph: dict[str, set[str]] = {m: set() for m in modules}
    for m, p in modules.items():
        for target, _ in _imports(m, p, modules):
            t = _resolve(target, modules)
            if t is not None and t != m and not m.startswith(t + "."):
                graph[m].add(t)
    return graph


def cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """Strongly connected components with more than one module (Tarjan)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on: set[str] = set()
    out: list[list[str]] = []

    def visit(v: str) -> None:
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
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                out.append(sorted(comp))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return out


def test_cycles_finds_a_cycle_in_a_hand_made_graph() -> None:
    graph = {"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}
    assert cycles(graph) == [["a", "b", "c"]]
    assert cycles({"a": {"b"}, "b": set()}) == []


def test_the_import_graph_of_both_packages_has_no_cycle() -> None:
    assert cycles(import_graph()) == []


def test_control_and_estimation_import_no_link_service_or_param_push_module() -> None:
    graph = import_graph()
    bad = [(m, t) for m, ts in graph.items() if m.startswith(CORE) for t in ts
           if t.startswith(FORBIDDEN_FROM_CORE)]
    assert bad == []


def test_companion_never_imports_sitl() -> None:
    graph = import_graph()
    assert [(m, t) for m, ts in graph.items() if m.startswith("companion") for t in ts if t.startswith("sitl")] == []


def test_no_module_imports_another_modules_private_name() -> None:
    modules = _modules()
    crossing = []
    for m, p in modules.items():
        for target, names in _imports(m, p, modules):
            if _resolve(target, modules) is not None:
                crossing += [(m, target, n) for n in names if n.startswith("_") and not n.startswith("__")]
    for p in sorted((REPO / "tests").glob("*.py")):
        for target, names in _imports("tests." + p.stem, p, modules):
            if _resolve(target, modules) is not None:
                crossing += [(p.stem, target, n) for n in names if n.startswith("_") and not n.startswith("__")]
    assert crossing == []
