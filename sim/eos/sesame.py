"""SESAME-style tabulated equations of state (SESAME, ANEOS, AQUA, CMS19, CD21): u, P, c
and s on a non-uniform grid of rho x T, read from woma's data folder and prepared as
SWIFT's sesame.h prepares them:

* u is made non-decreasing in T along each density row (from the top down, each value no
  larger than the next: some cold, dense rows decrease slightly and the search needs order);
* non-positive u, P and c are replaced by 1e-3 of the table's smallest positive value
  (SWIFT's u_tiny, P_tiny, c_tiny), so that their logarithms exist;
* then everything is stored as natural logarithms.

P(rho, u) and c(rho, u): the two density rows around rho are searched for u, and log P,
log c interpolated bilinearly in (log rho, log u) with SWIFT's rules (below a row's
lowest u, or where P falls with u, the lowest-temperature values are used).  States
outside the table are clamped to its edges (kernels/equation_of_state.py).
"""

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

HEADER_LINES = 12


@dataclass(frozen=True)
class SesameTable:
    """SI, prepared (see the module docstring): natural logs of rho [kg/m^3] (n_rho,),
    T [K] (n_T,), and u [J/kg], P [Pa], c [m/s] (n_rho, n_T); version_date as in the file."""

    log_rho: np.ndarray
    log_T: np.ndarray
    log_u: np.ndarray
    log_P: np.ndarray
    log_c: np.ndarray
    log_s: np.ndarray  # specific entropy [J/(kg K)]
    version_date: int


def read_raw(path: Path):
    """rho, T, u, P, c, s of a table file as written (SI), and its version date."""
    try:
        with open(path) as f:
            for _ in range(HEADER_LINES):
                f.readline()
            version_date = int(f.readline().split()[0])
            num_rho, num_T = (int(v) for v in f.readline().split()[:2])
            data = np.array(f.read().split(), dtype=np.float64)
        expected = num_rho + num_T + 4 * num_rho * num_T
        if data.size != expected or num_rho < 2 or num_T < 2:
            raise ValueError(f"expected {expected} values for {num_rho} x {num_T}, found {data.size}")
        if np.any(np.isnan(data)):
            raise ValueError("NaN values")
    except (OSError, ValueError, IndexError) as error:
        raise SceneError(f"SESAME-style table '{path}' cannot be read: {error}") from None
    rho, T = data[:num_rho].copy(), data[num_rho : num_rho + num_T].copy()
    # the rows of the file run over rho fastest, then T: (T, rho, 4) -> (rho, T) per quantity
    grid = data[num_rho + num_T :].reshape(num_T, num_rho, 4).transpose(1, 0, 2)
    if np.any(np.diff(rho) < 0) or np.any(np.diff(T) < 0):
        raise SceneError(f"SESAME-style table '{path}' cannot be read: its density or temperature axis is not sorted")
    return rho, T, grid[..., 0].copy(), grid[..., 1].copy(), grid[..., 2].copy(), grid[..., 3].copy(), version_date


@cache
def load(path: Path) -> SesameTable:
    rho, T, u, P, c, entropy, version_date = read_raw(path)
    for axis in (rho, T):  # a zero first density or temperature: SWIFT uses 1e-5 of the next
        if axis[0] <= 0:
            axis[0] = axis[1] * 1e-5
    for i_T in range(u.shape[1] - 1, 0, -1):  # u non-decreasing in T, from the top down
        u[:, i_T - 1] = np.minimum(u[:, i_T - 1], u[:, i_T])

    def log_positive(values):
        positive = values[values > 0]
        tiny = positive.min() * 1e-3 if positive.size else 1e-30
        return np.log(np.where(values > 0, values, tiny))

    table = SesameTable(
        np.log(rho), np.log(T), log_positive(u), log_positive(P), log_positive(c), log_positive(entropy), version_date
    )
    for name in ("log_u", "log_P", "log_c"):  # an infinite entry survives only at the top of a row
        if not np.all(np.isfinite(getattr(table, name))):
            raise SceneError(f"SESAME-style table '{path}': {name[4:]} has non-finite entries after its preparation")
    return table


