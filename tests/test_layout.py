"""The package's import rules (docs/architecture.md, "What may import what").

Read from the installed package's source with ``ast``, so the rules hold for
lazy (function-level) imports too.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

import gqjax

ROOT = Path(gqjax.__file__).resolve().parent
EXTENSIONS = ("gqjax._engine_ext", "gqjax._reference_ext", "gqjax._version")

# Layers, lowest first: a module may import its own subpackage or any lower
# layer, never a higher one nor a sibling on its own layer.
LAYERS = {
    "gqjax._version": 0, "gqjax.defaults": 0,
    "gqjax.linalg_small": 1, "gqjax.runtime": 1,
    "gqjax.geometry": 2, "gqjax.hands": 2,
    "gqjax.wrench": 3,
    "gqjax.engine": 4,
    "gqjax.baselines": 5,
    "gqjax.metrics": 6,
    "gqjax.plan": 7, "gqjax.sim": 7, "gqjax.common_grasp": 7, "gqjax.io": 7,
    # The public front door and the two public module paths kept as facades.
    "gqjax": 8, "gqjax.reference": 8, "gqjax.validate": 8,
    "gqjax.cli": 9,
}


def _module_names() -> dict:
    out = {}
    for p in ROOT.rglob("*.py"):
        parts = ("gqjax",) + p.relative_to(ROOT).with_suffix("").parts
        if parts[-1] == "__init__":
            parts = parts[:-1]
        out[".".join(parts)] = p
    return out


MODULES = _module_names()


def _imports(path: Path, top_level_only: bool = False) -> set:
    tree = ast.parse(path.read_text())
    nodes = tree.body if top_level_only else ast.walk(tree)
    out = set()
    for node in nodes:
        if isinstance(node, ast.Import):
            out |= {a.name for a in node.names if a.name.startswith("gqjax")}
        elif isinstance(node, ast.ImportFrom) and node.module and node.module.startswith("gqjax"):
            for a in node.names:
                sub = f"{node.module}.{a.name}"
                out.add(sub if sub in MODULES or sub in EXTENSIONS else node.module)
    return out


def _unit(name: str) -> str:
    """The layer unit a module belongs to (its subpackage, or itself)."""
    best = max((u for u in LAYERS if name == u or name.startswith(u + ".")), key=len)
    return best


def test_every_module_has_a_layer():
    missing = [n for n in MODULES if not any(n == u or n.startswith(u + ".") for u in LAYERS)]
    assert not missing, f"modules outside every layer: {missing}"


@pytest.mark.parametrize("name", sorted(MODULES))
def test_no_import_from_a_higher_layer(name):
    me = _unit(name)
    bad = []
    for target in _imports(MODULES[name]):
        if target in EXTENSIONS:
            continue
        other = _unit(target)
        if other == me:
            continue
        if LAYERS[other] >= LAYERS[me]:
            bad.append(f"{target} (layer {LAYERS[other]})")
    assert not bad, f"{name} (layer {LAYERS[me]}) imports {bad}"


def test_engine_internals_stay_inside_the_engine():
    """Outside gqjax/engine/, only the front door ``gqjax.engine`` is imported."""
    bad = [(n, t) for n, p in MODULES.items() if not n.startswith("gqjax.engine")
           for t in _imports(p) if t.startswith("gqjax.engine.")]
    assert not bad, bad


def test_compiled_kernels_only_behind_engine_and_baselines():
    owners = {"gqjax._engine_ext": "gqjax.engine", "gqjax._reference_ext": "gqjax.baselines"}
    bad = [(n, t) for n, p in MODULES.items() for t in _imports(p)
           if t in owners and not n.startswith(owners[t])]
    assert not bad, bad


def test_no_import_cycles_at_module_level():
    graph = {n: {t for t in _imports(p, top_level_only=True) if t in MODULES and t != n}
             for n, p in MODULES.items()}
    # A package importing its own submodules is how subpackages export names;
    # only cycles between distinct modules that do not contain each other count.
    state, cycles = {}, []

    def visit(n, stack):
        state[n] = 1
        for t in graph[n]:
            if t.startswith(n + ".") or n.startswith(t + "."):
                continue
            if state.get(t) == 1:
                cycles.append(stack[stack.index(t):] + [t] if t in stack else [n, t])
            elif t not in state:
                visit(t, stack + [t])
        state[n] = 2

    for n in sorted(graph):
        if n not in state:
            visit(n, [n])
    assert not cycles, cycles


def test_public_module_paths_are_the_implementations():
    """``gqjax.reference`` and ``gqjax.validate`` are contracts: the facades
    expose the very objects of :mod:`gqjax.baselines.reference` and
    :mod:`gqjax.sim.validate`."""
    import gqjax.reference
    import gqjax.validate
    from gqjax.baselines import reference as ref_impl
    from gqjax.sim import validate as sim_impl

    for name in ("pqh_gws", "quickhull_gws", "pqh_ows", "qhull_quality", "minkowski_points",
                 "continuous_boundary_q"):
        assert getattr(gqjax.reference, name) is getattr(ref_impl, name)
    for name in ("simulate", "balanced_squeeze", "protocol_lines", "ValidationResult"):
        assert getattr(gqjax.validate, name) is getattr(sim_impl, name)
    assert set(gqjax.reference.__all__) == set(ref_impl.__all__)


def test_top_level_holds_only_the_front_door():
    """The flat layout is gone: the package root holds the front door, the
    one defaults module, host runtime helpers and the two public facades."""
    top = sorted(p.stem for p in ROOT.glob("*.py"))
    assert top == ["__init__", "_version", "defaults", "linalg_small", "reference", "runtime",
                   "validate"], top
