"""`cascade report`: one self-contained HTML page, opened in real headless Chromium."""

from __future__ import annotations

import base64
import contextlib
import io
import os
import re
import shutil
import signal
import subprocess
import tempfile
from html.parser import HTMLParser
from pathlib import Path

import numpy as np
import pytest
import xarray as xr
from matplotlib import image as mpimg

from pipeline.cli import main
from tests.chromium import CHROMIUM_ARGS

CHROMIUM_FLAGS = ("--headless", *CHROMIUM_ARGS)
# Run by the test on a copy of the report (the report itself has no script): after the page's
# load event, record whether Chromium decoded each image, so --dump-dom shows it.
DECODE_PROBE = """<script>
window.addEventListener('load', function () {
  document.querySelectorAll('img').forEach(function (img) {
    img.setAttribute('data-probe-width', String(img.naturalWidth));
    img.setAttribute('data-probe-height', String(img.naturalHeight));
  });
  document.body.setAttribute('data-probe-done', 'yes');
});
</script>"""


def _own_processes(marker: str) -> list[int]:
    """PIDs whose command line names our private profile directory."""
    pids = []
    for proc in Path("/proc").iterdir():
        if not proc.name.isdigit():
            continue
        try:
            cmd = (proc / "cmdline").read_bytes()
        except OSError:
            continue
        if marker.encode() in cmd:
            pids.append(int(proc.name))
    return pids


def run_chromium(binary: str, *args: str, timeout: float = 120.0) -> subprocess.CompletedProcess:
    """One headless Chromium run with a fresh profile; every process it started is ended."""
    profile = tempfile.mkdtemp(prefix="cascade-chromium-")
    cmd = [binary, *CHROMIUM_FLAGS, f"--user-data-dir={profile}", *args]
    proc = subprocess.Popen(
        cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, start_new_session=True
    )
    try:
        out, err = proc.communicate(timeout=timeout)
    finally:
        with contextlib.suppress(ProcessLookupError):
            os.killpg(proc.pid, signal.SIGKILL)  # its own session: only what it started
        proc.wait()
        for pid in _own_processes(profile):  # helpers that left the session, if any
            with contextlib.suppress(ProcessLookupError):
                os.kill(pid, signal.SIGKILL)
        shutil.rmtree(profile, ignore_errors=True)
    assert not _own_processes(profile)
    return subprocess.CompletedProcess(cmd, proc.returncode, out, err)


class _Resources(HTMLParser):
    """Every URL-bearing attribute and every <img> of a document."""

    def __init__(self) -> None:
        super().__init__()
        self.urls: list[tuple[str, str, str]] = []
        self.images: list[dict[str, str]] = []

    def handle_starttag(self, tag, attrs):
        a = {k: v or "" for k, v in attrs}
        for key in ("src", "href", "srcset", "poster", "data", "action", "background"):
            if key in a:
                self.urls.append((tag, key, a[key]))
        if tag == "img":
            self.images.append(a)


@pytest.fixture(scope="module")
def mc_report(figure_runs, tmp_path_factory):
    """The Monte-Carlo run's report, written by `cascade report STORE` to its default path."""
    where = tmp_path_factory.mktemp("report")
    store = where / "fig-montecarlo.zarr"
    shutil.copytree(figure_runs["montecarlo"], store)
    return where, store


def test_report_default_path_is_beside_the_store(mc_report, capsys):
    where, store = mc_report
    assert main(["report", str(store)]) == 0
    assert capsys.readouterr().out.strip() == f"report: {where / 'fig-montecarlo.html'}"


@pytest.fixture(scope="module")
def mc_html(mc_report):
    where, store = mc_report
    path = where / "fig-montecarlo.html"
    if not path.exists():  # when the default-path test was deselected
        assert main(["report", str(store), "-o", str(path)]) == 0
    return path


