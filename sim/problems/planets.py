"""Layered planets on a collision orbit (``type = "planets"``): bodies in hydrostatic
equilibrium built from their materials (sim/planets.py) or read from WoMa/SWIFT files,
optionally settled alone (sim/settle.py, plugged in: see use_settling), then set on their
orbit to contact."""

from __future__ import annotations

import math

import numpy as np

from ..eos.materials import material_name
from ..initial_conditions import InitialConditions, impact_orbit
from ..vocabulary import AUTO, REQUIRED, Key, SceneError, non_negative, positive, show_value, unit_interval_open
from .problem import Problem


def _fractions_sum_to_one(layers):
    total = sum(layer["mass_fraction"] for layer in layers)
    return None if abs(total - 1.0) <= 1e-9 else f"the layers' mass fractions sum to {total:.10g}, not 1"


LAYER = {
    "material": Key("material", REQUIRED, "material: a WoMa name (Til_iron, ANEOS_forsterite, ...) or a SWIFT id"),
    "mass_fraction": Key(
        "float",
        REQUIRED,
        "fraction of the body's mass in this layer [1]",
        lambda v: None if 0 < v <= 1 else "must be in (0, 1]",
    ),
    "temperature": Key(
        "str",
        "adiabatic",
        "temperature-density relation: adiabatic (du = P/rho^2 drho from the layer's outer boundary) or isothermal",
        choices=("adiabatic", "isothermal"),
    ),
}
BODY = {
    "mass": Key("float", AUTO, "body mass [mass]; auto: the mass in file", positive, auto=True),
    "layers": Key(
        "tables",
        AUTO,
        "layers from the centre outwards, each {material, mass_fraction, temperature}; auto: from file",
        _fractions_sum_to_one,
        auto=True,
        schema=LAYER,
    ),
    "surface_pressure_Pa": Key("float", 1e5, "pressure at the surface [Pa]", positive),
    "surface_temperature_K": Key("float", 2000.0, "temperature at the surface [K]", positive),
    "spin_period": Key("float", 0.0, "solid-body spin period about +z; 0: no spin [time]", non_negative),
    "file": Key("str", "", "a WoMa or SWIFT initial-conditions HDF5 file holding this body, instead of layers"),
}
SCHEMA = {
    "particles": Key("int", 20000, "total particle count of the built bodies, split between them by mass", positive),
    "placement": Key(
        "str",
        "lattice",
        "particle placement: lattice (radially stretched FCC) or seagen (SEA equal-mass shells, Kegerreis et al. 2019; the [planets] extra)",
        choices=("lattice", "seagen"),
    ),
    "target": Key("table", REQUIRED, "the target: a layered body (keys below) or a file", schema=BODY),
    "impactor": Key("table", None, "the impactor (same keys as the target); absent: the target alone", schema=BODY),
    "speed": Key("float", 1.0, "relative speed at contact, in units of the mutual escape speed [1]", positive),
    "speed_m_s": Key("float", AUTO, "relative speed at contact in m/s, instead of speed", positive, auto=True),
    "impact_parameter": Key(
        "float", AUTO, "b = sin(impact angle) at contact; auto: from impact_angle_deg", unit_interval_open, auto=True
    ),
    "impact_angle_deg": Key(
        "float",
        45.0,
        "angle between the relative position and velocity at contact [deg]",
        lambda v: None if 0 <= v < 90 else "must be in [0, 90)",
    ),
    "time_to_contact": Key(
        "float", AUTO, "time from the start to contact [time]; auto: from separation", positive, auto=True
    ),
    "separation": Key(
        "float",
        1.5,
        "initial distance of the centres, in units of R_target + R_impactor [1]",
        lambda v: None if v > 1 else "must be > 1 (bodies apart)",
    ),
    "settle_crossings": Key(
        "float",
        0.0,
        "settle each built body alone before the impact for this many sound-crossing times (R / mean sound speed), u fixed and velocities damped; cached by the scene's hash; 0: no settling [1]",
        non_negative,
    ),
    "settle_energy": Key(
        "str",
        "kept",
        "u while settling: kept (each particle keeps the u it was built with) or layer_path (after every step each "
        "particle takes the u of its layer's temperature-density path at its density: the layer's adiabat or "
        "isotherm, so a particle that moved does not leave a hot or cold spot; built bodies only)",
        choices=("kept", "layer_path"),
    ),
}


