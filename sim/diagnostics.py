"""Conservation diagnostics: energies and momenta from the float64 sums a backend computes."""

from __future__ import annotations

import numpy as np

from kernels.summary import StateSummary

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


def conserved_quantities(
    summary: StateSummary, *, gravity: bool, linear_force: float, slab_gravity: float = 0.0
) -> dict[str, float]:
    """Kinetic, internal, potential (self-gravity, or the slab gravity's, plus the linear
    external force's) and total energy, linear momentum p = sum m v and angular momentum
    L = sum m x cross v, from the float64 sums of a backend's summarise() (computed on its
    device after every step).  With slab gravity the potential array holds the external
    field's potential (kernels/params.py ExternalParams), whose energy sum m phi is not
    halved as a pair potential's is."""
    e_kin = 0.5 * summary.twice_kinetic
    e_pot = 0.5 * summary.twice_potential if gravity else 0.0
    if slab_gravity:
        e_pot += summary.twice_potential
    if linear_force:
        e_pot += 0.5 * linear_force * summary.mass_radius2
    moments, p = summary.moments, summary.momentum  # moments[a, b] = sum m x_a v_b
    L = (moments[1, 2] - moments[2, 1], moments[2, 0] - moments[0, 2], moments[0, 1] - moments[1, 0])
    return {
        "E_kin": e_kin,
        "E_int": summary.internal,
        "E_pot": e_pot,
        "E_tot": e_kin + summary.internal + e_pot,
        "p_x": float(p[0]),
        "p_y": float(p[1]),
        "p_z": float(p[2]),
        "L_x": float(L[0]),
        "L_y": float(L[1]),
        "L_z": float(L[2]),
    }


def momentum_scale(arrays: dict[str, np.ndarray]) -> float:
    """sum m |v|: the scale against which momentum errors are judged."""
    return float(
        np.sum(arrays["mass"].astype(np.float64) * np.linalg.norm(arrays["velocity"].astype(np.float64), axis=1))
    )
