"""A whole snapshot: each particle's class (largest remnant, disk, second remnant, ejecta),
the mass of each class by material and by body of origin, the mixing fractions (iron in the
disk, impactor in the remnant's mantle and in the disk) and :func:`analyse`, which finds
the remnants (sim/analyse/remnant.py) and puts it all in an :class:`Analysis`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from .origin import body_of_origin
from .remnant import Remnant, direct_potential, find_remnant, split_orbiting

# Class of each particle (the class ids of the analysis recording).
LARGEST, DISK, SECOND, EJECTA = 1, 2, 3, 4
CLASS_NAMES = {LARGEST: "largest remnant", DISK: "disk", SECOND: "second remnant", EJECTA: "ejecta"}
CLASS_DESCRIPTIONS = {
    LARGEST: "largest remnant: bound to it, equivalent circular orbit inside its radius",
    DISK: "disk: bound to the largest remnant, equivalent circular orbit outside its radius",
    SECOND: "second remnant: bound to it (with what orbits it)",
    EJECTA: "ejecta: bound to neither remnant",
}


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
        from ..eos.materials import CORE_MATERIALS

        total = self.class_mass(label)
        iron = sum(mass for name, mass in self.composition.get(label, {}).items() if name in CORE_MATERIALS)
        return iron / total if total > 0 else math.nan

    def impactor_fraction(self, label: int, mantle: bool = False) -> float:
        """The fraction of a class's mass that started in the impactor (body 1); with mantle,
        of its mantle's mass (every material but the core ones): how much impactor rock
        mixed into it.  NaN if the bodies of origin are unknown or there is no such mass."""
        from ..eos.materials import CORE_MATERIALS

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
    from ..eos.materials import material_name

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
