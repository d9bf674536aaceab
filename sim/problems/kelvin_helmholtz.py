"""The Kelvin-Helmholtz instability of McNally, Lyra & Passy (2012, ApJS 201, 18)
(``type = "kelvin_helmholtz"``): two shear layers with smooth (exponential) density and
velocity profiles, seeded with one mode, whose amplitude is measured against the paper's
converged Pencil Code reference.

The set-up (their eqs. 1-5), in a box periodic in x and y, [0, 1)^2, a few lattice layers
thick in z: for 0 <= y < 1/4

    rho = rho1 - rho_m exp((y - 1/4) / L),    v_x = U1 - U_m exp((y - 1/4) / L),

for 1/4 <= y < 1/2 rho = rho2 + rho_m exp((1/4 - y) / L) (v_x likewise with U2), and the
mirror image y -> 1 - y above y = 1/2; rho_m = (rho1 - rho2) / 2, U_m = (U1 - U2) / 2,
uniform pressure, and the seed v_y = A sin(4 pi x).  rho1 = 1, rho2 = 2, U1 = 1/2, U2 = -1/2,
L = 0.025, A = 0.01, P = 5/2, gamma = 5/3 by default.

SPH needs equal masses, so the lattice is stretched to follow the smoothed profile: the
particles sit in layers of constant y, each a rectangular lattice in x and z with the counts of a
locally cubic lattice at the layer's density (resolution x layers in the rho1 band, about
(rho2/rho1)^(1/3) times finer in the rho2 band, stepping between the two across the
transition a few particles per row at a time), placed at the centres of their shares of the
column mass int rho dy, so that their spacing in y follows 1 / rho(y).  The lower half is
built from y = 0 up and mirrored to the upper half, so the layers are evenly spaced across
y = 0 and 1/2.  (Two lattices meeting at y = 1/4 put a 5% zig-zag in the SPH pressure of
the two layers that meet; at resolution 64 the mode then decayed instead of growing.)

The measure is McNally's eqs. 6-9 with each particle's volume m / rho for the cell area:

    s = sum V v_y sin(4 pi x) w,  c = sum V v_y cos(4 pi x) w,  d = sum V w,
    w = exp(-4 pi |y - 1/4|) below y = 1/2, exp(-4 pi |(1 - y) - 1/4|) above,
    M = 2 sqrt((s/d)^2 + (c/d)^2),

which is A at t = 0.  The reference M(t) is the Pencil Code 4096^2 run of McNally et al.
(their fig. 4), as digitised from the figure's vector data in the arXiv source
(arXiv:1111.1764v2) by the LUNA project (github.com/Ulli1991/luna-reference-solutions,
pencil/mcnally_kh/mcnally2012_fig4_Mref.txt, which gives it at t = 0.02 k; its licence:
"digitised from a published figure; cite McNally et al. 2012"); below at t = 0.1 k."""

from __future__ import annotations

from typing import TYPE_CHECKING, NamedTuple

import numpy as np

from ..initial_conditions import InitialConditions
from ..vocabulary import Key, SceneError, at_least, non_negative, positive
from .gresho import thin_box_check
from .problem import Ladder, Problem

if TYPE_CHECKING:
    from .problem import ReportContext

SCHEMA = {
    "resolution": Key(
        "int",
        64,
        "lattice particles per unit length in x in the rho1 band (the rho2 band's is finer) [1/length]",
        at_least(8),
    ),
    "layers": Key(
        "int",
        6,
        "lattice layers in z in the rho1 band; the z side of the box is layers / resolution "
        "(must exceed 2.4 kernel supports)",
        positive,
    ),
    "outer_density": Key("float", 1.0, "rho1, the density of the bands y < 1/4 and y > 3/4 [mass/length^3]", positive),
    "inner_density": Key("float", 2.0, "rho2, the density of the band 1/4 < y < 3/4 [mass/length^3]", positive),
    "outer_velocity": Key("float", 0.5, "U1, the x velocity of the outer bands [length/time]"),
    "inner_velocity": Key("float", -0.5, "U2, the x velocity of the inner band [length/time]"),
    "transition_length": Key("float", 0.025, "L, the e-folding length of the smoothed profiles [length]", positive),
    "pressure": Key("float", 2.5, "uniform pressure [mass/(length time^2)]", positive),
    "amplitude": Key("float", 0.01, "A, the seed v_y = A sin(4 pi x); 0: no seed [length/time]", non_negative),
}

