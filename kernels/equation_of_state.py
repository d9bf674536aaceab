"""How a run's materials reach a backend's equation-of-state stage: one packed table that a
single kernel reads for every particle, each particle taking the row of its own material.

The simulator (``sim/eos/``) fills a :class:`MaterialTable` in code units; every backend
evaluates it the same way (the reference backend's numpy is the definition), so taichi,
warp and reference agree to rounding.  Families and their parameter slots:

    IDEAL_GAS    P = (gamma - 1) rho u, c = sqrt(gamma P / rho)
    POLYTROPE    P = K rho^(1 + 1/n), u = n K rho^(1/n) (barotropic: u is set, not evolved)
    TILLOTSON    Tillotson (1962) as SWIFT evaluates it, with its floors P >= P_min and
                 c^2 >= A / rho_0; written so that nothing cancels or overflows at low density:
                 A mu + B mu^2 = mu ((A - B) + B eta), (w - 1)/w^2 = (1 - 1/w)/w,
                 1/(w eta)^2 ... = 1/(w (u/u_0 + eta^2)), and the expanded correction taken as 0
                 where exp(-alpha nu^2) underflows (A - B is a parameter: exact when A = B)
    HM80         log P bilinear on a uniform (log rho, log u) grid; c from a bulk modulus,
                 or sqrt(gamma P / rho) floored at the pressure P_c_min
    SESAME       SESAME-style (rho, T) tables (SESAME, ANEOS, ...): log u searched in the
                 two density rows around rho, log P and log c bilinear, SWIFT's rules

Outside a table (rho beyond the density axis, u beyond a density row's range) the state
is clamped to the table's edge; each use of a floor or a clamp is counted, per particle and
evaluation, in the COUNTS the stage returns.  A table's values (natural logarithms of
code-unit densities, energies, pressures and sound speeds) lie in ``values``; ``layout``
gives their offsets.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

IDEAL_GAS, POLYTROPE, TILLOTSON, HM80, SESAME = range(5)
FAMILY_NAMES = ("ideal_gas", "polytrope", "tillotson", "hm80", "sesame")

PARAMETERS = 16  # float slots per material (code units)
LAYOUT = 6  # integer slots per material (table sizes and offsets into values)
MAX_MATERIAL_ID = 999  # ids index a lookup of MAX_MATERIAL_ID + 1 rows

# parameter slots
GAMMA = 0  # IDEAL_GAS
POLYTROPE_K, POLYTROPE_N = 0, 1
(
    TIL_RHO_0,
    TIL_A,
    TIL_B,
    TIL_BULK_A,
    TIL_BULK_B,
    TIL_U_0,
    TIL_U_IV,
    TIL_U_CV,
    TIL_ALPHA,
    TIL_BETA,
    TIL_ETA_MIN,
    TIL_ETA_ZERO,
    TIL_P_MIN,
    TIL_C2_MIN,
    TIL_A_MINUS_B,
) = range(15)
HM80_LOG_RHO_MIN, HM80_LOG_RHO_STEP, HM80_LOG_U_MIN, HM80_LOG_U_STEP, HM80_BULK_MODULUS, HM80_P_C_MIN, HM80_GAMMA = (
    range(7)
)
# layout slots
HM80_NUM_RHO, HM80_NUM_U, HM80_LOG_P = range(3)
SESAME_NUM_RHO, SESAME_NUM_T, SESAME_LOG_RHO, SESAME_LOG_U, SESAME_LOG_P, SESAME_LOG_C = range(6)

# what the stage counts (particles, summed over the evaluation)
COUNTS = ("density_floor", "below_table", "above_table", "pressure_floor", "sound_speed_floor")
DENSITY_FLOOR, BELOW_TABLE, ABOVE_TABLE, PRESSURE_FLOOR, SOUND_SPEED_FLOOR = range(len(COUNTS))


@dataclass(frozen=True)
class MaterialTable:
    """Every material of a run, packed.  ids: SWIFT material ids; kinds: the family of each;
    parameters: (materials, PARAMETERS) float64; layout: (materials, LAYOUT) int64 (table
    sizes, offsets into values); values: every table's logarithms, float64."""

    ids: np.ndarray
    kinds: np.ndarray
    parameters: np.ndarray
    layout: np.ndarray
    values: np.ndarray

    def __post_init__(self):
        m = len(self.ids)
        if self.kinds.shape != (m,) or self.parameters.shape != (m, PARAMETERS) or self.layout.shape != (m, LAYOUT):
            raise ValueError("MaterialTable arrays disagree on the number of materials")
        if m and (self.ids.min() < 0 or self.ids.max() > MAX_MATERIAL_ID):
            raise ValueError(f"material ids must lie in [0, {MAX_MATERIAL_ID}]")

    @property
    def barotropic(self) -> bool:
        """True when a material's u follows from rho (then u is not evolved)."""
        return bool(np.any(self.kinds == POLYTROPE))

    def rows(self) -> np.ndarray:
        """Lookup from material id to its row (-1 for ids not in the table)."""
        rows = np.full(MAX_MATERIAL_ID + 1, -1, dtype=np.int32)
        rows[self.ids] = np.arange(len(self.ids), dtype=np.int32)
        return rows

    def missing(self, material_id: np.ndarray) -> np.ndarray:
        """The ids in material_id that have no row."""
        present = np.unique(material_id)
        outside = (present < 0) | (present > MAX_MATERIAL_ID)
        known = np.zeros(len(present), dtype=bool)
        known[~outside] = self.rows()[present[~outside]] >= 0
        return present[~known]
