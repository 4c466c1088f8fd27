"""Every measured number the documentation states, generated from the benchmarks' saved JSON.

Each benchmark prints one JSON object, saved as ``benchmarks/results/<name>.json``:

    .venv/bin/python benchmarks/imf_eval.py              > benchmarks/results/imf_eval.json
    .venv/bin/python benchmarks/cascade_mc.py            > benchmarks/results/cascade_mc.json
    .venv/bin/python benchmarks/cascade_exact.py         > benchmarks/results/cascade_exact.json
    .venv/bin/python benchmarks/sweep_e2e.py demo        > benchmarks/results/demo.json
    .venv/bin/python benchmarks/sweep_e2e.py paper-inner --reference OLD.zarr \\
                                                         > benchmarks/results/paper_inner.json
    .venv/bin/python benchmarks/store_write.py           > benchmarks/results/store_write.json
    .venv/bin/python benchmarks/lazy_read.py STORE.zarr  > benchmarks/results/lazy_read.json
    .venv/bin/python benchmarks/sweep_e2e.py scaling     > benchmarks/results/scaling.json
    .venv/bin/python benchmarks/report.py STORE.zarr     > benchmarks/results/report.json
    .venv/bin/python benchmarks/error_bars.py sweeps --repeat 2 \\
                                                 > benchmarks/results/error_bars_sweeps.json
    .venv/bin/python benchmarks/error_bars.py memory > benchmarks/results/error_bars_memory.json
    .venv/bin/python benchmarks/sensitivity.py we    > benchmarks/results/sensitivity.json
    .venv/bin/python benchmarks/sweep_e2e.py demo    > benchmarks/results/demo_loaded.json
    .venv/bin/python benchmarks/fresh_install.py --baseline 88ceaf2 \\
                                                 > benchmarks/results/fresh_install.json
    .venv/bin/python benchmarks/sweep_e2e.py paper-inner \\
                                          > benchmarks/results/paper_inner_loaded.json
                                     (while other work loads the machine: the loaded figures)
    .venv/bin/python benchmarks/read_speed.py sweeps/paper-inner.toml SCRATCH \\
                                                 > benchmarks/results/read_speed.json

then ``.venv/bin/python benchmarks/readme_table.py`` rewrites, from those files only:

* the benchmark table of docs/benchmarks.md (between ``<!-- generated:benchmark-table:begin -->``
  and ``<!-- generated:benchmark-table:end -->``) and the other ``generated:NAME`` blocks of the
  pages in :data:`PAGES` (runtimes stated in README.md, the sensitivity table of
  docs/model-parameters.md);
* the ``# generated:NAME:begin`` ... ``# generated:NAME:end`` comment blocks of the shipped
  sweeps: what was measured for that sweep, and what ``cascade validate`` estimates for it (the
  estimate is computed by :func:`pipeline.sweep.cost.estimate_cost` itself, so a comment cannot
  disagree with ``validate``);
* ``pipeline/sweep/measured.py``, the rates and sizes the cost model reads.

``--check`` only reports whether everything is current (exit status 1 and the stale files if
not). A block appears only for a JSON file that exists; no measured number is typed by hand.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Callable
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "benchmarks" / "results"
sys.path.insert(0, str(ROOT))
MEASURED_MODULE = Path("pipeline/sweep/measured.py")


def _g(x: float, digits: int = 2) -> str:
    return f"{x:.{digits}g}"


def _s(x: float) -> str:
    return f"{x:.1f} s" if x < 100 else f"{x:.0f} s"


def _imf_eval(d: dict) -> list[tuple[str, str, str]]:
    return [
        (
            f"IMF evaluation, {d['combinations']} combinations x {d['levels']} levels at "
            f"{d['bins']}^2",
            f"{_s(d['fast_wall_s'])}; {d['ratio']:.0f}x faster per (combination, level) than a "
            "brute-force mask",
            f">= {d['ratio_goal']}x",
        )
    ]


def _cascade_mc(d: dict) -> list[tuple[str, str, str]]:
    return [
        (
            f"Monte-Carlo kernel, {d['bins']}^2 bins, N_max {d['levels']}, N_p "
            f"{d['prune_level']}, one core",
            f"{_g(d['samples_per_s'])} binned samples/s wall, {d['ratio']:.1f}x the numpy "
            f"reference; by CPU time {_g(d['cpu_samples_per_s'])}/s, {d['cpu_ratio']:.1f}x "
            f"(numpy reference {_g(d['reference_cpu_samples_per_s'])}/s; load average "
            f"{d['load_average'][0][0]:.0f})",
            f">= {d['goal_ratio']:.0f}x",
        ),
        (
            f"one Monte-Carlo shard at {d['bins']}^2, N_max {d['levels60']['levels']}",
            f"{d['peak_rss_gb_levels60']:.2f} GB peak",
            "<= 1.5 GB",
        ),
    ]


def _cascade_exact(d: dict) -> list[tuple[str, str, str]]:
    c = d["config"]
    return [
        (
            f"exact solver, {len(c.get('St_L', [])) or 8} St_L x {c['levels']} levels at "
            f"{c['bins']}^2, 2 processes",
            f"{_s(d['wall_s'])}, {d['peak_memory_gb']:.2f} GB peak",
            f"<= {d['goals']['wall_s']:.0f} s, <= {d['goals']['peak_memory_gb']:.0f} GB",
        )
    ]


def _demo(d: dict) -> list[tuple[str, str, str]]:
    return [("`sweeps/quickstart.toml` (the demo sweep)", _s(d["wall_s"]), "<= 2 min")]


def _paper_inner(d: dict) -> list[tuple[str, str, str]]:
    cpu = "stages_cpu_s" in d
    st = d["stages_cpu_s"] if cpu else d["stages_s"]
    lazy = d["lazy_read"]
    rows = [
        (
            "`sweeps/paper-inner.toml` end to end, 2 workers",
            f"{_s(d['wall_s'])} (worker {'CPU' if cpu else 'wall-clock'} seconds: solve "
            f"{st['solve']:.0f}, write {st['write']:.0f}, read {st['read']:.0f}, evaluate "
            f"{st['evaluate']:.0f}); "
            f"evaluate stage alone, reading the cube, {_s(d['evaluate_wall_s'])}; load average "
            f"{d['load_average_before'][0]:.1f}; numpy FFT calibration "
            f"{d['calibration']['fft_convolution_2000x4096_s']:.3f} s",
            "<= 45 s",
        ),
        (
            "`sweeps/paper-inner.toml` store",
            f"{d['store_bytes'] / 1e9:.2f} GB in {d['store_files']} files",
            "<= 1 GB",
        ),
    ]
    if "imf_max_rel_diff_vs_reference" in d:
        worst = max(d["imf_max_rel_diff_vs_reference"].values())
        same = all(d["imf_identical_vs_reference"].values())
        rows.append(
            (
                "`imf` vs the float64 cube of the previous encoding",
                f"max relative difference {_g(worst)}; integer/boolean variables "
                + ("identical" if same else "DIFFERENT"),
                "<= 1e-6",
            )
        )
    rows.append(
        (
            "re-evaluation from the stored cube vs stored `imf`",
            f"max relative difference {_g(max(d['reevaluation_max_rel_diff'].values()))}",
            "<= 1e-6",
        )
    )
    rows.append(_lazy_row(lazy, "paper-inner store of that run"))
    return rows


def _store_write(d: dict) -> list[tuple[str, str, str]]:
    cpu, wall = d["cpu_s_per_plane"], d["wall_s_per_plane"]
    return [
        (
            f"writing one exact-cube plane (2000^2 float32, St_L {d['St_L']:g}, "
            f"{d['planes']} planes, zstd level {d['blosc_level']})",
            f"direct shard writer {cpu['direct'] * 1e3:.0f} ms CPU ({wall['direct'] * 1e3:.0f} ms "
            f"wall), zarr {cpu['zarr'] * 1e3:.0f} ms CPU ({wall['zarr'] * 1e3:.0f} ms wall): "
            f"{d['ratio_cpu']:.2f}x the CPU; files "
            + ("identical" if d["identical_files"] else "DIFFERENT"),
            "same bytes, less CPU",
        )
    ]


def _lazy_row(lazy: dict, where: str) -> tuple[str, str, str]:
    return (
        f"open a run and read one (St_L, N) plane ({where})",
        f"{lazy['open_and_read_s']:.2f} s; {lazy['bytes_read'] / 1e6:.1f} MB read (that "
        f"plane's shard {lazy['plane_shard_bytes'] / 1e6:.1f} MB, metadata "
        f"{lazy['metadata_bytes'] / 1e6:.2f} MB, coordinates "
        f"{lazy['bytes_read_other'] / 1e6:.2f} MB; {lazy['other_planes_read']} other planes)",
        "<= 0.3 s, that plane only",
    )


def _lazy_read(d: dict) -> list[tuple[str, str, str]]:
    return [_lazy_row(d, f"{d['plane_shape'][0]}^2 {d['plane_dtype']} plane, separate run")]


def _scaling(d: dict) -> list[tuple[str, str, str]]:
    return [
        (
            "Monte-Carlo sweep on 2 workers vs 1",
            f"{d['speedup']:.2f}x (the machine itself: {d['machine_speedup_2_processes']:.2f}x "
            "for 2 equal processes)",
            ">= 1.8x",
        )
    ]


def _report(d: dict) -> list[tuple[str, str, str]]:
    r, plots, m = d["report"], d["plots"], d["machine"]
    slowest = max(p["process_wall_s"] for p in plots.values())
    peak = max(p["peak_rss_gb"] for p in plots.values())
    return [
        (
            f"`cascade report` on a paper-inner run ({d['store_size_gb']:.1f} GB store)",
            f"{_s(r['process_wall_s'])}; {r['peak_rss_gb']:.2f} GB peak; "
            f"{r['read_gb']:.2f} GB of the store read; load average "
            f"{m['load_average_1min']:.0f}",
            "<= 60 s; <= 2 GB",
        ),
        (
            "each `cascade plot` on that run (a fresh process each)",
            ", ".join(f"{k} {_s(p['process_wall_s'])}" for k, p in plots.items())
            + f"; slowest {_s(slowest)}; <= {peak:.1f} GB; calibration loop "
            f"{m['calibration_loop_s']:.2f} s",
            "<= 10 s",
        ),
    ]


def _error_bars_sweeps(d: dict) -> list[tuple[str, str, str]]:
    rows = []
    for name, r in d.items():
        if not isinstance(r, dict) or "wall_overhead_best_of" not in r:
            continue
        rows.append(
            (
                f"Monte-Carlo error estimate (G = {r['error_groups']}), `sweeps/{name}.toml`, "
                f"with vs without (`error_groups = 1`), best of {d['repeat']}",
                f"wall {_s(min(r['wall_s_with_errors']))} vs {_s(min(r['wall_s_without_errors']))}"
                f" ({100 * r['wall_overhead_best_of']:+.0f}%); CPU "
                f"{100 * r['cpu_overhead_best_of']:+.0f}%",
                "<= +25% wall",
            )
        )
    return rows


def _error_bars_memory(d: dict) -> list[tuple[str, str, str]]:
    return [
        (
            f"evaluate task with vs without the error estimate ({d['bins']}^2 bins, "
            f"{d['levels']} levels, {d['shards']} shards of {d['cascades_per_shard']} cascades, "
            f"G = {d['error_groups']})",
            f"peak RSS {d['evaluate_peak_rss_gb_with']:.2f} vs "
            f"{d['evaluate_peak_rss_gb_without']:.2f} GB ({d['memory_ratio']:.2f}x); wall "
            f"{d['evaluate_time_ratio']:.2f}x",
            "<= 1.5x memory",
        )
    ]


def _sensitivity(d: dict) -> list[tuple[str, str, str]]:
    rows = []
    for dim, names in (
        ("We_star", "inner-baseline, inner-We3, inner-We10"),
        ("gamma", "inner-gamma0.2, inner-baseline, inner-gamma0.4"),
    ):
        if f"{dim}_wall_s_total" not in d:
            continue
        walls = ", ".join(f"{k} {_s(v)}" for k, v in d["wall_s"].items() if k in names)
        rows.append(
            (
                f"`sweeps/sensitivity/` {dim} series ({names}), each a fresh `run_sweep`",
                f"{_s(d[f'{dim}_wall_s_total'])} in all ({walls}); load average "
                f"{d['loadavg_before'][0]:.1f}",
                "<= 5 min in all" if dim == "We_star" else "(no goal)",
            )
        )
    return rows


def _demo_loaded(d: dict) -> list[tuple[str, str, str]]:
    return [
        (
            "`sweeps/quickstart.toml` end to end, 2 workers, the machine loaded by other work",
            f"{_s(d['wall_s'])}; load average {d['load_average_before'][0]:.1f} before, "
            f"{d['load_average_after'][0]:.1f} after",
            "(the loaded figure)",
        )
    ]


def _venv_size(demo: dict) -> str:
    """The ``.venv`` size, with what it is made of when the benchmark recorded it."""
    text = f"{demo['venv_mb']} MB"
    if "pycache_mb" in demo:
        largest = ", ".join(
            f"{name} {mb:.0f}" for name, mb in list(demo["distributions_mb"].items())[:6]
        )
        text += (
            f", {demo['pycache_mb']:.0f} MB of it the bytecode Python wrote while the demo ran; "
            f"largest distributions [MB]: {largest}; {demo['venv_mb_hardlinked']:.0f} MB are "
            "hard links into uv's cache (no second copy on that file system)"
        )
    return text


def _fresh_install(d: dict) -> list[tuple[str, str, str]]:
    demo = d["demo"]
    rows = [
        (
            "`make demo` in a fresh clone (runtime-only `.venv`; the uv cache of this machine "
            "warm), end to end",
            f"{_s(demo['make_demo_wall_s'])}; load average {demo['load_average_before'][0]:.1f} "
            f"before, {demo['load_average_after'][0]:.1f} after"
            + (f", run at niceness {nice}" if (nice := d["machine"].get("niceness", 0)) else "")
            + f" (benchmarks/fresh_install.py, {d['date'][:10]})",
            "<= 45 s idle",
        ),
        ("`.venv` after that `make demo`", _venv_size(demo), "<= 498 MB"),
    ]
    base = d.get("baseline_all_extras")
    if base:
        rows.append(
            (
                f"`.venv` with every extra (`uv sync --frozen --all-extras`, commit "
                f"{base['commit'][:7]}: what `make demo` installed before)",
                f"{base['venv_mb']} MB",
                "(the baseline)",
            )
        )
    return rows


def _paper_inner_loaded(d: dict) -> list[tuple[str, str, str]]:
    st = d["stages_cpu_s"]
    return [
        (
            "`sweeps/paper-inner.toml` end to end, 2 workers, the machine loaded by other work",
            f"{_s(d['wall_s'])} (worker CPU seconds: solve {st['solve']:.0f}, write "
            f"{st['write']:.0f}, evaluate {st['evaluate']:.0f}); load average "
            f"{d['load_average_before'][0]:.0f} before, {d['load_average_after'][0]:.0f} after",
            "(the loaded figure)",
        )
    ]


def _read_speed(d: dict) -> list[tuple[str, str, str]]:
    ip, cli = d["in_process"], d["cli"]
    load = f"load average {d['load_average_before'][0]:.1f}-{d['load_average_after'][0]:.1f}"
    gb = d["cube_file_bytes"] / 1e9
    ref, full, quick = ip["reference"], ip["full"], ip["quick"]
    rows = [
        (
            f"`cascade verify` of paper-inner ({gb:.2f} GB of cube files), fresh process",
            f"{_s(cli['verify']['wall_s'])}; in process {_s(full['wall_s'])} vs "
            f"{_s(ref['wall_s'])} for the zarr-based check (same checks, "
            f"{full['wall_s'] / ref['wall_s']:.2f}x the wall, {full['cpu_s'] / ref['cpu_s']:.2f}x "
            f"the CPU), {full['decoded_bytes'] / 1e9:.1f} GB decoded at "
            f"{full['decoded_MB_per_s']:.0f} MB/s; {load}",
            "<= 8 s",
        ),
        (
            "`cascade verify --quick` of paper-inner (stored bytes against their fingerprints)",
            f"{_s(cli['verify_quick']['wall_s'])}; in process {_s(quick['wall_s'])}, "
            f"{quick['stored_bytes_read'] / 1e9:.2f} GB read at "
            f"{quick['stored_MB_per_s']:.0f} MB/s, nothing decoded",
            "<= 2 s",
        ),
        (
            "`cascade run` of paper-inner, already complete (no cluster; the stored-bytes check)",
            f"{_s(cli['resume_complete']['wall_s'])}",
            "<= 5 s",
        ),
    ]
    r = d["reevaluation"]
    rows.append(
        (
            "re-evaluation of paper-inner from the stored cube (`cascade run` of the spec under "
            "another name: cube copied, each plane decoded once)",
            f"{_s(r['wall_s'])}"
            + (f" (median of {len(r['_all'])} runs)" if "_all" in r else "")
            + f"; imf max relative difference {_g(r['max_relative_difference'])}"
            + (", other arrays identical" if not r["non_float_arrays_differing"] else ""),
            "<= 10 s, identical",
        )
    )
    if "baseline" in d:
        b = d["baseline"]
        text = (
            f"`cascade verify` {_s(b['verify']['wall_s'])}, `cascade run` of the complete "
            f"run {_s(b['resume_complete']['wall_s'])}"
        )
        old = b.get("reevaluation")
        if old:
            text += (
                f"; re-evaluation {_s(old['wall_s'])} (median of {len(old['_all'])}, alternated "
                f"run by run with the one above: new/old {old['wall_ratio_new_over_old']:.2f})"
            )
        rows.append(("the same with the code before these changes (same load)", text, "(baseline)"))
    return rows


SOURCES: tuple[tuple[str, Callable[[dict], list[tuple[str, str, str]]]], ...] = (
    ("imf_eval", _imf_eval),
    ("cascade_mc", _cascade_mc),
    ("cascade_exact", _cascade_exact),
    ("demo", _demo),
    ("demo_loaded", _demo_loaded),
    ("fresh_install", _fresh_install),
    ("paper_inner", _paper_inner),
    ("paper_inner_loaded", _paper_inner_loaded),
    ("store_write", _store_write),
    ("lazy_read", _lazy_read),
    ("scaling", _scaling),
    ("report", _report),
    ("error_bars_sweeps", _error_bars_sweeps),
    ("error_bars_memory", _error_bars_memory),
    ("sensitivity", _sensitivity),
    ("read_speed", _read_speed),
)


def _load(results: Path, name: str) -> dict | None:
    path = results / f"{name}.json"
    return json.loads(path.read_text()) if path.exists() else None


def table(results: Path = RESULTS) -> str:
    lines = ["| what | result | goal |", "|---|---|---|"]
    for name, render in SOURCES:
        d = _load(results, name)
        if d is not None:
            for row in render(d):
                lines.append("| " + " | ".join(row) + " |")
    return "\n".join(lines)


# ------------------------------------------------------------- the cost model's constants


def measured_module(results: Path = RESULTS) -> str:
    """The text of pipeline/sweep/measured.py: each rate from one JSON file, unrounded."""
    from pipeline.sweep.spec import load_spec

    mc = _load(results, "cascade_mc")
    ex = _load(results, "cascade_exact")
    ev = _load(results, "imf_eval")
    pi = _load(results, "paper_inner")
    if mc is None or ex is None or ev is None or pi is None:
        raise SystemExit(
            "benchmarks/results: cascade_mc, cascade_exact, imf_eval and "
            "paper_inner.json are needed for pipeline/sweep/measured.py"
        )
    inner = load_spec(ROOT / "sweeps" / "paper-inner.toml").cascade
    inner_bin_levels = len(inner.St_L) * inner.levels * inner.bins**2
    c = ex["config"]
    exact_bin_levels = len(c["St_L"]) * c["levels"] * c["bins"] ** 2
    deep = mc["levels60"]
    values = [
        (
            "MC_SAMPLES_PER_CORE_S",
            mc["cpu_samples_per_s"],
            f"benchmarks/cascade_mc.py: binned samples per CPU second of one core, {mc['bins']}^2 "
            f"bins, N_max {mc['levels']}, N_p {mc['prune_level']} (load average "
            f"{mc['load_average'][0][0]:.1f}).",
        ),
        ("MC_PRUNE_LEVEL", mc["prune_level"], "The N_p of MC_SAMPLES_PER_CORE_S."),
        (
            "MC_DEEP_SAMPLES_PER_CORE_S",
            deep["samples"] / deep["seconds"],
            f"benchmarks/cascade_mc.py: one shard of {deep['cascades']} cascades at N_max "
            f"{deep['levels']}, N_p {deep['prune_level']} ({deep['samples']} samples in "
            f"{deep['seconds']:.2f} s, wall clock, one process).",
        ),
        ("MC_DEEP_PRUNE_LEVEL", deep["prune_level"], "The N_p of MC_DEEP_SAMPLES_PER_CORE_S."),
        (
            "EXACT_CORE_S_PER_BIN_LEVEL",
            c["workers"] * ex["wall_s"] / exact_bin_levels,
            f"benchmarks/cascade_exact.py: {len(c['St_L'])} St_L x {c['levels']} levels at "
            f"{c['bins']}^2 bins in {ex['wall_s']} s on {c['workers']} processes.",
        ),
        (
            "EXACT_WRITE_CORE_S_PER_BIN_LEVEL",
            pi["stages_cpu_s"]["write"] / inner_bin_levels,
            "benchmarks/sweep_e2e.py paper-inner: worker CPU seconds encoding, compressing and "
            f"writing its planes ({pi['stages_cpu_s']['write']:.1f} s, stages_cpu_s['write']).",
        ),
        (
            "EVALUATE_CORE_S_PER_COMBINATION_LEVEL",
            ev["fast_wall_s"] / (ev["combinations"] * ev["levels"]),
            f"benchmarks/imf_eval.py: {ev['combinations']} combinations x {ev['levels']} levels at "
            f"{ev['bins']}^2 bins in {ev['fast_wall_s']} s, one core.",
        ),
        (
            "EXACT_STORED_FRACTION",
            pi["cube_bytes"] / (inner_bin_levels * 4),
            f"benchmarks/sweep_e2e.py paper-inner: the cascade group's {pi['cube_bytes']} bytes "
            "on disk over its float32 cube's uncompressed size.",
        ),
        (
            "MC_SHARD_PEAK_BYTES",
            mc["peak_rss_gb_levels60"] * 1e9,
            f"benchmarks/cascade_mc.py: peak RSS of one shard at {mc['bins']}^2 bins, N_max "
            f"{deep['levels']}.",
        ),
        ("MC_SHARD_BINS", mc["bins"], "The bins per axis of MC_SHARD_PEAK_BYTES."),
        ("MC_SHARD_LEVELS", deep["levels"], "The levels of MC_SHARD_PEAK_BYTES."),
        (
            "EXACT_WORKER_PEAK_BYTES",
            max(pi["peak_rss_gb_per_worker"]) * 2**30,
            "benchmarks/sweep_e2e.py paper-inner: the larger worker's peak RSS (exact solver "
            f"at {inner.bins}^2 bins, evaluating the planes it stores).",
        ),
        ("EXACT_WORKER_BINS", inner.bins, "The bins per axis of EXACT_WORKER_PEAK_BYTES."),
    ]
    lines = [
        '"""Rates and sizes measured by the benchmarks, read by the cost model',
        "(:mod:`pipeline.sweep.cost`, ``cascade validate``).",
        "",
        "Generated by benchmarks/readme_table.py from benchmarks/results/*.json, the one place",
        "these numbers are recorded; do not edit (tests/docs/test_readme_table.py fails when this",
        "file is stale). Measured on the 2-core development machine; docs/benchmarks.md has",
        "each benchmark's conditions.",
        '"""',
        "",
        "from __future__ import annotations",
        "",
    ]
    for name, value, doc in values:
        lines += [f"{name} = {value!r}", *_docstring(doc), ""]
    return "\n".join(lines)


