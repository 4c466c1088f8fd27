"""Cluster settings without a cluster: precedence (flag > spec > Dask config > default), their
errors, and the pure renders of the worker job script and of `cascade sbatch`."""

from __future__ import annotations

import shlex
import subprocess
import sys
from pathlib import Path

import dask
import dask_jobqueue  # noqa: F401  (its packaged defaults in place before dask.config.set)
import pytest

from pipeline.cli import main
from pipeline.sweep.cluster import (
    ClusterError,
    render_sbatch,
    render_worker_job_script,
    resolve_settings,
)
from pipeline.sweep.spec import SpecError, parse_spec
from tests.conftest import small_spec_text

ROOT = Path(__file__).resolve().parents[2]


def table(text: str):
    return parse_spec(small_spec_text() + "\n[cluster]\n" + text, path="s.toml").cluster


# Each row: setting, flag value, spec value (TOML), Dask config key, config value, default.
LAYERS = [
    ("queue", "flagq", '"specq"', "jobqueue.slurm.queue", "confq", None),
    ("account", "flaga", '"speca"', "jobqueue.slurm.account", "confa", None),
    ("walltime", "04:00:00", '"03:00:00"', "jobqueue.slurm.walltime", "02:00:00", "00:30:00"),
    ("cores", 8, "4", "jobqueue.slurm.cores", 2, 1),
    ("memory", "16GB", '"8GB"', "jobqueue.slurm.memory", "2GB", "4GB"),
    ("interface", "ib0", '"eth1"', "jobqueue.slurm.interface", "eth0", None),
    ("tls_ca_file", "/f/ca.pem", '"/s/ca.pem"', "distributed.comm.tls.ca-file", "/c/ca.pem", None),
    ("tls_cert", "/f/c.pem", '"/s/c.pem"', "distributed.comm.tls.client.cert", "/c/c.pem", None),
    ("tls_key", "/f/k.pem", '"/s/k.pem"', "distributed.comm.tls.client.key", "/c/k.pem", None),
]


@pytest.mark.parametrize(("name", "flag", "spec", "key", "conf", "default"), LAYERS)
def test_precedence_flag_spec_config_default(name, flag, spec, key, conf, default) -> None:
    flags = {"backend": "slurm", name: flag}
    spec_table = table(f"{name} = {spec}")
    with dask.config.set({key: conf}):
        got = resolve_settings(flags, spec_table, spec_path="s.toml")
        assert getattr(got, name) == flag
        assert got.sources[name].startswith("--")
        got = resolve_settings({"backend": "slurm"}, spec_table, spec_path="s.toml")
        assert getattr(got, name) == getattr(spec_table, name)
        assert getattr(got, name) not in (flag, conf, default)
        assert got.sources[name] == f"s.toml: cluster.{name}"
        got = resolve_settings({"backend": "slurm"}, table(""), spec_path="s.toml")
        assert getattr(got, name) == conf
        assert got.sources[name] == f"Dask config {key}"
    with dask.config.set({key: None}):
        got = resolve_settings({"backend": "slurm"}, table(""))
    assert getattr(got, name) == default
    assert got.sources[name] == "default"


def test_backend_follows_a_scheduler_address_unless_named() -> None:
    assert resolve_settings({}, table("")).backend == "local"
    assert resolve_settings({"scheduler": "tls://h:1"}, table("")).backend == "scheduler"
    t = table('backend = "slurm"\nscheduler = "tcp://h:1"')
    assert resolve_settings({}, t).backend == "slurm"
    # A --scheduler flag beats the spec's backend: the user just named where to run.
    assert resolve_settings({"scheduler": "tcp://x:2"}, t).backend == "scheduler"
    with dask.config.set({"scheduler-address": "tcp://cfg:3"}):
        got = resolve_settings({}, table(""))
    assert (got.backend, got.scheduler) == ("scheduler", "tcp://cfg:3")
    # Dask's configuration may leave out the scheme (tcp://); a flag may not.
    with dask.config.set({"scheduler-address": "cfg:4"}):
        assert resolve_settings({}, table("")).scheduler == "tcp://cfg:4"
    with pytest.raises(ClusterError, match=r"^--scheduler: 'cfg:4' is not a scheduler address"):
        resolve_settings({"scheduler": "cfg:4"}, table(""))


