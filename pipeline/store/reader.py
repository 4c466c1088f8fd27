"""The one reader of a finished run for figures, reports and users (docs/variables.md#layout).

Everything that knows how a run's store is laid out lives here, so that figures and reports take
plain datasets and arrays and never branch on the cascade method:

- the probability plane ``P(log10 C, log10 S)`` at one ``(St_L, N)``: Monte-Carlo counts
  divided by the samples generated at that level (docs/model.md#monte-carlo), or the exact
  solver's probability (docs/model.md#exact-solver), read lazily (only that plane's chunks);
- the C-marginals of every level of one ``St_L``, streamed one plane at a time;
- the per-level samples of a Monte-Carlo run;
- the ``imf`` group with its bookkeeping taken off: peaks masked where nothing forms (the store
  marks "no peak" and "outside the budget" alike with ``N_peak = -1``), tables of the combinations
  that form planetesimals, with ``Mdot_pa / Mdot_goal`` in a range, and the mass-budget summary;
- the run's provenance, its spec and whether it is complete.

Arrays are selected by coordinate label (``.sel``), never by position, so the order of a
coordinate may change without changing a result.
"""

from __future__ import annotations

import json
import os
from collections.abc import Iterator, Mapping, Sequence
from functools import cached_property
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import xarray as xr
import zarr

from pipeline.model import nebula
from pipeline.model.combinations import region_of_attrs
from pipeline.model.grid import BinGrid
from pipeline.model.parameters import ModelParameters
from pipeline.store import catalog, cube, imf_attrs, imf_swap, integrity, zarr_io
from pipeline.store import lock as store_lock
from pipeline.store.combination import Combination as Combination
from pipeline.store.combination import nearest_label as nearest_label
from pipeline.store.location import as_path, zarr_store
from pipeline.store.peak_tables import PEAK_VARIABLES as PEAK_VARIABLES
from pipeline.store.peak_tables import UNRESTRICTED_VARIABLES as UNRESTRICTED_VARIABLES
from pipeline.store.peak_tables import (
    combination_table,
    masked_peaks,
    with_selector_dims,
)
from pipeline.store.run_store import RunStoreError
from pipeline.store.vocabulary import (  # COMBINATION_DIMS, SELECTOR_DIMS re-exported
    CASCADE_GROUP,
    COMBINATION_DIMS,
    CUBE_AXES,
    IMF_GROUP,
    LEVEL_DIM,
    LOG10_C_DIM,
    N_SAMPLES,
    RADIAL_GROUP,
    SELECTOR_DIMS,
    SPEC_ATTR,
    SPEC_HASH_ATTR,
    ST_L_DIM,
    STATUS_ATTR,
    THRESHOLD_DIM,
    stored_spec,
)

if TYPE_CHECKING:
    import pandas as pd

#: Per-level variables of the ``imf`` group that :meth:`RunReader.imf_curve` returns.
LEVEL_VARIABLES = ("I_P", "Phibar", "M_g", "D_km")

# The store's names are pipeline.store.vocabulary's; this one is the reader's own: the older
# layout's per-group completion array.
_COMPLETE = "complete"


class RunReadError(ValueError):
    """A run cannot be read as asked: missing, not a run, incomplete, or a bad selection.

    The message is one line that names the run (or the selector) and what is wrong.
    """


def open_reader(
    name_or_path: str | os.PathLike[str],
    catalog_dir: str | os.PathLike[str] | None = None,
    *,
    require_complete: bool = True,
    verify: bool = True,
) -> RunReader:
    """Open a run by store path or catalog name.

    Raises :class:`RunReadError` (one line naming the run) when there is no such run, when the
    path is not a run's store, or — with ``require_complete`` — when the run has not finished;
    ``DamagedRunError`` (``pipeline.store.integrity``) (one line naming what differs) when
    ``verify`` and its checks find damage (:class:`RunReader`).
    """
    text = str(name_or_path)
    path = Path(text)
    try:
        is_store = path.is_dir() and (path / "zarr.json").exists()
        exists = path.exists()
    except OSError:  # too long for a file name: no store there, perhaps a catalog name
        is_store = exists = False
    if is_store:
        store = path
    elif exists:
        raise RunReadError(f"{text}: not a run store (no zarr.json)")
    else:
        try:
            store = catalog.resolve_store(text, catalog_dir)
        except catalog.UnknownRunError:
            raise RunReadError(_no_such_run(text, catalog_dir)) from None
        except catalog.CatalogError as err:
            if catalog.NAME_RE.match(text):  # an entry that cannot be read or is not its run's
                raise RunReadError(str(err)) from None
            raise RunReadError(_no_such_run(text, catalog_dir)) from None
        if not (store / "zarr.json").exists():
            raise RunReadError(f"{text}: the catalog points at {store}, which does not exist")
    reader = RunReader(store, verify=verify)
    if require_complete:
        reader.require_complete()
    return reader


