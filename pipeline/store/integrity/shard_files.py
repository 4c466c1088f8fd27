"""Shard files: their checksum, the one checked way to read one, and moving a damaged one aside."""

from __future__ import annotations

import logging
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from pipeline.store.integrity.checksums import content_checksum
from pipeline.store.location import as_path

log = logging.getLogger(__name__)

# ---------------------------------------------------------------- shard files


SHARD_CHECKSUM_FIELDS = (
    "spec_hash",
    "st_index",
    "shard_index",
    "engine_version",
    "St_L",
    "levels",
    "prune_level",
    "cascades",
    "grid",
    "boxes",
    "flat_counts",
    "n_samples",
    "underflow",
    "overflow",
    "off_grid",
)
"""The members of a shard file covered by its ``checksum`` member, in this order."""


def shard_checksum(arrays: Mapping[str, Any]) -> np.uint64:
    """Checksum of a shard file's members (those of :data:`SHARD_CHECKSUM_FIELDS` present)."""
    return content_checksum(*(np.asarray(arrays[k]) for k in SHARD_CHECKSUM_FIELDS if k in arrays))


class ShardFileError(ValueError):
    """A shard file that must not be used: unreadable, changed, of another key, spec or engine.

    ``problem`` is the reason alone; ``foreign`` is true for a file of another spec (never
    moved aside: it belongs to another run).
    """

    def __init__(self, path: Path, problem: str, foreign: bool = False) -> None:
        super().__init__(f"{path}: {problem}")
        self.path = as_path(path)
        self.problem = problem
        self.foreign = foreign


def load_shard_arrays(
    path: Path,
    st_index: int | None,
    shard_index: int | None,
    spec_hash: str | None,
    engine_versions: Sequence[str] | None,
) -> dict[str, np.ndarray]:
    """The members of shard file ``path``, after every check; the one way a shard file is read.

    The whole file is read and checked: readable, its checksum matches its content, and it
    carries key ``(st_index, shard_index)``, ``spec_hash`` and one of ``engine_versions``
    (a check given as None is skipped: only the checksum is always checked). Raises
    :class:`ShardFileError` naming the file and the reason; a file of another spec gives a
    reason starting with ``"spec "`` and :attr:`ShardFileError.foreign` set.
    """
    try:
        # our own handle: np.load leaks the one it opens when the file is not a zip archive
        with as_path(path).open("rb") as fh, np.load(fh, allow_pickle=False) as z:
            arrays = {k: z[k] for k in z.files}
    except PermissionError:
        raise  # the environment's problem (exit 1), not the file's
    except FileNotFoundError:
        raise ShardFileError(path, "missing") from None
    except Exception as err:  # BadZipFile, EOFError, zlib.error, a bad CRC...: a damaged file
        raise ShardFileError(path, f"unreadable ({type(err).__name__}: {err})") from None
    if not isinstance(arrays, dict) or "checksum" not in arrays:
        raise ShardFileError(path, "no checksum (written by an older version)")
    try:
        intact = shard_checksum(arrays) == np.uint64(arrays["checksum"])
        owner = str(arrays["spec_hash"])
        key = (int(arrays["st_index"]), int(arrays["shard_index"]))
        engine = str(arrays["engine_version"])
    except (KeyError, TypeError, ValueError) as err:
        raise ShardFileError(path, f"malformed ({type(err).__name__}: {err})") from None
    if not intact:
        raise ShardFileError(path, "content does not match its checksum")
    if spec_hash is not None and owner != spec_hash:
        raise ShardFileError(
            path, f"spec {owner[:12]}, not this spec {spec_hash[:12]}", foreign=True
        )
    want = (st_index, shard_index)
    if st_index is not None and shard_index is not None and key != want:
        raise ShardFileError(path, f"holds shard (St_L index, shard index) = {key}, not {want}")
    if engine_versions is not None and engine not in engine_versions:
        raise ShardFileError(
            path, f"written by engine {engine}, not by a version recorded in the store"
        )
    return arrays


def shard_file_problem(
    path: Path,
    st_index: int,
    shard_index: int,
    spec_hash: str,
    engine_versions: Sequence[str],
) -> str | None:
    """Why shard file ``path`` cannot be used for key ``(st_index, shard_index)``, or None
    (:func:`load_shard_arrays`; a file of another spec gives a reason starting ``"spec "``)."""
    try:
        load_shard_arrays(path, st_index, shard_index, spec_hash, engine_versions)
    except ShardFileError as err:
        return err.problem
    return None


def damaged_shard_files(
    work_dir: Path, spec_hash: str, engine_versions: Sequence[str]
) -> list[tuple[Path, str]]:
    """Every shard file in ``work_dir`` that a resume would not use, with the reason."""
    work_dir = as_path(work_dir)
    if not work_dir.is_dir():
        return []
    out = []
    for path in sorted(work_dir.glob("st*-shard*.npz")):
        try:
            st_part, shard_part = path.stem.split("-")
            key = (int(st_part.removeprefix("st")), int(shard_part.removeprefix("shard")))
        except ValueError:
            out.append((path, "not a shard file name"))
            continue
        problem = shard_file_problem(path, *key, spec_hash, engine_versions)
        if problem is not None:
            out.append((path, problem))
    return out


def quarantine(path: Path) -> Path:
    """Move a damaged file aside (``.NAME.damaged``) so it is never read again; return where."""
    path = as_path(path)
    target = path.with_name(f".{path.name}.damaged")
    path.replace(target)
    return target
