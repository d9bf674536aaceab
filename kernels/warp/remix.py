"""REMIX SPH (kernels/remix.py) in Warp, written from the reference (kernels/reference/remix.py)
as kernels/taichi/remix.py is: the two gradient passes after the density pass (m0 and its
gradient over i's own support; the mean kernel's moments and their gradients over either
support, i's own neighbours and its partner list, the normalised-kernel gradients, then A,
B, grad A, grad B and the vacuum switch), the normalised-kernel Balsara switch, and the pair
terms the force pass (kernels/warp/forces.py) sums within either support.
"""

import collections
import functools

import warp as wp

from ..remix import (
    AT_H_MAX,
    DIFFUSION_RHO,
    DIFFUSION_U,
    NORMALISING_ALPHA,
    SLOPE_LIMITER_WIDTH,
    VACUUM_OFFSET,
    VACUUM_WIDTH,
    VISCOSITY_A,
    VISCOSITY_ALPHA,
    VISCOSITY_B,
    VISCOSITY_BETA,
    VISCOSITY_EPSILON,
)
from .grid import periodic_functions
from .neighbours import grid_tables, search_grid
from .sph import pass_structs, smoothing_kernel

SCALARS = ("m0", "A", "vacuum")
VECTORS = ("grad_m0", "B", "grad_A", "dh", "du", "drho")
MATRICES = ("grad_B", "dv")  # [a, b] = d B_b / d x_a, d v_b / d x_a
FLAGS = ("at_h_max",)
"""REMIX's per-particle state (the reference's KernelState), one array each."""

RemixStructs = collections.namedtuple("RemixStructs", "RemixContext NormalisingSums MomentSums ForceContext")
RemixKernels = collections.namedtuple("RemixKernels", "normalising_sums kernel_state balsara")


@functools.cache
def remix_structs(real) -> RemixStructs:
    """The gradient passes' context and sums, and the force pass's context: the standard
    one's (kernels/warp/sph.py) with REMIX's state, d rho/dt and 1 / eta added."""
    vec = wp.types.vector(3, real)
    mat = wp.types.matrix(shape=(3, 3), dtype=real)
    vec6 = wp.types.vector(6, real)
    state = {name: wp.array(dtype=real) for name in SCALARS}
    state |= {name: wp.array(dtype=vec) for name in VECTORS}
    state |= {name: wp.array(dtype=mat) for name in MATRICES}
    state |= {name: wp.array(dtype=int) for name in FLAGS}
    reals, vectors, ints = wp.array(dtype=real), wp.array(dtype=vec), wp.array(dtype=int)
    context = {
        "velocity_predicted": vectors,
        "internal_energy_predicted": reals,
        "mass": reals,
        "smoothing_length": reals,
        "density": reals,
        "material_id": ints,
        "grad_h_term": reals,
        "sound_speed": reals,
        "balsara": reals,
        "incoming_offset": ints,  # the partner lists (kernels/warp/forces.py's)
        "incoming_fill": ints,
        "incoming": ints,
        **state,
        "periodic_box": vec,
        "gamma": real,
        "norm": real,
        "alpha2": real,
        "h_max": real,
    }

    @wp.struct
    class NormalisingSums:
        m0: real
        grad_m0: vec

    @wp.struct
    class MomentSums:
        m0_bar: real
        m1_bar: vec
        m2_bar: vec6  # the symmetric m2 in PAIRS order
        grad_m0_bar: vec
        grad_m1_bar: mat  # [a, b]: d/dx_a of m1_b
        grad_m2_bar: wp.types.matrix(shape=(3, 6), dtype=real)
        dh_m0: real  # sum_j V_j dWbar/dh_i times x_ij^0, x_ij, x_ij x_ij
        dh_m1: vec
        dh_m2: vec6
        dh: vec  # the normalised-kernel gradients of h, u, rho (one material) and v
        du: vec
        drho: vec
        dv: mat

    standard = pass_structs(real).ForceContext
    forces = {name: var.type for name, var in standard.vars.items()}
    forces |= {**state, "density_rate": reals, "eta_crit": real}
    return RemixStructs(
        _struct("RemixContext", context), NormalisingSums, MomentSums, _struct("RemixForceContext", forces)
    )


