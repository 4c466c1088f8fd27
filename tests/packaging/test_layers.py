"""Layering (docs/README.md#layers): every rule of the layer diagram, checked on every module's
imports.

    pipeline (open_run, open_runs) ──► analysis, store
    cli  ──►  sweep  ──►  store ──► model
     └──► figures ──► analysis ──► store
    provenance: the ground floor, imported by any layer, importing none

Arrows point at what a layer may import. ``model`` is pure (no Dask, zarr, xarray), ``store``
knows nothing about Dask scheduling, only the runner talks to the scheduler (``distributed``),
nothing imports ``cli``, nothing below it imports the package root (the Python API), and
validating a spec does not load numba. Imports inside functions and under ``TYPE_CHECKING``
count like any other. A module belongs to the longest layer name that prefixes it.

No circle either: the modules' module-level imports (those run when a module is imported,
``TYPE_CHECKING`` blocks included, not those inside functions, which run later) form no cycle,
inside a layer or across layers.
"""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
PACKAGE = ROOT / "pipeline"
ANY = ("*",)

# layer: (pipeline layers it may import, third-party top-level modules it must not import).
# One line per layer; a new layer (e.g. "pipeline.figures": (("pipeline.store",
# "pipeline.model"), ("distributed",))) is one more line, and cli may import every layer.
RULES: dict[str, tuple[tuple[str, ...], tuple[str, ...]]] = {
    # the package root: the Python API (`open_run`, `open_runs`) over the layers it calls
    "pipeline": (("pipeline.analysis", "pipeline.store"), ()),
    "pipeline.cli": (ANY, ()),
    "pipeline.sweep": (("pipeline.store", "pipeline.model"), ()),
    "pipeline.store": (("pipeline.model",), ("distributed",)),
    "pipeline.figures": (
        ("pipeline.analysis", "pipeline.store", "pipeline.model"),
        ("distributed",),
    ),
    # (analysis -> sweep: the pure spec parser and plan, to re-evaluate a stored cube in memory
    # with the run's grid and combinations; analysis never talks to the scheduler)
    "pipeline.analysis": (("pipeline.sweep", "pipeline.store", "pipeline.model"), ("distributed",)),
    "pipeline.model": ((), ("dask", "distributed", "zarr", "xarray")),
    "pipeline.provenance": ((), ("dask", "distributed", "zarr", "xarray", "numpy")),
}
ROOT_PACKAGE = "pipeline"
# Modules every layer may import; they import no layer themselves (their RULES entry is empty).
GROUND_FLOOR = ("pipeline.provenance",)
# The only modules that talk to the Dask scheduler (docs/README.md#architecture: the runner, its
# kernel warm-up, and the cluster backends it connects through).
SCHEDULER_MODULES = ("pipeline.sweep.runner", "pipeline.sweep.warmup", "pipeline.sweep.cluster")
# The radial phase of the runner: it submits one evaluation task per distance.
SCHEDULER_MODULES += ("pipeline.sweep.radial",)
# The cluster package's modules: its sessions, their TLS, the shared-storage check, and the SLURM
# renders (which name distributed's Security type only; the settings schema imports no Dask).
SCHEDULER_MODULES += (
    "pipeline.sweep.cluster.backends",
    "pipeline.sweep.cluster.tls",
    "pipeline.sweep.cluster.storage",
    "pipeline.sweep.cluster.slurm",
)


def module_name(path: Path) -> str:
    rel = path.relative_to(ROOT).with_suffix("")
    parts = rel.parts[:-1] if rel.name == "__init__" else rel.parts
    return ".".join(parts)


MODULES = {module_name(p): p for p in sorted(PACKAGE.rglob("*.py"))}


def layer_of(module: str) -> str | None:
    """The layer of ``module``: the longest name in RULES that is it or a package above it."""
    matches = [layer for layer in RULES if module == layer or module.startswith(layer + ".")]
    return max(matches, key=len) if matches else None


