"""One writer per store on object storage (pipeline.store.lease) against the real S3 server:
the lease is created with a conditional write, refused with its holder named, taken over only
after its expiry, and every write of a task is fenced on its token."""

from __future__ import annotations

import dataclasses
import threading
import time

import obstore
import pytest

from pipeline.store import lease, location
from pipeline.sweep.events import TaskFinished, TasksSubmitted
from pipeline.sweep.runner import run_sweep
from pipeline.sweep.spec import parse_spec
from pipeline.sweep.tasks import TaskFailedError
from tests.conftest import small_spec_text


def _store(bucket: str, name: str = "leased") -> location.S3Path:
    path = location.as_path(f"s3://{bucket}/runs/{name}.zarr")
    assert isinstance(path, location.S3Path)
    return path


def _overwrite(path: location.S3Path, **changes: object) -> None:
    """Replace the lease object at ``path`` by one with ``changes`` (as another run would)."""
    current = lease._read(path)
    assert current is not None
    record = dataclasses.replace(current[0], **changes)
    obstore.put(path.object_store(), path.key, record.to_bytes())


def test_a_held_lease_is_refused_naming_its_holder_and_free_after_release(s3_bucket) -> None:
    store = _store(s3_bucket)
    with lease.acquire(store) as held:
        assert held.held and lease.is_held(store)
        with pytest.raises(lease.LeaseHeldError) as refused:
            lease.acquire(store)
        text = str(refused.value)
        assert str(store) in text and f"pid {held.record.pid}" in text
        assert held.record.host in text and "expires in" in text
        assert held.renew() and held.held
    assert not location.as_path(f"s3://{s3_bucket}/runs/leased.lock").exists()
    with lease.acquire(store):  # released: free again
        pass


def test_a_stale_lease_is_taken_over_only_after_its_expiry(s3_bucket) -> None:
    store = _store(s3_bucket)
    killed = lease.acquire(store)
    killed._stop.set()  # a killed run: no renewal, no release
    path = lease.lease_path(store)
    _overwrite(path, expires=time.time() + 30)
    with pytest.raises(lease.LeaseHeldError, match="expires in"):
        lease.acquire(store)  # not yet expired: refused
    _overwrite(path, expires=time.time() - 1)
    with lease.acquire(store) as taker:
        assert taker.token != killed.token
        # the killed run's last writes are fenced off, and its renewal finds the lease gone
        with pytest.raises(lease.LeaseLostError, match="lease is gone"):
            lease.check_token(store, killed.token)
        assert not killed.renew() and killed.lost.is_set()
        lease.check_token(store, taker.token)  # the new holder's token passes


def test_two_concurrent_runs_one_writes_the_other_is_refused(s3_bucket, dask_inproc, tmp_path):
    text = small_spec_text(name="twice")
    url = f"s3://{s3_bucket}/runs"
    submitted, go_on = threading.Event(), threading.Event()
    outcome: dict[str, object] = {}

    def hold_at_submission(event: object) -> None:
        if isinstance(event, TasksSubmitted):
            submitted.set()
            go_on.wait(60)

    def first() -> None:
        try:
            outcome["report"] = run_sweep(
                parse_spec(text),
                url,
                catalog_dir=tmp_path / "c1",
                client=dask_inproc,
                progress=hold_at_submission,
            )
        except BaseException as err:  # (reported by the assertion below)
            outcome["error"] = err

    thread = threading.Thread(target=first)
    thread.start()
    try:
        assert submitted.wait(120), outcome
        with pytest.raises(lease.LeaseHeldError, match="one run per store at a time"):
            run_sweep(parse_spec(text), url, catalog_dir=tmp_path / "c2", client=dask_inproc)
    finally:
        go_on.set()
        thread.join(180)
    assert "error" not in outcome, outcome
    assert not (tmp_path / "c2").exists()  # the refused run registered nothing
    # the first run released its lease: a third run finds the store complete
    again = run_sweep(parse_spec(text), url, catalog_dir=tmp_path / "c1", client=dask_inproc)
    assert again.shards_executed == 0


def test_the_workers_of_a_run_whose_lease_was_taken_over_write_nothing(
    s3_bucket, dask_inproc, tmp_path
) -> None:
    from pipeline.store import zarr_io

    text = small_spec_text(name="fenced", shards=6)
    url = f"s3://{s3_bucket}/runs"
    store = _store(s3_bucket, "fenced")
    taken = {}

    def take_over_after_the_first_task(event: object) -> None:
        if isinstance(event, TaskFinished) and not taken:
            # another run took the lease over (its holder seemed gone)
            _overwrite(lease.lease_path(store), token="another-run", pid=1)
            taken["at"] = time.time()

    with pytest.raises(TaskFailedError) as failed:
        run_sweep(
            parse_spec(text),
            url,
            catalog_dir=tmp_path / "c",
            client=dask_inproc,
            progress=take_over_after_the_first_task,
        )
    assert isinstance(failed.value.error, lease.LeaseLostError)
    assert "now held by" in str(failed.value.error)
    # no region was written after the lease was lost (the cube needs all 6 shards of a St_L)
    assert zarr_io.completed(store, "cascade") == frozenset()
    assert zarr_io.completed(store, "imf") == frozenset()
    # nor did its client record anything: the status is what it wrote before losing the lease
    from pipeline.store import run_store

    assert run_store.read_attrs(store)["status"] == "running"
    # the lease is the other run's still: the fenced run did not delete it
    current = lease._read(lease.lease_path(store))
    assert current is not None and current[0].token == "another-run"
