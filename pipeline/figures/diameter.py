"""Figure ``diameter``: planetesimal diameter against clump size, the size limits (HC20 Fig. 9).

For one combination, at every level ``N`` with clump size ``l_N = 2^(-N/3) L``
(docs/model.md#levels), a clump of mass loading ``Phi`` makes a planetesimal of diameter
``D = (6 Phi rho_g l^3 / (pi rho_s))^(1/3)`` (docs/model.md#imf). Three curves bound and locate
what the cascade makes:

- the ram-pressure minimum, ``Phi = Phi_2(N)`` (docs/model.md#thresholds);
- the maximum at the mass-loading limit, ``Phi = Phi_limit``;
- the unclustered value, ``Phi = <Phi>`` (``C = 1``, docs/model.md#nebula);

over filled contours of the cascade's probability of ``C`` at each level (S summed out), mapped
onto ``D``: of all clumps (grey, ``cascade plot diameter``), or, as HC20 draws Fig. 9 (purple,
``--contours forming``, ``cascade paper``), of the clumps inside the planetesimal-forming region
``R_N`` only (:func:`forming_c_marginal`: the rotation, ram-pressure and shear conditions, bin
by bin as the region integrals decide them, so the sum over ``C`` at a level is that level's
``I_P``). The IMF peak, when given, is marked.
"""

from __future__ import annotations

import numpy as np
import xarray as xr
from matplotlib import patheffects
from matplotlib.axes import Axes
from matplotlib.figure import Figure

from pipeline.figures._common import (
    FONT_LEGEND,
    FONT_TITLE,
    coarsen,
    figure_and_axes,
    legible_log_ticks,
    log10_or_nan,
    style_axes,
)
from pipeline.figures.joint_pdf import threshold_values
from pipeline.model import imf, multipliers, nebula, thresholds
from pipeline.model.constants import KM
from pipeline.model.parameters import ModelParameters
from pipeline.store.reader import Combination, RunReader
from pipeline.store.vocabulary import LEVEL_DIM, LOG10_C_DIM, LOG10_S_DIM

GID_MIN, GID_MAX, GID_UNCLUSTERED = "D-ram-pressure-min", "D-mass-loading-max", "D-unclustered"
GID_PEAK = "D-imf-peak"
GID_CONTOURS = "D-contours"
GID_RANGES = "D-parameter-ranges"
#: Parameter-range bars at one level in this many (every level would hide the contours).
RANGE_EVERY = 3
#: The three curves whose range the bars give, and their colours (those of the curves).
CURVE_COLOURS = {"D_min_km": "#0072B2", "D_max_km": "#D55E00", "D_unclustered_km": "#009E73"}
#: ``contours=`` of :func:`diameter_scale_figure`: every clump, or only the forming ones (HC20).
CONTOURS = ("all", "forming")
CONTOUR_CMAPS = {"all": "Greys", "forming": "Purples"}
CONTOUR_LABELS = {
    "all": "log10 probability per decade of C (all clumps)",
    "forming": "log10 forming probability per decade of C",
}
#: A white outline under each curve, so it stays visible on the dark contours.
HALO = [patheffects.Stroke(linewidth=4.0, foreground="white"), patheffects.Normal()]
DECADES = 10
#: At most this many (block-summed) log10 C bins are contoured.
MAX_BINS = 400


def diameter_km(Phi: np.ndarray, rho_g: float, l_cm: np.ndarray, rho_s: float) -> np.ndarray:
    """Planetesimal diameter [km] of a clump of mass loading ``Phi`` and size ``l_cm``, of bulk
    density ``rho_s`` [g cm^-3] (the run's ``ModelParameters.rho_s``)."""
    return np.asarray(imf.planetesimal_diameter(imf.clump_mass(Phi, rho_g, l_cm), rho_s) / KM)


def clump_sizes_cm(combination: Combination, N: np.ndarray) -> np.ndarray:
    """``l_N = 2^(-N/3) L`` with ``L = H alpha^(1/2)`` at the region's distance [cm]."""
    region = combination.region
    L = float(nebula.largest_eddy_scale(region.a_cm, combination.alpha, law=region.law))
    return L * np.asarray(multipliers.scale_ratio(np.asarray(N, dtype=np.float64)))


