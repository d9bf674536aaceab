"""The square test in three dimensions (``type = "square"``; Saitoh & Makino 2013, SWIFT's
SquareTest_3D): a dense cube at the centre of a periodic box of lighter gas, both at one
pressure and at rest, every particle of one mass.  Exact answer: nothing moves; P = P0
everywhere and the density stays the initial step.

Density-energy SPH smooths the density across the cube's faces but not the internal
energy, so P = (gamma - 1) rho u overshoots on the light side of each face and undershoots
on the dense side: a spurious surface tension that rounds the cube (its corners empty, its
faces bulge).  The measures below show both: the pressure scatter, and the dense
particles that leave the cube or its corners."""

from __future__ import annotations

from typing import TYPE_CHECKING, NamedTuple

import numpy as np

from ..initial_conditions import InitialConditions, cubic_lattice
from ..vocabulary import Key, SceneError, positive
from .problem import Ladder, Problem

if TYPE_CHECKING:
    from .problem import ReportContext

SCHEMA = {
    "box_size": Key("float", 1.0, "side of the periodic box [length]", positive),
    "cube_size": Key(
        "float",
        0.5,
        "side of the dense cube at the box's centre; a whole number of lattice spacings [length]",
        positive,
    ),
    "resolution": Key(
        "int", 20, "lattice particles per box side outside the cube: spacing box_size / resolution", positive
    ),
    "density": Key("float", 1.0, "density outside the cube [mass/length^3]", positive),
    "density_ratio": Key(
        "float",
        4.0,
        "nominal density inside / outside: the cube's lattice has the whole number of particles per side nearest "
        "(cube_size / spacing) density_ratio^(1/3), and at equal particle mass its density follows from that count "
        "((16/10)^3 = 4.096 at the defaults) [1]",
        positive,
    ),
    "pressure": Key("float", 2.5, "pressure inside and outside the cube [mass/(length time^2)]", positive),
}

FACE_BAND = 2.0  # "near the faces": within this many outer lattice spacings of the cube's surface


class Geometry(NamedTuple):
    """The two lattices of a square-test scene."""

    spacing: float  # outside the cube [length]
    cells: int  # outer lattice spacings per cube side
    inner_cells: int  # particles per side of the cube's lattice
    inner_spacing: float  # [length]
    inner_density: float  # at equal particle mass [mass/length^3]

    @property
    def mass(self) -> float:
        return self.inner_density * self.inner_spacing**3

    @property
    def dense_count(self) -> int:
        """The dense particles, which come first in id order."""
        return self.inner_cells**3


def geometry(ic) -> Geometry:
    spacing = ic.box_size / ic.resolution
    cells = round(ic.cube_size / spacing)
    inner_cells = max(1, round(cells * ic.density_ratio ** (1.0 / 3.0)))
    inner_spacing = ic.cube_size / inner_cells
    return Geometry(spacing, cells, inner_cells, inner_spacing, ic.density * (spacing / inner_spacing) ** 3)


def check(values) -> None:
    """The cube fits in the box, sits on the outer lattice at its centre, and the gas is ideal."""
    ic = values["initial_conditions"]
    if ic["cube_size"] >= ic["box_size"]:
        raise SceneError(
            f"initial_conditions.cube_size = {ic['cube_size']:g}: must be < initial_conditions.box_size = {ic['box_size']:g}"
        )
    spacing = ic["box_size"] / ic["resolution"]
    cells = ic["cube_size"] / spacing
    if abs(cells - round(cells)) > 1e-6 * cells or (ic["resolution"] - round(cells)) % 2:
        raise SceneError(
            f"initial_conditions.cube_size = {ic['cube_size']:g}: must be a whole number of lattice spacings "
            f"(box_size / resolution = {spacing:g}) that leaves an even number of them across the box"
        )
    if values["eos"]["type"] != "ideal_gas":
        raise SceneError(
            f'eos.type = "{values["eos"]["type"]}": the square test needs "ideal_gas" (one pressure at two densities)'
        )


def lattices(ic) -> tuple[np.ndarray, np.ndarray]:
    """The cube's lattice points (first in id order), and the outer lattice's with the cube removed."""
    g = geometry(ic)
    centre = 0.5 * ic.box_size
    low, high = centre - 0.5 * ic.cube_size, centre + 0.5 * ic.cube_size
    inner = cubic_lattice((low,) * 3, (high,) * 3, g.inner_spacing)
    outer = cubic_lattice((0, 0, 0), (ic.box_size,) * 3, g.spacing)
    return inner, outer[np.any((outer < low) | (outer > high), axis=1)]


def build(scene, ic, eos, G, rng) -> InitialConditions:
    """The two lattices, u from each one's density at the common pressure, and that density."""
    g = geometry(ic)
    inner, outer = lattices(ic)
    position = np.concatenate([inner, outer])
    n = len(position)
    density = np.where(np.arange(n) < len(inner), g.inner_density, ic.density)
    mass = np.full(n, g.mass)
    info = [
        (
            f"square: {len(inner)} particles in the cube (density {g.inner_density:.4g}) + {len(outer)} outside "
            f"(density {ic.density:g}), periodic box {ic.box_size:g}"
        )
    ]
    return InitialConditions(
        position,
        np.zeros_like(position),
        mass,
        eos.internal_energy_of(density, np.full(n, ic.pressure)),
        scene.hydro.eta * (mass / density) ** (1.0 / 3.0),
        info=info,
        periodic_box=(ic.box_size,) * 3,
        density=density,  # where an evolved density starts (REMIX): the step itself, as SWIFT's ICs give it
    )


