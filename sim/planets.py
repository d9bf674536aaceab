"""Layered planets in hydrostatic equilibrium, and the particles that sample them.

A body is a stack of layers (material, mass fraction, temperature-density relation) with a
surface pressure and temperature, as WoMa describes one.  Its radial profile solves

    dP/dr = -G m rho / r^2,   dm/dr = 4 pi r^2 rho,   rho = rho(P) along each layer's path,

inwards from the surface, with the radius R found by bisection so that the enclosed mass
reaches zero at the centre (WoMa's L1/L2/L3 "find R given M" solvers do the same).  Along
a layer the temperature-density relation fixes u(rho): adiabatic (du = P / rho^2 drho, no
heat exchanged) or isothermal (u = u_cold(rho) + C_V T); at a boundary P and T are
continuous and the density jumps.

The solver works for every material with P(rho, u), u(rho, T) and T(rho, u) (Tillotson,
HM80, SESAME-style tables), so a Tillotson planet needs no extra package and every body is
built the same way with or without woma installed.  woma's own solver (``woma.Planet``)
solves the same equations; benchmarks/planet_profiles.py compares the two.  SI throughout.
"""

from __future__ import annotations

import hashlib
import json
import math
from dataclasses import dataclass, field
from functools import lru_cache
from pathlib import Path

import numpy as np

from . import eos as eos_package
from .eos import IdealGas, for_material
from .eos.materials import MATERIALS
from .eos.woma_data import table_path
from .files import StorageError, atomic_path, cache_root
from .units import G_SI
from .vocabulary import SceneError

STEPS = 2000  # radial steps of one integration from the surface to the centre (midpoint rule)
PATH_NODES_PER_E_FOLD = 40  # RK4 nodes of an adiabat per e-fold of density
PATH_TABLE = 1500  # densities in a layer's path table
PATH_SPAN = 1.6  # a path runs from its boundary density to this many times it (longer when the pressure needs)
RADIUS_TOLERANCE = 1e-9  # relative, of the bisection for R: the mass left at the centre is ~1e-9 M


@dataclass
class Profile:
    """A body's hydrostatic profile, SI, from the centre outwards: r [m], enclosed mass [kg],
    rho [kg/m^3], P [Pa], u [J/kg], T [K], material id; layer_radii: outer radius of each
    layer; layer_masses [kg]."""

    radius: np.ndarray
    enclosed_mass: np.ndarray
    density: np.ndarray
    pressure: np.ndarray
    internal_energy: np.ndarray
    temperature: np.ndarray
    material_id: np.ndarray
    layer_radii: list[float]
    layer_masses: list[float]
    solver: str  # planetsim | woma
    info: list[str] = field(default_factory=list)

    @property
    def R(self) -> float:
        return float(self.radius[-1])

    @property
    def M(self) -> float:
        return float(self.enclosed_mass[-1])

    def path_internal_energy(self, density: np.ndarray, material_id: np.ndarray) -> np.ndarray:
        """u [J/kg] on the temperature-density path of each particle's layer (by material
        id) at its density [kg/m^3]: the profile's own (rho, u) in that layer, held at the
        layer's end values beyond them."""
        u = np.empty(len(density))
        for material in np.unique(material_id):
            rows, mine = self.material_id == material, material_id == material
            if not rows.any():
                raise ValueError(f"material {int(material)} is in no layer of this profile")
            order = np.argsort(self.density[rows])
            u[mine] = np.interp(density[mine], self.density[rows][order], self.internal_energy[rows][order])
        return u


@dataclass(frozen=True)
class LayerSpec:
    material_id: int
    mass: float  # kg
    temperature: str  # adiabatic | isothermal


class TooDense(Exception):
    """A trial radius so small that a layer is compressed beyond its material's largest density."""


