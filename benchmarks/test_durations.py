"""Where the test suite's time goes (issue 34): per test, per file and per tier.

Runs pytest (any arguments after ``--``) with a small plugin that appends every test phase's
seconds to a JSON-lines file as soon as it ends (so a run cut short still has data) and records
each test's tier markers (tests/tiers.py); then prints ONE JSON object:

* ``conditions``: date (UTC), load average before and after, CPU count, the pytest arguments,
  and ``--note`` (say here what else the machine was running);
* ``totals``: tests, summed seconds (setup + call + teardown), pytest's exit status, wall time;
* ``by_tier``: tests and seconds per tier (a test's first heavy marker of
  ``tests.tiers.HEAVY``, or ``fast``);
* ``top_files`` and ``top_tests``: the costliest, with seconds (``--top``, default 40).

``--ci`` runs the whole ``CI=true bash .ci/run`` instead (install, lint, every test, the docs
build, in the checkout ``--cwd``), its pytest runs timed by the same plugin; ``wall_s`` is then
the whole script's time and ``pytest_status`` its exit status.
``--from FILE.jsonl`` aggregates a JSON-lines file of an earlier run instead of running one.
Run: ``.venv/bin/python benchmarks/test_durations.py --out benchmarks/results/x.json -- -m "..."``
"""

from __future__ import annotations

import argparse
import datetime
import json
import os
import subprocess
import sys
import tempfile
import time
from collections import defaultdict
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

PLUGIN = """
import json, os
import pytest

_OUT = os.environ["TEST_DURATIONS_JSONL"]


def pytest_runtest_logreport(report):
    if getattr(report, "node", None) is not None:
        return  # (pytest-xdist's controller, given a worker's report: the worker wrote it)
    markers = sorted(getattr(report, "tier_markers", ()))
    with open(_OUT, "a") as f:
        f.write(json.dumps({"nodeid": report.nodeid, "when": report.when,
                            "seconds": report.duration, "outcome": report.outcome,
                            "markers": markers}) + "\\n")


@pytest.hookimpl(wrapper=True)
def pytest_runtest_makereport(item, call):
    report = yield
    report.tier_markers = [m.name for m in item.iter_markers()]
    return report
"""


def _tier(markers: list[str]) -> str:
    sys.path.insert(0, str(ROOT))
    from tests.tiers import HEAVY

    for m in HEAVY:
        if m in markers:
            return m
    return "fast"