def _docstring(doc: str, width: int = 96) -> list[str]:
    import textwrap

    wrapped = textwrap.wrap(doc, width - 6)
    if len(wrapped) == 1:
        return [f'"""{wrapped[0]}"""']
    return [f'"""{wrapped[0]}', *wrapped[1:-1], f'{wrapped[-1]}"""']


# ------------------------------------------------------------------ generated text blocks


def _sensitivity_we_table(results: Path) -> str | None:
    d = _load(results, "sensitivity")
    if d is None or "We_star" not in d:
        return None
    rows = [
        "| run | forming combinations | of them below the mass limit | Mdot_pa >= Mdot_goal | "
        "median D_peak (km) | largest D_peak (km) | smallest forming St_L |",
        "|---|---|---|---|---|---|---|",
    ]
    for r in d["We_star"]:
        label = f"We* = {r['We_star']:g}" + (" (baseline)" if r["We_star"] == 1 else "")
        rows.append(
            f"| {label} | {r['forming']} | {r['forming_below_mass_limit']} | "
            f"{r['Mdot_ratio_ge_1']} | {r['D_peak_km_nominal_median']:.2f} | "
            f"{r['D_peak_km_nominal_max']:.0f} | {r['smallest_forming_St_L']:g} |"
        )
    return "\n".join(rows)