# -- the temperature-density path of a layer ------------------------------------------------
class LayerPath:
    """u(rho) and P(rho) of one layer's material from its outer boundary (rho_b, u_b) inwards
    to span rho_b.  An adiabat is integrated with RK4 on PATH_NODES_PER_E_FOLD nodes per
    e-fold of density, then tabulated with u from cubic Hermite interpolation (the slope
    du/dln(rho) = P/rho is known at every node) on PATH_TABLE densities, so that rho(P) by
    linear interpolation in logarithms is accurate to ~1e-7."""

    def __init__(self, eos, rho_b: float, u_b: float, kind: str, T_b: float, span: float = PATH_SPAN):
        self.eos, self.arguments = eos, (rho_b, u_b, kind, T_b, span)
        self.complete = span * rho_b >= eos.density_range[1]  # reaches the material's largest density
        log_rho = np.linspace(math.log(rho_b), math.log(min(span * rho_b, eos.density_range[1])), PATH_TABLE)
        rho = np.exp(log_rho)
        if kind == "isothermal":
            u = eos.internal_energy(rho, T_b)
        elif hasattr(eos, "isentropic_internal_energy"):  # tables with entropy: the isentrope itself
            u = eos.isentropic_internal_energy(rho, float(eos.entropy(np.array([rho_b]), T_b)[0]))
        else:
            u = _adiabat(eos, log_rho[0], log_rho[-1], u_b, log_rho)
        P = eos.pressure_sound_speed(rho, u)[0]
        if np.any(np.diff(P) <= 0):
            k = int(np.flatnonzero(np.diff(P) <= 0)[0])
            raise SceneError(
                f"material {MATERIALS[eos.material_id].name}: the pressure stops rising with density at rho = {rho[k]:.4g} kg/m^3 "
                f"along the {kind} path from rho = {rho_b:.4g}, u = {u_b:.4g} J/kg: the profile cannot be solved"
            )
        self.log_rho, self.u, self.log_P = log_rho, u, np.log(P)

    def density(self, P: float) -> float:
        log_P = math.log(P)
        if log_P > self.log_P[-1]:  # beyond the tabulated densities: extend the path
            rho_b, u_b, kind, T_b, span = self.arguments
            if self.complete:
                raise TooDense(f"material {MATERIALS[self.eos.material_id].name} at P = {P:.4g} Pa")
            self.__init__(self.eos, rho_b, u_b, kind, T_b, span * PATH_SPAN)
        return math.exp(np.interp(log_P, self.log_P, self.log_rho))

    def internal_energy(self, rho):
        return np.interp(np.log(rho), self.log_rho, self.u)


def _adiabat(eos, x_start: float, x_end: float, u_start: float, x_out: np.ndarray) -> np.ndarray:
    """u at x_out = ln(rho) along du/dln(rho) = P/rho from u(x_start) = u_start: RK4 on
    nodes, cubic Hermite between them."""
    nodes = max(8, int(math.ceil(PATH_NODES_PER_E_FOLD * (x_end - x_start)))) + 1
    x = np.linspace(x_start, x_end, nodes)
    h = x[1] - x[0]
    u = np.empty(nodes)
    slope = np.empty(nodes)
    u[0] = u_start

    def f(log_density, energy):
        density = math.exp(log_density)
        return pressure(eos, density, energy) / density

    for k in range(nodes - 1):
        k1 = f(x[k], u[k])
        k2 = f(x[k] + h / 2, u[k] + h / 2 * k1)
        k3 = f(x[k] + h / 2, u[k] + h / 2 * k2)
        k4 = f(x[k] + h, u[k] + h * k3)
        slope[k] = k1
        u[k + 1] = u[k] + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    slope[-1] = f(x[-1], u[-1])
    i = np.clip(((x_out - x_start) / h).astype(np.int64), 0, nodes - 2)
    t = (x_out - x[i]) / h
    return (
        (2 * t**3 - 3 * t**2 + 1) * u[i]
        + (t**3 - 2 * t**2 + t) * h * slope[i]
        + (-2 * t**3 + 3 * t**2) * u[i + 1]
        + (t**3 - t**2) * h * slope[i + 1]
    )


def pressure(eos, rho: float, u: float) -> float:
    return float(eos.pressure_sound_speed(rho, u)[0][0])