def test_jobs_and_adapt() -> None:
    assert resolve_settings({"backend": "slurm"}, table("")).jobs == 2
    # Both given, even at different layers, is a conflict, not a silent choice.
    with pytest.raises(ClusterError, match=r"give either jobs or adapt, not both"):
        resolve_settings({"backend": "slurm", "adapt": "0,8"}, table("jobs = 3"))
    got = resolve_settings({"backend": "slurm"}, table("adapt = [1, 6]"))
    assert (got.adapt, got.jobs) == ((1, 6), None)
    got = resolve_settings({"backend": "slurm", "jobs": 5}, table(""))
    assert (got.adapt, got.jobs) == (None, 5)


@pytest.mark.parametrize(
    ("flags", "message"),
    [
        ({"backend": "slurm", "adapt": "4"}, "--adapt: must be MIN,MAX (two integers), got '4'"),
        ({"backend": "slurm", "adapt": "5,2"}, "--adapt: need 0 <= MIN <= MAX and MAX >= 1"),
        ({"backend": "slurm", "walltime": "90"}, "--walltime: must look like HH:MM:SS"),
        ({"backend": "slurm", "memory": "lots"}, "--memory: not a memory size such as 4GB"),
        ({"backend": "slurm", "jobs": 0}, "--jobs: must be an integer >= 1, got 0"),
        ({"queue": "short"}, "--queue applies to --cluster slurm only"),
        ({"backend": "scheduler"}, "--cluster: the scheduler backend needs an address"),
    ],
)
def test_bad_flags_are_named(flags, message) -> None:
    with pytest.raises(ClusterError) as err:
        resolve_settings(flags, table(""))
    assert str(err.value).startswith(message)
    assert "\n" not in str(err.value)


def test_bad_values_from_spec_and_config_are_named() -> None:
    with pytest.raises(ClusterError, match=r"^s.toml: cluster.walltime: must look like"):
        resolve_settings({"backend": "slurm"}, table('walltime = "1h"'), spec_path="s.toml")
    with (
        dask.config.set({"jobqueue.slurm.memory": "a lot"}),
        pytest.raises(ClusterError, match=r"^Dask config jobqueue.slurm.memory: not a memory"),
    ):
        resolve_settings({"backend": "slurm"}, table(""))
    with pytest.raises(SpecError, match=r"cluster.adapt\[1\]: must be >= 2, got 1"):
        table("adapt = [2, 1]")
    with pytest.raises(SpecError, match=r"cluster.backend: must be one of"):
        table('backend = "pbs"')


def test_cluster_settings_are_not_part_of_the_identity() -> None:
    plain = parse_spec(small_spec_text())
    slurm = parse_spec(
        small_spec_text() + '\n[cluster]\nbackend = "slurm"\njobs = 7\nqueue = "long"\n'
        'tls_ca_file = "/x/ca.pem"\n'
    )
    assert slurm.spec_hash == plain.spec_hash
    assert slurm == plain


def test_worker_job_script_render() -> None:
    settings = resolve_settings(
        {"backend": "slurm", "queue": "short", "account": "astro", "walltime": "02:00:00"}
        | {"cores": 4, "memory": "8GB", "interface": "ib0"},
        table(""),
    )
    script = render_worker_job_script(settings, "tls://10.0.0.1:8786", "/scratch/logs", "w")
    header = [line for line in script.splitlines() if line.startswith("#SBATCH")]
    assert header == [
        "#SBATCH -J w",
        "#SBATCH -e /scratch/logs/w-%J.err",
        "#SBATCH -o /scratch/logs/w-%J.out",
        "#SBATCH -p short",
        "#SBATCH -A astro",
        "#SBATCH -n 1",
        "#SBATCH --cpus-per-task=4",
        "#SBATCH --mem=8G",
        "#SBATCH -t 02:00:00",
    ]
    command = shlex.split(script.strip().splitlines()[-1])
    assert command[:4] == [
        sys.executable,
        "-m",
        "distributed.cli.dask_worker",
        "tls://10.0.0.1:8786",
    ]
    i = command.index("--dashboard-address")
    assert command[i + 1] == "127.0.0.1:0"  # the worker's HTTP server stays on the node
    assert command[command.index("--interface") + 1] == "ib0"
    assert command[command.index("--nthreads") + 1] == "4"