def _quickstart_runtime(results: Path) -> list[str]:
    out = []
    eb = _load(results, "error_bars_sweeps")
    if eb is not None and "quickstart" in eb:
        walls = sorted(eb["quickstart"]["wall_s_with_errors"])
        out.append(
            "end to end (2 workers; benchmarks/error_bars.py sweeps, the shipped error estimate): "
            + " and ".join(_s(w) for w in walls)
            + " on the 2-core development machine (this benchmark records no load average)"
        )
    dl = _load(results, "demo_loaded")
    if dl is not None:
        out.append(
            f"{_s(dl['wall_s'])} on the same machine loaded by other work (load average "
            f"{dl['load_average_before'][0]:.0f} before, {dl['load_average_after'][0]:.0f} after; "
            "benchmarks/sweep_e2e.py demo)"
        )
    return out


def _paper_inner_runtime(results: Path) -> list[str]:
    d = _load(results, "paper_inner")
    if d is None:
        return []
    out = [
        f"end to end (2 workers; benchmarks/sweep_e2e.py paper-inner): {_s(d['wall_s'])} on "
        f"the 2-core development machine at load average {d['load_average_before'][0]:.1f}; "
        f"the store is {d['store_bytes'] / 1e9:.2f} GB in {d['store_files']} files"
    ]
    dl = _load(results, "paper_inner_loaded")
    if dl is not None:
        out.append(
            f"{_s(dl['wall_s'])} on the same machine loaded by other work (load average "
            f"{dl['load_average_before'][0]:.0f} before, {dl['load_average_after'][0]:.0f} after; "
            "benchmarks/sweep_e2e.py paper-inner)"
        )
    else:
        out.append("on a loaded machine: not measured (the run is CPU-bound on both cores)")
    return out