def forming_c_marginal(
    plane: xr.DataArray, combination: Combination, N: int, *, params: ModelParameters
) -> np.ndarray:
    """Probability per log10 C bin of the clumps of level ``N`` inside the forming region
    ``R_N`` (S summed over the region): ``plane`` is ``P(log10 C, log10 S)`` of the
    combination's ``St_L`` at ``N`` (:meth:`pipeline.store.reader.RunReader.probability_plane`).

    A bin belongs to ``R_N`` when its centre does (docs/model.md#imf), each condition evaluated
    in log10 with the operand order :mod:`pipeline.model.region_integrals` uses, so the sum over
    ``C`` is the level's stored ``I_P``."""
    t = threshold_values(combination, int(N), params=params)
    P = np.asarray(plane.transpose(LOG10_C_DIM, LOG10_S_DIM).values, dtype=np.float64)
    c = np.asarray(plane[LOG10_C_DIM].values, dtype=np.float64)[:, None]
    s = np.asarray(plane[LOG10_S_DIM].values, dtype=np.float64)[None, :]
    with np.errstate(divide="ignore"):  # a zero threshold is log10 = -inf: it excludes nothing
        lm, l1, l2, ls = (np.log10(t[k]) for k in ("mean_phi", "phi1_over_S", "phi2", "s_min"))
    inside = ((lm + c) >= (l1 + s)) & ((lm + c) >= l2) & (s >= ls)
    return np.asarray(np.where(inside, P, 0.0).sum(axis=1))


def diameter_marginals(
    reader: RunReader, combination: Combination, levels: list[int]
) -> tuple[xr.DataArray, xr.DataArray]:
    """``(all, forming)``: the probability per log10 C bin at ``levels`` of every clump (S
    summed out, as :meth:`~pipeline.store.reader.RunReader.c_marginals`) and of the forming
    ones (:func:`forming_c_marginal`), dims ``(N, log10_C)``, from one pass over the planes."""
    params = reader.model_parameters
    rows_all: list[np.ndarray] = []
    rows_forming: list[np.ndarray] = []
    c = np.empty(0)
    for N, plane in zip(levels, reader.probability_planes(combination.St_L, levels), strict=True):
        c = np.asarray(plane[LOG10_C_DIM].values)
        rows_all.append(np.asarray(plane.transpose(LOG10_C_DIM, LOG10_S_DIM).values).sum(axis=1))
        rows_forming.append(forming_c_marginal(plane, combination, N, params=params))
    out_all = np.asarray(rows_all).reshape(len(levels), c.size)
    out_forming = np.asarray(rows_forming).reshape(len(levels), c.size)
    coords = {
        LEVEL_DIM: np.asarray(levels, dtype=np.int64),
        LOG10_C_DIM: c,
        "St_L": combination.St_L,
    }
    dims = (LEVEL_DIM, LOG10_C_DIM)
    return (
        xr.DataArray(out_all, dims=dims, coords=coords, name="probability"),
        xr.DataArray(out_forming, dims=dims, coords=coords, name="forming_probability"),
    )


def bounding_curves(
    combination: Combination,
    N: np.ndarray,
    *,
    params: ModelParameters,
    phi_limit: float | None = None,
) -> dict[str, np.ndarray]:
    """``l`` [km] and the three diameters [km] of the module docstring at levels ``N``, with the
    run's model parameters ``params`` (We*, threshold_location, rho_s; required, so no figure
    draws a run with another run's parameters; ``phi_limit`` defaults to
    ``params.phi_limit``)."""
    if phi_limit is None:
        phi_limit = params.phi_limit
    rho_s = params.rho_s
    c = combination
    a = c.region.a_cm
    N = np.asarray(N, dtype=np.float64)
    l_cm = clump_sizes_cm(c, N)
    rho_g = float(nebula.gas_density(a, c.F_rho, law=c.region.law))
    phi2 = thresholds.ram_pressure_threshold(
        N, c.alpha, c.F_rho, c.F_beta, a, c.f_2, params=params, law=c.region.law
    )
    mean_phi = float(nebula.mean_mass_loading(c.St_L, c.alpha, c.A_ratio))
    return {
        "l_km": l_cm / KM,
        "D_min_km": diameter_km(phi2, rho_g, l_cm, rho_s),
        "D_max_km": diameter_km(np.full(N.shape, phi_limit), rho_g, l_cm, rho_s),
        "D_unclustered_km": diameter_km(np.full(N.shape, mean_phi), rho_g, l_cm, rho_s),
    }


