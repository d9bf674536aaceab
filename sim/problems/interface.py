"""Two materials in pressure equilibrium (``type = "interface"``): slabs of two Tillotson
materials of very different density (iron and granite, the core-mantle boundary, by
default) side by side along x in a periodic box, at one pressure and at rest, every
particle of one mass.  Exact answer: nothing moves; P = P0 everywhere and the density
stays a step at each of the two interfaces (x = 0 and x = slab_length).

Standard SPH smooths the density across an interface while each particle keeps its own
material and internal energy, so the pressure there is wrong, by the bulk modulus times
the density error (A = 128 GPa for iron): a spurious pressure gradient that pushes the
interface particles and opens a gap or mixes the materials.  The measures below give
the pressure error near the interfaces, the speed it gives the particles there, and how
far the density step and the materials have spread."""

from __future__ import annotations

from typing import TYPE_CHECKING, NamedTuple

import numpy as np

from ..eos import for_material
from ..eos.materials import material_name
from ..eos.tillotson import PARAMETERS
from ..initial_conditions import InitialConditions, cubic_lattice
from ..units import Units
from ..vocabulary import AUTO, Key, SceneError, positive
from .problem import Ladder, Problem

if TYPE_CHECKING:
    from .problem import ReportContext


def _tillotson(value):
    if value in PARAMETERS:
        return None
    names = ", ".join(material_name(i) for i in PARAMETERS)
    return f"{material_name(value)} is not a Tillotson material; one of {names}"


SCHEMA = {
    "material_left": Key(
        "material",
        "Til_iron",
        "material of the slab 0 <= x < slab_length: a Tillotson material's name or id",
        _tillotson,
    ),
    "material_right": Key("material", "Til_granite", "material of the other slab: a Tillotson material", _tillotson),
    "density_left_kg_m3": Key(
        "float", AUTO, "density of the left slab [kg/m^3]; auto: its material's rho_0", positive, auto=True
    ),
    "density_right_kg_m3": Key(
        "float",
        AUTO,
        "nominal density of the right slab [kg/m^3]; auto: its material's rho_0.  Its lattice has the whole number "
        "of particles across width nearest resolution (rho_right / rho_left)^(1/3), and at equal particle mass its "
        "density follows from that count (logged)",
        positive,
        auto=True,
    ),
    "at_lattice_density": Key(
        "bool",
        True,
        "solve each slab's u at the SPH density of its perfect lattice (the kernel sum with the run's kernel and "
        "eta: 1.8% above mass / spacing^3 for Wendland C2 at eta 1.2348), so that the bulk starts at P0; false: at "
        "mass / spacing^3, where the stiff bulk starts off P0 (iron by +26% at 10 GPa)",
    ),
    "pressure_Pa": Key("float", 1e10, "pressure of both slabs; each slab's u is solved for it [Pa]", positive),
    "slab_length": Key(
        "float",
        2.0,
        "x extent of the left slab, a whole number of its lattice spacings; the right slab's is the whole number of "
        "its spacings nearest to it; the periodic box is their sum x width x width [length]",
        positive,
    ),
    "width": Key("float", 1.0, "y and z sides of the periodic box [length]", positive),
    "resolution": Key(
        "int",
        10,
        "lattice particles across width in the left slab (10: 7 in granite against iron, 0.2% off its rho_0)",
        positive,
    ),
}


def lattice_density_factor(hydro) -> float:
    """rho_SPH / (m / s^3) on a perfect cubic lattice of spacing s, with h = eta (m / rho_SPH)^(1/3)
    solved as the density stage solves it (fixed point; the same for every s)."""
    from kernels.smoothing_kernels import get_kernel

    kernel = get_kernel(hydro.kernel, hydro.gaussian_cutoff)
    reach = int(np.ceil(2.0 * kernel.gamma * hydro.eta)) + 1
    k = np.arange(-reach, reach + 1)
    distance = np.linalg.norm(np.stack(np.meshgrid(k, k, k, indexing="ij"), axis=-1).reshape(-1, 3), axis=1)
    factor = 1.0
    for _ in range(100):
        support = kernel.gamma * hydro.eta * factor ** (-1.0 / 3.0)  # H / s
        new = float(np.sum(kernel.w(distance / support))) / support**3
        if abs(new - factor) < 1e-13:
            break
        factor = new
    return factor


