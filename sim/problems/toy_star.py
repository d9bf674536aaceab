"""The toy star (Monaghan & Price 2004; ``type = "toy_star"``): a polytropic gas held by the
external force a = -lambda x, which relaxes from a Gaussian blob to its analytic
equilibrium rho(r) = (lambda (R^2 - r^2) / (2 K (1 + n)))^n."""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np

from ..initial_conditions import InitialConditions
from ..vocabulary import Key, SceneError, positive
from .problem import Problem

if TYPE_CHECKING:
    from .problem import ReportContext

SCHEMA = {
    "particles": Key("int", 1000, "particle count", positive),
    "mass": Key("float", 2.0, "star mass [mass]", positive),
    "radius": Key("float", 0.75, "radius of the analytic equilibrium [length]", positive),
    "initial_radius": Key(
        "float", 0.5, "the particles start as a Gaussian blob of this standard deviation [length]", positive
    ),
}


def toy_star_linear_force(mass: float, radius: float, constant: float, index: float) -> float:
    """lambda of the toy star (Monaghan & Price 2004) in equilibrium with P = K rho^(1+1/n)."""
    n = index
    return (
        2.0
        * constant
        * (1.0 + n)
        * math.pi ** (-1.5 / n)
        * (mass * math.gamma(2.5 + n) / (radius**3 * math.gamma(1.0 + n))) ** (1.0 / n)
        / radius**2
    )


def toy_star_density(r: np.ndarray, mass: float, radius: float, constant: float, index: float) -> np.ndarray:
    """Equilibrium density rho(r) = (lambda (R^2 - r^2) / (2 K (1 + n)))^n of the toy star."""
    lam = toy_star_linear_force(mass, radius, constant, index)
    return np.maximum(lam * (radius**2 - np.asarray(r) ** 2) / (2.0 * constant * (1.0 + index)), 0.0) ** index


def build(scene, ic, eos, G, rng) -> InitialConditions:
    if scene.eos.type != "polytrope":
        raise SceneError(f'eos.type = {scene.eos.type!r}: the toy star needs eos.type = "polytrope"')
    n = ic.particles
    position = rng.normal(size=(n, 3)) * ic.initial_radius
    mass = np.full(n, ic.mass / n)
    density = (
        ic.mass
        / (2.0 * math.pi * ic.initial_radius**2) ** 1.5
        * np.exp(-0.5 * np.sum(position**2, axis=1) / ic.initial_radius**2)
    )
    h = scene.hydro.eta * (mass / density) ** (1.0 / 3.0)
    return InitialConditions(
        position,
        np.zeros_like(position),
        mass,
        eos.internal_energy(density),
        h,
        info=[
            f"toy star: lambda = {toy_star_linear_force(ic.mass, ic.radius, scene.eos.polytrope_constant, scene.eos.polytropic_index):.6g} [1/time^2]"
        ],
    )


# -- the measurement ----------------------------------------------------------------------
def density_error(simulation) -> float:
    """L1 density error against the analytic equilibrium: sum |rho - rho_exact| / sum rho_exact."""
    p = simulation.particles("position", "density")
    ic, eos = simulation.scene.initial_conditions, simulation.scene.eos
    exact = toy_star_density(
        np.linalg.norm(p["position"], axis=1), ic.mass, ic.radius, eos.polytrope_constant, eos.polytropic_index
    )
    return float(np.sum(np.abs(p["density"] - exact)) / np.sum(exact))


def report(run: ReportContext) -> None:
    """The toy star relaxed to its analytic profile."""
    simulation, seconds, _, _ = run.run(
        "toy_star.toml", {"initial_conditions.particles": 1000 if run.quick else 2000}, "toy_star"
    )
    run.row("toy star", density_error(simulation), seconds, simulation, "L1 density at t = 12")


PROBLEM = Problem("toy_star", SCHEMA, build)
