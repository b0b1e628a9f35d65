"""Muscle pneumatics: valve flow, chamber volume and pressure dynamics (docs/calibration.md, "Pneumatics").

Chamber pressure (absolute, Pa) follows the polytropic energy balance::

    dp/dt = (n R T / V) (mdot_in - mdot_out) - (n p / V) dV/dt

Valve flow follows ISO 6358 with sonic conductance ``C`` (m^3/(s Pa)) and critical
pressure ratio ``b``::

    mdot = C rho0 p_up psi(p_down / p_up),
    psi(r) = 1                                  for r <= b,
    psi(r) = sqrt(1 - ((r - b) / (1 - b))^2)    for r > b.

The chamber volume follows braid geometry: a braid of fixed thread length with angle
``alpha`` has ``V ~ sin^2(alpha) cos(alpha)`` and ``cos(alpha) = (1 - eps) cos(alpha0)``,
so a muscle roughly doubles its volume by 18 % contraction. A fast-contracting muscle
therefore loses pressure: this is the arm's force-velocity limit.

All kernels are numba-compiled scalar functions.
"""

from __future__ import annotations

import math

from numba import njit

R_AIR = 287.05  # J/(kg K), specific gas constant of dry air
RHO0 = 1.185  # kg/m^3, ISO 6358 reference density (ANR, 20 C, 1 atm)
P_ATM = 1.01325e5  # Pa
P_FLOOR = 0.5e5
"""Pa absolute, the lowest chamber pressure the explicit pressure step may produce.

Venting alone stops at ``P_ATM``, but a closed valve and a fast-growing chamber volume (the
``dV/dt`` term of :func:`pressure_rate`) can carry one explicit Euler step below it; the floor keeps
the pressure positive, which the polytropic law and the mass flow need. It guards the
integration and is not physics: a chamber at half an atmosphere would mean the physics step is
too coarse for the volume change.
"""


@njit(cache=True, error_model="numpy")
def iso6358_mass_flow(conductance: float, b: float, p_up: float, p_down: float) -> float:
    """Mass flow, kg/s, through a restriction from ``p_up`` to ``p_down`` (absolute Pa).

    Air at the reference temperature; zero when ``p_down >= p_up``.
    """
    if p_up <= p_down or conductance <= 0.0:
        return 0.0
    r = p_down / p_up
    psi = 1.0
    if r > b:
        x = (r - b) / (1.0 - b)
        psi = math.sqrt(max(1.0 - x * x, 0.0))
    return conductance * RHO0 * p_up * psi


@njit(cache=True, error_model="numpy")
def volume_ratio(eps: float, cos_alpha0: float) -> float:
    """``V(eps) / V(0)`` from braid geometry (see module docstring), 1."""
    c = (1.0 - eps) * cos_alpha0
    return (1.0 - c * c) * c / ((1.0 - cos_alpha0 * cos_alpha0) * cos_alpha0)


@njit(cache=True, error_model="numpy")
def volume_ratio_slope(eps: float, cos_alpha0: float) -> float:
    """``d(V/V0)/d eps``, 1 per unit contraction."""
    c = (1.0 - eps) * cos_alpha0
    return -(1.0 - 3.0 * c * c) / (1.0 - cos_alpha0 * cos_alpha0)


@njit(cache=True, error_model="numpy")
def pressure_rate(
    p: float, volume: float, dvolume_dt: float, mdot_net: float, n: float, temp: float
) -> float:
    """``dp/dt``, Pa/s, of a chamber at absolute pressure ``p`` (Pa) and volume (m^3)."""
    return (n * R_AIR * temp * mdot_net - n * p * dvolume_dt) / volume
