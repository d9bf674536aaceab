"""Scene files (TOML): the schema, loading, ``--set`` overrides and validation.

The schema is the single source of truth for every scene key: its type, default, unit and
limits.  The general sections are below; the keys of each ``initial_conditions`` type are in
that type's module under sim/problems.  ``python -m sim keys`` prints them all as the
table of docs/scenes.md.  A scene that breaks it raises :class:`SceneError` with one
line naming the key and the value.

Quantities are in the scene's code units: lengths in [length], masses in [mass], times in
[time] (see the ``units`` section); [1] marks dimensionless numbers.
"""

from __future__ import annotations

import difflib
import math
import tomllib
from pathlib import Path
from types import SimpleNamespace
from typing import Any

from kernels import BACKENDS
from kernels.smoothing_kernels import KERNEL_NAMES

from .vocabulary import (  # the scene's words, re-exported for the users of sim.scene
    AUTO,
    REQUIRED,
    Key,
    SceneError,
    at_least,
    non_negative,
    positive,
    power_of_two_or_zero,
    problem_types,
    show_value,
    unit_interval_open,  # noqa: F401 (re-exported)
)

GENERAL = {
    "scene": {
        "name": Key("str", "planetsim", "name shown in the recording and the log"),
        "description": Key("str", "", "free text"),
        "seed": Key("int", 0, "seed of the random numbers used to build the initial conditions", non_negative),
    },
    "units": {
        "length_m": Key("float", 1.0, "code length unit in metres", positive),
        "mass_kg": Key("float", 1.0, "code mass unit in kilograms", positive),
        "time_s": Key("float", AUTO, "code time unit in seconds; auto: the unit that makes G = 1", positive, auto=True),
    },
    "run": {
        "backend": Key("str", "taichi", "compute backend", choices=tuple(BACKENDS)),
        "device": Key("str", "cpu", "device of the backend", choices=("cpu", "cuda")),
        "precision": Key("str", "f64", "floating-point precision of the particle arrays", choices=("f32", "f64")),
        "threads": Key(
            "int",
            0,
            "CPU threads for the kernels (per MPI rank); 0: all cores, or under MPI the node's cores "
            "divided among its ranks",
            non_negative,
        ),
        "decomposition": Key(
            "str",
            "auto",
            "how MPI ranks (mpiexec -n P) share the work: domains (each rank owns the particles of a "
            "Morton domain cut by cost, imports SPH halos by cell and the locally essential tree of gravity; equal "
            "to one process), replicated (the seed paper's scheme: every rank holds every particle and builds the "
            "whole grid and tree, and evaluates the densities, forces and gravity of its piece of the Morton order; "
            "one process's run bit for bit), or auto (domains); not used in one process",
            choices=("auto", "domains", "replicated"),
        ),
        "t_end": Key("float", 1.0, "simulated time at which the run stops [time]", positive),
        "max_steps": Key("int", 1_000_000, "the run stops after this many steps even before t_end", positive),
        "record_every": Key("int", 1, "log particles to the recording every K-th step", positive),
        "snapshot_every": Key(
            "int",
            0,
            "write a snapshot every K-th step, and one of the initial state; 0: only at the end",
            non_negative,
        ),
        "snapshot_box": Key(
            "float",
            0.0,
            "side of the cube an open run's snapshots are written in, centred on the centre of mass, "
            "at least the particles' extent plus 10% [length]; 0: that extent (SWIFT deletes particles that leave "
            "its box: give a run to be continued in SWIFT room, e.g. 100 Earth radii for an impact)",
            non_negative,
        ),
    },
    "hydro": {
        "enabled": Key("bool", True, "SPH pressure forces (the neighbour grid is built only when on)"),
        "kernel": Key("str", "wendland_c2", "smoothing kernel", choices=KERNEL_NAMES),
        "gaussian_cutoff": Key("float", 3.0, "Gaussian kernel support R = alpha H_paper (seed mode) [1]", positive),
        "eta": Key("float", 1.2348, "resolution eta: target h = eta (m/rho)^(1/3) (SWIFT convention) [1]", positive),
        "adaptive": Key("bool", True, "solve h per particle; false: keep h fixed (seed mode)"),
        "smoothing_length": Key(
            "float",
            AUTO,
            "fixed h when adaptive = false; auto: from the initial conditions [length]",
            positive,
            auto=True,
        ),
        "h_min": Key("float", 0.0, "lower limit of h [length]", non_negative),
        "h_max": Key("float", AUTO, "upper limit of h; auto: 10 x the largest initial h [length]", positive, auto=True),
        "h_tolerance": Key("float", 1e-4, "relative change of h at which the solve stops [1]", positive),
        "h_max_iterations": Key("int", 30, "Newton/bisection iterations per particle at most", positive),
        "viscosity_alpha": Key("float", 1.0, "Monaghan artificial viscosity alpha [1]", non_negative),
        "viscosity_beta": Key("float", 2.0, "Monaghan artificial viscosity beta [1]", non_negative),
        "balsara": Key("bool", True, "Balsara switch: reduce viscosity in shear flows"),
        "viscosity_switch": Key(
            "bool",
            False,
            "alpha per particle (Cullen & Dehnen 2010, SPHENIX form): raised towards viscosity_alpha_max ahead of "
            "shocks from d(div v)/dt, decaying to viscosity_alpha_min away from them; a pair's beta is "
            "viscosity_beta alpha_ij / viscosity_alpha",
        ),
        "viscosity_alpha_max": Key("float", 2.0, "ceiling of the switched viscosity alpha (SPHENIX: 2) [1]", positive),
        "viscosity_alpha_min": Key("float", 0.0, "floor of the switched viscosity alpha [1]", non_negative),
        "viscosity_decay": Key(
            "float", 0.05, "decay rate of the switched alpha, in units of the sound-crossing rate c/H [1]", positive
        ),
        "conduction": Key(
            "bool",
            False,
            "artificial conduction of internal energy (Price 2008), switched by del^2 u as in SPHENIX",
        ),
        "conduction_alpha_max": Key("float", 1.0, "ceiling of the conduction alpha [1]", non_negative),
        "conduction_alpha_min": Key("float", 0.0, "floor of the conduction alpha [1]", non_negative),
        "conduction_beta": Key(
            "float", 1.0, "growth rate of the conduction alpha, per H del^2 u / sqrt(u) [1]", non_negative
        ),
        "interface_density": Key(
            "bool",
            False,
            "at a material interface, each particle's density from the neighbours of its own material, "
            "normalised by their share of the kernel volume (kernels/interface_density.py); unchanged elsewhere",
        ),
        "interface_iterations": Key(
            "int",
            4,
            "fixed-point iterations of the interface density (each one a neighbour pass from the "
            "particles at an interface)",
            positive,
        ),
        "grid_cells_per_support": Key("int", 1, "neighbour-grid cells per support radius (1 or 2)", choices=(1, 2)),
        "scheme": Key(
            "str",
            "standard",
            "SPH scheme: standard (summation density, the options above), or remix (Sandnes et al. 2025, SWIFT's "
            "REMIX: evolved density, linear-order reproducing kernels, its own viscosity and diffusion; one process, "
            "global time steps)",
            choices=("standard", "remix"),
        ),
        "internal_energy_floor": Key(
            "float",
            0.0,
            "raise u to at least this after every step; 0: off (counted and logged when it acts) [length^2/time^2]",
            non_negative,
        ),
        "density_floor": Key(
            "float",
            0.0,
            "evaluate the pressure at no lower density; 0: off (counted and logged when it acts) [mass/length^3]",
            non_negative,
        ),
    },
    "eos": {
        "type": Key("str", "ideal_gas", "equation of state", choices=("ideal_gas", "polytrope")),
        "gamma": Key(
            "float",
            5.0 / 3.0,
            "ideal gas: adiabatic index, P = (gamma - 1) rho u [1]",
            lambda v: None if v > 1 else "must be > 1",
        ),
        "polytrope_constant": Key(
            "float", 1.0, "polytrope: K in P = K rho^(1 + 1/n) [code pressure / density^(1+1/n)]", positive
        ),
        "polytropic_index": Key("float", 1.0, "polytrope: n in P = K rho^(1 + 1/n) [1]", positive),
    },
    "gravity": {
        "enabled": Key("bool", True, "self-gravity (the octree is built only when on)"),
        "method": Key(
            "str",
            "tree",
            "tree: Barnes-Hut octree walk; fmm: fast multipole method, mutual cell-cell interactions that conserve momentum to rounding (taichi backend); direct: O(N^2) sum",
            choices=("tree", "fmm", "direct"),
        ),
        "theta": Key(
            "float",
            AUTO,
            "opening angle: the tree uses a node when s/(d - delta) < theta, the fmm a cell pair when (r_A + r_B)/d < theta; auto: 0.7 for the tree, 0.5 for the fmm (each the cheapest at RMS force error <= 1e-3 on the impact at 1e6, benchmarks/RESULTS.md) [1]",
            positive,
            auto=True,
        ),
        "offset_guard": Key(
            "bool",
            True,
            "delta in the opening criterion is the offset of the node's centre of mass from its cell centre (a guard against a centre of mass near a corner); false: delta = 0, the paper's s/d < theta, fewer interactions at a larger error (benchmarks/RESULTS.md)",
        ),
        "quadrupole": Key("bool", True, "add quadrupole moments to the multipole expansion"),
        "softening": Key(
            "float",
            AUTO,
            "Plummer-equivalent softening epsilon (spline, Newtonian beyond 2.8 epsilon); auto: the mean initial h, or 0 without hydro [length]",
            non_negative,
            auto=True,
        ),
        "tolerance": Key(
            "float",
            0.0,
            "adaptive opening (tree, taichi backend): a node is used only where, as well as theta allows, "
            "its estimated truncation error G M (b/d)^p / d^2 (b: its particles' reach from its centre of mass, p = 3 "
            "with quadrupoles, 2 without) is at most tolerance times the least |a| of gravity among the walk group's "
            "particles at the previous evaluation (GADGET-2's relative criterion; SWIFT's epsilon_fmm); the first "
            "evaluation is walked twice, by theta alone and then adaptively; 0: theta alone [1]",
            non_negative,
        ),
        "leaf_size": Key("int", 16, "octree nodes with at most this many particles are not split", positive),
        "group_size": Key(
            "int",
            128,
            "particles that share one tree walk (the largest nodes with at most this many); the criterion is applied at the group's nearest point, so larger groups are more accurate and do more interactions",
            positive,
        ),
        "subgroup_size": Key(
            "int",
            32,
            "particles that share one evaluation of a walk group's near field (the largest nodes with at most this many): each re-tests the group's opened leaves at its own nearest point and uses those that pass as multipoles; group_size or more: groups are evaluated whole",
            positive,
        ),
        "constant": Key(
            "float", AUTO, "gravitational constant G in code units; auto: from the units section", positive, auto=True
        ),
    },
    "external": {
        "linear_force": Key(
            "float",
            0.0,
            "toy-star force a = -lambda x; auto: lambda of the toy star's analytic profile [1/time^2]",
            non_negative,
            auto=True,
        ),
        "damping": Key("float", 0.0, "velocity damping a = -nu v [1/time]", non_negative),
        "slab_gravity": Key(
            "float",
            0.0,
            "g of a uniform pull towards the plane y = slab_plane, a_y = -g sign(y - slab_plane), potential "
            "g abs(y - slab_plane) per unit mass (about the plane's nearest image in a periodic box); not with "
            "self-gravity [length/time^2]",
            non_negative,
        ),
        "slab_plane": Key("float", 0.0, "y of the plane slab_gravity pulls towards [length]"),
    },
    "timestep": {
        "cfl": Key("float", 0.1, "CFL factor: dt <= 2 cfl H / v_sig (SWIFT convention) [1]", positive),
        "acceleration_factor": Key("float", 0.25, "dt <= factor sqrt(min(h, softening) / |a|) [1]", positive),
        "dt_max": Key("float", math.inf, "largest time step [time]", positive),
        "dt_min": Key("float", 0.0, "stop when the time step falls below this [time]", non_negative),
        "individual": Key(
            "bool", False, "individual (block) time steps: each particle on a power-of-two fraction of the big step"
        ),
        "bins": Key(
            "int",
            8,
            "individual steps: a big step is at most 2^(bins-1) times the shortest particle step [1]",
            at_least(1),
        ),
        "limiter": Key(
            "int",
            4,
            "individual steps: no step longer than this times the shortest in the support; 0: off [1]",
            power_of_two_or_zero,
        ),
    },
    "guards": {
        "retries": Key(
            "int",
            3,
            "a step that fails its checks (non-finite or non-physical state) is retried with dt/4 this many times",
            non_negative,
        ),
        "energy_tolerance": Key(
            "float", math.inf, "relative total-energy error at which the watchdog acts; inf: off [1]", positive
        ),
        "on_energy_error": Key("str", "stop", "what the watchdog does", choices=("stop", "warn")),
    },
}


