"""The cascade model's own parameters as one frozen, validated object (docs/model.md#constants).

HC20 bracket several of their inputs as uncertain: the anticorrelation ``Gamma`` (§2.1.3), the
multiplier widths ``beta_1``, ``beta_2``, ``beta_S1`` and the scales ``l_1``, ``l_2`` at which
they are anchored (HC20 §2.1.1–2.1.2), the critical Weber number ``We*`` of the ram-pressure
threshold (§2.3.3, "somewhere between 1 and 10"; they use 1), the mass-loading limit
``Phi_limit`` of the IMF peak (§2.4), the planetesimal density ``rho_s`` and a prefactor of the
rotation threshold
``Phi_1``. :class:`ModelParameters` holds all of them; every function of ``pipeline.model`` that
uses one takes the object as an argument (default :data:`DEFAULT_PARAMETERS`),
so no function reads a module-level model constant that a sweep can change, and the physics stays
testable with plain arrays. The defaults are those of docs/model.md (#multipliers,
#anticorrelation, #thresholds, #imf).

``phi1_factor`` multiplies ``Phi_1`` as printed in docs/model.md#thresholds (``Phi_1 = f_1
2^(4N/9) K_0 S (a/a_o)^(p-3/2)``), so its default is 1: the formula as printed, which reproduces
the check values given there. It is independent of a threshold variant's ``f_1`` (swept within
one run); the two multiply.

Two choices of the evaluation are names, not numbers (docs/thresholds.md):
``threshold_location`` (``"local"``: ``K_0``, ``beta~`` and ``H`` of the thresholds at the region's
evaluation distance; ``"reference"``: at ``a_o = 1 AU`` with the location factors as printed) and
``peak_rule`` (``"levels"``: the IMF peak among the levels with ``Phibar <= phi_limit``;
``"peak"``: the global peak, kept only when its ``Phibar <= phi_limit``). Two more choices are
readings of HC20 §2.4's production rate (docs/model.md#production-rate): ``T_pa``, the time in
which a level's clumps become planetesimals (``"inverse_omega"``: ``tau_L = 1/Omega``, the time
``St_L`` is defined with; ``"orbit"``: one orbit, ``2 pi/Omega``, HC20's "close to the orbit
period"), and ``layer_beta``, the ``beta~`` of the producing layer ``h = min(h_d, H sqrt(beta~))``
(``"F_beta"``: the combination's ``F_beta (H/a)^2``; ``"unscaled"``: ``(H/a)^2``, the headwind
factor left out of the layer). ``rate_band_min`` and
``rate_band_max`` bound the plausible production rate ``Mdot_pa / Mdot_goal`` of a combination
that counts as forming planetesimals (:mod:`pipeline.model.forming`).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, fields
from typing import Any

from pipeline.model import constants as const

__all__ = [
    "CHOICE_PARAMETERS",
    "DEFAULT_PARAMETERS",
    "IDENTITY_WHEN_SET",
    "NUMERIC_PARAMETERS",
    "PARAMETER_DOCS",
    "PARAMETER_NAMES",
    "ModelParameterError",
    "ModelParameters",
]


#: The named choices of the evaluation (docs/thresholds.md): parameter -> allowed values, the
#: default first.
CHOICE_PARAMETERS: dict[str, tuple[str, ...]] = {
    "threshold_location": ("local", "reference"),
    "peak_rule": ("levels", "peak"),
    "T_pa": ("inverse_omega", "orbit"),
    "layer_beta": ("F_beta", "unscaled"),
}

#: ``[model]`` keys added after the shipped sweeps' identities were fixed: the canonical form
#: writes each only when it differs from its default, so a non-default ``[model]`` table that
#: leaves them out (the shipped ``sweeps/sensitivity/``) keeps its hash
#: (:meth:`pipeline.sweep.spec.SweepSpec.canonical_toml`).
IDENTITY_WHEN_SET: tuple[str, ...] = ("T_pa", "layer_beta")


class ModelParameterError(ValueError):
    """A model parameter is invalid; ``key`` names the field, ``reason`` says why."""

    def __init__(self, key: str, reason: str) -> None:
        super().__init__(key, reason)
        self.key = key
        self.reason = reason

    def __str__(self) -> str:
        return f"{self.key}: {self.reason}"


@dataclass(frozen=True, slots=True)
class ModelParameters:
    """Parameters of the cascade model itself (not of the nebula).

    gamma : probability that the child with the larger C share also gets the larger S share
        (docs/model.md#anticorrelation, HC20 §2.1.3) [-], in [0, 1].
    beta_1, beta_2 : ``beta_min`` of the concentration multiplier at ``l_1`` and at ``l_2`` (and
        below), docs/model.md#multipliers (HC20 §2.1.1) [-]. ``beta_2`` is also the enstrophy
        multiplier's value at ``l_2`` and below (HC20 §2.1.2; both are 3 in HC20).
    ell_1, ell_2 : the scales ``l_1``, ``l_2`` of the piecewise power law, in units of the
        largest eddy ``L`` [-], ``0 < ell_2 < ell_1 <= 1``.
    beta_S1 : ``beta_S`` at ``l_1`` (docs/model.md#multipliers, HC20 §2.1.2, beta_S(l)) [-].
    We_star : critical Weber number of the ram-pressure threshold ``Phi_2``
        (docs/model.md#thresholds, HC20 §2.3.3) [-].
    phi_limit : mass-loading limit of a trusted IMF peak (docs/model.md#imf) [-].
    rho_s : planetesimal bulk density (docs/model.md#imf) [g cm^-3].
    phi1_factor : prefactor of the rotation threshold ``Phi_1`` relative to the formula as
        printed in docs/model.md#thresholds [-] (module docstring).
    threshold_location : where the thresholds' nebula quantities are taken, ``"local"`` or
        ``"reference"`` (docs/thresholds.md#threshold-location).
    peak_rule : how the mass-loading limit selects the IMF peak, ``"levels"`` or ``"peak"``
        (docs/thresholds.md#peak-rule).
    rate_band_min, rate_band_max : the plausible band of ``Mdot_pa / Mdot_goal`` of a forming
        combination [-] (docs/thresholds.md#forming), ``0 < min < max``.
    T_pa : the clump formation time of the production rate, ``"inverse_omega"`` (``1/Omega``)
        or ``"orbit"`` (``2 pi/Omega``) (docs/model.md#formation-time).
    layer_beta : whether ``beta~`` in the producing-layer thickness carries ``F_beta``,
        ``"F_beta"`` or ``"unscaled"`` (docs/model.md#layer-thickness).
    """

    gamma: float = const.GAMMA_CORRELATION
    beta_1: float = const.BETA1_C
    beta_2: float = const.BETA2
    ell_1: float = const.L1_OVER_L
    ell_2: float = const.L2_OVER_L
    beta_S1: float = const.BETA1_S
    We_star: float = const.WEBER_CRITICAL
    phi_limit: float = const.PHI_LIMIT
    rho_s: float = const.RHO_PLANETESIMAL
    phi1_factor: float = const.PHI1_FACTOR
    threshold_location: str = CHOICE_PARAMETERS["threshold_location"][0]
    peak_rule: str = CHOICE_PARAMETERS["peak_rule"][0]
    rate_band_min: float = const.RATE_BAND_MIN
    rate_band_max: float = const.RATE_BAND_MAX
    T_pa: str = CHOICE_PARAMETERS["T_pa"][0]
    layer_beta: str = CHOICE_PARAMETERS["layer_beta"][0]

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            if f.name in CHOICE_PARAMETERS:
                choices = CHOICE_PARAMETERS[f.name]
                if not isinstance(value, str) or value not in choices:
                    raise ModelParameterError(
                        f.name, f"must be one of {', '.join(map(repr, choices))}, got {value!r}"
                    )
                continue
            if isinstance(value, bool) or not isinstance(value, int | float):
                raise ModelParameterError(
                    f.name, f"must be a number, got {type(value).__name__} {value!r}"
                )
            if not math.isfinite(value):
                raise ModelParameterError(f.name, f"must be finite, got {value!r}")
            # Store floats: the canonical spec and the provenance render them with repr.
            object.__setattr__(self, f.name, float(value) + 0.0)
        for name in (
            "beta_1",
            "beta_2",
            "beta_S1",
            "We_star",
            "phi_limit",
            "rho_s",
            "phi1_factor",
            "rate_band_min",
        ):
            _check_positive(name, getattr(self, name))
        if not self.rate_band_max > self.rate_band_min:
            raise ModelParameterError(
                "rate_band_max",
                f"must be > rate_band_min = {self.rate_band_min!r}, got {self.rate_band_max!r}",
            )
        if not 0.0 <= self.gamma <= 1.0:
            raise ModelParameterError("gamma", f"must be in [0, 1], got {self.gamma!r}")
        if not 0.0 < self.ell_1 <= 1.0:
            raise ModelParameterError(
                "ell_1", f"must be in (0, 1] (units of L), got {self.ell_1!r}"
            )
        if not 0.0 < self.ell_2 < self.ell_1:
            raise ModelParameterError(
                "ell_2", f"must be in (0, ell_1 = {self.ell_1!r}) (units of L), got {self.ell_2!r}"
            )

    @property
    def rate_band(self) -> tuple[float, float]:
        """``(rate_band_min, rate_band_max)``: the plausible band of ``Mdot_pa / Mdot_goal``."""
        return (self.rate_band_min, self.rate_band_max)

    def as_dict(self) -> dict[str, float | str]:
        """``{name: value}`` in field order (the ``[model]`` keys of a sweep spec)."""
        return asdict(self)

    def differences(self, other: ModelParameters) -> tuple[str, ...]:
        """Names of the fields whose values differ from ``other``'s, in field order."""
        return tuple(
            f.name for f in fields(self) if getattr(self, f.name) != getattr(other, f.name)
        )

    @classmethod
    def from_mapping(cls, values: dict[str, Any]) -> ModelParameters:
        """Defaults updated by ``values``; an unknown key raises :class:`ModelParameterError`."""
        for key in values:
            if key not in PARAMETER_NAMES:
                raise ModelParameterError(
                    key, f"unknown model parameter (allowed: {', '.join(PARAMETER_NAMES)})"
                )
        return cls(**values)


def _check_positive(name: str, value: float) -> None:
    if not value > 0.0:
        raise ModelParameterError(name, f"must be > 0, got {value!r}")


PARAMETER_NAMES: tuple[str, ...] = tuple(f.name for f in fields(ModelParameters))
#: The ``[model]`` keys whose values are numbers (all but :data:`CHOICE_PARAMETERS`).
NUMERIC_PARAMETERS: tuple[str, ...] = tuple(
    k for k in PARAMETER_NAMES if k not in CHOICE_PARAMETERS
)
#: The parameters the cascade engines use (the multipliers and their anticorrelation); the
#: others (We_star, phi_limit, rho_s, phi1_factor, threshold_location, peak_rule, the rate
#: band, T_pa, layer_beta) enter only the evaluation, so runs that differ
#: only in those have the same cube (:attr:`pipeline.sweep.spec.SweepSpec.cube_identity`).
CASCADE_PARAMETERS: tuple[str, ...] = ("gamma", "beta_1", "beta_2", "ell_1", "ell_2", "beta_S1")
"""The ``[model]`` keys, in canonical order."""

DEFAULT_PARAMETERS = ModelParameters()
"""The documented defaults; what every model function uses unless given other parameters."""

#: name -> (units, long name) for stored attributes and coordinates.
PARAMETER_DOCS: dict[str, tuple[str, str]] = {
    "gamma": ("1", "anticorrelation Gamma of the C and S multipliers"),
    "beta_1": ("1", "beta_min of the concentration multiplier at l_1"),
    "beta_2": ("1", "beta of both multipliers at l_2 and below"),
    "ell_1": ("1", "scale l_1 of the multiplier power law, in units of L"),
    "ell_2": ("1", "scale l_2 of the multiplier power law, in units of L"),
    "beta_S1": ("1", "beta of the enstrophy multiplier at l_1"),
    "We_star": ("1", "critical Weber number We* of the ram-pressure threshold"),
    "phi_limit": ("1", "mass-loading limit of a trusted IMF peak"),
    "rho_s": ("g cm-3", "planetesimal bulk density"),
    "phi1_factor": ("1", "prefactor of the rotation threshold Phi_1"),
    "threshold_location": ("", "where the thresholds' nebula quantities are evaluated"),
    "peak_rule": ("", "how the mass-loading limit selects the IMF peak"),
    "rate_band_min": ("1", "lower end of the plausible Mdot_pa / Mdot_goal band"),
    "rate_band_max": ("1", "upper end of the plausible Mdot_pa / Mdot_goal band"),
    "T_pa": ("", "clump formation time of the production rate: 1/Omega or one orbit"),
    "layer_beta": ("", "whether beta~ of the producing-layer thickness carries F_beta"),
}
