"""verify_run: every completed region checked at the speed of reading the store."""

from __future__ import annotations

import logging
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from pipeline.store import zarr_io
from pipeline.store.integrity.checksums import Damage, UnreadableFileError, _read
from pipeline.store.integrity.decode import _check_plane, _region_context
from pipeline.store.integrity.fingerprints import (
    _cascade_method,
    _CubeFiles,
    _plane_name,
    _read_file,
    create_fingerprints,
    file_fingerprint,
    has_fingerprints,
    record_fingerprints,
    recorded_fingerprint_rows,
)
from pipeline.store.integrity.regions import (
    _verify_imf_regions,
    has_manifest,
    verify_cascade_region,
)
from pipeline.store.location import as_path
from pipeline.store.vocabulary import CASCADE_GROUP, IMF_GROUP

log = logging.getLogger(__name__)


@dataclass
class RunCheck:
    """What :func:`verify_run` found and did."""

    damage: list[Damage]
    done: dict[str, np.ndarray]  # completion flags per group, as verify_store returns them
    by_fingerprint: list[int]  # cascade regions whose stored bytes match their fingerprints
    decoded: list[int]  # cascade regions checked by decoding every plane
    #: the stored-bytes fingerprints of the decoded regions found intact (for
    #: :func:`record_fingerprints`, by a caller holding the store's lock)
    fingerprints: dict[int, tuple[np.ndarray, np.uint64]]
    stored_bytes_read: int = 0
    decoded_bytes: int = 0  # bytes of plane values decoded (written inner chunks)
    seconds: float = 0.0


def _fingerprints_match(
    files: _CubeFiles, st_index: int, planes_want: np.ndarray, level_want: np.uint64
) -> tuple[bool, int]:
    """Whether cascade region ``st_index`` still has the stored bytes its recorded fingerprints
    say (False when none are recorded), and the bytes read to tell."""
    if level_want == 0 or not planes_want.all():
        return False, 0
    try:
        level, read = files.level_fingerprint(st_index)
    except UnreadableFileError as err:
        raise err.naming(f"per-level files of {_region_label(files.store, st_index)}") from None
    if level != level_want:
        return False, read
    for k, (path, want) in enumerate(zip(files.plane_paths(st_index), planes_want, strict=True)):
        try:
            data = _read_file(path)
        except UnreadableFileError as err:
            raise err.naming(f"{files.name} {_region_label(files.store, st_index, k)}") from None
        read += 0 if data is None else len(data)
        if file_fingerprint(data) != want:
            return False, read
    return True, read


def _region_label(store: Path, st_index: int, k: int | None = None) -> str:
    """``St_L[i] = x, N = n`` of a cube region or plane (read when an error needs it)."""
    St_L = float(np.asarray(_read(store, "cascade/St_L")[st_index]))
    where = f"St_L[{st_index}] = {St_L:g}"
    if k is not None:
        where += f", N = {int(np.asarray(_read(store, 'cascade/N')[k]))}"
    return where


def verify_run(store: Path, *, quick: bool = False, threads: int | None = None) -> RunCheck:
    """Check every completed region of a run, as :func:`verify_store` does, at the speed of
    reading the store (the same damage, described alike, in the same order).

    ``quick``: a cascade region whose files match the stored-bytes fingerprints recorded when it
    was written is not decoded (those bytes were checked); every other completed region is
    decoded and checked (mass identity and checksum of every plane). ``threads`` decode planes
    in parallel (default: one per usable core). The ``imf`` regions are always decoded and
    checked against their checksums (a few MB). Read-only.
    """
    import time
    from concurrent.futures import ThreadPoolExecutor

    t0 = time.perf_counter()
    store = as_path(store)
    done = {g: zarr_io.completed_flags(store, g) for g in (CASCADE_GROUP, IMF_GROUP)}
    regions = [int(i) for i in np.flatnonzero(done[CASCADE_GROUP])]
    check = RunCheck([], done, [], [], {})
    if threads is None:
        threads = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else 2
    per_region: dict[int, list[Damage]] = {}
    with ThreadPoolExecutor(max_workers=max(1, threads)) as pool:
        to_decode = regions
        if quick and has_fingerprints(store) and regions:
            files = _CubeFiles.of(store)
            planes_want, level_want = recorded_fingerprint_rows(store, regions)
            rows = dict(zip(regions, range(len(regions)), strict=True))
            matches = pool.map(
                lambda i: _fingerprints_match(files, i, planes_want[rows[i]], level_want[rows[i]]),
                regions,
            )
            to_decode = []
            for i, (match, read) in zip(regions, matches, strict=True):
                check.stored_bytes_read += read
                (check.by_fingerprint if match else to_decode).append(i)
        futures = {}
        through_zarr = {}
        contexts = {}
        for i in to_decode:
            ctx = _region_context(store, i)
            if isinstance(ctx, list):
                per_region[i] = ctx
            elif ctx is None:
                through_zarr[i] = pool.submit(verify_cascade_region, store, i)
            else:
                contexts[i] = ctx
                futures[i] = [
                    pool.submit(_check_plane, store, ctx, k) for k in range(len(ctx.paths))
                ]
        for i in to_decode:
            if i in through_zarr:
                per_region[i] = through_zarr[i].result()
            elif i in futures:
                ctx = contexts[i]
                results = [f.result() for f in futures[i]]
                per_region[i] = [
                    Damage(CASCADE_GROUP, i, ctx.St_L, int(ctx.levels[r.k]), what)
                    for r in results
                    for what in r.damage
                ]
                check.stored_bytes_read += sum(r.stored_bytes for r in results)
                check.decoded_bytes += sum(r.decoded_bytes for r in results)
                if not per_region[i]:
                    planes = np.array([r.fingerprint for r in results], dtype=np.uint64)
                    try:
                        level, read = _CubeFiles.of(store).level_fingerprint(i)
                    except UnreadableFileError as err:
                        where = f"per-level files of {_region_label(store, i)}"
                        raise err.naming(where) from None
                    check.stored_bytes_read += read
                    check.fingerprints[i] = (planes, level)
            check.decoded.append(i)
    for i in regions:
        check.damage += per_region.get(i, [])
    check.damage += _verify_imf_regions(store, [int(i) for i in np.flatnonzero(done[IMF_GROUP])])
    check.seconds = time.perf_counter() - t0
    return check


def record_checked_regions(store: Path, check: RunCheck) -> None:
    """Record the fingerprints of the regions ``check`` decoded and found intact (adding the
    fingerprint arrays to a store written before them). The caller holds the store's lock."""
    store = as_path(store)
    # (a store without a checksum manifest has only its mass identities checked: not sealed)
    if not check.fingerprints or not has_manifest(store):
        return
    if not has_fingerprints(store):
        shape = _read(store, _plane_name(_cascade_method(store))).shape
        create_fingerprints(store, int(shape[0]), int(shape[1]))
        zarr_io.consolidate(store)
    for i, fingerprints in sorted(check.fingerprints.items()):
        record_fingerprints(store, i, fingerprints)
