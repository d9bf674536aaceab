"""The Kelvin-Helmholtz instability at a planetary interface (``type =
"kelvin_helmholtz_planetary"``): the set-up of SWIFT's
``examples/Planetary/KelvinHelmholtz_EarthLike_3D`` (Sandnes et al. 2025, section 4.4),
with sharp density and velocity jumps between two planetary materials at one pressure.

A band |y - y_mid| < 1/4 of the denser material (ANEOS Fe85Si15 at about 10 000 kg/m^3 by
default) moves at +U in x between two bands of the lighter one (ANEOS forsterite, 5000
kg/m^3) moving at -U, both at 120 GPa (each band's u solved for it), in a box periodic in
x, y and z, one box side L = 1 across x (Earth's radius, in the scene's units) and a few
lattice layers thick in z.  Every particle has one mass: the outer bands are a cubic
lattice; the inner one is finer by about (rho_inner / rho_outer)^(1/3), with whole numbers
of particles across x and z and its rows spaced in y so that it has its nominal density
(as SWIFT's example, nearly cubic).  The bands meet with the mean of their row spacings
between their facing rows, so the box's y side is 2 n_outer s_outer + n_inner s_inner.
The seed v_y = A (2 U) sin(4 pi x / L) excites the mode of wavelength L/2, two waves
along each interface.

The mode's amplitude is McNally et al.'s (2012) measure (their eqs. 6-9, as in
kelvin_helmholtz.py, weighted by exp(-k |y - y_interface|) about the nearer interface,
each particle by its volume m / rho): M(t) / M(0).  The reference is linear theory for a
sharp interface between incompressible fluids (Chandrasekhar 1961, ch. XI): the mode grows
as exp(sigma t) with

    sigma = k |2 U| sqrt(rho_1 rho_2) / (rho_1 + rho_2),     k = 4 pi / L,

so that tau_KH = 2 pi / sigma, the time SWIFT's example is measured in (its 10 520 s run
is 2 tau_KH).  The Mach number of the shear is about 0.07 at 120 GPa, where the flow is
nearly incompressible; the measure is the fitted d ln M / dt over the linear phase
(FIT_WINDOW, in tau_KH) against sigma.  SPH smooths the density jump over a kernel, which
lowers the growth; a scheme that treats the interface well comes closer to sigma.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, NamedTuple

import numpy as np

from ..eos.materials import material, material_name
from ..initial_conditions import InitialConditions
from ..units import Units
from ..vocabulary import Key, SceneError, at_least, positive
from .gresho import thin_box_check
from .interface import internal_energy_at, lattice_density_factor
from .problem import Problem

if TYPE_CHECKING:
    from .problem import ReportContext

PLANETARY_FAMILIES = ("tillotson", "hm80", "sesame", "aneos")


def _planetary(value):
    family = material(value).family
    if family in PLANETARY_FAMILIES:
        return None
    return f"{material_name(value)} is a {family} material; give a planetary one ({', '.join(PLANETARY_FAMILIES)})"


SCHEMA = {
    "material_inner": Key(
        "material", "ANEOS_Fe85Si15", "material of the inner, denser band (within 1/4 of the middle in y)", _planetary
    ),
    "material_outer": Key("material", "ANEOS_forsterite", "material of the two outer bands", _planetary),
    "density_inner_kg_m3": Key(
        "float",
        10_000.0,
        "density of the inner band [kg/m^3]: at equal particle mass its lattice has the whole number of particles "
        "across x nearest resolution (rho_inner / rho_outer)^(1/3), with its rows spaced in y for this density",
        positive,
    ),
    "density_outer_kg_m3": Key("float", 5000.0, "density of the outer bands [kg/m^3]", positive),
    "pressure_Pa": Key("float", 1.2e11, "pressure of every band; each band's u is solved for it [Pa]", positive),
    "shear_speed_m_s": Key(
        "float", 637.1, "U: the inner band moves at +U in x, the outer bands at -U (SWIFT: L / 1e4 s) [m/s]", positive
    ),
    "seed": Key("float", 0.01, "A: the seed v_y = A (2 U) sin(4 pi x / L) [1]", positive),
    "resolution": Key("int", 32, "lattice particles across x in the outer bands (SWIFT's example: 128)", at_least(8)),
    "layers": Key(
        "int",
        6,
        "lattice layers in z in the outer bands; the z side of the box is layers / resolution (must exceed 2.4 "
        "kernel supports)",
        positive,
    ),
}

WAVENUMBER = 4.0 * np.pi  # of the seeded mode, for a box side of 1: wavelength 1/2 [1/length]
FIT_WINDOW = (0.2, 0.7)  # the linear phase, in tau_KH, over which d ln M / dt is fitted


class Lattices(NamedTuple):
    """The set-up's geometry in box sides (x side 1): what the keys alone fix."""

    outer_spacing: float
    inner_spacing: float  # in x and, nearly, z
    inner_row_spacing: float  # in y: what makes the inner band's density the nominal one at equal mass
    outer_rows: int  # rows of each outer band
    inner_rows: int
    inner_layers: int  # z layers of the inner lattice
    depth: float  # the box's z side

    @property
    def box(self) -> tuple[float, float, float]:
        return 1.0, 2 * self.outer_rows * self.outer_spacing + self.inner_rows * self.inner_row_spacing, self.depth

    @property
    def interfaces(self) -> tuple[float, float]:
        """y of the lower and the upper interface."""
        lower = self.outer_rows * self.outer_spacing
        return lower, lower + self.inner_rows * self.inner_row_spacing

    @property
    def particles(self) -> int:
        outer_x, outer_z = round(1.0 / self.outer_spacing), round(self.depth / self.outer_spacing)
        inner_x = round(1.0 / self.inner_spacing)
        return 2 * outer_x * self.outer_rows * outer_z + inner_x * self.inner_rows * self.inner_layers