def _table2_small_runtime(results: Path) -> list[str]:
    eb = _load(results, "error_bars_sweeps")
    if eb is None or "paper-table2-small" not in eb:
        return []
    r = eb["paper-table2-small"]
    return [
        "end to end (2 workers; benchmarks/error_bars.py sweeps): "
        + " and ".join(_s(w) for w in sorted(r["wall_s_with_errors"]))
        + " with the error estimate, "
        + " and ".join(_s(w) for w in sorted(r["wall_s_without_errors"]))
        + " without, on the 2-core development machine (load not recorded)"
    ]


def _sensitivity_runtime(name: str) -> Callable[[Path], list[str]]:
    def render(results: Path) -> list[str]:
        d = _load(results, "sensitivity")
        if d is None or name not in d["wall_s"]:
            return []
        own = d["wall_s"][name]
        return [
            f"{_s(own)} as part of the We* series (benchmarks/sensitivity.py we, each run a "
            f"fresh run_sweep on 2 workers, one catalog: "
            + ", ".join(f"{k} {_s(v)}" for k, v in d["wall_s"].items())
            + f"; {_s(d['wall_s_total'])} in all) on the 2-core development machine at load "
            f"average {d['loadavg_before'][0]:.1f}"
        ]

    return render


def _radial_runtime(results: Path) -> list[str]:
    d = _load(results, "radial")
    if d is None:
        return []
    run, again = d["run"], d["reevaluation_new_distances"]
    load = f"{run['load_average_before'][0]:.0f}-{run['load_average_after'][0]:.0f}"
    return [
        f"end to end from nothing (benchmarks/radial.py, `cascade run`, 2 workers): "
        f"{_s(run['wall_s'])} and {run['cpu_s']:.0f} core-seconds on the 2-core development "
        f"machine at load average {load} (shared); the store is {run['store_bytes'] / 1e9:.3g} GB",
        f"new distances over its cubes: {_s(again['wall_s'])}, every cube copied",
    ]


