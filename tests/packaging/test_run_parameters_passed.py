"""The figure and analysis layers never fall back to the default model parameters (issue 35
item 3): every call from ``pipeline/figures`` or ``pipeline/analysis`` to a function of
``pipeline.model`` that takes the model parameters (``params``, or one of them by its
``[model]`` name, or the rate band) passes them, so a run with a ``[model]`` table is drawn and
judged with its own thresholds, peak rule, rate band and ``rho_s``.

Found by walking the source (module-level and function-level imports of ``pipeline.model``)
and resolving each called name to the function it is, so a new call is checked without this
test knowing about it.
"""

from __future__ import annotations

import ast
import importlib
import inspect
from collections.abc import Callable, Iterator
from pathlib import Path

import pytest

from pipeline.model.parameters import PARAMETER_NAMES

PACKAGE = Path(__file__).resolve().parents[2] / "pipeline"
LAYERS = ("figures", "analysis")
#: Keyword names by which a model function takes the run's model parameters.
PARAMETER_ARGUMENTS = frozenset({"params", "rate_band", *PARAMETER_NAMES})


def _sources() -> list[Path]:
    return sorted(p for layer in LAYERS for p in (PACKAGE / layer).rglob("*.py"))


def _model_names(tree: ast.Module) -> dict[str, str]:
    """Local name -> dotted target for every import of ``pipeline.model`` in ``tree``."""
    names: dict[str, str] = {}
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            if node.module == "pipeline.model" or node.module.startswith("pipeline.model."):
                for alias in node.names:
                    names[alias.asname or alias.name] = f"{node.module}.{alias.name}"
        elif isinstance(node, ast.Import):
            for alias in node.names:
                if alias.name.startswith("pipeline.model") and alias.asname:
                    names[alias.asname] = alias.name
    return names


def _resolve(dotted: str) -> object | None:
    """The object a dotted name refers to (a module, or an attribute of one)."""
    parts = dotted.split(".")
    for cut in range(len(parts), 0, -1):
        try:
            obj: object = importlib.import_module(".".join(parts[:cut]))
        except ImportError:
            continue
        for attr in parts[cut:]:
            obj = getattr(obj, attr, None)
            if obj is None:
                return None
        return obj
    return None


def _callee(func: ast.expr, names: dict[str, str]) -> str | None:
    if isinstance(func, ast.Name) and func.id in names:
        return names[func.id]
    value = func.value if isinstance(func, ast.Attribute) else None
    if isinstance(func, ast.Attribute) and isinstance(value, ast.Name) and value.id in names:
        return f"{names[value.id]}.{func.attr}"
    return None


def _unpassed(call: ast.Call, fn: Callable[..., object]) -> list[str]:
    """The model-parameter arguments of ``fn`` that ``call`` leaves at their defaults."""
    if any(k.arg is None for k in call.keywords):  # **kwargs: cannot tell, count as passed
        return []
    passed = {k.arg for k in call.keywords}
    missing = []
    for index, p in enumerate(inspect.signature(fn).parameters.values()):
        if p.name not in PARAMETER_ARGUMENTS or p.default is inspect.Parameter.empty:
            continue
        positional = p.kind in (p.POSITIONAL_ONLY, p.POSITIONAL_OR_KEYWORD)
        if p.name in passed or (positional and len(call.args) > index):
            continue
        missing.append(p.name)
    return missing


def _calls() -> Iterator[tuple[str, int, str, list[str]]]:
    for path in _sources():
        tree = ast.parse(path.read_text(), str(path))
        names = _model_names(tree)
        for node in ast.walk(tree):
            if not isinstance(node, ast.Call):
                continue
            dotted = _callee(node.func, names)
            fn = _resolve(dotted) if dotted else None
            if dotted is None or not callable(fn) or inspect.isclass(fn):
                continue
            missing = _unpassed(node, fn)
            rel = str(path.relative_to(PACKAGE.parent))
            yield rel, node.lineno, dotted, missing


def test_the_scan_sees_the_calls_it_guards():
    # The joint-PDF figure's and the explorer's threshold calls are among those checked: if the
    # scan stopped resolving them, the test below would pass for nothing.
    seen = {(path, dotted) for path, _line, dotted, _missing in _calls()}
    assert (
        "pipeline/figures/joint_pdf.py",
        "pipeline.model.thresholds.ram_pressure_threshold",
    ) in seen
    assert (
        "pipeline/figures/explore_data.py",
        "pipeline.model.thresholds.rotation_threshold_coefficient",
    ) in seen


def test_unpassed_finds_a_call_that_leaves_params_at_the_default():
    from pipeline.model import thresholds

    def call(text: str) -> ast.Call:
        node = ast.parse(text, mode="eval").body
        assert isinstance(node, ast.Call)
        return node

    # the joint-PDF figure's call before issue 35
    assert _unpassed(call("f(N, a, F, B, x, f_2)"), thresholds.ram_pressure_threshold) == ["params"]
    assert (
        _unpassed(call("f(N, a, F, B, x, f_2, params=p)"), thresholds.ram_pressure_threshold) == []
    )


@pytest.mark.parametrize("layer", LAYERS)
def test_figure_and_analysis_layers_pass_the_run_parameters(layer):
    bad = [
        f"{path}:{line}: {dotted} without {', '.join(missing)}"
        for path, line, dotted, missing in _calls()
        if missing and path.startswith(f"pipeline/{layer}/")
    ]
    assert not bad, "calls that would use the default model parameters:\n" + "\n".join(bad)
