"""The SPH pair physics of the Warp backend: the smoothing kernels' w(q) and dw/dq and the
pressure and viscosity terms of a pair, as Warp functions for one precision (and kernel).
The loop that finds the neighbours is in neighbours.py; density.py and forces.py put the
two together.
"""

import collections
import functools

import warp as wp

from ..smoothing_kernels import CUBIC_SPLINE, WENDLAND_C2


@functools.cache
def smoothing_kernel(real, kind: int):
    """w(q), dw/dq of the normalised kernel with support 1, as a Warp function."""

    @wp.func
    def w_dw(q: real, norm: real, alpha2: real):
        w = real(0.0)
        dw = real(0.0)
        if q < real(1.0):
            if wp.static(kind == WENDLAND_C2):
                t = real(1.0) - q
                t3 = t * t * t
                w = norm * t3 * t * (real(1.0) + real(4.0) * q)
                dw = real(-20.0) * norm * q * t3
            elif wp.static(kind == CUBIC_SPLINE):
                if q < real(0.5):
                    w = norm * (real(1.0) - real(6.0) * q * q + real(6.0) * q * q * q)
                    dw = norm * (real(-12.0) * q + real(18.0) * q * q)
                else:
                    t = real(1.0) - q
                    w = real(2.0) * norm * t * t * t
                    dw = real(-6.0) * norm * t * t
            else:
                w = norm * wp.exp(-alpha2 * q * q)
                dw = real(-2.0) * alpha2 * q * w
        return w, dw

    return w_dw


@functools.cache
def pass_structs(real) -> "PassStructs":
    """The structs of the SPH passes for one precision.  A pass's context holds what its
    kernel reads and writes (fields named as the backend's arrays and constants, filled by
    bundle.bundle); its sums are what the pair function adds up over the neighbours."""
    vec = wp.types.vector(3, real)
    reals, vectors, ints = wp.array(dtype=real), wp.array(dtype=vec), wp.array(dtype=int)

    @wp.struct
    class DensityContext:
        mass: reals
        smoothing_length: reals
        density: reals
        grad_h_term: reals
        neighbour_count: ints
        candidate_count: ints
        iterations: ints
        h_status: ints
        gamma: real
        norm: real
        alpha2: real
        eta: real
        h_min: real
        h_max: real
        h_tolerance: real
        h_max_iterations: int

    @wp.struct
    class DensitySums:
        w: real
        q_dw: real
        neighbours: int

    @wp.struct
    class GradientContext:
        velocity_predicted: vectors
        mass: reals
        smoothing_length: reals
        density: reals
        velocity_divergence: reals
        velocity_curl: reals
        incoming_count: ints
        gamma: real
        norm: real
        alpha2: real

    @wp.struct
    class GradientSums:
        divergence: real
        rotation: vec

    @wp.struct
    class InterfaceContext:
        mass: reals
        smoothing_length: reals
        density: reals
        material_id: ints
        corrected_density: reals
        at_interface: ints
        first: int
        gamma: real
        norm: real
        alpha2: real

    @wp.struct
    class InterfaceSums:
        same_mass: real
        same_volume: real
        volume: real
        foreign: int

    @wp.struct
    class PartnerContext:
        smoothing_length: reals
        incoming_count: ints
        incoming_offset: ints
        incoming_fill: ints
        incoming: ints
        gamma: real

    @wp.struct
    class PartnerSums:
        partners: int

    @wp.struct
    class ForceContext:
        position: vectors
        velocity_predicted: vectors
        internal_energy_predicted: reals
        mass: reals
        smoothing_length: reals
        density: reals
        pressure: reals
        sound_speed: reals
        grad_h_term: reals
        balsara: reals
        alpha_viscosity: reals
        alpha_conduction: reals
        internal_energy_laplacian: reals
        alpha_viscosity_neighbour_max: reals
        material_id: ints
        incoming_offset: ints
        incoming_fill: ints
        incoming: ints
        acceleration_hydro: vectors
        internal_energy_rate: reals
        signal_speed: reals
        candidate_count: ints
        periodic_box: vec
        gamma: real
        norm: real
        alpha2: real
        viscosity_alpha: real
        viscosity_beta: real

    @wp.struct
    class ForceSums:
        acceleration: vec
        du: real
        signal: real
        laplacian: real
        alpha_max: real
        density_rate: real  # REMIX's d rho/dt

    return PassStructs(
        DensityContext,
        DensitySums,
        GradientContext,
        GradientSums,
        InterfaceContext,
        InterfaceSums,
        PartnerContext,
        PartnerSums,
        ForceContext,
        ForceSums,
    )