def aggregate(lines: list[dict], top: int) -> dict:
    tests: dict[str, dict] = {}
    for rec in lines:
        t = tests.setdefault(rec["nodeid"], {"seconds": 0.0, "markers": set(), "outcome": "passed"})
        t["seconds"] += rec["seconds"]
        t["markers"] |= set(rec["markers"])
        if rec["when"] == "call":
            t["outcome"] = rec["outcome"]
        elif rec["outcome"] == "skipped":  # skipped in its setup
            t["outcome"] = "skipped"
        elif rec["outcome"] == "failed":  # an error in its setup or teardown
            t["outcome"] = "error"
    files: dict[str, float] = defaultdict(float)
    file_tests: dict[str, int] = defaultdict(int)
    tiers: dict[str, dict] = defaultdict(lambda: {"tests": 0, "seconds": 0.0})
    outcomes: dict[str, int] = defaultdict(int)
    for nodeid, t in tests.items():
        f = nodeid.split("::", 1)[0]
        files[f] += t["seconds"]
        file_tests[f] += 1
        tier = tiers[_tier(sorted(t["markers"]))]
        tier["tests"] += 1
        tier["seconds"] += t["seconds"]
        outcomes[t["outcome"]] += 1
    return {
        "totals": {
            "tests": len(tests),
            "seconds": round(sum(t["seconds"] for t in tests.values()), 1),
            "outcomes": dict(outcomes),
        },
        "by_tier": {
            k: {"tests": v["tests"], "seconds": round(v["seconds"], 1)}
            for k, v in sorted(tiers.items(), key=lambda kv: -kv[1]["seconds"])
        },
        "top_files": [
            {"file": f, "tests": file_tests[f], "seconds": round(s, 1)}
            for f, s in sorted(files.items(), key=lambda kv: -kv[1])[:top]
        ],
        "top_tests": [
            {"test": n, "seconds": round(t["seconds"], 1), "markers": sorted(t["markers"])}
            for n, t in sorted(tests.items(), key=lambda kv: -kv[1]["seconds"])[:top]
        ],
        "per_file_seconds": {f: round(s, 2) for f, s in sorted(files.items())},
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--from", dest="source", type=Path, help="aggregate this JSON-lines file")
    ap.add_argument(
        "--compare",
        nargs=2,
        type=Path,
        metavar=("BEFORE", "AFTER"),
        help="per-file seconds of two JSON-lines files (the files both ran)",
    )
    ap.add_argument("--jsonl", type=Path, help="where the run's JSON lines go (default: a temp)")
    ap.add_argument("--top", type=int, default=40)
    ap.add_argument("--note", default="", help="conditions: what else the machine was running")
    ap.add_argument("--out", type=Path, help="also write the JSON here")
    ap.add_argument(
        "--coverage", action="store_true", help="under coverage run (pyproject's settings)"
    )
    ap.add_argument("--cwd", type=Path, default=ROOT, help="run pytest here (another checkout)")
    ap.add_argument(
        "--ci",
        action="store_true",
        help="run the whole `CI=true bash .ci/run` (install, lint, tests, docs) instead of pytest,"
        " its pytest timed by the same plugin (PYTEST_ADDOPTS); wall_s is the whole script's",
    )
    ap.add_argument("pytest_args", nargs="*", help="after --: pytest's arguments")
    args = ap.parse_args()
    conditions: dict[str, object] = {
        "date_utc": datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds"),
        "cpus": os.cpu_count(),
        "note": args.note,
    }
    extra: dict[str, object] = {}
    if args.compare:
        runs = [aggregate(_read(p), args.top) for p in args.compare]
        before, after = (r["per_file_seconds"] for r in runs)
        result = {
            "benchmark": "test_durations_compare",
            "conditions": {
                **conditions,
                "before": args.compare[0].name,
                "after": args.compare[1].name,
            },
            "per_file": {
                f: {"before_s": before[f], "after_s": after[f]}
                for f in sorted(before)
                if f in after
            },
            "before_totals": runs[0]["totals"],
            "after_totals": runs[1]["totals"],
        }
        _emit(result, args.out)
        return
    if args.source:
        jsonl = args.source
        conditions["source"] = jsonl.name
    else:
        jsonl = args.jsonl or Path(tempfile.mkstemp(suffix=".jsonl", prefix="durations-")[1])
        jsonl.write_text("")
        plugin_dir = Path(tempfile.mkdtemp(prefix="durations-plugin-"))
        (plugin_dir / "durations_plugin.py").write_text(PLUGIN)
        env = {
            **os.environ,
            "TEST_DURATIONS_JSONL": str(jsonl),
            "PYTHONPATH": os.pathsep.join(
                filter(None, [str(plugin_dir), os.environ.get("PYTHONPATH")])
            ),
        }
        runner = ["-m", "coverage", "run", "-m", "pytest"] if args.coverage else ["-m", "pytest"]
        cmd = [sys.executable, *runner, "-p", "durations_plugin", *args.pytest_args]
        if args.ci:  # the script CI runs, as CI runs it; every pytest it starts loads the plugin
            cmd = ["bash", ".ci/run"]
            env["CI"] = "true"
            env["PYTEST_ADDOPTS"] = " ".join(
                filter(None, [os.environ.get("PYTEST_ADDOPTS"), "-p durations_plugin"])
            )
            conditions["command"] = "CI=true bash .ci/run"
        conditions["coverage"] = args.coverage
        conditions["pytest_args"] = args.pytest_args
        # (no absolute paths: the results are committed; tests/docs/test_repo_self_contained.py)
        same = args.cwd.resolve() == ROOT
        conditions["cwd"] = "this checkout" if same else f"another checkout ({args.cwd.name})"
        conditions["load_average_before"] = [round(x, 2) for x in os.getloadavg()]
        t0 = time.perf_counter()
        status = subprocess.run(
            cmd, cwd=args.cwd, env=env, stdout=sys.stderr, stdin=subprocess.DEVNULL
        ).returncode
        extra = {"pytest_status": status, "wall_s": round(time.perf_counter() - t0, 1)}
        conditions["load_average_after"] = [round(x, 2) for x in os.getloadavg()]
        conditions["jsonl"] = jsonl.name
    result = {
        "benchmark": "test_durations",
        "conditions": conditions,
        **aggregate(_read(jsonl), args.top),
    }
    result["totals"].update(extra)
    _emit(result, args.out)


def _read(jsonl: Path) -> list[dict]:
    return [json.loads(x) for x in jsonl.read_text().splitlines() if x.strip()]


def _emit(result: dict, out: Path | None) -> None:
    text = json.dumps(result, indent=2)
    print(text)
    if out:
        out.write_text(text + "\n")


if __name__ == "__main__":
    main()
