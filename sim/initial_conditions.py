"""Initial conditions: the particle set every builder returns, the helpers the builders
share (Lane-Emden polytropes, lattices and balls of particles, the two-body impact orbit)
and the dispatch to the builder of the scene's type (one module per type in sim/problems,
registered in sim/vocabulary.py).

All quantities are in code units; G is passed in.  Particles are returned in id order.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from .vocabulary import SceneError, problem_types


@dataclass
class InitialConditions:
    position: np.ndarray  # (n, 3)
    velocity: np.ndarray  # (n, 3)
    mass: np.ndarray
    internal_energy: np.ndarray
    smoothing_length: np.ndarray
    material_id: np.ndarray | None = None  # SWIFT material ids; None: every particle is the scene's eos gas
    info: list[str] = field(default_factory=list)  # lines for the run log
    periodic_box: tuple[float, float, float] | None = None  # box [0, L) of periodic problems
    body_id: np.ndarray | None = None  # the body each particle belongs to; None: one body (0)
    density: np.ndarray | None = None  # the density each particle stands for, where the builder knows it: an
    # evolved density (hydro.scheme = "remix") starts from it; None: from the first kernel sum

    @property
    def n(self) -> int:
        return len(self.mass)


# -- polytropes ------------------------------------------------------------------------
@dataclass(frozen=True)
class LaneEmden:
    """Solution theta(xi) of the Lane-Emden equation of index n up to its first zero xi_1."""

    index: float
    xi: np.ndarray
    theta: np.ndarray
    dtheta: np.ndarray

    @property
    def xi1(self) -> float:
        return float(self.xi[-1])

    @property
    def omega(self) -> float:
        """-xi1^2 theta'(xi1): M = 4 pi a^3 rho_c omega."""
        return float(-(self.xi[-1] ** 2) * self.dtheta[-1])


def lane_emden(index: float, step: float = 1e-3) -> LaneEmden:
    """Integrate theta'' = -theta^n - 2 theta'/xi with RK4 from the series at small xi."""
    xi0 = 1e-6
    state = np.array([1.0 - xi0**2 / 6.0, -xi0 / 3.0])

    def rhs(xi, s):
        return np.array([s[1], -(max(s[0], 0.0) ** index) - 2.0 * s[1] / xi])

    xs, thetas, dthetas = [xi0], [state[0]], [state[1]]
    xi = xi0
    while state[0] > 0.0:
        k1 = rhs(xi, state)
        k2 = rhs(xi + step / 2, state + step / 2 * k1)
        k3 = rhs(xi + step / 2, state + step / 2 * k2)
        k4 = rhs(xi + step, state + step * k3)
        new = state + step / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        if new[0] <= 0.0:  # land on the zero by linear interpolation
            frac = state[0] / (state[0] - new[0])
            xi += frac * step
            state = np.array([0.0, state[1] + frac * (new[1] - state[1])])
        else:
            xi += step
            state = new
        xs.append(xi)
        thetas.append(state[0])
        dthetas.append(state[1])
        if xi > 50.0:
            raise ValueError(f"Lane-Emden index {index} has no finite radius")
    return LaneEmden(index, np.array(xs), np.array(thetas), np.array(dthetas))


@dataclass(frozen=True)
class PolytropeProfile:
    """A self-gravitating polytrope P = K rho^(1+1/n) of given mass and radius."""

    mass: float
    radius: float
    index: float
    gravitational_constant: float

    @property
    def solution(self) -> LaneEmden:
        return _lane_emden_cached(self.index)

    @property
    def central_density(self) -> float:
        a = self.radius / self.solution.xi1
        return self.mass / (4.0 * math.pi * a**3 * self.solution.omega)

    @property
    def polytrope_constant(self) -> float:
        a = self.radius / self.solution.xi1
        n = self.index
        return 4.0 * math.pi * self.gravitational_constant * a * a * self.central_density ** (1.0 - 1.0 / n) / (n + 1.0)

    def density(self, r: np.ndarray) -> np.ndarray:
        s = self.solution
        theta = np.interp(np.asarray(r) / self.radius * s.xi1, s.xi, s.theta, right=0.0)
        return self.central_density * np.maximum(theta, 0.0) ** self.index

    def pressure(self, r: np.ndarray) -> np.ndarray:
        return self.polytrope_constant * self.density(r) ** (1.0 + 1.0 / self.index)

    def enclosed_mass_fraction(self, r: np.ndarray) -> np.ndarray:
        s = self.solution
        fraction = -(s.xi**2) * s.dtheta / s.omega
        return np.interp(np.asarray(r) / self.radius * s.xi1, s.xi, fraction, right=1.0)

    def radius_of_mass_fraction(self, f: np.ndarray) -> np.ndarray:
        s = self.solution
        fraction = -(s.xi**2) * s.dtheta / s.omega
        return np.interp(f, fraction, s.xi / s.xi1 * self.radius)