class Slabs(NamedTuple):
    """The two lattices of an interface scene, in code units."""

    spacing_left: float  # [length]
    spacing_right: float
    cells_right: int  # right lattice spacings along x
    density_left: float  # [mass/length^3]
    density_right: float  # as the lattice has it, mass / spacing^3
    lattice_factor: float  # the SPH density of a perfect lattice over mass / spacing^3 (lattice_density_factor)
    eos_factor: float  # the density at which u was solved over mass / spacing^3: lattice_factor, or 1
    internal_energy_left: float  # [length^2/time^2]
    internal_energy_right: float
    pressure: float  # P0 [mass/(length time^2)]
    slab_length: float  # the left slab's x extent [length]
    box: tuple[float, float, float]

    @property
    def mass(self) -> float:
        return self.density_left * self.spacing_left**3

    @property
    def coarse_spacing(self) -> float:
        return max(self.spacing_left, self.spacing_right)


def internal_energy_at(material_id: int, density: float, pressure: float, key: str) -> float:
    """u [J/kg] with P(rho, u) = pressure [Pa] for a planetary material (Tillotson, HM80 or
    a SESAME-style table) at density [kg/m^3]: bisection on u (P rises with u at fixed rho).
    key: the scene key that set the pressure, for the error."""
    eos = for_material(material_id)

    def excess(u):
        return float(eos.pressure_sound_speed(density, u)[0][0]) - pressure

    if excess(0.0) > 0:
        raise SceneError(
            f"initial_conditions.{key} = {pressure:g}: below the cold pressure of {material_name(material_id)} at "
            f"{density:.6g} kg/m^3, the density its u is solved at ({excess(0.0) + pressure:.4g} Pa); raise it or "
            "lower the density"
        )
    hi = 1e3
    while excess(hi) < 0:
        hi *= 2.0
        if hi > 1e13:
            raise SceneError(
                f"initial_conditions.{key} = {pressure:g}: {material_name(material_id)} at {density:.6g} kg/m^3 "
                "reaches it at no internal energy below 1e13 J/kg"
            )
    lo = 0.0
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if excess(mid) < 0 else (lo, mid)
        if hi - lo <= 1e-15 * hi:
            break
    return 0.5 * (lo + hi)


def slabs(scene) -> Slabs:
    """The lattices, densities and internal energies of the scene's slabs."""
    ic = scene.initial_conditions
    units = Units.from_scene(scene.units)
    nominal = [
        PARAMETERS[material].rho_0 if density == AUTO else density
        for material, density in (
            (ic.material_left, ic.density_left_kg_m3),
            (ic.material_right, ic.density_right_kg_m3),
        )
    ]
    spacing_left = ic.width / ic.resolution
    across_right = max(1, round(ic.resolution * (nominal[1] / nominal[0]) ** (1.0 / 3.0)))
    spacing_right = ic.width / across_right
    cells_right = max(1, round(ic.slab_length / spacing_right))
    density_left = nominal[0] / units.density_si
    density_right = density_left * (spacing_left / spacing_right) ** 3
    lattice = lattice_density_factor(scene.hydro)
    factor = lattice if ic.at_lattice_density else 1.0
    u = [
        internal_energy_at(material, factor * density * units.density_si, ic.pressure_Pa, "pressure_Pa")
        / units.specific_energy_si
        for material, density in ((ic.material_left, density_left), (ic.material_right, density_right))
    ]
    box = (ic.slab_length + cells_right * spacing_right, ic.width, ic.width)
    return Slabs(
        spacing_left,
        spacing_right,
        cells_right,
        density_left,
        density_right,
        lattice,
        factor,
        u[0],
        u[1],
        ic.pressure_Pa / units.pressure_si,
        ic.slab_length,
        box,
    )


def check(values) -> None:
    """The left slab holds whole lattice spacings."""
    ic = values["initial_conditions"]
    spacing = ic["width"] / ic["resolution"]
    cells = ic["slab_length"] / spacing
    if abs(cells - round(cells)) > 1e-6 * cells or round(cells) < 1:
        raise SceneError(
            f"initial_conditions.slab_length = {ic['slab_length']:g}: must be a whole number of lattice spacings "
            f"(width / resolution = {spacing:g})"
        )
    if ic["material_left"] == ic["material_right"]:
        raise SceneError(
            f"initial_conditions.material_right = {ic['material_right']}: must differ from material_left "
            "(an interface between two materials)"
        )


