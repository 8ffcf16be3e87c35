"""The package's shape (issue: structure): no import cycle among its modules, deferred
imports included, no function over 120 lines and no class over 250."""

import ast
from pathlib import Path

PKG = Path(__file__).resolve().parents[1] / "src" / "energyfn"


def _imports(path: Path) -> set[str]:
    """Package modules imported anywhere in the file (top level or inside functions)."""
    out = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.ImportFrom) and node.level == 1:
            if node.module:
                out.add(node.module.split(".")[0])
            else:
                out.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom) and (node.module or "").startswith("energyfn."):
            out.add(node.module.split(".")[1])
    return out


def test_no_import_cycle():
    graph = {p.stem: _imports(p) - {p.stem} for p in PKG.glob("*.py")}
    graph.pop("__init__", None)
    graph.pop("__main__", None)
    state: dict[str, int] = {}

    def visit(u, stack):
        state[u] = 1
        for v in graph.get(u, ()):
            assert state.get(v) != 1, f"import cycle: {' -> '.join(stack + [v])}"
            if v not in state:
                visit(v, stack + [v])
        state[u] = 2

    for u in sorted(graph):
        if u not in state:
            visit(u, [u])


def test_functions_fit_a_screen():
    long = []
    for p in PKG.glob("*.py"):
        for node in ast.walk(ast.parse(p.read_text())):
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)):
                n = node.end_lineno - node.lineno + 1
                if n > (250 if isinstance(node, ast.ClassDef) else 120):
                    long.append(f"{p.name}:{node.name} ({n} lines)")
    assert not long, long
