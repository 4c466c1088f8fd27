"""The radial evaluation of a sweep with ``[nebula.radial]`` (docs/regions.md#radial,
docs/model.md#radial-rule): every distance's IMF peaks and rates from the run's cubes.

The cube does not depend on the nebula, so this is evaluation only: for each distance the
region of :func:`pipeline.model.radial.region_at` is evaluated on the cube of every ``St_L``
(or, for particles given by radius, on the cube of each radius's snapped ``St_L`` at that
distance and ``F_rho``) by :func:`pipeline.model.evaluation.evaluate_stokes`, the one-region
evaluation itself. The results are the store's ``radial`` group, written whole once every
distance is evaluated (:func:`write_radial`); the ``imf`` group keeps the spec's region, so
every reader of one-region results reads a radial run's ``imf`` group unchanged.
"""

from __future__ import annotations

import logging
from dataclasses import replace
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from pipeline.model import nebula
from pipeline.model import radial as radial_model
from pipeline.model.combinations import COMBINATION_DIMS, SWEPT_PARAMETERS, CombinationGrid
from pipeline.model.constants import AU
from pipeline.store import zarr_io
from pipeline.store.imf_names import STORED_FACTS
from pipeline.store.vocabulary import LEVEL_DIM, RADIAL_GROUP, ST_L_DIM
from pipeline.sweep.spec import SweepSpec

if TYPE_CHECKING:
    from distributed import Client

    from pipeline.model.evaluation import StokesEvaluation

log = logging.getLogger(__name__)

#: The store group of a radial sweep's results.
A_DIM = "a_au"
RADIUS_DIM = "r_p_cm"
COMPLETE_ATTR = "radial_complete"
#: The group attribute that says whether the goal rate is defined (docs/regions.md#radial).
GOAL_ATTR = "goal"
GOAL_UNDEFINED = (
    "undefined: the spec gives no nebula.radial.M_goal_earth_per_au2, so Mdot_ratio and "
    "Mdot_ratio_unrestricted are NaN and forming is False; Mdot_pa and formation_time_s "
    "are the physical rates"
)

#: The evaluation's fields stored per distance (the one-region names; ``forms_planetesimals``,
#: a legacy name, is not: ``has_admissible_peak`` is that fact).
_FIELDS_PER_LEVEL = ("I_P", "Phibar", "M_g", "D_km")
_FIELDS = (
    "D_peak_km",
    "N_peak",
    "I_P_peak",
    "Phibar_peak",
    "M_peak_g",
    "Mdot_pa",
    "Mdot_ratio",
    "over_mass_limit",
    "in_budget",
    "has_forming_probability",
    "has_admissible_peak",
    "rate_in_band",
    "N_peak_unrestricted",
    "D_peak_unrestricted_km",
    "Phibar_peak_unrestricted",
    "Mdot_ratio_unrestricted",
)
_GOAL_FIELDS = ("Mdot_ratio", "Mdot_ratio_unrestricted")

_ATTRS: dict[str, dict[str, str]] = {
    A_DIM: {
        "units": "AU",
        "long_name": "distance",
        "description": "heliocentric distance the thresholds, IMF and rates are evaluated at; "
        "its ring is a_au*2/3..a_au*4/3 (docs/model.md#radial-rule)",
    },
    RADIUS_DIM: {
        "units": "cm",
        "long_name": "particle radius",
        "description": "particle radius; its St_L at each distance and F_rho is the variable "
        "St_L_particle, the cube it is evaluated on St_L (docs/model.md#radial-rule)",
    },
    "St_L": {
        "units": "1",
        "long_name": "St_L of the cube",
        "description": "the St_L grid point (nearest in log to St_L_particle) whose cube the "
        "particle is evaluated on (docs/model.md#radial-rule)",
    },
    "St_L_particle": {
        "units": "1",
        "long_name": "St_L of the particle",
        "description": "large-eddy Stokes number of the radius at this distance and F_rho "
        "(docs/model.md#drag)",
    },
    "r_p_cm": {"units": "cm", "long_name": "particle radius", "description": "radius of St_L"},
    "M_solids_g": {
        "units": "g",
        "long_name": "ring solids mass",
        "description": "solids mass of the distance's ring, integral 2 pi a A sigma da "
        "(docs/model.md#mass-budget)",
    },
    "formation_time_s": {
        "units": "s",
        "long_name": "formation time",
        "description": "M_solids_g / Mdot_pa: the time to turn the ring's solids into "
        "planetesimals at the peak's rate (inf where Mdot_pa = 0, NaN where not evaluated)",
    },
    "Mdot_goal_g_per_s": {
        "units": "g s-1",
        "long_name": "goal rate",
        "description": "M_goal / T_neb of the distance's ring; NaN where no goal rule is given",
    },
}


