"""Reliability: one writer per store, integrity checks, every expected failure one line.

Real processes where it matters (two `cascade run`s at once, SIGKILL, a full filesystem); the
rest in-process on the shared embedded cluster. Every repaired store is compared bit for bit
with a lone, undisturbed run of the same spec.
"""

from __future__ import annotations

import contextlib
import importlib
import json
import os
import shutil
import signal
import subprocess
import sys
import time
import zipfile
from pathlib import Path
from unittest import mock

import numpy as np
import pytest
import zarr

import pipeline
from pipeline import provenance
from pipeline.cli import main
from pipeline.model.grid import BinGrid
from pipeline.model.montecarlo import run_shard
from pipeline.model.montecarlo.reference import reference_shard_numpy
from pipeline.store import integrity, lock, quantize, run_store, zarr_io
from pipeline.store.run_store import RunStoreError
from pipeline.sweep.plan import make_plan
from pipeline.sweep.runner import run_sweep
from pipeline.sweep.spec import parse_spec
from pipeline.sweep.tasks import execute
from pipeline.sweep.workspace import Workspace, prepare_store, store_paths
from tests.cli_helpers import in_process
from tests.conftest import small_spec_text

CASCADE = str(Path(sys.executable).with_name("cascade"))
TINY = {"levels": 6, "prune": 4, "cascades": 8, "shards": 2}


def tiny_text(name: str) -> str:
    return small_spec_text(name=name, **TINY)


def store_arrays(store: Path) -> dict[str, np.ndarray]:
    """Every data array of the cascade and imf groups (not the bookkeeping)."""
    root = zarr.open_group(str(store), mode="r", use_consolidated=False)
    out = {}
    for group in ("cascade", "imf"):
        for name, arr in root[group].arrays():
            if name != "complete":
                out[f"{group}/{name}"] = np.asarray(arr[...])
    return out


def assert_bit_identical(store: Path, reference: dict[str, np.ndarray]) -> None:
    got = store_arrays(store)
    assert sorted(got) == sorted(reference)
    for name, values in reference.items():
        assert got[name].dtype == values.dtype, name
        # equal_nan: masked combinations are NaN in both
        np.testing.assert_array_equal(got[name], values, err_msg=name)


def run_cli(*args: str, cwd: Path, timeout: float = 180, env=None) -> subprocess.CompletedProcess:
    return subprocess.run(
        [CASCADE, *args], capture_output=True, text=True, cwd=cwd, timeout=timeout, env=env
    )


def cli_here(capsys, *args: str, cwd: Path) -> subprocess.CompletedProcess:
    """``run_cli`` in this process: ``main(args)`` in ``cwd``, without an interpreter start.
    A run's progress printer writes to this test's stderr, as it writes to a process's (its
    default stream is the stderr of the moment its module was imported)."""
    run_command = importlib.import_module("pipeline.cli.run")
    printer = run_command.ProgressPrinter

    def to_stderr(**kwargs):
        return printer(stream=sys.stderr, **kwargs)

    old = Path.cwd()
    os.chdir(cwd)
    try:
        with mock.patch.object(run_command, "ProgressPrinter", to_stderr):
            return in_process(list(args), capsys)
    finally:
        os.chdir(old)


def on(client) -> list[str]:
    """The flags of ``cascade run`` on the session's running cluster (no embedded one)."""
    return ["--scheduler", client.scheduler.address]


PROGRESS = (
    "dashboard: ",
    "store: ",
    "submitted: ",
    "[cascade]",
    "[evaluate]",
    "all tasks done",
    # the phases before the tasks (issue 8: a message for every phase over a second)
    "starting the embedded Dask cluster",
    "connecting to the Dask scheduler",
    "starting the Slurm cluster",
    "cluster ready in",
    "writing the store template",
    "template written in",
    "compiling the ",
    "kernels ready in",
    # the heartbeat after 8 s without a line (issue 38; the first line of stderr is stripped)
    "  ... still ",
    "... still ",
)


def assert_one_line(proc: subprocess.CompletedProcess, status: int, *needles: str) -> str:
    """Exit ``status`` and, besides progress lines, exactly one line on stderr: the error."""
    assert proc.returncode == status, proc.stderr
    lines = [s for s in proc.stderr.strip().splitlines() if not s.startswith(PROGRESS)]
    assert len(lines) == 1 and "Traceback" not in proc.stderr, proc.stderr
    assert lines[0].startswith("cascade"), lines[0]
    for n in needles:
        assert n in lines[0], (n, lines[0])
    return lines[0]


