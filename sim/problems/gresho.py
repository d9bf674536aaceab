"""The Gresho-Chan vortex (``type = "gresho"``; Gresho & Chan 1990, as set up by Springel 2010
and Hopkins 2015): a rotating ring of gas whose pressure gradient balances the centrifugal
force, so the exact solution is the initial state at every time.  The azimuthal velocity
rises as 5 r to 1 at r = 0.2, falls as 2 - 5 r to 0 at r = 0.4 and is 0 beyond; the density
is uniform.  The test is how well the scheme keeps v_phi(r): artificial viscosity acting on
the shear (rather than on compression) brakes the ring and spreads its peak.

The box is periodic, unit side in x and y with the vortex at its centre, and a few lattice
spacings thick in z (the flow is 2-D; the z side is kept above 2.4 kernel supports so that a
particle's periodic images are distinct and h can grow before the periodic limit on it)."""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, NamedTuple

import numpy as np

from kernels.smoothing_kernels import get_kernel

from ..initial_conditions import InitialConditions, cubic_lattice
from ..vocabulary import Key, SceneError, positive
from .problem import Ladder, Problem

if TYPE_CHECKING:
    from .problem import ReportContext

SCHEMA = {
    "resolution": Key("int", 64, "lattice particles per side of the unit box in x and y", positive),
    "layers": Key(
        "int",
        6,
        "lattice layers in z; the z side of the box is layers / resolution (must exceed 2.4 kernel supports)",
        positive,
    ),
    "density": Key("float", 1.0, "uniform density rho0 [mass/length^3]", positive),
    "background_pressure": Key("float", 5.0, "P0, the pressure at the vortex centre [mass/(length time^2)]", positive),
    "jitter": Key(
        "float",
        0.0,
        "random displacement of each lattice point, up to this fraction of the spacing per axis [1]",
        lambda v: None if 0 <= v < 0.5 else "must be in [0, 0.5)",
    ),
}

CENTRE = (0.5, 0.5)  # of the vortex, in the unit box [length]
# the periodic limit h_max = 0.45 L_z / gamma (sim.simulation) must leave h this much room
H_HEADROOM = 1.1
MIN_Z_SUPPORTS = 2.0 * H_HEADROOM / 0.9  # = 2.44: L_z in kernel supports of the initial h


def thin_box_check(name: str, value, thickness: float, values, scale: float = 1.0) -> None:
    """SceneError unless the z side, `thickness` spacings of the lattice with the largest
    initial h (h = eta * spacing), exceeds MIN_Z_SUPPORTS kernel supports; `value` is that of
    the key `name`, which sets it, and `scale` the factor between the two (shared with the
    Kelvin-Helmholtz problem)."""
    hydro = values["hydro"]
    kernel = get_kernel(hydro["kernel"], hydro["gaussian_cutoff"])
    needed = MIN_Z_SUPPORTS * kernel.gamma * hydro["eta"]
    if thickness <= needed:
        raise SceneError(
            f"initial_conditions.{name} = {value}: the thin z side must exceed {MIN_Z_SUPPORTS:.2f} kernel supports "
            f"({needed * scale:.2f} layers for hydro.kernel = {hydro['kernel']}, hydro.eta = {hydro['eta']:g}); "
            f"give at least {math.floor(needed * scale) + 1}"
        )


def check(values) -> None:
    layers = values["initial_conditions"]["layers"]
    thin_box_check("layers", layers, layers, values)


def azimuthal_velocity(r):
    """The exact v_phi(r) [length/time]."""
    r = np.asarray(r, dtype=np.float64)
    return np.where(r < 0.2, 5.0 * r, np.where(r < 0.4, 2.0 - 5.0 * r, 0.0))


def pressure(r, p0: float = 5.0, density: float = 1.0):
    """The pressure that balances v_phi(r): dP/dr = rho v_phi^2 / r, P(0) = p0."""
    r = np.asarray(r, dtype=np.float64)
    with np.errstate(divide="ignore"):
        ring = 4.0 + 12.5 * r * r - 20.0 * r + 4.0 * np.log(np.maximum(5.0 * r, 1e-300))
    profile = np.where(r < 0.2, 12.5 * r * r, np.where(r < 0.4, ring, -2.0 + 4.0 * math.log(2.0)))
    return p0 + density * profile


def build(scene, ic, eos, G, rng) -> InitialConditions:
    spacing = 1.0 / ic.resolution
    box = (1.0, 1.0, ic.layers * spacing)
    position = cubic_lattice((0, 0, 0), box, spacing)
    position = np.mod(position + rng.uniform(-ic.jitter, ic.jitter, position.shape) * spacing, box)
    dx, dy = position[:, 0] - CENTRE[0], position[:, 1] - CENTRE[1]
    r = np.hypot(dx, dy)
    v_phi = azimuthal_velocity(r)
    with np.errstate(invalid="ignore", divide="ignore"):
        velocity = np.stack([np.where(r > 0, -v_phi * dy / r, 0.0), np.where(r > 0, v_phi * dx / r, 0.0)], axis=1)
    velocity = np.concatenate([velocity, np.zeros((len(r), 1))], axis=1)
    n = len(position)
    mass = np.full(n, ic.density * spacing**3)
    density = np.full(n, ic.density)
    u = eos.internal_energy_of(density, pressure(r, ic.background_pressure, ic.density))
    h = np.full(n, scene.hydro.eta * spacing)
    info = [f"gresho: {n} particles, periodic box 1 x 1 x {box[2]:g}"]
    return InitialConditions(position, velocity, mass, u, h, info=info, periodic_box=box)


