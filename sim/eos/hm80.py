"""Hubbard & MacFarlane (1980) equations of state (H-He atmosphere, ice, rock): log P on a
uniform grid of log rho x log u, bilinear, as SWIFT's hm80.h; the sound speed from a
constant bulk modulus (ice, rock) or, for the gas, sqrt(gamma P / rho) with gamma = 5/3
(SWIFT's hydro_gamma) floored at the pressure P_c_min.  Tables from woma's data folder."""

from __future__ import annotations

from dataclasses import dataclass
from functools import cache
from pathlib import Path

import numpy as np

from kernels import equation_of_state as layout
from kernels.reference import eos as reference

from ..units import Units
from ..vocabulary import SceneError
from .materials import MATERIALS
from .woma_data import table_path

# SWIFT's set_HM80_*: (bulk modulus [Pa], pressure of the sound-speed floor [Pa]); 0: the gas formula
SOUND_SPEED = {200: (0.0, 1e3), 201: (2.0e9, 0.0), 202: (3.49e10, 0.0)}
GAMMA = 5.0 / 3.0
ZERO_PRESSURE = 1e-10  # Pa: what woma puts in place of the tables' zeros before taking logs


@dataclass(frozen=True)
class HM80Table:
    """SI: natural logs of rho [kg/m^3], u [J/kg] on uniform axes, and of P [Pa] and T [K]
    (n_rho, n_u)."""

    log_rho_min: float
    log_rho_step: float
    log_u_min: float
    log_u_step: float
    log_P: np.ndarray
    log_T: np.ndarray


@cache
def load(path: Path) -> HM80Table:
    """Read a table file: 12 header lines, the version date, the axes line, then P and T
    (num_rho x num_u each)."""
    try:
        with open(path) as f:
            for _ in range(12):
                f.readline()
            log_rho_min, log_rho_max, num_rho, log_u_min, log_u_max, num_u = (float(v) for v in f.readline().split())
            data = np.array(f.read().split(), dtype=np.float64)
        num_rho, num_u = int(num_rho), int(num_u)
        if data.size != 2 * num_rho * num_u or num_rho < 2 or num_u < 2:
            raise ValueError(f"expected {2 * num_rho * num_u} table values, found {data.size}")
        pressure = data[: num_rho * num_u].reshape(num_rho, num_u)
        temperature = data[num_rho * num_u :].reshape(num_rho, num_u)
        if not np.all(np.isfinite(data)):
            raise ValueError("non-finite values")
    except (OSError, ValueError) as error:
        raise SceneError(f"HM80 table '{path}' cannot be read: {error}") from None
    return HM80Table(
        log_rho_min,
        (log_rho_max - log_rho_min) / (num_rho - 1),
        log_u_min,
        (log_u_max - log_u_min) / (num_u - 1),
        np.log(np.where(pressure > 0, pressure, ZERO_PRESSURE)),
        np.log(np.where(temperature > 0, temperature, ZERO_PRESSURE)),
    )


@dataclass(frozen=True)
class HM80:
    material_id: int

    @property
    def table(self) -> HM80Table:
        return load(table_path(MATERIALS[self.material_id]))

    def pack(self, units: Units | None):
        """(kind, parameters, layout, values) in code units (SI when units is None)."""
        t = self.table
        log_density = np.log(units.density_si) if units else 0.0
        log_energy = np.log(units.specific_energy_si) if units else 0.0
        log_pressure = np.log(units.pressure_si) if units else 0.0
        pressure_unit = units.pressure_si if units else 1.0
        bulk, p_c_min = SOUND_SPEED[self.material_id]
        slots = np.zeros(layout.PARAMETERS)
        slots[[layout.HM80_LOG_RHO_MIN, layout.HM80_LOG_RHO_STEP, layout.HM80_LOG_U_MIN, layout.HM80_LOG_U_STEP]] = (
            t.log_rho_min - log_density,
            t.log_rho_step,
            t.log_u_min - log_energy,
            t.log_u_step,
        )
        slots[[layout.HM80_BULK_MODULUS, layout.HM80_P_C_MIN, layout.HM80_GAMMA]] = (
            bulk / pressure_unit,
            p_c_min / pressure_unit,
            GAMMA,
        )
        sizes = np.zeros(layout.LAYOUT, np.int64)
        sizes[[layout.HM80_NUM_RHO, layout.HM80_NUM_U, layout.HM80_LOG_P]] = (*t.log_P.shape, 0)
        return layout.HM80, slots, sizes, (t.log_P - log_pressure).ravel()

    def pressure_sound_speed(self, density, internal_energy):
        """P [Pa] and c [m/s] at rho [kg/m^3] and u [J/kg]."""
        _, slots, sizes, values = self.pack(None)
        rho = np.atleast_1d(np.asarray(density, dtype=np.float64))
        u = np.broadcast_to(np.asarray(internal_energy, dtype=np.float64), rho.shape)
        pressure, sound_speed, _ = reference.hm80(slots, sizes, values, rho, u)
        return pressure, sound_speed

    @property
    def density_range(self) -> tuple[float, float]:
        t = self.table
        return np.exp(t.log_rho_min), np.exp(t.log_rho_min + (t.log_P.shape[0] - 1) * t.log_rho_step)

    def temperature(self, density, internal_energy) -> np.ndarray:
        """T(rho, u) [K]: log T bilinear in (log rho, log u) on the table's grid, clamped to it."""
        t = self.table
        n_rho, n_u = t.log_T.shape
        x = np.clip((np.log(np.asarray(density, dtype=np.float64)) - t.log_rho_min) / t.log_rho_step, 0, n_rho - 1)
        y = np.clip(
            (np.log(np.maximum(np.asarray(internal_energy, dtype=np.float64), 1e-300)) - t.log_u_min) / t.log_u_step,
            0,
            n_u - 1,
        )
        i, j = np.minimum(x.astype(np.int64), n_rho - 2), np.minimum(y.astype(np.int64), n_u - 2)
        f, g = x - i, y - j
        lt = t.log_T
        return np.exp(
            (1 - f) * ((1 - g) * lt[i, j] + g * lt[i, j + 1]) + f * ((1 - g) * lt[i + 1, j] + g * lt[i + 1, j + 1])
        )

    def internal_energy(self, density, temperature) -> np.ndarray:
        """u(rho, T) [J/kg], inverting temperature() in log u by bisection (T rises with u)."""
        t = self.table
        rho = np.atleast_1d(np.asarray(density, dtype=np.float64))
        target = np.broadcast_to(np.asarray(temperature, dtype=np.float64), rho.shape)
        lo = np.full(rho.shape, t.log_u_min)
        hi = np.full(rho.shape, t.log_u_min + (t.log_T.shape[1] - 1) * t.log_u_step)
        for _ in range(60):
            mid = 0.5 * (lo + hi)
            low = self.temperature(rho, np.exp(mid)) < target
            lo, hi = np.where(low, mid, lo), np.where(low, hi, mid)
        return np.exp(0.5 * (lo + hi))
