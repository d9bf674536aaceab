"""A self-gravitating polytrope at rest (``type = "polytrope"``), which pressure must hold
against gravity: its exact state is the Lane-Emden profile it starts from."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from ..initial_conditions import InitialConditions, PolytropeProfile, polytrope_body
from ..units import gravitational_constant
from ..vocabulary import Key, non_negative, positive
from .problem import Problem

if TYPE_CHECKING:
    from .problem import ReportContext

SCHEMA = {
    "particles": Key("int", 10000, "particle count", positive),
    "mass": Key("float", 1.0, "body mass [mass]", positive),
    "radius": Key("float", 1.0, "body radius [length]", positive),
    "polytropic_index": Key(
        "float", 1.0, "polytrope index n [1]", lambda v: None if 0 <= v < 5 else "must be in [0, 5)"
    ),
    "placement": Key("str", "lattice", "particle placement", choices=("lattice", "random")),
    "escaper_distance": Key(
        "float",
        0.0,
        "also place one particle this far from the centre, flying outward (stress test); 0: none [length]",
        non_negative,
    ),
    "escaper_speed": Key("float", 10.0, "outward speed of that particle [length/time]", non_negative),
}


def build(scene, ic, eos, G, rng) -> InitialConditions:
    profile = PolytropeProfile(ic.mass, ic.radius, ic.polytropic_index, G)
    position, mass, u, h, density = polytrope_body(ic.particles, profile, eos, scene.hydro.eta, ic.placement, rng)
    velocity = np.zeros_like(position)
    info = [
        f"polytrope: n = {ic.polytropic_index:g}, K = {profile.polytrope_constant:.6g}, rho_c = {profile.central_density:.6g}"
    ]
    if ic.escaper_distance > 0:  # one particle far out, flying away
        position = np.vstack([position, [ic.escaper_distance, 0.0, 0.0]])
        velocity = np.vstack([velocity, [ic.escaper_speed, 0.0, 0.0]])
        mass, u, h = np.append(mass, mass[0]), np.append(u, u.min()), np.append(h, h.max())
        density = np.append(density, density.min())
        info.append(f"polytrope: one escaping particle at {ic.escaper_distance:g}, speed {ic.escaper_speed:g}")
    return InitialConditions(position, velocity, mass, u, h, info=info, density=density)


# -- the measurement ----------------------------------------------------------------------
def profile(scene) -> PolytropeProfile:
    """The Lane-Emden polytrope the scene starts from."""
    ic = scene.initial_conditions
    return PolytropeProfile(ic.mass, ic.radius, ic.polytropic_index, gravitational_constant(scene))


def radial_density(simulation) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Each particle's distance from the particles' mean position, its SPH density and the
    Lane-Emden density there."""
    p = simulation.particles("position", "density")
    r = np.linalg.norm(p["position"] - p["position"].mean(axis=0), axis=1)
    return r, p["density"], profile(simulation.scene).density(r)


def density_error(simulation) -> float:
    """L1 density error against Lane-Emden inside 0.8 R: sum |rho - rho_exact| / sum rho_exact."""
    r, density, exact = radial_density(simulation)
    inner = r < 0.8 * simulation.scene.initial_conditions.radius
    return float(np.sum(np.abs(density - exact)[inner]) / np.sum(exact[inner]))


def rms_speed(simulation) -> float:
    """The root-mean-square particle speed [length/time]."""
    velocity = simulation.particles("velocity")["velocity"]
    return float(np.sqrt(np.mean(np.sum(velocity**2, axis=1))))


def report(run: ReportContext) -> None:
    """An n = 1 polytrope held by pressure against tree gravity: its density profile."""
    n = 5000 if run.quick else 20000
    simulation, seconds, _, _ = run.run(
        "verify/polytrope.toml",
        {"initial_conditions.particles": n, "run.t_end": 3.0 if run.quick else 5.0},
        "polytrope",
    )
    measure = f"L1 density inside 0.8 R; v_rms {rms_speed(simulation):.3f} c_centre"
    run.row("n = 1 polytrope (SPH + tree gravity)", density_error(simulation), seconds, simulation, measure)
    r, density, _ = radial_density(simulation)
    radii = np.sort(r)
    exact = profile(simulation.scene).density(radii)
    label = f"SPH, t = {simulation.time:g}"
    run.density_figure("polytrope", r, density, label, radii, exact, "Lane-Emden n = 1", "radius [length]")


PROBLEM = Problem("polytrope", SCHEMA, build)