def curve_ranges(
    reader: RunReader, combination: Combination, N: np.ndarray
) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """``{curve: (lowest, highest)}`` [km] at levels ``N`` of each of the three curves of
    :func:`bounding_curves` over the run's parameter ranges at the combination's ``St_L`` and
    alpha (which fix the clump sizes): over the run's evaluated combinations there (inside the
    mass budget), every ``F_rho``, ``A/A_o``, ``F_beta`` and threshold variant they hold (HC20
    Fig. 9's vertical bars)."""
    params = reader.model_parameters
    table = reader.evaluated_combinations(St_L=combination.St_L, alpha=combination.alpha)
    found: dict[str, list[np.ndarray]] = {name: [] for name in CURVE_COLOURS}
    for row in table.itertuples(index=False):
        other = reader.combination(
            St_L=combination.St_L, alpha=combination.alpha, F_rho=row.F_rho,
            A_ratio=row.A_ratio, F_beta=row.F_beta, threshold=row.threshold,
        )  # fmt: skip
        curves = bounding_curves(other, N, params=params)
        for name in found:
            found[name].append(curves[name])
    if not table.shape[0]:  # nothing evaluated at this St_L, alpha: the combination's own
        curves = bounding_curves(combination, N, params=params)
        return {name: (curves[name], curves[name]) for name in CURVE_COLOURS}
    return {
        name: (np.nanmin(np.asarray(v), axis=0), np.nanmax(np.asarray(v), axis=0))
        for name, v in found.items()
    }


def _range_bars(
    ax: Axes, l_km: np.ndarray, ranges: dict[str, tuple[np.ndarray, np.ndarray]]
) -> None:
    """Vertical bars at one level in :data:`RANGE_EVERY`, one per curve in its colour, side by
    side (a few per cent apart in ``l``) so the three do not hide one another."""
    pick = np.arange(l_km.size)[::-1][::RANGE_EVERY][::-1]  # always the deepest level
    for k, (name, (lo, hi)) in enumerate(ranges.items()):
        shift = 1.0 + 0.04 * (k - 1)
        ax.vlines(
            l_km[pick] * shift, lo[pick], hi[pick], colors=CURVE_COLOURS[name], lw=1.6,
            alpha=0.8, zorder=4, gid=GID_RANGES,
            label="range over the run's F_rho, A/A_o, F_beta, thresholds" if k == 0 else "_",
        )  # fmt: skip


