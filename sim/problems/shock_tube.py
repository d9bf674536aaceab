"""Sod's shock tube in a periodic 3-D box (``type = "shock_tube"``) and its exact answer, the
solution of the Riemann problem for an ideal gas (Toro 2009, chapter 4): a Newton
iteration for the star-region pressure, then sampling at x / t."""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np

from ..initial_conditions import InitialConditions, cubic_lattice
from ..vocabulary import Key, SceneError, positive
from .problem import Ladder, Problem

if TYPE_CHECKING:
    from .problem import ReportContext

SCHEMA = {
    "left_density": Key("float", 1.0, "density for 0 <= x < half_length [mass/length^3]", positive),
    "left_pressure": Key("float", 1.0, "pressure on the left [mass/(length time^2)]", positive),
    "left_velocity": Key("float", 0.0, "x velocity on the left [length/time]"),
    "right_density": Key("float", 0.125, "density for half_length <= x < 2 half_length [mass/length^3]", positive),
    "right_pressure": Key("float", 0.1, "pressure on the right [mass/(length time^2)]", positive),
    "right_velocity": Key("float", 0.0, "x velocity on the right [length/time]"),
    "half_length": Key(
        "float", 1.0, "x extent of each state; the periodic box is 2 half_length x width x width [length]", positive
    ),
    "width": Key("float", 0.3, "y and z sides of the periodic box [length]", positive),
    "spacing": Key(
        "float",
        0.025,
        "lattice spacing on the left; the right's is (rho_left/rho_right)^(1/3) times it [length]",
        positive,
    ),
    "jitter": Key(
        "float",
        0.3,
        "random displacement of each lattice point, up to this fraction of the spacing per axis [1]",
        lambda v: None if 0 <= v < 0.5 else "must be in [0, 0.5)",
    ),
}


def _whole_cells(name: str, length: float, spacing: float) -> None:
    cells = length / spacing
    if abs(cells - round(cells)) > 1e-6 * cells:
        raise SceneError(
            f"initial_conditions.{name} = {length:g}: must hold a whole number of lattice spacings ({spacing:g})"
        )


def build(scene, ic, eos, G, rng) -> InitialConditions:
    """Two lattices in a periodic box: left state for x < half_length, right state after it;
    the interfaces are at x = half_length and at x = 0 (= 2 half_length)."""
    spacing_right = ic.spacing * (ic.left_density / ic.right_density) ** (1.0 / 3.0)
    for name, length in (("half_length", ic.half_length), ("width", ic.width)):
        _whole_cells(name, length, ic.spacing)
        _whole_cells(name, length, spacing_right)
    left = cubic_lattice((0, 0, 0), (ic.half_length, ic.width, ic.width), ic.spacing)
    right = cubic_lattice((ic.half_length, 0, 0), (2 * ic.half_length, ic.width, ic.width), spacing_right)
    # A perfect cubic lattice moves in rigid layers and aliases the kernel sum where it is
    # stretched along x (the rarefaction's plateau came out 30% too dense); a jittered
    # lattice lets particles rearrange.
    left = left + rng.uniform(-ic.jitter, ic.jitter, left.shape) * ic.spacing
    right = right + rng.uniform(-ic.jitter, ic.jitter, right.shape) * spacing_right
    position = np.concatenate([left, right])
    is_left = np.arange(len(position)) < len(left)
    mass = np.full(len(position), ic.left_density * ic.spacing**3)
    density = np.where(is_left, ic.left_density, ic.right_density)
    pressure = np.where(is_left, ic.left_pressure, ic.right_pressure)
    velocity = np.zeros_like(position)
    velocity[:, 0] = np.where(is_left, ic.left_velocity, ic.right_velocity)
    box = (2.0 * ic.half_length, ic.width, ic.width)
    position = np.mod(position, box)
    info = [f"shock tube: {len(left)} + {len(right)} particles, periodic box {box[0]:g} x {box[1]:g} x {box[2]:g}"]
    # equal mass per particle; u from each state's density and pressure
    return InitialConditions(
        position,
        velocity,
        mass,
        eos.internal_energy_of(density, pressure),
        scene.hydro.eta * (mass / density) ** (1.0 / 3.0),
        info=info,
        periodic_box=box,
        density=density,  # where an evolved density starts (REMIX): the two states, not their kernel sum
    )