def surface_density(eos, P_s: float, T_s: float) -> float:
    """The largest rho with P(rho, u(rho, T_s)) = P_s (the condensed state where a phase
    boundary gives several): a scan of 400 densities over the material's range, then
    brackets refined 64-fold per pass."""

    def excess(rho):
        return eos.pressure_sound_speed(rho, eos.internal_energy(rho, T_s))[0] - P_s

    lo, hi = eos.density_range
    rho = np.geomspace(lo, hi, 400)
    for _ in range(8):
        f = excess(rho)
        crossings = np.flatnonzero((f[:-1] <= 0) & (f[1:] > 0))
        if not crossings.size:
            raise SceneError(
                f"material {MATERIALS[eos.material_id].name}: no density gives P = {P_s:.4g} Pa at T = {T_s:g} K between "
                f"{lo:.4g} and {hi:.4g} kg/m^3: the profile cannot be solved"
            )
        k = crossings[-1]
        if rho[k + 1] / rho[k] - 1 < 1e-12:
            break
        rho = np.geomspace(rho[k], rho[k + 1], 65)
    return float(rho[k + 1])


@lru_cache(maxsize=64)
def _boundary_path(eos, kind: str, P: float, T: float) -> LayerPath:
    """The path of a layer whose outer boundary is at pressure P and temperature T (cached:
    the outermost layer's is the same for every trial radius)."""
    rho = surface_density(eos, P, T)
    return LayerPath(eos, rho, float(eos.internal_energy(np.array([rho]), T)[0]), kind, T)


def _integrate(layers: list[LayerSpec], eoses, R: float, P_s: float, T_s: float, G: float, record: bool = False):
    """Integrate inwards from r = R.  Returns (remaining, arrays): remaining = m(0) / M >= 0
    when the centre is reached with mass left (R too small), or -r(m = 0) / R < 0 when the
    mass runs out before the centre (R too large); 1 when a layer is compressed beyond its path."""
    try:
        return _integrate_inwards(layers, eoses, R, P_s, T_s, G, record)
    except TooDense:
        return 1.0, None


def _integrate_inwards(layers, eoses, R, P_s, T_s, G, record):
    M = sum(layer.mass for layer in layers)
    inner_mass = np.concatenate([[0.0], np.cumsum([layer.mass for layer in layers])])  # below each layer
    k = len(layers) - 1
    path = _boundary_path(eoses[k], layers[k].temperature, P_s, T_s)
    r, m, P = R, M, P_s
    dr = R / STEPS
    rows = []
    boundaries = {}
    while r > 0:
        rho = path.density(P)
        if record:
            rows.append((r, m, rho, P, float(path.internal_energy(rho)), layers[k].material_id))
        step = min(dr, r)
        crossing = k > 0 and m - 4 * math.pi * r * r * rho * step <= inner_mass[k]
        if crossing:  # land on the layer boundary
            step = min(step, (m - inner_mass[k]) / (4 * math.pi * r * r * rho))
        r_half = r - 0.5 * step
        rho_half = path.density(P + 0.5 * step * G * m * rho / (r * r))
        m_half = m - 2 * math.pi * r * r * rho * step
        P += step * G * m_half * rho_half / (r_half * r_half)
        m -= step * 4 * math.pi * r_half * r_half * rho_half
        r -= step
        if m <= 0.0 and r > 1e-9 * R:
            return -r / R, None
        if crossing and r > 0:
            rho_b = path.density(P)
            T = float(eoses[k].temperature(np.array([rho_b]), path.internal_energy(np.array([rho_b])))[0])
            boundaries[k - 1] = r
            m = inner_mass[k]
            k -= 1
            path = _boundary_path(eoses[k], layers[k].temperature, P, T)
    if not record:
        return m / M, None
    rows.append((0.0, 0.0, path.density(P), P, float(path.internal_energy(path.density(P))), layers[k].material_id))
    return m / M, (np.array(rows[::-1]), boundaries)