PassStructs = collections.namedtuple(
    "PassStructs",
    "DensityContext DensitySums GradientContext GradientSums InterfaceContext InterfaceSums "
    "PartnerContext PartnerSums ForceContext ForceSums",
)


@functools.cache
def pair_force_terms(real, kind: int, switch: bool, conduction: bool):
    """pair_terms(i, j, dx, support_i, context) -> (acceleration, du/dt, signal speed,
    del^2 u term, alpha_viscosity_j) that j, at separation dx = x_i - x_j, contributes to i
    (the equations of kernels/taichi/forces.py and sph.py: with switch, alpha per particle;
    with conduction, the conduction term and the last two, zero otherwise), reading the
    force pass's context."""
    vec = wp.types.vector(3, real)
    w_dw = smoothing_kernel(real, kind)
    ForceContext = pass_structs(real).ForceContext

    @wp.func
    def conduction_coefficient(i: int, j: int, w: real, c: ForceContext):
        """alpha_ij v_diff (kernels/taichi/sph.py)."""
        weight_i = wp.max(c.pressure[i], real(0.0))
        weight_j = wp.max(c.pressure[j], real(0.0))
        alpha_i = c.alpha_conduction[i]
        alpha_j = c.alpha_conduction[j]
        weight_sum = weight_i + weight_j
        alpha = real(0.5) * (alpha_i + alpha_j)
        if weight_sum > real(0.0):
            alpha = (weight_i * alpha_i + weight_j * alpha_j) / weight_sum
        jump = wp.abs(c.pressure[i] - c.pressure[j])
        return alpha * real(0.5) * (wp.sqrt(real(2.0) * jump / (c.density[i] + c.density[j])) + wp.abs(w))

    @wp.func
    def pair_terms(i: int, j: int, dx: vec, support_i: real, c: ForceContext):
        r2 = wp.dot(dx, dx)
        r = wp.sqrt(r2)
        h_i = c.smoothing_length[i]
        h_j = c.smoothing_length[j]
        support_j = c.gamma * h_j
        w_i, dw_i = w_dw(r / support_i, c.norm, c.alpha2)
        w_j, dw_j = w_dw(r / support_j, c.norm, c.alpha2)
        dw_i = dw_i / (support_i * support_i * support_i * support_i)
        dw_j = dw_j / (support_j * support_j * support_j * support_j)
        unit = dx / r
        rho_i = c.density[i]
        rho_j = c.density[j]
        a_i = c.pressure[i] / (c.grad_h_term[i] * rho_i * rho_i)
        a_j = c.pressure[j] / (c.grad_h_term[j] * rho_j * rho_j)
        w = wp.dot(c.velocity_predicted[i] - c.velocity_predicted[j], unit)
        m_j = c.mass[j]
        c_i = c.sound_speed[i]
        c_j = c.sound_speed[j]
        acc = -m_j * (a_i * dw_i + a_j * dw_j) * unit
        du = m_j * a_i * w * dw_i
        if w < real(0.0):
            h_ij = real(0.5) * (h_i + h_j)
            mu = h_ij * w * r / (r2 + real(0.01) * h_ij * h_ij)
            visc = (-c.viscosity_alpha * real(0.5) * (c_i + c_j) * mu + c.viscosity_beta * mu * mu) / (
                real(0.5) * (rho_i + rho_j)
            )
            visc *= real(0.5) * (c.balsara[i] + c.balsara[j])
            if wp.static(switch):
                visc *= real(0.5) * (c.alpha_viscosity[i] + c.alpha_viscosity[j]) / c.viscosity_alpha
            mean_dw = real(0.5) * (dw_i + dw_j)
            acc -= m_j * visc * mean_dw * unit
            du += real(0.5) * m_j * visc * w * mean_dw
        laplacian = real(0.0)
        alpha_j = real(0.0)
        if wp.static(conduction):
            u_jump = real(0.0)  # between particles of one material only (kernels/taichi/sph.py)
            if c.material_id[i] == c.material_id[j]:
                u_jump = c.internal_energy_predicted[i] - c.internal_energy_predicted[j]
            gradient = dw_i / (c.grad_h_term[i] * rho_i) + dw_j / (c.grad_h_term[j] * rho_j)
            du += m_j * conduction_coefficient(i, j, w, c) * u_jump * gradient
            laplacian = real(2.0) * m_j * u_jump * dw_i / (rho_j * r)
            alpha_j = c.alpha_viscosity[j]
        return acc, du, c_i + c_j - real(3.0) * wp.min(w, real(0.0)), laplacian, alpha_j

    return pair_terms
