"""``cascade verify RUN``: integrity checks of a run; names every damaged region."""

from __future__ import annotations

import argparse
from typing import TYPE_CHECKING

from pipeline.cli.errors import EXIT_ENVIRONMENT, fail

if TYPE_CHECKING:
    from pipeline.cli.parser import Subcommands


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
    ver.add_argument(
        "--catalog",
        default=None,
        metavar="DIR",
        help="catalog directory (default: $CASCADE_CATALOG, else ./catalog)",
    )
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
    from pipeline.store import catalog, integrity, run_store, vocabulary
    from pipeline.store import lock as store_lock

    try:
        store = catalog.resolve_store(args.run, args.catalog)
        attrs = run_store.read_attrs(store)
    except (catalog.CatalogError, run_store.RunStoreError) as err:
        return fail(str(err))
    layout = integrity.verify_layout(store)  # metadata, consolidated copy, coordinates
    try:
        # the same checks as integrity.verify_store, decoded in parallel; --quick trusts regions
        # whose stored bytes match their fingerprints (docs/integrity-checks.md)
        check = integrity.verify_run(store, quick=args.quick)
    except Exception as err:  # metadata the region checks need is unreadable (named above)
        if not layout:
            raise
        print(f"{store}: regions not checked ({type(err).__name__}: {err})".splitlines()[0])
        for ld in layout:
            print(f"  damaged: {ld.describe()}")
        print(f"{len(layout)} damaged array(s); `cascade run` of the same spec rewrites them")
        return EXIT_ENVIRONMENT
    damage, done = check.damage, check.done
    work_dir = vocabulary.shard_dir(store)
    versions = run_store.recorded_code_versions(attrs)
    engines = sorted({run_store.engine_version_of(v) for v in versions})
    bad_shards = integrity.damaged_shard_files(work_dir, str(attrs["spec_hash"]), engines)
    status = store_lock.truthful_status(str(attrs.get("status", "")), store)
    n_cascade, n_imf = int(done["cascade"].sum()), int(done["imf"].sum())
    print(
        f"{store}: status {status}; complete regions: cascade {n_cascade}/{done['cascade'].size},"
        f" imf {n_imf}/{done['imf'].size}"
    )
    if not integrity.has_manifest(store):
        print("  no checksum manifest (written by an older version): mass identities only")
    elif layout is None:
        print("  no metadata checksums (written by an older version): regions' values only")
    layout = layout or []
    for ld in layout:
        print(f"  damaged: {ld.describe()}")
    from pipeline.store import imf_attrs

    evaluated = imf_attrs.store_evaluation_version(store)
    if evaluated is not None and evaluated != imf_attrs.EVALUATION_VERSION:
        print(f"  note: {imf_attrs.outdated_message(store, evaluated)}")
    if args.quick:
        print(
            f"  quick: {len(check.by_fingerprint)} cascade region(s) checked by their stored "
            f"bytes, {len(check.decoded)} by decoding (no fingerprint, or bytes changed)"
        )
    for d in damage:
        print(f"  damaged: {d.describe()}")
    for path, problem in bad_shards:
        print(f"  damaged shard file: {path}: {problem}")
    if damage or bad_shards or layout:
        print(
            f"{len(damage)} damaged region(s), {len(layout)} damaged array(s) or group(s), "
            f"{len(bad_shards)} damaged shard file(s); `cascade run` of the same spec "
            "recomputes exactly those"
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