def solve_profile(layers: list[LayerSpec], P_s: float, T_s: float, G: float = G_SI) -> Profile:
    """The profile of a layered body; R by bisection to RADIUS_TOLERANCE."""
    eoses = []
    for layer in layers:
        eos = for_material(layer.material_id, IdealGas(5 / 3))
        if not hasattr(eos, "temperature"):
            raise SceneError(
                f"material {MATERIALS[layer.material_id].name}: a layered body needs a material with a temperature (Tillotson, HM80, SESAME, ANEOS)"
            )
        eoses.append(eos)
    M = sum(layer.mass for layer in layers)
    reference_density = [surface_density(e, 1e9, 300.0) for e in eoses]  # a rough compressed density per layer
    mean_density = M / sum(layer.mass / rho for layer, rho in zip(layers, reference_density))
    guess = (3 * M / (4 * math.pi * mean_density)) ** (1 / 3)
    lo, hi = 0.3 * guess, 3.0 * guess
    if _integrate(layers, eoses, lo, P_s, T_s, G)[0] < 0 or _integrate(layers, eoses, hi, P_s, T_s, G)[0] > 0:
        raise SceneError(f"no radius between {lo:.4g} and {hi:.4g} m puts the body in hydrostatic equilibrium")
    while hi - lo > RADIUS_TOLERANCE * hi:
        mid = 0.5 * (lo + hi)
        if _integrate(layers, eoses, mid, P_s, T_s, G)[0] > 0:
            lo = mid
        else:
            hi = mid
    remaining, recorded = _integrate(layers, eoses, lo, P_s, T_s, G, record=True)
    if recorded is None:
        raise SceneError(
            f"a body of {M:.4g} kg needs densities beyond the range of its materials' equations of state: the profile cannot be solved"
        )
    rows, boundaries = recorded
    r, m, rho, P, u, mat = rows.T
    mat = mat.astype(np.int64)
    T = np.zeros_like(r)
    for layer, eos in zip(layers, eoses):
        s = mat == layer.material_id
        T[s] = eos.temperature(rho[s], u[s])
    layer_radii = [boundaries[k] for k in range(len(layers) - 1)] + [lo]
    return Profile(
        r,
        m,
        rho,
        P,
        u,
        T,
        mat,
        layer_radii,
        [layer.mass for layer in layers],
        "planetsim",
        [
            f"profile (planetsim): R = {lo:.6g} m, central rho = {rho[0]:.5g} kg/m^3, P = {P[0]:.4g} Pa, mass left at the centre {remaining:.1e} M"
        ],
    )


def radius_offsets(profile: Profile, position: np.ndarray, mass: np.ndarray, fractions) -> np.ndarray:
    """The radii enclosing the given fractions of a body's mass about its centre of mass
    (positions in m, masses in any unit), less the profile's, in units of its radius: how
    far a built or settled body's surface sits from its hydrostatic profile's."""
    weights = mass / mass.sum()
    r = np.linalg.norm(position - weights @ position, axis=1)
    order = np.argsort(r)
    fractions = np.asarray(fractions, dtype=np.float64)
    measured = r[order][np.searchsorted(np.cumsum(weights[order]), fractions)]
    return (measured - np.interp(fractions, profile.enclosed_mass / profile.M, profile.radius)) / profile.R


PROFILE_ARRAYS = ("radius", "enclosed_mass", "density", "pressure", "internal_energy", "temperature", "material_id")


def profile_key(layers: list[LayerSpec], P_s: float, T_s: float, G: float) -> str:
    """Hash of what decides a profile: its inputs, this module's and the equations of
    state's code, and the table files of its tabulated materials (path, size, time)."""
    h = hashlib.sha256(json.dumps([list(map(repr, layers)), P_s, T_s, G]).encode())
    for source in sorted([Path(__file__), *Path(eos_package.__file__).parent.glob("*.py")]):
        h.update(source.read_bytes())
    for layer in layers:
        material = MATERIALS[layer.material_id]
        if material.table_file:
            table = table_path(material)
            stat = table.stat()
            h.update(f"{table}:{stat.st_size}:{stat.st_mtime_ns}".encode())
    return h.hexdigest()[:24]