def lattices(ic) -> Lattices:
    """The lattices of an initial_conditions section (bands() adds the thermodynamics)."""
    outer_spacing = 1.0 / ic.resolution
    across = max(4, round(ic.resolution * (ic.density_inner_kg_m3 / ic.density_outer_kg_m3) ** (1.0 / 3.0)))
    inner_spacing = 1.0 / across
    depth = ic.layers * outer_spacing
    inner_layers = max(1, round(depth / inner_spacing))
    # equal masses: rho_inner s_in dz dy = rho_outer s_out^3
    row_spacing = (
        ic.density_outer_kg_m3 * outer_spacing**3 / (ic.density_inner_kg_m3 * inner_spacing * depth / inner_layers)
    )
    inner_rows = max(1, round(0.5 / row_spacing))
    outer_rows = max(1, round(0.25 / outer_spacing))
    return Lattices(outer_spacing, inner_spacing, row_spacing, outer_rows, inner_rows, inner_layers, depth)


class Bands(NamedTuple):
    """The set-up in code units: its lattices and each band's state."""

    lattices: Lattices
    density_outer: float
    density_inner: float
    internal_energy_outer: float
    internal_energy_inner: float
    speed: float  # U

    @property
    def box(self) -> tuple[float, float, float]:
        return self.lattices.box

    @property
    def mass(self) -> float:
        return self.density_outer * self.lattices.outer_spacing**3

    @property
    def growth_rate(self) -> float:
        """sigma of linear theory (the module docstring) [1/time]."""
        rho1, rho2 = self.density_inner, self.density_outer
        return WAVENUMBER * 2.0 * self.speed * np.sqrt(rho1 * rho2) / (rho1 + rho2)


def bands(scene) -> Bands:
    """The lattices, densities and internal energies of the scene's bands."""
    ic = scene.initial_conditions
    units = Units.from_scene(scene.units)
    density_outer = ic.density_outer_kg_m3 / units.density_si
    density_inner = ic.density_inner_kg_m3 / units.density_si
    factor = lattice_density_factor(scene.hydro)  # u solved at each lattice's SPH density: the bulk starts at P0
    u_outer, u_inner = (
        internal_energy_at(m, factor * rho * units.density_si, ic.pressure_Pa, "pressure_Pa") / units.specific_energy_si
        for m, rho in ((ic.material_outer, density_outer), (ic.material_inner, density_inner))
    )
    return Bands(lattices(ic), density_outer, density_inner, u_outer, u_inner, ic.shear_speed_m_s / units.speed_si)


def check(values) -> None:
    ic = values["initial_conditions"]
    if ic["material_inner"] == ic["material_outer"]:
        raise SceneError(
            f"initial_conditions.material_outer = {ic['material_outer']}: must differ from material_inner "
            "(an interface between two materials)"
        )
    if ic["density_inner_kg_m3"] < ic["density_outer_kg_m3"]:
        raise SceneError(
            f"initial_conditions.density_inner_kg_m3 = {ic['density_inner_kg_m3']:g}: the inner band is the denser "
            f"(density_outer_kg_m3 = {ic['density_outer_kg_m3']:g})"
        )
    thin_box_check("layers", ic["layers"], ic["layers"], values)