def type_key() -> Key:
    """The key ``initial_conditions.type``: one of the registered problems (sim/vocabulary.py)."""
    return Key("str", REQUIRED, "kind of initial conditions", choices=tuple(problem_types()))


class Scene:
    """A validated scene: ``scene.hydro.eta`` etc., every key present (defaults filled)."""

    def __init__(self, values: dict[str, dict[str, Any]], source: str):
        self.values = values
        self.source = source
        for section, keys in values.items():
            setattr(self, section, SimpleNamespace(**keys))

    def to_dict(self) -> dict[str, dict[str, Any]]:
        return {section: dict(keys) for section, keys in self.values.items()}


def _coerce(path: str, key: Key, value: Any) -> Any:
    """Check the type of one value; returns it converted (ints from integral floats)."""
    shown = show_value(value)
    if key.auto and value == AUTO:
        return AUTO
    if key.kind == "bool":
        if not isinstance(value, bool):
            raise SceneError(f"{path} = {shown}: must be true or false")
        return value
    if isinstance(value, bool) and key.kind in ("int", "float"):
        raise SceneError(f"{path} = {shown}: must be a number")
    if key.kind == "int":
        if isinstance(value, float) and math.isfinite(value) and value.is_integer():
            value = int(value)
        if not isinstance(value, int):
            raise SceneError(f"{path} = {shown}: must be an integer")
        return value
    if key.kind == "float":
        if not isinstance(value, (int, float)):
            raise SceneError(f"{path} = {shown}: must be a number" + (' or "auto"' if key.auto else ""))
        value = float(value)
        if math.isnan(value) or (math.isinf(value) and key.default is not math.inf):
            raise SceneError(f"{path} = {shown}: must be a finite number")
        return value
    if key.kind == "str":
        if not isinstance(value, str):
            raise SceneError(f"{path} = {shown}: must be a string")
        return value
    if key.kind in ("vectors", "numbers"):
        return _coerce_array(path, key.kind, value)
    if key.kind == "material":
        return _coerce_material(path, value)
    if key.kind == "table":
        if not isinstance(value, dict):
            raise SceneError(f"{path} = {shown}: must be a table")
        return _validate_section(path, key.schema, value)
    if key.kind == "tables":
        if not isinstance(value, list) or not value or not all(isinstance(item, dict) for item in value):
            raise SceneError(f"{path} = {shown}: must be a non-empty array of tables")
        return [_validate_section(f"{path}[{k}]", key.schema, item) for k, item in enumerate(value)]
    raise AssertionError(key.kind)


