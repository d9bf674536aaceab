"""The Rayleigh-Taylor instability in its linear phase (``type = "rayleigh_taylor"``): a
heavy fluid above a light one under constant gravity, measured against the growth rate of
linear theory (the REMIX paper's test, Sandnes et al. 2025, section 4.6, and SWIFT's
``examples/Planetary/RayleighTaylor_EarthLike_3D``, which judge it by eye).

SWIFT holds its fluids between layers of fixed boundary particles, which planetsim has
not; here the box is periodic in x, y and z and the scene's slab gravity (external.
slab_gravity = g, external.slab_plane = y_p) pulls every particle towards the plane y = y_p:
a_y = -g sign(y - y_p).  The light fluid fills |y - y_p| < L_y / 4, the heavy one the rest
(it wraps around the box's y ends), so the box holds two unstable interfaces at
y_p +- L_y / 4, mirror images of each other; "up" is away from the plane.  The field's
kinks, at y_p and y_p + L_y / 2, lie inside uniform fluid, where by the mirror symmetry the
vertical velocity of the mode vanishes: each layer is as deep as between rigid walls.

The box is L_x = 1 (the wavelength lambda of the seeded mode) by L_y = 4 (each layer one
wavelength deep) by a few lattice spacings in z.  Every particle has one mass: the light
fluid is a cubic lattice of spacing 1 / resolution; the heavy one has the whole number of
particles across x nearest resolution (rho_heavy / rho_light)^(1/3), as many in z as
nearest make its cells cubic, and its rows spaced in y so that it fills its two units of y
with an even number of rows (its density is then within a percent or so of the key's, and
the set-up's A uses the density the lattice has).  Facing rows of the two lattices are the
mean of their row spacings apart, as SWIFT's makeIC shifts its lattices.

The state is hydrostatic: with h = |y - y_p| (the nearest image) and h_i = 1 the height of
the interface, P = P_i + rho_light g (h_i - h) in the light fluid and P = P_i - rho_heavy
g (h - h_i) in the heavy one, u = P / ((gamma - 1) rho) at each lattice's density (the SPH
pressure and density are then both the lattice's kernel-sum factor off, which cancels in
grad P / rho).  The seed is the linear eigenmode of that geometry at zero displacement, in
velocity alone: with z = h - h_i the height above the nearer interface,

    v_up = W cos(k x) sinh(k (1 - |z|)) / sinh(k),   v_x = sign(z) W sin(k x) cosh(k (1 - |z|)) / sinh(k),

(v_up = v_y above the plane, -v_y below; incompressible, zero at the mirror planes).
Linear theory for a sharp interface between incompressible fluids in layers of depth d
between walls (Chandrasekhar 1961, ch. X) gives the growth rate

    sigma = sqrt(A g k tanh(k d)),   A = (rho_heavy - rho_light) / (rho_heavy + rho_light),

(tanh(2 pi) = 1 - 7e-6: the deep-layer sqrt(A g k)), and from zero displacement the mode's
velocity amplitude M(t) = M(0) cosh(sigma t), its displacement M(0) sinh(sigma t) / sigma.
M is the mass-weighted least-squares projection of v_up onto the mode's shape, the mode's
displacement the same projection of the particles' upward displacements since t = 0; sigma
is fitted to the displacement over FIT_WINDOW (in sigma t; growth() says why not to M).  Two departures from the incompressible theory are small at the default P_i = 10
(c about 4 against sigma lambda = 1.45): the compressibility, and the convective
stratification of a uniform density under a pressure gradient (|N^2| = g^2 rho / (gamma P),
about 0.06 and 0.12 against sigma^2 = 2.09, which lower sigma by about 1%).
"""

from __future__ import annotations

from typing import TYPE_CHECKING, NamedTuple

import numpy as np

from ..initial_conditions import InitialConditions
from ..vocabulary import Key, SceneError, at_least, positive
from .gresho import thin_box_check
from .interface import lattice_density_factor
from .kelvin_helmholtz_planetary import row_lattice
from .problem import Problem

if TYPE_CHECKING:
    from .problem import ReportContext