_LANE_EMDEN: dict[float, LaneEmden] = {}


def _lane_emden_cached(index: float) -> LaneEmden:
    if index not in _LANE_EMDEN:
        _LANE_EMDEN[index] = lane_emden(index)
    return _LANE_EMDEN[index]


# -- particle placement ----------------------------------------------------------------
def uniform_ball(n: int, placement: str, rng: np.random.Generator) -> np.ndarray:
    """n points filling the unit ball uniformly: the n points of a face-centred cubic
    lattice (randomly rotated) nearest to the centre, or independent random points."""
    if placement == "random":
        direction = rng.normal(size=(n, 3))
        direction /= np.linalg.norm(direction, axis=1)[:, None]
        return direction * rng.uniform(0.0, 1.0, n)[:, None] ** (1.0 / 3.0)
    spacing = (4.0 / 3.0 * math.pi / n * 4.0) ** (1.0 / 3.0)  # FCC: 4 points per cube
    m = int(math.ceil(1.2 / spacing)) + 1
    grid = np.arange(-m, m + 1) * spacing
    corner = np.stack(np.meshgrid(grid, grid, grid, indexing="ij"), axis=-1).reshape(-1, 3)
    basis = np.array([[0, 0, 0], [0.5, 0.5, 0], [0.5, 0, 0.5], [0, 0.5, 0.5]]) * spacing
    points = (corner[:, None, :] + basis[None, :, :]).reshape(-1, 3)
    points += rng.uniform(-0.5, 0.5, 3) * spacing  # no lattice point exactly at the centre
    r = np.linalg.norm(points, axis=1)
    order = np.argsort(r, kind="stable")[:n]
    points = points[order] / r[order][-1]  # the outermost point on the unit sphere
    rotation, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    return points @ rotation.T


def cubic_lattice(lower, upper, spacing: float) -> np.ndarray:
    """Points at the centres of the cubic cells of side spacing filling [lower, upper)."""
    axes = [np.arange(lo + 0.5 * spacing, hi, spacing) for lo, hi in zip(lower, upper)]
    return np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)


def polytrope_body(n: int, profile: PolytropeProfile, eos, eta: float, placement: str, rng: np.random.Generator):
    """Equal-mass particles of a polytrope: a uniform ball stretched radially so that
    the enclosed mass follows the profile; u from P(r) and rho(r).  Returns position,
    mass, u, h and the profile's density at each particle."""
    ball = uniform_ball(n, placement, rng)
    r_ball = np.linalg.norm(ball, axis=1)
    fraction = np.minimum(r_ball, 1.0) ** 3
    r = profile.radius_of_mass_fraction(fraction)
    with np.errstate(invalid="ignore", divide="ignore"):
        position = np.where(r_ball[:, None] > 0, ball * (r / r_ball)[:, None], 0.0)
    mass = np.full(n, profile.mass / n)
    # evaluate the profile a little inside the surface, where it vanishes
    r_eval = np.minimum(r, profile.radius * (1.0 - 0.5 / max(n, 1) ** (1.0 / 3.0)))
    density = profile.density(r_eval)
    internal_energy = eos.internal_energy_of(density, profile.pressure(r_eval))
    smoothing_length = eta * (mass / density) ** (1.0 / 3.0)
    return position, mass, internal_energy, smoothing_length, density