def diameter_scale_figure(
    marginals: xr.DataArray,
    combination: Combination,
    *,
    params: ModelParameters,
    phi_limit: float | None = None,
    peak: tuple[float, float] | None = None,
    ax: Axes | None = None,
    decades: int = DECADES,
    contours: str = "all",
    ranges: dict[str, tuple[np.ndarray, np.ndarray]] | None = None,
) -> Figure:
    """``D`` against ``l`` with the three curves and the cascade's probability contours.

    Parameters
    ----------
    marginals : probability per log10 C bin over ``(N, log10_C)`` for the combination's
        ``St_L`` (:meth:`pipeline.store.reader.RunReader.c_marginals`).
    combination : the nebula combination (``<Phi>``, ``rho_g``, ``L``, ``Phi_2``).
    phi_limit : the mass-loading limit (docs/model.md#imf); default ``params.phi_limit``.
    params : the run's model parameters (We* of Phi_2, rho_s, phi_limit).
    peak : ``(l_km, D_km)`` of the IMF peak to mark, if any.
    decades : how many decades below the maximum are contoured.
    contours : ``"all"``: ``marginals`` is every clump's probability (grey); ``"forming"``:
        it is the forming probability (``diameter_marginals``), drawn purple as HC20 Fig. 9.
    ranges : the range of each curve over the run's parameters at ``marginals``' levels in
        ascending order (``curve_ranges``), drawn as vertical bars (HC20 Fig. 9).
    """
    if contours not in CONTOURS:
        raise ValueError(f"contours must be one of {', '.join(CONTOURS)}, got {contours!r}")
    fig, ax = figure_and_axes(ax, 6.6, 5.4)
    m = marginals.transpose(LEVEL_DIM, LOG10_C_DIM)
    N = np.asarray(m[LEVEL_DIM].values, dtype=np.float64)
    order = np.argsort(N)
    N = N[order]
    P = np.asarray(m.values, dtype=np.float64)[order]
    c = np.asarray(m[LOG10_C_DIM].values, dtype=np.float64)
    n_bins = c.size
    width = float(np.mean(np.diff(c))) if c.size > 1 else 1.0
    P, c = coarsen(P, 1, c, MAX_BINS)  # block sums: probability per decade stays exact
    width *= n_bins / c.size
    if phi_limit is None:
        phi_limit = params.phi_limit
    curves = bounding_curves(combination, N, params=params, phi_limit=phi_limit)
    a = combination.region.a_cm
    rho_g = float(nebula.gas_density(a, combination.F_rho, law=combination.region.law))
    mean_phi = float(
        nebula.mean_mass_loading(combination.St_L, combination.alpha, combination.A_ratio)
    )
    l_cm = curves["l_km"] * KM
    # Curvilinear grid: x = l_N on each row, y = D of each C bin at that level.
    X = np.broadcast_to(curves["l_km"][:, None], P.shape)
    Y = diameter_km(mean_phi * 10.0 ** c[None, :], rho_g, l_cm[:, None], params.rho_s)
    Z = log10_or_nan(P / width)  # probability per decade of C
    top = np.nanmax(Z) if np.isfinite(Z).any() else np.nan
    if np.isfinite(top) and N.size > 1:
        levels = np.arange(np.floor(top - decades), np.ceil(top) + 1.0)
        Zs = np.where(levels[0] <= Z, Z, np.nan)
        cs = ax.contourf(X, Y, Zs, levels=levels, cmap=CONTOUR_CMAPS[contours], alpha=0.75)
        cs.set_gid(GID_CONTOURS)
        fig.colorbar(cs, ax=ax, label=CONTOUR_LABELS[contours])
    ax.plot(
        curves["l_km"],
        curves["D_min_km"],
        color="#0072B2",
        lw=2.0,
        path_effects=HALO,
        gid=GID_MIN,
        label=r"ram-pressure minimum ($\Phi = \Phi_2$)",
    )
    ax.plot(
        curves["l_km"],
        curves["D_max_km"],
        color="#D55E00",
        lw=2.0,
        path_effects=HALO,
        gid=GID_MAX,
        label=rf"mass-loading limit ($\Phi = {phi_limit:g}$)",
    )
    ax.plot(
        curves["l_km"],
        curves["D_unclustered_km"],
        color="#009E73",
        lw=2.0,
        ls="--",
        path_effects=HALO,
        gid=GID_UNCLUSTERED,
        label=r"unclustered ($\Phi = \langle\Phi\rangle$)",
    )
    if ranges is not None:
        _range_bars(ax, curves["l_km"], ranges)
    if peak is not None:
        ax.plot(
            [peak[0]],
            [peak[1]],
            "*",
            color="gold",
            mec="k",
            ms=14,
            gid=GID_PEAK,
            label=f"IMF peak D = {peak[1]:.3g} km",
        )
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlim(curves["l_km"].min() / 1.3, curves["l_km"].max() * 1.3)
    y_lo, y_hi = diameter_range_km(curves)
    ax.set_ylim(y_lo, y_hi)
    legible_log_ticks(ax.xaxis, *ax.get_xlim())
    legible_log_ticks(ax.yaxis, y_lo, y_hi)
    ax.set_xlabel("clump size l [km]")
    ax.set_ylabel("planetesimal diameter D [km]")
    style_axes(ax)
    ax.set_title(combination.label(), fontsize=FONT_TITLE - 1)
    fig.legend(loc="outside lower center", ncols=2, fontsize=FONT_LEGEND, frameon=False)
    return fig


def diameter_range_km(curves: dict[str, np.ndarray]) -> tuple[float, float]:
    """Vertical range [km]: from half the smallest of the three curves to twice the largest,
    clipped to 0.1 km .. 1e4 km (HC20 Fig. 9 spans about 1 to 1000 km); what forms lies
    between the blue and red curves, so nothing of interest is outside."""
    low = np.nanmin(np.concatenate([curves["D_min_km"], curves["D_unclustered_km"]]))
    high = np.nanmax(np.concatenate([curves["D_max_km"], curves["D_min_km"]]))
    return float(max(low / 2.0, 0.1)), float(min(max(high * 2.0, 10.0), 1e4))