def lattices(s: Slabs) -> tuple[np.ndarray, np.ndarray]:
    """The left and right slabs' lattice points, in id order."""
    width = s.box[1]
    left = cubic_lattice((0, 0, 0), (s.slab_length, width, width), s.spacing_left)
    return left, cubic_lattice((s.slab_length, 0, 0), (s.box[0], width, width), s.spacing_right)


def build(scene, ic, eos, G, rng) -> InitialConditions:
    s = slabs(scene)
    left, right = lattices(s)
    position = np.concatenate([left, right])
    n = len(position)
    is_left = np.arange(n) < len(left)
    density = np.where(is_left, s.density_left, s.density_right)
    mass = np.full(n, s.mass)
    rho_si = Units.from_scene(scene.units).density_si
    info = [
        (
            f"interface: {len(left)} particles of {material_name(ic.material_left)} at {s.density_left * rho_si:.6g} kg/m^3 "
            f"+ {len(right)} of {material_name(ic.material_right)} at {s.density_right * rho_si:.6g} kg/m^3, "
            f"P = {ic.pressure_Pa:.4g} Pa, periodic box {s.box[0]:g} x {s.box[1]:g} x {s.box[2]:g}"
        )
    ]
    return InitialConditions(
        position,
        np.zeros_like(position),
        mass,
        np.where(is_left, s.internal_energy_left, s.internal_energy_right),
        scene.hydro.eta * (mass / density) ** (1.0 / 3.0),
        material_id=np.where(is_left, ic.material_left, ic.material_right).astype(np.int32),
        info=info,
        periodic_box=s.box,
        density=s.eos_factor * density,
    )


# -- the exact answer and the measurement -------------------------------------------------
BAND = 2.0  # "near the interfaces": within this many smoothing lengths (of the coarser lattice)
LEVELS = (0.1, 0.9)  # the density levels, as fractions of the jump, between which the step is smeared


def interface_distance(s: Slabs, x) -> np.ndarray:
    """Distance of each x from the nearer interface (x = slab_length, or x = 0 = box)."""
    x = np.mod(np.asarray(x, dtype=np.float64), s.box[0])
    return np.minimum(np.abs(x - s.slab_length), np.minimum(x, s.box[0] - x))


def exact_density(s: Slabs, x) -> np.ndarray:
    """The initial step, which the exact answer keeps, at the SPH density of each slab's
    lattice (lattice_factor times mass / spacing^3)."""
    x = np.mod(np.asarray(x, dtype=np.float64), s.box[0])
    return s.lattice_factor * np.where(x < s.slab_length, s.density_left, s.density_right)


class InterfaceMeasures(NamedTuple):
    """How far a run is from the static interface."""

    rms: float  # r.m.s. of P / P0 - 1 within BAND smoothing lengths of the interfaces
    max: float  # max |P / P0 - 1| there
    bulk_rms: float  # r.m.s. of P / P0 - 1 farther away
    mach: float  # max |v| / c within the band
    width: float  # volume of the particles at densities between the LEVELS of the jump, per interface area,
    # in units of the coarser spacing
    crossed: float  # how far the particles that crossed an interface went beyond it, at most, in the same units
    crossed_fraction: float  # the fraction of the particles on the other material's side
    gap: float  # how far the two facing layers of each interface moved apart (negative: together), mean of
    # the two interfaces, in coarser spacings

    @property
    def error(self) -> float:
        """The headline: the r.m.s. pressure error near the interfaces."""
        return self.rms