WAVENUMBER = 4.0 * np.pi  # of the seeded mode: wavelength 1/2 [1/length]
PROFILE_TABLE = 20001  # points of the column-mass table that places the layers


def check(values) -> None:
    ic = values["initial_conditions"]
    if ic["transition_length"] > 0.05:
        # the profiles' branches meet at y = 0 and 1/2 with a jump of about exp(-1 / (4 L))
        raise SceneError(
            f"initial_conditions.transition_length = {ic['transition_length']:g}: must be <= 0.05 "
            "(the bands are 1/4 wide; McNally et al. use 0.025)"
        )
    # the z side in kernel supports of the largest initial h, that of the lower density
    lightest = min(ic["outer_density"], ic["inner_density"])
    ratio = (ic["outer_density"] / lightest) ** (1.0 / 3.0)
    thin_box_check("layers", ic["layers"], ic["layers"] / ratio, values, scale=ratio)


def profile(y, low: float, high: float, length: float):
    """McNally's eq. 1 (or 3): `low` in the outer bands, `high` in the inner one, joined
    by exponentials of e-folding length `length` at y = 1/4 and 3/4; y in [0, 1)."""
    y = np.asarray(y, dtype=np.float64)
    lower = np.where(y < 0.5, y, 1.0 - y)  # the mirror image above y = 1/2
    mid = 0.5 * (low - high)
    return np.where(
        lower < 0.25, low - mid * np.exp((lower - 0.25) / length), high + mid * np.exp((0.25 - lower) / length)
    )


def column_mass(y, ic):
    """int_0^y rho dy' for 0 <= y <= 1/2 [mass/length^2]."""
    y = np.asarray(y, dtype=np.float64)
    rho1, rho2, length = ic.outer_density, ic.inner_density, ic.transition_length
    mid = 0.5 * (rho1 - rho2)
    below = rho1 * np.minimum(y, 0.25) - mid * length * (
        np.exp((np.minimum(y, 0.25) - 0.25) / length) - np.exp(-0.25 / length)
    )
    above = np.maximum(y - 0.25, 0.0)
    return below + rho2 * above + mid * length * (1.0 - np.exp(-above / length))


def _column_table(ic):
    """(y, column mass) on a fine table over [0, 1/2], to invert column_mass."""
    y = np.linspace(0.0, 0.5, PROFILE_TABLE)
    return y, column_mass(y, ic)


def _counts(density: float, mass: float, depth: float) -> tuple[int, int]:
    """The (x, z) lattice counts of a layer at this density: the nearest to a cubic cell
    of volume mass / density across the unit x side and the z side `depth`."""
    side = (mass / density) ** (1.0 / 3.0)
    return max(1, round(1.0 / side)), max(1, round(depth / side))


def layer_plan(ic, depth: float):
    """The layers of the lower half, y in [0, 1/2): (y of each, its (x, z) lattice counts,
    the particle mass).  Walking up from y = 0 with the nominal mass rho1 / resolution^3,
    each layer takes the counts of a locally cubic lattice (_counts at the density of its
    mass centre) and the column mass of its particles; then the mass is scaled so that the
    layers fill the half exactly, and each layer is put at the centre of its column mass."""
    y_table, sigma = _column_table(ic)
    total = float(sigma[-1])
    mass = ic.outer_density / ic.resolution**3
    counts, below = [], 0.0
    while True:
        guess = _counts(float(profile(np.interp(below, sigma, y_table), *_density_args(ic))), mass, depth)
        centre = np.interp(below + 0.5 * mass * guess[0] * guess[1] / depth, sigma, y_table)
        layer = _counts(float(profile(centre, *_density_args(ic))), mass, depth)
        step = mass * layer[0] * layer[1] / depth  # column mass of the layer
        if below + 0.5 * step >= total:  # its centre would be past y = 1/2
            break
        counts.append(layer)
        below += step
    per_layer = np.array([nx * nz for nx, nz in counts], dtype=np.float64)
    mass *= total / below  # the layers now end exactly at y = 1/2
    edges = np.concatenate([[0.0], np.cumsum(mass * per_layer / depth)])
    heights = np.interp(0.5 * (edges[1:] + edges[:-1]), sigma, y_table)
    return heights, counts, mass


def _density_args(ic):
    return ic.outer_density, ic.inner_density, ic.transition_length