def _coerce_material(path: str, value: Any) -> int:
    """A material name or id -> its SWIFT id."""
    from .eos.materials import BY_NAME, MATERIALS

    if isinstance(value, int) and not isinstance(value, bool) and value in MATERIALS:
        return value
    if isinstance(value, str) and value in BY_NAME:
        return BY_NAME[value].id
    close = difflib.get_close_matches(str(value), list(BY_NAME), n=1)
    hint = f" (did you mean '{close[0]}'?)" if close else "; see the table of materials in docs/planets.md"
    raise SceneError(f"{path} = {show_value(value)}: unknown material{hint}")


def _coerce_array(path: str, kind: str, value: Any) -> list:
    shown = show_value(value)
    if not isinstance(value, list) or not value:
        raise SceneError(f"{path} = {shown}: must be a non-empty array")
    items = value if kind == "numbers" else [c for row in value for c in (row if isinstance(row, list) else [None])]
    if kind == "vectors" and not all(isinstance(row, list) and len(row) == 3 for row in value):
        raise SceneError(f"{path} = {shown}: must be an array of [x, y, z] triples")
    for number in items:
        if isinstance(number, bool) or not isinstance(number, (int, float)):
            raise SceneError(f"{path} = {shown}: must contain only numbers")
        if not math.isfinite(number):
            raise SceneError(f"{path} = {shown}: contains a non-finite number ({number})")
    return [list(map(float, row)) for row in value] if kind == "vectors" else [float(v) for v in value]


