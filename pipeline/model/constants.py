"""Physical constants in CGS units (docs/model.md#constants) and the defaults of the model
parameters.

This is the only place constants are defined; every other module imports them from here. The
values a sweep can change (the ``[model]`` table: Gamma, the multiplier widths and scales, We*,
the mass-loading limit, rho_s, the Phi_1 prefactor) are only the defaults of
:class:`pipeline.model.parameters.ModelParameters`; model functions read them from the
parameters object they are given, never from here.
"""

from __future__ import annotations

G = 6.674e-8  # gravitational constant [cm^3 g^-1 s^-2]
M_SUN = 1.989e33  # solar mass [g]
AU = 1.496e13  # astronomical unit [cm]
K_B = 1.381e-16  # Boltzmann constant [erg K^-1]
M_H2 = 3.35e-24  # mean molecular mass of the gas, HC20 §2.3.1 [g]
GAMMA_ADIABATIC = 1.4  # adiabatic index [-]
M_EARTH = 5.972e27  # Earth mass [g]
YEAR = 3.156e7  # year [s]
KM = 1.0e5  # kilometre [cm]

# Nebula model (docs/model.md#nebula)
A_O = 0.01  # reference solids-to-gas mass ratio A_o [-]
SIGMA_O = 1700.0  # gas surface density at a_o for F_rho = 1 [g cm^-2]
T_O = 300.0  # temperature at a_o [K]
A_REF_AU = 1.0  # reference distance a_o [AU]
P_SIGMA = 1.5  # surface density power-law index p [-]
Q_TEMPERATURE = 0.5  # temperature power-law index q [-]
T_NEB = 2.0e6 * YEAR  # nebula lifetime T_neb [s] (docs/model.md#mass-budget)

# Cascade (docs/model.md#multipliers); defaults of ModelParameters
GAMMA_CORRELATION = 0.3  # probability the larger C share also gets the larger S share [-]
BETA1_C = 11.0  # beta_min of the concentration multiplier at l_1, HC20 §2.1.1, beta_min(l) [-]
BETA1_S = 22.65  # beta of the enstrophy multiplier at l_1, HC20 §2.1.2, beta_S(l) [-]
BETA2 = 3.0  # beta of both multipliers at l_2 and below, HC20 §2.1.1–2.1.2 [-]
L1_OVER_L = 0.5  # l_1 / L [-]
L2_OVER_L = 1.0 / 16.0  # l_2 / L [-]

# Planetesimals (docs/model.md#thresholds, #imf, #drag); RHO_PLANETESIMAL, PHI_LIMIT, WEBER_CRITICAL
# and PHI1_FACTOR are defaults of ModelParameters
RHO_PLANETESIMAL = 2.0  # planetesimal bulk density rho_s [g cm^-3]
RHO_PARTICLE = 3.0  # default particle material density rho_m [g cm^-3]
SIGMA_H2 = 2.0e-15  # H2 collision cross-section [cm^2]
PHI_LIMIT = 100.0  # mass-loading limit for trusted IMF peaks [-]
WEBER_CRITICAL = 1.0  # critical Weber number We* in Phi_2 [-]
PHI1_FACTOR = 1.0  # prefactor of Phi_1 relative to docs/model.md#thresholds as printed [-]
# The plausible band of Mdot_pa / Mdot_goal (docs/thresholds.md#forming): two decades either side
# of the goal, the band HC20's Figs. 4-8 shade; defaults of ModelParameters.
RATE_BAND_MIN = 1e-2
RATE_BAND_MAX = 1e2
