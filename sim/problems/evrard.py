"""The Evrard (1988) collapse (``type = "evrard"``): a cold gas sphere with rho ~ 1/r falls
in under its own gravity, bounces and heats; the test is energy conservation."""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np

from ..initial_conditions import InitialConditions, uniform_ball
from ..vocabulary import AUTO, Key, positive
from .problem import Problem

if TYPE_CHECKING:
    from .problem import ReportContext

SCHEMA = {
    "particles": Key("int", 10000, "particle count", positive),
    "mass": Key("float", 1.0, "total mass [mass]", positive),
    "radius": Key("float", 1.0, "radius; rho = M / (2 pi R^2 r) inside it [length]", positive),
    "internal_energy": Key(
        "float", AUTO, "specific internal energy; auto: 0.05 G M / R [length^2/time^2]", positive, auto=True
    ),
}


def build(scene, ic, eos, G, rng) -> InitialConditions:
    """Evrard (1988) collapse: rho = M / (2 pi R^2 r), u = 0.05 G M / R, at rest."""
    ball = uniform_ball(ic.particles, "lattice", rng)
    r_ball = np.linalg.norm(ball, axis=1)
    r = ic.radius * r_ball**1.5  # enclosed mass ~ r^2 -> r = R f^(1/2), f = r_ball^3
    with np.errstate(invalid="ignore", divide="ignore"):
        position = np.where(r_ball[:, None] > 0, ball * (r / r_ball)[:, None], 0.0)
    mass = np.full(ic.particles, ic.mass / ic.particles)
    u0 = 0.05 * G * ic.mass / ic.radius if ic.internal_energy == AUTO else ic.internal_energy
    density = ic.mass / (2.0 * math.pi * ic.radius**2 * np.maximum(r, 1e-3 * ic.radius))
    h = scene.hydro.eta * (mass / density) ** (1.0 / 3.0)
    return InitialConditions(
        position,
        np.zeros_like(position),
        mass,
        np.full(ic.particles, u0),
        h,
        info=[f"evrard: u = {u0:g}"],
    )


def report(run: ReportContext) -> None:
    """The largest energy error through the collapse and bounce, and its course."""
    simulation, seconds, energy, series = run.run(
        "verify/evrard.toml",
        {"initial_conditions.particles": 5000 if run.quick else 20000, "run.t_end": 3.0},
        "evrard",
    )
    run.row("Evrard collapse", energy, seconds, simulation, "max |dE/E| through collapse and bounce")
    t, e = np.array(series).T
    run.figure(
        "evrard",
        lambda ax: ax.plot(t, e / abs(e[0]) - e[0] / abs(e[0]), label="(E - E0) / |E0|"),
        "time [time]",
        "relative energy change",
    )


PROBLEM = Problem("evrard", SCHEMA, build)
