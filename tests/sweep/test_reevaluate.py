"""Stores of another evaluation version: recognised, never resumed into, re-evaluated from their
cube without solving (docs/thresholds.md#versions)."""

from __future__ import annotations

import shutil
import warnings
from pathlib import Path

import numpy as np
import pytest
import xarray as xr

import pipeline
from pipeline.cli import main
from pipeline.model import forming
from pipeline.store import catalog, imf_attrs, imf_names, integrity, run_store, zarr_io
from pipeline.sweep.reuse import reevaluate_store
from pipeline.sweep.runner import run_sweep
from pipeline.sweep.spec import parse_spec
from tests.conftest import FIGURE_RUN
from tests.golden import store_digest
from tests.store_helpers import as_older_store

SPEC = FIGURE_RUN.format(name="fig-exact", method="exact", montecarlo="")  # figure_runs' spec
#: the variables evaluation version 2 added: a version-1 store has none of them
V2_ONLY = (
    "has_forming_probability",
    "has_admissible_peak",
    "rate_in_band",  # (stored as "forming" since version 3: pipeline.store.imf_names)
    "N_peak_unrestricted",
    "D_peak_unrestricted_km",
    "Phibar_peak_unrestricted",
    "Mdot_ratio_unrestricted",
)


@pytest.fixture
def fresh(figure_runs) -> Path:
    """A finished exact run with this code (the session's, read-only: tests copy it)."""
    return Path(figure_runs["exact"])


def _as_version_2(fresh: Path, into: Path) -> Path:
    """A copy of ``fresh`` laid out as evaluation version 2 wrote it: ``forming`` stored as
    ``rate_in_band``, and ``forms_planetesimals`` beside it (= ``has_admissible_peak``), each
    with its checksum in the manifest; the store predates the layout record (its arrays differ
    from the template's)."""
    store = into / fresh.name
    shutil.copytree(fresh, store)
    imf = store / "imf"
    (imf / "forming").rename(imf / "rate_in_band")  # a zarr v3 array is its directory
    shutil.copytree(imf / "has_admissible_peak", imf / "forms_planetesimals")
    root = zarr_io.open_root(store, mode="r+")
    attrs = dict(root["imf"].attrs)
    attrs["evaluation_version"] = 2
    root["imf"].attrs.clear()
    root["imf"].attrs.update(attrs)
    as_older_store(store, layout=True)
    man = root["integrity"]
    names = [str(v) for v in np.asarray(man["imf_variable"][:]).ravel()]
    sums = np.asarray(man["imf_checksum"][:])
    renamed = ["rate_in_band" if n == "forming" else n for n in names]
    integrity.replace_imf_manifest(store, [*renamed, "forms_planetesimals"])
    sums = np.concatenate([sums, sums[:, [names.index("has_admissible_peak")]]], axis=1)
    zarr_io.open_array(store, "integrity/imf_checksum")[:] = sums
    zarr_io.consolidate(store)
    assert not integrity.verify_store(store)[0]  # a consistent version-2 store
    return store


def _as_version_1(fresh: Path, into: Path) -> Path:
    """A copy of ``fresh`` laid out as evaluation version 1 wrote it: no version attribute, no
    version-2 variables, ``forms_planetesimals`` meaning "some level has I_P > 0"."""
    store = _as_version_2(fresh, into)
    root = zarr_io.open_root(store, mode="r+")
    group = root["imf"]
    forms = np.asarray(group["has_forming_probability"][:])
    group["forms_planetesimals"][:] = forms
    for name in V2_ONLY:
        del group[name]
    attrs = dict(group.attrs)
    for key in ("evaluation_version", "model_threshold_location", "model_peak_rule"):
        attrs.pop(key, None)
    group.attrs.clear()
    group.attrs.update(attrs)
    # a version-1 store predates the layout checksums (metadata, coordinates, group attributes),
    # the provenance checksums and the declaration of its records
    as_older_store(store, layout=True)
    # the manifest of a version-1 store lists version 1's variables, with their checksums
    man = root["integrity"]
    names = [str(v) for v in np.asarray(man["imf_variable"][:]).ravel()]
    sums = np.asarray(man["imf_checksum"][:])
    keep = [k for k, n in enumerate(names) if n not in V2_ONLY]
    integrity.replace_imf_manifest(store, [names[k] for k in keep])
    sums = sums[:, keep]
    col = [names[k] for k in keep].index("forms_planetesimals")
    for i in range(sums.shape[0]):
        sums[i, col] = integrity.content_checksum(np.asarray(forms[i], dtype=bool))
    zarr_io.open_array(store, "integrity/imf_checksum")[:] = sums
    zarr_io.consolidate(store)
    assert not integrity.verify_store(store)[0]  # a consistent version-1 store
    return store