# -- the two-body orbit of an impact -------------------------------------------------------
def impact_orbit(
    m_target,
    r_target,
    m_impactor,
    r_impactor,
    speed,
    impact_parameter,
    separation,
    G,
    time_to_contact=None,
    key="separation",
):
    """Relative position and velocity of the impactor, the time to contact and the mutual
    escape speed, for a two-body orbit that reaches the contact distance R_t + R_i with the
    given speed (in units of the mutual escape speed) and impact parameter b = sin(angle
    between r and v).  The start is separation (R_t + R_i) apart, or, given time_to_contact,
    as far back along the orbit as that takes."""
    total = m_target + m_impactor
    contact = r_target + r_impactor
    v_esc = math.sqrt(2.0 * G * total / contact)
    v_contact = speed * v_esc
    energy = 0.5 * v_contact**2 - G * total / contact
    angular_momentum = contact * v_contact * impact_parameter

    def radial_speed(r):
        return np.sqrt(np.maximum(2.0 * (energy + G * total / r) - (angular_momentum / r) ** 2, 0.0))

    def time_from(d0):
        """t = integral of dr / v_r from contact to d0, with r = contact + (d0 - contact) x^2 so
        that a grazing orbit's v_r ~ sqrt(r - contact) leaves nothing singular (Simpson)."""
        x = np.linspace(0.0, 1.0, 4001)
        r = contact + (d0 - contact) * x * x
        with np.errstate(divide="ignore", invalid="ignore"):
            integrand = np.where(x > 0, 2.0 * (d0 - contact) * x / radial_speed(r), 0.0)
        if radial_speed(contact) == 0.0:  # the limit of the integrand at x = 0
            slope = -G * total / contact**2 + angular_momentum**2 / contact**3  # (v_r^2)'/2 at contact
            integrand[0] = 2.0 * math.sqrt(d0 - contact) / math.sqrt(2.0 * max(slope, 1e-300))
        weights = np.ones(len(x))
        weights[1:-1:2], weights[2:-1:2] = 4.0, 2.0
        return float((x[1] - x[0]) / 3.0 * np.dot(weights, integrand))

    if time_to_contact is None:
        d0 = separation * contact
    else:  # bisection on the distance: the time grows with it
        lo, hi = contact, 2.0 * contact
        while time_from(hi) < time_to_contact:
            if not radial_speed(2.0 * hi) > 0.0 or hi > 1e6 * contact:
                raise SceneError(
                    f"initial_conditions.time_to_contact = {time_to_contact:g}: longer than the orbit allows; use a higher speed"
                )
            hi *= 2.0
        for _ in range(200):
            mid = 0.5 * (lo + hi)
            lo, hi = (mid, hi) if time_from(mid) < time_to_contact else (lo, mid)
            if hi - lo < 1e-13 * hi:
                break
        d0 = 0.5 * (lo + hi)
    v_r = float(radial_speed(d0))
    if v_r <= 0.0:
        raise SceneError(
            f"initial_conditions.{key} = {separation}: the bound orbit does not reach that distance; use a smaller separation or a higher speed"
        )
    v_t = angular_momentum / d0
    # impactor on the -x side, moving towards +x, tangential motion along +y
    return np.array([-d0, 0.0, 0.0]), np.array([v_r, v_t, 0.0]), time_from(d0), v_esc


# -- the scene's initial conditions -------------------------------------------------------
def build(scene, eos, G: float) -> InitialConditions:
    """The particles of the scene's initial conditions, built by its type's problem (sim/problems,
    found in the registry of sim/vocabulary.py: the problems build on this module's helpers)."""
    ic = scene.initial_conditions
    rng = np.random.default_rng(scene.scene.seed)
    return with_defaults(problem_types()[ic.type].build(scene, ic, eos, G, rng), eos)


def with_defaults(built: InitialConditions, eos) -> InitialConditions:
    """Material ids of the scene's gas and one body where the initial conditions name none."""
    if built.material_id is None:
        built.material_id = np.full(built.n, eos.material_id, np.int32)
    if built.body_id is None:
        built.body_id = np.zeros(built.n, np.int32)
    return built
