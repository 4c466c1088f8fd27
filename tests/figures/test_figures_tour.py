"""The tutorial notebook (examples/tour.ipynb) runs against a small run and answers correctly."""

from __future__ import annotations

import re
from pathlib import Path

import xarray as xr

ROOT = Path(__file__).resolve().parents[2]
NOTEBOOK = ROOT / "examples" / "tour.ipynb"


def _text(cell) -> str:
    parts = []
    for out in cell.get("outputs", []):
        if out.get("output_type") == "stream":
            parts.append(out["text"])
        elif "data" in out and "text/plain" in out["data"]:
            parts.append(out["data"]["text/plain"])
    return "".join(parts)


def test_tour_notebook_executes_and_its_answers_match_the_run(figure_runs, monkeypatch, tmp_path):
    monkeypatch.setenv("JUPYTER_PLATFORM_DIRS", "1")  # jupyter_core's own migration notice
    monkeypatch.setenv("CASCADE_TOUR_RUN", str(figure_runs["montecarlo"]))
    monkeypatch.setenv("MPLBACKEND", "module://matplotlib_inline.backend_inline")
    import nbformat
    from nbclient import NotebookClient

    nb = nbformat.read(NOTEBOOK, as_version=4)
    NotebookClient(
        nb, timeout=120, kernel_name="python3", resources={"metadata": {"path": str(tmp_path)}}
    ).execute()
    text = "\n".join(_text(c) for c in nb.cells if c.cell_type == "code")
    errors = [o for c in nb.cells for o in c.get("outputs", []) if o["output_type"] == "error"]
    assert not errors

    ds = xr.open_zarr(figure_runs["montecarlo"], group="imf").load()
    # forming as everywhere (docs/thresholds.md#forming), counted here from its ingredients
    peaked = ds.has_admissible_peak
    forms = peaked & (ds.Mdot_ratio >= 1e-2) & (ds.Mdot_ratio <= 1e2)
    assert (forms == ds.forming).all()
    assert int(forms.sum()) < int(peaked.sum())  # else the notebook could count either
    assert f"{int(forms.sum())} forming of {int(peaked.sum())} combinations with an" in text
    nominal = forms.sel(threshold="nominal")
    for alpha in ds.alpha.values:
        n = int(nominal.sel(alpha=alpha).sum())
        assert f"alpha = {alpha:g}: {n} forming" in text
    for t in ds.threshold.values:
        any_st = forms.sel(threshold=t).any(["alpha", "F_rho", "A_ratio", "F_beta"])
        found = [float(s) for s in ds.St_L.values if bool(any_st.sel(St_L=s))]
        answer = f"{min(found):g}" if found else "none forms"
        assert f"smallest forming St_L with {t} thresholds: {answer}" in text
    match = re.search(r"plane at N = (\d+) holds probability ([0-9.]+)", text)
    assert match and 0.99 < float(match.group(2)) <= 1.0
    images = [o for c in nb.cells for o in c.get("outputs", []) if "image/png" in o.get("data", {})]
    assert len(images) == 2