def build(scene, ic, eos, G, rng) -> InitialConditions:
    box = (1.0, 1.0, ic.layers / ic.resolution)
    heights, counts, mass = layer_plan(ic, box[2])
    layers = []
    for y, (nx, nz) in zip(heights, counts):
        x = (np.arange(nx) + 0.5) / nx
        z = (np.arange(nz) + 0.5) * box[2] / nz
        xx, zz = np.meshgrid(x, z, indexing="ij")
        layers.append(np.stack([xx.ravel(), np.full(xx.size, y), zz.ravel()], axis=1))
    lower = np.concatenate(layers)
    upper = lower * np.array([1.0, -1.0, 1.0]) + np.array([0.0, 1.0, 0.0])
    position = np.concatenate([lower, upper])
    n = len(position)
    y = position[:, 1]
    density = profile(y, *_density_args(ic))
    velocity = np.zeros((n, 3))
    velocity[:, 0] = profile(y, ic.outer_velocity, ic.inner_velocity, ic.transition_length)
    velocity[:, 1] = ic.amplitude * np.sin(WAVENUMBER * position[:, 0])
    masses = np.full(n, mass)
    u = eos.internal_energy_of(density, np.full(n, ic.pressure))
    h = scene.hydro.eta * (masses / density) ** (1.0 / 3.0)
    kinds = sorted(set(counts), key=lambda c: c[0] * c[1])
    info = [
        (
            f"kelvin_helmholtz: {n} particles in {2 * len(heights)} layers of {len(kinds)} lattices "
            f"({kinds[0][0]} x {kinds[0][1]} to {kinds[-1][0]} x {kinds[-1][1]} in x, z), "
            f"periodic box 1 x 1 x {box[2]:g}"
        )
    ]
    # an evolved density (REMIX) starts from the profile, not from its kernel sum
    return InitialConditions(position, velocity, masses, u, h, info=info, periodic_box=box, density=density)


# -- the reference ------------------------------------------------------------------------
# McNally et al. (2012) fig. 4: M(t) of the Pencil Code 4096^2 run, at t = 0, 0.1, ..., 1.5
# (from LUNA's digitisation, see the module's docstring; its grid convergence index is below
# 2e-6 relative, so this is the converged answer to the digits given)
REFERENCE_TIME = np.round(np.arange(16) * 0.1, 10)
REFERENCE_AMPLITUDE = np.array(
    [0.010000, 0.0089940, 0.0081746, 0.0083042, 0.0083386, 0.010501, 0.014934, 0.019360,
     0.026907, 0.036390, 0.047485, 0.061456, 0.079779, 0.10010, 0.12362, 0.14795]
)  # fmt: skip


def reference_amplitude(t):
    """M(t) of the reference run (log-linear between its samples), for 0 <= t <= 1.5."""
    t = np.asarray(t, dtype=np.float64)
    if np.any(t < 0) or np.any(t > REFERENCE_TIME[-1] + 1e-12):
        raise ValueError(f"the reference amplitude is known for 0 <= t <= {REFERENCE_TIME[-1]:g}")
    return np.exp(np.interp(t, REFERENCE_TIME, np.log(REFERENCE_AMPLITUDE)))


# -- the measurement ----------------------------------------------------------------------
def mode_amplitude(simulation) -> float:
    """M of McNally's eqs. 6-9, each particle weighted by its volume m / rho."""
    p = simulation.particles("position", "velocity", "mass", "density")
    x, y = p["position"][:, 0], p["position"][:, 1]
    weight = p["mass"] / p["density"] * np.exp(-WAVENUMBER * np.abs(np.where(y < 0.5, y, 1.0 - y) - 0.25))
    v_y = p["velocity"][:, 1]
    d = weight.sum()
    s = np.sum(weight * v_y * np.sin(WAVENUMBER * x)) / d
    c = np.sum(weight * v_y * np.cos(WAVENUMBER * x)) / d
    return float(2.0 * np.hypot(s, c))


class AmplitudeSeries:
    """M(t) of a run, taken when the run's time first passes each multiple of `every`
    (an observe callback for sim.report.runs.run_scene): at the time the step landed on."""

    def __init__(self, every: float = 0.05):
        self.every = every
        self.times: list[float] = []
        self.amplitudes: list[float] = []

    def __call__(self, simulation) -> None:
        if not self.times or simulation.time >= (round(self.times[-1] / self.every) + 1) * self.every * (1 - 1e-9):
            self.times.append(simulation.time)
            self.amplitudes.append(mode_amplitude(simulation))