def test_report_tables_hold_the_runs_numbers(figure_runs, mc_html):
    text = mc_html.read_text()
    raw = xr.open_zarr(figure_runs["montecarlo"], group="imf").load()
    root = xr.open_zarr(figure_runs["montecarlo"])
    attrs = root.attrs
    for key in ("spec_hash", "git_revision", "created", "finished", "package_version"):
        assert attrs[key] in text, key
    assert "name = &quot;fig-montecarlo&quot;" in text  # the spec, escaped
    assert "prune_level = 8" in text
    start = text.index("<h2>What forms planetesimals")
    forming_section = text[start : text.index("<h2>", start + 4)]  # not the error-bars table
    rows = re.findall(r"<tr><td class=\"l\">([0-9.e-]+)</td><td class=\"l\">(\w+)</td>"
                      r"<td>(\d+)</td><td>(\d+)</td><td>(\d+)</td>", forming_section)  # fmt: skip
    assert len(rows) == raw.sizes["St_L"] * raw.sizes["threshold"]
    for st, t, evaluated, admissible, forming in rows:
        sub = raw.sel(St_L=float(st), threshold=t)
        assert int(evaluated) == int(sub["in_budget"].sum())
        assert int(admissible) == int(sub["has_admissible_peak"].sum())
        assert int(forming) == int(sub["forming"].sum())  # docs/thresholds.md#forming
    n = xr.open_zarr(figure_runs["montecarlo"], group="cascade")["n_samples"].values
    assert f"<td>{int(n[0].sum()):,}</td>" in text  # the samples-per-level table's total
    for kind in ("joint-pdf", "imf", "peaks", "concentration", "settling", "diameter"):
        assert f'id="fig-{kind}"' in text, kind
    # the over_mass_limit column is explained right below its table
    from pipeline.figures.report import OVER_MASS_LIMIT_NOTE

    table_end = text.index("</table>", text.index("peak above mass-loading limit"))
    assert text[table_end + len("</table>") :].lstrip().startswith(OVER_MASS_LIMIT_NOTE)


def test_report_is_self_contained_and_every_image_decodes_in_chromium(mc_html, tmp_path, chromium):
    html_text = mc_html.read_text()
    parsed = _Resources()
    parsed.feed(html_text)
    assert len(parsed.images) == 6
    for tag, key, url in parsed.urls:
        assert url.startswith("data:") or url.startswith("#"), (tag, key, url[:60])
    assert "url(" not in html_text and "@import" not in html_text
    for img in parsed.images:  # each embedded PNG is a real image of the stated kind
        data = base64.b64decode(img["src"].split(",", 1)[1], validate=True)
        pixels = mpimg.imread(io.BytesIO(data), format="png")
        assert pixels.shape[0] > 200 and pixels.shape[1] > 300

    probe = tmp_path / "probe.html"
    probe.write_text(html_text.replace("</body>", DECODE_PROBE + "</body>"))
    dom = run_chromium(chromium, "--virtual-time-budget=10000", "--dump-dom", probe.as_uri())
    assert dom.returncode == 0, dom.stderr.decode()[-2000:]
    seen = _Resources()
    seen.feed(dom.stdout.decode())
    assert 'data-probe-done="yes"' in dom.stdout.decode()
    assert len(seen.images) == 6
    for img in seen.images:
        assert int(img["data-probe-width"]) > 300, img.get("alt")
        assert int(img["data-probe-height"]) > 200, img.get("alt")
    assert all(u.startswith(("data:", "#")) for _, _, u in seen.urls)

    shot = tmp_path / "shot.png"
    done = run_chromium(
        chromium, "--window-size=1200,1600", f"--screenshot={shot}", mc_html.as_uri()
    )
    assert done.returncode == 0, done.stderr.decode()[-2000:]
    pixels = mpimg.imread(shot)
    assert pixels.shape[:2] == (1600, 1200)
    gray = pixels[..., :3].mean(axis=-1)
    # not blank: a white page with dark text and table rules
    assert (gray < 0.3).mean() > 0.005 and (gray > 0.9).mean() > 0.5
    assert np.unique(np.round(gray, 2)).size > 20