# -- the exact solution -------------------------------------------------------------------
def _pressure_function(p, rho, pk, ck, gamma):
    """Toro's f_K(p) and its derivative for one side of the Riemann problem."""
    if p > pk:  # shock
        a = 2.0 / ((gamma + 1.0) * rho)
        b = (gamma - 1.0) / (gamma + 1.0) * pk
        root = math.sqrt(a / (p + b))
        return (p - pk) * root, root * (1.0 - 0.5 * (p - pk) / (b + p))
    ratio = p / pk  # rarefaction
    f = 2.0 * ck / (gamma - 1.0) * (ratio ** ((gamma - 1.0) / (2.0 * gamma)) - 1.0)
    return f, ratio ** (-(gamma + 1.0) / (2.0 * gamma)) / (rho * ck)


def riemann_star_state(rho_l, u_l, p_l, rho_r, u_r, p_r, gamma):
    """Pressure and velocity of the star region."""
    c_l = math.sqrt(gamma * p_l / rho_l)
    c_r = math.sqrt(gamma * p_r / rho_r)
    if 2.0 * (c_l + c_r) / (gamma - 1.0) <= u_r - u_l:
        raise ValueError("the initial states generate a vacuum")
    p = max(1e-12, 0.5 * (p_l + p_r) - 0.125 * (u_r - u_l) * (rho_l + rho_r) * (c_l + c_r))
    for _ in range(100):
        f_l, df_l = _pressure_function(p, rho_l, p_l, c_l, gamma)
        f_r, df_r = _pressure_function(p, rho_r, p_r, c_r, gamma)
        step = (f_l + f_r + u_r - u_l) / (df_l + df_r)
        p_new = max(1e-12, p - step)
        if abs(p_new - p) < 1e-14 * (p_new + p):
            p = p_new
            break
        p = p_new
    f_l, _ = _pressure_function(p, rho_l, p_l, c_l, gamma)
    f_r, _ = _pressure_function(p, rho_r, p_r, c_r, gamma)
    return p, 0.5 * (u_l + u_r) + 0.5 * (f_r - f_l)


def riemann_solution(x, t, x0, left, right, gamma):
    """Density, velocity and pressure at positions x and time t > 0 of the Riemann
    problem with states left = (rho, u, p) for x < x0 and right for x > x0."""
    rho_l, u_l, p_l = left
    rho_r, u_r, p_r = right
    p_star, u_star = riemann_star_state(rho_l, u_l, p_l, rho_r, u_r, p_r, gamma)
    g = gamma
    c_l = math.sqrt(g * p_l / rho_l)
    c_r = math.sqrt(g * p_r / rho_r)
    s = (np.asarray(x, dtype=np.float64) - x0) / t
    rho = np.empty_like(s)
    u = np.empty_like(s)
    p = np.empty_like(s)
    gm = (g - 1.0) / (g + 1.0)

    def side(mask, rho_k, u_k, p_k, c_k, sign):
        """Fill the points on one side of the contact; sign = -1 left, +1 right."""
        sk = s[mask]
        if p_star > p_k:  # shock
            rho_star = rho_k * (p_star / p_k + gm) / (gm * p_star / p_k + 1.0)
            speed = u_k + sign * c_k * math.sqrt((g + 1.0) / (2.0 * g) * p_star / p_k + (g - 1.0) / (2.0 * g))
            behind = sign * (sk - speed) < 0
            rho[mask] = np.where(behind, rho_star, rho_k)
            u[mask] = np.where(behind, u_star, u_k)
            p[mask] = np.where(behind, p_star, p_k)
            return
        rho_star = rho_k * (p_star / p_k) ** (1.0 / g)
        c_star = c_k * (p_star / p_k) ** ((g - 1.0) / (2.0 * g))
        head = u_k + sign * c_k
        tail = u_star + sign * c_star
        outside = sign * (sk - head) > 0
        inside_fan = ~outside & (sign * (sk - tail) > 0)
        fan_u = 2.0 / (g + 1.0) * (-sign * c_k + (g - 1.0) / 2.0 * u_k + sk)
        fan_c = 2.0 / (g + 1.0) * (c_k - sign * (g - 1.0) / 2.0 * (u_k - sk))
        fan_rho = rho_k * (fan_c / c_k) ** (2.0 / (g - 1.0))
        fan_p = p_k * (fan_c / c_k) ** (2.0 * g / (g - 1.0))
        rho[mask] = np.where(outside, rho_k, np.where(inside_fan, fan_rho, rho_star))
        u[mask] = np.where(outside, u_k, np.where(inside_fan, fan_u, u_star))
        p[mask] = np.where(outside, p_k, np.where(inside_fan, fan_p, p_star))

    left_of_contact = s < u_star
    side(left_of_contact, rho_l, u_l, p_l, c_l, -1.0)
    side(~left_of_contact, rho_r, u_r, p_r, c_r, +1.0)
    return rho, u, p