def test_old_store_is_recognised_refused_and_reported(fresh, tmp_path, capsys):
    old = _as_version_1(fresh, tmp_path)
    assert imf_attrs.store_evaluation_version(old) == 1
    # the reader derives the three facts the same way and knows the old thresholds
    params = imf_attrs.model_parameters_of(dict(zarr_io.open_root(old, mode="r")["imf"].attrs))
    assert params.threshold_location == "reference"
    from pipeline.store.reader import open_reader

    derived, stored = open_reader(old).peaks(), open_reader(fresh).peaks()
    for name in (*imf_names.STORED_FACTS.values(), "over_mass_limit"):
        np.testing.assert_array_equal(derived[name].values, stored[name].values, err_msg=name)
    before = dict(zarr_io.open_root(old, mode="r").attrs)
    # refused by the read-only checks, before a cluster is started or anything is written
    with pytest.raises(run_store.RunStoreError, match=r"evaluation version 1.*reevaluate"):
        run_sweep(parse_spec(SPEC), tmp_path, catalog_dir=tmp_path / "catalog")
    assert dict(zarr_io.open_root(old, mode="r").attrs) == before  # refused: nothing written
    assert main(["verify", str(old)]) == 0  # intact, and said to be of the old version
    assert "evaluation version 1" in capsys.readouterr().out
    catalog.register_run(
        "fig-exact",
        str(before["spec_hash"]),
        "exact",
        catalog.CatalogRun(
            store=str(old), status="complete", created="", finished="", package_version=""
        ),
        tmp_path / "catalog",
    )
    assert main(["catalog", "--catalog", str(tmp_path / "catalog"), "list"]) == 0
    assert "evaluation v1: reevaluate" in capsys.readouterr().out
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        pipeline.open_run(str(old))
    assert any("evaluation version 1" in str(w.message) for w in caught)


def test_reevaluation_reads_the_cube_and_solves_nothing(fresh, tmp_path, monkeypatch, capsys):
    old = _as_version_1(fresh, tmp_path)
    cube_before = store_digest(old, groups=("cascade",))

    def no_solving(*_a, **_k):
        raise AssertionError("the exact solver ran during a re-evaluation")

    monkeypatch.setattr("pipeline.model.exact.exact_levels", no_solving)
    assert main(["reevaluate", str(old)]) == 0
    out = capsys.readouterr().out
    assert f"evaluation version 1 -> {forming.EVALUATION_VERSION}" in out
    assert "forming planetesimals" in out
    assert imf_attrs.store_evaluation_version(old) == imf_attrs.EVALUATION_VERSION
    assert store_digest(old, groups=("cascade",)) == cube_before  # the cube is only read
    # the same numbers as the run that wrote them with this code
    assert store_digest(old, groups=("imf",)) == store_digest(fresh, groups=("imf",))
    damage, done = integrity.verify_store(old)
    assert not damage and bool(done["imf"].all())
    history = zarr_io.open_root(old, mode="r").attrs["reevaluations"]
    assert history[-1]["from_evaluation_version"] == 1
    assert history[-1]["to_evaluation_version"] == imf_attrs.EVALUATION_VERSION
    # the rate band is part of what forming means; the re-evaluated store states it
    ds = xr.open_zarr(old, group="imf")
    assert ds.attrs["model_rate_band_min"] == 0.01 and ds.attrs["model_rate_band_max"] == 100.0


def test_reevaluating_a_locked_store_is_refused(fresh, tmp_path):
    from pipeline.store import lock

    old = _as_version_1(fresh, tmp_path)
    with lock.acquire(old), pytest.raises(lock.StoreLockedError):
        reevaluate_store(old)
    assert imf_attrs.store_evaluation_version(old) == 1


def test_a_version_2_store_reads_as_the_current_one_and_is_brought_up_to_date(
    fresh, tmp_path, capsys
):
    """Evaluation version 3 renamed the stored facts (pipeline.store.imf_names): the reader
    gives the same facts and summary for a version-2 store, and `cascade reevaluate` rewrites
    it with the new names and the same values."""
    from pipeline.store.reader import RunReader

    old = _as_version_2(fresh, tmp_path)
    assert imf_attrs.store_evaluation_version(old) == 2
    raw = xr.open_zarr(old, group="imf")
    assert "rate_in_band" in raw and "forms_planetesimals" in raw and "forming" not in raw
    with RunReader(old) as derived, RunReader(fresh) as current:
        a, b = derived.peaks(), current.peaks()
        for name in (*imf_names.STORED_FACTS.values(), "forms", "over_mass_limit"):
            np.testing.assert_array_equal(a[name].values, b[name].values, err_msg=name)
        summary_old, summary_new = derived.summary(), current.summary()
    assert summary_old.pop("evaluation_version") == 2
    assert summary_new.pop("evaluation_version") == forming.EVALUATION_VERSION
    assert summary_old == summary_new
    assert main(["reevaluate", str(old)]) == 0
    assert f"evaluation version 2 -> {forming.EVALUATION_VERSION}" in capsys.readouterr().out
    new = xr.open_zarr(old, group="imf")
    assert "forming" in new and not set(imf_names.RETIRED) & set(new.variables)
    assert "rate_in_band" not in new
    assert store_digest(old, groups=("imf",)) == store_digest(fresh, groups=("imf",))
