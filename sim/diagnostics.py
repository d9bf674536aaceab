"""Conservation diagnostics, computed on the host in float64 from the particle arrays."""

from __future__ import annotations

import numpy as np

STATISTICS_COLUMNS = (
    "step",
    "time",
    "dt",
    "E_kin",
    "E_int",
    "E_pot",
    "E_tot",
    "p_x",
    "p_y",
    "p_z",
    "L_x",
    "L_y",
    "L_z",
    "wall_s",
)
DIAGNOSTIC_ARRAYS = ("position", "velocity", "mass", "internal_energy", "potential")


def conserved_quantities(arrays: dict[str, np.ndarray], *, gravity: bool, linear_force: float) -> dict[str, float]:
    """Kinetic, internal, potential (self-gravity plus the linear external force) and total
    energy, linear momentum p = sum m v and angular momentum L = sum m x cross v."""
    x = arrays["position"].astype(np.float64)
    v = arrays["velocity"].astype(np.float64)
    m = arrays["mass"].astype(np.float64)
    e_kin = 0.5 * float(np.sum(m * np.sum(v * v, axis=1)))
    e_int = float(np.sum(m * arrays["internal_energy"].astype(np.float64)))
    e_pot = 0.5 * float(np.sum(m * arrays["potential"].astype(np.float64))) if gravity else 0.0
    if linear_force:
        e_pot += 0.5 * linear_force * float(np.sum(m * np.sum(x * x, axis=1)))
    p = np.sum(m[:, None] * v, axis=0)
    L = np.sum(m[:, None] * np.cross(x, v), axis=0)
    return {
        "E_kin": e_kin, "E_int": e_int, "E_pot": e_pot, "E_tot": e_kin + e_int + e_pot,
        "p_x": float(p[0]), "p_y": float(p[1]), "p_z": float(p[2]),
        "L_x": float(L[0]), "L_y": float(L[1]), "L_z": float(L[2]),
    }  # fmt: skip


def momentum_scale(arrays: dict[str, np.ndarray]) -> float:
    """sum m |v|: the scale against which momentum errors are judged."""
    return float(
        np.sum(arrays["mass"].astype(np.float64) * np.linalg.norm(arrays["velocity"].astype(np.float64), axis=1))
    )