_settle = None  # how a body is settled: plugged in by use_settling


def use_settling(settle) -> None:
    """Plug in how a built body is settled alone: ``settle(scene, role, body, radius,
    crossings, path_energy) -> (body, lines for the run log)``, path_energy None or u(density,
    material id) for settle_energy = "layer_path" (layer_path_energy).  That runs a Simulation, a layer above the
    problems (which it builds from), so it is handed down: sim/__init__.py, the package's
    composition root, plugs in sim.settle.settle_body before any scene is built."""
    global _settle
    _settle = settle


def build_bodies(scene, ic, rng) -> tuple[dict, list[str]]:
    """The bodies of the scene, each at rest about its centre of mass: {role: (particles,
    radius)} for target and impactor (the impactor where there is one), built from their
    layers (sim/planets.py) or read from WoMa/SWIFT files, and settled alone
    (sim/settle.py, cached; see use_settling) where settle_crossings asks for it; and lines
    for the run log."""
    from .. import planets
    from ..snapshot import read_particles
    from ..units import Units

    units = Units.from_scene(scene.units)
    roles = [role for role in ("target", "impactor") if getattr(ic, role) is not None]
    specs = {role: getattr(ic, role) for role in roles}
    built_mass = sum(spec["mass"] for spec in specs.values() if not spec["file"])
    bodies, info = {}, []
    for index, role in enumerate(roles):
        spec = specs[role]
        if spec["file"]:
            data = read_particles(spec["file"], units, centre=True)
            body = InitialConditions(
                data["position"],
                np.zeros_like(data["position"]),
                data["mass"],
                data["internal_energy"],
                data["smoothing_length"],
                data.get("material_id"),
                density=data.get("density"),
            )
            radius = float(np.max(np.linalg.norm(body.position, axis=1)))
            info.append(f"{role}: {body.n} particles from {spec['file']}, M = {body.mass.sum():.6g}, R = {radius:.6g}")
        else:
            n = max(1, int(round(ic.particles * spec["mass"] / built_mass)))
            profile = planets.cached_profile(
                planets.layer_specs(spec, units), spec["surface_pressure_Pa"], spec["surface_temperature_K"]
            )
            placed = planets.place_particles(profile, n, ic.placement, rng)
            mass = placed["mass"] / units.mass_kg
            density = placed["density"] / units.density_si
            body = InitialConditions(
                placed["position"] / units.length_m,
                np.zeros_like(placed["position"]),
                mass,
                placed["internal_energy"] / units.specific_energy_si,
                scene.hydro.eta * (mass / density) ** (1.0 / 3.0),
                placed["material_id"],
                density=density,
            )
            body.position = body.position - body.mass @ body.position / body.mass.sum()  # its centre of mass at 0
            radius = profile.R / units.length_m
            layers = ", ".join(
                f"{material_name(layer['material'])} {layer['mass_fraction']:g} to R = {r / units.length_m:.4g}"
                for layer, r in zip(spec["layers"], profile.layer_radii)
            )
            info += [
                f"{role}: {body.n} particles ({ic.placement}), M = {spec['mass']:g}, R = {radius:.5g}: {layers}",
                *profile.info,
            ]
            if ic.settle_crossings > 0:
                if _settle is None:
                    raise RuntimeError("initial_conditions.settle_crossings: no settling plugged in (use_settling)")
                path = layer_path_energy(profile, units) if ic.settle_energy == "layer_path" else None
                body, lines = _settle(scene, role, body, radius, ic.settle_crossings, path)
                info += lines
        if spec["spin_period"] > 0:
            omega = 2.0 * math.pi / spec["spin_period"]
            body.velocity = body.velocity + omega * np.stack(
                [-body.position[:, 1], body.position[:, 0], np.zeros(body.n)], axis=1
            )
        body.body_id = np.full(body.n, index, np.int32)
        bodies[role] = (body, radius)
    return bodies, info