#: Core-seconds per (cube read, level, bin) of the radial evaluation: decoding a stored plane
#: and preparing its region integrals, which one evaluate_stokes call does per level whatever
#: its few combinations cost. Measured: two runs of sweeps/radial.toml's cubes with 178 and 117
#: cube reads (12 and 8 distances) differed by 34.5 core-seconds, 0.57 per read of 40 levels of
#: 2000 x 2000 bins (benchmarks/radial.py on the 2-core development machine).
RADIAL_CORE_S_PER_BIN_LEVEL = 3.5e-9


def cube_reads(spec: SweepSpec) -> int:
    """How many cube reads (one evaluate_stokes call each) the radial evaluation makes: one per
    particle, distance and distinct cube ``St_L`` among that particle's ``F_rho``."""
    _, cubes = particle_cubes(spec)
    return int(
        sum(
            np.unique(cubes[i, k]).size
            for i in range(cubes.shape[0])
            for k in range(cubes.shape[1])
        )
    )


def evaluation_core_s(spec: SweepSpec) -> float:
    """Estimated core-seconds of the radial evaluation (:data:`RADIAL_CORE_S_PER_BIN_LEVEL`
    per cube read, level and bin, plus the combinations at the one-region rate)."""
    from pipeline.sweep.measured import EVALUATE_CORE_S_PER_COMBINATION_LEVEL

    rule = spec.nebula.radial
    assert rule is not None
    c = spec.cascade
    reads = cube_reads(spec) * c.levels * c.bins * c.bins * RADIAL_CORE_S_PER_BIN_LEVEL
    n_particles = len(particle_index(spec)[1])
    combos = n_particles * len(rule.a_au) * spec.nebula.combination_count
    return reads + combos * c.levels * EVALUATE_CORE_S_PER_COMBINATION_LEVEL


def radial_combinations(spec: SweepSpec, a_au: float) -> CombinationGrid:
    """The spec's combination grid (restrictions included) with the region of ``a_au``."""
    from pipeline.sweep.plan import combination_grid

    rule = spec.nebula.radial
    assert rule is not None
    return replace(
        combination_grid(spec), region=radial_model.region_at(a_au, rule, spec.nebula.law)
    )


def particle_index(spec: SweepSpec) -> tuple[str, tuple[float, ...]]:
    """The results dimension of the particles and its values in the spec's order:
    ``("r_p_cm", radii)`` or ``("St_L", St_L)``."""
    rule = spec.nebula.radial
    assert rule is not None
    if rule.r_p_cm is not None:
        return RADIUS_DIM, rule.r_p_cm
    return ST_L_DIM, spec.cascade.St_L


def particle_cubes(spec: SweepSpec) -> tuple[np.ndarray, np.ndarray]:
    """``(St_L_particle, St_L_cube)``, both ``(particles, distances, F_rho)``: the particles'
    own ``St_L`` and the cube each is evaluated on (the same for particles given by ``St_L``)."""
    rule = spec.nebula.radial
    assert rule is not None
    n = spec.nebula
    if rule.r_p_cm is None:
        st = np.asarray(spec.cascade.St_L, dtype=np.float64)[:, None, None]
        full = np.broadcast_to(st, (st.shape[0], len(rule.a_au), len(n.F_rho))).copy()
        return full, full
    st = radial_model.particle_stokes(rule.r_p_cm, rule.a_au, n.F_rho, n.rho_m, n.drag_law, n.law)
    return st, radial_model.snap_stokes(st, rule.St_L_per_decade)


