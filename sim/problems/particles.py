"""Particles listed in the scene itself (``type = "particles"``)."""

from __future__ import annotations

import numpy as np

from ..initial_conditions import InitialConditions
from ..vocabulary import AUTO, REQUIRED, Key, SceneError
from .problem import Problem

SCHEMA = {
    "positions": Key("vectors", REQUIRED, "particle positions [[x, y, z], ...] [length]"),
    "velocities": Key("vectors", AUTO, "velocities; auto: zero [length/time]", auto=True),
    "masses": Key(
        "numbers",
        REQUIRED,
        "particle masses [mass]",
        lambda v: None if all(m > 0 for m in v) else "must all be > 0",
    ),
    "internal_energies": Key(
        "numbers",
        AUTO,
        "specific internal energies; auto: zero [length^2/time^2]",
        lambda v: None if all(u >= 0 for u in v) else "must all be >= 0",
        auto=True,
    ),
    "smoothing_lengths": Key(
        "numbers",
        AUTO,
        "initial h; auto: from the mean spacing [length]",
        lambda v: None if all(h > 0 for h in v) else "must all be > 0",
        auto=True,
    ),
}


def build(scene, ic, eos, G, rng) -> InitialConditions:
    position = np.array(ic.positions, dtype=np.float64)
    n = len(position)
    velocity = np.zeros((n, 3)) if ic.velocities == AUTO else np.array(ic.velocities, dtype=np.float64)
    mass = np.array(ic.masses, dtype=np.float64)
    u = np.zeros(n) if ic.internal_energies == AUTO else np.array(ic.internal_energies, dtype=np.float64)
    if ic.smoothing_lengths == AUTO:
        extent = np.ptp(position, axis=0)
        volume = np.prod(np.maximum(extent, max(extent.max(), 1e-12) / max(n, 1)))
        h = np.full(n, scene.hydro.eta * (volume / n) ** (1.0 / 3.0))
    else:
        h = np.array(ic.smoothing_lengths, dtype=np.float64)
    return InitialConditions(position, velocity, mass, u, h)


def check(values) -> None:
    """Every per-particle list has one entry per position."""
    ic = values["initial_conditions"]
    n = len(ic["positions"])
    for name in ("velocities", "masses", "internal_energies", "smoothing_lengths"):
        if ic[name] != AUTO and len(ic[name]) != n:
            raise SceneError(f"initial_conditions.{name}: has {len(ic[name])} entries, positions has {n}")


PROBLEM = Problem("particles", SCHEMA, build, check=check)
