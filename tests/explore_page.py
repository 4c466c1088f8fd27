"""An explorer page (``cascade explore``) open in the headless Chromium through Playwright: its
console messages, errors and requests, and the Bokeh models the browser tests read and set
(tests/figures/test_explore_browser.py, tests/figures/test_report_browser.py)."""

from __future__ import annotations

import re
from pathlib import Path

from pipeline.figures.explore import MODEL_NAMES

# Screen position (CSS pixels in the page) of every point shown, from the peaks plot's scales.
POINTS_ON_SCREEN = """() => {
  const walk = (v) => {
    if (v.model && v.model.name === 'explore-peaks-figure') return v;
    for (const c of (v.child_views ?? [])) { const f = walk(c); if (f) return f; }
    return null;
  };
  let view = null;
  for (const r of Object.values(Bokeh.index)) view = view ?? walk(r);
  const s = Bokeh.documents[0].get_model_by_name('explore-points');
  const box = view.canvas_view.el.getBoundingClientRect();
  const f = view.frame.bbox;
  return {
    frame: [box.left + f.left, box.top + f.top, box.left + f.right, box.top + f.bottom],
    x: Array.from(s.data.D_peak_km, (d) => box.left + view.frame.x_scale.compute(d)),
    y: Array.from(s.data.Mdot_ratio, (m) => box.top + view.frame.y_scale.compute(m)),
  };
}"""


class OpenPage:
    """A page of ``browser`` at ``path`` with every console message, page error and request."""

    def __init__(self, browser, path: Path) -> None:
        self.path = path
        self.console: list[tuple[str, str]] = []
        self.errors: list[str] = []
        self.requests: list[str] = []
        self.page = browser.new_page()
        self.page.on("console", lambda m: self.console.append((m.type, m.text)))
        self.page.on("pageerror", lambda e: self.errors.append(str(e)))
        self.page.on("request", lambda r: self.requests.append(r.url))
        self.page.goto(path.as_uri())
        self.page.wait_for_function(
            "() => window.Bokeh && Bokeh.documents.length > 0 && Bokeh.documents[0].is_idle",
            timeout=60_000,
        )

    def js(self, code: str, arg=None):
        return self.page.evaluate(code, arg)

    def model(self, name: str, attribute: str):
        return self.js(
            "([n, a]) => { const v = Bokeh.documents[0].get_model_by_name(n)[a];"
            " return (v && v.length !== undefined && typeof v !== 'string') ? Array.from(v) : v; }",
            [name, attribute],
        )

    def column(self, source: str, column: str) -> list:
        return self.js(
            "([n, c]) => Array.from(Bokeh.documents[0].get_model_by_name(n).data[c])",
            [source, column],
        )

    def set_model(self, name: str, attribute: str, value) -> None:
        self.js(
            "([n, a, v]) => { Bokeh.documents[0].get_model_by_name(n)[a] = v; }",
            [name, attribute, value],
        )

    def shown(self) -> int:
        """Points shown, from the points' source, checked against the count the page prints."""
        n = len(self.column(MODEL_NAMES["points"], "combo"))
        text = self.model(MODEL_NAMES["count"], "text")
        assert f'data-shown="{n}"' in text, text
        # the printed count is the rendered text of the count Div
        shown = re.compile(rf"^{n} of \d+ combinations with an IMF peak shown")
        self.page.get_by_text(shown).wait_for()
        return n

    def close(self) -> None:
        self.page.close()