def cached_profile(layers: list[LayerSpec], P_s: float, T_s: float, G: float = G_SI) -> Profile:
    """solve_profile's profile, read from the cache (cache_root()/profiles/) when it is there,
    else solved and kept: the bisection takes seconds for a layered body, and every run of
    a scene solves the same ones.  The same arrays either way, to the bit."""
    path = cache_root() / "profiles" / f"{profile_key(layers, P_s, T_s, G)}.npz"
    if path.is_file():
        try:
            with np.load(path, allow_pickle=False) as stored:
                meta = json.loads(str(stored["meta"]))
                arrays = [stored[name] for name in PROFILE_ARRAYS]
            info = [*meta.pop("info"), f"profile from the cache {path}"]
            return Profile(*arrays, **meta, info=info)
        except (OSError, KeyError, ValueError):  # damaged: solved again and rewritten
            pass
    profile = solve_profile(layers, P_s, T_s, G)
    meta = {"layer_radii": profile.layer_radii, "layer_masses": profile.layer_masses, "solver": profile.solver}
    try:  # the cache only saves time
        path.parent.mkdir(parents=True, exist_ok=True)
        with atomic_path(path) as temporary, open(temporary, "wb") as file:
            arrays = {name: getattr(profile, name) for name in PROFILE_ARRAYS}
            np.savez(file, **arrays, meta=json.dumps({**meta, "info": profile.info}))
    except (OSError, StorageError):
        pass
    return profile


# -- particles -----------------------------------------------------------------------------
def layer_specs(body, units) -> list[LayerSpec]:
    """A scene body's layers (centre outwards) with masses in kg."""
    mass = body["mass"] * units.mass_kg
    return [
        LayerSpec(layer["material"], layer["mass_fraction"] * mass, layer["temperature"]) for layer in body["layers"]
    ]


def place_particles(profile: Profile, n: int, placement: str, rng: np.random.Generator) -> dict:
    """n particles of mass M/n sampling a profile, SI: position, mass, density,
    internal_energy, material_id.  lattice: a uniform FCC ball stretched radially so the
    enclosed mass follows the profile; seagen: SEA nested shells (Kegerreis et al. 2019)."""
    if placement == "seagen":
        try:
            import seagen
        except ImportError:
            raise SceneError(
                'initial_conditions.placement = "seagen" needs the seagen package: pip install -e ".[planets]"'
            ) from None
        keep = profile.radius > 0
        particles = seagen.GenSphere(
            n,
            profile.radius[keep],
            profile.density[keep],
            profile.material_id[keep],
            profile.internal_energy[keep],
            verbosity=0,
            seed=int(rng.integers(2**31)),
        )
        position = np.stack([particles.A1_x, particles.A1_y, particles.A1_z], axis=1)
        return {
            "position": position,
            "mass": np.asarray(particles.A1_m, dtype=np.float64),
            "density": np.asarray(particles.A1_rho, dtype=np.float64),
            "internal_energy": np.asarray(particles.A1_u, dtype=np.float64),
            "material_id": np.asarray(particles.A1_mat, dtype=np.int32),
        }
    from .initial_conditions import uniform_ball

    ball = uniform_ball(n, "lattice", rng)
    r_ball = np.linalg.norm(ball, axis=1)
    enclosed = np.minimum(r_ball, 1.0) ** 3 * profile.M
    r = np.interp(enclosed, profile.enclosed_mass, profile.radius)
    with np.errstate(invalid="ignore", divide="ignore"):
        position = np.where(r_ball[:, None] > 0, ball * (r / r_ball)[:, None], 0.0)
    boundaries = np.cumsum(profile.layer_masses)
    layer = np.minimum(np.searchsorted(boundaries, enclosed), len(boundaries) - 1)
    materials = [int(profile.material_id[np.searchsorted(profile.enclosed_mass, b * (1 - 1e-9))]) for b in boundaries]
    density, energy = np.empty(n), np.empty(n)
    for k, material_id in enumerate(materials):  # each layer from its own rows: no mixing across a jump
        rows = profile.material_id == material_id
        s = layer == k
        density[s] = np.interp(r[s], profile.radius[rows], profile.density[rows])
        energy[s] = np.interp(r[s], profile.radius[rows], profile.internal_energy[rows])
    return {
        "position": position,
        "mass": np.full(n, profile.M / n),
        "density": density,
        "internal_energy": energy,
        "material_id": np.array(materials, dtype=np.int32)[layer],
    }