class Growth(NamedTuple):
    """A run's mode amplitude against the reference."""

    time: np.ndarray
    amplitude: np.ndarray
    reference: np.ndarray  # the reference M at each time
    rate: float  # d ln M / dt fitted over fit_window
    reference_rate: float  # that of the reference over the same window

    @property
    def deviation(self) -> float:
        """|M / M_ref - 1| at the last time."""
        return float(abs(self.amplitude[-1] / self.reference[-1] - 1.0))

    @property
    def mean_deviation(self) -> float:
        """The mean of |M / M_ref - 1| over the measured times."""
        return float(np.mean(np.abs(self.amplitude / self.reference - 1.0)))


FIT_WINDOW = (0.6, 1.2)  # the exponential phase of the reference: d ln M_ref / dt = 2.8-2.9 there [time]


def growth(times, amplitudes, window=FIT_WINDOW) -> Growth:
    """The run's M(t) against the reference and both growth rates over window (clipped to
    the run; NaN where it holds fewer than two times)."""
    reference = reference_amplitude(times)
    inside = (times >= window[0] - 1e-9) & (times <= window[1] + 1e-9)
    if inside.sum() >= 2:
        rate = float(np.polyfit(times[inside], np.log(amplitudes[inside]), 1)[0])
        reference_rate = float(np.polyfit(times[inside], np.log(reference[inside]), 1)[0])
    else:
        rate = reference_rate = float("nan")
    return Growth(times, amplitudes, reference, rate, reference_rate)


def report(run: ReportContext) -> None:
    """McNally's set-up at resolutions 32 and 64 to t = 1.5 (32 to t = 1 in the quick
    report); the figure shows M(t) against the Pencil Code reference, log y."""
    runs = ((32, 1.0),) if run.quick else ((32, 1.5), (64, 1.5))
    curves = []
    for resolution, t_end in runs:
        series = AmplitudeSeries()
        simulation, seconds, energy, _ = run.run(
            "verify/kelvin_helmholtz.toml",
            {"initial_conditions.resolution": resolution, "run.t_end": t_end},
            f"kelvin_helmholtz_{resolution}",
            observe=series,
        )
        if series.times[-1] < simulation.time:  # the last step ended between two multiples of every
            series.times.append(simulation.time)
            series.amplitudes.append(mode_amplitude(simulation))
        result = growth(np.array(series.times), np.array(series.amplitudes))
        measure = (
            f"abs(M / M_ref - 1) at t = {t_end:g}: M = {result.amplitude[-1]:.4f}, Pencil Code 4096^2 "
            f"{result.reference[-1]:.4f}; mean over t {result.mean_deviation:.2f}; d ln M/dt in "
            f"{FIT_WINDOW[0]:g}-{FIT_WINDOW[1]:g}: {result.rate:.2f} (reference {result.reference_rate:.2f}); "
            f"|dE/E| {energy:.1e}"
        )
        run.row(
            f"Kelvin-Helmholtz (McNally et al.), resolution {resolution}",
            result.deviation,
            seconds,
            simulation,
            measure,
        )
        run.log(
            f"verify: Kelvin-Helmholtz, resolution {resolution}: M({t_end:g}) = {result.amplitude[-1]:.4f} against "
            f"{result.reference[-1]:.4f} ({simulation.n} particles, {seconds:.1f} s)"
        )
        curves.append((f"SPH, resolution {resolution} ({simulation.n} particles)", result))
    fine = np.linspace(0.0, REFERENCE_TIME[-1], 301)

    def draw(ax):
        for label, result in curves:
            ax.plot(result.time, result.amplitude, "o-", ms=3, label=label)
        ax.plot(fine, reference_amplitude(fine), "k-", label="Pencil Code 4096^2 (McNally et al. 2012, fig. 4)")

    run.figure("kelvin_helmholtz", draw, "time [time]", "mode amplitude M [length/time]", log_y=True)


LADDER = Ladder(
    "verify/kelvin_helmholtz.toml",
    tuple({"initial_conditions.resolution": r, "run.t_end": 1.0} for r in (16, 32, 64)),
    tuple({"initial_conditions.resolution": r, "run.t_end": 1.0} for r in (16, 32, 64)),
    lambda simulation: abs(mode_amplitude(simulation) / float(reference_amplitude(simulation.time)) - 1.0),
    "abs(M / M_ref - 1) at t = 1",
)

PROBLEM = Problem("kelvin_helmholtz", SCHEMA, build, check=check, periodic=True)