def test_sbatch_render() -> None:
    settings = resolve_settings(
        {"backend": "slurm", "queue": "long", "account": "astro", "walltime": "1-00:00:00"},
        table(""),
    )
    text = render_sbatch(
        "/hpc/u/sweep.toml",
        settings,
        ["--store", "/scratch/u/results", "--cluster", "slurm", "--adapt", "0,20"],
        name="paper",
        store_dir="/scratch/u/results",
        python="/hpc/u/venv/bin/python",
        workdir="/hpc/u/work-dir",
    )
    lines = text.splitlines()
    assert lines[0] == "#!/usr/bin/env bash"
    assert "#SBATCH --partition=long" in lines
    assert "#SBATCH --account=astro" in lines
    assert "#SBATCH --time=1-00:00:00" in lines
    assert "#SBATCH --cpus-per-task=1" in lines
    assert "#SBATCH --mem=4G" in lines  # the client job gets the worker memory setting
    assert "#SBATCH --signal=B:TERM@60" in lines
    assert "#SBATCH --output=/hpc/u/work-dir/cascade-paper-client-%j.out" in lines
    assert "cd /hpc/u/work-dir" in lines
    assert lines[-1] == (
        "exec /hpc/u/venv/bin/python -m pipeline.cli run /hpc/u/sweep.toml --store "
        "/scratch/u/results --cluster slurm --adapt 0,20"
    )
    # bash parses it
    out = subprocess.run(["bash", "-n"], input=text, text=True, capture_output=True)
    assert out.returncode == 0, out.stderr


def test_cascade_sbatch_command(tmp_path, capsys, monkeypatch) -> None:
    spec = tmp_path / "s.toml"
    spec.write_text(small_spec_text(name="cmd") + '\n[cluster]\nqueue = "fromspec"\n')
    monkeypatch.chdir(tmp_path)
    assert main(["sbatch", str(spec), "--jobs", "3", "--memory", "2GB", "--tls-ca-file", "ca"]) == 0
    out = capsys.readouterr().out
    assert "#SBATCH --partition=fromspec" in out  # from the spec's [cluster] table
    assert "#SBATCH --mem=2G" in out
    last = shlex.split(out.strip().splitlines()[-1])
    assert last[:6] == ["exec", sys.executable, "-m", "pipeline.cli", "run", str(spec)]
    assert last[last.index("--store") + 1] == str(tmp_path / "results")
    assert last[last.index("--jobs") + 1] == "3"
    assert last[last.index("--tls-ca-file") + 1] == str(tmp_path / "ca")
    assert "--queue" not in last  # read from the spec again when the job starts
    assert main(["sbatch", str(spec), "--walltime", "forever"]) == 2
    err = capsys.readouterr().err
    assert (
        err == "cascade: error: --walltime: must look like HH:MM:SS or D-HH:MM:SS, got 'forever'\n"
    )


def test_run_flag_errors_are_one_line_and_write_nothing(tmp_path, capsys) -> None:
    spec = tmp_path / "s.toml"
    spec.write_text(small_spec_text(name="bad"))
    store = tmp_path / "results"
    args = ["run", str(spec), "--store", str(store), "--catalog", str(tmp_path / "c")]
    assert main([*args, "--queue", "q"]) == 2
    assert capsys.readouterr().err == ("cascade: error: --queue applies to --cluster slurm only\n")
    assert main([*args, "--scheduler", "tls://127.0.0.1:1"]) == 2
    assert (
        "TLS needs a CA, a certificate and a key; missing --tls-ca-file, --tls-cert, --tls-key"
        in (capsys.readouterr().err)
    )
    assert not store.exists()