SCHEMA = {
    "resolution": Key(
        "int",
        16,
        "lattice particles per unit length in the light fluid (the heavy one's is finer) [1/length]",
        at_least(8),
    ),
    "layers": Key(
        "int",
        6,
        "lattice layers in z in the light fluid; the z side of the box is layers / resolution "
        "(must exceed 2.4 kernel supports)",
        positive,
    ),
    "density_light": Key(
        "float", 1.0, "density of the light fluid, within 1 of external.slab_plane in y [mass/length^3]", positive
    ),
    "density_heavy": Key(
        "float",
        2.0,
        "nominal density of the heavy fluid, above the light one (its lattice's is within about a percent) "
        "[mass/length^3]",
        positive,
    ),
    "pressure": Key("float", 10.0, "P_i, the pressure at the interfaces [mass/(length time^2)]", positive),
    "amplitude": Key(
        "float",
        0.007,
        "W, the seed's vertical velocity at the interfaces' crests (the module's eigenmode) [length/time]",
        positive,
    ),
}

WAVELENGTH = 1.0  # of the seeded mode: the box's x side [length]
WAVENUMBER = 2.0 * np.pi / WAVELENGTH  # [1/length]
LAYER_DEPTH = 1.0  # of each fluid on either side of an interface, a quarter of the box's y side [length]
BOX_Y = 4.0 * LAYER_DEPTH
FIT_WINDOW = (0.5, 2.5)  # sigma t of the fit: past the start, before the mode leaves the linear phase
END = 2.5  # the runs' end, in sigma t


class Lattices(NamedTuple):
    """The set-up's geometry: what the keys alone fix."""

    light_spacing: float
    heavy_spacing: float  # in x
    heavy_layers: int  # in z
    heavy_rows: int  # in y, even (no row on the field's kink at y_p + L_y / 2)
    depth: float  # the box's z side

    @property
    def box(self) -> tuple[float, float, float]:
        return WAVELENGTH, BOX_Y, self.depth

    @property
    def light_rows(self) -> int:
        return round(2.0 * LAYER_DEPTH / self.light_spacing)

    @property
    def heavy_row_spacing(self) -> float:
        return 2.0 * LAYER_DEPTH / self.heavy_rows

    @property
    def light_counts(self) -> tuple[int, int, int]:
        """Particles along x, y and z."""
        return round(WAVELENGTH / self.light_spacing), self.light_rows, round(self.depth / self.light_spacing)

    @property
    def heavy_counts(self) -> tuple[int, int, int]:
        return round(WAVELENGTH / self.heavy_spacing), self.heavy_rows, self.heavy_layers

    @property
    def particles(self) -> int:
        return int(np.prod(self.light_counts) + np.prod(self.heavy_counts))

    @property
    def mass(self) -> float:
        """Of every particle, per unit light-fluid density [length^3]."""
        return self.light_spacing**3

    @property
    def heavy_density_ratio(self) -> float:
        """rho_heavy / rho_light as the lattices have it, at equal masses."""
        cell = self.heavy_spacing * self.heavy_row_spacing * (self.depth / self.heavy_layers)
        return self.mass / cell


def lattices(ic) -> Lattices:
    """The lattices of an initial_conditions section."""
    light = 1.0 / ic.resolution
    depth = ic.layers * light
    across = max(4, round(ic.resolution * (ic.density_heavy / ic.density_light) ** (1.0 / 3.0)))
    heavy = WAVELENGTH / across
    heavy_layers = max(1, round(depth / heavy))
    # equal masses: rho_heavy heavy (depth / heavy_layers) row = rho_light light^3
    row = ic.density_light * light**3 / (ic.density_heavy * heavy * depth / heavy_layers)
    heavy_rows = max(2, 2 * round(LAYER_DEPTH / row))
    return Lattices(light, heavy, heavy_layers, heavy_rows, depth)


class Setup(NamedTuple):
    """The set-up in code units: its lattices, the field and each fluid's state."""

    lattices: Lattices
    gravity: float  # g
    plane: float  # y_p
    density_light: float
    density_heavy: float  # as the lattice has it
    pressure: float  # P_i
    amplitude: float  # W

    @property
    def box(self) -> tuple[float, float, float]:
        return self.lattices.box

    @property
    def atwood(self) -> float:
        return (self.density_heavy - self.density_light) / (self.density_heavy + self.density_light)

    @property
    def growth_rate(self) -> float:
        """sigma of linear theory (the module docstring) [1/time]."""
        return float(np.sqrt(self.atwood * self.gravity * WAVENUMBER * np.tanh(WAVENUMBER * LAYER_DEPTH)))

    def heights(self, position) -> np.ndarray:
        """y - y_p of the plane's nearest image, in [-L_y / 2, L_y / 2) [length]."""
        offset = np.asarray(position, dtype=np.float64)[:, 1] - self.plane
        return offset - BOX_Y * np.floor(offset / BOX_Y + 0.5)

    def pressure_at(self, heights) -> np.ndarray:
        """The hydrostatic P at these heights (heights(); the module docstring)."""
        above = np.abs(heights) - LAYER_DEPTH  # z: the height above the nearer interface
        return np.where(
            above < 0,
            self.pressure - self.density_light * self.gravity * above,
            self.pressure - self.density_heavy * self.gravity * above,
        )

    def mode_shape(self, position) -> tuple[np.ndarray, np.ndarray]:
        """(v_up, v_x) of the eigenmode of unit W at these positions (the module docstring)."""
        x = np.asarray(position, dtype=np.float64)[:, 0]
        above = np.abs(self.heights(position)) - LAYER_DEPTH
        scale = np.sinh(WAVENUMBER * LAYER_DEPTH)
        rest = WAVENUMBER * (LAYER_DEPTH - np.abs(above))
        v_up = np.cos(WAVENUMBER * x) * np.sinh(rest) / scale
        v_x = np.sign(above) * np.sin(WAVENUMBER * x) * np.cosh(rest) / scale
        return v_up, v_x