def _printable(name: str) -> str:
    """A key as written in a message: quoted and escaped unless it is a plain name."""
    return name if name.isidentifier() or name.replace(".", "").isidentifier() else repr(name)


def _unknown(path: str, name: str, known) -> SceneError:
    close = difflib.get_close_matches(name, list(known), n=1)
    hint = f" (did you mean '{close[0]}'?)" if close else f"; known: {', '.join(known)}"
    return SceneError(f"{_printable(path)}: unknown key{hint}")


def _validate_section(section: str, schema: dict[str, Key], given: dict[str, Any]) -> dict[str, Any]:
    out = {}
    for name in given:
        if name not in schema:
            raise _unknown(f"{section}.{name}", name, schema)
    for name, key in schema.items():
        path = f"{section}.{name}"
        if name in given:
            value = _coerce(path, key, given[name])
        elif key.default is REQUIRED:
            raise SceneError(f"{path}: required key is missing")
        elif key.kind == "material":  # a default given by name, as the keys table shows it
            value = _coerce(path, key, key.default)
        else:
            value = key.default
        if key.choices and value is not None and value not in key.choices:
            raise SceneError(f"{path} = {show_value(value)}: must be one of {', '.join(map(str, key.choices))}")
        if key.check is not None and value is not REQUIRED and value is not None and value != AUTO:
            problem = key.check(value)
            if problem:
                raise SceneError(f"{path} = {show_value(value)}: {problem}")
        out[name] = value
    return out


