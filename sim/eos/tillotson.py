"""Tillotson (1962) equation of state with SWIFT's parameters (src/equation_of_state/
planetary/tillotson.h), closed form, no tables: P(rho, u) and c(rho, u) in a cold
(compressed) and a hot (expanded) branch, blended between u_iv and u_cv, floored at
P_min and c^2 = A / rho_0.  Temperature enters only through T = (u - u_cold(rho)) / C_V.

Parameters are SI (kg/m^3, Pa, J/kg, J/(kg K)); ``pack`` converts them to code units.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cache

import numpy as np

from kernels import equation_of_state as layout
from kernels.reference import eos as reference

from ..units import Units


@dataclass(frozen=True)
class TillotsonParameters:
    rho_0: float
    a: float
    b: float
    A: float
    B: float
    u_0: float
    u_iv: float
    u_cv: float
    alpha: float
    beta: float
    eta_min: float
    eta_zero: float
    P_min: float
    C_V: float


# SWIFT's values (tillotson.h: set_Til_iron ... set_Til_ice)
PARAMETERS = {
    100: TillotsonParameters(7800, 0.5, 1.5, 1.28e11, 1.05e11, 9.5e6, 2.4e6, 8.67e6, 5, 5, 0, 0, 0.01, 449),
    101: TillotsonParameters(2680, 0.5, 1.3, 1.8e10, 1.8e10, 1.6e7, 3.5e6, 1.8e7, 5, 5, 0, 0, 0.01, 790),
    102: TillotsonParameters(998, 0.7, 0.15, 2.18e9, 1.325e10, 7.0e6, 4.19e5, 2.69e6, 10, 5, 0.925, 0.875, 0.01, 4186),
    103: TillotsonParameters(2700, 0.5, 1.5, 2.67e10, 2.67e10, 4.87e8, 4.72e6, 1.82e7, 5, 5, 0, 0, 0.01, 790),
    104: TillotsonParameters(1293, 0.3, 0.1, 1.07e10, 6.5e10, 1.0e7, 7.73e5, 3.04e6, 10, 5, 0.925, 0.875, 0.0, 2093),
}


@cache
def row(p: TillotsonParameters, units: Units | None = None) -> np.ndarray:
    """The parameter slots of kernels.equation_of_state, in code units (SI when units is None)."""
    density = pressure = energy = 1.0
    if units is not None:
        density, pressure, energy = units.density_si, units.pressure_si, units.specific_energy_si
    slots = np.zeros(layout.PARAMETERS)
    slots[[layout.TIL_RHO_0, layout.TIL_A, layout.TIL_B, layout.TIL_BULK_A, layout.TIL_BULK_B]] = (
        p.rho_0 / density,
        p.a,
        p.b,
        p.A / pressure,
        p.B / pressure,
    )
    slots[[layout.TIL_U_0, layout.TIL_U_IV, layout.TIL_U_CV, layout.TIL_ALPHA, layout.TIL_BETA]] = (
        p.u_0 / energy,
        p.u_iv / energy,
        p.u_cv / energy,
        p.alpha,
        p.beta,
    )
    slots[[layout.TIL_ETA_MIN, layout.TIL_ETA_ZERO, layout.TIL_P_MIN, layout.TIL_C2_MIN, layout.TIL_A_MINUS_B]] = (
        p.eta_min,
        p.eta_zero,
        p.P_min / pressure,
        p.A / p.rho_0 / energy,
        (p.A - p.B) / pressure,
    )
    slots.setflags(write=False)
    return slots


@dataclass(frozen=True)
class Tillotson:
    """One Tillotson material; host evaluations are SI."""

    material_id: int

    @property
    def parameters(self) -> TillotsonParameters:
        return PARAMETERS[self.material_id]

    def pack(self, units: Units):
        return layout.TILLOTSON, row(self.parameters, units), np.zeros(layout.LAYOUT, np.int64), np.zeros(0)

    def pressure_sound_speed(self, density, internal_energy):
        """P [Pa] and c [m/s] at rho [kg/m^3] and u [J/kg]."""
        rho = np.atleast_1d(np.asarray(density, dtype=np.float64))
        u = np.broadcast_to(np.asarray(internal_energy, dtype=np.float64), rho.shape)
        pressure, sound_speed, _ = reference.tillotson(row(self.parameters), rho, u)
        return pressure, sound_speed

    @property
    def density_range(self) -> tuple[float, float]:
        """Densities [kg/m^3] over which the host functions below are tabulated."""
        return 1e-3 * self.parameters.rho_0, 30.0 * self.parameters.rho_0

    def cold_internal_energy(self, density) -> np.ndarray:
        """u_cold(rho) [J/kg], interpolated in a table of cold_curve (made once)."""
        log_rho, u = cold_curve(self.material_id)
        return np.interp(np.log(np.asarray(density, dtype=np.float64)), log_rho, u)

    def internal_energy(self, density, temperature) -> np.ndarray:
        """u(rho, T) = u_cold(rho) + C_V T [J/kg]."""
        return self.cold_internal_energy(density) + self.parameters.C_V * np.asarray(temperature, dtype=np.float64)

    def temperature(self, density, internal_energy) -> np.ndarray:
        """T(rho, u) = max(u - u_cold(rho), 0) / C_V [K]."""
        return np.maximum(np.asarray(internal_energy) - self.cold_internal_energy(density), 0.0) / self.parameters.C_V


@cache
def cold_curve(material_id: int, points: int = 4000, steps: int = 400):
    """(ln rho, u_cold) on points log-spaced densities over 1e-3 .. 30 rho_0: du/drho =
    P(rho, u)/rho^2 along T = 0 from u(rho_0) = 0, by the midpoint rule in steps from rho_0
    to each density (WoMa and SWIFT integrate the same equation with Euler steps)."""
    eos = Tillotson(material_id)
    rho_0 = eos.parameters.rho_0
    rho = rho_0 * np.logspace(-3, np.log10(30.0), points)
    drho = (rho - rho_0) / steps
    u = np.zeros_like(rho)
    x = np.full_like(rho, rho_0)
    for _ in range(steps):
        half = x + 0.5 * drho
        u_half = u + 0.5 * drho * eos.pressure_sound_speed(x, u)[0] / (x * x)
        u = u + drho * eos.pressure_sound_speed(half, u_half)[0] / (half * half)
        x = x + drho
    return np.log(rho), u