def row_lattice(nx: int, ny: int, nz: int, row_spacing: float, depth: float, y0: float) -> np.ndarray:
    """Points of a lattice nx x ny x nz filling [0, 1) in x and [0, depth) in z, its rows
    row_spacing apart in y from y0 + row_spacing / 2 up (also the Rayleigh-Taylor problem's)."""
    x = (np.arange(nx) + 0.5) * (1.0 / nx)
    y = y0 + (np.arange(ny) + 0.5) * row_spacing
    z = (np.arange(nz) + 0.5) * (depth / nz)
    xx, yy, zz = np.meshgrid(x, y, z, indexing="ij")
    return np.stack([xx.ravel(), yy.ravel(), zz.ravel()], axis=1)


def build(scene, ic, eos, G, rng) -> InitialConditions:
    b = bands(scene)
    g = b.lattices
    lower_y, upper_y = g.interfaces
    outer_x, inner_x = round(1.0 / g.outer_spacing), round(1.0 / g.inner_spacing)
    outer_z = round(g.depth / g.outer_spacing)
    lower = row_lattice(outer_x, g.outer_rows, outer_z, g.outer_spacing, g.depth, 0.0)
    inner = row_lattice(inner_x, g.inner_rows, g.inner_layers, g.inner_row_spacing, g.depth, lower_y)
    upper = row_lattice(outer_x, g.outer_rows, outer_z, g.outer_spacing, g.depth, upper_y)
    position = np.concatenate([lower, inner, upper])
    n = len(position)
    is_inner = np.zeros(n, dtype=bool)
    is_inner[len(lower) : len(lower) + len(inner)] = True
    velocity = np.zeros((n, 3))
    velocity[:, 0] = np.where(is_inner, b.speed, -b.speed)
    velocity[:, 1] = ic.seed * 2.0 * b.speed * np.sin(WAVENUMBER * position[:, 0])
    mass = np.full(n, b.mass)
    density = np.where(is_inner, b.density_inner, b.density_outer)
    rho_si = Units.from_scene(scene.units).density_si
    info = [
        (
            f"kelvin_helmholtz_planetary: {len(inner)} particles of {material_name(ic.material_inner)} at "
            f"{b.density_inner * rho_si:.6g} kg/m^3 between {len(lower) + len(upper)} of "
            f"{material_name(ic.material_outer)} at {b.density_outer * rho_si:.6g} kg/m^3, P = {ic.pressure_Pa:.4g} Pa; "
            f"periodic box 1 x {b.box[1]:.6g} x {b.box[2]:.6g}; linear growth rate sigma = {b.growth_rate:.6g}, "
            f"tau_KH = {2 * np.pi / b.growth_rate:.6g} [time]"
        )
    ]
    return InitialConditions(
        position,
        velocity,
        mass,
        np.where(is_inner, b.internal_energy_inner, b.internal_energy_outer),
        scene.hydro.eta * (mass / density) ** (1.0 / 3.0),
        material_id=np.where(is_inner, ic.material_inner, ic.material_outer).astype(np.int32),
        info=info,
        periodic_box=b.box,
        density=lattice_density_factor(scene.hydro) * density,
    )


# -- the measurement ----------------------------------------------------------------------
def mode_amplitude(b: Bands, position, velocity, volume) -> float:
    """McNally's M (the module docstring): each particle weighted by its volume and by
    exp(-k |y - y_interface|) about the nearer interface."""
    x, y = position[:, 0], np.mod(position[:, 1], b.box[1])
    lower, upper = b.lattices.interfaces
    distance = np.where(y < 0.5 * (lower + upper), np.abs(y - lower), np.abs(y - upper))
    weight = volume * np.exp(-WAVENUMBER * distance)
    d = weight.sum()
    s = np.sum(weight * velocity[:, 1] * np.sin(WAVENUMBER * x)) / d
    c = np.sum(weight * velocity[:, 1] * np.cos(WAVENUMBER * x)) / d
    return float(2.0 * np.hypot(s, c))


def simulation_amplitude(b: Bands, simulation) -> float:
    p = simulation.particles("position", "velocity", "mass", "density")
    return mode_amplitude(b, p["position"], p["velocity"], p["mass"] / p["density"])


class Growth(NamedTuple):
    """A run's mode growth against linear theory."""

    time: np.ndarray  # [tau_KH]
    amplitude: np.ndarray  # M / M(0)
    rate: float  # d ln M / dt over FIT_WINDOW, in units of sigma

    @property
    def deviation(self) -> float:
        """|rate / sigma - 1|."""
        return float(abs(self.rate - 1.0))


