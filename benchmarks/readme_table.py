"""Regenerate README.md's benchmark table from the benchmarks' saved JSON output.

Each benchmark prints one JSON object; saved as ``benchmarks/results/<name>.json``:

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
    .venv/bin/python benchmarks/read_speed.py sweeps/paper-inner.toml SCRATCH \\
                                                 > benchmarks/results/read_speed.json

then ``.venv/bin/python benchmarks/readme_table.py`` rewrites the lines between
``<!-- benchmark-table:begin -->`` and ``<!-- benchmark-table:end -->`` in README.md (``--check``
only reports whether they are current, exit status 1 if not). A row appears only for a JSON file
that exists; nothing in the table is typed by hand.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Callable
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "benchmarks" / "results"
BEGIN = "<!-- benchmark-table:begin -->"
END = "<!-- benchmark-table:end -->"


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
    for dim, names in (("We_star", "inner-baseline, inner-We3, inner-We10"),
                       ("gamma", "inner-gamma0.2, inner-baseline, inner-gamma0.4")):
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
            f"{_s(r['wall_s'])}; imf max relative difference {_g(r['max_relative_difference'])}"
            + (", other arrays identical" if not r["non_float_arrays_differing"] else ""),
            "<= 10 s, identical",
        )
    )
    if "baseline" in d:
        b = d["baseline"]
        rows.append(
            (
                "the same before these changes (one run each, same load)",
                f"`cascade verify` {_s(b['verify']['wall_s'])}, `cascade run` of the complete "
                f"run {_s(b['resume_complete']['wall_s'])}",
                "(baseline)",
            )
        )
    return rows


SOURCES: tuple[tuple[str, Callable[[dict], list[tuple[str, str, str]]]], ...] = (
    ("imf_eval", _imf_eval),
    ("cascade_mc", _cascade_mc),
    ("cascade_exact", _cascade_exact),
    ("demo", _demo),
    ("paper_inner", _paper_inner),
    ("store_write", _store_write),
    ("lazy_read", _lazy_read),
    ("scaling", _scaling),
    ("report", _report),
    ("error_bars_sweeps", _error_bars_sweeps),
    ("error_bars_memory", _error_bars_memory),
    ("sensitivity", _sensitivity),
    ("read_speed", _read_speed),
)


def table(results: Path = RESULTS) -> str:
    lines = ["| what | result | goal |", "|---|---|---|"]
    for name, render in SOURCES:
        path = results / f"{name}.json"
        if path.exists():
            for row in render(json.loads(path.read_text())):
                lines.append("| " + " | ".join(row) + " |")
    return "\n".join(lines)


def rewrite(readme: str, new_table: str) -> str:
    if BEGIN not in readme or END not in readme:
        raise SystemExit(f"README.md: markers {BEGIN} / {END} not found")
    head, rest = readme.split(BEGIN, 1)
    _, tail = rest.split(END, 1)
    return f"{head}{BEGIN}\n{new_table}\n{END}{tail}"


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--check", action="store_true", help="only check that the table is current")
    p.add_argument("--readme", type=Path, default=ROOT / "README.md")
    p.add_argument("--results", type=Path, default=RESULTS)
    a = p.parse_args()
    old = a.readme.read_text()
    new = rewrite(old, table(a.results))
    if a.check:
        sys.exit(0 if new == old else 1)
    a.readme.write_text(new)


if __name__ == "__main__":
    main()