def _struct(name: str, fields: dict):
    """A wp.struct of the given fields (name: Warp type), in their order."""
    return wp.struct(type(name, (), {"__annotations__": fields, "__module__": __name__, "__qualname__": name}))


@functools.cache
def kernels(real, kind: int) -> RemixKernels:
    vec = wp.types.vector(3, real)
    mat = wp.types.matrix(shape=(3, 3), dtype=real)
    vec6 = wp.types.vector(6, real)
    w_dw = smoothing_kernel(real, kind)
    tables = grid_tables(real)
    structs = remix_structs(real)
    RemixContext, NormalisingSums, MomentSums = structs.RemixContext, structs.NormalisingSums, structs.MomentSums
    packed_square, full_matrix = packed_square_functions(real)
    # constants as values of the kernel's precision: Warp works out an expression of numbers in a kernel
    # (2.0 * VACUUM_WIDTH**2, VISCOSITY_EPSILON**2) in float32
    vacuum_offset, at_h_max, balsara_floor = real(VACUUM_OFFSET), real(AT_H_MAX), real(1e-4)
    vacuum_denominator = real(2.0 * VACUUM_WIDTH**2)  # the vacuum switch's exp(-(h |B| - offset)^2 / this)

    @wp.func
    def normalising_pair(sums: NormalisingSums, i: int, j: int, dx: vec, r2: real, support: real, c: RemixContext):
        out = sums
        r = wp.sqrt(r2)
        w, dw = w_dw(r / support, c.norm, c.alpha2)
        volume = c.mass[j] / c.density[j]
        out.m0 += volume * w / (support * support * support)
        out.grad_m0 += (volume * dw / (support * support * support * support) / r) * dx
        return out

    search_normalising = search_grid(real, normalising_pair, NormalisingSums, RemixContext, False)

    @wp.func
    def moment_pair(sums: MomentSums, i: int, j: int, dx: vec, r2: real, support: real, c: RemixContext):
        out = sums
        r = wp.sqrt(r2)
        unit = dx / r
        h_i = c.smoothing_length[i]
        support_j = c.gamma * c.smoothing_length[j]
        volume = c.mass[j] / c.density[j]
        w_i, dw_i = w_dw(r / support, c.norm, c.alpha2)
        w_j, dw_j = w_dw(r / support_j, c.norm, c.alpha2)
        w_i = w_i / (support * support * support)
        dw_i = dw_i / (support * support * support * support)
        w_j = w_j / (support_j * support_j * support_j)
        dw_j = dw_j / (support_j * support_j * support_j * support_j)
        w_bar = real(0.5) * (w_i + w_j) * volume
        dw_bar = (real(0.5) * (dw_i + dw_j) * volume) * unit
        dw_dh = real(0.5) * (-(real(3.0) * w_i + r * dw_i) / h_i) * volume
        square = packed_square(dx)
        out.m0_bar += w_bar
        out.m1_bar += w_bar * dx
        out.m2_bar += w_bar * square
        out.grad_m0_bar += dw_bar
        out.grad_m1_bar += wp.outer(dw_bar, dx)
        out.grad_m2_bar += wp.outer(dw_bar, square)
        out.dh_m0 += dw_dh
        out.dh_m1 += dw_dh * dx
        out.dh_m2 += dw_dh * square
        m0_i = c.m0[i]
        normalised = volume * ((dw_i / m0_i) * unit - (w_i / (m0_i * m0_i)) * c.grad_m0[i])
        out.dh += (c.smoothing_length[j] - h_i) * normalised
        if c.material_id[j] == c.material_id[i]:
            out.du += (c.internal_energy_predicted[j] - c.internal_energy_predicted[i]) * normalised
            out.drho += (c.density[j] - c.density[i]) * normalised
        out.dv += wp.outer(normalised, c.velocity_predicted[j] - c.velocity_predicted[i])
        return out

    search_moments = search_grid(real, moment_pair, MomentSums, RemixContext, False)
    _, _, _, minimum_image = periodic_functions(real)

    @wp.kernel(module="unique")
    def normalising_sums(c: RemixContext, grid: tables):
        """m0 and grad m0 of every particle, from the density in c.density (the evolved one)."""
        i = wp.tid()
        support = c.gamma * c.smoothing_length[i]
        w_self, _dw_self = w_dw(real(0.0), c.norm, c.alpha2)
        start = NormalisingSums()
        start.m0 = c.mass[i] / c.density[i] * w_self / (support * support * support)
        sums, _ = search_normalising(i, grid.position[i], support, grid, start, c)
        c.m0[i] = sums.m0
        c.grad_m0[i] = sums.grad_m0

    @wp.kernel(module="unique")
    def kernel_state(c: RemixContext, grid: tables):
        """The moments and gradients of every particle over its own neighbours and its partner
        list (normalising_sums and the force pass's partner lists first), and from them
        A, B, grad A, grad B, the vacuum switch and the h_max flag; Omega set to 1."""
        i = wp.tid()
        h = c.smoothing_length[i]
        support = c.gamma * h
        w_self, _dw_self = w_dw(real(0.0), c.norm, c.alpha2)
        self_term = c.mass[i] / c.density[i] * w_self / (support * support * support)
        start = MomentSums()
        start.m0_bar = self_term
        start.dh_m0 = real(-1.5) * self_term / h
        x = grid.position[i]
        sums, _ = search_moments(i, x, support, grid, start, c)
        first = c.incoming_offset[i]
        for k in range(first, first + c.incoming_fill[i]):  # the j whose support alone holds i
            j = c.incoming[k]
            dx = minimum_image(x - grid.position[j], c.periodic_box)
            sums = moment_pair(sums, i, j, dx, wp.dot(dx, dx), support, c)
        grad_h = sums.dh
        # the grad-h parts of the moments' gradients, then d/dx_a of x_ij and x_ij x_ij
        d_m0 = sums.grad_m0_bar + sums.dh_m0 * grad_h
        d_m1 = sums.grad_m1_bar + wp.outer(grad_h, sums.dh_m1)
        d_m2 = sums.grad_m2_bar + wp.outer(grad_h, sums.dh_m2)
        m1 = sums.m1_bar
        for a in range(3):
            d_m1[a, a] = d_m1[a, a] + sums.m0_bar
        # d/dx_a of x_b x_c (component k of PAIRS) is delta_ab x_c + delta_ac x_b
        for a in range(3):
            d_m2[a, a] = d_m2[a, a] + real(2.0) * m1[a]
        d_m2[0, 3] = d_m2[0, 3] + m1[1]
        d_m2[1, 3] = d_m2[1, 3] + m1[0]
        d_m2[0, 4] = d_m2[0, 4] + m1[2]
        d_m2[2, 4] = d_m2[2, 4] + m1[0]
        d_m2[1, 5] = d_m2[1, 5] + m1[2]
        d_m2[2, 5] = d_m2[2, 5] + m1[1]
        scale = h * h  # invert the dimensionless m2 / h^2, as SWIFT does
        m2_inverse = wp.inverse(full_matrix(sums.m2_bar) / scale) / scale
        m2_inverse_m1 = m2_inverse @ m1
        a_i = real(1.0) / (sums.m0_bar - wp.dot(m2_inverse_m1, m1))
        b_i = -m2_inverse_m1
        grad_a = vec()
        grad_b = mat()
        for a in range(3):
            d_m2_a = full_matrix(vec6(d_m2[a, 0], d_m2[a, 1], d_m2[a, 2], d_m2[a, 3], d_m2[a, 4], d_m2[a, 5]))
            sandwich = m2_inverse @ (d_m2_a @ m2_inverse_m1)  # (M2^-1 dM2/dx_a M2^-1) m1
            d_m1_a = vec(d_m1[a, 0], d_m1[a, 1], d_m1[a, 2])
            grad_a[a] = -a_i * a_i * (d_m0[a] - real(2.0) * wp.dot(m2_inverse_m1, d_m1_a) + wp.dot(sandwich, m1))
            row = sandwich - m2_inverse @ d_m1_a
            for b in range(3):
                grad_b[a, b] = row[b]
        reach = h * wp.length(b_i)
        switch = real(1.0)
        if reach > vacuum_offset:
            switch = wp.exp(-(reach - vacuum_offset) * (reach - vacuum_offset) / vacuum_denominator)
        capped = wp.where(h > at_h_max * c.h_max, 1, 0)
        if capped == 1:
            a_i = real(1.0)
            b_i = vec()
            grad_a = vec()
            grad_b = mat()
            switch = real(1.0)
        c.A[i] = a_i
        c.B[i] = b_i
        c.grad_A[i] = grad_a
        c.grad_B[i] = grad_b
        c.vacuum[i] = switch
        c.at_h_max[i] = capped
        c.dh[i] = grad_h
        c.dv[i] = sums.dv
        c.du[i] = sums.du
        c.drho[i] = sums.drho
        c.grad_h_term[i] = real(1.0)

    @wp.kernel(module="unique")
    def balsara(c: RemixContext):
        """The Balsara switch from the normalised-kernel velocity gradient (0 where div v = 0)."""
        i = wp.tid()
        gradient = c.dv[i]
        div = gradient[0, 0] + gradient[1, 1] + gradient[2, 2]
        curl = vec(gradient[1, 2] - gradient[2, 1], gradient[2, 0] - gradient[0, 2], gradient[0, 1] - gradient[1, 0])
        denominator = wp.abs(div) + wp.length(curl) + balsara_floor * c.sound_speed[i] / c.smoothing_length[i]
        factor = real(0.0)
        if div != real(0.0):
            factor = wp.abs(div) / denominator
        c.balsara[i] = factor

    return RemixKernels(normalising_sums, kernel_state, balsara)


