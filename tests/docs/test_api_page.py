"""docs/api.md documents exactly the public names: the ``__all__`` of the modules it names as
the Python API (issue 35: the page listed a name no ``__all__`` held and left out three).

Each ``auto*`` directive of the page names an object by where it is defined (so Sphinx finds its
docstring and ``#:`` comment); it counts for the public name whose object it is.
"""

from __future__ import annotations

import importlib
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
API_MD = ROOT / "docs" / "api.md"
#: The modules whose ``__all__`` is the Python API (the page's introduction says so).
MODULES = ("pipeline", "pipeline.store.reader", "pipeline.figures")
#: Public names the page need not show: the version string is the package's metadata.
NOT_ON_THE_PAGE = {("pipeline", "__version__")}
DIRECTIVE = re.compile(r"^\.\. auto(function|class|exception|data|module):: (\S+)", re.MULTILINE)


def _resolve(dotted: str) -> object:
    module, _, name = dotted.rpartition(".")
    return getattr(importlib.import_module(module), name)


def _directives(text: str) -> list[tuple[str, str]]:
    return [(kind, target) for kind, target in DIRECTIVE.findall(text) if kind != "module"]


def _public() -> dict[tuple[str, str], object]:
    out = {}
    for module in MODULES:
        mod = importlib.import_module(module)
        for name in mod.__all__:
            out[(module, name)] = getattr(mod, name)
    return out


def _documents(target: str, public: dict[tuple[str, str], object]) -> list[tuple[str, str]]:
    """The public names that the directive's ``target`` documents: same name, same object."""
    obj = _resolve(target)
    name = target.rpartition(".")[2]
    return [key for key, value in public.items() if key[1] == name and value is obj]


def test_every_documented_module_declares_its_public_names():
    for module in MODULES:
        mod = importlib.import_module(module)
        assert isinstance(mod.__all__, list | tuple) and mod.__all__, module
        missing = [n for n in mod.__all__ if not hasattr(mod, n)]
        assert not missing, f"{module}.__all__ names what it lacks: {missing}"


def test_every_directive_documents_a_public_name():
    public = _public()
    stray = [t for _kind, t in _directives(API_MD.read_text()) if not _documents(t, public)]
    assert not stray, f"docs/api.md documents names outside {', '.join(MODULES)}.__all__: {stray}"


def test_every_public_name_is_on_the_page():
    public = _public()
    covered = {key for _kind, t in _directives(API_MD.read_text()) for key in _documents(t, public)}
    missing = sorted(f"{m}.{n}" for (m, n) in public if (m, n) not in covered | NOT_ON_THE_PAGE)
    assert not missing, f"docs/api.md leaves out public names: {missing}"


@pytest.mark.parametrize(
    ("text", "stray"),
    [
        # a name of pipeline.figures.report, whose __all__ the page does not document
        (".. autofunction:: pipeline.figures.report.default_report_path\n", True),
        (".. autofunction:: pipeline.figures.kinds.make_figure\n", False),
    ],
)
def test_the_check_tells_a_stray_directive(text, stray):
    public = _public()
    assert (not _documents(_directives(text)[0][1], public)) is stray
