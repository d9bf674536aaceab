"""The bound remnants of a snapshot and what orbits them: the seeds' potential (a direct
sum when the snapshot has no Potentials), the iterative binding of Marcus et al. (2009) and
Carter et al. (2018) grown from a seed, and the split of the bound material into the
remnant and its disk by the equivalent circular orbit (Canup 2004), with the remnant's
radius, Roche radius and spin.  Plain functions of numpy arrays in code units; the
definitions and their sources are in the package's docstring (sim/analyse/__init__.py).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

ROCHE_FLUID = 2.456  # a_R / R for a fluid satellite of the planet's density (Chandrasekhar)
DISK_FALLBACK_FRACTION = 0.95  # R without densities: the radius holding this fraction of the remnant's mass


# -- the potential -------------------------------------------------------------------------


def direct_potential(
    position: np.ndarray, mass: np.ndarray, G: float, softening: float = 0.0, dtype=np.float64
) -> np.ndarray:
    """Specific gravitational potential phi_i = -G sum_{j != i} m_j / sqrt(r_ij^2 + eps^2), by a
    direct sum over all pairs in blocks of rows, O(N^2), in ``dtype`` (float32 halves the
    time, to a relative error of about 1e-5: enough to choose seeds).  With no softening,
    coincident particles leave each other out."""
    x = np.asarray(position, np.float64)
    x = (x - x.mean(axis=0)).astype(dtype)  # |x|^2 + |y|^2 - 2 x.y loses less to rounding near the origin
    m = np.asarray(mass, dtype)
    n = len(m)
    squared = np.einsum("ij,ij->i", x, x)
    minus_2x = -2.0 * x
    eps2 = dtype(softening) ** 2 if softening > 0 else None
    phi = np.empty(n)
    rows = max(4, (1 << 18) // max(n, 1))  # a block of rows x n values stays a few MB
    for a in range(0, n, rows):
        b = min(n, a + rows)
        r2 = minus_2x[a:b] @ x.T
        r2 += squared[a:b, None]
        r2 += squared[None, :]
        np.maximum(r2, 0.0, out=r2)
        if eps2 is not None:
            r2 += eps2
        else:
            r2[r2 == 0.0] = np.inf  # coincident particles
        r2[np.arange(b - a), np.arange(a, b)] = np.inf  # itself
        np.sqrt(r2, out=r2)
        np.divide(1.0, r2, out=r2)
        phi[a:b] = -G * (r2 @ m)
    return phi


# -- bound remnants ------------------------------------------------------------------------


def centre_of_mass(position: np.ndarray, velocity: np.ndarray, mass: np.ndarray):
    """(centre of mass, its velocity, the mass)."""
    total = float(mass.sum())
    return (mass @ position) / total, (mass @ velocity) / total, total


def bound_to_seed(
    position: np.ndarray,
    velocity: np.ndarray,
    mass: np.ndarray,
    G: float,
    seed: int,
    candidates: np.ndarray | None = None,
    *,
    max_iterations: int = 1000,
) -> tuple[np.ndarray, int, bool]:
    """The particles bound to a remnant grown from particle ``seed`` (Marcus et al. 2009,
    Carter et al. 2018): 1/2 |v - v_c|^2 < G M / |x - x_c| for the remnant's mass M, centre
    x_c and velocity v_c, recomputed from the bound set until the set stops changing.
    Only ``candidates`` (a boolean mask; default all) can be bound.  Returns the boolean
    mask over all particles, the number of iterations and whether it converged."""
    n = len(mass)
    index = np.arange(n) if candidates is None else np.flatnonzero(candidates)
    x, v, m = position[index], velocity[index], mass[index]
    centre, centre_velocity, total = position[seed], velocity[seed], float(mass[seed])
    previous = before = None
    converged = False
    for iteration in range(1, max_iterations + 1):  # noqa: B007 (returned: the iterations taken)
        dx = x - centre
        dv = v - centre_velocity
        r = np.sqrt(np.einsum("ij,ij->i", dx, dx))
        bound = 0.5 * np.einsum("ij,ij->i", dv, dv) * r < G * total  # multiplied by r: no division at r = 0
        if not bound.any() or (previous is not None and np.array_equal(bound, previous)):
            converged = True
            break
        if before is not None and np.array_equal(bound, before):
            break  # flipping between two sets (a particle on the edge): not converged
        before, previous = previous, bound
        centre, centre_velocity, total = centre_of_mass(x[bound], v[bound], m[bound])
    mask = np.zeros(n, bool)
    mask[index[bound]] = True
    return mask, iteration, converged


def find_remnant(
    position: np.ndarray,
    velocity: np.ndarray,
    mass: np.ndarray,
    potential: np.ndarray,
    G: float,
    available: np.ndarray | None = None,
    *,
    min_particles: int = 10,
    max_seeds: int = 200,
) -> tuple[np.ndarray, int, int, bool] | None:
    """Grow a remnant from the lowest potential among the ``available`` particles (a mask;
    default all), the next lowest when a seed binds fewer than ``min_particles`` (at most
    ``max_seeds`` tries).  Returns (bound mask, seed, iterations, converged) or None."""
    available = np.ones(len(mass), bool) if available is None else available
    order = np.flatnonzero(available)
    order = order[np.argsort(potential[order], kind="stable")]
    tried = np.zeros(len(mass), bool)
    k = 0
    for _ in range(max_seeds):
        while k < len(order) and tried[order[k]]:
            k += 1
        if k >= len(order):
            return None
        seed = int(order[k])
        bound, iterations, converged = bound_to_seed(position, velocity, mass, G, seed, available)
        if bound.sum() >= min_particles:
            return bound, seed, iterations, converged
        tried |= bound  # a fast particle in someone's well: not a seed, nor are the few it bound
        tried[seed] = True
    return None


# -- remnant and disk ----------------------------------------------------------------------


def mass_radius(distance: np.ndarray, mass: np.ndarray, fraction: float) -> float:
    """The radius holding ``fraction`` of the mass (the smallest particle distance that does)."""
    order = np.argsort(distance)
    cumulative = np.cumsum(mass[order])
    return float(distance[order][np.searchsorted(cumulative, fraction * cumulative[-1])])


def sphere_radius(mass: float, density: float) -> float:
    """The radius of a uniform sphere of this mass and density."""
    return float((3.0 * mass / (4.0 * math.pi * density)) ** (1.0 / 3.0))


def mean_density_radius(mass: np.ndarray, density: np.ndarray | None) -> float | None:
    """The radius of a sphere of the particles' mass at their mass-weighted mean density
    sum m rho / sum m; None without positive densities."""
    if density is None or len(mass) == 0 or not np.all(density > 0):
        return None
    total = float(mass.sum())
    return sphere_radius(total, float(mass @ density) / total)


def spin(position: np.ndarray, velocity: np.ndarray, mass: np.ndarray, centre: np.ndarray, centre_velocity: np.ndarray):
    """(L vector, moment of inertia about L's axis, period 2 pi I / |L|) about the centre."""
    dx, dv = position - centre, velocity - centre_velocity
    L = mass @ np.cross(dx, dv)
    size = float(np.linalg.norm(L))
    axis = L / size if size > 0 else np.array([0.0, 0.0, 1.0])
    perpendicular = dx - np.outer(dx @ axis, axis)
    inertia = float(mass @ np.einsum("ij,ij->i", perpendicular, perpendicular))
    period = 2.0 * math.pi * inertia / size if size > 0 else math.inf
    return L, inertia, period


@dataclass
class Remnant:
    """A bound remnant and what orbits it (masks over all particles of the snapshot)."""

    bound: np.ndarray  # bound to the remnant (its body and what orbits it)
    body: np.ndarray  # bound with r_eq < radius: the remnant itself
    seed: int
    mass: float  # of the body
    bound_mass: float
    radius: float
    radius_from: str  # "mean density", "95% of the mass" or "the given planet density"
    centre: np.ndarray
    velocity: np.ndarray
    spin: np.ndarray  # angular momentum about the centre of mass
    inertia: float
    period: float  # 2 pi I / |L|; inf without spin
    roche_radius: float
    orbiting_mass: float  # bound, r_eq > radius (the disk)
    orbiting_above_roche: float  # bound, r_eq > roche_radius
    r_eq: np.ndarray  # of every particle (nan for those not bound)
    iterations: int
    converged: bool

    @property
    def orbiting(self) -> np.ndarray:
        return self.bound & ~self.body

    @property
    def particles(self) -> int:
        return int(self.body.sum())


def split_orbiting(
    position: np.ndarray,
    velocity: np.ndarray,
    mass: np.ndarray,
    density: np.ndarray | None,
    bound: np.ndarray,
    G: float,
    *,
    seed: int = -1,
    iterations: int = 0,
    converged: bool = True,
    satellite_density: float | None = None,
    planet_density: float | None = None,
    max_iterations: int = 100,
) -> Remnant:
    """Split the particles ``bound`` to a remnant into the remnant (r_eq < R) and what orbits
    it (r_eq > R), with r_eq = L_z^2 / (G M) about the remnant's centre of mass along the
    bound material's angular momentum axis and R the radius of a sphere of the remnant's
    mass at its mass-weighted mean density, or at ``planet_density`` (see the package
    docstring), iterated from the bound material's half-mass radius."""
    index = np.flatnonzero(bound)
    x, v, m = position[index], velocity[index], mass[index]
    rho = None if density is None else density[index]
    centre, centre_velocity, total = centre_of_mass(x, v, m)
    radius = mass_radius(np.linalg.norm(x - centre, axis=1), m, 0.5)
    body = np.ones(len(index), bool)
    radius_from = "the given planet density" if planet_density else "mean density"
    split = False
    for _ in range(max_iterations):
        r_eq = equivalent_circular_orbit(x - centre, v - centre_velocity, m, G * total)
        new_body = r_eq < radius
        if not new_body.any():
            new_body = np.ones(len(index), bool)  # nothing inside: the whole bound set is the remnant
        if planet_density:
            new_radius = sphere_radius(float(m[new_body].sum()), planet_density)
        else:
            new_radius = mean_density_radius(m[new_body], None if rho is None else rho[new_body])
        if new_radius is None:
            radius_from = f"{DISK_FALLBACK_FRACTION:.0%} of the mass"
            c, _, _ = centre_of_mass(x[new_body], v[new_body], m[new_body])
            new_radius = mass_radius(np.linalg.norm(x[new_body] - c, axis=1), m[new_body], DISK_FALLBACK_FRACTION)
        split = np.array_equal(new_body, body) and new_radius == radius
        body, radius = new_body, new_radius
        centre, centre_velocity, total = centre_of_mass(x[body], v[body], m[body])
        if split:
            break
    r_eq = equivalent_circular_orbit(x - centre, v - centre_velocity, m, G * total)
    L, inertia, period = spin(x[body], v[body], m[body], centre, centre_velocity)
    mean_density = total / (4.0 / 3.0 * math.pi * radius**3)
    roche = ROCHE_FLUID * radius * (mean_density / (satellite_density or mean_density)) ** (1.0 / 3.0)
    body_mask = np.zeros(len(mass), bool)
    body_mask[index[body]] = True
    all_r_eq = np.full(len(mass), np.nan)
    all_r_eq[index] = r_eq
    return Remnant(
        bound=bound.copy(),
        body=body_mask,
        seed=seed,
        mass=float(m[body].sum()),
        bound_mass=float(m.sum()),
        radius=radius,
        radius_from=radius_from,
        centre=centre,
        velocity=centre_velocity,
        spin=L,
        inertia=inertia,
        period=period,
        roche_radius=roche,
        orbiting_mass=float(m[~body].sum()),
        orbiting_above_roche=float(m[~body & (r_eq > roche)].sum()),
        r_eq=all_r_eq,
        iterations=iterations,
        converged=converged and split,
    )


def equivalent_circular_orbit(dx: np.ndarray, dv: np.ndarray, mass: np.ndarray, GM: float) -> np.ndarray:
    """r_eq = L_z^2 / (G M) of each particle, L_z its specific angular momentum along the
    axis of the particles' total angular momentum (z when that is zero), for positions and
    velocities relative to the central body's centre of mass."""
    h = np.cross(dx, dv)
    L = mass @ h
    size = np.linalg.norm(L)
    axis = L / size if size > 0 else np.array([0.0, 0.0, 1.0])
    return (h @ axis) ** 2 / GM
