"""One number for "forming" everywhere (issue 35 item 2, docs/thresholds.md#forming): the
report's table of what forms, its error-bar table, its rate ranges and the explorer's count of
a small run all say what the stored ``forming`` says, counted here from the store alone.

The pages are scanned as the HTML text a user opens, not through the functions that build them.
"""

from __future__ import annotations

import html
import re
from html.parser import HTMLParser

import pytest
import xarray as xr

from pipeline.figures.explore import render_explorer
from pipeline.figures.report import render_report
from pipeline.store.reader import open_reader


class _Tables(HTMLParser):
    """Every ``<table>`` after each ``<h2>``, as rows of cell texts, keyed by the heading."""

    def __init__(self) -> None:
        super().__init__()
        self.tables: dict[str, list[list[str]]] = {}
        self._heading = ""
        self._in_h2 = False
        self._cell: list[str] | None = None
        self._row: list[str] | None = None

    def handle_starttag(self, tag, attrs):
        if tag == "h2":
            self._in_h2, self._heading = True, ""
        elif tag == "table":
            self.tables.setdefault(self._heading, [])
        elif tag == "tr":
            self._row = []
        elif tag in ("td", "th"):
            self._cell = []

    def handle_endtag(self, tag):
        if tag == "h2":
            self._in_h2 = False
        elif tag in ("td", "th") and self._row is not None and self._cell is not None:
            self._row.append("".join(self._cell).strip())
            self._cell = None
        elif tag == "tr" and self._row is not None:
            self.tables[self._heading].append(self._row)
            self._row = None

    def handle_data(self, data):
        if self._in_h2:
            self._heading += data
        elif self._cell is not None:
            self._cell.append(data)


def _column(rows: list[list[str]], starts: str) -> tuple[int, list[list[str]]]:
    header, body = rows[0], rows[1:]
    (k,) = [i for i, h in enumerate(header) if h.startswith(starts)]
    return k, body


def _bounds(text: str) -> tuple[float, float]:
    """``"4.46 – 68.9"`` (or one number when both ends are equal) as two floats."""
    parts = [float(x) for x in text.split("–")]
    return parts[0], parts[-1]


@pytest.fixture(scope="module")
def pages(figure_runs):
    """Per method: the reader, the stored imf group, the report's tables. The exact run has
    forming combinations and admissible peaks outside the band; the Monte-Carlo run has the
    error-bar table (and one admissible peak, which does not form)."""
    out = {}
    for method, store in figure_runs.items():
        reader = open_reader(store)
        raw = xr.open_zarr(store, group="imf", consolidated=False).load()
        tables = _Tables()
        tables.feed(render_report(reader))
        out[method] = (reader, raw, tables.tables)
    return out


WHAT_FORMS = "What forms planetesimals, per St_L and threshold variant"


def _known(raw: xr.Dataset, st: float, t: str) -> int:
    return int(raw["forming"].sel(St_L=st, threshold=t).sum())


@pytest.mark.parametrize("method", ["exact", "montecarlo"])
def test_the_run_has_combinations_that_peak_without_forming(pages, method):
    # otherwise the counts below could agree by accident: some admissible peaks lie outside the
    # band (has_admissible_peak, the legacy forms_planetesimals, counts them)
    _reader, raw, _tables = pages[method]
    assert int(raw["has_admissible_peak"].sum()) > int(raw["forming"].sum())
    if method == "exact":
        assert int(raw["forming"].sum()) > 0


@pytest.mark.parametrize("method", ["exact", "montecarlo"])
def test_report_table_counts_and_ranges_the_stored_forming(pages, method):
    _reader, raw, tables = pages[method]
    forms = tables[WHAT_FORMS]
    k, rows = _column(forms, "forming")
    k_D, _ = _column(forms, "D_peak")
    k_M, _ = _column(forms, "Mdot_pa")
    seen = set()
    for r in rows:
        st, t = float(r[0]), r[1]
        seen.add((st, t))
        assert int(r[k]) == _known(raw, st, t), r
        sel = raw.sel(St_L=st, threshold=t)
        ok = sel["forming"].values.astype(bool)
        if ok.any():  # the ranges are over the forming combinations only
            m = sel["Mdot_ratio"].values[ok]
            lo, hi = _bounds(r[k_M])
            assert lo == pytest.approx(m.min(), rel=5e-3) and hi == pytest.approx(m.max(), rel=5e-3)
            assert lo >= 1e-2 * (1 - 5e-3) and hi <= 1e2 * (1 + 5e-3)
            d = sel["D_peak_km"].values[ok]
            lo, hi = _bounds(r[k_D])
            assert lo == pytest.approx(d.min(), rel=5e-3) and hi == pytest.approx(d.max(), rel=5e-3)
        else:
            assert r[k_M] == r[k_D] == "–"
    assert len(seen) == raw.sizes["St_L"] * raw.sizes["threshold"]


def test_report_error_bar_table_counts_the_same_forming(pages):
    _reader, raw, tables = pages["montecarlo"]
    k, rows = _column(tables[WHAT_FORMS], "forming")
    per_row = {(float(r[0]), r[1]): int(r[k]) for r in rows}
    k, rows = _column(tables["Monte-Carlo error bars"], "forming")
    assert {(float(r[0]), r[1]): int(r[k]) for r in rows} == per_row
    legacy = {key: int(raw["has_admissible_peak"].sel(St_L=key[0], threshold=key[1]).sum())
              for key in per_row}  # fmt: skip
    assert legacy != per_row  # the table the error bars were counted by before


def test_explorer_counts_the_stored_forming(pages):
    reader, raw, _tables = pages["exact"]
    total = int(raw["forming"].sum())
    # the count Div's text, as embedded in the page (HTML-escaped inside the document JSON)
    text = html.unescape(html.unescape(render_explorer(reader)))
    found = re.findall(r"combinations with an IMF peak shown; (\d+) forming \(trusted peak", text)
    assert found and {int(f) for f in found} == {total}
    assert "forming combinations shown" not in text