#: Measured runtimes per shipped sweep (its ``# generated:measured`` comment block).
SWEEP_MEASURED: dict[str, Callable[[Path], list[str]]] = {
    "sweeps/quickstart.toml": _quickstart_runtime,
    "sweeps/paper-inner.toml": _paper_inner_runtime,
    "sweeps/paper-table2-small.toml": _table2_small_runtime,
    "sweeps/radial.toml": _radial_runtime,
    "sweeps/sensitivity/inner-baseline.toml": _sensitivity_runtime("inner-baseline"),
    "sweeps/sensitivity/inner-We3.toml": _sensitivity_runtime("inner-We3"),
    "sweeps/sensitivity/inner-We10.toml": _sensitivity_runtime("inner-We10"),
}


def _cost_lines(sweep: Path) -> list[str]:
    """What ``cascade validate`` prints as the cost of ``sweep`` (the same function)."""
    from pipeline.sweep.cost import describe, estimate_cost
    from pipeline.sweep.spec import load_spec

    return [line.strip() for line in describe(estimate_cost(load_spec(sweep)))]


def _readme_runtimes(results: Path) -> str | None:
    """A table: each sweep's end-to-end time on the development machine with little other load,
    and with other work loading it, each with the load average its JSON recorded."""
    eb, dl = _load(results, "error_bars_sweeps"), _load(results, "demo_loaded")
    pi, pl = _load(results, "paper_inner"), _load(results, "paper_inner_loaded")

    def loaded(d: dict | None) -> str:
        if d is None:
            return "not measured"
        before, after = d["load_average_before"][0], d["load_average_after"][0]
        return f"{_s(d['wall_s'])} (load average {before:.0f} before, {after:.0f} after)"

    rows = []
    if eb is not None and "quickstart" in eb:
        walls = " and ".join(_s(w) for w in sorted(eb["quickstart"]["wall_s_with_errors"]))
        rows.append(
            (
                "`quickstart.toml` (the demo's sweep)",
                f"{walls} (load average not recorded)",
                loaded(dl),
            )
        )
    if pi is not None:
        idle = f"{_s(pi['wall_s'])} (load average {pi['load_average_before'][0]:.1f})"
        rows.append(("`paper-inner.toml`", idle, loaded(pl)))
    if not rows:
        return None
    lines = [
        "| sweep, 2 workers, end to end | 2-core development machine | the same "
        "machine loaded by other work |",
        "|---|---|---|",
        *("| " + " | ".join(r) + " |" for r in rows),
    ]
    return "\n".join(lines)


