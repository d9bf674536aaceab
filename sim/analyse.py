"""What the collision made: the bound remnants of a snapshot, the disk orbiting the largest
one and the ejecta, with their masses, compositions and spins (``planetsim analyse DIR``).

The core is plain functions of numpy arrays in code units (positions, velocities, masses,
densities, potentials, G); only :func:`analyse_snapshot_file` and the run functions at the
end touch files.

Definitions, and where they come from
-------------------------------------
*Bound remnant* (Marcus et al. 2009; Carter et al. 2018, whose procedure is the one in
Carter's BoundMass C code and its Python port ``planetboundmass`` by J. Dou): start from the
particle at the lowest gravitational potential, with its mass, position and velocity as the
remnant's; a particle is bound to the remnant when its kinetic energy relative to the
remnant's centre of mass is less than the potential energy of a point of the remnant's mass
at that centre, ``1/2 |v - v_c|^2 < G M / |x - x_c|``; the remnant's mass, centre and
velocity are recomputed from the bound particles and the test repeated (every particle is
tested again, so one can leave) until the set stops changing.  The second remnant is grown
the same way from the lowest potential among the particles not bound to the largest.  A
seed that binds fewer than ``min_particles`` particles is a fast particle passing through
a potential well, not a remnant; it is set aside and the next lowest potential tried, as
Carter's code does.  The point-mass test needs the remnant's internal velocities to be
small against the escape speed from a few particle spacings, true of fluid (SPH) bodies,
whose motion is ordered, and not of a collisionless cluster with a virial velocity
dispersion, where growth from one particle stalls.

*Remnant, disk and ejecta* (Canup 2004, following Canup & Asphaug 2001): the bound
material splits into the planet and what orbits it by the radius of the equivalent circular
orbit, ``r_eq = L_z^2 / (G M)``, with ``L_z`` the particle's specific angular momentum about
the remnant's centre along the spin axis of the bound material and ``M`` the remnant's mass:
a bound particle with ``r_eq < R`` (the remnant's radius) belongs to the remnant (it falls
back onto it, however far out it is now), one with ``r_eq > R`` orbits it (the disk).
Remnant and ``R`` are iterated, from the half-mass radius of the bound material, until the
remnant stops changing.

Canup's planet radius comes from the planet's mass and an assumed mean density.  planetsim's
bodies have no fixed density (gaseous polytropes, hot remnants), so ``R`` here is the radius
of a sphere of the remnant's mass at its mass-weighted mean SPH density,
``R = (3 M / (4 pi <rho>))^(1/3)`` with ``<rho> = sum m_i rho_i / M``.  It is exact for a
uniform body, 0.85 of the radius of an n = 1 polytrope and about 0.93 of an Earth-like
planet (a third of the mass in a core at 12 g/cm^3, the rest at 4.4): a centrally condensed
body is denser where most of its mass is.  And a hot, tenuous envelope, which holds little
mass but most of the volume, hardly moves it: at the end of the impact demo (3000
particles, t = 12) the outer 10% of the remnant's particles fill 94% of its SPH volume, and
the radius of that volume, ``(3 / (4 pi) sum m_i / rho_i)^(1/3)``, is 4.6, against 1.2 from
the mean density and a half-mass radius of 0.97.  ``planet_density``
(``--planet-density``) is Canup's choice instead: ``R`` from the mass and that density.
Where the snapshot has no positive densities (gravity-only runs), ``R`` is the radius about
the centre of mass that holds 95% of the remnant's mass.

The Roche radius is the fluid one, ``a_R = 2.456 R (rho_remnant / rho_satellite)^(1/3)``
with ``rho_remnant = 3 M / (4 pi R^3)``: 2.456 R for a satellite as dense as the remnant
(the default), Canup's 2.9 Earth radii for lunar against Earth's density
(``--satellite-density``).  The disk's mass above it is that of the particles with
``r_eq > a_R``.

*Ejecta* is what is bound to neither remnant.  The second remnant's orbiting material is
reported, and coloured, with it.  A bound satellite or binary companion of the largest
remnant is orbiting material, that is disk, by these definitions, as by Canup's.  The
procedures were taken from code (Carter's BoundMass and its port) and the papers as later
work describes them; the papers' own text was not at hand here.

*Spin*: the angular momentum ``L = sum m (x - x_c) x (v - v_c)`` of the remnant's particles
about its centre of mass, the moment of inertia ``I`` about the axis of ``L`` through it,
and the period ``2 pi I / |L|`` (a rigid body's; for a remnant still rotating
differentially, a mean).

*Potential*: the snapshot's Potentials when gravity was on; otherwise a direct sum over all
pairs in float32, softened by half the median smoothing length (``direct_potential``: 49 s
per 1e10 pairs on 2 quiet cores, so about 50 s at 1e5 particles; the command line refuses
above ``MAX_DIRECT_POTENTIAL`` = 2e5 particles, about 3.5 minutes).  It only chooses the
seeds.
"""