def test_progress_lines_show_worker_jobs() -> None:
    import io

    from pipeline.cli import ProgressPrinter
    from pipeline.sweep.events import StageCounts, TaskFinished, WorkerJobs

    out = io.StringIO()
    printer = ProgressPrinter(out, interval_s=0.0)
    printer(WorkerJobs(2, 0, waiting=True))
    printer(WorkerJobs(1, 1))
    printer(
        TaskFinished("shard", 0.04, StageCounts(1), StageCounts(4, 1, 1), 2.0, 1000, "shard", None)
    )
    lines = out.getvalue().splitlines()
    assert lines[0] == "waiting for a worker: jobs 2 pending, 0 running"
    assert len(lines) == 2  # counts alone print nothing once a worker is there
    assert lines[1].startswith("[cascade]  shards 1/4")
    assert lines[1].endswith("jobs 1P/1R")


# ---------------------------------------------------------------- one schema


def _flags_of(parser) -> dict[str, object]:
    return {a.dest: a for a in parser._actions if a.option_strings and a.dest != "help"}


def test_the_flags_and_the_spec_keys_derive_from_the_schema() -> None:
    import argparse

    from pipeline.cli import build_parser
    from pipeline.sweep import cluster_settings as cs

    sub = next(a for a in build_parser()._actions if isinstance(a, argparse._SubParsersAction))
    run, sbatch = _flags_of(sub.choices["run"]), _flags_of(sub.choices["sbatch"])
    flagged = [s for s in cs.SETTINGS if s.flag is not None]
    for s in flagged:
        assert run[s.name].option_strings == [s.flag]
        assert run[s.name].default is None  # "not given": the spec, Dask or the default decide
    assert run["backend"].choices == cs.BACKENDS
    # sbatch: every flag a SLURM client job passes on, and no --cluster (it is always slurm)
    assert {s.name for s in flagged if "slurm" in s.backends} - {"backend"} == (
        set(sbatch) & set(cs.SETTING_NAMES)
    )
    assert run["walltime"].help == "slurm: HH:MM:SS per job (default 00:30:00)"
    assert cs.setting("walltime").default == cs.DEFAULT_WALLTIME == "00:30:00"
    # the spec's [cluster] keys, in the schema's order (the "unknown key" message lists them)
    with pytest.raises(SpecError) as err:
        table("nodes = 3")
    assert f"(allowed: {', '.join(cs.SPEC_KEYS)})" in str(err.value)
    assert "connect_timeout" not in cs.SPEC_KEYS  # a flag only
    assert set(cs.SLURM_ONLY) == {s.name for s in cs.SETTINGS if s.backends == ("slurm",)}


def test_the_spec_types_each_key_as_the_schema_says() -> None:
    got = table('backend = "slurm"\njobs = 3\nadapt = [0, 4]\nqueue = "q"')
    assert (got.backend, got.jobs, got.adapt, got.queue) == ("slurm", 3, (0, 4), "q")
    assert got.workers is None  # not given
    with pytest.raises(SpecError, match=r"cluster.cores: must be >= 1, got 0"):
        table("cores = 0")
    with pytest.raises(SpecError, match=r"cluster.queue: must be a non-empty string"):
        table('queue = " "')
    with pytest.raises(AttributeError):
        _ = got.nodes


def test_memory_limit_auto_is_accepted_and_bad_sizes_keep_their_message() -> None:
    # Before the one schema, the CLI accepted `auto` but the resolution refused it.
    assert resolve_settings({"memory_limit": "auto"}, table("")).memory_limit == "auto"
    with pytest.raises(ClusterError, match=r"^--memory-limit: cannot read 'bogus' as a memory"):
        resolve_settings({"memory_limit": "bogus"}, table(""))
    with pytest.raises(ClusterError, match=r"^s.toml: cluster.memory_limit: must be a positive"):
        resolve_settings({}, table('memory_limit = "0"'), spec_path="s.toml")
    with pytest.raises(ClusterError, match=r"^--scheduler: unsupported scheme 'http://'"):
        resolve_settings({"scheduler": "http://h:1"}, table(""))