def validate(raw: dict[str, Any], source: str = "<scene>") -> Scene:
    """Check a scene dictionary against the schema; fill defaults."""
    values: dict[str, dict[str, Any]] = {}
    for section, given in raw.items():
        if section not in GENERAL and section != "initial_conditions":
            raise _unknown(section, section, [*GENERAL, "initial_conditions"])
        if not isinstance(given, dict):
            raise SceneError(f"{_printable(section)} = {show_value(given)}: must be a table ([{section}])")
    for section, schema in GENERAL.items():
        values[section] = _validate_section(section, schema, raw.get(section, {}))
    problems = problem_types()
    ic = dict(raw.get("initial_conditions", {}))
    if "type" not in ic:
        raise SceneError("initial_conditions.type: required key is missing; one of " + ", ".join(problems))
    ic_type = _coerce("initial_conditions.type", type_key(), ic.pop("type"))
    if ic_type not in problems:
        raise SceneError(f"initial_conditions.type = {show_value(ic_type)}: must be one of {', '.join(problems)}")
    values["initial_conditions"] = {
        "type": ic_type,
        **_validate_section("initial_conditions", problems[ic_type].schema, ic),
    }
    _check_consistency(values)
    return Scene(values, source)


def validate_change(scene: Scene, key: str, value: Any) -> Any:
    """The value ``key`` ("section.key") would take in ``scene`` if changed to ``value``,
    checked as a scene file is (type, limits, the rules between keys); the scene is left as
    it is.  SceneError names an unknown key or a bad value.  Keys of initial_conditions are
    returned unchecked: their schema depends on the type, and no run can change them."""
    section, _, name = key.partition(".")
    if section == "initial_conditions" and name:
        return value
    if section not in GENERAL:
        raise _unknown(key, section, [*GENERAL, "initial_conditions"])
    if name not in GENERAL[section]:
        raise _unknown(key, name, GENERAL[section])
    values = {s: dict(keys) for s, keys in scene.values.items()}
    values[section] = _validate_section(section, GENERAL[section], {**values[section], name: value})
    _check_consistency(values)
    return values[section][name]


