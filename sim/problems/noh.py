"""The Noh implosion (``type = "noh"``): a cold gas sphere falling onto its centre at one
speed.  Exact answer: post-shock density ((gamma + 1) / (gamma - 1))^3 rho0 behind the
shock at r = t u0 (gamma - 1) / 2, and rho0 (1 + u0 t / r)^2 in the infall ahead of it."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from ..initial_conditions import InitialConditions, cubic_lattice
from ..vocabulary import Key, positive
from .problem import Ladder, Problem

if TYPE_CHECKING:
    from .problem import ReportContext

SCHEMA = {
    "radius": Key("float", 1.0, "radius of the gas sphere (open boundary) [length]", positive),
    "spacing": Key("float", 0.05, "lattice spacing [length]", positive),
    "density": Key("float", 1.0, "initial density [mass/length^3]", positive),
    "speed": Key("float", 1.0, "inflow speed towards the centre [length/time]", positive),
    "internal_energy": Key("float", 1e-6, "specific internal energy of the cold gas [length^2/time^2]", positive),
}


def build(scene, ic, eos, G, rng) -> InitialConditions:
    position = cubic_lattice((-ic.radius,) * 3, (ic.radius,) * 3, ic.spacing)
    r = np.linalg.norm(position, axis=1)
    position, r = position[r < ic.radius], r[r < ic.radius]
    n = len(position)
    mass = np.full(n, ic.density * ic.spacing**3)
    velocity = -ic.speed * position / np.maximum(r, 1e-300)[:, None]
    u = np.full(n, ic.internal_energy)
    h = np.full(n, scene.hydro.eta * ic.spacing)
    return InitialConditions(
        position,
        velocity,
        mass,
        u,
        h,
        info=[f"noh: {n} particles in a sphere of radius {ic.radius:g}"],
    )


def noh_density(r, t: float, gamma: float, density: float = 1.0, speed: float = 1.0):
    """Density of the 3-D Noh implosion at radius r and time t."""
    r = np.asarray(r, dtype=np.float64)
    shock = 0.5 * (gamma - 1.0) * speed * t
    post = density * ((gamma + 1.0) / (gamma - 1.0)) ** 3
    with np.errstate(divide="ignore"):
        pre = density * (1.0 + speed * t / r) ** 2
    return np.where(r < shock, post, pre)


# -- the measurement ----------------------------------------------------------------------
def post_shock_density(scene) -> float:
    """((gamma + 1) / (gamma - 1))^3 rho0, the density behind the shock."""
    gamma = scene.eos.gamma
    return scene.initial_conditions.density * ((gamma + 1.0) / (gamma - 1.0)) ** 3


def radial_density(simulation) -> tuple[np.ndarray, np.ndarray]:
    """Each particle's distance from the centre and its SPH density."""
    p = simulation.particles("position", "density")
    return np.linalg.norm(p["position"], axis=1), p["density"]


def shell_density(simulation, inner: float, outer: float) -> float:
    """The mean density of the particles at inner < r < outer."""
    r, density = radial_density(simulation)
    return float(density[(r > inner) & (r < outer)].mean())


def central_density(simulation, radius: float) -> float:
    """The mean density of the particles within radius of the centre; NaN if none is."""
    r, density = radial_density(simulation)
    return float(density[r < radius].mean()) if np.any(r < radius) else float("nan")


def infall_ratio(simulation, inner: float, outer: float) -> float:
    """The mean of rho / rho_exact over the particles at inner < r < outer."""
    r, density = radial_density(simulation)
    ic, gamma = simulation.scene.initial_conditions, simulation.scene.eos.gamma
    infall = (r > inner) & (r < outer)
    return float(np.mean(density[infall] / noh_density(r[infall], simulation.time, gamma, ic.density, ic.speed)))


def shock_radius(simulation) -> float:
    """The exact shock radius t u0 (gamma - 1) / 2 at the run's time."""
    return 0.5 * (simulation.scene.eos.gamma - 1.0) * simulation.scene.initial_conditions.speed * simulation.time


def shock_front(simulation, width: float = 0.005) -> float:
    """Where the simulated shock is: the outermost shell (of the given width) whose mean
    density is twice the exact infall's ahead of it, half way through the jump of 4, searched
    inwards from 90% of the sphere's current edge; NaN if no shell is (the jump smeared below 2)."""
    ic = simulation.scene.initial_conditions
    r, density = radial_density(simulation)
    edge = 0.9 * (ic.radius - ic.speed * simulation.time)
    edges = np.arange(0.0, edge + width, width)
    which = np.digitize(r, edges)
    for k in range(len(edges) - 1, 0, -1):
        shell = which == k
        if shell.any():
            centre = 0.5 * (edges[k - 1] + edges[k])
            ahead = ic.density * (1.0 + ic.speed * simulation.time / centre) ** 2  # the infall's, at this radius
            if density[shell].mean() > 2.0 * ahead:
                return float(centre)
    return float("nan")


def shocked_density_error(simulation) -> tuple[float, float]:
    """|rho / rho_post - 1| of the mean density in the outer part of the shocked region,
    0.5 r_s < r < 0.9 r_s (away from the wall-heated centre, where SPH's density falls,
    and from the smeared shock front), and that mean density."""
    r_s = shock_radius(simulation)
    shocked = shell_density(simulation, 0.5 * r_s, 0.9 * r_s)
    return abs(shocked / post_shock_density(simulation.scene) - 1.0), shocked


def report(run: ReportContext) -> None:
    """The shocked region's density against the exact post-shock density, at t = 0.6."""
    spacing = 0.0625 if run.quick else 0.04
    simulation, seconds, energy, _ = run.run(
        "verify/noh.toml", {"initial_conditions.spacing": spacing, "run.t_end": 0.6}, "noh"
    )
    error, shocked = shocked_density_error(simulation)
    centre = central_density(simulation, 0.03)
    measure = (
        f"|rho(0.5 r_s < r < 0.9 r_s) / 64 - 1| (r_s = t/3); centre rho {centre:.1f} (wall heating), "
        f"|dE/E| {energy:.1e}"
    )
    run.row("Noh", error, seconds, simulation, measure)
    run.log(f"verify: Noh: shocked region {shocked:.1f}, centre {centre:.1f}")
    r, density = radial_density(simulation)
    rr = np.linspace(0.01, 0.6, 300)
    exact = noh_density(rr, simulation.time, simulation.scene.eos.gamma)
    run.density_figure("noh", r, density, "SPH particles", rr, exact, "exact", "radius [length]", log_y=True)


LADDER = Ladder(
    "verify/noh.toml",
    tuple({"initial_conditions.spacing": s, "run.t_end": 0.6} for s in (0.1, 0.05, 0.025)),
    tuple({"initial_conditions.spacing": s, "run.t_end": 0.6} for s in (0.2, 0.1, 0.05)),
    lambda simulation: shocked_density_error(simulation)[0],
    "|rho / 64 - 1|, 0.5 r_s < r < 0.9 r_s, t = 0.6",
    secondary=("shock front / r_s", lambda simulation: shock_front(simulation) / shock_radius(simulation)),
)

PROBLEM = Problem("noh", SCHEMA, build)
