"""Names of the figure kinds and their selectors (light: imports nothing, for the CLI's help)."""

from __future__ import annotations

#: kind name -> (HC20 figure, what it shows), in HC20's order of figures (Fig. 1, the cartoon of
#: the multipliers, has no kind).
KINDS: dict[str, tuple[str, str]] = {
    "joint-pdf": ("Fig. 2a", "joint PDF of Phi and S with the thresholds"),
    "imf": ("Fig. 2b", "IMF: I_P against D over levels"),
    "peaks": ("Figs. 3-8", "Mdot_pa/Mdot_goal against D_peak for the whole sweep"),
    "diameter": ("Fig. 9", "planetesimal diameter against clump size (size limits)"),
    "concentration": ("Fig. 10", "F_p(>C) against C (no run needed)"),
    "settling": ("Fig. 11", "H/h_d against particle radius (no run needed)"),
    "radial": ("no figure", "IMF peak and formation time against distance (a radial run)"),
}
#: Kinds are named only: numbers 1-6 would read as HC20's figure numbers, which they are not.
KIND_NUMBERS: dict[str, str] = {}
NEEDS_RUN = ("joint-pdf", "imf", "peaks", "diameter", "radial")
#: Kinds that only a run with a ``radial`` group can draw (the report draws them only then).
RADIAL_KINDS = ("radial",)

#: Selector -> command-line option.
OPTIONS = {
    "St_L": "--St-L",
    "alpha": "--alpha",
    "F_rho": "--F-rho",
    "A_ratio": "--A-ratio",
    "F_beta": "--F-beta",
    "threshold": "--threshold",
    "level": "--level",
    "panels": "--panels",
    "ell_km": "--ell-km",
    "region": "--region",
    "frame": "--frame",
    "sizes": "--sizes",
    "alpha_labels": "--alpha-labels",
    "forming_panels": "--forming-panels",
    "max_radius_cm": "--max-radius-cm",
    "contours": "--contours",
    "ranges": "--ranges",
}
_COMBINATION = ("St_L", "alpha", "F_rho", "A_ratio", "F_beta", "threshold")
SELECTORS: dict[str, tuple[str, ...]] = {
    "joint-pdf": (*_COMBINATION, "level"),
    "imf": _COMBINATION,
    "peaks": (
        *_COMBINATION,
        "panels",
        "frame",
        "sizes",
        "alpha_labels",
        "forming_panels",
        "max_radius_cm",
    ),
    "concentration": ("St_L", "alpha", "ell_km", "region"),
    "settling": ("alpha", "F_rho", "region"),
    "diameter": (*_COMBINATION, "contours", "ranges"),
    "radial": ("threshold",),
}
#: Selectors that take several values (comma-separated on the command line).
MULTI_VALUED = {"concentration": ("St_L", "alpha", "ell_km"), "settling": ("alpha",)}