BIG = {"bins = 64": "bins = 20000", "levels = 10\n": "levels = 60\n"}


def _big_spec(tmp_path: Path, cluster: str = "") -> Path:
    text = small_spec_text(name="big", levels=10)
    for old, new in BIG.items():
        text = text.replace(old, new)
    path = tmp_path / "big.toml"
    path.write_text(text + (f"\n[cluster]\n{cluster}\n" if cluster else ""))
    return path


def test_the_resource_check_uses_the_one_resolution(tmp_path, capsys) -> None:
    """`cascade validate` checks memory against the backend the settings resolve to: Dask's
    scheduler-address now counts (a running scheduler's workers are not this machine), and a
    SLURM job's memory is what its worker has."""
    spec = _big_spec(tmp_path)
    assert main(["validate", str(spec)]) == 2
    assert "big.toml: cascade.bins: a reduce task needs about" in capsys.readouterr().err
    with dask.config.set({"scheduler-address": "tcp://127.0.0.1:1"}):
        assert main(["validate", str(spec)]) == 0
    capsys.readouterr()
    slurm = _big_spec(tmp_path, 'backend = "slurm"\nmemory = "1TB"')
    assert main(["validate", str(slurm)]) == 0
    capsys.readouterr()
    slurm = _big_spec(tmp_path, 'backend = "slurm"\nmemory = "8GB"')
    assert main(["validate", str(slurm)]) == 2
    err = capsys.readouterr().err
    assert "per worker of " + str(slurm) + ": cluster.memory;" in err, err


def test_validate_names_a_bad_cluster_value(tmp_path, capsys) -> None:
    spec = tmp_path / "s.toml"
    spec.write_text(small_spec_text(name="wt") + '\n[cluster]\nwalltime = "1h"\n')
    assert main(["validate", str(spec)]) == 2
    assert capsys.readouterr().err == (
        f"cascade: error: {spec}: cluster.walltime: must look like HH:MM:SS or D-HH:MM:SS, "
        "got '1h'\n"
    )


def test_the_user_guide_table_restates_the_schema() -> None:
    import re

    from pipeline.sweep import cluster_settings as cs

    text = (ROOT / "docs" / "user-guide.md").read_text()
    table_text = text.split("| flag | `[cluster]` key | Dask configuration | default |")[1]
    rows = [ln.split("|")[1:-1] for ln in table_text.split("\n\n")[0].splitlines()[2:]]
    seen = set()
    for flag_cell, key_cell, config_cell, default_cell in rows:
        for name in re.findall(r"`(\w+)", key_cell):
            s = cs.setting(name)
            seen.add(name)
            assert (s.flag or "—") in flag_cell, (name, flag_cell)
            if s.config_key:  # written out, or abbreviated after the first TLS key
                assert s.config_key.split("tls")[-1].lstrip(".").split(".")[-1] in config_cell
            default = cs.DEFAULT_JOBS if name == "jobs" else s.default
            if name != "backend" and default is not None:
                assert str(default) in default_cell, (name, default_cell)
    slurm_and_tls = {s.name for s in cs.SETTINGS if "slurm" in s.backends} - {"backend"}
    assert seen == slurm_and_tls | {"backend"}


def test_the_spec_and_the_flag_accept_the_same_adaptive_ranges() -> None:
    """One rule (cluster_values): ``[cluster] adapt = [MIN, MAX]`` is accepted exactly when
    ``--adapt MIN,MAX`` is, though each names the bad element in its own words."""
    from pipeline.sweep.cluster_values import SettingValueError, adapt_bounds

    for lo in range(-1, 4):
        for hi in range(-1, 5):
            try:
                adapt_bounds(f"{lo},{hi}")
                flag_ok = True
            except SettingValueError:
                flag_ok = False
            try:
                table(f"adapt = [{lo}, {hi}]")
                spec_ok = True
            except SpecError:
                spec_ok = False
            assert spec_ok == flag_ok, (lo, hi)
            assert flag_ok == (0 <= lo <= hi and hi >= 1), (lo, hi)
