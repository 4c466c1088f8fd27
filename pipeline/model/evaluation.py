"""Planetesimal IMF, peak and production rate for every nebula combination (docs/model.md#nebula to
#drag).

One call evaluates one Stokes number ``St_L`` over all levels ``N = 1..N_max`` and a whole grid of
nebula combinations (``alpha`` x ``F_rho`` x ``A_ratio`` x ``F_beta`` x threshold variant) at once.
The probability grids arrive one level at a time, so a caller can stream them from a store; each
level is prepared once (cumulative sums,
:class:`pipeline.model.region_integrals.LevelRegionIntegrator`) and then every combination costs
O(bins).
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from pipeline.model import constants as const
from pipeline.model import drag, forming, imf, nebula, region_integrals, thresholds, uncertainty
from pipeline.model.combinations import CombinationGrid
from pipeline.model.grid import BinGrid
from pipeline.model.multipliers import scale_ratio
from pipeline.model.parameters import DEFAULT_PARAMETERS, ModelParameters

#: The version of the evaluation's definitions (:data:`pipeline.model.forming.EVALUATION_VERSION`).
EVALUATION_VERSION = forming.EVALUATION_VERSION


@dataclass(frozen=True)
class StokesEvaluation:
    """Results of one ``St_L`` over the combination grid.

    Arrays with a trailing level axis have shape ``grid.shape + (n_levels,)``; the others
    ``grid.shape``. Combinations outside the budget hold NaN (floats), -1 (``N_peak``) and
    False (flags); in-budget combinations without an admissible peak have NaN peak values
    (``I_P_peak`` included, as :class:`pipeline.model.imf.ImfPeak` documents), ``N_peak = -1``
    and ``Mdot_pa = 0``. The ``*_unrestricted`` values are those of the peak over all levels
    whatever their mass loading (NaN / -1 where no level has ``I_P > 0``).
    """

    levels: np.ndarray  # (n_levels,) the levels N evaluated
    I_P: np.ndarray  # probability that a clump of size l_N is stable [-]
    Phibar: np.ndarray  # mean mass loading of those clumps [-]
    M_g: np.ndarray  # clump (planetesimal) mass [g]
    D_km: np.ndarray  # planetesimal diameter [km]
    D_peak_km: np.ndarray
    N_peak: np.ndarray
    I_P_peak: np.ndarray
    Phibar_peak: np.ndarray
    M_peak_g: np.ndarray
    Mdot_pa: np.ndarray  # production rate [g/s]
    Mdot_goal: float  # goal production rate [g/s]
    Mdot_ratio: np.ndarray
    r_p_cm: np.ndarray  # particle radius for this St_L [cm]
    over_mass_limit: np.ndarray  # some level has I_P > 0 but no admissible peak (extrapolation)
    in_budget: np.ndarray
    # the three facts of pipeline.model.forming ("forming" is rate_in_band)
    has_forming_probability: np.ndarray  # some level has I_P > 0
    has_admissible_peak: np.ndarray  # the peak rule kept a peak with Phibar <= phi_limit
    rate_in_band: np.ndarray  # that peak's Mdot_ratio lies in the plausible band
    # the peak without the mass-loading limit, for looking at extrapolations (flagged above)
    N_peak_unrestricted: np.ndarray
    D_peak_unrestricted_km: np.ndarray
    Phibar_peak_unrestricted: np.ndarray
    Mdot_ratio_unrestricted: np.ndarray
    # Monte-Carlo standard errors (docs/model.md#monte-carlo); None when not estimated (exact
    # method, or fewer than two shard groups).
    I_P_stderr: np.ndarray | None = None  # per level [-]
    Phibar_stderr: np.ndarray | None = None  # per level [-]
    D_peak_km_stderr: np.ndarray | None = None  # [km]
    Mdot_ratio_stderr: np.ndarray | None = None  # [-]
    region_samples: np.ndarray | None = None  # per level: samples inside R_N (-1 masked)
    n_region_samples: np.ndarray | None = None  # samples inside R_N at the peak level
    # the part of I_P with Phi > phi_limit, per level (evaluate_stokes_choices only; not stored)
    I_P_above_limit: np.ndarray | None = None


def evaluate_stokes(
    St_L: float,
    level_probabilities: Iterable[tuple[int, np.ndarray]],
    grid: BinGrid,
    combos: CombinationGrid,
    sample_groups: Iterable[uncertainty.SampleGroup] | None = None,
    *,
    params: ModelParameters = DEFAULT_PARAMETERS,
) -> StokesEvaluation:
    """Evaluate the IMF of one ``St_L`` for every combination (docs/model.md#imf, HC20 §2.4).

    ``level_probabilities`` yields ``(N, P_N)`` with ``P_N`` the per-bin probability on ``grid``
    (``[i_C, j_S]``), e.g. Monte-Carlo counts divided by the samples binned at that level, or the
    exact solver's output. Thresholds use the region's evaluation point; ``L`` and ``l_N`` follow
    from ``alpha`` (docs/model.md#nebula). ``params`` supplies the model parameters the evaluation
    uses: ``We_star``, ``phi1_factor`` and ``threshold_location`` (thresholds), ``phi_limit`` and
    ``peak_rule`` (peak), ``rho_s`` (diameter), ``T_pa`` and ``layer_beta`` (production rate)
    and the rate band (what forms); the cascade's own
    parameters are already in ``level_probabilities``.

    ``sample_groups`` (Monte-Carlo only): the counts of ``G >= 2`` groups of shards whose sum is
    the cube behind ``level_probabilities``; with them the result carries jackknife standard
    errors and region sample counts (:mod:`pipeline.model.uncertainty`). Groups are consumed one
    at a time after the levels, so only one group's counts need to be in memory.
    """
    setup = _setup(St_L, combos)
    (integrals,) = _integrate_levels(level_probabilities, grid, setup, [params], above_limit=False)
    return _evaluation(St_L, combos, setup, integrals, params, sample_groups, grid)


def evaluate_stokes_choices(
    St_L: float,
    level_probabilities: Iterable[tuple[int, np.ndarray]],
    grid: BinGrid,
    combos: CombinationGrid,
    params_list: Sequence[ModelParameters],
    *,
    above_limit: bool = False,
) -> list[StokesEvaluation]:
    """:func:`evaluate_stokes` under each of ``params_list`` from one pass over the levels (each
    plane read and prepared once; each distinct set of thresholds integrated once), for a
    re-evaluation under other model choices (docs/paper.md#choices). No error estimate.

    ``above_limit``: each evaluation also carries ``I_P_above_limit``, the part of ``I_P`` whose
    mass loading exceeds that evaluation's ``phi_limit`` (HC20 Fig. 9's red line): the region
    integral with ``Phi_2`` raised to ``max(Phi_2, phi_limit)``, since ``Phi = <Phi> C`` and the
    ram-pressure threshold is a floor on ``Phi``.
    """
    setup = _setup(St_L, combos)
    integrals = _integrate_levels(
        level_probabilities, grid, setup, list(params_list), above_limit=above_limit
    )
    return [
        _evaluation(St_L, combos, setup, ints, p, None, grid)
        for ints, p in zip(integrals, params_list, strict=True)
    ]


class _Setup(NamedTuple):
    """What every evaluation of one ``St_L`` shares, whatever the model choices: the in-budget
    combinations (``sel``, rows of ``ok``) and their nebula quantities."""

    region: nebula.Region
    ok: np.ndarray  # in-budget mask over the combination grid
    sel: dict[str, np.ndarray]  # the in-budget combinations' parameters
    H: float  # scale height [cm]
    rho_g: np.ndarray  # (K,) gas density [g/cm^3]
    mean_phi: np.ndarray  # (K,) <Phi>
    L: np.ndarray  # (K,) largest eddy scale [cm]


def _setup(St_L: float, combos: CombinationGrid) -> _Setup:
    region = combos.region
    a = region.a_cm
    law = region.law  # the nebula the region lies in (docs/model.md#nebula)
    m = combos.mesh()
    ok = combos.in_budget()
    sel = {k: v[ok] for k, v in m.items()}  # only in-budget combinations are evaluated
    return _Setup(
        region=region,
        ok=ok,
        sel=sel,
        H=float(nebula.scale_height(a, law=law)),
        rho_g=np.asarray(nebula.gas_density(a, sel["F_rho"], law=law), dtype=np.float64),
        mean_phi=np.asarray(nebula.mean_mass_loading(St_L, sel["alpha"], sel["A_ratio"])),
        L=np.asarray(nebula.largest_eddy_scale(a, sel["alpha"], law=law), dtype=np.float64),
    )


class _LevelIntegrals(NamedTuple):
    """``I_P`` and ``Phibar`` of every level for the in-budget rows, ``(K, L)``."""

    levels: np.ndarray  # (L,) the levels N
    I_P: np.ndarray
    Phibar: np.ndarray
    I_P_above_limit: np.ndarray | None  # the part of I_P with Phi > phi_limit
    thresholds: list[uncertainty.LevelThresholds]  # per level (the jackknife needs them)


def _integrate_levels(
    level_probabilities: Iterable[tuple[int, np.ndarray]],
    grid: BinGrid,
    setup: _Setup,
    params_list: list[ModelParameters],
    *,
    above_limit: bool,
) -> list[_LevelIntegrals]:
    """Region integrals of every level for each of ``params_list``: each plane prepared once,
    each distinct set of threshold arrays integrated once."""
    a, law, sel, mean_phi = setup.region.a_cm, setup.region.law, setup.sel, setup.mean_phi
    n = len(params_list)
    levels: list[int] = []
    ip_cols: list[list[np.ndarray]] = [[] for _ in range(n)]
    phibar_cols: list[list[np.ndarray]] = [[] for _ in range(n)]
    above_cols: list[list[np.ndarray]] = [[] for _ in range(n)]
    level_thresholds: list[list[uncertainty.LevelThresholds]] = [[] for _ in range(n)]
    integrator: region_integrals.LevelRegionIntegrator | None = None
    for N, P in level_probabilities:
        # One integrator re-prepared per level: its 2x-P buffer is allocated once per St_L.
        if integrator is None:
            integrator = region_integrals.LevelRegionIntegrator(P, grid)
        else:
            integrator.prepare(P)
        s_min = np.broadcast_to(thresholds.minimum_enstrophy(N), mean_phi.shape)
        done: dict[tuple[bytes, bytes], tuple[np.ndarray, np.ndarray]] = {}
        for k, params in enumerate(params_list):
            phi1_over_S = thresholds.rotation_threshold_coefficient(
                N, sel["F_rho"], a, sel["f_1"], params=params, law=law
            )
            phi2 = thresholds.ram_pressure_threshold(
                N, sel["alpha"], sel["F_rho"], sel["F_beta"], a, sel["f_2"], params=params, law=law
            )
            key = (np.asarray(phi1_over_S).tobytes(), np.asarray(phi2).tobytes())
            if key not in done:
                done[key] = integrator.integrate(mean_phi, phi1_over_S, phi2, s_min)
            I_P, Phibar = done[key]
            ip_cols[k].append(np.asarray(I_P, dtype=np.float64))
            phibar_cols[k].append(np.asarray(Phibar, dtype=np.float64))
            level_thresholds[k].append(
                uncertainty.LevelThresholds(mean_phi, phi1_over_S, phi2, s_min)
            )
            if above_limit:
                raised = np.maximum(phi2, params.phi_limit)
                above_key = (key[0], raised.tobytes())
                if above_key not in done:
                    done[above_key] = integrator.integrate(mean_phi, phi1_over_S, raised, s_min)
                above_cols[k].append(np.asarray(done[above_key][0], dtype=np.float64))
        levels.append(int(N))
    if not levels:
        raise ValueError("no levels to evaluate")
    lev = np.asarray(levels, dtype=np.int64)
    return [
        _LevelIntegrals(
            lev,
            np.stack(ip_cols[k], axis=-1),
            np.stack(phibar_cols[k], axis=-1),
            np.stack(above_cols[k], axis=-1) if above_limit else None,
            level_thresholds[k],
        )
        for k in range(n)
    ]


def _evaluation(
    St_L: float,
    combos: CombinationGrid,
    setup: _Setup,
    integrals: _LevelIntegrals,
    params: ModelParameters,
    sample_groups: Iterable[uncertainty.SampleGroup] | None,
    grid: BinGrid,
) -> StokesEvaluation:
    """The peak, the production rate and the facts of one evaluation from its level integrals."""
    region, ok, sel, H, rho_g, mean_phi, L = setup
    a, law = region.a_cm, region.law
    lev, I_P_sel, Phibar_sel = integrals.levels, integrals.I_P, integrals.Phibar
    l_N = L[:, None] * scale_ratio(lev)[None, :]

    # HC20 §2.4, production rate (docs/model.md#production-rate): layer height limited by the
    # K-H scale H sqrt(beta~), with or without F_beta in beta~ (params.layer_beta), and the
    # formation time T_pa of params.T_pa
    h_d = nebula.particle_layer_thickness(a, St_L, sel["alpha"], law=law)
    F_beta_layer = imf.layer_F_beta(sel["F_beta"], params.layer_beta)
    beta_t = nebula.pressure_gradient_parameter(a, F_beta_layer, law=law)
    h = np.asarray(imf.production_layer_height(h_d, H, beta_t), dtype=np.float64)
    T_pa = float(imf.formation_time(nebula.large_eddy_time(a, law=law), params.T_pa))
    Mdot_goal = combos.Mdot_goal
    context = _PeakContext(lev, l_N, rho_g, h, T_pa, region, params)
    peak = _peak_outputs(I_P_sel, Phibar_sel, context)
    r_p_sel = drag.particle_radius_from_stokes(
        St_L, a, sel["F_rho"], rho_m=combos.rho_m, law=combos.drag_law, nebula_law=law
    )
    errors = None
    if sample_groups is not None:
        errors = _jackknife_errors(
            uncertainty.group_region_sums(sample_groups, grid, integrals.thresholds),
            mean_phi,
            context,
            Mdot_goal,
            peak.peak_index,
        )

    shape = combos.shape

    def scatter(values: np.ndarray, fill: float | int | bool, dtype: type) -> np.ndarray:
        tail = values.shape[1:]
        out: np.ndarray = np.full(shape + tail, fill, dtype=dtype)
        out[ok] = values
        return out

    facts = forming.forming_facts(
        peak.any_positive, peak.found, peak.Mdot / Mdot_goal, params.rate_band
    )

    def scatter_errors(name: str) -> np.ndarray | None:
        if errors is None:
            return None
        values = errors[name]
        if values.dtype.kind == "i":
            return scatter(values, -1, np.int64)
        return scatter(values, np.nan, np.float64)

    return StokesEvaluation(
        levels=lev,
        I_P=scatter(I_P_sel, np.nan, np.float64),
        Phibar=scatter(Phibar_sel, np.nan, np.float64),
        M_g=scatter(peak.M, np.nan, np.float64),
        D_km=scatter(peak.D_km, np.nan, np.float64),
        D_peak_km=scatter(peak.D_peak_km, np.nan, np.float64),
        N_peak=scatter(peak.N_peak.astype(np.int64), -1, np.int64),
        I_P_peak=scatter(peak.I_P_peak, np.nan, np.float64),
        Phibar_peak=scatter(peak.Phibar_peak, np.nan, np.float64),
        M_peak_g=scatter(peak.M_peak, np.nan, np.float64),
        Mdot_pa=scatter(peak.Mdot, np.nan, np.float64),
        Mdot_goal=Mdot_goal,
        Mdot_ratio=scatter(peak.Mdot / Mdot_goal, np.nan, np.float64),
        r_p_cm=scatter(np.broadcast_to(r_p_sel, (int(ok.sum()),)), np.nan, np.float64),
        over_mass_limit=scatter(peak.over_mass_limit, False, bool),
        in_budget=ok,
        has_forming_probability=scatter(facts.has_forming_probability, False, bool),
        has_admissible_peak=scatter(facts.has_admissible_peak, False, bool),
        rate_in_band=scatter(facts.rate_in_band, False, bool),
        N_peak_unrestricted=scatter(peak.N_any.astype(np.int64), -1, np.int64),
        D_peak_unrestricted_km=scatter(peak.D_any_km, np.nan, np.float64),
        Phibar_peak_unrestricted=scatter(peak.Phibar_any, np.nan, np.float64),
        Mdot_ratio_unrestricted=scatter(peak.Mdot_any / Mdot_goal, np.nan, np.float64),
        I_P_stderr=scatter_errors("I_P_stderr"),
        Phibar_stderr=scatter_errors("Phibar_stderr"),
        D_peak_km_stderr=scatter_errors("D_peak_km_stderr"),
        Mdot_ratio_stderr=scatter_errors("Mdot_ratio_stderr"),
        region_samples=scatter_errors("region_samples"),
        n_region_samples=scatter_errors("n_region_samples"),
        I_P_above_limit=(
            None
            if integrals.I_P_above_limit is None
            else scatter(integrals.I_P_above_limit, np.nan, np.float64)
        ),
    )


class _PeakOutputs(NamedTuple):
    """Per-level masses and diameters and the peak quantities of ``(K, L)`` level arrays."""

    M: np.ndarray  # (K, L) clump mass [g]
    D_km: np.ndarray  # (K, L) planetesimal diameter [km]
    peak_index: np.ndarray  # (K,) level index of the peak, -1 for none
    found: np.ndarray  # (K,) a peak exists
    D_peak_km: np.ndarray
    N_peak: np.ndarray
    I_P_peak: np.ndarray
    Phibar_peak: np.ndarray
    M_peak: np.ndarray
    Mdot: np.ndarray  # production rate [g/s]
    over_mass_limit: np.ndarray
    any_positive: np.ndarray  # (K,) some level has I_P > 0
    N_any: np.ndarray  # (K,) level of the unrestricted peak, -1 for none
    D_any_km: np.ndarray
    Phibar_any: np.ndarray
    Mdot_any: np.ndarray  # production rate at the unrestricted peak [g/s]


class _PeakContext(NamedTuple):
    """What turns per-level ``I_P`` and ``Phibar`` rows into masses, diameters, the peak and
    the production rate: one row per in-budget combination (replicates repeat the rows)."""

    lev: np.ndarray  # (L,) the levels N
    l_N: np.ndarray  # (K, L) clump size [cm]
    rho_g: np.ndarray  # (K,) gas density [g/cm^3]
    h: np.ndarray  # (K,) production layer height [cm]
    T_pa: float  # clump formation time [s] (params.T_pa)
    region: nebula.Region
    params: ModelParameters

    def repeated(self, times: int) -> _PeakContext:
        """The context of ``times`` stacked copies of the rows (the jackknife replicates)."""
        return self._replace(
            l_N=np.tile(self.l_N, (times, 1)),
            rho_g=np.tile(self.rho_g, times),
            h=np.tile(self.h, times),
        )


def _peak_outputs(I_P_sel: np.ndarray, Phibar_sel: np.ndarray, ctx: _PeakContext) -> _PeakOutputs:
    """Masses, diameters, the IMF peak and the production rate (docs/model.md#imf, HC20 §2.4),
    with the peak chosen by ``params.peak_rule`` (docs/thresholds.md#peak-rule) and the
    unrestricted peak beside it.

    One code path for the full sample and for every jackknife replicate (the replicates are
    passed as extra rows, with ``l_N``, ``rho_g`` and ``h`` repeated).
    """
    lev, l_N, rho_g, h, T_pa, region, params = ctx
    M_sel = imf.clump_mass(Phibar_sel, rho_g[:, None], l_N)
    D_sel = imf.planetesimal_diameter(M_sel, params.rho_s) / const.KM
    peak = imf.imf_peak(I_P_sel, Phibar_sel, phi_limit=params.phi_limit, rule=params.peak_rule)

    def at(index: np.ndarray, values: np.ndarray) -> np.ndarray:
        take = np.where(index >= 0, index, 0)[:, None]
        return np.where(index >= 0, np.take_along_axis(values, take, axis=-1)[:, 0], np.nan)

    def rate(index: np.ndarray) -> np.ndarray:
        I_peak, Phi_peak = at(index, I_P_sel), at(index, Phibar_sel)
        return np.where(
            index >= 0,
            imf.production_rate(
                region.a1_cm,
                region.a2_cm,
                h,
                rho_g,
                np.nan_to_num(I_peak),
                np.nan_to_num(Phi_peak),
                T_pa,
            ),
            0.0,
        )

    idx = np.asarray(peak.index)
    found = idx >= 0
    any_idx = np.asarray(peak.unrestricted_index)
    return _PeakOutputs(
        M=M_sel,
        D_km=D_sel,
        peak_index=idx,
        found=found,
        D_peak_km=at(idx, D_sel),
        N_peak=np.where(found, lev[np.where(found, idx, 0)], -1),
        I_P_peak=np.where(found, peak.I_P_peak, np.nan),
        Phibar_peak=np.where(found, peak.Phibar_peak, np.nan),
        M_peak=at(idx, M_sel),
        Mdot=rate(idx),
        over_mass_limit=np.asarray(peak.over_mass_limit, dtype=bool),
        any_positive=any_idx >= 0,
        N_any=np.where(any_idx >= 0, lev[np.where(any_idx >= 0, any_idx, 0)], -1),
        D_any_km=at(any_idx, D_sel),
        Phibar_any=at(any_idx, Phibar_sel),
        Mdot_any=np.where(any_idx >= 0, rate(any_idx), np.nan),
    )


def _jackknife_errors(
    sums: uncertainty.GroupRegionSums,
    mean_phi: np.ndarray,
    ctx: _PeakContext,
    Mdot_goal: float,
    peak_index: np.ndarray,
) -> dict[str, np.ndarray]:
    """Jackknife standard errors of the in-budget combinations (docs/model.md#monte-carlo).

    Per-level errors come from the leave-one-out ``I_P`` and ``Phibar``; peak errors from the
    peak each replicate finds for itself through :func:`_peak_outputs`.
    """
    I_P_loo, Phibar_loo = uncertainty.leave_one_out(sums, mean_phi)
    G, K, n_lev = I_P_loo.shape
    rep = _peak_outputs(
        I_P_loo.reshape(G * K, n_lev), Phibar_loo.reshape(G * K, n_lev), ctx.repeated(G)
    )
    region_samples = np.rint(sums.samples.sum(axis=0)).astype(np.int64)  # (K, L)
    found = peak_index >= 0
    at_peak = np.take_along_axis(region_samples, np.where(found, peak_index, 0)[:, None], -1)
    return {
        "I_P_stderr": uncertainty.jackknife_stderr(I_P_loo),
        "Phibar_stderr": uncertainty.jackknife_stderr(Phibar_loo),
        "D_peak_km_stderr": uncertainty.jackknife_stderr(rep.D_peak_km.reshape(G, K)),
        "Mdot_ratio_stderr": uncertainty.jackknife_stderr(rep.Mdot.reshape(G, K) / Mdot_goal),
        "region_samples": region_samples,
        "n_region_samples": np.where(found, at_peak[:, 0], 0).astype(np.int64),
    }