def evaluate_distance(store: str | Path, spec: SweepSpec, a_index: int) -> dict[str, np.ndarray]:
    """Every particle's evaluation at distance ``a_au[a_index]``, in the spec's order: each
    field of :data:`_FIELDS` (and the per-level ones) with a leading particle axis.

    Each cube read is one :func:`~pipeline.model.evaluation.evaluate_stokes` call; particles
    given by radius evaluate, on each cube, the ``F_rho`` whose snapped ``St_L`` it is (the
    other ``F_rho`` masked), and the pieces are merged by their ``in_budget`` masks.
    """
    from pipeline.model.evaluation import evaluate_stokes
    from pipeline.store import cube

    store = Path(store)
    rule = spec.nebula.radial
    assert rule is not None
    a_au = rule.a_au[a_index]
    combos = radial_combinations(spec, a_au)
    grid = spec.cascade.grid
    _, cubes = particle_cubes(spec)
    f_axis = SWEPT_PARAMETERS.index("F_rho")
    base_ok = combos.in_budget()
    per_particle: list[dict[str, np.ndarray]] = []
    for i in range(cubes.shape[0]):
        merged: dict[str, np.ndarray] | None = None
        for St_L in sorted(set(cubes[i, a_index].tolist())):
            use_f = cubes[i, a_index] == St_L  # the F_rho this cube serves here
            shape = [1] * len(combos.shape)
            shape[f_axis] = use_f.size
            allowed = base_ok & use_f.reshape(shape)
            if not allowed.any():
                continue
            ev = evaluate_stokes(
                St_L,
                cube.level_probabilities(store, St_L),
                grid,
                replace(combos, allowed=allowed),
                params=spec.model,
            )
            merged = _merge(merged, ev)
        if merged is None:  # nothing in the budget at this distance: the masked template
            merged = _masked(combos, spec.cascade.levels)
        per_particle.append(merged)
    out = {k: np.stack([p[k] for p in per_particle]) for k in per_particle[0]}
    if not rule.has_goal:
        for k in _GOAL_FIELDS:
            out[k] = np.full(out[k].shape, np.nan)
        out["rate_in_band"] = np.zeros(out["rate_in_band"].shape, dtype=bool)
    return out


def _fields(ev: StokesEvaluation) -> dict[str, np.ndarray]:
    return {k: np.asarray(getattr(ev, k)) for k in (*_FIELDS_PER_LEVEL, *_FIELDS)}


def _merge(merged: dict[str, np.ndarray] | None, ev: StokesEvaluation) -> dict[str, np.ndarray]:
    """``merged`` with the combinations ``ev`` evaluated taken from ``ev``."""
    new = _fields(ev)
    if merged is None:
        return new
    ok = np.asarray(ev.in_budget, dtype=bool)
    for k, v in new.items():
        mask = ok[..., None] if k in _FIELDS_PER_LEVEL else ok
        merged[k] = np.where(mask, v, merged[k])
    return merged


def _masked(combos: CombinationGrid, levels: int) -> dict[str, np.ndarray]:
    """The fields of a distance where nothing is evaluated (NaN, -1, False)."""
    shape = combos.shape
    out: dict[str, np.ndarray] = {}
    for k in _FIELDS_PER_LEVEL:
        out[k] = np.full((*shape, levels), np.nan)
    for k in _FIELDS:
        if k.startswith("N_peak"):
            out[k] = np.full(shape, -1, dtype=np.int64)
        elif k in ("over_mass_limit", "in_budget") or k.startswith(("has_", "rate_")):
            out[k] = np.zeros(shape, dtype=bool)
        else:
            out[k] = np.full(shape, np.nan)
    return out