def _no_such_run(text: str, catalog_dir: str | os.PathLike[str] | None) -> str:
    """One line for a RUN that is neither a store nor a registered name: the catalog's path
    once, its runs and the closest name (of a path such as ``results/quickstrat.zarr``, its
    stem is compared)."""
    name = Path(text).name.removesuffix(".zarr") or text
    where = catalog.unknown_run_text(name, catalog_dir)
    shown = text if len(text) <= 200 else f"{text[:60]}... ({len(text)} characters)"
    return f"{shown}: no run store at that path and no run of that name in {where}"


class RunReader:
    """Lazy, read-only access to one run's store: the one door into a run.

    Every reader of a run (``open_run``, ``open_runs``, the summaries, ``cascade compare``,
    ``plot``, ``report``, ``explore``, ``paper``) opens it through this class, which opens the
    store once and, with ``verify`` (the default), checks it before anything in it is read
    (docs/integrity-checks.md): the records check (provenance, every array's metadata, the
    consolidated copy, the coordinates, the completion record) first, then every completed
    region of the ``imf`` group against its checksum. A damaged run raises
    ``DamagedRunError`` (``pipeline.store.integrity``), one line naming what differs, and no
    value is read. The cube is read lazily and checked by ``cascade verify``.

    Opening reads metadata only; each method reads just the chunks it needs. The ``imf`` group's
    summaries are small (one value per combination) and are loaded on first use. Every
    evaluation version is read: facts an older version did not store are derived
    (``pipeline.store.imf_attrs.stored_forming_facts``).

    The store's lock is held shared (:func:`pipeline.store.lock.acquire_shared`) from opening
    until :meth:`close` (or the end of a ``with`` block, or garbage collection): the store is
    not removed or rewritten while it is read (none is taken while a run is writing it).
    """

    def __init__(self, store: str | os.PathLike[str], *, verify: bool = True) -> None:
        import weakref

        # The one place a run's location is taken (a path today): everything below opens it
        # through self.store.
        self.store = as_path(store)
        self._verify = verify
        self._checked_planes: set[tuple[int, int]] = set()
        if not (self.store / "zarr.json").exists():
            raise RunReadError(f"{self.store}: not a zarr store (no zarr.json)")
        try:  # a re-evaluation killed while it swapped the results in is finished first
            imf_swap.recover_if_interrupted(self.store)
        except RunStoreError as err:
            raise RunReadError(str(err)) from None
        self._lock = store_lock.acquire_shared(self.store)
        if self._lock is not None:
            weakref.finalize(self, self._lock.release)
        try:
            self.attrs: dict[str, Any] = _root_attrs(self.store)
            if verify:  # first: what is opened below reads the metadata this check covers
                integrity.raise_if_records_damaged(self.store)
            # chunks=None: lazily indexed backend arrays; a .sel(...).values reads only the
            # chunks that the selection touches (one (St_L, N) plane is one chunk or a few).
            # Consolidated metadata is not used: a run still in progress has none (or a stale
            # copy).
            self._cascade = xr.open_zarr(
                zarr_store(self.store, read_only=True),
                group=CASCADE_GROUP,
                chunks=None,
                consolidated=False,
            )
            self._imf = xr.open_zarr(
                zarr_store(self.store, read_only=True),
                group=IMF_GROUP,
                chunks=None,
                consolidated=False,
            )
            if verify:
                integrity.raise_if_imf_damaged(self.store)
        except BaseException:
            self.close()
            raise

    def close(self) -> None:
        """Release the store's shared lock (the datasets read so far stay usable in memory)."""
        if self._lock is not None:
            self._lock.release()

    def __enter__(self) -> RunReader:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # ------------------------------------------------------------ identity and provenance

    @property
    def name(self) -> str:
        return str(self.attrs.get("name", self.store.stem))

    @property
    def method(self) -> str:
        """``"montecarlo"`` or ``"exact"`` (for display; nothing downstream branches on it)."""
        return str(self._cascade.attrs["method"])

    @property
    def status(self) -> str:
        return str(self.attrs.get(STATUS_ATTR, "unknown"))

    @property
    def spec_text(self) -> str:
        """The canonical spec (TOML) the run was made from."""
        return str(self.attrs.get(SPEC_ATTR, ""))

    @cached_property
    def spec(self) -> dict[str, Any]:
        """The canonical spec parsed into plain dicts."""
        return stored_spec(self.attrs) if SPEC_ATTR in self.attrs else {}

    def provenance(self) -> dict[str, Any]:
        """Name, spec hash, package version, git revision, libraries, timestamps and status."""
        libraries = self.attrs.get("library_versions", "{}")
        try:
            libs = json.loads(libraries) if isinstance(libraries, str) else dict(libraries)
        except json.JSONDecodeError:
            libs = {"unparsed": str(libraries)}
        return {
            "name": self.name,
            "store": str(self.store.resolve()),
            "method": self.method,
            "spec_hash": str(self.attrs.get("spec_hash", "")),
            "package_version": str(self.attrs.get("package_version", "")),
            "git_revision": str(self.attrs.get("git_revision", "")),
            "created": str(self.attrs.get("created", "")),
            "finished": str(self.attrs.get("finished", "")),
            "status": self.status,
            "seed": self.attrs.get("seed"),
            "library_versions": libs,
        }

    # ------------------------------------------------------------ completeness

    def completion(self) -> dict[str, dict[float, bool]]:
        """Per ``St_L``: is the cascade written (``"cascade"``), is it evaluated (``"imf"``)."""
        out = {}
        for key, ds in ((CASCADE_GROUP, self._cascade), (IMF_GROUP, self._imf)):
            done = zarr_io.completed(self.store, key)  # the group's complete_St_L attribute
            out[key] = {float(st): float(st) in done for st in ds[ST_L_DIM].values}
        return out

    def missing_parts(self) -> list[str]:
        """What the run lacks to be complete: its status, and the ``St_L`` regions of each group
        not recorded as written (empty when the run is complete)."""
        out = [] if self.status == "complete" else [f"status is {self.status!r}"]
        for group, flags in self.completion().items():
            absent = [f"{st:g}" for st, done in flags.items() if not done]
            if absent:
                out.append(f"{group}: St_L {', '.join(absent)} not written")
        return out

    @property
    def is_complete(self) -> bool:
        done = self.completion()
        return self.status == "complete" and all(all(flags.values()) for flags in done.values())

    def require_complete(self) -> None:
        """Raise :class:`RunReadError` unless every ``St_L`` is computed and evaluated."""
        if self.is_complete:
            return
        done = self.completion()
        n = len(done[IMF_GROUP])
        cascades = sum(done[CASCADE_GROUP].values())
        evaluated = sum(done[IMF_GROUP].values())
        raise RunReadError(
            f"{self.store}: run {self.name!r} is not complete (status {self.status!r}; cascade "
            f"written for {cascades} of {n} St_L, evaluated for {evaluated} of {n}); "
            "finish it with `cascade run` on its spec first"
        )

    # ------------------------------------------------------------ coordinates

    @cached_property
    def St_L(self) -> tuple[float, ...]:
        """The run's Stokes numbers, in the store's order."""
        return tuple(float(v) for v in self._imf[ST_L_DIM].values)

    @cached_property
    def levels(self) -> tuple[int, ...]:
        """The cascade levels ``N`` stored, in the store's order."""
        return tuple(int(v) for v in self._cascade[LEVEL_DIM].values)

    @cached_property
    def grid(self) -> BinGrid:
        """The log10 C by log10 S grid of the cube (docs/model.md#monte-carlo)."""
        a = self._cascade.attrs
        return BinGrid(int(a["bins"]), float(a["log10_min"]), float(a["log10_max"]))

    @cached_property
    def axes(self) -> dict[str, tuple[Any, ...]]:
        """Values of every selector dimension (``St_L`` and the nebula parameters)."""
        out: dict[str, tuple[Any, ...]] = {ST_L_DIM: self.St_L}
        for d in COMBINATION_DIMS:
            values = self._imf[d].values
            out[d] = (
                tuple(str(v) for v in values)
                if d == THRESHOLD_DIM
                else tuple(float(v) for v in values)
            )
        return out

    @cached_property
    def region(self) -> nebula.Region:
        """The nebula region the run was evaluated for (docs/model.md#mass-budget)."""
        return region_of_attrs(dict(self._imf.attrs))

    @property
    def phi_limit(self) -> float:
        """The mass-loading limit used for the IMF peak (docs/model.md#imf)."""
        return self.model_parameters.phi_limit

    @property
    def model_parameters(self) -> ModelParameters:
        """The run's model parameters (the ``imf`` group's ``model_<key>`` attributes; for a store
        written before a key was recorded, the value its evaluation version used)."""
        return imf_attrs.model_parameters_of(dict(self._imf.attrs))

    @property
    def evaluation_version(self) -> int:
        """The evaluation version of the run's results (docs/thresholds.md#versions)."""
        return imf_attrs.evaluation_version_of(dict(self._imf.attrs))

    @property
    def evaluation_outdated(self) -> bool:
        """Whether the results were evaluated by another version than this code's; ``cascade
        reevaluate`` brings them up to date from the stored cube."""
        return self.evaluation_version != imf_attrs.EVALUATION_VERSION

    @property
    def rho_m(self) -> float:
        """Particle material density of the run [g cm^-3] (docs/model.md#drag)."""
        return float(self._imf.attrs.get("rho_m_g_per_cm3", self.spec["nebula"]["rho_m"]))

    @property
    def drag_law(self) -> str:
        return str(self._imf.attrs.get("drag_law", self.spec["nebula"]["drag_law"]))

    @cached_property
    def threshold_factors(self) -> dict[str, tuple[float, float]]:
        """``(f_1, f_2)`` of each evaluated threshold variant: the ``f_1``, ``f_2`` coordinates
        along ``threshold``, or the run's spec for stores written before them
        (docs/model.md#thresholds)."""
        if "f_1" in self._imf.coords and "f_2" in self._imf.coords:
            names = [str(v) for v in self._imf[THRESHOLD_DIM].values]
            pairs = zip(self._imf["f_1"].values, self._imf["f_2"].values, strict=True)
            return {n: (float(a), float(b)) for n, (a, b) in zip(names, pairs, strict=True)}
        table = self.spec["nebula"].get("threshold_variants", {})
        out = {}
        for name in self.axes[THRESHOLD_DIM]:
            if name not in table:
                raise RunReadError(f"{self.store}: spec has no factors for threshold {name!r}")
            f_1, f_2 = table[name]
            out[name] = (float(f_1), float(f_2))
        return out

    def combination(self, **selectors: Any) -> Combination:
        """The :class:`Combination` at the given labels (all of
        :data:`~pipeline.store.vocabulary.SELECTOR_DIMS`)."""
        missing = [d for d in SELECTOR_DIMS if d not in selectors]
        if missing:
            raise RunReadError(f"combination needs {', '.join(missing)}")
        self._check_labels(selectors)
        f_1, f_2 = self.threshold_factors[str(selectors[THRESHOLD_DIM])]
        return Combination(
            region=self.region,
            St_L=float(selectors[ST_L_DIM]),
            alpha=float(selectors["alpha"]),
            F_rho=float(selectors["F_rho"]),
            A_ratio=float(selectors["A_ratio"]),
            F_beta=float(selectors["F_beta"]),
            threshold=str(selectors[THRESHOLD_DIM]),
            f_1=f_1,
            f_2=f_2,
        )

    def _check_labels(self, selectors: Mapping[str, Any]) -> None:
        for d, v in selectors.items():
            if d == LEVEL_DIM:
                ok = int(v) in self.levels
                values: Sequence[Any] = self.levels
            elif d in self.axes:
                values = self.axes[d]
                ok = v in values
            else:
                raise RunReadError(f"unknown selector {d!r} (known: {', '.join(self.axes)}, N)")
            if not ok:
                shown = ", ".join(f"{x:g}" if isinstance(x, float) else str(x) for x in values)
                raise RunReadError(f"{d} = {v!r} is not in run {self.name!r} (values: {shown})")

    # ------------------------------------------------------------ the cube

    def probability_plane(self, St_L: float, N: int) -> xr.DataArray:
        """``P(log10 C, log10 S)`` per bin at one ``(St_L, N)``, float64
        (docs/model.md#monte-carlo, #exact-solver).

        Dims ``(log10_C, log10_S)`` with the bin centres as coordinates and ``St_L``, ``N`` as
        scalar coordinates. Monte-Carlo counts are divided by the samples generated at that level
        (out-of-range samples included, so the plane sums to the fraction on the grid). Only that
        plane's chunks are read.
        """
        self._check_labels({ST_L_DIM: St_L, LEVEL_DIM: N})
        self._raise_if_plane_damaged(St_L, int(N))
        where = {ST_L_DIM: St_L, LEVEL_DIM: int(N)}
        # One name whatever the method: stored (exact) or counts / n_samples (Monte-Carlo).
        plane = cube.probability(self._cascade.sel(where)).load().astype(np.float64, copy=False)
        plane = plane.drop_vars([c for c in plane.coords if c not in (*where, *CUBE_AXES)])
        plane.name = "probability"
        plane.attrs = {"units": "1", "long_name": "probability per (log10 C, log10 S) bin"}
        return plane

    def _raise_if_plane_damaged(self, St_L: float, N: int) -> None:
        """With ``verify``: the plane's mass identity and checksum, once per plane, before its
        values are read (a completed region's; docs/integrity-checks.md, the decoded check)."""
        if not self._verify:
            return
        st_index = [float(v) for v in self._cascade[ST_L_DIM].values].index(float(St_L))
        k = self.levels.index(int(N))
        if (st_index, k) in self._checked_planes:
            return
        if float(St_L) in zarr_io.completed(self.store, CASCADE_GROUP):
            damage = integrity.verify_cascade_region(self.store, st_index, [k])
            if damage:
                raise integrity.DamagedRunError(
                    f"{self.store}: damaged: "
                    + "; ".join(d.describe() for d in damage)
                    + ". `cascade run` of its spec recomputes it (or open with verify=False)"
                )
        self._checked_planes.add((st_index, k))

    def probability_planes(
        self, St_L: float, levels: Sequence[int] | None = None
    ) -> Iterator[xr.DataArray]:
        """The planes of ``levels`` (default all) of one ``St_L``, one at a time (memory: one
        plane)."""
        for N in self.levels if levels is None else levels:
            yield self.probability_plane(St_L, N)

    def c_marginals(self, St_L: float, levels: Sequence[int] | None = None) -> xr.DataArray:
        """Marginal ``P(log10 C)`` per bin at ``levels`` (default all) of one ``St_L``, dims
        ``(N, log10_C)``.

        Streamed: one plane in memory at a time (docs/model.md#concentration uses the same
        marginal).
        """
        self._check_labels({ST_L_DIM: St_L})
        chosen = list(self.levels if levels is None else levels)
        c = self._cascade[LOG10_C_DIM]
        out = np.empty((len(chosen), c.size))
        for k, plane in enumerate(self.probability_planes(St_L, chosen)):
            # numpy's sum, not xarray's: no NaN-skipping copy of a 2000^2 plane
            out[k] = np.asarray(plane.transpose(*CUBE_AXES).values).sum(axis=1)
        return xr.DataArray(
            out,
            dims=(LEVEL_DIM, LOG10_C_DIM),
            coords={
                LEVEL_DIM: np.asarray(chosen, dtype=np.int64),
                LOG10_C_DIM: c.values,
                ST_L_DIM: St_L,
            },
            name="probability",
            attrs={"units": "1", "long_name": "probability per log10 C bin (S summed out)"},
        )

    def samples_per_level(self) -> xr.DataArray | None:
        """Samples generated per ``(St_L, N)`` of a Monte-Carlo run; ``None`` for exact runs."""
        if N_SAMPLES not in self._cascade:
            return None
        out = self._cascade[N_SAMPLES].load().astype(np.int64)
        out.name = N_SAMPLES
        return out

    # ------------------------------------------------------------ the results (imf group)

    def results(self) -> xr.Dataset:
        """The ``imf`` group without its bookkeeping variables (lazy)."""
        return self._imf.drop_vars([v for v in (_COMPLETE,) if v in self._imf])

    @cached_property
    def _peaks(self) -> xr.Dataset:
        return masked_peaks(self._imf)

    def peaks(self, **selectors: Any) -> xr.Dataset:
        """IMF peaks of every combination (docs/model.md#imf), in memory, selected by label.

        Variables: the three facts of :mod:`pipeline.model.forming` under their stored names
        (``pipeline.store.imf_names.STORED_FACTS``: ``has_forming_probability``,
        ``has_admissible_peak`` and ``forming``, what "forming" means, a rate in the band), for
        every evaluation version, ``forms`` (legacy: = ``has_admissible_peak``), ``in_budget``
        (bool: evaluated), :data:`~pipeline.store.peak_tables.PEAK_VARIABLES` and ``N_peak``
        (float) — NaN wherever there is no admissible peak, so masked combinations drop out of
        any plot — ``over_mass_limit``
        (forming probability only beyond the mass-loading limit) and, since evaluation version 2,
        ``UNRESTRICTED_VARIABLES`` (the peak without the limit; NaN where no level forms).
        """
        self._check_labels(selectors)
        return self._peaks.sel(selectors)

    def imf_curve(self, **selectors: Any) -> xr.Dataset:
        """The IMF of one combination (all of :data:`~pipeline.store.vocabulary.SELECTOR_DIMS`
        given), over ``N``.

        Variables ``I_P``, ``Phibar``, ``M_g``, ``D_km`` over ``N``, and the scalars ``forms``,
        ``D_peak_km``, ``I_P_peak``, ``Phibar_peak``, ``N_peak`` (NaN when there is no peak),
        ``over_mass_limit``, ``in_budget``; attribute ``phi_limit`` (docs/model.md#imf).
        """
        missing = [d for d in SELECTOR_DIMS if d not in selectors]
        if missing:
            raise RunReadError(f"imf_curve needs {', '.join(missing)}")
        self._check_labels(selectors)
        ds = self._imf[list(LEVEL_VARIABLES)].sel(selectors).load()
        peak = self._peaks.sel(selectors)
        for name in ("forms", "in_budget", "D_peak_km", "I_P_peak", "Phibar_peak", "N_peak"):
            ds[name] = peak[name]
        ds["over_mass_limit"] = peak["over_mass_limit"]
        ds.attrs = {"phi_limit": self.phi_limit, "region": self.region.name}
        return ds

    def summary(self) -> dict[str, Any]:
        """The run summary's numbers: the three facts' counts, the mass budget, the smallest
        forming ``St_L`` per threshold variant, the peak diameters and, for a Monte-Carlo run
        with error bars, their precision (``pipeline.store.run_summary.summary_of``)."""
        from pipeline.store.run_summary import summary_of

        return summary_of(self._imf)

    def group_dataset(self, group: str) -> xr.Dataset:
        """The whole group ``group`` (``"imf"`` or ``"cascade"``) as dask-backed arrays, one dask
        chunk per stored chunk, nothing loaded (what :func:`pipeline.open_runs` stacks)."""
        if group not in (IMF_GROUP, CASCADE_GROUP):
            raise RunReadError(f"no group {group!r} in a run (groups: imf, cascade)")
        return xr.open_zarr(
            zarr_store(self.store, read_only=True), group=group, chunks={}, consolidated=False
        )

    def radial_dataset(self) -> xr.Dataset:
        """The ``radial`` group of a radial sweep (docs/variables.md#radial-group), loaded;
        :class:`RunReadError` when the run has none."""
        try:
            return xr.open_zarr(
                zarr_store(self.store, read_only=True), group=RADIAL_GROUP, chunks=None
            )
        except (KeyError, FileNotFoundError, OSError, ValueError):
            raise RunReadError(
                f"run {self.name!r} has no radial results (a sweep with [nebula.radial], "
                "docs/regions.md#radial)"
            ) from None

    def datatree(self) -> xr.DataTree:
        """The whole store as an ``xarray.DataTree`` of dask-backed arrays (what
        :func:`pipeline.open_run` returns): the consolidated metadata of a complete run is
        used; the ``cascade`` node always has ``probability`` (derived as ``counts /
        n_samples`` for Monte-Carlo, docs/variables.md#probability)."""
        # Consolidated metadata is rewritten whenever the client records progress; a reader of
        # an unfinished run still reads the live metadata, never a stale copy. (Unverified, a
        # complete run whose consolidated copy is gone is read from every array's metadata.)
        consolidated = self.is_complete and _has_consolidated(self.store)
        tree = xr.open_datatree(
            zarr_store(self.store, read_only=True),
            engine="zarr",
            chunks=cube.DASK_CHUNKS,
            consolidated=consolidated,
        )
        ds = tree[CASCADE_GROUP].to_dataset()
        if "probability" not in ds.data_vars:
            tree[CASCADE_GROUP] = xr.DataTree(ds.assign(probability=cube.probability(ds)))
        return tree

    def forming_combinations(
        self,
        mdot_ratio: tuple[float, float] | None = None,
        **selectors: Any,
    ) -> pd.DataFrame:
        """The combinations with an admissible IMF peak, one row each, selected by label.

        ``mdot_ratio = (lo, hi)`` keeps only those with ``lo <= Mdot_pa / Mdot_goal <= hi``.
        Columns: the selector dimensions, ``N_peak`` (int), ``D_peak_km``, ``Mdot_ratio``,
        ``I_P_peak``, ``Phibar_peak``, ``M_peak_g``, ``r_p_cm``, ``over_mass_limit``, and
        ``forming`` (what "forming" means: the rate inside the run's plausible band,
        docs/thresholds.md#forming).
        """
        ds = with_selector_dims(self.peaks(**selectors))
        keep = ds["forms"]
        if mdot_ratio is not None:
            lo, hi = (float(x) for x in mdot_ratio)
            keep = keep & (ds["Mdot_ratio"] >= lo) & (ds["Mdot_ratio"] <= hi)
        columns = ["N_peak", "D_peak_km", "Mdot_ratio", "I_P_peak", "Phibar_peak", "M_peak_g"]
        columns += ["r_p_cm", "over_mass_limit", "forming"]
        frame = combination_table(ds[columns], keep)
        frame["N_peak"] = frame["N_peak"].astype(np.int64)
        frame["over_mass_limit"] = frame["over_mass_limit"].astype(bool)
        frame["forming"] = frame["forming"].astype(bool)
        return frame

    def evaluated_combinations(self, **selectors: Any) -> pd.DataFrame:
        """The combinations inside the mass budget (evaluated), one row each, selected by label.

        Columns: the selector dimensions and ``forms`` (bool).
        """
        ds = with_selector_dims(self.peaks(**selectors))
        return combination_table(ds[["forms"]], ds["in_budget"])


