"""Two polytropes on a collision orbit (``type = "impact"``), in their centre-of-mass frame."""

from __future__ import annotations

import numpy as np

from ..initial_conditions import InitialConditions, PolytropeProfile, impact_orbit, polytrope_body
from ..vocabulary import Key, SceneError, positive, unit_interval_open
from .problem import Problem

SCHEMA = {
    "particles": Key("int", 30000, "total particle count, split between the bodies by mass", positive),
    "target_mass": Key("float", 1.0, "target mass [mass]", positive),
    "target_radius": Key("float", 1.0, "target radius [length]", positive),
    "impactor_mass": Key("float", 0.5, "impactor mass [mass]", positive),
    "impactor_radius": Key("float", 0.8, "impactor radius [length]", positive),
    "polytropic_index": Key(
        "float",
        1.0,
        "both bodies are polytropes of this index n [1]",
        lambda v: None if 0 <= v < 5 else "must be in [0, 5)",
    ),
    "speed": Key("float", 1.0, "relative speed at contact, in units of the mutual escape speed [1]", positive),
    "impact_parameter": Key("float", 0.5, "b = sin(impact angle) at contact [1]", unit_interval_open),
    "separation": Key(
        "float",
        1.5,
        "initial distance of the centres, in units of R_target + R_impactor [1]",
        lambda v: None if v > 1 else "must be > 1 (bodies apart)",
    ),
    "placement": Key(
        "str",
        "lattice",
        "particle placement: radially stretched FCC lattice, or random",
        choices=("lattice", "random"),
    ),
}


def build(scene, ic, eos, G, rng) -> InitialConditions:
    total = ic.target_mass + ic.impactor_mass
    n_target = int(round(ic.particles * ic.target_mass / total))
    n_impactor = ic.particles - n_target
    if n_target < 1 or n_impactor < 1:
        raise SceneError(f"initial_conditions.particles = {ic.particles}: too few to give both bodies a particle")
    bodies = []
    for n, mass, radius in (
        (n_target, ic.target_mass, ic.target_radius),
        (n_impactor, ic.impactor_mass, ic.impactor_radius),
    ):
        profile = PolytropeProfile(mass, radius, ic.polytropic_index, G)
        bodies.append(polytrope_body(n, profile, eos, scene.hydro.eta, ic.placement, rng))
    relative_x, relative_v, t_contact, v_esc = impact_orbit(
        ic.target_mass,
        ic.target_radius,
        ic.impactor_mass,
        ic.impactor_radius,
        ic.speed,
        ic.impact_parameter,
        ic.separation,
        G,
    )
    offsets = [(-ic.impactor_mass / total, 0), (ic.target_mass / total, 1)]
    position, velocity = [], []
    for (fraction, _), (pos, mass, *_) in zip(offsets, bodies):
        position.append(pos + fraction * relative_x)
        velocity.append(np.tile(fraction * relative_v, (len(mass), 1)))
    return InitialConditions(
        position=np.concatenate(position),
        velocity=np.concatenate(velocity),
        mass=np.concatenate([b[1] for b in bodies]),
        internal_energy=np.concatenate([b[2] for b in bodies]),
        smoothing_length=np.concatenate([b[3] for b in bodies]),
        density=np.concatenate([b[4] for b in bodies]),
        body_id=np.concatenate([np.zeros(n_target, np.int32), np.ones(n_impactor, np.int32)]),
        info=[
            f"impact: target {n_target} particles (M = {ic.target_mass:g}, R = {ic.target_radius:g}), "
            f"impactor {n_impactor} (M = {ic.impactor_mass:g}, R = {ic.impactor_radius:g}), polytropes n = {ic.polytropic_index:g}",
            f"impact: v_esc = {v_esc:.4g} [length/time], speed at contact {ic.speed:g} v_esc, b = {ic.impact_parameter:g}, "
            f"contact expected at t = {t_contact:.4g} [time]",
        ],
    )


PROBLEM = Problem("impact", SCHEMA, build)
