"""The Sedov-Taylor blast wave in a periodic cube (``type = "sedov"``): energy injected at
the centre of a cold uniform gas, against the similarity solution (Sedov 1959), integrated
here: its density profile and its shock radius r_s = xi0 (E t^2 / rho0)^(1/5) in three
dimensions."""

from __future__ import annotations

import functools
from typing import TYPE_CHECKING, NamedTuple

import numpy as np

from ..initial_conditions import InitialConditions, cubic_lattice
from ..vocabulary import AUTO, Key, SceneError, positive
from .problem import Ladder, Problem

if TYPE_CHECKING:
    from .problem import ReportContext

SCHEMA = {
    "box_size": Key("float", 1.0, "side of the periodic cube [length]", positive),
    "resolution": Key("int", 32, "lattice particles per side", positive),
    "density": Key("float", 1.0, "background density [mass/length^3]", positive),
    "energy": Key(
        "float",
        1.0,
        "blast energy, given to the particles within injection_radius of the centre [mass length^2/time^2]",
        positive,
    ),
    "background_internal_energy": Key(
        "float", 1e-6, "specific internal energy of the background [length^2/time^2]", positive
    ),
    "injection_radius": Key("float", AUTO, "auto: 1.5 lattice spacings [length]", positive, auto=True),
}


def build(scene, ic, eos, G, rng) -> InitialConditions:
    spacing = ic.box_size / ic.resolution
    position = cubic_lattice((0, 0, 0), (ic.box_size,) * 3, spacing)
    n = len(position)
    mass = np.full(n, ic.density * spacing**3)
    radius = 1.5 * spacing if ic.injection_radius == AUTO else ic.injection_radius
    hot = np.linalg.norm(position - 0.5 * ic.box_size, axis=1) < radius
    if not hot.any():
        raise SceneError(f"initial_conditions.injection_radius = {radius:g}: holds no particle; make it larger")
    u = np.full(n, ic.background_internal_energy)
    u[hot] += ic.energy / mass[hot].sum()
    h = np.full(n, scene.hydro.eta * spacing)
    info = [f"sedov: {n} particles, blast energy {ic.energy:g} in {int(hot.sum())} particles"]
    return InitialConditions(position, np.zeros_like(position), mass, u, h, info=info, periodic_box=(ic.box_size,) * 3)


class SimilaritySolution(NamedTuple):
    """The 3-D Sedov-Taylor blast in similarity form: at xi = r / r_s (decreasing from 1,
    the shock), the density rho0 g(xi), the velocity U f(xi) and the pressure rho0 U^2 h(xi),
    with U = dr_s/dt = 2 r_s / (5 t); and xi0 of r_s = xi0 (E t^2 / rho0)^(1/5)."""

    xi: np.ndarray
    g: np.ndarray
    f: np.ndarray
    h: np.ndarray
    xi0: float


@functools.cache
def similarity_solution(gamma: float, steps: int = 4000, xi_min: float = 1e-3) -> SimilaritySolution:
    """Integrate the similarity equations of the strong point explosion inward from the
    strong-shock jump at xi = 1 (fourth-order Runge-Kutta, uniform in xi).  With D = f - xi,
    the Euler equations in spherical symmetry become

        D g' + g (f' + 2 f / xi) = 0,   D f' + h' / g = 3 f / 2,   D (h'/h - gamma g'/g) = 3,

    solved here for (f', g', h'); xi0 follows from the energy integral
    E = 4 pi rho0 U^2 r_s^3 int (g f^2 / 2 + h / (gamma - 1)) xi^2 dxi (Sedov 1959)."""

    def slopes(xi, state):
        f, g, h = state
        d = f - xi
        df = (1.5 * f - h * (3.0 - 2.0 * gamma * f / xi) / (d * g)) / (d - gamma * h / (d * g))
        dg = -g * (df + 2.0 * f / xi) / d
        dh = h * (3.0 + gamma * (-2.0 * f / xi - df)) / d
        return np.array([df, dg, dh])

    xi = np.linspace(1.0, xi_min, steps + 1)
    step = xi[1] - xi[0]
    state = np.array([2.0 / (gamma + 1.0), (gamma + 1.0) / (gamma - 1.0), 2.0 / (gamma + 1.0)])
    states = [state]
    for x in xi[:-1]:
        k1 = slopes(x, state)
        k2 = slopes(x + 0.5 * step, state + 0.5 * step * k1)
        k3 = slopes(x + 0.5 * step, state + 0.5 * step * k2)
        k4 = slopes(x + step, state + step * k3)
        state = state + step * (k1 + 2.0 * k2 + 2.0 * k3 + k4) / 6.0
        states.append(state)
    f, g, h = np.array(states).T
    integrand = (0.5 * g * f * f + h / (gamma - 1.0)) * xi * xi
    integral = float(np.sum(0.5 * (integrand[1:] + integrand[:-1]) * -np.diff(xi)))  # the core below xi_min holds ~0
    xi0 = (25.0 / (16.0 * np.pi * integral)) ** 0.2
    return SimilaritySolution(xi, g, f, h, xi0)


def sedov_density(r, t: float, energy: float, density: float, gamma: float) -> np.ndarray:
    """The exact density of the 3-D Sedov-Taylor blast at radius r and time t."""
    solution = similarity_solution(gamma)
    xi = np.asarray(r, dtype=np.float64) / sedov_radius(energy, density, t, gamma)
    inside = np.interp(xi, solution.xi[::-1], solution.g[::-1], left=0.0)
    return density * np.where(xi < 1.0, inside, 1.0)


