"""A Plummer sphere (``type = "plummer"``): collisionless particles in virial equilibrium,
drawn inside a cutoff radius."""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np

from ..initial_conditions import InitialConditions
from ..vocabulary import Key, positive
from .problem import Problem

if TYPE_CHECKING:
    from .problem import ReportContext

SCHEMA = {
    "particles": Key("int", 10000, "particle count", positive),
    "mass": Key("float", 1.0, "total mass [mass]", positive),
    "scale_radius": Key("float", 1.0, "Plummer scale radius a [length]", positive),
    "cutoff_radius": Key("float", 20.0, "particles are drawn inside this radius [length]", positive),
    "virial": Key("bool", True, "draw equilibrium velocities (else start at rest)"),
}


def plummer_positions(n: int, scale_radius: float, cutoff_radius: float, rng: np.random.Generator) -> np.ndarray:
    """Positions of a Plummer sphere drawn inside cutoff_radius (inverse transform)."""
    a = scale_radius
    max_fraction = cutoff_radius**3 / (cutoff_radius**2 + a * a) ** 1.5
    fraction = rng.uniform(0.0, max_fraction, n)
    r = a / np.sqrt(fraction ** (-2.0 / 3.0) - 1.0)
    direction = rng.normal(size=(n, 3))
    direction /= np.linalg.norm(direction, axis=1)[:, None]
    return direction * r[:, None]


def build(scene, ic, eos, G, rng) -> InitialConditions:
    n = ic.particles
    position = plummer_positions(n, ic.scale_radius, ic.cutoff_radius, rng)
    velocity = np.zeros_like(position)
    if ic.virial:  # Aarseth, Henon & Wielen (1974): speed fraction q of the escape speed
        r = np.linalg.norm(position, axis=1)
        q = np.empty(n)
        todo = np.arange(n)
        while len(todo):
            x = rng.uniform(0.0, 1.0, len(todo))
            y = rng.uniform(0.0, 0.1, len(todo))
            ok = y < x * x * (1.0 - x * x) ** 3.5
            q[todo[ok]] = x[ok]
            todo = todo[~ok]
        v_esc = np.sqrt(2.0 * G * ic.mass) * (r * r + ic.scale_radius**2) ** -0.25
        direction = rng.normal(size=(n, 3))
        direction /= np.linalg.norm(direction, axis=1)[:, None]
        velocity = direction * (q * v_esc)[:, None]
    mass = np.full(n, ic.mass / n)
    density = (
        3.0
        * ic.mass
        / (4.0 * math.pi * ic.scale_radius**3)
        * (1.0 + np.sum(position**2, axis=1) / ic.scale_radius**2) ** -2.5
    )
    h = scene.hydro.eta * (mass / density) ** (1.0 / 3.0)
    return InitialConditions(position, velocity, mass, np.zeros(n), h)


# -- the measurement ----------------------------------------------------------------------
def virial_ratio(diagnostics: dict) -> float:
    """2 E_kin / |E_pot| of a run's diagnostics: 1 in equilibrium."""
    return 2.0 * diagnostics["E_kin"] / abs(diagnostics["E_pot"])


def report(run: ReportContext) -> None:
    """A Plummer sphere under gravity alone: energy conservation and the virial ratio."""
    simulation, seconds, energy, _ = run.run(
        "verify/plummer.toml",
        {"initial_conditions.particles": 5000 if run.quick else 20000, "run.t_end": 5.0},
        "plummer",
    )
    measure = f"|dE/E|; virial ratio at the end {virial_ratio(simulation.diagnostics()):.3f}"
    run.row("Plummer sphere", energy, seconds, simulation, measure)


PROBLEM = Problem("plummer", SCHEMA, build)