# -- the measurement ----------------------------------------------------------------------
MEASURE_RADIUS = 0.5  # the L1 error is over the particles within this distance of the centre [length]


def radial_velocity_profile(simulation):
    """Each particle's distance r from the vortex axis and its azimuthal velocity v_phi."""
    p = simulation.particles("position", "velocity")
    dx, dy = p["position"][:, 0] - CENTRE[0], p["position"][:, 1] - CENTRE[1]
    r = np.hypot(dx, dy)
    with np.errstate(invalid="ignore", divide="ignore"):
        v_phi = np.where(r > 0, (dx * p["velocity"][:, 1] - dy * p["velocity"][:, 0]) / r, 0.0)
    return r, v_phi


class VelocityProfile(NamedTuple):
    """A run's v_phi(r) against the exact profile, in radial bins out to MEASURE_RADIUS."""

    radius: np.ndarray  # of each particle within MEASURE_RADIUS [length]
    v_phi: np.ndarray  # of each of those particles [length/time]
    centre: np.ndarray  # of each bin [length]
    mean: np.ndarray  # v_phi averaged over each bin's particles; NaN in an empty bin [length/time]
    profile_error: float  # the L1 error of the binned profile, the headline [length/time]
    particle_error: float  # mean |v_phi - v_exact(r)| over the particles, noise included [length/time]
    scatter: float  # r.m.s. of v_phi about its bin's mean: the particle noise [length/time]


def velocity_profile(simulation, bins: int = 50, radius: float = MEASURE_RADIUS) -> VelocityProfile:
    """v_phi(r) in `bins` equal bins out to radius against the exact profile.

    profile_error is the L1 error of the azimuthal velocity profile (as Springel 2010, sec.
    8.4, and Hopkins 2015, fig. 7, measure it): in each bin the mean of v_phi - v_exact(r)
    over its particles; its absolute value weighted by the bin's particle count, i.e. the
    mean over the particles within radius of |<v_phi - v_exact>_bin|.  Averaging within a
    bin first takes out the particle noise (reported as scatter), so the error is that of
    the profile: how far the ring has been braked and spread.  particle_error is the same
    without the binning, noise included."""
    r, v_phi = radial_velocity_profile(simulation)
    inside = r < radius
    r, v_phi = r[inside], v_phi[inside]
    residual = v_phi - azimuthal_velocity(r)
    edges = np.linspace(0.0, radius, bins + 1)
    which = np.clip(np.digitize(r, edges) - 1, 0, bins - 1)
    count = np.bincount(which, minlength=bins)
    with np.errstate(invalid="ignore", divide="ignore"):
        mean_residual = np.bincount(which, residual, bins) / count
        mean = np.bincount(which, v_phi, bins) / count
    scatter = float(np.sqrt(np.mean((v_phi - mean[which]) ** 2)))
    profile_error = float(np.sum(count * np.abs(np.nan_to_num(mean_residual))) / count.sum())
    centre = 0.5 * (edges[1:] + edges[:-1])
    return VelocityProfile(r, v_phi, centre, mean, profile_error, float(np.mean(np.abs(residual))), scatter)


def report(run: ReportContext) -> None:
    """The vortex to t = 1 (0.5 in the quick report) with the Balsara switch (the default)
    and with constant viscosity; the figure shows v_phi(r) of both against the exact profile."""
    resolution, t_end = (32, 0.5) if run.quick else (64, 1.0)
    profiles = {}
    for balsara in (True, False):
        label = "Balsara switch" if balsara else "constant viscosity"
        simulation, seconds, energy, _ = run.run(
            "verify/gresho.toml",
            {"initial_conditions.resolution": resolution, "run.t_end": t_end, "hydro.balsara": balsara},
            f"gresho_{'balsara' if balsara else 'constant'}",
        )
        profile = velocity_profile(simulation)
        measure = (
            f"L1 of the binned v_phi(r), r < {MEASURE_RADIUS:g}, t = {t_end:g}; per particle "
            f"{profile.particle_error:.3f}, scatter {profile.scatter:.3f}, |dE/E| {energy:.1e}"
        )
        run.row(f"Gresho vortex, {label}", profile.profile_error, seconds, simulation, measure)
        run.log(
            f"verify: Gresho, {label}: L1 {profile.profile_error:.4f} (per particle {profile.particle_error:.4f}; "
            f"{simulation.n} particles, {seconds:.1f} s)"
        )
        profiles[label] = profile
    rr = np.linspace(0.0, MEASURE_RADIUS, 400)

    def draw(ax):
        for (label, profile), colour in zip(profiles.items(), ("C0", "C1")):
            ax.plot(profile.radius, profile.v_phi, ".", ms=1, color=colour, alpha=0.15)
            ax.plot(profile.centre, profile.mean, "-", color=colour, label=f"SPH, {label} (bin mean)")
        ax.plot(rr, azimuthal_velocity(rr), "k--", label="exact (stationary)")
        ax.set_xlim(0.0, MEASURE_RADIUS)

    run.figure("gresho", draw, "distance from the axis r [length]", "v_phi [length/time]")


LADDER = Ladder(
    "verify/gresho.toml",
    tuple({"initial_conditions.resolution": r, "run.t_end": 1.0} for r in (16, 32, 64)),
    tuple({"initial_conditions.resolution": r, "run.t_end": 0.5} for r in (16, 32, 64)),
    lambda simulation: velocity_profile(simulation).profile_error,
    "L1 of the binned v_phi, r < 0.5, t = 1 (quick: 0.5)",
)

PROBLEM = Problem("gresho", SCHEMA, build, check=check, periodic=True)