# -- the measurement ----------------------------------------------------------------------
def window(scene) -> tuple[float, float]:
    """The x range compared with the exact solution: half a state's length either side of
    the interface at x = half_length, clear of the periodic box's second one at x = 0."""
    half_length = scene.initial_conditions.half_length
    return 0.5 * half_length, 1.5 * half_length


def exact_solution(scene, x, t: float):
    """Density, velocity and pressure of the exact solution at x and time t for the scene's
    two states, which meet at x = half_length."""
    ic = scene.initial_conditions
    left = (ic.left_density, ic.left_velocity, ic.left_pressure)
    right = (ic.right_density, ic.right_velocity, ic.right_pressure)
    return riemann_solution(x, t, ic.half_length, left, right, scene.eos.gamma)


def density_error(simulation):
    """A run against the exact solution inside window(): the particles' x and SPH density
    there, the exact density at those x, and the L1 error mean |rho - rho_exact|."""
    p = simulation.particles("position", "density")
    x = p["position"][:, 0]
    low, high = window(simulation.scene)
    inside = (x > low) & (x < high)
    exact = exact_solution(simulation.scene, x[inside], simulation.time)[0]
    density = p["density"][inside]
    return x[inside], density, exact, float(np.mean(np.abs(density - exact)))


def report(run: ReportContext) -> None:
    """Sod's tube at two resolutions (three in the full report): the L1 density error falls
    as the lattice is refined; the figure shows the finest run."""
    resolutions = ((0.025, 0.3), (0.0125, 0.15)) if run.quick else ((0.025, 0.3), (0.0125, 0.15), (0.00625, 0.075))
    for spacing, width in resolutions:
        simulation, seconds, _, _ = run.run(
            "verify/sod.toml",
            {"initial_conditions.spacing": spacing, "initial_conditions.width": width},
            f"sod_{spacing}",
        )
        x, density, _, l1 = density_error(simulation)
        run.row(f"Sod, spacing {spacing}", l1, seconds, simulation, "L1 density, 0.5 < x < 1.5, t = 0.2")
        run.log(f"verify: Sod spacing {spacing}: L1 {l1:.4f} ({simulation.n} particles, {seconds:.1f} s)")
    xs = np.linspace(*window(simulation.scene), 400)
    exact_curve = exact_solution(simulation.scene, xs, simulation.time)[0]
    label = f"SPH, {simulation.n} particles"
    run.density_figure("sod", x, density, label, xs, exact_curve, "exact Riemann solution", "x [length]")


LADDER = Ladder(
    "verify/sod.toml",
    tuple({"initial_conditions.spacing": s, "initial_conditions.width": w} for s, w in ((0.025, 0.3), (0.0125, 0.15), (0.00625, 0.075))),
    tuple({"initial_conditions.spacing": s, "initial_conditions.width": w} for s, w in ((0.05, 0.3), (0.025, 0.3), (0.0125, 0.15))),
    lambda simulation: density_error(simulation)[3],
    "L1 density, 0.5 < x < 1.5, t = 0.2",
)  # fmt: skip

PROBLEM = Problem("shock_tube", SCHEMA, build, periodic=True)