def _check_consistency(values: dict[str, dict[str, Any]]) -> None:
    """Rules that involve more than one key."""
    hydro, gravity, external, ic = values["hydro"], values["gravity"], values["external"], values["initial_conditions"]
    if hydro["h_max"] != AUTO and hydro["h_max"] <= hydro["h_min"]:
        raise SceneError(f"hydro.h_max = {hydro['h_max']}: must be > hydro.h_min = {hydro['h_min']}")
    if hydro["viscosity_switch"]:
        if hydro["viscosity_alpha"] <= 0:
            raise SceneError(
                f"hydro.viscosity_alpha = {hydro['viscosity_alpha']}: must be > 0 with hydro.viscosity_switch"
            )
        if hydro["viscosity_alpha_min"] > hydro["viscosity_alpha_max"]:
            raise SceneError(
                f"hydro.viscosity_alpha_min = {hydro['viscosity_alpha_min']}: "
                f"must be <= hydro.viscosity_alpha_max = {hydro['viscosity_alpha_max']}"
            )
    if hydro["conduction"] and hydro["conduction_alpha_min"] > hydro["conduction_alpha_max"]:
        raise SceneError(
            f"hydro.conduction_alpha_min = {hydro['conduction_alpha_min']}: "
            f"must be <= hydro.conduction_alpha_max = {hydro['conduction_alpha_max']}"
        )
    if external["slab_gravity"] and gravity["enabled"]:
        # the external stage keeps the slab's potential where self-gravity keeps its own
        raise SceneError(
            f"external.slab_gravity = {external['slab_gravity']:g}: not with gravity.enabled = true; "
            "set one of them off"
        )
    if external["linear_force"] == AUTO and ic["type"] != "toy_star":
        raise SceneError('external.linear_force = "auto": only defined for initial_conditions.type = "toy_star"')
    if not hydro["enabled"] and not gravity["enabled"] and not math.isfinite(values["timestep"]["dt_max"]):
        raise SceneError("timestep.dt_max = inf: must be finite when both hydro and gravity are off")
    if hydro["enabled"] and hydro["scheme"] == "remix":
        for name in ("viscosity_alpha", "viscosity_beta", "balsara"):
            if hydro[name] != GENERAL["hydro"][name].default:
                raise SceneError(
                    f'hydro.{name} = {hydro[name]}: not used by hydro.scheme = "remix", whose viscosity has the '
                    "paper's constants (alpha 1.5, beta 3, its own Balsara switch); leave it at its default"
                )
        for option in ("viscosity_switch", "conduction", "interface_density"):
            if hydro[option]:
                raise SceneError(
                    f'hydro.{option} = true: not with hydro.scheme = "remix", which has its own viscosity, diffusion '
                    "and interface treatment; turn it off"
                )
        if values["timestep"]["individual"]:
            raise SceneError('timestep.individual = true: not yet with hydro.scheme = "remix"; turn one of them off')
    if values["timestep"]["individual"] and hydro["enabled"]:
        for switch in ("viscosity_switch", "conduction"):
            if hydro[switch]:
                raise SceneError(
                    f"hydro.{switch} = true: not yet with timestep.individual = true "
                    "(the switch advances with one time step for every particle); turn one of them off"
                )
    problem = problem_types()[ic["type"]]
    if problem.periodic and gravity["enabled"]:
        raise SceneError(
            f"gravity.enabled = true: the {ic['type']} problem is in a periodic box, where gravity is not supported; set it to false"
        )
    if gravity["enabled"] and gravity["tolerance"] > 0 and gravity["method"] != "tree":
        raise SceneError(
            f"gravity.tolerance = {gravity['tolerance']}: the adaptive opening criterion is the tree's; "
            f'gravity.method = {gravity["method"]!r} has none (set gravity.method = "tree" or the tolerance to 0)'
        )
    if problem.periodic and values["run"]["snapshot_box"] > 0:
        raise SceneError(
            f"run.snapshot_box = {values['run']['snapshot_box']}: the {ic['type']} problem's snapshots are written in "
            "its periodic box; leave it at 0"
        )
    if problem.check is not None:
        problem.check(values)


