"""`cascade paper`: the page of HC20's figures and claims, on tiny deterministic paper sweeps."""

from __future__ import annotations

import base64
import html
import io
import re
import textwrap
from html.parser import HTMLParser

import pytest
from matplotlib import image as mpimg

from pipeline.analysis.claims import Runs
from pipeline.analysis.verdict_rules import RULES
from pipeline.cli import main
from pipeline.figures.paper import paper_figures, write_paper
from pipeline.store.reader import open_reader

TINY = """
name = "{name}"
[cascade]
method = "exact"
St_L = [0.04, 0.01]
levels = 10
bins = 60
log10_range = [-10.0, 10.0]
[nebula]
region = "{region}"
alpha = [1e-4, 1e-3]
F_rho = [0.3, 1, 10]
A_ratio = [1, 10]
F_beta = [1, 0.1]
thresholds = ["nominal", "relaxed"]
"""


class _Images(HTMLParser):
    def __init__(self) -> None:
        super().__init__()
        self.images: list[dict[str, str]] = []
        self.urls: list[str] = []

    def handle_starttag(self, tag, attrs):
        a = {k: v or "" for k, v in attrs}
        self.urls += [a[k] for k in ("src", "href") if k in a]
        if tag == "img":
            self.images.append(a)


@pytest.fixture(scope="module")
def paper_sweeps(tmp_path_factory, dask_inproc):
    """Tiny paper-inner/paper-outer specs and their finished runs in a catalog."""
    from pipeline.sweep.runner import run_sweep
    from pipeline.sweep.spec import parse_spec

    root = tmp_path_factory.mktemp("paper")
    sweeps = root / "sweeps"
    sweeps.mkdir()
    for name, region in (("paper-inner", "inner"), ("paper-outer", "outer")):
        text = textwrap.dedent(TINY).format(name=name, region=region)
        (sweeps / f"{name}.toml").write_text(text)
        run_sweep(
            parse_spec(text), root / "results", catalog_dir=root / "catalog", client=dask_inproc
        )
    return root


def test_paper_reuses_catalog_runs_and_writes_every_figure_and_claim(paper_sweeps, capsys):
    root = paper_sweeps
    stores_before = sorted(p.name for p in (root / "results").iterdir())
    out = root / "page"
    code = main(
        ["paper", "--sweeps", str(root / "sweeps"), "--catalog", str(root / "catalog"),
         "--store", str(root / "results"), "--out", str(out)]
    )  # fmt: skip
    stdout = capsys.readouterr().out
    assert code == 0
    assert "running" not in stdout  # both runs were in the catalog with the same spec hash
    assert sorted(p.name for p in (root / "results").iterdir()) == stores_before
    text = (out / "paper.html").read_text()
    assert text.count("reused from the catalog") == 2
    figures = paper_figures()
    for pf in figures:  # every HC20 figure 2-11, as PNG and PDF and on the page
        assert (out / f"{pf.key}.png").read_bytes().startswith(b"\x89PNG")
        assert (out / f"{pf.key}.pdf").read_bytes().startswith(b"%PDF")
        assert f'id="{pf.key}"' in text
    numbers = {int(re.match(r"Fig\. (\d+)", pf.hc20).group(1)) for pf in figures}
    assert numbers == set(range(2, 12))
    parsed = _Images()
    parsed.feed(text)
    assert len(parsed.images) == len(figures)
    for img in parsed.images:  # each embedded image decodes
        pixels = mpimg.imread(io.BytesIO(base64.b64decode(img["src"].split(",", 1)[1])))
        assert pixels.shape[1] > 300
    assert all(u.startswith(("data:", "#")) for u in parsed.urls)  # self-contained
    # every claim, each with a verdict; the rule of each verdict is on the page
    rows = re.findall(r'<tr id="claim-(C\d+)">(.*?)</tr>', text, flags=re.S)
    assert [r[0] for r in rows] == [f"C{i}" for i in range(1, 30)]
    for cid, row in rows:
        verdict = re.search(r'<td class="(reproduced|differs|not-comparable)">', row)
        assert verdict, cid
        # the rule the verdict follows, printed in the row as docs/paper.md#rules states it
        if verdict.group(1) != "not-comparable":
            assert f'<td class="l rule">{html.escape(RULES[cid].text, quote=True)}</td>' in row
        if verdict.group(1) == "differs":
            assert "see below" in row, cid
    # provenance: each run's name and spec hash
    for name in ("paper-inner", "paper-outer"):
        reader = open_reader(name, root / "catalog")
        assert reader.provenance()["spec_hash"][:16] in text
    assert "Total time" in text
    # the claims x choices matrix: every run-dependent claim under all 16 choice sets
    matrix = text.split('<h2 id="choices">', 1)[1].split("<h2>", 1)[0]
    assert "<table class='choices'>" in matrix
    cells = re.findall(r"<tr><td class='l'>(C\d+)</td>(.*?)</tr>", matrix, flags=re.S)
    assert [c for c, _ in cells] == [f"C{i}" for i in [*range(1, 16), *range(20, 27)]]
    # Table 3 (b, c) entry by entry, HC20's beside the project's
    table3 = text.split('<h2 id="table3">', 1)[1].split("<h2", 1)[0]
    assert table3.count("<tr>") == 48 + 1
    for cid, row in cells:
        assert len(re.findall(r'<td class="[a-z-]+" title=', row)) == 16, cid


def test_paper_without_the_outer_run_says_what_is_missing(figure_runs, tmp_path, monkeypatch):
    from pipeline.figures import paper

    # only the outer figures and two inner ones: drawing the rest again would test nothing new
    keep = {"fig-03", "fig-06", "fig-07a", "fig-07b", "fig-08", "fig-10"}
    subset = [pf for pf in paper_figures() if pf.key in keep]
    monkeypatch.setattr(paper, "paper_figures", lambda: subset)
    inner = open_reader(figure_runs["exact"])
    path = write_paper(Runs(inner=inner), tmp_path, choices=False)
    text = path.read_text()
    assert "Not computed: the page was written without it (--no-choices)" in text
    for key in ("fig-06", "fig-07a", "fig-07b", "fig-08"):
        assert f'id="{key}"' in text and not (tmp_path / f"{key}.png").exists()
    assert text.count("the outer sweep is missing") == 4
    assert (tmp_path / "fig-03.png").exists() and (tmp_path / "fig-10.pdf").exists()


def test_bad_paper_arguments_one_line_nothing_written(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "afile").write_text("x")
    cases = [
        (["paper", "--sweeps", str(tmp_path), "--out", "p"], "no paper-inner.toml there"),
        (["paper", "--out", "afile"], "--out afile: is a file, not a directory"),
        (["paper", "--out", "no/such/dir"], "directory no/such does not exist"),
    ]
    for argv, message in cases:
        code = main(argv)
        out, err = capsys.readouterr()
        assert code == 2 and out == ""
        assert err.count("\n") == 1 and err.startswith("cascade: error: ") and message in err, err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["afile"]