def assert_main_one_line(capsys, argv: list[str], status: int, *needles: str) -> str:
    """The same in this process (fast): ``main(argv)`` returns or exits with ``status``."""
    try:
        got = main(argv)
    except SystemExit as exc:  # argparse's own errors
        got = exc.code
    err = capsys.readouterr().err
    proc = subprocess.CompletedProcess(argv, got, "", err)
    return assert_one_line(proc, status, *needles)


@pytest.fixture(scope="module")
def reference(tmp_path_factory, dask_client) -> dict[str, np.ndarray]:
    """The arrays of a lone run of the tiny spec named ``rel``."""
    d = tmp_path_factory.mktemp("reference")
    report = run_sweep(
        parse_spec(tiny_text("rel")), d / "r", catalog_dir=d / "c", client=dask_client
    )
    return store_arrays(report.store)


@pytest.fixture
def complete_run(tmp_path, dask_client, reference):
    spec = parse_spec(tiny_text("rel"))
    report = run_sweep(spec, tmp_path / "r", catalog_dir=tmp_path / "c", client=dask_client)
    assert_bit_identical(report.store, reference)
    return spec, report


# ---------------------------------------------------------------- one writer per store


def test_lock_is_exclusive_names_its_holder_and_dies_with_it(tmp_path) -> None:
    store = tmp_path / "x.zarr"
    assert not lock.is_held(store)
    with lock.acquire(store) as held:
        assert held.path == tmp_path / "x.lock" and lock.is_held(store)
        holder = lock.read_holder(held.path)
        assert holder is not None and holder.pid == os.getpid()
        with pytest.raises(lock.StoreLockedError, match=f"pid {os.getpid()} on host"):
            lock.acquire(store)  # a second open file description: refused like another process
        assert lock.truthful_status("running", store) == "running"
    assert not lock.is_held(store)
    assert lock.truthful_status("running", store) == "interrupted (process gone)"
    assert lock.truthful_status("complete", store) == "complete"
    # a process that dies holding the lock releases it (the kernel does)
    code = (
        "import os, sys; from pathlib import Path; from pipeline.store import lock; "
        f"lock.acquire(Path({str(store)!r})); print('held', flush=True); os._exit(0)"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert out.stdout.strip() == "held", out.stderr
    assert not lock.is_held(store)


@pytest.mark.parametrize(
    ("first_workers", "delay_s"),
    [("1", 0.0), ("2", 0.3)],
    ids=["together", "second-after-0.3s-other-order"],
)
def test_two_runs_at_once_one_runs_the_other_exits_2(
    tmp_path, capsys, reference, first_workers, delay_s
) -> None:
    spec = tmp_path / "rel.toml"
    spec.write_text(tiny_text("rel"))
    second_workers = "2" if first_workers == "1" else "1"
    cmd = ["run", str(spec), "--store", "r"]
    first = subprocess.Popen(
        [CASCADE, *cmd, "--workers", first_workers],
        cwd=tmp_path,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    time.sleep(delay_s)
    second = run_cli(*cmd, "--workers", second_workers, cwd=tmp_path)
    out, err = first.communicate(timeout=300)
    statuses = sorted([first.returncode, second.returncode])
    assert statuses == [0, 2], (first.returncode, err, second.returncode, second.stderr)
    loser = second if second.returncode == 2 else None
    if loser is None:  # the second process took the lock first: the first one lost
        loser = subprocess.CompletedProcess(first.args, first.returncode, out, err)
    assert_one_line(loser, 2, "is in use by pid", "on host", "since")
    store = tmp_path / "r" / "rel.zarr"
    assert_bit_identical(store, reference)
    assert zarr_io.open_root(store, mode="r").attrs["status"] == "complete"
    assert "complete" in cli_here(capsys, "catalog", "list", cwd=tmp_path).stdout
    assert cli_here(capsys, "verify", str(store), cwd=tmp_path).returncode == 0


def test_second_run_while_the_first_finishes_changes_nothing(
    tmp_path, capsys, reference, dask_client
) -> None:
    """The variant where B started while A was deleting its shard files (issue 9, case 1)."""
    spec = tmp_path / "rel.toml"
    spec.write_text(tiny_text("rel"))
    first = subprocess.Popen(
        [CASCADE, "run", str(spec), "--store", "r", "--workers", "1"],
        cwd=tmp_path,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    # wait until A reports its last stage, then start B
    seen = ""
    assert first.stderr is not None
    for line in first.stderr:
        seen += line
        if "[evaluate]" in line:
            break
    # B in this process (another process than A's), on the session's cluster
    second = cli_here(capsys, "run", str(spec), "--store", "r", *on(dask_client), cwd=tmp_path)
    _, err = first.communicate(timeout=300)
    assert first.returncode == 0, seen + err
    if second.returncode == 2:
        assert_one_line(second, 2, "is in use by")
    else:  # B came after A had finished: a resume that finds nothing to do
        assert second.returncode == 0 and "0 computed" not in second.stdout
    assert_bit_identical(tmp_path / "r" / "rel.zarr", reference)
    listing = cli_here(capsys, "catalog", "list", cwd=tmp_path).stdout
    assert "complete" in listing and "interrupted" not in listing


def test_sigkill_of_the_client_is_reported_as_interrupted(
    tmp_path, capsys, reference, dask_client
) -> None:
    spec = tmp_path / "rel.toml"
    spec.write_text(tiny_text("rel"))
    proc = subprocess.Popen(
        [CASCADE, "run", str(spec), "--store", "r", "--workers", "1"],
        cwd=tmp_path,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
        start_new_session=True,  # its workers are in its process group: we can end them all
    )
    try:
        assert proc.stderr is not None
        for line in proc.stderr:
            if line.startswith("submitted"):
                break
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(timeout=60)
    finally:
        proc.stderr.close()
        with contextlib.suppress(ProcessLookupError):
            os.killpg(proc.pid, signal.SIGKILL)  # leftover workers of the killed client
    store = tmp_path / "r" / "rel.zarr"
    assert zarr_io.open_root(store, mode="r").attrs["status"] == "running"  # what it left
    listing = cli_here(capsys, "catalog", "list", cwd=tmp_path)
    assert "interrupted (process gone)" in listing.stdout and " running " not in listing.stdout
    show = cli_here(capsys, "catalog", "show", "rel", cwd=tmp_path)
    assert "status now: interrupted (process gone)" in show.stdout
    again = cli_here(capsys, "run", str(spec), "--store", "r", *on(dask_client), cwd=tmp_path)
    assert again.returncode == 0, again.stderr
    assert "previous run: interrupted (process gone)" in again.stderr
    assert_bit_identical(store, reference)


def test_sigterm_records_interrupted(tmp_path) -> None:
    spec = tmp_path / "rel.toml"
    spec.write_text(tiny_text("rel"))
    proc = subprocess.Popen(
        [CASCADE, "run", str(spec), "--store", "r", "--workers", "1"],
        cwd=tmp_path,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
    )
    assert proc.stderr is not None
    for line in proc.stderr:
        if line.startswith("submitted"):
            break
    proc.send_signal(signal.SIGTERM)
    rest = proc.stderr.read()
    proc.stderr.close()
    assert proc.wait(timeout=120) == 128 + signal.SIGTERM, rest
    assert "terminated; run the same command again to resume" in rest
    assert zarr_io.open_root(tmp_path / "r" / "rel.zarr", mode="r").attrs["status"] == (
        "interrupted"
    )


# the point: Python reports the lost exception as unraisable and goes on
@pytest.mark.filterwarnings("ignore::pytest.PytestUnraisableExceptionWarning")
def test_a_sigterm_lost_in_a_gc_callback_stops_the_run_at_the_next_event() -> None:
    """Python drops an exception raised while a gc callback runs; the guard raises it again."""
    import gc

    from pipeline.cli import SigtermGuard, Terminated
    from pipeline.sweep.events import RunFinished

    guard = SigtermGuard()
    seen: list[object] = []
    progress = guard.guarding(seen.append)
    progress(RunFinished(1.0))  # nothing received: events pass
    assert len(seen) == 1

    def callback(phase: str, info: dict) -> None:
        if phase == "start":
            guard(signal.SIGTERM, None)  # what the handler does when the signal lands here

    gc.callbacks.append(callback)
    try:
        gc.collect()  # the Terminated raised in the callback is discarded ("Exception ignored")
    finally:
        gc.callbacks.remove(callback)
    assert guard.received
    with pytest.raises(Terminated):
        progress(RunFinished(2.0))
    assert len(seen) == 1  # the event after the signal is not passed on


# ---------------------------------------------------------------- integrity of the store


def test_offgrid_identity_is_exact_and_the_per_axis_sum_is_not() -> None:
    """A value can be off the grid on both axes: sum + underflow + overflow overcounts."""
    grid = BinGrid(16, -0.1, 0.1)  # narrow: most values leave the grid, many on both axes
    r = run_shard(0.04, 12, 6, 30, grid, np.random.SeedSequence(3))
    ref = reference_shard_numpy(0.04, 12, 6, 30, grid, np.random.default_rng(3))
    for res in (r, ref):
        in_grid = np.array([lc.counts.sum() for lc in res.level_counts], dtype=np.uint64)
        np.testing.assert_array_equal(in_grid + res.off_grid, res.n_samples)
        per_axis = (res.underflow + res.overflow).sum(axis=1)
        assert (per_axis > res.off_grid).any()  # values off on both axes exist here
        for k in range(res.levels):
            assert (
                integrity.montecarlo_plane_problem(
                    in_grid[k], res.n_samples[k], res.off_grid[k], res.underflow[k],
                    res.overflow[k],
                )
                is None
            )  # fmt: skip
    bad = integrity.montecarlo_plane_problem(10, 12, 1, [1, 0], [0, 0])
    assert bad is not None and "!= n_samples = 12" in bad


def test_exact_tolerance_comes_from_the_stored_dtype() -> None:
    assert integrity.exact_mass_tolerance(np.float64) == 1e-9
    # float32: the cube encoding's bound on the plane's sum (pipeline.store.quantize), doubled
    assert integrity.exact_mass_tolerance(np.float32) == 2 * quantize.SUFFIX_TOLERANCE
    assert integrity.exact_plane_problem(1.0 - 5e-10, 0.0, np.float64) is None
    assert integrity.exact_plane_problem(1.0 - 2e-9, 0.0, np.float64) is not None
    assert integrity.exact_plane_problem(1.0 - 4e-7, 0.0, np.float32) is None
    assert integrity.exact_plane_problem(1.0 - 6e-7, 0.0, np.float32) is not None


def test_missing_chunks_are_found_named_and_only_they_recomputed(
    complete_run, tmp_path, capsys, reference, dask_client
) -> None:
    spec, report = complete_run
    store = report.store
    # one plane of the cube of St_L[0] and the D_peak chunk of St_L[1]
    counts = zarr_io.open_array(store, "cascade/counts", mode="r")
    counts_chunk = counts.metadata.encode_chunk_key((0, 4, 0, 0))
    (store / "cascade/counts" / counts_chunk).unlink()
    var = store / "imf/r_p_cm"
    chunks = [p for p in var.rglob("*") if p.is_file() and p.relative_to(var).parts[0] == "c"]
    assert chunks, "no r_p_cm chunk was written"
    victim = sorted(chunks)[-1]
    st_victim = int(victim.relative_to(var).parts[1])
    victim.unlink()
    verify = cli_here(capsys, "verify", str(store), cwd=tmp_path)
    assert verify.returncode == 1
    st0 = float(counts_St_L := zarr_io.open_array(store, "cascade/St_L", mode="r")[0])
    assert counts_St_L == min(spec.cascade.St_L)  # the store keeps St_L ascending
    assert f"cascade St_L[0] = {st0:g}, N = 5: cascade/counts: chunk {counts_chunk} is missing" in (
        verify.stdout
    )
    assert f"imf St_L[{st_victim}]" in verify.stdout and "imf/r_p_cm: chunk" in verify.stdout
    with pytest.raises(integrity.DamagedRunError, match="imf/r_p_cm: chunk"):
        pipeline.open_run(str(store))
    assert "imf" in pipeline.open_run(str(store), verify=False).children
    again = run_sweep(spec, tmp_path / "r", catalog_dir=tmp_path / "c", client=dask_client)
    # the damaged cascade region (and its imf region) and the damaged imf region, nothing else
    assert again.cascade_tasks == 1
    assert again.evaluate_tasks == len({0, st_victim})
    assert_bit_identical(store, reference)
    assert cli_here(capsys, "verify", str(store), cwd=tmp_path).returncode == 0


def test_changed_plane_is_found_by_its_checksum(complete_run, tmp_path, reference, dask_client):
    spec, report = complete_run
    arr = zarr_io.open_array(report.store, "cascade/counts")
    plane = np.asarray(arr[1, 2])
    i, j = np.unravel_index(np.argmax(plane), plane.shape)
    plane[i, j] -= 1  # move one count to the neighbouring bin: the mass stays right
    plane[i, (j + 1) % plane.shape[1]] += 1
    arr[1, 2] = plane
    damage, _ = integrity.verify_store(report.store)
    assert [(d.group, d.st_index, d.N) for d in damage] == [("cascade", 1, 3)]
    assert "differs from the checksum" in damage[0].what
    run_sweep(spec, tmp_path / "r", catalog_dir=tmp_path / "c", client=dask_client)
    assert_bit_identical(report.store, reference)


def _flip_a_byte_inside(path: Path, member: str) -> None:
    with zipfile.ZipFile(path) as zf:
        info = zf.getinfo(member)
    data = bytearray(path.read_bytes())
    # local header: 30 bytes + name + extra, then the compressed data
    name_len = int.from_bytes(data[info.header_offset + 26 : info.header_offset + 28], "little")
    extra_len = int.from_bytes(data[info.header_offset + 28 : info.header_offset + 30], "little")
    start = info.header_offset + 30 + name_len + extra_len
    data[start + info.compress_size // 2] ^= 0x10
    path.write_bytes(bytes(data))


def _swap(path: Path, work: Path) -> None:
    shutil.copyfile(work / "st000-shard0000.npz", path)


def _truncate(path: Path, work: Path) -> None:
    path.write_bytes(path.read_bytes()[: path.stat().st_size // 2])


def _empty(path: Path, work: Path) -> None:
    path.write_bytes(b"")


def _bit_flip(path: Path, work: Path) -> None:
    _flip_a_byte_inside(path, "flat_counts.npy")


@pytest.mark.parametrize("damage", [_swap, _truncate, _empty, _bit_flip], ids=lambda f: f.__name__)
def test_damaged_shard_file_is_named_and_recomputed(
    tmp_path, reference, dask_client, caplog, damage
) -> None:
    spec = parse_spec(tiny_text("rel"))
    plan = make_plan(spec)
    _, work = store_paths(spec, tmp_path / "r")
    ws = Workspace("unused", str(work), spec.spec_hash)
    # an earlier attempt finished every shard of St_L[0] and was killed
    for t in plan.shards_of(0):
        assert execute(t, ws).ran
    victim = work / "st000-shard0001.npz"
    damage(victim, work)
    bad = integrity.damaged_shard_files(work, spec.spec_hash, [provenance.engine_version()])
    assert [p.name for p, _ in bad] == [victim.name]
    with caplog.at_level("WARNING", logger="pipeline.store.shards"):
        report = run_sweep(spec, tmp_path / "r", catalog_dir=tmp_path / "c", client=dask_client)
    named = [r.getMessage() for r in caplog.records if str(victim) in r.getMessage()]
    assert len(named) == 1 and "recomputing" in named[0], caplog.text
    assert report.shards_found_on_disk == 1
    assert report.shards_executed == len(plan.shard_tasks) - 1
    assert_bit_identical(report.store, reference)


def test_shard_file_of_another_engine_version_is_not_used(tmp_path, caplog) -> None:
    spec = parse_spec(tiny_text("rel"))
    plan = make_plan(spec)
    t = plan.shards_of(0)[0]
    r = run_shard(t.St_L, t.levels, t.prune_level, t.cascades, plan.grid, t.seed_sequence())
    from pipeline.store import shards

    path = shards.shard_path(tmp_path, t.key.name)
    shards.write_shard(path, r, spec.spec_hash, (0, 0), "0.0.1+src.other")
    keys = [(t.key.name, 0, 0)]
    with caplog.at_level("WARNING", logger="pipeline.store.shards"):
        assert shards.finished_shards(tmp_path, keys, spec.spec_hash, ["0.1+src.this"]) == set()
    assert "written by engine 0.0.1+src.other" in caplog.text
    assert not path.exists()


# ---------------------------------------------------------------- provenance on resume


def test_source_hash_sees_a_modified_tree(tmp_path) -> None:
    src = Path(run_store.__file__).resolve().parents[1]
    copy = tmp_path / "pipeline"
    shutil.copytree(src, copy, ignore=shutil.ignore_patterns("__pycache__"))
    before = provenance.source_hash(copy)
    assert before == provenance.source_hash(src)
    with open(copy / "model" / "grid.py", "a") as fh:
        fh.write("\n# an edit\n")
    assert provenance.source_hash(copy) != before


def test_resume_with_another_code_version_is_refused_unless_allowed(
    tmp_path, capsys, dask_client, reference
) -> None:
    spec = parse_spec(tiny_text("rel"))
    report = run_sweep(spec, tmp_path / "r", catalog_dir=tmp_path / "c", client=dask_client)
    store = report.store
    root = zarr_io.open_root(store)
    other = dict(provenance.code_version(), source_hash="0" * 64)
    root.attrs["code_versions"] = json.dumps([other])
    zarr_io.mark_incomplete(store, "imf", 1)  # something left to do
    before = json.dumps(dict(zarr_io.open_root(store, mode="r").attrs), sort_keys=True)
    with pytest.raises(RunStoreError, match="refusing to mix results of two code versions"):
        run_sweep(spec, tmp_path / "r", catalog_dir=tmp_path / "c", client=dask_client)
    assert json.dumps(dict(zarr_io.open_root(store, mode="r").attrs), sort_keys=True) == before
    spec_file = tmp_path / "rel.toml"
    spec_file.write_text(tiny_text("rel"))
    refused = cli_here(
        capsys, "run", str(spec_file), "--store", "r", "--catalog", "c", cwd=tmp_path
    )
    assert_one_line(refused, 2, "--allow-mixed-versions", str(store))
    run_sweep(
        spec,
        tmp_path / "r",
        catalog_dir=tmp_path / "c",
        client=dask_client,
        allow_mixed_versions=True,
    )
    versions = json.loads(zarr_io.open_root(store, mode="r").attrs["code_versions"])
    assert versions == [other, provenance.code_version()]
    assert_bit_identical(store, reference)


# ---------------------------------------------------------------- a full disk


def _mount_tmpfs(where: Path, size: str) -> None:
    where.mkdir(parents=True, exist_ok=True)
    out = subprocess.run(
        ["mount", "-t", "tmpfs", "-o", f"size={size}", "tmpfs", str(where)],
        capture_output=True,
        text=True,
    )
    if out.returncode != 0:
        if os.environ.get("CI"):
            pytest.fail(f"cannot mount a tmpfs in CI: {out.stderr.strip()}")
        pytest.skip(f"cannot mount a tmpfs here: {out.stderr.strip()}")


def _used_bytes(path: Path) -> int:
    st = os.statvfs(path)
    return (st.f_blocks - st.f_bfree) * st.f_frsize


def test_full_disk_is_one_line_and_a_rerun_completes(
    tmp_path, capsys, reference, dask_client
) -> None:
    spec = tmp_path / "rel.toml"
    spec.write_text(tiny_text("rel"))
    disk = tmp_path / "disk"
    _mount_tmpfs(disk, "64m")
    try:
        # how much the template takes on this filesystem; the data needs some pages more
        empty = _used_bytes(disk)
        plan = make_plan(parse_spec(tiny_text("rel")))
        prepare_store(plan, disk / "t" / "rel.zarr", disk / "t" / "c")
        template = _used_bytes(disk) - empty
        shutil.rmtree(disk / "t")
        # first while creating the template, then while writing shards and regions
        for size in (template // 2, template + 16 * 4096):
            remount = ["mount", "-o", f"remount,size={max(size, 4096)}", str(disk)]
            subprocess.run(remount, check=True)
            failed = run_cli("run", str(spec), "--store", "r", "--catalog", "c", cwd=disk)
            assert_one_line(failed, 1, "No space left on device", "run the same command again")
            assert not list(disk.rglob("*.tmp-*")) and not list(disk.rglob("*.partial"))
            entry = disk / "c" / "rel.toml"
            if entry.exists():  # a catalog entry it could write says so truthfully
                status = cli_here(capsys, "catalog", "--catalog", "c", "list", cwd=disk).stdout
                assert "interrupted" in status and "running " not in status
        subprocess.run(["mount", "-o", "remount,size=64m", str(disk)], check=True)
        rerun = ["run", str(spec), "--store", "r", "--catalog", "c", *on(dask_client)]
        again = cli_here(capsys, *rerun, cwd=disk)
        assert again.returncode == 0, again.stderr
        assert_bit_identical(disk / "r" / "rel.zarr", reference)
    finally:
        subprocess.run(["umount", "-l", str(disk)], capture_output=True)


# ---------------------------------------------------------------- limits up front


@pytest.mark.parametrize(
    ("edits", "key"),
    [
        ([("cascades = 8", "cascades = 100000000000000000000000000000000")], "cascade.cascades"),
        (
            [("cascades = 8", "cascades = 100000000000000"), ("shards = 2", "shards = 10**14")],
            "cascade.shards",
        ),
        # 20000^2 bins x 60 levels: ~190 GiB for one reduce task, on any machine
        ([("bins = 64", "bins = 20000"), ("levels = 6\n", "levels = 60\n")], "cascade.bins"),
        ([("log10_range = [-6.0, 6.0]", "log10_range = [-1e308, 1e308]")], "cascade.log10_range"),
        ([("St_L = [0.04, 0.01]", "St_L = [1e-300]")], "cascade.St_L[0]"),
    ],
)
def test_specs_that_cannot_run_are_refused_within_5_s(tmp_path, capsys, edits, key) -> None:
    spec = tmp_path / "big.toml"
    text = tiny_text("big")
    for old, new in edits:
        assert old in text
        text = text.replace(old, new.replace("10**14", str(10**14)))
    spec.write_text(text)
    for command in (["validate", str(spec)], ["run", str(spec), "--store", str(tmp_path / "r")]):
        t0 = time.perf_counter()
        assert main(command) == 2
        assert time.perf_counter() - t0 < 5.0
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and f"big.toml: {key}:" in err[0], err
    assert not (tmp_path / "r").exists()


def test_long_lists_validate_in_linear_time(tmp_path, capsys) -> None:
    values = ", ".join(repr(1e-6 * (i + 1)) for i in range(100_000))
    spec = tmp_path / "long.toml"
    text = tiny_text("long").replace("St_L = [0.04, 0.01]", f"St_L = [{values}]")
    spec.write_text(text.replace("shards = 2", "shards = 1"))
    t0 = time.perf_counter()
    assert main(["validate", str(spec)]) == 0
    assert time.perf_counter() - t0 < 5.0
    assert "100000 St_L" in capsys.readouterr().out
    dup = text.replace(f"St_L = [{values}]", f"St_L = [{values}, 1e-06]")
    spec.write_text(dup.replace("shards = 2", "shards = 1"))
    t0 = time.perf_counter()
    assert main(["validate", str(spec)]) == 2
    assert time.perf_counter() - t0 < 5.0
    err = capsys.readouterr().err
    assert "cascade.St_L[100000]: duplicate value 1e-06 (already at cascade.St_L[0])" in err


@pytest.mark.parametrize(
    ("args", "needle"),
    [
        (["--workers", "-1"], "--workers: must be >= 1, got -1"),
        (["--workers", "0"], "--workers: must be >= 1, got 0"),
        (["--threads-per-worker", "0"], "--threads-per-worker: must be >= 1"),
        (["--memory-limit", "bogus"], "--memory-limit: cannot read 'bogus'"),
        (["--memory-limit", "1kB"], "--memory-limit"),
        (["--scheduler", "http://127.0.0.1:8786"], "unsupported scheme 'http://'"),
        (["--scheduler", "127.0.0.1:8786"], "not a scheduler address"),
    ],
)
def test_bad_run_arguments_are_one_line_exit_2(tmp_path, monkeypatch, capsys, args, needle):
    spec = tmp_path / "rel.toml"
    spec.write_text(tiny_text("rel"))
    monkeypatch.chdir(tmp_path)
    t0 = time.perf_counter()
    assert_main_one_line(capsys, ["run", str(spec), "--store", "r", *args], 2, needle)
    assert time.perf_counter() - t0 < 5  # refused up front, not after waiting for workers
    assert not (tmp_path / "r").exists() and not (tmp_path / "catalog").exists()


def test_bad_argument_in_a_real_process_is_one_line(tmp_path) -> None:
    spec = tmp_path / "rel.toml"
    spec.write_text(tiny_text("rel"))
    out = run_cli("run", str(spec), "--memory-limit", "bogus", "--workers", "0", cwd=tmp_path)
    assert_one_line(out, 2, "--workers: must be >= 1, got 0")


@pytest.mark.parametrize(
    ("args", "needle"),
    [
        (["--St-L", "1e-300"], "--St-L must lie in [1e-12, 10], got 1e-300"),
        (["--St-L", "1e-3", "--bins", "100000000"], "--bins: must be between 2 and 20000"),
    ],
)
def test_bad_concentration_arguments_are_refused_fast(capsys, args, needle) -> None:
    base = ["--alpha", "1e-4", "--region", "inner", "--ell-km", "700", "--fractions", "0.5"]
    t0 = time.perf_counter()
    assert main(["concentration", *args, *base]) == 2
    assert time.perf_counter() - t0 < 5.0
    assert needle in capsys.readouterr().err


# ---------------------------------------------------------------- environment failures


def test_environment_failures_are_one_line_exit_1(tmp_path, monkeypatch, capsys) -> None:
    spec = tmp_path / "rel.toml"
    spec.write_text(tiny_text("rel"))
    monkeypatch.chdir(tmp_path)
    (tmp_path / "afile").write_text("")
    run = ["run", str(spec), "--store"]
    assert_main_one_line(capsys, [*run, "afile"], 1, "--store afile: is a file")
    assert_main_one_line(capsys, [*run, "afile/below"], 1, "afile/below", "Not a directory")
    ro = tmp_path / "ro"
    ro.mkdir()
    mounted = subprocess.run(
        ["mount", "-t", "tmpfs", "-o", "ro,size=1m", "tmpfs", str(ro)], capture_output=True
    )
    if mounted.returncode == 0:
        try:
            assert_main_one_line(capsys, [*run, "ro/r"], 1, "ro/r", "Read-only file system")
            assert_main_one_line(
                capsys, [*run, "r", "--catalog", "ro/c"], 1, "ro/c", "Read-only file system"
            )
            assert not (tmp_path / "r" / "rel.zarr").exists()  # refused before creating it
            # and before its lock file (issue 33, 12: a read-only catalog left r/rel.lock)
            assert not (tmp_path / "r").exists()
        finally:
            subprocess.run(["umount", "-l", str(ro)], capture_output=True)
    elif os.environ.get("CI"):
        pytest.fail("cannot mount a read-only tmpfs in CI")
    # an unreachable scheduler, in a real process: one line, and nothing was created or
    # registered (the cluster is reached before the store is claimed)
    env = dict(os.environ, DASK_DISTRIBUTED__COMM__TIMEOUTS__CONNECT="2s")
    unreachable = run_cli(*run, "r", "--scheduler", "tcp://127.0.0.1:9", cwd=tmp_path, env=env)
    assert_one_line(unreachable, 1, "--scheduler tcp://127.0.0.1:9: cannot connect")
    listing = cli_here(capsys, "catalog", "list", cwd=tmp_path).stdout
    # nothing is registered before the cluster answers (issue 8): no entry, so none "running"
    assert "rel" not in listing and "no runs registered" in listing
    assert not (tmp_path / "r" / "rel.zarr").exists()


def test_corrupt_catalog_entry_is_named(tmp_path, capsys) -> None:
    cat = tmp_path / "catalog"
    cat.mkdir()
    (cat / "rel.toml").write_text("name = [\n")
    listing = cli_here(capsys, "catalog", "list", cwd=tmp_path)
    assert listing.returncode == 0 and "no readable runs registered" in listing.stdout
    assert "catalog/rel.toml: not valid TOML" in listing.stderr
    spec = tmp_path / "rel.toml"
    spec.write_text(tiny_text("rel"))
    out = cli_here(capsys, "run", str(spec), "--store", "r", cwd=tmp_path)
    assert_one_line(out, 2, "catalog/rel.toml: not valid TOML", "fix or remove this entry")
    assert not (tmp_path / "r" / "rel.zarr").exists()


def test_checksums_ignore_nan_payload_and_zero_sign_but_not_values() -> None:
    """Values are hashed canonically (one NaN pattern, -0.0 as 0.0): a region whose NaN bits or
    zero signs differ after a round trip is not reported damaged; any changed value is."""
    values = np.array([1.5, np.nan, 0.0, 2.0**-1074])
    other_nan = values.copy()
    other_nan.view(np.uint64)[1] = 0xFFF8000000000001  # another quiet NaN
    negative_zero = values.copy()
    negative_zero[2] = -0.0
    changed = values.copy()
    changed[0] = np.nextafter(1.5, 2.0)
    base = integrity.content_checksum(values)
    assert integrity.content_checksum(other_nan) == base
    assert integrity.content_checksum(negative_zero) == base
    assert integrity.content_checksum(changed) != base
    plane = np.ones((3, 3), np.float32)
    assert integrity.plane_checksum(plane, other_nan) == integrity.plane_checksum(plane, values)
    assert integrity.plane_checksum(plane, changed) != integrity.plane_checksum(plane, values)