def growth(b: Bands, times, amplitudes, window=FIT_WINDOW) -> Growth:
    """M / M(0) against t / tau_KH and the fitted rate over window in units of sigma (NaN
    where the run holds fewer than two times in it).  A sample counts as in the window when
    it is within a quarter of the samples' spacing of it: AmplitudeSeries takes each at the
    first step at or after its time, so a run's 0.7 tau_KH is 0.701 and a snapshot's 0.7."""
    tau = 2.0 * np.pi / b.growth_rate
    t = np.asarray(times, dtype=np.float64) / tau
    m = np.asarray(amplitudes, dtype=np.float64) / amplitudes[0]
    slack = 0.25 * float(np.median(np.diff(t))) if len(t) > 1 else 0.0
    inside = (t >= window[0] - slack) & (t <= window[1] + slack)
    rate = float(np.polyfit(t[inside], np.log(m[inside]), 1)[0]) / (2.0 * np.pi) if inside.sum() >= 2 else np.nan
    return Growth(t, m, rate)


class AmplitudeSeries:
    """M(t) of a run every `every` tau_KH (an observe callback for run_scene)."""

    def __init__(self, b: Bands, every: float = 0.05):
        self.bands = b
        self.every = every * 2.0 * np.pi / b.growth_rate
        self.times: list[float] = []
        self.amplitudes: list[float] = []

    def __call__(self, simulation) -> None:
        if not self.times or simulation.time >= (round(self.times[-1] / self.every) + 1) * self.every * (1 - 1e-9):
            self.times.append(simulation.time)
            self.amplitudes.append(simulation_amplitude(self.bands, simulation))


SCENE = "verify/kelvin_helmholtz_planetary.toml"
REPORT_SCHEMES = {"plain": {}, "remix": {"hydro.scheme": "remix"}}
"""The hydro schemes the report compares here: the scene keys each sets."""


def report(run: ReportContext) -> None:
    """SWIFT's Earth-like set-up at resolutions 32 and 64 (32 in the quick report) to 0.8
    tau_KH, under the standard scheme and REMIX; the figure shows M / M(0) against linear
    theory, log y."""
    curves = []
    for scheme, keys in REPORT_SCHEMES.items():
        for resolution in (32,) if run.quick else (32, 64):
            overrides = {"initial_conditions.resolution": resolution, **keys}
            try:
                b = bands(run.scene(SCENE, overrides))
            except SceneError as error:  # the ANEOS tables come with the [planets] extra
                run.log(f"verify: planetary Kelvin-Helmholtz not run: {error}")
                return
            series = AmplitudeSeries(b)
            t_end = 0.8 * 2.0 * np.pi / b.growth_rate
            name = f"kelvin_helmholtz_planetary_{scheme}_{resolution}"
            simulation, seconds, energy, _ = run.run(SCENE, {**overrides, "run.t_end": t_end}, name, observe=series)
            result = growth(b, series.times, series.amplitudes)
            measure = (
                f"abs(rate / sigma - 1): d ln M/dt over {FIT_WINDOW[0]:g}-{FIT_WINDOW[1]:g} tau_KH is "
                f"{result.rate:.3f} sigma (sharp-interface linear theory); M/M0 at {result.time[-1]:.2f} tau_KH: "
                f"{result.amplitude[-1]:.3g}; |dE/E| {energy:.1e}"
            )
            setting = f"Kelvin-Helmholtz, planetary (SWIFT's Earth-like), {scheme}, resolution {resolution}"
            run.row(setting, result.deviation, seconds, simulation, measure, scheme=scheme)
            run.log(
                f"verify: planetary Kelvin-Helmholtz, {scheme}, resolution {resolution}: rate {result.rate:.3f} "
                f"sigma ({simulation.n} particles, {seconds:.1f} s)"
            )
            curves.append((f"{scheme}, resolution {resolution} ({simulation.n} particles)", result))
    fine = np.linspace(0.0, 0.8, 81)

    def draw(ax):
        for label, result in curves:
            ax.plot(result.time, result.amplitude, "o-", ms=3, label=label)
        ax.plot(fine, np.exp(2.0 * np.pi * fine), "k-", label="linear theory, exp(2 pi t / tau_KH)")

    run.figure("kelvin_helmholtz_planetary", draw, "time [tau_KH]", "M / M(0)", log_y=True)


PROBLEM = Problem("kelvin_helmholtz_planetary", SCHEMA, build, check=check, periodic=True)
