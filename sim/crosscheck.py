"""Cross-checking backends: the same scene on two (or more) backends from the same initial
state (built once, by the first backend's run), compared stage by stage and after a few steps.

Each difference is per particle, |a_i - b_i| (the vector norm for vectors), divided by the
RMS magnitude of the quantity in the first backend; the table gives its maximum and RMS
over particles.  Backends that build the same key box, Morton order, grid and octree agree
to rounding: about 1e-15 in f64, 1e-6 in f32.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .scene import Scene, validate
from .simulation import Simulation

# (particle array, label, stage); only those of active stages are compared (remix: its evolved density's rate)
QUANTITIES = (
    ("smoothing_length", "smoothing length", "hydro"),
    ("density", "density", "hydro"),
    ("pressure", "pressure", "hydro"),
    ("acceleration_hydro", "SPH acceleration", "hydro"),
    ("internal_energy_rate", "du/dt", "hydro"),
    ("density_rate", "d rho/dt", "remix"),
    ("acceleration_gravity", "gravity acceleration", "gravity"),
    ("potential", "potential", "potential"),  # self-gravity's, or the external slab gravity's
    ("acceleration_external", "external acceleration", "external"),
)
TOLERANCE = {"f64": 1e-10, "f32": 1e-4}  # max relative difference of the force evaluation


@dataclass(frozen=True)
class Difference:
    quantity: str
    backend: str
    max_relative: float
    rms_relative: float


def relative_differences(a: np.ndarray, b: np.ndarray) -> tuple[float, float]:
    """(max, RMS) over particles of |a_i - b_i| / RMS |b|."""
    a = np.asarray(a, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)
    diff = np.linalg.norm(a - b, axis=1) if b.ndim == 2 else np.abs(a - b)
    size = np.linalg.norm(b, axis=1) if b.ndim == 2 else np.abs(b)
    scale = float(np.sqrt(np.mean(size**2)))
    if scale == 0.0:
        return (0.0, 0.0) if not diff.any() else (float("inf"), float("inf"))
    return float(diff.max() / scale), float(np.sqrt(np.mean(diff**2)) / scale)


def _scene_for(scene: Scene, backend: str) -> Scene:
    raw = scene.to_dict()
    raw["run"]["backend"] = backend
    return validate(raw, scene.source)


def crosscheck(scene: Scene, backends: list[str], steps: int) -> tuple[list[Difference], list[Difference]]:
    """Differences of every active stage at t = 0, and of positions and velocities after
    ``steps`` steps taken with the first backend's time steps."""
    first = Simulation(_scene_for(scene, backends[0]))
    # the others start from the first's initial conditions (a settled body is settled once)
    simulations = [first] + [
        Simulation(_scene_for(scene, name), initial=first.initial_conditions) for name in backends[1:]
    ]
    remix = first.hydro is not None and first.hydro.scheme == "remix"
    slab = first.external is not None and first.external.slab_gravity != 0.0
    active = {
        "hydro": first.hydro is not None,
        "remix": remix,
        "gravity": first.gravity is not None,
        "potential": first.gravity is not None or slab,
        "external": first.external is not None,
    }
    names = [q for q, _, stage in QUANTITIES if active[stage]]
    labels = {q: label for q, label, _ in QUANTITIES}
    reference = first.particles(*names)
    initial = []
    for other in simulations[1:]:
        values = other.particles(*names)
        for q in names:
            initial.append(Difference(labels[q], other.backend.name, *relative_differences(values[q], reference[q])))
    for _ in range(steps):
        dt = first.dt
        for simulation in simulations:
            simulation.step(dt)
    final = []
    state = first.particles("position", "velocity")
    for other in simulations[1:]:
        values = other.particles("position", "velocity")
        for q in ("position", "velocity"):
            final.append(
                Difference(f"{q} after {steps} steps", other.backend.name, *relative_differences(values[q], state[q]))
            )
    return initial, final


def format_table(differences: list[Difference], reference: str) -> str:
    lines = [
        f"| quantity | backend vs {reference} | max relative | RMS relative |",
        "|---|---|---|---|",
    ]
    for d in differences:
        lines.append(f"| {d.quantity} | {d.backend} | {d.max_relative:.3e} | {d.rms_relative:.3e} |")
    return "\n".join(lines)