def parse_override(text: str) -> tuple[str, Any]:
    """'section.key=value' (or section.table.key=value, e.g. initial_conditions.target.mass)
    -> (path, value); the value is read as TOML, else as a string."""
    if "=" not in text:
        raise SceneError(f"--set {text!r}: expected section.key=value")
    path, raw = text.split("=", 1)
    path = path.strip()
    if path.count(".") < 1 or not all(path.split(".")):
        raise SceneError(f"--set {text!r}: the key must be section.key, e.g. hydro.eta")
    try:
        value = tomllib.loads(f"v = {raw}")["v"]
    except tomllib.TOMLDecodeError:
        value = raw.strip()
    return path, value


def apply_overrides(raw: dict[str, Any], overrides: dict[str, Any] | list[str]) -> dict[str, Any]:
    """A copy of raw with overrides ({'hydro.eta': 1.3} or ['hydro.eta=1.3']) applied."""
    items = [parse_override(o) for o in overrides] if isinstance(overrides, list) else list(overrides.items())
    merged = {section: dict(keys) if isinstance(keys, dict) else keys for section, keys in raw.items()}
    for path, value in items:
        *tables, key = path.split(".")
        target = merged
        for depth, name in enumerate(tables):
            if name not in target or (depth > 0 and target[name] is None):
                target[name] = {}
            elif isinstance(target[name], dict):
                target[name] = dict(target[name])  # copied: raw stays as it was
            else:
                raise SceneError(f"--set {path}: {'.'.join(tables[: depth + 1])} is not a table")
            target = target[name]
        target[key] = value
    return merged


def read_toml(path: str | Path) -> dict[str, Any]:
    path = Path(path)
    try:
        text = path.read_text()
    except OSError as error:
        raise SceneError(f"cannot read scene file '{path}': {error.strerror or error}") from None
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as error:
        raise SceneError(f"{path}: invalid TOML: {error}") from None


def load_scene(path: str | Path, overrides: dict[str, Any] | list[str] | None = None) -> Scene:
    """Read, override and validate a scene file."""
    raw = read_toml(path)
    if overrides:
        raw = apply_overrides(raw, overrides)
    return validate(raw, source=str(path))


def keys_table() -> str:
    """The scene keys as a markdown table (docs/scenes.md, filled in when the site is built)."""
    lines = ["| key | default | meaning |", "|---|---|---|"]

    def row(path: str, key: Key):
        default = "required" if key.default is REQUIRED else show_value(key.default)
        choices = f" (one of: {', '.join(map(str, key.choices))})" if key.choices else ""
        lines.append(f"| `{path}` | `{default}` | {key.help}{choices} |")

    for section, schema in GENERAL.items():
        for name, key in schema.items():
            row(f"{section}.{name}", key)
    problems = problem_types()
    row("initial_conditions.type", type_key())
    for ic_type, problem in problems.items():
        for name, key in problem.schema.items():
            row(f"initial_conditions.{name} ({ic_type})", key)
    for problem in problems.values():
        for path, note, schema in problem.key_tables:
            for name, key in schema.items():
                row(f"{path}.{name} ({note})", key)
    return "\n".join(lines)