def layer_path_energy(profile, units):
    """u(density, material id) in code units on the profile's layer paths (settle_energy =
    "layer_path")."""

    def energy(density, material_id):
        return profile.path_internal_energy(density * units.density_si, material_id) / units.specific_energy_si

    return energy


def build(scene, ic, eos, G, rng) -> InitialConditions:
    """The scene's bodies (build_bodies) set on their orbit to contact in the
    centre-of-mass frame."""
    from ..units import Units

    units = Units.from_scene(scene.units)
    bodies, info = build_bodies(scene, ic, rng)
    roles = list(bodies)
    if "impactor" in bodies:
        (target, r_t), (impactor, r_i) = bodies["target"], bodies["impactor"]
        m_t, m_i = float(target.mass.sum()), float(impactor.mass.sum())
        v_esc = math.sqrt(2.0 * G * (m_t + m_i) / (r_t + r_i))
        speed = ic.speed if ic.speed_m_s == AUTO else ic.speed_m_s / units.speed_si / v_esc
        b = math.sin(math.radians(ic.impact_angle_deg)) if ic.impact_parameter == AUTO else ic.impact_parameter
        time_to_contact = None if ic.time_to_contact == AUTO else ic.time_to_contact
        relative_x, relative_v, t_contact, v_esc = impact_orbit(
            m_t,
            r_t,
            m_i,
            r_i,
            speed,
            b,
            ic.separation,
            G,
            time_to_contact,
            key="separation" if time_to_contact is None else "time_to_contact",
        )
        total = m_t + m_i
        target.position = target.position - m_i / total * relative_x
        target.velocity = target.velocity - m_i / total * relative_v
        impactor.position = impactor.position + m_t / total * relative_x
        impactor.velocity = impactor.velocity + m_t / total * relative_v
        info.append(
            f"impact: v_esc = {v_esc:.4g} [length/time] = {v_esc * units.speed_si:.4g} m/s, speed at contact {speed:.4g} v_esc, "
            f"b = {b:.4g} ({math.degrees(math.asin(b)):.3g} deg), initial separation {np.linalg.norm(relative_x) / (r_t + r_i):.4g} "
            f"(R_t + R_i), contact at t = {t_contact:.4g} [time] = {t_contact * units.time_s:.4g} s"
        )
    parts = [bodies[role][0] for role in roles]
    known = all(b.density is not None for b in parts)  # (an evolved density starts from it)
    return InitialConditions(
        np.concatenate([b.position for b in parts]),
        np.concatenate([b.velocity for b in parts]),
        np.concatenate([b.mass for b in parts]),
        np.concatenate([b.internal_energy for b in parts]),
        np.concatenate([b.smoothing_length for b in parts]),
        np.concatenate([b.material_id for b in parts]).astype(np.int32),
        info=info,
        body_id=np.concatenate([b.body_id for b in parts]),
        density=np.concatenate([b.density for b in parts]) if known else None,
    )


def check(values) -> None:
    """Each body is given either as a file or as mass and layers."""
    ic = values["initial_conditions"]
    for role in ("target", "impactor"):
        body = ic[role]
        if body is None:
            continue
        path = f"initial_conditions.{role}"
        if body["file"] and (body["layers"] != AUTO or body["mass"] != AUTO):
            raise SceneError(
                f"{path}.file = {show_value(body['file'])}: give either a file or mass and layers, not both"
            )
        if not body["file"] and (body["layers"] == AUTO or body["mass"] == AUTO):
            missing = "layers" if body["layers"] == AUTO else "mass"
            raise SceneError(f"{path}.{missing}: required key is missing (or give {path}.file)")
        if body["file"] and ic["settle_energy"] == "layer_path" and ic["settle_crossings"] > 0:
            raise SceneError(
                f'initial_conditions.settle_energy = "layer_path": {path} comes from a file, whose layers\' '
                'temperature-density paths are not known; use "kept"'
            )


PROBLEM = Problem(
    "planets",
    SCHEMA,
    build,
    check=check,
    key_tables=(
        ("initial_conditions.target", "planets; also impactor", BODY),
        ("initial_conditions.target.layers[k]", "planets", LAYER),
    ),
)
