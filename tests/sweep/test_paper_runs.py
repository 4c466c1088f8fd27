"""The runs behind `cascade paper` (pipeline.sweep.paper_runs): both paper specs read before
anything runs, a catalog run reused only when it is a complete run of exactly that spec, and
otherwise a run computed, announced just before it starts."""

from __future__ import annotations

from pathlib import Path

import pytest

from pipeline.sweep import paper_runs
from pipeline.sweep.runner import RunReport
from pipeline.sweep.spec import SpecError, SweepSpec, parse_spec

ROOT = Path(__file__).resolve().parents[2]


def _stored_spec(store: Path) -> SweepSpec:
    from pipeline.store.run_store import read_attrs

    return parse_spec(str(read_attrs(store)["spec"]))


def test_the_shipped_paper_sweeps_load_by_role() -> None:
    specs = paper_runs.load_paper_specs(ROOT / "sweeps")
    assert list(specs) == [role for role, _ in paper_runs.PAPER_SWEEPS] == ["inner", "outer"]
    assert {role: s.name for role, s in specs.items()} == {
        "inner": "paper-inner",
        "outer": "paper-outer",
    }
    assert [s.nebula.region for s in specs.values()] == ["inner", "outer"]


def test_a_missing_or_invalid_paper_spec_is_named_in_order(tmp_path: Path) -> None:
    with pytest.raises(paper_runs.MissingPaperSweepError) as missing:
        paper_runs.load_paper_specs(tmp_path)
    assert missing.value.file == "paper-inner.toml" and missing.value.directory == tmp_path
    (tmp_path / "paper-inner.toml").write_text((ROOT / "sweeps/paper-inner.toml").read_text())
    with pytest.raises(paper_runs.MissingPaperSweepError) as missing:
        paper_runs.load_paper_specs(tmp_path)
    assert missing.value.file == "paper-outer.toml"
    (tmp_path / "paper-outer.toml").write_text("name = 'paper-outer'\n[cascade]\nbogus = 1\n")
    with pytest.raises(SpecError, match=r"paper-outer\.toml"):
        paper_runs.load_paper_specs(tmp_path)


def test_reusable_run_is_a_complete_run_of_exactly_the_spec(figure_runs) -> None:
    store = figure_runs["exact"]
    catalog_dir = store.parent / "catalog"
    spec = _stored_spec(store)
    reader = paper_runs.reusable_run(spec, catalog_dir)
    assert reader is not None and reader.store == store
    assert reader.provenance()["spec_hash"] == spec.spec_hash
    # the same name with other settings (another spec hash) is not reused
    other = parse_spec(str(spec.canonical_toml()).replace("bins = 100", "bins = 120"))
    assert other.name == spec.name and other.spec_hash != spec.spec_hash
    assert paper_runs.reusable_run(other, catalog_dir) is None
    # a name the catalog does not know, and a catalog that does not exist
    unknown = parse_spec(str(spec.canonical_toml()).replace('"fig-exact"', '"fig-unknown"'))
    assert paper_runs.reusable_run(unknown, catalog_dir) is None
    assert paper_runs.reusable_run(spec, store.parent / "no-catalog") is None


def test_run_or_reuse_reuses_without_running(figure_runs, monkeypatch, tmp_path) -> None:
    store = figure_runs["montecarlo"]
    spec = _stored_spec(store)

    def no_run(*args: object, **kwargs: object) -> RunReport:
        raise AssertionError("a reusable run was computed again")

    monkeypatch.setattr("pipeline.sweep.runner.run_sweep", no_run)
    announced: list[str] = []
    done = paper_runs.run_or_reuse(
        spec,
        tmp_path / "results",
        catalog_dir=store.parent / "catalog",
        before_running=lambda s: announced.append(s.name),
    )
    assert done.reused and done.computed_s is None
    assert done.store == store and done.reader.store == store
    assert announced == [] and not (tmp_path / "results").exists()


def test_run_or_reuse_runs_what_the_catalog_lacks(figure_runs, monkeypatch, tmp_path) -> None:
    existing = figure_runs["exact"]  # stands in for the store the run writes
    spec = _stored_spec(existing)
    calls: list[tuple[SweepSpec, Path, object]] = []
    events: list[str] = []

    def run_sweep(spec: SweepSpec, store_dir: Path, **kwargs: object) -> RunReport:
        events.append("run")
        calls.append((spec, store_dir, kwargs["catalog_dir"]))
        return RunReport(spec.name, existing, spec.spec_hash, wall_s=12.5)

    monkeypatch.setattr("pipeline.sweep.runner.run_sweep", run_sweep)
    empty_catalog = tmp_path / "catalog"
    done = paper_runs.run_or_reuse(
        spec,
        str(tmp_path / "results"),
        catalog_dir=empty_catalog,
        before_running=lambda s: events.append(f"announce {s.name}"),
    )
    assert events == [f"announce {spec.name}", "run"]  # announced before it starts
    assert calls == [(spec, tmp_path / "results", empty_catalog)]
    assert not done.reused and done.computed_s == 12.5
    assert done.store == existing and done.reader.store == existing