@dataclass(frozen=True)
class Sesame:
    material_id: int

    @property
    def table(self) -> SesameTable:
        return load(table_path(MATERIALS[self.material_id]))

    def pack(self, units: Units | None):
        """(kind, parameters, layout, values) in code units (SI when units is None); the
        layout's offsets are relative to this material's values."""
        t = self.table
        shift = [
            np.log(getattr(units, name)) if units else 0.0
            for name in ("density_si", "specific_energy_si", "pressure_si", "speed_si")
        ]
        n_rho, n_T = t.log_u.shape
        sizes = np.zeros(layout.LAYOUT, np.int64)
        sizes[[layout.SESAME_NUM_RHO, layout.SESAME_NUM_T]] = n_rho, n_T
        sizes[[layout.SESAME_LOG_RHO, layout.SESAME_LOG_U, layout.SESAME_LOG_P, layout.SESAME_LOG_C]] = (
            0,
            n_rho,
            n_rho + n_rho * n_T,
            n_rho + 2 * n_rho * n_T,
        )
        values = np.concatenate(
            [
                t.log_rho - shift[0],
                (t.log_u - shift[1]).ravel(),
                (t.log_P - shift[2]).ravel(),
                (t.log_c - shift[3]).ravel(),
            ]
        )
        return layout.SESAME, np.zeros(layout.PARAMETERS), sizes, values

    def pressure_sound_speed(self, density, internal_energy):
        """P [Pa] and c [m/s] at rho [kg/m^3] and u [J/kg]."""
        _, _, sizes, values = self.pack(None)
        rho = np.atleast_1d(np.asarray(density, dtype=np.float64))
        u = np.broadcast_to(np.asarray(internal_energy, dtype=np.float64), rho.shape)
        pressure, sound_speed, _ = reference.sesame(sizes, values, rho, u)
        return pressure, sound_speed

    def _rho_T(self, grid, density, temperature) -> np.ndarray:
        """A (rho, T) table quantity, its log bilinear in (log rho, log T), clamped to the table."""
        t = self.table
        x = np.clip(np.log(np.asarray(density, dtype=np.float64)), t.log_rho[0], t.log_rho[-1])
        y = np.clip(np.log(np.asarray(temperature, dtype=np.float64)), t.log_T[0], t.log_T[-1])
        i = np.clip(np.searchsorted(t.log_rho, x, side="right") - 1, 0, len(t.log_rho) - 2)
        j = np.clip(np.searchsorted(t.log_T, y, side="right") - 1, 0, len(t.log_T) - 2)
        f = (x - t.log_rho[i]) / (t.log_rho[i + 1] - t.log_rho[i])
        g = (y - t.log_T[j]) / (t.log_T[j + 1] - t.log_T[j])
        return np.exp(
            (1 - f) * ((1 - g) * grid[i, j] + g * grid[i, j + 1])
            + f * ((1 - g) * grid[i + 1, j] + g * grid[i + 1, j + 1])
        )

    def internal_energy(self, density, temperature) -> np.ndarray:
        """u(rho, T) [J/kg]."""
        return self._rho_T(self.table.log_u, density, temperature)

    def entropy(self, density, temperature) -> np.ndarray:
        """s(rho, T) [J/(kg K)]."""
        return self._rho_T(self.table.log_s, density, temperature)

    def isentropic_internal_energy(self, density, entropy: float) -> np.ndarray:
        """u [J/kg] at each density on the isentrope s(rho, T) = entropy: T by bisection in
        log T (s rises with T), clamped to the table."""
        t = self.table
        rho = np.atleast_1d(np.asarray(density, dtype=np.float64))
        lo, hi = np.full(rho.shape, t.log_T[0]), np.full(rho.shape, t.log_T[-1])
        for _ in range(50):
            mid = 0.5 * (lo + hi)
            low = self.entropy(rho, np.exp(mid)) < entropy
            lo, hi = np.where(low, mid, lo), np.where(low, hi, mid)
        return self.internal_energy(rho, np.exp(0.5 * (lo + hi)))

    @property
    def density_range(self) -> tuple[float, float]:
        return float(np.exp(self.table.log_rho[0])), float(np.exp(self.table.log_rho[-1]))

    def temperature(self, density, internal_energy) -> np.ndarray:
        """T(rho, u) [K], as SWIFT's SESAME_temperature_from_internal_energy: log u searched in
        the two density rows around rho, log T interpolated in each and then in log rho."""
        t = self.table
        x = np.clip(np.log(np.atleast_1d(np.asarray(density, dtype=np.float64))), t.log_rho[0], t.log_rho[-1])
        y = np.log(np.maximum(np.broadcast_to(np.asarray(internal_energy, dtype=np.float64), x.shape), 1e-300))
        i = np.clip(np.searchsorted(t.log_rho, x, side="right") - 1, 0, len(t.log_rho) - 2)
        f = (x - t.log_rho[i]) / (t.log_rho[i + 1] - t.log_rho[i])
        log_T = []
        for row in (i, i + 1):
            y_row = np.clip(y, t.log_u[row, 0], t.log_u[row, -1])
            j = np.clip(
                np.array([np.searchsorted(t.log_u[r], v, side="right") - 1 for r, v in zip(row, y_row)]),
                0,
                len(t.log_T) - 2,
            )
            span = t.log_u[row, j + 1] - t.log_u[row, j]
            g = np.where(span > 0, (y_row - t.log_u[row, j]) / np.where(span > 0, span, 1), 1.0)
            log_T.append(t.log_T[j] + g * (t.log_T[j + 1] - t.log_T[j]))
        return np.exp((1 - f) * log_T[0] + f * log_T[1])