def measures(simulation) -> InterfaceMeasures:
    s = slabs(simulation.scene)
    p = simulation.particles("position", "velocity", "density", "pressure", "sound_speed", "material_id")
    x = np.mod(p["position"][:, 0], s.box[0])
    ratio = p["pressure"] / s.pressure - 1.0
    near = interface_distance(s, x) < BAND * simulation.scene.hydro.eta * s.coarse_spacing
    low, high = sorted((s.lattice_factor * s.density_left, s.lattice_factor * s.density_right))
    level = (low + LEVELS[0] * (high - low), low + LEVELS[1] * (high - low))
    between = (p["density"] > level[0]) & (p["density"] < level[1])
    coarse = s.coarse_spacing
    area = s.box[1] * s.box[2]
    width = float(np.sum(s.mass / p["density"][between])) / (2.0 * area) / coarse
    on_left = x < s.slab_length
    is_left = p["material_id"] == simulation.scene.initial_conditions.material_left
    wrong = on_left != is_left
    depth = interface_distance(s, x[wrong])
    start = np.concatenate(lattices(s))[:, 0]
    moved = np.mod(x - start + 0.5 * s.box[0], s.box[0]) - 0.5 * s.box[0]  # minimum image
    own_spacing = np.where(is_left, s.spacing_left, s.spacing_right)
    facing = interface_distance(s, start) < own_spacing  # each slab's first lattice plane at each interface
    middle = np.abs(start - s.slab_length) < s.coarse_spacing  # at x = slab_length, else at x = 0 (= box)
    # outward, away from the interface: -x for the left slab at x = slab_length, +x for the right; at x = 0
    # the other way round.  Each of the four planes' mean, summed per interface, averaged over the two.
    outward = np.where(is_left, -1.0, 1.0) * np.where(middle, 1.0, -1.0) * moved
    planes = [facing & (is_left == a) & (middle == b) for a in (True, False) for b in (True, False)]
    gap = sum(float(outward[plane].mean()) for plane in planes) / 2.0 / coarse
    return InterfaceMeasures(
        float(np.sqrt(np.mean(ratio[near] ** 2))),
        float(np.max(np.abs(ratio[near]))),
        float(np.sqrt(np.mean(ratio[~near] ** 2))) if np.any(~near) else 0.0,
        float(np.max(np.linalg.norm(p["velocity"][near], axis=1) / p["sound_speed"][near])),
        width,
        float(depth.max() / coarse) if depth.size else 0.0,
        float(np.mean(wrong)),
        gap,
    )


def report(run: ReportContext) -> None:
    """Iron against granite at 10 GPa after about one sound crossing of the granite slab."""
    resolution = 10 if run.quick else 20
    simulation, seconds, energy, _ = run.run(
        "verify/interface.toml", {"initial_conditions.resolution": resolution}, "interface"
    )
    m = measures(simulation)
    ic = simulation.scene.initial_conditions
    pair = f"{material_name(ic.material_left)} / {material_name(ic.material_right)}"
    measure = (
        f"r.m.s. P/P0 - 1 within {BAND:g} h of the interfaces, t = {simulation.time:g}; max {m.max:.3f}, "
        f"bulk r.m.s. {m.bulk_rms:.3f}, max v/c {m.mach:.3f}; 10-90% density width {m.width:.2f} spacings, "
        f"facing planes {m.gap:+.2f} spacings apart, crossed {m.crossed_fraction:.3f} (at most {m.crossed:.2f}); "
        f"|dE/E| {energy:.1e}"
    )
    run.row(f"Interface {pair}, {ic.pressure_Pa:.3g} Pa", m.error, seconds, simulation, measure)
    run.log(
        f"verify: interface: P/P0 - 1 near r.m.s. {m.rms:.4f} max {m.max:.4f}, bulk {m.bulk_rms:.4f}, "
        f"v/c {m.mach:.4f}, width {m.width:.3f}, gap {m.gap:+.3f}, crossed {m.crossed_fraction:.4f} ({m.crossed:.3f})"
    )
    s = slabs(simulation.scene)
    p = simulation.particles("position", "density", "pressure", "material_id")
    x = np.mod(p["position"][:, 0], s.box[0])
    xs = np.linspace(0.0, s.box[0], 1000, endpoint=False)
    run.density_figure(
        "interface_density",
        x,
        p["density"],
        "SPH particles",
        xs,
        exact_density(s, xs),
        "initial step (the lattices' SPH density)",
        "x [length]",
    )
    is_left = p["material_id"] == ic.material_left

    def pressure(ax):
        ax.plot(x[is_left], p["pressure"][is_left] / s.pressure, ".", ms=1, label=material_name(ic.material_left))
        ax.plot(x[~is_left], p["pressure"][~is_left] / s.pressure, ".", ms=1, label=material_name(ic.material_right))
        ax.axhline(1.0, color="k", lw=0.8, label="exact P = P0")

    run.figure("interface_pressure", pressure, "x [length]", "P / P0")


LADDER = Ladder(
    "verify/interface.toml",
    tuple({"initial_conditions.resolution": r} for r in (10, 20, 40)),
    tuple({"initial_conditions.resolution": r} for r in (10, 20)),  # 5: granite's lattice too coarse for 10 GPa
    lambda simulation: measures(simulation).rms,
    "r.m.s. P / P0 - 1 near the interfaces, t = 1",
    materials=2,
)

PROBLEM = Problem("interface", SCHEMA, build, check=check, periodic=True)
