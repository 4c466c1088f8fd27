"""`cascade plot`: every kind from the command line, selectors checked against the run."""

from __future__ import annotations

import shutil

import pytest

from pipeline.cli import main
from pipeline.store import run_store, zarr_io

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


def run_cli(capsys, *argv: str) -> tuple[int, str, str]:
    code = main(list(argv))
    out, err = capsys.readouterr()
    return code, out, err


@pytest.mark.parametrize(
    ("kind", "suffix", "magic"),
    [
        ("joint-pdf", ".png", PNG_MAGIC),
        ("imf", ".pdf", b"%PDF"),
        ("peaks", ".svg", b"<?xml"),
        ("concentration", ".png", PNG_MAGIC),
        ("settling", ".png", PNG_MAGIC),
        ("diameter", ".png", PNG_MAGIC),
    ],
)
def test_every_kind_writes_its_format(figure_runs, tmp_path, capsys, kind, suffix, magic):
    out = tmp_path / f"fig{suffix}"
    code, stdout, err = run_cli(capsys, "plot", kind, str(figure_runs["exact"]), "-o", str(out))
    assert code == 0, err
    assert out.read_bytes().startswith(magic)
    assert f"wrote {out}" in stdout
    assert "defaults chosen: " in stdout  # nothing was selected, so every default is said


def test_given_selectors_are_used_and_not_reported_as_defaults(figure_runs, tmp_path, capsys):
    out = tmp_path / "j.png"
    code, stdout, err = run_cli(
        capsys, "plot", "joint-pdf", str(figure_runs["montecarlo"]), "--St-L", "0.01",
        "--alpha", "1e-3", "--F-rho", "10", "--A-ratio", "3", "--F-beta", "0.1",
        "--threshold", "nominal", "--level", "4", "-o", str(out),
    )  # fmt: skip
    assert code == 0, err
    assert "defaults chosen" not in stdout
    assert out.stat().st_size > 1000


def test_kinds_without_a_run(tmp_path, capsys):
    out = tmp_path / "c.png"
    code, stdout, err = run_cli(
        capsys, "plot", "concentration", "--St-L", "0.04,0.01", "--alpha", "1e-4,1e-3",
        "--ell-km", "100", "--region", "outer", "-o", str(out),
    )  # fmt: skip
    assert code == 0, err
    assert out.read_bytes().startswith(PNG_MAGIC)
    assert "defaults chosen" not in stdout  # St_L, alpha and the scales were all given
    code, _, err = run_cli(capsys, "plot", "settling", "-o", str(tmp_path / "s.png"))
    assert code == 0, err


@pytest.mark.parametrize("number", ["1", "2", "5", "9"])
def test_kinds_have_no_numbers_that_read_as_hc20_figures(tmp_path, capsys, number):
    # "cascade plot 5" used to draw the settling figure, HC20's Fig. 11, not its Fig. 5
    code, stdout, err = run_cli(capsys, "plot", number, "-o", str(tmp_path / "x.png"))
    assert code == 2 and stdout == ""
    assert f"unknown figure kind {number!r}" in err and "concentration" in err
    assert list(tmp_path.iterdir()) == []


BAD = [
    (["--alpha", "2e-4"], "--alpha 0.0002: not in run 'fig-exact' (values: 0.0001, 0.001)"),
    (["--St-L", "0.5"], "--St-L 0.5: not in run 'fig-exact' (values: 0.01, 0.04)"),
    (["--threshold", "strict"], "--threshold strict: not in run 'fig-exact' (values: nominal,"),
    (["--F-rho", "abc"], "--F-rho: not a number: 'abc'"),
    (["--level", "40"], "--level 40: not in run 'fig-exact' (levels 1..12)"),
    (["--panels", "alpha"], "--panels does not apply to figure kind 'joint-pdf'"),
    (["--ell-km", "10"], "--ell-km does not apply to figure kind 'joint-pdf'"),
    (["--alpha", "1e-4,1e-3"], "--alpha takes one value for figure kind 'joint-pdf'"),
    (["--F-rho", "10", "--A-ratio", "30"], "no evaluated combination matches"),
]


@pytest.mark.parametrize(("extra", "message"), BAD)
def test_bad_selectors_one_line_exit_2_nothing_written(
    figure_runs, tmp_path, capsys, extra, message
):
    out = tmp_path / "bad.png"
    code, stdout, err = run_cli(
        capsys, "plot", "joint-pdf", str(figure_runs["exact"]), *extra, "-o", str(out)
    )
    assert code == 2
    assert stdout == ""
    assert err.count("\n") == 1 and err.startswith("cascade: error: ")
    assert message in err, err
    assert list(tmp_path.iterdir()) == []


def test_bad_kind_output_and_missing_run(figure_runs, tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    cases = [
        (["plot", "histogram", str(figure_runs["exact"]), "-o", "x.png"], "unknown figure kind"),
        (["plot", "imf", str(figure_runs["exact"]), "-o", "x.jpg"], "unsupported extension"),
        (["plot", "imf", str(figure_runs["exact"]), "-o", "no/such/x.png"], "does not exist"),
        (["plot", "imf", "nowhere.zarr", "-o", "x.png"], "nowhere.zarr: no run store at that"),
        (["plot", "imf", "-o", "x.png"], "figure kind 'imf' needs a RUN"),
        (["report", "nowhere", "-o", "r.html"], "nowhere: no run store at that path"),
        (["report", str(figure_runs["exact"]), "-o", "r.txt"], "give a .html file name"),
    ]
    for argv, message in cases:
        code, stdout, err = run_cli(capsys, *argv)
        assert code == 2, argv
        assert stdout == ""
        assert err.count("\n") == 1 and message in err, (argv, err)
    assert list(tmp_path.iterdir()) == []


def test_an_incomplete_run_is_refused(figure_runs, tmp_path, capsys):
    store = tmp_path / "partial.zarr"
    shutil.copytree(figure_runs["montecarlo"], store)
    zarr_io.open_root(store)["imf"].attrs["complete_St_L"] = [0.04]  # 0.01 not evaluated
    run_store.set_status(store, "running")
    before = sorted(p.name for p in tmp_path.iterdir())
    for argv in (
        ["plot", "peaks", str(store), "-o", str(tmp_path / "p.png")],
        ["report", str(store), "-o", str(tmp_path / "r.html")],
        ["report", str(store)],
    ):
        code, stdout, err = run_cli(capsys, *argv)
        assert code == 2 and stdout == ""
        assert err.count("\n") == 1
        assert "is not complete (status 'running'" in err and "evaluated for 1 of 2" in err
    # nothing written but the store's lock file, which a reader opens to hold the store shared
    # (docs/security.md#readers-and-writers); a store that `cascade run` wrote has it already
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted([*before, "partial.lock"])