#: Markdown pages and the generated blocks in them.
PAGES: dict[str, dict[str, Callable[[Path], str | None]]] = {
    "docs/benchmarks.md": {"benchmark-table": table},
    "docs/model-parameters.md": {"sensitivity-we": _sensitivity_we_table},
    "README.md": {"runtimes": _readme_runtimes},
}


def replace_block(text: str, name: str, content: str | None, *, comment: str | None = None) -> str:
    """``text`` with the lines between the begin and end markers of block ``name`` replaced by
    ``content`` (markdown markers ``<!-- generated:NAME:begin -->``, or ``# generated:...``
    lines when ``comment`` is the comment prefix). Content None empties the block."""
    if comment is None:
        begin, end = f"<!-- generated:{name}:begin -->", f"<!-- generated:{name}:end -->"
    else:
        begin = f"{comment} generated:{name}:begin (benchmarks/readme_table.py; do not edit)"
        end = f"{comment} generated:{name}:end"
    marker = begin if comment is None else f"{comment} generated:{name}:begin"
    if marker not in text or end not in text:
        raise SystemExit(f"markers of the generated block {name!r} not found")
    head, rest = text.split(marker, 1)
    _, tail = rest.split(end, 1)
    body = f"{content}\n" if content else ""
    return f"{head}{begin}\n{body}{end}{tail}"


