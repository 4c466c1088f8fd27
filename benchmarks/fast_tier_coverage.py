"""Which modules of pipeline/ the fast tier reaches (issue 34): a coverage run of
``make test-fast``'s pytest, summarised as ONE JSON object.

* ``conditions``: date (UTC), load average before and after, CPU count, ``--note``;
* ``totals``: statements, missed, percent covered, the pytest exit status and wall time (a run
  under coverage is slower than ``make test-fast``: its time is not the tier's);
* ``not_reached``: the modules with no line run (none is the goal);
* ``least_covered``: the modules below ``--below`` percent, with why they are low when known
  (``WHY_LOW``: code the fast tier cannot trace or does not start);
* ``modules``: every module's percent.

``--data FILE`` summarises an existing ``.coverage`` data file (e.g. of ``make
test-fast-coverage``) instead of running the tier.
Run: ``.venv/bin/python benchmarks/fast_tier_coverage.py --out
benchmarks/results/fast_tier_coverage.json``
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
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

#: Why a module is covered little by the fast tier, where the reason is known.
WHY_LOW = {
    "pipeline/model/exact/convolution.py": "numba-compiled kernels: coverage does not trace "
    "jitted code (their results are tested in the fast tier)",
    "pipeline/model/montecarlo/kernels.py": "numba-compiled kernels: coverage does not trace "
    "jitted code (their results are tested in the fast tier)",
    "pipeline/sweep/cluster/backends.py": "starts worker processes, SLURM or TLS clusters: the "
    "cluster, process and slurm tiers",
    "pipeline/sweep/cluster/tls.py": "TLS clusters: tests/e2e/test_tls.py (process tier)",
    "pipeline/cli/concentration.py": "its JSON output is tested through the console script "
    "(tests/model/test_concentration_query.py::test_cli_json, process tier); the fast tier runs "
    "its argument errors in process",
}


def _fast_marker() -> str:
    sys.path.insert(0, str(ROOT))
    from tests.tiers import FAST

    return FAST


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", type=Path, help="summarise this .coverage data file")
    ap.add_argument("--below", type=float, default=50.0, help="list modules below this percent")
    ap.add_argument("--note", default="", help="conditions: what else the machine was running")
    ap.add_argument("--out", type=Path, help="also write the JSON here")
    args = ap.parse_args()
    conditions: dict[str, object] = {
        "date_utc": datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds"),
        "cpus": os.cpu_count(),
        "note": args.note,
        "load_average_before": [round(x, 2) for x in os.getloadavg()],
    }
    totals: dict[str, object] = {}
    data = args.data
    if data is None:
        data = Path(tempfile.mkdtemp(prefix="fast-coverage-")) / ".coverage"
        env = {**os.environ, "COVERAGE_FILE": str(data)}
        cmd = [sys.executable, "-m", "coverage", "run", "-m", "pytest", "-q", "-m", _fast_marker()]
        t0 = time.perf_counter()
        status = subprocess.run(cmd, cwd=ROOT, env=env, stdout=sys.stderr).returncode
        totals.update({"pytest_status": status, "wall_s": round(time.perf_counter() - t0, 1)})
    else:
        conditions["data"] = "an existing coverage data file"
    report_file = data.parent / "coverage.json"
    subprocess.run(
        [sys.executable, "-m", "coverage", "json", "-q", "--data-file", str(data), "-o",
         str(report_file)],
        cwd=ROOT,
        check=True,
    )  # fmt: skip
    conditions["load_average_after"] = [round(x, 2) for x in os.getloadavg()]
    report = json.loads(report_file.read_text())
    modules = {
        name: round(f["summary"]["percent_covered"], 1)
        for name, f in sorted(report["files"].items())
        if name.startswith("pipeline/")
    }
    summary = report["totals"]
    totals.update(
        {
            "modules": len(modules),
            "statements": summary["num_statements"],
            "missed": summary["missing_lines"],
            "percent_covered": round(summary["percent_covered"], 1),
        }
    )
    least = {
        name: {"percent": pct, "why": WHY_LOW.get(name, "")}
        for name, pct in sorted(modules.items(), key=lambda kv: kv[1])
        if pct < args.below
    }
    result = {
        "benchmark": "fast_tier_coverage",
        "conditions": conditions,
        "totals": totals,
        "not_reached": [name for name, pct in modules.items() if pct == 0.0],
        "least_covered": least,
        "modules": modules,
    }
    text = json.dumps(result, indent=2)
    print(text)
    if args.out:
        args.out.write_text(text + "\n")


if __name__ == "__main__":
    main()