def imported_names(module: str) -> list[str]:
    """Every module named by an import statement anywhere in ``module`` (relative ones resolved)."""
    tree = ast.parse(MODULES[module].read_text())
    is_package = MODULES[module].name == "__init__.py"
    names: list[str] = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names += [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = module.split(".")
                base = base if is_package else base[:-1]
                base = base[: len(base) - (node.level - 1)]
                names.append(".".join([*base, *([node.module] if node.module else [])]))
            elif node.module:
                names.append(node.module)
    return names


def _module_level(tree: ast.Module) -> list[ast.Import | ast.ImportFrom]:
    """Import statements run on importing the module: at its top level or in blocks there
    (``if TYPE_CHECKING:``, ``try:``), not inside a function or a class body's methods."""
    found: list[ast.Import | ast.ImportFrom] = []
    todo: list[ast.stmt] = list(tree.body)
    while todo:
        node = todo.pop()
        if isinstance(node, ast.Import | ast.ImportFrom):
            found.append(node)
        elif isinstance(node, ast.If | ast.Try | ast.With):
            todo += node.body + node.orelse if not isinstance(node, ast.With) else node.body
            if isinstance(node, ast.Try):
                todo += [s for h in node.handlers for s in h.body] + node.finalbody
    return found


def module_level_imports(module: str) -> set[str]:
    """The package's modules that ``module`` imports at module level: ``from a.b import c``
    names the module ``a.b.c`` when there is one, else ``a.b``."""
    tree = ast.parse(MODULES[module].read_text())
    is_package = MODULES[module].name == "__init__.py"
    out: set[str] = set()
    for node in _module_level(tree):
        if isinstance(node, ast.Import):
            out |= {a.name for a in node.names if a.name in MODULES}
            continue
        base = node.module or ""
        if node.level:
            parts = module.split(".")
            parts = parts if is_package else parts[:-1]
            parts = parts[: len(parts) - (node.level - 1)]
            base = ".".join([*parts, *([node.module] if node.module else [])])
        for alias in node.names:
            sub = f"{base}.{alias.name}"
            if sub in MODULES:
                out.add(sub)
            elif base in MODULES:
                out.add(base)
    out.discard(module)
    return out


def import_cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components of more than one module (Tarjan), each sorted."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    cycles: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in sorted(graph.get(v, ())):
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
                cycles.append(sorted(component))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return cycles


def test_the_package_has_no_import_cycle() -> None:
    graph = {m: module_level_imports(m) for m in MODULES}
    cycles = import_cycles(graph)
    assert not cycles, "module-level import cycles: " + "; ".join(" <-> ".join(c) for c in cycles)


def test_the_cycle_check_finds_a_circle() -> None:
    """What the CLI was before issue 35: the parser imports a command, which imports the
    parser (for a type); and the real graph is seen (the parser imports every command)."""
    assert import_cycles({"p": {"run"}, "run": {"p"}, "x": {"p"}}) == [["p", "run"]]
    assert import_cycles({"a": {"b"}, "b": {"c"}, "c": set()}) == []
    parser = module_level_imports("pipeline.cli.parser")
    assert {"pipeline.cli.run", "pipeline.cli.verify", "pipeline.cli.subcommands"} <= parser
    assert "pipeline.cli.subcommands" in module_level_imports("pipeline.cli.run")


def test_every_module_belongs_to_a_layer() -> None:
    for module in MODULES:
        assert layer_of(module), f"{module}: no rule in RULES"


@pytest.mark.parametrize("module", sorted(MODULES))
def test_imports_follow_the_layer_diagram(module: str) -> None:
    layer = layer_of(module)
    assert layer is not None, module
    allowed, forbidden = RULES[layer]
    for name in imported_names(module):
        top = name.split(".")[0]
        if top != ROOT_PACKAGE:
            assert top not in forbidden, f"{module} imports {name}"
            if top == "distributed":
                assert module in SCHEDULER_MODULES, f"{module} talks to the scheduler ({name})"
            continue
        target = layer_of(name)
        if target == layer or (target in GROUND_FLOOR and layer not in GROUND_FLOOR):
            continue  # (the CLI's own modules import each other)
        assert target != "pipeline.cli", f"{module} imports the CLI ({name})"
        assert allowed == ANY or target in allowed, f"{module} ({layer}) may not import {name}"


def test_rules_match_the_diagram() -> None:
    """The table itself: arrows only point down, and model is at the bottom."""
    order = ["pipeline", "pipeline.cli", "pipeline.figures", "pipeline.analysis", "pipeline.sweep"]
    order += ["pipeline.store", "pipeline.model", "pipeline.provenance"]
    for layer, (allowed, _) in RULES.items():
        if allowed == ANY:
            continue
        for target in allowed:
            assert order.index(target) > order.index(layer), (layer, target)
    assert RULES["pipeline.model"][0] == ()
    assert all(RULES[ground][0] == () for ground in GROUND_FLOOR)


def test_nothing_below_the_api_imports_the_package_root() -> None:
    """``pipeline.__version__`` comes from the ground floor: no layer reaches up to the root."""
    for module in MODULES:
        if layer_of(module) in (ROOT_PACKAGE, "pipeline.cli"):
            continue
        assert ROOT_PACKAGE not in imported_names(module), f"{module} imports the package root"


def _run(code: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, timeout=120, cwd=ROOT
    )


def test_importing_the_model_loads_no_storage_or_scheduler_and_prints_nothing() -> None:
    model = sorted(m for m in MODULES if layer_of(m) == "pipeline.model")
    forbidden = RULES["pipeline.model"][1]
    imports = "; ".join(f"import {m}" for m in model)
    out = _run(
        f"import sys; {imports}; "
        f"bad = [m for m in sys.modules if m.split('.')[0] in {forbidden!r}]; "
        "assert not bad, bad"
    )
    assert out.returncode == 0, out.stderr
    assert out.stdout == ""


def test_validating_a_spec_does_not_load_numba() -> None:
    out = _run(
        "import sys; from pipeline.sweep.spec import load_spec; "
        "[load_spec(p) for p in ('sweeps/quickstart.toml', 'sweeps/paper-inner.toml')]; "
        "assert 'numba' not in sys.modules, sorted(m for m in sys.modules if 'numba' in m)"
    )
    assert out.returncode == 0, out.stderr


def test_the_numba_free_check_can_fail() -> None:
    """The probe above really sees numba when a module that compiles kernels is imported."""
    out = _run("import sys, pipeline.model.montecarlo.sampler; assert 'numba' in sys.modules")
    assert out.returncode == 0, out.stderr