def _comment(lines: list[str], width: int = 98) -> str | None:
    import textwrap

    if not lines:
        return None
    out: list[str] = []
    for line in lines:
        out += textwrap.wrap(line, width - 2, initial_indent="# ", subsequent_indent="#   ")
    return "\n".join(out)


def _use_measured(text: str) -> None:
    """Make the cost model read ``text`` as pipeline/sweep/measured.py (when it differs from the
    module on disk, so that the generated estimates follow the JSON being rendered)."""
    import importlib
    import types

    import pipeline.sweep.measured as current

    if Path(current.__file__).read_text() == text:
        return
    module = types.ModuleType("pipeline.sweep.measured")
    module.__file__ = current.__file__
    exec(compile(text, current.__file__, "exec"), module.__dict__)
    sys.modules["pipeline.sweep.measured"] = module
    import pipeline.sweep

    # (``from pipeline.sweep import measured`` reads the package's attribute first)
    pipeline.sweep.measured = module  # type: ignore[attr-defined]
    import pipeline.sweep.cost
    import pipeline.sweep.limits
    import pipeline.sweep.task_memory

    importlib.reload(pipeline.sweep.task_memory)
    importlib.reload(pipeline.sweep.limits)
    importlib.reload(pipeline.sweep.cost)


def render_all(results: Path = RESULTS, root: Path = ROOT) -> dict[Path, str]:
    """Every generated file's new text, keyed by its path."""
    out: dict[Path, str] = {}
    module = measured_module(results)
    out[root / MEASURED_MODULE] = module
    _use_measured(module)
    for page, blocks in PAGES.items():
        text = (root / page).read_text()
        for name, render in blocks.items():
            text = replace_block(text, name, render(results))
        out[root / page] = text
    for sweep in sorted((root / "sweeps").rglob("*.toml")):
        rel = sweep.relative_to(root).as_posix()
        text = sweep.read_text()
        estimate = "cascade validate estimates (the rates of docs/benchmarks.md):"
        text = replace_block(text, "cost", _comment([estimate, *_cost_lines(sweep)]), comment="#")
        if rel in SWEEP_MEASURED:
            found = SWEEP_MEASURED[rel](results)
            lines = ["Measured: " + "; ".join(found) + "."] if found else []
            text = replace_block(text, "measured", _comment(lines), comment="#")
        out[sweep] = text
    return out


def stale(results: Path = RESULTS, root: Path = ROOT) -> list[Path]:
    """The generated files whose text on disk is not what the JSON renders."""
    return [p for p, text in render_all(results, root).items() if p.read_text() != text]


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--check", action="store_true", help="only check that everything is current")
    p.add_argument("--results", type=Path, default=RESULTS)
    a = p.parse_args()
    if a.check:
        old = stale(a.results)
        for path in old:
            print(f"stale: {path.relative_to(ROOT)} (run benchmarks/readme_table.py)")
        sys.exit(1 if old else 0)
    for path, text in render_all(a.results).items():
        if path.read_text() != text:
            path.write_text(text)
            print(f"rewrote {path.relative_to(ROOT)}")


if __name__ == "__main__":
    main()