def setup(scene) -> Setup:
    """The lattices, field and thermodynamic state of a scene."""
    ic = scene.initial_conditions
    g = lattices(ic)
    return Setup(
        g,
        scene.external.slab_gravity,
        scene.external.slab_plane,
        ic.density_light,
        ic.density_light * g.heavy_density_ratio,
        ic.pressure,
        ic.amplitude,
    )


def check(values) -> None:
    ic, external, eos = values["initial_conditions"], values["external"], values["eos"]
    if external["slab_gravity"] <= 0:
        raise SceneError(
            f"external.slab_gravity = {external['slab_gravity']:g}: the rayleigh_taylor problem needs its gravity; "
            "give g > 0"
        )
    if eos["type"] != "ideal_gas":
        raise SceneError(
            f"eos.type = {eos['type']!r}: the rayleigh_taylor problem's hydrostatic state needs an ideal gas; "
            'set eos.type = "ideal_gas"'
        )
    if ic["density_heavy"] <= ic["density_light"]:
        raise SceneError(
            f"initial_conditions.density_heavy = {ic['density_heavy']:g}: must exceed density_light = "
            f"{ic['density_light']:g} (heavy above light is the unstable case)"
        )
    bottom = ic["pressure"] - 1.05 * ic["density_heavy"] * external["slab_gravity"] * LAYER_DEPTH  # 5%: the lattice's
    if bottom <= 0:
        raise SceneError(
            f"initial_conditions.pressure = {ic['pressure']:g}: the heavy fluid's pressure falls to {bottom:.3g} "
            f"at its top; give more than {1.05 * ic['density_heavy'] * external['slab_gravity'] * LAYER_DEPTH:.3g}"
        )
    thin_box_check("layers", ic["layers"], ic["layers"], values)


def build(scene, ic, eos, G, rng) -> InitialConditions:
    s = setup(scene)
    g = s.lattices
    # the light lattice from y_p - 1 up, the heavy one from y_p + 1 up, wrapping through y = L_y
    light = row_lattice(*g.light_counts, g.light_spacing, g.depth, s.plane - LAYER_DEPTH)
    heavy = row_lattice(*g.heavy_counts, g.heavy_row_spacing, g.depth, s.plane + LAYER_DEPTH)
    position = np.concatenate([light, heavy])
    position[:, 1] = np.mod(position[:, 1], BOX_Y)
    n = len(position)
    is_heavy = np.arange(n) >= len(light)
    density = np.where(is_heavy, s.density_heavy, s.density_light)
    heights = s.heights(position)
    u = eos.internal_energy_of(density, s.pressure_at(heights))
    v_up, v_x = s.mode_shape(position)
    velocity = np.zeros((n, 3))
    velocity[:, 0] = s.amplitude * v_x
    velocity[:, 1] = s.amplitude * v_up * np.sign(heights)
    mass = np.full(n, s.density_light * g.mass)
    info = [
        (
            f"rayleigh_taylor: {len(heavy)} heavy particles (rho {s.density_heavy:.6g}) around {len(light)} light "
            f"(rho {s.density_light:.6g}) within 1 of y = {s.plane:g}, g = {s.gravity:g} towards it, P_i = "
            f"{s.pressure:g}; periodic box 1 x {BOX_Y:g} x {g.depth:.6g}; A = {s.atwood:.5f}, linear growth "
            f"rate sigma = {s.growth_rate:.6g} [1/time]"
        )
    ]
    return InitialConditions(
        position,
        velocity,
        mass,
        u,
        scene.hydro.eta * (mass / density) ** (1.0 / 3.0),
        info=info,
        periodic_box=s.box,
        density=lattice_density_factor(scene.hydro) * density,  # where an evolved density starts (REMIX)
    )


