"""Integrity of a run: plane-mass identities, a per-chunk checksum manifest, shard-file checks.

Three kinds of damage are caught (and nothing damaged is ever used):

* **Mass.** Every ``(St_L, N)`` plane of the cube obeys an identity, checked when the plane is
  written and again by :func:`verify_store`. Monte-Carlo: ``sum(counts) + off_grid ==
  n_samples`` exactly, where ``off_grid`` counts the values outside the grid on *either* axis
  (a value can be out of range on both axes, so the per-axis ``underflow + overflow`` only bound
  it: ``max over axes of (underflow + overflow) <= off_grid <= their sum over axes``). Exact:
  ``|sum(probability) + off_grid_probability - 1| <= exact_mass_tolerance(dtype)``.
* **Missing or changed chunks.** Zarr returns the fill value for an absent chunk and does not
  write all-fill chunks, so neither chunk existence nor mass proves a plane intact (a far-tail
  plane may hold 1e-12 of the mass). The task that writes a region therefore records a CRC-32C of
  each chunk's content in the store's ``integrity`` group (:data:`GROUP`): one per cube plane
  (covering the plane and its per-level ``n_samples``/``underflow``/``overflow``/``off_grid`` or
  ``off_grid_probability``) and one per ``(St_L, imf variable)``. A chunk that is absent, changed
  or undecodable no longer matches its checksum.
* **Shard files** (:func:`shard_file_problem`): each carries its key, the spec hash, the engine
  version and a checksum of its content; a file that does not match is named and never used.

Checksums are of decoded values in a canonical form (all-fill planes hash as empty, NaN and
``-0.0`` canonicalised) so that a chunk zarr chose not to write hashes like the one it skipped.

The package, by job (every name below is importable from ``pipeline.store.integrity``):

* :mod:`~pipeline.store.integrity.checksums`: the checksums, the mass identities, the errors and
  :class:`Damage`;
* :mod:`~pipeline.store.integrity.regions`: the manifest group, and the check of completed
  regions through zarr (:func:`verify_store`, the imf regions ``open_run`` checks);
* :mod:`~pipeline.store.integrity.layout`: checksums of every array's metadata and written-once
  values (coordinates), recorded with the template;
* :mod:`~pipeline.store.integrity.shard_files`: the Monte-Carlo shard files;
* :mod:`~pipeline.store.integrity.fingerprints`: stored-bytes fingerprints (no decoding);
* :mod:`~pipeline.store.integrity.decode`: decoding the cube's shard files directly;
* :mod:`~pipeline.store.integrity.run_check`: :func:`verify_run`, the fast check of a run
  (docs/integrity-checks.md);
* :mod:`~pipeline.store.integrity.records`: the provenance record, which records a store must
  have, the consolidated metadata and the completion record, checked in one call
  (:func:`verify_records`) by ``cascade verify``, every resume and ``open_run``.
"""

from __future__ import annotations

from pipeline.store.integrity.checksums import (
    CASCADE_CHECKSUM,
    GROUP,
    IMF_CHECKSUM,
    Damage,
    DamagedRunError,
    IntegrityError,
    UnreadableFileError,
    content_checksum,
    exact_mass_tolerance,
    exact_plane_problem,
    montecarlo_plane_problem,
    plane_checksum,
)
from pipeline.store.integrity.decode import (
    PlaneLayout,
    ShardDecodeError,
    decode_plane,
    plane_layout,
)
from pipeline.store.integrity.fingerprints import (
    LEVEL_STORED_BYTES,
    STORED_BYTES,
    create_fingerprints,
    file_fingerprint,
    has_fingerprints,
    record_fingerprints,
    record_written_region,
    recorded_fingerprints,
    stored_fingerprints,
    stored_level_fingerprint,
)
from pipeline.store.integrity.layout import (
    LAYOUT_ATTR,
    LAYOUT_GROUPS,
    LayoutDamage,
    is_written_once,
    layout_checksums,
    raise_if_layout_damaged,
    record_layout,
    recorded_layout,
    verify_array_layout,
    verify_layout,
)
from pipeline.store.integrity.records import (
    DERIVED_ATTRS,
    IDENTITY_ATTRS,
    PROVENANCE_ATTR,
    WRITTEN_RECORDS,
    RecordCheck,
    declaration,
    raise_if_records_damaged,
    record_provenance,
    recorded_provenance,
    required_records,
    spec_text_hash,
    verify_provenance,
    verify_records,
)
from pipeline.store.integrity.regions import (
    create_manifest,
    has_manifest,
    raise_if_imf_damaged,
    record_cascade_checksums,
    record_imf_checksums,
    replace_imf_manifest,
    verify_cascade_region,
    verify_imf_region,
    verify_store,
)
from pipeline.store.integrity.run_check import (
    RunCheck,
    record_checked_regions,
    verify_run,
)
from pipeline.store.integrity.shard_files import (
    SHARD_CHECKSUM_FIELDS,
    ShardFileError,
    damaged_shard_files,
    load_shard_arrays,
    quarantine,
    shard_checksum,
    shard_file_problem,
)

__all__ = [
    "CASCADE_CHECKSUM",
    "DERIVED_ATTRS",
    "GROUP",
    "IDENTITY_ATTRS",
    "IMF_CHECKSUM",
    "LAYOUT_ATTR",
    "LAYOUT_GROUPS",
    "LEVEL_STORED_BYTES",
    "PROVENANCE_ATTR",
    "SHARD_CHECKSUM_FIELDS",
    "STORED_BYTES",
    "WRITTEN_RECORDS",
    "Damage",
    "DamagedRunError",
    "IntegrityError",
    "LayoutDamage",
    "PlaneLayout",
    "RecordCheck",
    "RunCheck",
    "ShardDecodeError",
    "ShardFileError",
    "UnreadableFileError",
    "content_checksum",
    "create_fingerprints",
    "create_manifest",
    "damaged_shard_files",
    "declaration",
    "decode_plane",
    "exact_mass_tolerance",
    "exact_plane_problem",
    "file_fingerprint",
    "has_fingerprints",
    "has_manifest",
    "is_written_once",
    "layout_checksums",
    "load_shard_arrays",
    "montecarlo_plane_problem",
    "plane_checksum",
    "plane_layout",
    "quarantine",
    "raise_if_imf_damaged",
    "raise_if_layout_damaged",
    "raise_if_records_damaged",
    "record_cascade_checksums",
    "record_checked_regions",
    "record_fingerprints",
    "record_imf_checksums",
    "record_layout",
    "record_provenance",
    "record_written_region",
    "recorded_fingerprints",
    "recorded_layout",
    "recorded_provenance",
    "replace_imf_manifest",
    "required_records",
    "shard_checksum",
    "shard_file_problem",
    "spec_text_hash",
    "stored_fingerprints",
    "stored_level_fingerprint",
    "verify_array_layout",
    "verify_cascade_region",
    "verify_imf_region",
    "verify_layout",
    "verify_provenance",
    "verify_records",
    "verify_run",
    "verify_store",
]