# -- the exact answer and the measurement -------------------------------------------------
def surface_distance(scene, position) -> np.ndarray:
    """Signed distance of each position from the initial cube's surface along the nearest
    axis, max_k |x_k - centre| - cube_size / 2: negative inside."""
    ic = scene.initial_conditions
    return np.max(np.abs(np.asarray(position) - 0.5 * ic.box_size), axis=1) - 0.5 * ic.cube_size


def _corner_count(scene, position) -> int:
    """Positions in the cube's corner directions: every |x_k - centre| > cube_size / 4."""
    ic = scene.initial_conditions
    return int(np.sum(np.all(np.abs(position - 0.5 * ic.box_size) > 0.25 * ic.cube_size, axis=1)))


class SquareMeasures(NamedTuple):
    """How far a run is from the static square."""

    pressure_scatter: float  # standard deviation of P / P0 over all particles
    face_rms: float  # r.m.s. of P / P0 - 1 within FACE_BAND outer spacings of the cube's surface
    face_max: float  # max |P / P0 - 1| there
    escaped: float  # fraction of the dense particles outside the initial cube
    corner_loss: float  # net fraction of the dense particles in the corner directions that left them
    max_speed: float  # max |v| / c over all particles

    @property
    def error(self) -> float:
        """The headline: the pressure scatter."""
        return self.pressure_scatter


def measures(simulation) -> SquareMeasures:
    scene = simulation.scene
    ic = scene.initial_conditions
    g = geometry(ic)
    p = simulation.particles("position", "velocity", "pressure", "sound_speed")
    ratio = p["pressure"] / ic.pressure
    distance = surface_distance(scene, p["position"])
    near = np.abs(distance) < FACE_BAND * g.spacing
    dense = np.arange(simulation.n) < g.dense_count
    start = _corner_count(scene, lattices(ic)[0])
    now = _corner_count(scene, p["position"][dense])
    return SquareMeasures(
        float(np.std(ratio)),
        float(np.sqrt(np.mean((ratio[near] - 1.0) ** 2))),
        float(np.max(np.abs(ratio[near] - 1.0))),
        float(np.mean(distance[dense] > 0)),
        1.0 - now / start if start else 0.0,
        float(np.max(np.linalg.norm(p["velocity"], axis=1) / p["sound_speed"])),
    )


def crossing_time(scene) -> float:
    """The cube's sound-crossing time, cube_size / c inside [time]."""
    ic = scene.initial_conditions
    gamma = scene.eos.gamma
    return ic.cube_size / np.sqrt(gamma * ic.pressure / geometry(ic).inner_density)


def report(run: ReportContext) -> None:
    """The square after a few sound-crossing times of the cube: the pressure scatter, the
    pressure blips at the faces and how far the cube has rounded."""
    resolution = 20 if run.quick else 40  # 40: 32^3 in the cube, the same 4.096 (SWIFT's size)
    simulation, seconds, energy, _ = run.run(
        "verify/square.toml", {"initial_conditions.resolution": resolution}, "square"
    )
    m = measures(simulation)
    crossings = simulation.time / crossing_time(simulation.scene)
    measure = (
        f"std(P/P0), t = {simulation.time:g} ({crossings:.1f} crossings); near the faces r.m.s. {m.face_rms:.3f}, "
        f"max {m.face_max:.3f}; dense escaped {m.escaped:.3f}, corner loss {m.corner_loss:.3f}; |dE/E| {energy:.1e}"
    )
    run.row("Square test", m.error, seconds, simulation, measure)
    run.log(
        f"verify: square: std(P/P0) {m.pressure_scatter:.4f}, faces r.m.s. {m.face_rms:.4f} max {m.face_max:.4f}, "
        f"escaped {m.escaped:.4f}, corner loss {m.corner_loss:.4f}, max v/c {m.max_speed:.3f}"
    )
    scene = simulation.scene
    ic = scene.initial_conditions
    p = simulation.particles("position", "pressure")
    g = geometry(ic)
    centre, half = 0.5 * ic.box_size, 0.5 * ic.cube_size
    dense = np.arange(simulation.n) < g.dense_count
    ratio = p["pressure"] / ic.pressure

    def profile(ax):
        distance = surface_distance(scene, p["position"])
        ax.plot(distance[~dense], ratio[~dense], ".", ms=1, label="outside particles")
        ax.plot(distance[dense], ratio[dense], ".", ms=1, label="cube particles")
        ax.axhline(1.0, color="k", lw=0.8, label="exact P = P0")
        ax.axvline(0.0, color="k", ls="--", lw=0.8)

    run.figure("square_pressure", profile, "max_k |x_k - centre| - cube_size/2 [length]", "P / P0")

    def section(ax):
        thin = np.abs(p["position"][:, 2] - centre) < 0.6 * g.spacing
        for kind, label in ((~dense, "outside particles"), (dense, "cube particles")):
            chosen = thin & kind
            ax.plot(p["position"][chosen, 0], p["position"][chosen, 1], ".", ms=2, label=label)
        edge = [centre - half, centre + half, centre + half, centre - half, centre - half]
        ax.plot(edge, np.roll(edge, 1), "k--", lw=0.8, label="initial cube")
        ax.set_aspect("equal")

    run.figure("square_section", section, "x [length]", "y [length] (|z - centre| < 0.6 spacing)")


LADDER = Ladder(
    "verify/square.toml",
    # the cube must sit on the lattice with an even number of spacings across the box: multiples
    # of 20; 80 (710 000 particles) would take the better part of an hour here
    tuple({"initial_conditions.resolution": r} for r in (20, 40)),
    tuple({"initial_conditions.resolution": r} for r in (20, 40)),
    lambda simulation: measures(simulation).pressure_scatter,
    "std(P / P0), t = 1",
)

PROBLEM = Problem("square", SCHEMA, build, check=check, periodic=True)