def radial_dataset(spec: SweepSpec, per_distance: list[dict[str, np.ndarray]]) -> Any:
    """The ``radial`` group as an ``xarray.Dataset``: every field with dimensions ``(a_au,
    particle, *COMBINATION_DIMS[, N])``, numeric coordinates ascending (the evaluation's spec
    order placed by label), with the ring's solids mass, the formation time, the goal and
    the particles' ``St_L`` beside them."""
    import xarray as xr

    from pipeline.store import results

    rule = spec.nebula.radial
    assert rule is not None
    n = spec.nebula
    combos = radial_combinations(spec, rule.a_au[0])
    p_dim, p_values = particle_index(spec)
    p_order = np.argsort(np.asarray(p_values, dtype=np.float64), kind="stable")
    order = [p_order] + [
        np.arange(len(combos.axis_values(d)))
        if d == COMBINATION_DIMS[-1]
        else np.argsort(np.asarray(combos.axis_values(d), dtype=np.float64), kind="stable")
        for d in COMBINATION_DIMS
    ]

    def ordered(values: np.ndarray) -> np.ndarray:
        for axis, index in enumerate(order):  # axis 0 of values is the particle axis
            values = np.take(values, index, axis=axis)
        return values

    dims = (A_DIM, p_dim, *COMBINATION_DIMS)
    data: dict[str, Any] = {}
    for k in (*_FIELDS_PER_LEVEL, *_FIELDS):
        stacked = np.stack([ordered(d[k]) for d in per_distance])
        per_level = k in _FIELDS_PER_LEVEL
        name = STORED_FACTS.get(k, k)  # the facts under the imf group's names ("forming")
        meta = results.VARIABLES[name]
        attrs = {"units": meta[2], "long_name": meta[3], "description": results.DESCRIPTIONS[name]}
        data[name] = ((*dims, LEVEL_DIM) if per_level else dims, stacked, attrs)
    # the ring's solids mass [g] per (a_au, F_rho, A_ratio) (the budget's quantity) and the
    # time to turn it into planetesimals at the peak's rate
    a = np.asarray(rule.a_au, dtype=np.float64)
    F = np.sort(np.asarray(n.F_rho, dtype=np.float64))
    A = np.sort(np.asarray(n.A_ratio, dtype=np.float64))
    a_in, a_out = (np.asarray(x) for x in zip(*(radial_model.ring_au(x) for x in a), strict=True))
    m = nebula.solids_mass(
        a_in[:, None, None] * AU,
        a_out[:, None, None] * AU,
        F[None, :, None],
        A[None, None, :],
        law=n.law,
    )
    data["M_solids_g"] = ((A_DIM, "F_rho", "A_ratio"), m, _ATTRS["M_solids_g"])
    mass = xr.DataArray(m, dims=(A_DIM, "F_rho", "A_ratio"))
    rate = xr.DataArray(data["Mdot_pa"][1], dims=dims)
    with np.errstate(divide="ignore", invalid="ignore"):
        t_form = (mass / rate).transpose(*dims)
    data["formation_time_s"] = (dims, t_form.values, _ATTRS["formation_time_s"])
    goal = np.full(a.shape, np.nan)
    if rule.has_goal:
        goal = np.asarray(
            [radial_combinations(spec, x).Mdot_goal for x in rule.a_au], dtype=np.float64
        )
    data["Mdot_goal_g_per_s"] = ((A_DIM,), goal, _ATTRS["Mdot_goal_g_per_s"])
    own, cubes = particle_cubes(spec)  # (particles, distances, F_rho), spec order
    f_order = np.argsort(np.asarray(n.F_rho, dtype=np.float64), kind="stable")
    for name, values in (("St_L", cubes), ("St_L_particle", own)):
        v = np.take(np.take(values, p_order, axis=0), f_order, axis=2).transpose(1, 0, 2)
        if p_dim == RADIUS_DIM:
            data[name] = ((A_DIM, p_dim, "F_rho"), v, _ATTRS[name])
    if p_dim == ST_L_DIM:  # the radius of each St_L, as the one-region results store it
        from pipeline.model import drag

        r = drag.particle_radius_from_stokes(
            np.sort(np.asarray(p_values))[None, :, None],
            a[:, None, None] * AU,
            F[None, None, :],
            n.rho_m,
            n.drag_law,
            nebula_law=n.law,
        )
        data["r_p_cm"] = ((A_DIM, p_dim, "F_rho"), r, _ATTRS["r_p_cm"])
    coords: dict[str, Any] = {
        A_DIM: (A_DIM, a, _ATTRS[A_DIM]),
        p_dim: (
            p_dim,
            np.sort(np.asarray(p_values, dtype=np.float64)),
            _ATTRS[RADIUS_DIM] if p_dim == RADIUS_DIM else {"units": "1", "long_name": "St_L"},
        ),
        LEVEL_DIM: zarr_io.level_coordinate(range(1, spec.cascade.levels + 1)),
        **combos.coords(),
    }
    ds = xr.Dataset(data, coords=coords)
    ds.attrs.update(radial_attrs(spec))
    return ds


