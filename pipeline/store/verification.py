"""What ``cascade verify`` checks of a run, in one call: the metadata, every completed region,
the shard files left in its work directory, and the status and evaluation version it records
(docs/integrity-checks.md). Read-only."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from pipeline.store import imf_attrs, integrity, run_store, vocabulary
from pipeline.store import lock as store_lock
from pipeline.store.integrity import Damage, LayoutDamage, RunCheck
from pipeline.store.location import as_path


@dataclass(frozen=True)
class RunVerification:
    """What :func:`verify_run_store` found.

    ``regions`` is None when the region checks could not run because metadata they need is
    damaged (``regions_error`` says what failed; ``layout_damage`` names the damage).
    """

    store: Path
    quick: bool
    status: str  # the recorded status, "interrupted (process gone)" for a dead run's "running"
    #: every damaged record besides the regions' checksums (integrity.verify_records: the
    #: provenance, a removed record, metadata and coordinates, consolidated metadata, the
    #: completion record), as a resume finds and repairs them
    layout_damage: tuple[LayoutDamage, ...]
    layout_recorded: bool  # False: written before the metadata checksums (not checked)
    has_manifest: bool  # False: written before the checksum manifest (mass identities only)
    regions: RunCheck | None
    regions_error: str | None
    damaged_shard_files: tuple[tuple[Path, str], ...]
    outdated_evaluation: str | None  # evaluated by another evaluation version: why it matters
    provenance_recorded: bool = True  # False: written before the provenance checksums
    #: the records the store's creator declares it writes (empty: older than the declaration)
    declared_records: frozenset[str] = frozenset()

    @property
    def region_damage(self) -> list[Damage]:
        return [] if self.regions is None else list(self.regions.damage)

    @property
    def intact(self) -> bool:
        """No damage of any kind (and every check ran)."""
        return (
            self.regions is not None
            and not self.region_damage
            and not self.layout_damage
            and not self.damaged_shard_files
        )


def verify_run_store(store: str | Path, *, quick: bool = False) -> RunVerification:
    """Every check ``cascade verify`` reports, read-only.

    The records first, as a resume checks them (:func:`integrity.verify_records`: the
    provenance bound to the spec hash, the records the store must have, the metadata,
    consolidated copy and coordinates, the completion record);
    then every completed region (:func:`integrity.verify_run`: mass identity and checksum of
    every plane, decoded in parallel; with ``quick``, regions whose stored bytes match their
    fingerprints are not decoded); the shard files a resume would not use; the status (a
    ``running`` without a live lock holder is reported as interrupted) and whether another
    evaluation version wrote the results. Raises ``RunStoreError`` for a store that is not a
    run's, and whatever stopped the region checks when the metadata is not damaged (a bug or an
    unreadable disk, not damage this reports).
    """
    store = as_path(store)
    attrs = run_store.read_attrs(store)
    records = integrity.verify_records(store)
    layout = records.damage
    regions: RunCheck | None = None
    regions_error = None
    try:
        regions = integrity.verify_run(store, quick=quick)
    except integrity.UnreadableFileError:
        raise  # (the environment's: one line naming the file and the region it holds)
    except Exception as err:  # metadata the region checks need is unreadable (in layout)
        if not layout:
            raise
        regions_error = f"{type(err).__name__}: {err}".splitlines()[0]
    status = store_lock.truthful_status(str(attrs.get("status", "")), store)
    if regions is None:  # (the rest reads the metadata found damaged: reported as it is)
        return RunVerification(
            store, quick, status, tuple(layout), True, integrity.has_manifest(store),
            None, regions_error, (), None, records.provenance_recorded, records.declared,
        )  # fmt: skip
    versions = run_store.recorded_code_versions(attrs)
    engines = sorted({run_store.engine_version_of(v) for v in versions})
    bad_shards = integrity.damaged_shard_files(
        vocabulary.shard_dir(store), str(attrs["spec_hash"]), engines
    )
    evaluated = imf_attrs.store_evaluation_version(store)
    outdated = None
    if evaluated is not None and evaluated != imf_attrs.EVALUATION_VERSION:
        outdated = imf_attrs.outdated_message(store, evaluated)
    return RunVerification(
        store=store,
        quick=quick,
        status=status,
        layout_damage=tuple(layout),
        layout_recorded=records.layout_recorded,
        has_manifest=integrity.has_manifest(store),
        regions=regions,
        regions_error=regions_error,
        damaged_shard_files=tuple(bad_shards),
        outdated_evaluation=outdated,
        provenance_recorded=records.provenance_recorded,
        declared_records=records.declared,
    )
