"""The package's subpackages import one way: each only from the layers below it, with no cycle
between modules; imports inside functions only in cli.py (which keeps torch out of `info`)."""

from __future__ import annotations

import ast
from pathlib import Path

import genanalysis

ROOT = Path(genanalysis.__file__).parent

#: Bottom to top. Modules of one layer may import each other; a layer never imports one above it.
LAYERS = (
    ("__init__", "errors", "checks", "progress", "config", "workspace", "provenance", "stage_report"),  # what every stage uses
    ("io",),          # readers and writers of shapes
    ("procedural",),  # built-in shape families (written and read through io)
    ("sdf",),         # normalisation and SDF samples (prepare)
    ("aaap",),        # AAAP energy, displacement operator, regulariser: maths on a given decoder
    ("model",),       # Stage I: decoder, training (with aaap's regulariser), fitting, TTO, reconstruction
    ("analysis",),    # Stage II
    ("matching",),    # Stage III
    ("segmentation",),  # Stage IV
    ("transfer",),    # labels, keypoints, attributes through Stage III
    ("evaluation",),  # protocols
    ("viz",),         # report, render
    ("testing",),     # fixtures with a known answer, for tests and bench/
    ("pipeline",),    # run
    ("cli", "__main__"),
)
LAYER_OF = {name: k for k, names in enumerate(LAYERS) for name in names}


def _modules() -> dict[str, Path]:
    out = {}
    for path in ROOT.rglob("*.py"):
        parts = path.relative_to(ROOT).with_suffix("").parts
        name = ".".join(("genanalysis",) + parts).removesuffix(".__init__")
        out[name] = path
    return out


def _layer(module: str) -> int:
    parts = module.split(".")
    return LAYER_OF[parts[1] if len(parts) > 1 else "__init__"]


def _imports(path: Path, modules: dict[str, Path]) -> list[tuple[str, int, bool]]:
    """(imported genanalysis module, line, inside a function) of one file."""
    tree = ast.parse(path.read_text(encoding="utf-8"))
    in_function = set()
    for fn in ast.walk(tree):
        if isinstance(fn, (ast.FunctionDef, ast.AsyncFunctionDef)):
            in_function.update(id(n) for n in ast.walk(fn))
    found = []
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom) and node.level == 0 and node.module and node.module.startswith("genanalysis"):
            targets = [f"{node.module}.{a.name}" if f"{node.module}.{a.name}" in modules else node.module
                       for a in node.names]
        elif isinstance(node, ast.Import):
            targets = [a.name for a in node.names if a.name.startswith("genanalysis")]
        else:
            continue
        found += [(t, node.lineno, id(node) in in_function) for t in targets]
    return found


def test_every_subpackage_has_a_layer():
    assert {m.split(".")[1] for m in _modules() if "." in m} - set(LAYER_OF) == set()


def test_no_upward_import():
    modules = _modules()
    upward = [f"{path.relative_to(ROOT)}:{line} imports {target}"
              for name, path in modules.items() for target, line, _ in _imports(path, modules)
              if _layer(target) > _layer(name)]
    assert upward == []


def test_no_import_inside_functions_outside_the_cli():
    modules = _modules()
    inside = [f"{path.relative_to(ROOT)}:{line} imports {target}"
              for name, path in modules.items() if not name.startswith(("genanalysis.cli", "genanalysis.__main__"))
              for target, line, local in _imports(path, modules) if local]
    assert inside == []


def test_no_import_cycle_between_modules():
    modules = _modules()
    graph = {name: {t for t, _, local in _imports(path, modules) if not local and t in modules and t != name}
             for name, path in modules.items()}
    # a package imports its own modules through __init__: an edge from a module to its package is fine
    for name in graph:
        graph[name] = {t for t in graph[name] if not name.startswith(t + ".")}
    state: dict[str, int] = {}
    cycles = []

    def visit(node: str, stack: list[str]) -> None:
        state[node] = 1
        for nxt in sorted(graph[node]):
            if state.get(nxt) == 1:
                cycles.append(" -> ".join(stack[stack.index(nxt):] + [nxt]))
            elif nxt not in state:
                visit(nxt, stack + [nxt])
        state[node] = 2

    for name in sorted(graph):
        if name not in state:
            visit(name, [name])
    assert cycles == []
