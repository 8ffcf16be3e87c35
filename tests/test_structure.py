"""The package's shape (issue: architecture): subpackages that show the pipeline, imports
only downwards (deferred imports and relative imports at any level included), no import
cycle among modules, no function over 120 lines and no class over 250."""

import ast
from pathlib import Path

PKG = Path(__file__).resolve().parents[1] / "src" / "energyfn"

# the layer order, from the ground up: a module may import only from its own layer or lower
# ones (design and workflows are one layer: neither imports the other)
LAYERS = [
    {"errors", "threads", "version", "tolerances"}, {"conventions", "outputs"},
    {"data"}, {"network"}, {"model"}, {"analysis"}, {"simulation"}, {"verdict"},
    {"design", "workflows"}, {"present"}, {"cli"},
]
RANK = {name: k for k, layer in enumerate(LAYERS) for name in layer}
FACES = {"__init__", "__main__"}          # the package face imports every layer


def _modules():
    """{dotted module under energyfn: path} of every source file."""
    return {".".join(p.relative_to(PKG).with_suffix("").parts): p for p in PKG.rglob("*.py")}


def _imports(dotted: str, path: Path) -> set[str]:
    """The energyfn modules (dotted, under energyfn) that ``path`` imports anywhere."""
    pkg = dotted.split(".")[:-1] if not dotted.endswith("__init__") else dotted.split(".")[:-1]
    out = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.ImportFrom):
            if node.level:
                base = pkg[:len(pkg) - (node.level - 1)] if node.level > 1 else pkg
                if node.level - 1 > len(pkg):
                    raise AssertionError(f"{dotted}: relative import above the package")
                target = base + (node.module.split(".") if node.module else [])
                if node.module:
                    out.add(".".join(target))
                else:
                    out.update(".".join(target + [a.name]) for a in node.names)
            elif (node.module or "").startswith("energyfn"):
                out.add(node.module.removeprefix("energyfn").lstrip("."))
        elif isinstance(node, ast.Import):
            out.update(a.name.removeprefix("energyfn").lstrip(".") for a in node.names
                       if a.name.startswith("energyfn"))
    return {t for t in out if t}


def _layer(dotted: str) -> str:
    return dotted.split(".")[0]


def test_every_module_sits_in_a_declared_layer():
    stray = [m for m in _modules() if m.split(".")[-1] not in FACES and _layer(m) not in RANK]
    assert not stray, f"modules outside the declared layers: {stray}"


def test_imports_only_go_down():
    up = []
    for dotted, path in _modules().items():
        if dotted.split(".")[0] in FACES or dotted == "__init__":
            continue
        here = RANK[_layer(dotted)]
        for t in _imports(dotted, path):
            there = RANK.get(_layer(t))
            if there is None:          # the package face or __version__: never from inside
                up.append(f"{dotted} -> energyfn.{t}")
            elif there > here or (there == here and _layer(t) != _layer(dotted)):
                up.append(f"{dotted} -> {t}")
    assert not up, "imports that do not go down:\n" + "\n".join(sorted(up))


def test_no_import_cycle():
    mods = _modules()
    graph = {}
    for dotted, path in mods.items():
        if dotted.split(".")[-1] in FACES:
            continue
        graph[dotted] = {t for t in _imports(dotted, path) if t in mods} - {dotted}
    state: dict[str, int] = {}

    def visit(u, stack):
        state[u] = 1
        for v in sorted(graph.get(u, ())):
            assert state.get(v) != 1, f"import cycle: {' -> '.join(stack + [v])}"
            if v not in state:
                visit(v, stack + [v])
        state[u] = 2

    for u in sorted(graph):
        if u not in state:
            visit(u, [u])


def test_the_checker_sees_an_upward_import(tmp_path):
    """The walk above is not vacuous: a deferred, two-level relative import is found."""
    p = tmp_path / "m.py"
    p.write_text("def f():\n    from ..verdict.cct import critical_clearing_time\n")
    assert _imports("model.limits", p) == {"verdict.cct"}
    assert RANK["verdict"] > RANK["model"]


def test_functions_fit_a_screen():
    long = []
    for p in PKG.rglob("*.py"):
        for node in ast.walk(ast.parse(p.read_text())):
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)):
                n = node.end_lineno - node.lineno + 1
                if n > (250 if isinstance(node, ast.ClassDef) else 120):
                    long.append(f"{p.relative_to(PKG)}:{node.name} ({n} lines)")
    assert not long, long


def test_data_readers_point_one_way():
    """data/io (the readers) builds on data/case (the dataclasses), never the reverse: the
    case and its overrides must not depend on a file format."""
    mods = _modules()
    core = [m for m in mods if m.startswith("data.") and not m.startswith("data.io")]
    back = [f"{m} -> {t}" for m in core for t in _imports(m, mods[m]) if t.startswith("data.io")]
    assert not back, back
    assert "data.case" in _imports("data.io.toml", mods["data.io.toml"])