def _has_consolidated(store: Path) -> bool:
    """Whether the root ``zarr.json`` holds consolidated metadata."""
    try:
        root = json.loads((as_path(store) / "zarr.json").read_text())
    except (OSError, ValueError, UnicodeDecodeError):
        return False
    return isinstance(root, dict) and root.get("consolidated_metadata") is not None


def _root_attrs(store: Path) -> dict[str, Any]:
    """The run's provenance attributes (the root group's), or RunReadError if not a run.

    Read with zarr directly: the writer's helpers pull in dask, which a reader does not need.
    """
    if not (store / "zarr.json").exists():
        raise RunReadError(f"{store}: not a zarr store (no zarr.json)")
    try:
        attrs = dict(
            zarr.open_group(
                zarr_store(store, read_only=True), mode="r", use_consolidated=False
            ).attrs
        )
    except (ValueError, TypeError, KeyError) as err:  # truncated or invalid JSON, bad fields
        raise integrity.DamagedRunError(
            f"{store}: damaged: its root zarr.json cannot be read ({type(err).__name__}: "
            f"{' '.join(str(err).split())[:200]})"
        ) from None
    if SPEC_HASH_ATTR not in attrs:
        raise RunReadError(f"{store}: zarr store without a run's spec_hash attribute")
    return attrs


__all__ = [
    "COMBINATION_DIMS",
    "LEVEL_VARIABLES",
    "PEAK_VARIABLES",
    "SELECTOR_DIMS",
    "UNRESTRICTED_VARIABLES",
    "Combination",
    "RunReadError",
    "RunReader",
    "nearest_label",
    "open_reader",
]