@functools.cache
def packed_square_functions(real):
    """packed_square(x): x x^T's 6 components in PAIRS order; full_matrix(p): the symmetric
    3x3 matrix of 6 such components."""
    vec = wp.types.vector(3, real)
    vec6 = wp.types.vector(6, real)
    mat = wp.types.matrix(shape=(3, 3), dtype=real)

    @wp.func
    def packed_square(dx: vec):
        return vec6(dx[0] * dx[0], dx[1] * dx[1], dx[2] * dx[2], dx[0] * dx[1], dx[0] * dx[2], dx[1] * dx[2])

    @wp.func
    def full_matrix(p: vec6):
        return mat(p[0], p[3], p[4], p[3], p[1], p[5], p[4], p[5], p[2])

    return packed_square, full_matrix


@functools.cache
def pair_force_terms(real, kind: int):
    """pair_terms(i, j, dx, support_i, context) -> (acceleration, du/dt, signal speed,
    d rho/dt, 0) that j, at separation dx = x_i - x_j (0 < r, inside either support),
    contributes to i: the reference's reproducing_gradients and forces for one pair, with
    kernels/warp/sph.py's pair_force_terms' signature."""
    vec = wp.types.vector(3, real)
    mat = wp.types.matrix(shape=(3, 3), dtype=real)
    w_dw = smoothing_kernel(real, kind)
    ForceContext = remix_structs(real).ForceContext
    # constants as values of the kernel's precision: Warp works out an expression of numbers in a kernel
    # (2.0 * VACUUM_WIDTH**2, VISCOSITY_EPSILON**2) in float32
    viscosity_a, viscosity_b = real(VISCOSITY_A), real(VISCOSITY_B)
    viscosity_alpha, viscosity_beta = real(VISCOSITY_ALPHA), real(VISCOSITY_BETA)
    epsilon2 = real(VISCOSITY_EPSILON**2)
    signal_factor = real(2.0 * VISCOSITY_BETA / VISCOSITY_ALPHA)
    limiter_width, normalising_alpha = real(SLOPE_LIMITER_WIDTH), real(NORMALISING_ALPHA)
    diffusion_u_a, diffusion_u_b = (real(rate) for rate in DIFFUSION_U)
    diffusion_rho_a, diffusion_rho_b = (real(rate) for rate in DIFFUSION_RHO)

    @wp.func
    def kernel_at(r: real, support: real, c: ForceContext):
        w, dw = w_dw(r / support, c.norm, c.alpha2)
        return w / (support * support * support), dw / (support * support * support * support)

    @wp.func
    def slope_limiters(a_i: real, a_j: real):
        """phi_i, phi_j of a pair's two slopes (their eq. 37, without the close-pair factor)."""
        phi_i = real(1.0)  # both zero
        phi_j = real(1.0)
        one_zero = (a_i == real(0.0) and a_j != real(0.0)) or (a_i != real(0.0) and a_j == real(0.0))
        if one_zero or (a_i != real(0.0) and a_i == -a_j):
            phi_i = real(0.0)
            phi_j = real(0.0)
        elif a_i != real(0.0):
            ratio_i = a_i / a_j
            ratio_j = a_j / a_i
            phi_i = wp.clamp(
                real(4.0) * ratio_i / ((real(1.0) + ratio_i) * (real(1.0) + ratio_i)), real(0.0), real(1.0)
            )
            phi_j = wp.clamp(
                real(4.0) * ratio_j / ((real(1.0) + ratio_j) * (real(1.0) + ratio_j)), real(0.0), real(1.0)
            )
        return phi_i, phi_j

    @wp.func
    def reconstructed_jump(value_i: real, value_j: real, slope_i: real, slope_j: real, close: real):
        """value~_i - value~_j, each reconstructed linearly to the midpoint, slope-limited."""
        phi_i, phi_j = slope_limiters(slope_i, slope_j)
        return (value_i - real(0.5) * phi_i * close * slope_i) - (value_j + real(0.5) * phi_j * close * slope_j)

    @wp.func
    def reproducing_gradient(a: real, b: vec, grad_a: vec, grad_b: mat, dx: vec, w_bar: real, grad_w_bar: vec):
        """grad_i W~_ij = grad_i [A_i (1 + B_i . x_ij) Wbar_ij] (dx = x_ij)."""
        bx = real(1.0) + wp.dot(b, dx)
        return (a * bx) * grad_w_bar + (bx * w_bar) * grad_a + (a * w_bar) * (b + grad_b @ dx)

    @wp.func
    def viscosity_pressure(switch: real, rho: real, c_s: real, mu: real):
        """Q of one side: (a + b Balsara) rho (-alpha c mu + beta mu^2) / 2."""
        weight = viscosity_a + viscosity_b * switch
        return weight * real(0.5) * rho * (-viscosity_alpha * c_s * mu + viscosity_beta * mu * mu)

    @wp.func
    def pair_terms(i: int, j: int, dx: vec, support_i: real, c: ForceContext):
        r = wp.length(dx)
        unit = dx / r
        h_i = c.smoothing_length[i]
        h_j = c.smoothing_length[j]
        w_i, dw_i = kernel_at(r, support_i, c)
        w_j, dw_j = kernel_at(r, c.gamma * h_j, c)
        w_bar = real(0.5) * (w_i + w_j)
        dw_bar = (real(0.5) * (dw_i + dw_j)) * unit
        dw_dh_i = -(real(3.0) * w_i + r * dw_i) / h_i
        dw_dh_j = -(real(3.0) * w_j + r * dw_j) / h_j
        plain = c.at_h_max[i] != 0 or c.at_h_max[j] != 0
        g_i = dw_i * unit
        g_j = -dw_j * unit
        if not plain:
            dh_i = c.dh[i]
            dh_j = c.dh[j]
            reproduced_i = reproducing_gradient(
                c.A[i], c.B[i], c.grad_A[i], c.grad_B[i], dx, w_bar, dw_bar + (real(0.5) * dw_dh_i) * dh_i
            )
            reproduced_j = reproducing_gradient(
                c.A[j], c.B[j], c.grad_A[j], c.grad_B[j], -dx, w_bar, -dw_bar + (real(0.5) * dw_dh_j) * dh_j
            )
            vacuum_i = c.vacuum[i]
            vacuum_j = c.vacuum[j]
            g_i = vacuum_i * reproduced_i + (real(1.0) - vacuum_i) * (g_i + dw_dh_i * dh_i)
            g_j = vacuum_j * reproduced_j + (real(1.0) - vacuum_j) * (g_j + dw_dh_j * dh_j)
        g_mean = real(0.5) * (g_i - g_j)

        # viscosity, with the velocities reconstructed to the pair's midpoint
        rho_i = c.density[i]
        rho_j = c.density[j]
        c_i = c.sound_speed[i]
        c_j = c.sound_speed[j]
        switch_i = c.balsara[i]
        switch_j = c.balsara[j]
        v_i = c.velocity_predicted[i]
        v_j = c.velocity_predicted[j]
        eta_pair = wp.min(r / h_i, r / h_j)
        close = real(1.0)
        if eta_pair < c.eta_crit:
            close = wp.exp(-(eta_pair - c.eta_crit) * (eta_pair - c.eta_crit) / limiter_width)
        v_tilde = vec()  # as SWIFT: no viscosity where either particle is at h_max
        if not plain:
            dv_i = c.dv[i]
            dv_j = c.dv[j]
            phi_i, phi_j = slope_limiters(wp.dot(dx, dv_i @ dx), wp.dot(dx, dv_j @ dx))
            weight_i = (real(1.0) - switch_i) * phi_i * close
            weight_j = (real(1.0) - switch_j) * phi_j * close
            half_i = (real(0.5) * weight_i) * (wp.transpose(dv_i) @ dx)
            half_j = (real(0.5) * weight_j) * (wp.transpose(dv_j) @ dx)
            v_tilde = (v_i - half_i) - (v_j + half_j)
        approach = wp.dot(v_tilde, dx)
        r2 = r * r
        mu_i = wp.min(real(0.0), approach / h_i / (r2 / (h_i * h_i) + epsilon2))
        mu_j = wp.min(real(0.0), approach / h_j / (r2 / (h_j * h_j) + epsilon2))
        q_i = viscosity_pressure(switch_i, rho_i, c_i, mu_i)
        q_j = viscosity_pressure(switch_j, rho_j, c_j, mu_j)
        v_sig = c_i + c_j - signal_factor * wp.min(mu_i, mu_j)

        density_product = rho_i * rho_j
        m_j = c.mass[j]
        p_i = c.pressure[i] / density_product
        p_j = c.pressure[j] / density_product
        acc = (-m_j * (p_i + p_j + (q_i + q_j) / density_product)) * g_mean
        v_dot_g = wp.dot(v_i - v_j, g_mean)
        du_dt = m_j * (p_i + q_i / density_product) * v_dot_g
        drho_dt = m_j * (rho_i / rho_j) * v_dot_g

        # the normalising term, and diffusion within one material (none at h_max)
        if not plain:
            mean_rho = real(0.5) * (rho_i + rho_j)
            g_norm = wp.length(g_mean)
            speed = wp.length(v_i - v_j)
            normalising = normalising_alpha * m_j * speed * c.vacuum[i] * (c.m0[i] - real(1.0))
            drho_dt += normalising * rho_i * g_norm / mean_rho
            if c.material_id[i] == c.material_id[j]:
                rate = m_j * wp.length(v_tilde) * g_norm / mean_rho
                mean_switch = real(0.5) * (switch_i + switch_j)
                u_i = c.internal_energy_predicted[i]
                u_j = c.internal_energy_predicted[j]
                u_jump = reconstructed_jump(u_i, u_j, wp.dot(c.du[i], dx), wp.dot(c.du[j], dx), close)
                rho_jump = reconstructed_jump(rho_i, rho_j, wp.dot(c.drho[i], dx), wp.dot(c.drho[j], dx), close)
                du_dt -= (diffusion_u_a + diffusion_u_b * mean_switch) * rate * u_jump
                drho_dt -= (diffusion_rho_a + diffusion_rho_b * mean_switch) * rate * (rho_i / rho_j) * rho_jump
        return acc, du_dt, v_sig, drho_dt, real(0.0)

    return pair_terms