def sedov_radius(energy: float, density: float, t: float, gamma: float) -> float:
    """Shock radius of the 3-D Sedov-Taylor blast."""
    return similarity_solution(gamma).xi0 * (energy * t * t / density) ** 0.2


# -- the measurement ----------------------------------------------------------------------
class BlastProfile(NamedTuple):
    """The radial density profile of a blast and its peak against the similarity solution."""

    radius: np.ndarray  # of each particle from the box's centre [length]
    density: np.ndarray  # of each particle
    shell_radius: np.ndarray  # the centre of each shell
    shell_density: np.ndarray  # the mean density in each shell; NaN where it holds no particle
    peak: float  # shell_radius of the densest shell
    shock_radius: float  # r_s of the similarity solution at the run's time
    exact_density: np.ndarray  # the similarity solution's density at each particle's radius
    background: float  # rho0

    @property
    def error(self) -> float:
        """|r_peak / r_s - 1|."""
        return abs(self.peak / self.shock_radius - 1.0)

    @property
    def profile_l1(self) -> float:
        """mean |rho - rho_exact| / rho0 over the particles within 1.25 r_s (the shocked
        sphere and a layer of the background ahead of it)."""
        inside = self.radius < 1.25 * self.shock_radius
        return float(np.mean(np.abs(self.density[inside] - self.exact_density[inside])) / self.background)


def blast_profile(simulation, shells: int) -> BlastProfile:
    """The density in `shells` equal shells from the centre of the box to half its side."""
    ic = simulation.scene.initial_conditions
    p = simulation.particles("position", "density")
    r = np.linalg.norm(p["position"] - 0.5 * ic.box_size, axis=1)
    edges = np.linspace(0.0, 0.5 * ic.box_size, shells + 1)
    which = np.digitize(r, edges)
    profile = np.array(
        [p["density"][which == k].mean() if np.any(which == k) else np.nan for k in range(1, shells + 1)]
    )
    centres = 0.5 * (edges[1:] + edges[:-1])
    gamma = simulation.scene.eos.gamma
    r_s = sedov_radius(ic.energy, ic.density, simulation.time, gamma)
    exact = sedov_density(r, simulation.time, ic.energy, ic.density, gamma)
    peak = refined_peak(centres, profile)
    return BlastProfile(r, p["density"], centres, profile, peak, r_s, exact, ic.density)


def refined_peak(centres: np.ndarray, profile: np.ndarray) -> float:
    """The radius of the profile's maximum, refined between shells by the parabola through
    the densest shell and its two neighbours (a shell's width would otherwise limit the shock
    position to about 1% of r_s at 50 shells)."""
    k = int(np.nanargmax(profile))
    if k == 0 or k == len(profile) - 1 or not np.all(np.isfinite(profile[k - 1 : k + 2])):
        return float(centres[k])
    below, top, above = profile[k - 1 : k + 2]
    curvature = below - 2.0 * top + above
    offset = 0.5 * (below - above) / curvature if curvature < 0.0 else 0.0
    return float(centres[k] + offset * (centres[1] - centres[0]))


def report(run: ReportContext) -> None:
    """The blast's density peak against the shock radius r_s."""
    simulation, seconds, energy, _ = run.run(
        "verify/sedov.toml", {"initial_conditions.resolution": 24 if run.quick else 40}, "sedov"
    )
    blast = blast_profile(simulation, 50)
    measure = (
        f"mean |rho - rho_exact| / rho0 within 1.25 r_s; peak at {blast.peak:.3f} against r_s = "
        f"{blast.shock_radius:.3f} ({blast.error:.1%}), |dE/E| {energy:.1e}"
    )
    run.row("Sedov-Taylor", blast.profile_l1, seconds, simulation, measure)
    run.log(f"verify: Sedov: profile L1 {blast.profile_l1:.3f}, peak {blast.peak:.3f} vs {blast.shock_radius:.3f}")
    run.figure(
        "sedov",
        lambda ax: (
            ax.plot(blast.radius, blast.density, ".", ms=1, label="SPH particles"),
            ax.plot(blast.shell_radius, blast.shell_density, "r-", label="shell average"),
            ax.plot(*exact_curve(blast, simulation), "k-", label="similarity solution"),
        ),
        "radius [length]",
        "density [mass/length^3]",
    )


def exact_curve(blast: BlastProfile, simulation):
    """The similarity solution's density on a fine grid of radii out to the box's half-side."""
    ic = simulation.scene.initial_conditions
    radius = np.linspace(0.0, 0.5 * ic.box_size, 400)
    return radius, sedov_density(radius, simulation.time, ic.energy, ic.density, simulation.scene.eos.gamma)


LADDER = Ladder(
    "verify/sedov.toml",
    tuple({"initial_conditions.resolution": r} for r in (16, 32, 64)),
    tuple({"initial_conditions.resolution": r} for r in (8, 16, 32)),
    lambda simulation: blast_profile(simulation, 25).profile_l1,
    "mean |rho - rho_exact| / rho0, r < 1.25 r_s, t = 0.05",
    secondary=("|r_peak / r_s - 1|", lambda simulation: blast_profile(simulation, 50).error),
)

PROBLEM = Problem("sedov", SCHEMA, build, periodic=True)