# -- the measurement ----------------------------------------------------------------------
def mode_amplitude(s: Setup, position, velocity, mass) -> float:
    """M: the mass-weighted least-squares projection of v_up onto the eigenmode's v_up of unit
    W (the module docstring); W at t = 0."""
    shape, _ = s.mode_shape(position)
    v_up = velocity[:, 1] * np.sign(s.heights(position))
    return float(np.sum(mass * shape * v_up) / np.sum(mass * shape * shape))


def mode_displacement(s: Setup, position, initial_position, mass) -> float:
    """The mode's displacement: the same projection of each particle's upward displacement
    since t = 0 (by the initial heights; the linear theory's M(0) sinh(sigma t) / sigma)."""
    shape, _ = s.mode_shape(initial_position)
    offset = np.asarray(position, dtype=np.float64)[:, 1] - initial_position[:, 1]
    offset -= BOX_Y * np.floor(offset / BOX_Y + 0.5)
    up = offset * np.sign(s.heights(initial_position))
    return float(np.sum(mass * shape * up) / np.sum(mass * shape * shape))


class AmplitudeSeries:
    """M(t) and the mode's displacement every `every` in sigma t (an observe callback for
    sim.report.runs.run_scene; the first call is t = 0, whose positions it keeps)."""

    def __init__(self, s: Setup, every: float = 0.1):
        self.setup = s
        self.every = every / s.growth_rate
        self.times: list[float] = []
        self.amplitudes: list[float] = []
        self.displacements: list[float] = []
        self._initial: np.ndarray | None = None

    def __call__(self, simulation) -> None:
        if self.times and simulation.time < (round(self.times[-1] / self.every) + 1) * self.every * (1 - 1e-9):
            return
        p = simulation.particles("position", "velocity", "mass")
        if self._initial is None:
            self._initial = p["position"].astype(np.float64)
        self.times.append(simulation.time)
        self.amplitudes.append(mode_amplitude(self.setup, p["position"], p["velocity"], p["mass"]))
        self.displacements.append(mode_displacement(self.setup, p["position"], self._initial, p["mass"]))


class Growth(NamedTuple):
    """A run's mode growth against linear theory."""

    time: np.ndarray  # sigma t
    amplitude: np.ndarray  # M / M(0)
    displacement: np.ndarray  # the mode's displacement in units of M(0) / sigma (linear theory: sinh(sigma t))
    rate: float  # the growth rate fitted to the displacement over the window, in units of sigma
    largest_slope: float  # k times the largest |displacement| [length]: well below 1 while the mode is linear

    @property
    def deviation(self) -> float:
        """rate / sigma - 1 (signed)."""
        return float(self.rate - 1.0)


def fitted_rate(t, displacement) -> float:
    """r of the best fit displacement = a sinh(r t) (t in units of 1 / sigma), each point
    weighted by 1 / sinh(r t), so that each counts by its relative misfit: for each r the
    best a is the mean of displacement / sinh(r t), and r minimises the spread about it
    (golden-section search over r in [0.05, 4]; a growing mode has one minimum there).  0 where
    the best fit is at the search's lower end: a displacement that stops growing and turns
    back within the window (the standard scheme's held interface) has no growth rate."""

    def misfit(r: float) -> float:
        ratio = displacement / np.sinh(r * t)
        return float(np.sum((ratio - ratio.mean()) ** 2) / ratio.mean() ** 2)

    lo, hi = 0.05, 4.0
    golden = (np.sqrt(5.0) - 1.0) / 2.0
    a, b = hi - golden * (hi - lo), lo + golden * (hi - lo)
    fa, fb = misfit(a), misfit(b)
    while hi - lo > 1e-6:
        if fa < fb:
            hi, b, fb = b, a, fa
            a = hi - golden * (hi - lo)
            fa = misfit(a)
        else:
            lo, a, fa = a, b, fb
            b = lo + golden * (hi - lo)
            fb = misfit(b)
    rate = 0.5 * (lo + hi)
    return 0.0 if rate < 0.05 + 1e-3 else rate


