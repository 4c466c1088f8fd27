"""``cascade verify RUN``: integrity checks of a run; names every damaged region."""

from __future__ import annotations

import argparse
from typing import TYPE_CHECKING

from pipeline.cli.catalog_option import add_catalog_option
from pipeline.cli.errors import EXIT_ENVIRONMENT, fail

if TYPE_CHECKING:
    from pipeline.cli.subcommands import Subcommands


def add_parser(sub: Subcommands) -> None:
    """Register ``verify``."""
    ver = sub.add_parser(
        "verify",
        help="integrity checks of a run; names every damaged region",
        description="Check every completed region of a run (mass identities, checksums) and "
        "its shard files; name every damaged region. Exit 0 if intact, 1 if damaged: "
        "`cascade run` of the same spec recomputes exactly the damaged regions.",
    )
    ver.add_argument("run", help="a RUN.zarr path or a run name in the catalog")
    add_catalog_option(ver)
    ver.add_argument(
        "--quick",
        action="store_true",
        help="compare each cube region's stored bytes with the fingerprints recorded when it "
        "was written, decoding only regions without them or whose bytes changed "
        "(docs/integrity-checks.md)",
    )
    ver.set_defaults(func=cmd_verify)


def cmd_verify(args: argparse.Namespace) -> int:
    """Integrity checks of a run (mass identities, checksums, shard files); names every damaged
    region. Exit 0 when intact, 1 when damage was found (``cascade run`` repairs it)."""
    from pipeline.store import catalog, imf_swap, run_store
    from pipeline.store import lock as store_lock
    from pipeline.store.verification import verify_run_store

    try:
        store = catalog.resolve_store(args.run, args.catalog)
        imf_swap.recover_if_interrupted(store)  # (an interrupted re-evaluation's swap)
        # a reader: the store is not removed or rewritten while it is checked (no lock while a
        # run writes it; pipeline/store/lock.py)
        shared = store_lock.acquire_shared(store)
        try:
            found = verify_run_store(store, quick=args.quick)
        finally:
            if shared is not None:
                shared.release()
    except (catalog.CatalogError, run_store.RunStoreError) as err:
        return fail(str(err))
    if found.regions is None:
        print(f"{store}: regions not checked ({found.regions_error})")
        for ld in found.layout_damage:
            print(f"  damaged: {ld.describe()}")
        print(
            f"{len(found.layout_damage)} damaged array(s); `cascade run` of the same spec "
            "rewrites them"
        )
        return EXIT_ENVIRONMENT
    done = found.regions.done
    n_cascade, n_imf = int(done["cascade"].sum()), int(done["imf"].sum())
    print(
        f"{store}: status {found.status}; complete regions: cascade {n_cascade}/"
        f"{done['cascade'].size}, imf {n_imf}/{done['imf'].size}"
    )
    # "older" only for a store created before the declaration of its records: a record its
    # creator declares but that is missing is named as damage below
    older = not found.declared_records
    if not found.has_manifest and older:
        print("  no checksum manifest (written by an older version): mass identities only")
    elif not found.layout_recorded and older:
        print("  no metadata checksums (written by an older version): regions' values only")
    elif not found.provenance_recorded and older:
        print(
            "  no provenance checksums (written by an older version): the spec is checked "
            "against its hash, the other identity attributes are not"
        )
    for ld in found.layout_damage:
        print(f"  damaged: {ld.describe()}")
    if found.outdated_evaluation:
        print(f"  note: {found.outdated_evaluation}")
    if args.quick:
        print(
            f"  quick: {len(found.regions.by_fingerprint)} cascade region(s) checked by their "
            f"stored bytes, {len(found.regions.decoded)} by decoding (no fingerprint, or bytes "
            "changed)"
        )
    for d in found.region_damage:
        print(f"  damaged: {d.describe()}")
    for path, problem in found.damaged_shard_files:
        print(f"  damaged shard file: {path}: {problem}")
    if not found.intact:
        lost = [d.describe() for d in found.layout_damage if not d.repairable]
        print(
            f"{len(found.region_damage)} damaged region(s), {len(found.layout_damage)} damaged "
            f"array(s), group(s) or record(s), {len(found.damaged_shard_files)} damaged shard "
            "file(s); `cascade run` of the same spec recomputes exactly those"
            + (f", except what it cannot restore ({'; '.join(lost)})" if lost else "")
        )
        return EXIT_ENVIRONMENT
    if args.quick:
        print(
            "  intact: every completed region matches its stored-bytes fingerprints or, "
            "decoded, its mass identity and checksum; every array its metadata and coordinates"
        )
        return 0
    print(
        "  intact: every completed region matches its mass identity and checksum, every "
        "array its metadata and coordinates"
    )
    return 0
