"""Copying one ``St_L`` region of an exact cube from another run's store (the cube reuse of
docs/spec.md#cube-reuse), checked as a fresh solve is checked (:mod:`pipeline.store.cube`)."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import numpy as np

from pipeline.store import atomic, cube, integrity, location, shard_write, zarr_io
from pipeline.store.location import as_path

GROUP = cube.GROUP


def copy_exact_region(source: Path, store: Path, St_L: float) -> None:
    """:func:`copy_exact_levels` without looking at the planes."""
    for _ in copy_exact_levels(source, store, St_L):
        pass


def copy_exact_levels(source: Path, store: Path, St_L: float) -> Iterator[tuple[int, np.ndarray]]:
    """Copy the ``St_L`` label of an exact cube from ``source`` (another run's store with the
    same cube) into ``store``, checked as :func:`write_exact_region` checks a fresh solve.

    Where both stores encode the cube alike and hold ``St_L`` at the same position, each
    plane's shard file is copied as bytes (atomically: a temporary file renamed into place) and
    then read back from ``store``; otherwise planes are decoded and re-encoded. A plane read
    back whose bytes have the stored-bytes fingerprint ``source`` recorded for that plane,
    from a region whose per-level files also have theirs, is the plane ``source``'s writer
    checked: its mass and checksum are taken from ``source``'s record (the trust a resume gives
    a fingerprint, docs/integrity-checks.md). Every other plane must pass the mass identity
    on its decoded values and, where ``source`` has an integrity manifest, match the checksum
    recorded there. Its checksum is recorded in ``store``'s manifest. ``source`` is only read.
    Raises :class:`~pipeline.store.integrity.IntegrityError` naming the source and the plane
    when a check fails.

    Yields ``(N_index, plane)`` after each plane is copied and checked: ``plane`` is what a
    reader of ``store`` decodes (float32), so a caller can evaluate it without reading the cube
    again (:func:`write_exact_levels` does the same for a solve). The region is recorded when
    the iterator is exhausted.
    """
    source, store = as_path(source), as_path(store)
    if zarr_io.open_root(source, mode="r")[GROUP].attrs.get("method") != "exact":
        raise ValueError(f"{source}: not an exact cube")
    i_src = zarr_io.st_l_position(source, GROUP, St_L)
    i = zarr_io.st_l_position(store, GROUP, St_L)
    src = zarr_io.open_array(source, f"{GROUP}/probability", mode="r")
    dst = zarr_io.open_array(store, f"{GROUP}/probability")
    if src.shape[1:] != dst.shape[1:]:
        raise ValueError(f"{source}: cube planes {src.shape[1:]} differ from {dst.shape[1:]}")
    as_bytes = i == i_src and src.metadata.to_dict() == dst.metadata.to_dict()
    off = np.asarray(zarr_io.open_array(source, f"{GROUP}/off_grid_probability", mode="r")[i_src])
    recorded = None
    if integrity.has_manifest(source):
        recorded = np.asarray(
            zarr_io.open_array(source, f"{integrity.GROUP}/{integrity.CASCADE_CHECKSUM}", "r")[
                i_src
            ]
        )
    trusted = _trusted_fingerprints(source, i_src) if as_bytes and recorded is not None else None
    n_levels = dst.shape[1]
    stored_mass = np.zeros(n_levels, dtype=np.float64)
    checksums = np.zeros(n_levels, dtype=np.uint64)
    copied = np.zeros(n_levels, dtype=np.uint64)  # fingerprints of the copied files
    layout = integrity.plane_layout(dst)
    for k in range(n_levels):
        known: tuple[float, np.uint64] | None = None
        if as_bytes:
            key = dst.metadata.encode_chunk_key((i, k, 0, 0))
            data = _copy_plane_file(
                source / GROUP / "probability" / key, store / GROUP / "probability" / key
            )
            copied[k] = fingerprint = integrity.file_fingerprint(data)
            plane = (
                np.asarray(dst[i, k]) if layout is None else integrity.decode_plane(data, layout)[0]
            )
            if trusted is not None and recorded is not None and trusted[0][k] == fingerprint:
                known = (float(trusted[1][k]), np.uint64(recorded[k]))
        else:
            plane = np.asarray(src[i_src, k])
            shard_write.write_plane(dst, (i, k), plane)
        if known is not None:  # the bytes source's writer checked: its record holds for them
            mass, checksum = known
        else:
            mass = float(plane.sum(dtype=np.float64))
            checksum = integrity.plane_checksum(plane, off[k])
        problem = integrity.exact_plane_problem(mass, float(off[k]), plane.dtype)
        if problem is None and recorded is not None and recorded[k] != checksum:
            problem = "checksum differs from the one recorded there"
        if problem:
            where = cube.plane_label(source, i_src, k)
            raise integrity.IntegrityError(f"copying from {where}: {problem}")
        stored_mass[k] = mass
        checksums[k] = checksum
        yield k, plane
    cube.record_exact_region(store, i, off, stored_mass, checksums, copied if as_bytes else None)


def _trusted_fingerprints(source: Path, i_src: int) -> tuple[np.ndarray, np.ndarray] | None:
    """The plane fingerprints ``source`` recorded for region ``i_src`` and its stored masses,
    when its per-level files (masses and off-grid probabilities) still have the fingerprint
    recorded with them; None otherwise (then every plane is decoded and checked)."""
    record = integrity.recorded_fingerprints(source, i_src)
    if record is None or not (source / GROUP / "stored_mass" / "zarr.json").exists():
        return None
    planes, level = record
    if level == 0 or integrity.stored_level_fingerprint(source, i_src) != level:
        return None
    masses = np.asarray(zarr_io.open_array(source, f"{GROUP}/stored_mass", mode="r")[i_src])
    # (0: no fingerprint recorded for that plane: it never equals a file's)
    return planes, masses


def _copy_plane_file(src_file: Path, dst_file: Path) -> bytes | None:
    """Copy one plane's shard file atomically (a temporary file renamed into place) and return
    the bytes read back from ``dst_file`` (None: the plane is all fill and has no file)."""
    if src_file.exists():  # (a plane all at the fill value has no file)
        dst_file.parent.mkdir(parents=True, exist_ok=True)
        atomic.write_atomically(dst_file, lambda tmp: location.copy_file(src_file, tmp))
    elif dst_file.exists():  # (what zarr does when it writes an all-fill shard)
        dst_file.unlink()
    return cube.shard_file_bytes(dst_file)