from __future__ import annotations

import csv
import math
import re
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

M_EARTH_KG = 5.9722e24
ROCHE_FLUID = 2.456  # a_R / R for a fluid satellite of the planet's density (Chandrasekhar)
DISK_FALLBACK_FRACTION = 0.95  # R without densities: the radius holding this fraction of the remnant's mass
MAX_DIRECT_POTENTIAL = 200_000  # particles; above it the command line asks for snapshots with Potentials

# Class of each particle (the class ids of the analysis recording).
LARGEST, DISK, SECOND, EJECTA = 1, 2, 3, 4
CLASS_NAMES = {LARGEST: "largest remnant", DISK: "disk", SECOND: "second remnant", EJECTA: "ejecta"}
CLASS_DESCRIPTIONS = {
    LARGEST: "largest remnant: bound to it, equivalent circular orbit inside its radius",
    DISK: "disk: bound to the largest remnant, equivalent circular orbit outside its radius",
    SECOND: "second remnant: bound to it (with what orbits it)",
    EJECTA: "ejecta: bound to neither remnant",
}
SNAPSHOT_NAME = re.compile(r"^snapshot_(\d+)\.hdf5$")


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
    mass at its mass-weighted mean density, or at ``planet_density`` (see the module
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


# -- a whole snapshot ----------------------------------------------------------------------


@dataclass
class Analysis:
    """What one snapshot holds: the two largest remnants, the disk, the ejecta."""

    time: float
    G: float
    total_mass: float
    largest: Remnant | None
    second: Remnant | None
    labels: np.ndarray  # class of each particle: LARGEST, DISK, SECOND, EJECTA
    potential_from: str
    composition: dict[int, dict[str, float]] = field(default_factory=dict)  # class -> material name -> mass
    origin: dict[int, dict[int, float]] = field(default_factory=dict)  # class -> body_id -> mass (if known)
    origin_from: str = ""  # where the bodies of origin come from; "": unknown
    mixing: dict[int, dict[int, dict[str, float]]] = field(default_factory=dict)  # class -> body_id -> material -> mass

    @property
    def n(self) -> int:
        return len(self.labels)

    def class_mass(self, label: int) -> float:
        return float(sum(self.composition.get(label, {}).values()))

    @property
    def ejecta_mass(self) -> float:
        return self.class_mass(EJECTA)

    def iron_fraction(self, label: int) -> float:
        """The fraction of a class's mass in core materials (CORE_MATERIALS); NaN if it is empty."""
        from .eos.materials import CORE_MATERIALS

        total = self.class_mass(label)
        iron = sum(mass for name, mass in self.composition.get(label, {}).items() if name in CORE_MATERIALS)
        return iron / total if total > 0 else math.nan

    def impactor_fraction(self, label: int, mantle: bool = False) -> float:
        """The fraction of a class's mass that started in the impactor (body 1); with mantle,
        of its mantle's mass (every material but the core ones): how much impactor rock
        mixed into it.  NaN if the bodies of origin are unknown or there is no such mass."""
        from .eos.materials import CORE_MATERIALS

        if not self.origin_from:
            return math.nan
        by_body = self.mixing.get(label, {})
        counted = {
            body: sum(mass for name, mass in masses.items() if not (mantle and name in CORE_MATERIALS))
            for body, masses in by_body.items()
        }
        total = sum(counted.values())
        return counted.get(1, 0.0) / total if total > 0 else math.nan


def classify(n: int, largest: Remnant | None, second: Remnant | None) -> np.ndarray:
    labels = np.full(n, EJECTA, np.int8)
    if second is not None:
        labels[second.bound] = SECOND
    if largest is not None:
        labels[largest.orbiting] = DISK
        labels[largest.body] = LARGEST
    return labels


def mass_by(labels: np.ndarray, keys: np.ndarray, mass: np.ndarray) -> dict[int, dict[int, float]]:
    """{label: {key: mass}} for every label of CLASS_NAMES and every key present."""
    out = {}
    for label in CLASS_NAMES:
        selected = labels == label
        out[label] = {int(k): float(mass[selected & (keys == k)].sum()) for k in np.unique(keys)}
    return out


def analyse(
    data: dict,
    G: float,
    *,
    satellite_density: float | None = None,
    planet_density: float | None = None,
    min_particles: int = 10,
    body_ranges: list[tuple[int, int]] | None = None,
) -> Analysis:
    """Analyse one snapshot's arrays (read_snapshot's dict: position, velocity, mass, and
    optionally density, potential, material_id, body_id, id, time) with G in its code
    units; the bodies of origin from ``body_ranges`` (particle IDs) or the BodyIDs."""
    from .eos.materials import material_name

    position = np.asarray(data["position"], np.float64)
    velocity = np.asarray(data["velocity"], np.float64)
    mass = np.asarray(data["mass"], np.float64)
    n = len(mass)
    density = data.get("density")
    density = None if density is None else np.asarray(density, np.float64)
    if data.get("potential") is not None and np.any(data["potential"] != 0):  # all zero: gravity was off
        potential, potential_from = np.asarray(data["potential"], np.float64), "the snapshot's Potentials"
    else:  # softened by half the median smoothing length: coincident particles do not make a seed
        h = data.get("smoothing_length")
        softening = 0.5 * float(np.median(h)) if h is not None and len(h) else 0.0
        potential = direct_potential(position, mass, G, softening, dtype=np.float32)
        potential_from = "a direct sum (no Potentials in the snapshot)"

    def remnant(available: np.ndarray | None) -> Remnant | None:
        found = find_remnant(position, velocity, mass, potential, G, available, min_particles=min_particles)
        if found is None:
            return None
        bound, seed, iterations, converged = found
        return split_orbiting(
            position,
            velocity,
            mass,
            density,
            bound,
            G,
            seed=seed,
            iterations=iterations,
            converged=converged,
            satellite_density=satellite_density,
            planet_density=planet_density,
        )

    largest = remnant(None)
    second = remnant(~largest.bound) if largest is not None else None
    labels = classify(n, largest, second)
    material_id = np.asarray(data.get("material_id", np.zeros(n, np.int32)))
    by_material = mass_by(labels, material_id, mass)
    composition = {
        label: {material_name(k): value for k, value in sorted(masses.items())} for label, masses in by_material.items()
    }
    bodies, origin_from = body_of_origin(data, body_ranges)
    origin = mass_by(labels, bodies, mass) if bodies is not None else {}
    mixing = {}
    if bodies is not None:
        for body in np.unique(bodies):
            from_body = bodies == body
            for label, masses in mass_by(labels[from_body], material_id[from_body], mass[from_body]).items():
                mixing.setdefault(label, {})[int(body)] = {material_name(k): v for k, v in sorted(masses.items())}
    return Analysis(
        time=float(data.get("time", 0.0)),
        G=G,
        total_mass=float(mass.sum()),
        largest=largest,
        second=second,
        labels=labels,
        potential_from=potential_from,
        composition=composition,
        origin=origin,
        origin_from=origin_from,
        mixing=mixing,
    )


def parse_body_ranges(text: str) -> list[tuple[int, int]]:
    """'0:50000,50000:60000' -> [(0, 50000), (50000, 60000)]: the particle IDs of body 0, 1,
    ... as half-open ranges; SceneError (one line) unless they are ordered and apart."""
    from .vocabulary import SceneError

    ranges = []
    for part in text.split(","):
        try:
            start, stop = (int(v) for v in part.split(":"))
        except ValueError:
            raise SceneError(
                f"--body-ranges {text}: {part!r} is not START:STOP (particle IDs, STOP excluded)"
            ) from None
        if not 0 <= start < stop or (ranges and start < ranges[-1][1]):
            raise SceneError(
                f"--body-ranges {text}: {part} must start at or after the range before it and end after it"
            )
        ranges.append((start, stop))
    return ranges


def body_of_origin(data: dict, body_ranges: list[tuple[int, int]] | None = None):
    """(each particle's body, where that comes from): from contiguous particle-ID ranges
    when given (body k holds the IDs of the k-th range), else the snapshot's BodyIDs;
    (None, "") when neither is there: the body of origin is unknown (SWIFT's own
    snapshots carry no BodyIDs)."""
    from .vocabulary import SceneError

    if body_ranges:
        ids = np.asarray(data.get("id", np.arange(len(data["mass"]))))
        body = np.full(len(ids), -1, np.int32)
        for k, (start, stop) in enumerate(body_ranges):
            body[(ids >= start) & (ids < stop)] = k
        outside = ids[body < 0]
        if len(outside):
            raise SceneError(
                f"--body-ranges: {len(outside)} particles have IDs in no range (IDs {outside.min()} to {outside.max()})"
            )
        return body, "the particle-ID ranges " + ", ".join(f"{a}:{b}" for a, b in body_ranges)
    if data.get("body_id") is not None and data.get("has_body_ids", True):
        return np.asarray(data["body_id"]), "the snapshot's BodyIDs"
    return None, ""


# -- files ---------------------------------------------------------------------------------


@dataclass(frozen=True)
class SnapshotUnits:
    """The code units of a snapshot (from its SWIFT Units group)."""

    length_m: float
    mass_kg: float
    time_s: float

    @property
    def G(self) -> float:
        from .units import Units

        return Units(self.length_m, self.mass_kg, self.time_s).gravitational_constant

    @property
    def mass_is_earth(self) -> bool:
        return abs(self.mass_kg / M_EARTH_KG - 1.0) < 1e-3


def read_units(path: str | Path) -> SnapshotUnits:
    """The code units of a snapshot; SceneError when it has none."""
    import h5py

    from .vocabulary import SceneError

    try:
        with h5py.File(path, "r") as f:
            attrs = dict(f["Units"].attrs) if "Units" in f else {}
    except (OSError, ValueError) as error:
        raise SceneError(f"snapshot '{path}': cannot open as HDF5 ({error})") from None
    keys = ("Unit length in cgs (U_L)", "Unit mass in cgs (U_M)", "Unit time in cgs (U_t)")
    try:
        length_cm, mass_g, time_s = (float(np.ravel(attrs[k])[0]) for k in keys)
    except (KeyError, IndexError, TypeError, ValueError):
        raise SceneError(f"snapshot '{path}': no Units group with {', '.join(keys)}: cannot work out G") from None
    if not all(math.isfinite(u) and u > 0 for u in (length_cm, mass_g, time_s)):
        raise SceneError(f"snapshot '{path}': Units must be finite and > 0")
    return SnapshotUnits(length_cm / 100.0, mass_g / 1000.0, time_s)


def check_snapshot(path: str | Path) -> None:
    """Open a snapshot and look for its particles and units without reading them (SceneError
    otherwise): a run's snapshots are checked before the first is analysed."""
    import h5py

    from .vocabulary import SceneError

    read_units(path)
    with h5py.File(path, "r") as f:
        if "PartType0" not in f:
            raise SceneError(f"snapshot '{path}': no PartType0 group")


def snapshot_files(directory: str | Path) -> list[tuple[int, Path]]:
    """(step, path) of every snapshot_NNNN.hdf5 in the directory, by step."""
    found = []
    for path in Path(directory).iterdir():
        match = SNAPSHOT_NAME.match(path.name)
        if match and path.is_file():
            found.append((int(match.group(1)), path))
    return sorted(found)


def analyse_snapshot_file(path: str | Path, **options) -> tuple[Analysis, SnapshotUnits, dict]:
    """Read and analyse one snapshot: (analysis, units, the arrays read); SceneError if it
    does not read (or has no Potentials and more than MAX_DIRECT_POTENTIAL particles)."""
    from .snapshot import read_snapshot
    from .vocabulary import SceneError

    data = read_snapshot(path)
    units = read_units(path)
    if data.get("potential") is None and len(data["mass"]) > MAX_DIRECT_POTENTIAL:
        raise SceneError(
            f"snapshot '{path}': no Potentials and {len(data['mass'])} particles, more than the direct sum's "
            f"{MAX_DIRECT_POTENTIAL} (about {len(data['mass']) ** 2 * 5e-9 / 60:.0f} minutes); run with gravity on"
        )
    return analyse(data, units.G, **options), units, data


# -- reporting -----------------------------------------------------------------------------


def _mass(value: float, units: SnapshotUnits) -> str:
    text = f"{value:.6g}"
    if not units.mass_is_earth:
        text += f" ({value * units.mass_kg / M_EARTH_KG:.4g} M_earth)"
    return text


def _period(value: float, units: SnapshotUnits) -> str:
    if not math.isfinite(value):
        return "no spin"
    return f"{value:.5g} [code time] = {value * units.time_s / 3600.0:.4g} h"


def format_table(analysis: Analysis, units: SnapshotUnits, name: str = "") -> str:
    """The short table ``planetsim analyse`` prints."""
    mass_unit = "M_earth" if units.mass_is_earth else f"code mass = {units.mass_kg:.4g} kg"
    lines = [
        f"{name}: t = {analysis.time:.6g} [code time] = {analysis.time * units.time_s:.6g} s, {analysis.n} particles, "
        f"total mass {_mass(analysis.total_mass, units)}",
        f"masses in [{mass_unit}], lengths in [code length = {units.length_m:.4g} m]; G = {analysis.G:.6g} in code "
        f"units; seeds from {analysis.potential_from}",
        "",
    ]
    rows = []
    for title, remnant in (("largest remnant", analysis.largest), ("second remnant", analysis.second)):
        if remnant is None:
            rows.append((title, "none found"))
            continue
        rows += [
            (title, f"{_mass(remnant.mass, units)}  ({remnant.particles} particles)"),
            ("  bound, with what orbits it", _mass(remnant.bound_mass, units)),
            ("  radius R", f"{remnant.radius:.5g} (from {remnant.radius_from})"),
            ("  spin angular momentum |L|", f"{np.linalg.norm(remnant.spin):.5g} [code mass length^2 / time]"),
            ("  spin period", _period(remnant.period, units)),
        ]
        if not remnant.converged:
            rows.append(
                ("  WARNING", f"not converged: the bound set ({remnant.iterations} iterations) or the disk split")
            )
        if remnant is analysis.largest:
            rows += [
                ("disk (bound, r_eq > R)", _mass(remnant.orbiting_mass, units)),
                (f"  above the Roche radius {remnant.roche_radius:.4g}", _mass(remnant.orbiting_above_roche, units)),
            ]
    rows.append(("ejecta (bound to neither)", _mass(analysis.ejecta_mass, units)))
    width = max(len(r[0]) for r in rows)
    lines += [f"{label:<{width}}  {value}" for label, value in rows]
    materials = sorted({name for masses in analysis.composition.values() for name in masses})
    heads = [CLASS_NAMES[c] for c in CLASS_NAMES]
    lines += ["", "composition (mass by material):"]
    first = max([len("material")] + [len(m) for m in materials])
    lines.append(f"  {'material':<{first}}  " + "  ".join(f"{h:>15}" for h in heads))
    for material in materials:
        cells = [f"{analysis.composition[c].get(material, 0.0):>15.6g}" for c in CLASS_NAMES]
        lines.append(f"  {material:<{first}}  " + "  ".join(cells))
    if not analysis.origin_from:
        unknown = (
            "by body of origin: unknown (the snapshot has no BodyIDs; give the bodies' particle IDs with "
            "--body-ranges START:STOP,START:STOP)"
        )
        lines += ["", unknown]
    elif analysis.origin:
        lines += ["", f"by body of origin (mass; from {analysis.origin_from}):"]
        for body in sorted({b for masses in analysis.origin.values() for b in masses}):
            cells = [f"{analysis.origin[c].get(body, 0.0):>15.6g}" for c in CLASS_NAMES]
            lines.append(f"  {_body_name(body):<{first}}  " + "  ".join(cells))
    mixing = [("iron in the disk", analysis.iron_fraction(DISK))]
    if analysis.origin_from:
        mixing[:0] = [
            ("impactor in the largest remnant's mantle", analysis.impactor_fraction(LARGEST, mantle=True)),
            ("impactor in the disk", analysis.impactor_fraction(DISK)),
        ]
    lines += ["", "mixing (fractions of mass; nan: none of it):"]
    lines += [f"  {name:<40}  {value:.4g}" for name, value in mixing]
    return "\n".join(lines)


def _body_name(body: int) -> str:
    return {0: "target", 1: "impactor"}.get(body, f"body {body}")


PREFIX = {LARGEST: "lr", DISK: "disk", SECOND: "slr", EJECTA: "ejecta"}


def csv_row(step: int, analysis: Analysis, units: SnapshotUnits) -> dict[str, float]:
    """One row of analysis.csv: column name (with its units) -> value."""
    nan = math.nan
    row = {
        "step": step,
        "time [code time]": analysis.time,
        "time [s]": analysis.time * units.time_s,
        "particles": analysis.n,
        "total_mass [code mass]": analysis.total_mass,
    }
    for prefix, remnant in (("lr", analysis.largest), ("slr", analysis.second)):
        row[f"{prefix}_mass [code mass]"] = remnant.mass if remnant else 0.0
        row[f"{prefix}_bound_mass [code mass]"] = remnant.bound_mass if remnant else 0.0
        row[f"{prefix}_particles"] = remnant.particles if remnant else 0
        row[f"{prefix}_radius [code length]"] = remnant.radius if remnant else nan
        spin_L = float(np.linalg.norm(remnant.spin)) if remnant else nan
        row[f"{prefix}_spin_L [code mass code length^2 / code time]"] = spin_L
        row[f"{prefix}_spin_period [code time]"] = remnant.period if remnant else nan
        row[f"{prefix}_spin_period [h]"] = remnant.period * units.time_s / 3600.0 if remnant else nan
        if prefix == "lr":
            row["disk_mass [code mass]"] = remnant.orbiting_mass if remnant else 0.0
            row["disk_mass_above_roche [code mass]"] = remnant.orbiting_above_roche if remnant else 0.0
            row["roche_radius [code length]"] = remnant.roche_radius if remnant else nan
    row["ejecta_mass [code mass]"] = analysis.ejecta_mass
    for label, masses in analysis.composition.items():
        for material, value in masses.items():
            row[f"{PREFIX[label]}_mass {material} [code mass]"] = value
    for label, masses in analysis.origin.items():
        for body, value in masses.items():
            row[f"{PREFIX[label]}_mass from {_body_name(body)} [code mass]"] = value
    row["lr_mantle_impactor_fraction"] = analysis.impactor_fraction(LARGEST, mantle=True)
    row["disk_impactor_fraction"] = analysis.impactor_fraction(DISK)
    row["disk_iron_fraction"] = analysis.iron_fraction(DISK)
    return row


def write_csv(rows: list[dict], path: Path) -> None:
    """Write rows (csv_row dicts) with the union of their columns, in first-seen order; a
    column a row lacks (a material absent from that snapshot) is 0."""
    columns: list[str] = []
    for row in rows:
        columns += [c for c in row if c not in columns]
    with open(path, "w", newline="") as f:
        writer = csv.writer(f)
        writer.writerow(columns)
        for row in rows:
            writer.writerow([_cell(row.get(c, 0.0)) for c in columns])


def _cell(value) -> str:
    """Integers as integers, floats to full precision (repr round-trips)."""
    if isinstance(value, (int, np.integer)) and not isinstance(value, bool):
        return str(int(value))
    return repr(float(value))


def plot(rows: list[dict], path: Path, title: str = "") -> bool:
    """analysis.png: the masses and the spin period against time; False without matplotlib."""
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        return False
    t = [r["time [code time]"] for r in rows]
    figure, (masses, period) = plt.subplots(2, 1, figsize=(8, 7), sharex=True)
    for column, label in (
        ("lr_mass [code mass]", "largest remnant"),
        ("disk_mass [code mass]", "disk (r_eq > R)"),
        ("disk_mass_above_roche [code mass]", "disk above the Roche radius"),
        ("slr_mass [code mass]", "second remnant"),
        ("ejecta_mass [code mass]", "ejecta (unbound)"),
    ):
        masses.plot(t, [r[column] for r in rows], marker="o", ms=3, label=label)
    masses.set_ylabel("mass [code mass]")
    masses.set_yscale("symlog", linthresh=1e-4 * max(r["total_mass [code mass]"] for r in rows))
    masses.legend(fontsize=8, loc="center right")
    masses.grid(alpha=0.3)
    masses.set_title(title or "What the collision made")
    period.plot(t, [r["lr_spin_period [code time]"] for r in rows], marker="o", ms=3, label="largest remnant")
    period.plot(t, [r["slr_spin_period [code time]"] for r in rows], marker="o", ms=3, label="second remnant")
    period.set_ylabel("spin period [code time]")
    period.set_xlabel("time [code time]")
    period.legend(fontsize=8)
    period.grid(alpha=0.3)
    figure.tight_layout()
    figure.savefig(path, dpi=110, format="png")
    plt.close(figure)
    return True


CLASS_RGB = {  # Okabe-Ito: distinguishable with the common colour-vision deficiencies
    LARGEST: (0, 114, 178),  # blue
    DISK: (230, 159, 0),  # orange
    SECOND: (0, 158, 115),  # bluish green
    EJECTA: (213, 94, 0),  # vermillion
}


# -- the command: one snapshot, or every snapshot of a run ---------------------------------

OUTPUTS = ("analysis.csv", "analysis.png", "analysis.rrd")


def select_snapshots(directory: str | Path, snapshot: str | None = None, every: bool = False) -> list[tuple[int, Path]]:
    """The snapshots to analyse: ``snapshot`` (a path, or a name in the directory), every
    snapshot_NNNN.hdf5 of the directory (of a run folder: those its manifest names), or the
    last one; SceneError when there is none."""
    from .vocabulary import SceneError

    directory = Path(directory)
    if not directory.is_dir():
        raise SceneError(f"{directory}: no such directory")
    if snapshot is not None:
        path = Path(snapshot)
        if not path.is_file() and (directory / snapshot).is_file():
            path = directory / snapshot
        if not path.is_file():
            raise SceneError(f"--snapshot {snapshot}: no such file")
        match = SNAPSHOT_NAME.match(path.name)
        return [(int(match.group(1)) if match else -1, path)]
    from .rundir import MANIFEST, RunFolder

    if (directory / MANIFEST).exists():  # a run folder: only the snapshots its run wrote
        files = RunFolder.open(directory, "analyse").snapshots()
        if not files:
            raise SceneError(f"{directory}: its run has written no snapshot yet")
    else:  # a folder of snapshots from elsewhere (SWIFT's, say)
        files = snapshot_files(directory)
        if not files:
            raise SceneError(f"{directory}: no snapshot_NNNN.hdf5 in it")
    return files if every else files[-1:]


def series_values(analysis: Analysis, units: SnapshotUnits) -> dict[str, float]:
    """The quantities of the analysis recording's plots (code units)."""
    largest, second = analysis.largest, analysis.second
    period = largest.period if largest and math.isfinite(largest.period) else math.nan
    return {
        "analysis/largest/largest remnant": largest.mass if largest else 0.0,
        "analysis/largest/bound to it": largest.bound_mass if largest else 0.0,
        "analysis/others/disk": largest.orbiting_mass if largest else 0.0,
        "analysis/others/disk above Roche": largest.orbiting_above_roche if largest else 0.0,
        "analysis/others/second remnant": second.mass if second else 0.0,
        "analysis/others/ejecta": analysis.ejecta_mass,
        "analysis/spin_period/largest remnant": period,
    }


RECORDING_PLOTS = {
    "analysis/largest": "Largest remnant [code mass]",
    "analysis/others": "Disk, second remnant, ejecta [code mass]",
    "analysis/spin_period": "Spin period [code time]",
}


def time_table(rows: list[dict], last: int = 12) -> str:
    """The numbers against time, to see whether they have converged (the last rows)."""
    columns = [
        ("step", "step", "d"),
        ("time [code time]", "t", ".5g"),
        ("lr_mass [code mass]", "largest", ".6g"),
        ("disk_mass [code mass]", "disk", ".5g"),
        ("disk_mass_above_roche [code mass]", "disk>Roche", ".5g"),
        ("slr_mass [code mass]", "second", ".5g"),
        ("ejecta_mass [code mass]", "ejecta", ".5g"),
        ("lr_spin_period [code time]", "P_largest", ".5g"),
    ]
    shown = rows[-last:]
    lines = ["  ".join(f"{head:>11}" for _, head, _ in columns)]
    for row in shown:
        lines.append("  ".join(f"{row[key]:>11{fmt}}" for key, _, fmt in columns))
    more = f" (the last {last} of {len(rows)})" if len(rows) > last else ""
    return f"masses [code mass] and spin period [code time] against time{more}:\n" + "\n".join(lines)


def analyse_run(
    directory: str | Path,
    files: list[tuple[int, Path]],
    *,
    log=lambda line: None,
    **options,
) -> tuple[list[dict], Analysis, SnapshotUnits, bool]:
    """Analyse every snapshot of ``files`` and write DIR/analysis.csv, analysis.png (when
    matplotlib is installed) and analysis.rrd, each through a temporary file renamed at the
    end, so a snapshot that does not read leaves nothing written.  Returns the CSV rows, the
    last analysis, its units and whether the plot was written."""
    from viewer import ClassRecording, recording_is_complete

    from .files import StorageError, partial_path, publish

    directory = Path(directory)
    temporary = {name: partial_path(directory / name) for name in OUTPUTS}
    classes = {label: (CLASS_NAMES[label], CLASS_RGB[label]) for label in CLASS_NAMES}
    legend = "\n".join(f"- {CLASS_DESCRIPTIONS[label]}" for label in CLASS_NAMES) + (
        "\n\nr_eq = L_z^2 / (G M): the radius of the circular orbit with the particle's angular momentum "
        "(Canup 2004). Definitions: sim/analyse.py."
    )
    for _, path in files:  # a broken file stops the command before any work or progress line
        check_snapshot(path)
    recording = None
    rows: list[dict] = []
    try:
        for k, (step, path) in enumerate(files):
            analysis, units, data = analyse_snapshot_file(path, **options)
            if recording is None:
                recording = ClassRecording(
                    temporary["analysis.rrd"],
                    classes,
                    recording_name=f"{directory.name} analysis",
                    time_unit_s=units.time_s,
                    title="What each particle belongs to",
                    legend=legend,
                    plots=RECORDING_PLOTS,
                )
            rows.append(csv_row(step, analysis, units))
            recording.log_frame(step, analysis.time, data["position"], analysis.labels)
            recording.log_scalars(step, analysis.time, series_values(analysis, units))
            log(f"analysed {path.name} ({k + 1}/{len(files)}): t = {analysis.time:.6g}")
        recording.close()
        if not recording_is_complete(temporary["analysis.rrd"]):  # Rerun logs a failed write, raises nothing
            raise StorageError(directory / "analysis.rrd", "the recording could not be written to its end")
        try:
            write_csv(rows, temporary["analysis.csv"])
            plotted = plot(rows, temporary["analysis.png"], title=f"{directory.name}: what the collision made")
        except OSError as error:
            raise StorageError(directory, error) from None
        for name in OUTPUTS:
            if temporary[name].exists():
                publish(temporary[name], directory / name)
        if not plotted:
            (directory / "analysis.png").unlink(missing_ok=True)  # an older plot would not match the CSV
    finally:
        if recording is not None:
            recording.close()
        for path in temporary.values():
            path.unlink(missing_ok=True)
    return rows, analysis, units, plotted