def radial_attrs(spec: SweepSpec) -> dict[str, Any]:
    """The ``radial`` group's attributes: the rule, the law, the goal's status."""
    from pipeline.model.forming import EVALUATION_VERSION
    from pipeline.store.results import EVALUATION_VERSION_ATTR, model_attrs

    rule = spec.nebula.radial
    assert rule is not None
    out: dict[str, Any] = {
        "ring_rule": "a_in = a_au*2/3, a_out = a_au*4/3 (docs/model.md#radial-rule)",
        "particles": "r_p_cm" if rule.r_p_cm is not None else "St_L",
        "drag_law": spec.nebula.drag_law,
        "rho_m_g_per_cm3": spec.nebula.rho_m,
        GOAL_ATTR: (
            f"M_goal_earth_per_au2 = {rule.M_goal_earth_per_au2!r} times the ring's area"
            if rule.has_goal
            else GOAL_UNDEFINED
        ),
        "spec_hash": spec.spec_hash,
        EVALUATION_VERSION_ATTR: EVALUATION_VERSION,
        **{f"nebula_{k}": v for k, v in spec.nebula.law.as_dict().items()},
        **model_attrs(spec.model),
    }
    for k in ("solids_mass_min_earth_per_au2", "solids_mass_max_earth_per_au2"):
        value = getattr(rule, k)
        out[f"budget_{k}"] = "none" if value is None else value
    if rule.r_p_cm is not None:
        out["St_L_per_decade"] = rule.St_L_per_decade
    out[COMPLETE_ATTR] = True
    return out


def write_radial(store: str | Path, ds: Any) -> None:
    """Write the ``radial`` group whole (replacing one an interrupted run left) and
    consolidate the store's metadata."""
    ds.to_zarr(str(store), group=RADIAL_GROUP, mode="w", zarr_format=3, consolidated=False)
    zarr_io.consolidate(Path(store))


def is_complete(store: str | Path) -> bool:
    """Whether the store holds a whole ``radial`` group."""
    try:
        root = zarr_io.open_root(Path(store), mode="r")
        return bool(root[RADIAL_GROUP].attrs.get(COMPLETE_ATTR, False))
    except (KeyError, FileNotFoundError, ValueError):
        return False


def evaluate_store(
    store: str | Path, spec: SweepSpec, client: Client | None = None
) -> dict[str, Any]:
    """Evaluate every distance (one task per distance on ``client``, in this process without
    one) and write the ``radial`` group; a no-op when it is already whole. Returns a summary."""
    import time

    t0 = time.perf_counter()
    rule = spec.nebula.radial
    assert rule is not None
    if not is_complete(store):
        if client is None:
            per = [evaluate_distance(store, spec, k) for k in range(len(rule.a_au))]
        else:
            futures = [
                client.submit(
                    evaluate_distance,
                    str(store),
                    spec,
                    k,
                    key=f"radial-{spec.spec_hash[:12]}-a{k:03d}",
                    pure=False,
                )
                for k in range(len(rule.a_au))
            ]
            per = client.gather(futures)
        dataset = radial_dataset(spec, per)
        write_radial(store, dataset)
    out = summarize(dataset)
    out["seconds"] = time.perf_counter() - t0
    return out


def summarize(ds: Any) -> dict[str, Any]:
    """Counts of the ``radial`` group ``ds`` (as written): distances, particles, combinations
    evaluated, admissible peaks and (where a goal is defined) forming ones."""
    p_dim = str(ds.attrs.get("particles", ST_L_DIM))
    out = {
        "distances": int(ds.sizes[A_DIM]),
        "particles": f"{int(ds.sizes[p_dim])} {p_dim}",
        "combinations_evaluated": int(np.asarray(ds["in_budget"].values).sum()),
        "with_admissible_peak": int(np.asarray(ds["has_admissible_peak"].values).sum()),
        "goal_defined": not str(ds.attrs.get(GOAL_ATTR, "")).startswith("undefined"),
    }
    if out["goal_defined"]:
        out["forming_planetesimals"] = int(np.asarray(ds["forming"].values).sum())
    if "St_L" in ds and p_dim == RADIUS_DIM:
        out["cubes_used"] = int(np.unique(np.asarray(ds["St_L"].values)).size)
    return out