def growth(s: Setup, times, amplitudes, displacements, window=FIT_WINDOW) -> Growth:
    """M / M(0) and the displacement in units of M(0) / sigma against sigma t, and the growth
    rate in units of sigma fitted to the displacement over window (sigma t; NaN where the
    series holds fewer than three times in it).  The displacement is fitted, not M: M carries
    the acoustic ringing of the interface's start (its period about 0.3 sigma t, tens of
    percent of M), which the displacement, M's time integral, averages out."""
    t = np.asarray(times, dtype=np.float64) * s.growth_rate
    m = np.asarray(amplitudes, dtype=np.float64) / amplitudes[0]
    d = np.asarray(displacements, dtype=np.float64) * s.growth_rate / amplitudes[0]
    inside = (t >= window[0] - 1e-9) & (t <= window[1] + 1e-9)
    rate = fitted_rate(t[inside], d[inside]) if inside.sum() >= 3 else float("nan")
    return Growth(t, m, d, rate, float(WAVENUMBER * np.max(np.abs(displacements))))


SCENE = "verify/rayleigh_taylor.toml"
REPORT_SCHEMES = {"standard": {}, "remix": {"hydro.scheme": "remix"}}
"""The hydro schemes the report compares: the scene keys each sets."""
QUICK_RESOLUTIONS = (12, 16)
RESOLUTIONS = (12, 16, 24)


def run_growth(run: ReportContext, scene_name: str, overrides: dict, name: str):
    """(growth, simulation, wall seconds, max |dE/E|) of one run to sigma t = END."""
    s = setup(run.scene(scene_name, overrides))
    series = AmplitudeSeries(s)
    t_end = END / s.growth_rate
    simulation, seconds, energy, _ = run.run(scene_name, {**overrides, "run.t_end": t_end}, name, observe=series)
    return growth(s, series.times, series.amplitudes, series.displacements), simulation, seconds, energy


def report(run: ReportContext) -> None:
    """The set-up at resolutions 12, 16 and 24 (12 and 16 in the quick report) under the
    standard scheme and REMIX to sigma t = END; the figures show M / M(0) against cosh(sigma t)
    and the displacement against sinh(sigma t)."""
    curves = []
    for scheme, keys in REPORT_SCHEMES.items():
        for resolution in QUICK_RESOLUTIONS if run.quick else RESOLUTIONS:
            overrides = {"initial_conditions.resolution": resolution, **keys}
            name = f"rayleigh_taylor_{scheme}_{resolution}"
            result, simulation, seconds, energy = run_growth(run, SCENE, overrides, name)
            measure = (
                f"abs(rate / sigma - 1): the displacement's growth rate over sigma t = {FIT_WINDOW[0]:g}-"
                f"{FIT_WINDOW[1]:g} is {result.rate:.3f} sigma (sharp-interface linear theory: M0 sinh(sigma t) / "
                f"sigma); M/M0 at sigma t = {result.time[-1]:.2f}: {result.amplitude[-1]:.3g} (cosh: "
                f"{np.cosh(result.time[-1]):.3g}); k x displacement at most {result.largest_slope:.2f}; "
                f"|dE/E| {energy:.1e}"
            )
            setting = f"Rayleigh-Taylor (slab gravity, A = 1/3), {scheme}, resolution {resolution}"
            run.row(setting, abs(result.deviation), seconds, simulation, measure, scheme=scheme)
            run.log(
                f"verify: Rayleigh-Taylor, {scheme}, resolution {resolution}: rate {result.rate:.3f} sigma, "
                f"k displacement {result.largest_slope:.2f} ({simulation.n} particles, {seconds:.1f} s)"
            )
            curves.append((f"{scheme}, resolution {resolution} ({simulation.n} particles)", result))
    fine = np.linspace(0.0, END, 101)

    def draw(quantity: str, theory, theory_label: str):
        def on(ax):
            for label, result in curves:
                ax.plot(result.time, getattr(result, quantity), "-", lw=1.2, label=label)
            ax.plot(fine, theory(fine), "k--", label=theory_label)
            for edge in FIT_WINDOW:
                ax.axvline(edge, color="0.7", lw=0.8, ls=":")

        return on

    run.figure(
        "rayleigh_taylor",
        draw("amplitude", np.cosh, "linear theory, cosh(sigma t)"),
        "sigma t [1]",
        "mode velocity M / M(0)",
    )
    run.figure(
        "rayleigh_taylor_displacement",
        draw("displacement", np.sinh, "linear theory, sinh(sigma t)"),
        "sigma t [1]",
        "mode displacement / (M(0) / sigma)",
    )


PROBLEM = Problem("rayleigh_taylor", SCHEMA, build, check=check, periodic=True)
