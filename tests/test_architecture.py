"""The layout docs/architecture.md promises, checked on the source: no import cycle
(function-local imports counted), no import of another module's private name, and no
module importing from a layer above its own."""

import ast
from pathlib import Path

SRC = Path(__file__).resolve().parents[1] / "src"
# layers, lowest first; a module's layer is that of its longest listed prefix
LAYERS = [
    ("conventions", "errors", "files"),
    ("camera", "heatmaps", "assets", "frames.depth", "frames.masks"),
    ("hand", "data.format"),
    ("synth.shapes",),
    ("physics",),
    ("synth",),
    ("data", "losses", "models", "viz"),
    ("frames",),
    ("training", "recall"),
    ("evaluation", "bench"),
    ("cli", "__main__"),
]


def _modules() -> dict[str, ast.Module]:
    out = {}
    for p in (SRC / "multigrasp").rglob("*.py"):
        name = ".".join(p.relative_to(SRC).with_suffix("").parts).removesuffix(".__init__")
        out[name] = ast.parse(p.read_text())
    return out


def _layer(module: str) -> int:
    rest = module.removeprefix("multigrasp.")
    best, rank = -1, 0
    for r, prefixes in enumerate(LAYERS):
        for p in prefixes:
            if (rest == p or rest.startswith(p + ".")) and len(p) > best:
                best, rank = len(p), r
    return rank


def _imports(modules):
    """module -> [(imported module, names)] for every import of the package, anywhere."""

    def resolve(target):
        while target and target not in modules:
            target = target.rpartition(".")[0]
        return target

    out = {}
    for name, tree in modules.items():
        edges = []
        for node in ast.walk(tree):
            if isinstance(node, ast.ImportFrom) and (node.module or "").startswith("multigrasp"):
                for a in node.names:
                    sub = resolve(f"{node.module}.{a.name}")
                    target = sub if sub == f"{node.module}.{a.name}" else resolve(node.module)
                    edges.append((target, a.name if target == resolve(node.module) else None))
            elif isinstance(node, ast.Import):
                edges += [
                    (resolve(a.name), None) for a in node.names if a.name.startswith("multigrasp")
                ]
        out[name] = [(t, n) for t, n in edges if t and t != name]
    return out


def test_no_import_cycle_no_private_name_and_no_import_from_above():
    modules = _modules()
    edges = _imports(modules)
    private = [
        (m, t, n)
        for m, es in edges.items()
        for t, n in es
        if n and n.startswith("_") and not n.startswith("__")
    ]
    assert not private, private
    upward = [
        (m, t)
        for m, es in edges.items()
        for t, _ in es
        if _layer(t) > _layer(m) and t != "multigrasp"
    ]
    assert not upward, upward
    graph = {m: {t for t, _ in es} for m, es in edges.items()}
    state: dict[str, int] = {}

    def visit(m, path):
        state[m] = 1
        for t in graph.get(m, ()):
            assert state.get(t) != 1, "import cycle: " + " -> ".join([*path, t])
            if t not in state:
                visit(t, [*path, t])
        state[m] = 2

    for m in graph:
        if m not in state:
            visit(m, [m])
