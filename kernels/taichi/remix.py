"""REMIX SPH (kernels/remix.py) on Taichi: the per-particle kernel state from two gather
passes after the density pass, the normalised-kernel Balsara switch, and the pair terms of
the force pass (which forces.py's loops call through ForcePass.pair).

The passes mirror kernels/reference/remix.py, which they are checked against:

    normalising_sums   m0_i = sum_j V_j W_ij(h_i) (self term included) and its gradient
    kernel_state       the mean kernel's moments m0, m1, m2 and their gradients (with the
                       grad-h terms through grad h), the normalised-kernel gradients of h,
                       u, rho and v, then A, B, grad A, grad B and the vacuum switch
    remix_balsara      |div v| / (|div v| + |curl v| + 1e-4 c / h) from those gradients
    pair_terms         dv/dt, du/dt, d rho/dt and v_sig of one pair, within either support

The first pass takes the j within i's own support; the second every j within either
support, as SWIFT's gradient loop does (its mean kernel is not zero where only j's support
reaches i): i's own neighbours (the density pass's list where it holds them all, else a
search of the grid) and the partners the first pass lists for it (kernels/taichi/partners.py).
"""

import collections
import functools

import taichi as ti

from ..remix import (
    AT_H_MAX,
    DIFFUSION_RHO,
    DIFFUSION_U,
    NORMALISING_ALPHA,
    PAIRS,
    SLOPE_LIMITER_WIDTH,
    VACUUM_OFFSET,
    VACUUM_WIDTH,
    VISCOSITY_A,
    VISCOSITY_ALPHA,
    VISCOSITY_B,
    VISCOSITY_BETA,
    VISCOSITY_EPSILON,
)
from .grid import NEIGHBOUR_BATCH, GridTables, minimum_image
from .neighbours import Grid, scan_list, search_grid
from .partners import append_partners
from .sph import SPHArrays, kernel_w_dw
from .types import Reals

# REMIX's per-particle state (the reference's KernelState), as the columns of three arrays
# (a kernel takes at most 64 argument elements, which the force pass would pass otherwise)
SCALARS = ("m0", "A", "vacuum", "at_h_max")  # at_h_max: 1.0 or 0.0
VECTORS = ("grad_m0", "B", "grad_A", "dh", "du", "drho")
MATRICES = ("grad_B", "dv")  # [a, b] = d B_b / d x_a, d v_b / d x_a
M0, A, VACUUM, AT_H_MAX_FLAG = range(len(SCALARS))
GRAD_M0, B, GRAD_A, GRAD_H, GRAD_U, GRAD_RHO = range(len(VECTORS))
GRAD_B, GRAD_V = range(len(MATRICES))

RemixArrays = ti.types.argpack(
    scalars=ti.types.ndarray(ndim=2),
    vectors=ti.types.ndarray(dtype=ti.math.vec3, ndim=2),
    matrices=ti.types.ndarray(dtype=ti.math.mat3, ndim=2),
    density_rate=Reals,
)
"""REMIX's per-particle state, [particle, column] (SCALARS, VECTORS, MATRICES), and its
d rho/dt output."""

RemixPass = collections.namedtuple("RemixPass", "kind arrays state gamma norm alpha2")
"""What the two gradient passes' batches read: the kernel, the SPHArrays, the RemixArrays,
the kernel's support factor and normalisation (and the Gaussian's alpha^2)."""


@functools.cache
def moment_sums(real):
    """The type of kernel_state's sums for reals of type real (the runtime's precision),
    one per precision (a kernel's template argument: a new type would compile it again)."""
    vector6 = ti.types.vector(6, real)
    return ti.types.struct(
        m0_bar=real,
        m1_bar=ti.types.vector(3, real),
        m2_bar=vector6,  # the symmetric m2 in PAIRS order
        grad_m0_bar=ti.types.vector(3, real),
        grad_m1_bar=ti.types.matrix(3, 3, real),  # [a, b]: d/dx_a of m1_b
        grad_m2_bar=ti.types.matrix(3, 6, real),
        dh_m0=real,  # sum_j V_j dWbar/dh_i times x_ij^0, x_ij, x_ij x_ij
        dh_m1=ti.types.vector(3, real),
        dh_m2=vector6,
        dh=ti.types.vector(3, real),  # the normalised-kernel gradients of h, u, rho (one material) and v
        du=ti.types.vector(3, real),
        drho=ti.types.vector(3, real),
        dv=ti.types.matrix(3, 3, real),
    )


@ti.func
def kernel_at(kind: ti.template(), r, support, norm, alpha2):
    """W and dW/dr at separation r of the kernel of support radius support."""
    wd = kernel_w_dw(kind, r / support, norm, alpha2)
    return ti.math.vec2(wd[0] / support**3, wd[1] / support**4)


@ti.func
def packed_square(dx):
    """x x^T's 6 components, in PAIRS order."""
    return ti.Vector([dx[0] * dx[0], dx[1] * dx[1], dx[2] * dx[2], dx[0] * dx[1], dx[0] * dx[2], dx[1] * dx[2]])


@ti.func
def full_matrix(packed):
    """The symmetric 3x3 matrix of 6 components in PAIRS order."""
    return ti.math.mat3(
        packed[0],
        packed[3],
        packed[4],
        packed[3],
        packed[1],
        packed[5],
        packed[4],
        packed[5],
        packed[2],
    )


@ti.func
def normalising_batch(sums, i, x_image, support, found: ti.template(), n_found, before, p: ti.template()):
    """A batch's terms of m0 (sums[0]) and grad m0 (sums[1:4]), own kernel; the batch's
    neighbours whose support does not hold i get i as a partner (append_partners)."""
    partners = ti.Vector([0] * NEIGHBOUR_BATCH, dt=ti.i32)
    n_partners = 0
    for k in range(n_found):
        j = found[k]
        dx = x_image - p.arrays.position[j]
        r = dx.norm()
        wd = kernel_at(p.kind, r, support, p.norm, p.alpha2)
        volume = p.arrays.mass[j] / p.arrays.density[j]
        gradient = volume * wd[1] * dx / r
        sums += ti.Vector([volume * wd[0], gradient[0], gradient[1], gradient[2]])
        support_j = p.gamma * p.arrays.smoothing_length[j]
        partners[n_partners] = j  # kept only if a partner: no branch
        n_partners += ti.select(r >= support_j, 1, 0)
    append_partners(i, partners, n_partners, p)
    return sums


@ti.func
def moment_pair(sums, i, j, dx, support, p: ti.template()):
    """j's terms (at separation dx = x_i - x_j, inside either support) of i's moment_sums."""
    h_i = p.arrays.smoothing_length[i]
    m0_i = p.state.scalars[i, M0]
    r = dx.norm()
    unit = dx / r
    h_j = p.arrays.smoothing_length[j]
    volume = p.arrays.mass[j] / p.arrays.density[j]
    own = kernel_at(p.kind, r, support, p.norm, p.alpha2)  # zero beyond i's support, and so what follows from it
    other = kernel_at(p.kind, r, p.gamma * h_j, p.norm, p.alpha2)
    w_bar = 0.5 * (own[0] + other[0]) * volume
    dw_bar = 0.5 * (own[1] + other[1]) * volume * unit
    dw_dh = 0.5 * (-(3.0 * own[0] + r * own[1]) / h_i) * volume
    square = packed_square(dx)
    sums.m0_bar += w_bar
    sums.m1_bar += w_bar * dx
    sums.m2_bar += w_bar * square
    sums.grad_m0_bar += dw_bar
    sums.grad_m1_bar += dw_bar.outer_product(dx)
    sums.grad_m2_bar += dw_bar.outer_product(square)
    sums.dh_m0 += dw_dh
    sums.dh_m1 += dw_dh * dx
    sums.dh_m2 += dw_dh * square
    normalised = (own[1] / m0_i * unit - own[0] / (m0_i * m0_i) * p.state.vectors[i, GRAD_M0]) * volume
    same = ti.select(p.arrays.material_id[j] == p.arrays.material_id[i], 1.0, 0.0)
    sums.dh += (h_j - h_i) * normalised
    sums.du += same * (p.arrays.internal_energy_predicted[j] - p.arrays.internal_energy_predicted[i]) * normalised
    sums.drho += same * (p.arrays.density[j] - p.arrays.density[i]) * normalised
    sums.dv += normalised.outer_product(p.arrays.velocity_predicted[j] - p.arrays.velocity_predicted[i])
    return sums


@ti.func
def moment_batch(sums, i, x_image, support, found: ti.template(), n_found, before, p: ti.template()):
    """A batch's terms of the moment_sums."""
    for k in range(n_found):
        j = found[k]
        sums = moment_pair(sums, i, j, x_image - p.arrays.position[j], support, p)
    return sums


@ti.func
def gather(
    i, batch: ti.template(), sums, use_list: ti.template(), list_capacity, grid: ti.template(), p: ti.template()
):
    """sums folded by batch over the neighbours of i within its support, i itself left out:
    from the density pass's list where it holds them all, else from the grid."""
    x = p.arrays.position[i]
    support = p.gamma * p.arrays.smoothing_length[i]
    listed = False
    if ti.static(use_list):
        listed = p.arrays.neighbour_count[i] <= list_capacity
    if listed:
        start = i * list_capacity
        count = p.arrays.neighbour_count[i]
        sums, _ = scan_list(i, x, support, p.arrays.neighbour_list, start, count, grid, False, batch, sums, p)
    else:
        sums, _, _ = search_grid(i, x, support, grid, False, batch, sums, p)
    return sums


@ti.kernel
def normalising_sums(
    kind: ti.template(),
    use_list: ti.template(),
    arrays: SPHArrays,
    state: RemixArrays,
    tables: GridTables,
    periodic_box: ti.math.vec3,
    list_capacity: ti.i32,
    gamma: float,
    norm: float,
    alpha2: float,
):
    """m0 and grad m0 of every particle, from the density in arrays.density (the evolved one),
    and the partner pairs of the moments' pass (append_partners: partner_pairs, pair_total
    and incoming_count zero on entry)."""
    grid = ti.static(Grid(tables, periodic_box))
    p = ti.static(RemixPass(kind, arrays, state, gamma, norm, alpha2))
    for i in arrays.position:
        support = gamma * arrays.smoothing_length[i]
        w_self = kernel_w_dw(kind, 0.0, norm, alpha2)[0] / support**3
        sums = ti.Vector([arrays.mass[i] / arrays.density[i] * w_self, 0.0, 0.0, 0.0])
        sums = gather(i, normalising_batch, sums, use_list, list_capacity, grid, p)
        state.scalars[i, M0] = sums[0]
        state.vectors[i, GRAD_M0] = ti.math.vec3(sums[1], sums[2], sums[3])


@ti.kernel
def kernel_state(
    kind: ti.template(),
    use_list: ti.template(),
    sums_type: ti.template(),
    arrays: SPHArrays,
    state: RemixArrays,
    tables: GridTables,
    periodic_box: ti.math.vec3,
    list_capacity: ti.i32,
    gamma: float,
    norm: float,
    alpha2: float,
    h_max: float,
):
    """The moments and gradients of every particle over its own neighbours and its listed
    partners (normalising_sums and partners.list_partners first; sums_type: the
    moment_sums of the runtime's reals), and from them
    A, B, grad A, grad B, the vacuum switch and the h_max flag; Omega set to 1 (REMIX
    has no grad-h factor of the standard kind)."""
    grid = ti.static(Grid(tables, periodic_box))
    p = ti.static(RemixPass(kind, arrays, state, gamma, norm, alpha2))
    for i in arrays.position:
        h = arrays.smoothing_length[i]
        support = gamma * h
        self_term = arrays.mass[i] / arrays.density[i] * kernel_w_dw(kind, 0.0, norm, alpha2)[0] / support**3
        sums = sums_type(m0_bar=self_term, dh_m0=-1.5 * self_term / h)
        sums = gather(i, moment_batch, sums, use_list, list_capacity, grid, p)
        x = arrays.position[i]
        start = arrays.incoming_offset[i]
        for k in range(start, start + arrays.incoming_count[i]):  # the j whose support alone holds i
            j = arrays.incoming[k]
            sums = moment_pair(sums, i, j, minimum_image(x - arrays.position[j], periodic_box), support, p)
        grad_h = sums.dh
        # the grad-h parts of the moments' gradients, then d/dx_a of x_ij and x_ij x_ij
        d_m0 = sums.grad_m0_bar + sums.dh_m0 * grad_h
        d_m1 = sums.grad_m1_bar + grad_h.outer_product(sums.dh_m1)
        d_m2 = sums.grad_m2_bar + grad_h.outer_product(sums.dh_m2)
        m1 = sums.m1_bar
        for a in ti.static(range(3)):
            d_m1[a, a] += sums.m0_bar
            for k in ti.static(range(6)):
                if ti.static(a == PAIRS[k][0]):
                    d_m2[a, k] += m1[PAIRS[k][1]]
                if ti.static(a == PAIRS[k][1]):
                    d_m2[a, k] += m1[PAIRS[k][0]]
        scale = h * h  # invert the dimensionless m2 / h^2, as SWIFT does
        m2_inverse = (full_matrix(sums.m2_bar) / scale).inverse() / scale
        m2_inverse_m1 = m2_inverse @ m1
        a_i = 1.0 / (sums.m0_bar - m2_inverse_m1.dot(m1))
        b_i = -m2_inverse_m1
        grad_a = ti.math.vec3(0.0)
        grad_b = ti.math.mat3(0.0)
        for a in ti.static(range(3)):
            d_m2_a = full_matrix(ti.Vector([d_m2[a, k] for k in ti.static(range(6))]))
            sandwich = m2_inverse @ (d_m2_a @ m2_inverse_m1)  # (M2^-1 dM2/dx_a M2^-1) m1
            d_m1_a = ti.math.vec3(d_m1[a, 0], d_m1[a, 1], d_m1[a, 2])
            grad_a[a] = -a_i * a_i * (d_m0[a] - 2.0 * m2_inverse_m1.dot(d_m1_a) + sandwich.dot(m1))
            row = -(m2_inverse @ d_m1_a) + sandwich
            for b in ti.static(range(3)):
                grad_b[a, b] = row[b]
        reach = h * b_i.norm()
        switch = 1.0
        if reach > VACUUM_OFFSET:
            switch = ti.exp(-((reach - VACUUM_OFFSET) ** 2) / (2.0 * VACUUM_WIDTH**2))
        capped = h > AT_H_MAX * h_max
        if capped:
            a_i = 1.0
            b_i = ti.math.vec3(0.0)
            grad_a = ti.math.vec3(0.0)
            grad_b = ti.math.mat3(0.0)
            switch = 1.0
        state.scalars[i, A] = a_i
        state.scalars[i, VACUUM] = switch
        state.scalars[i, AT_H_MAX_FLAG] = ti.select(capped, 1.0, 0.0)
        state.vectors[i, B] = b_i
        state.vectors[i, GRAD_A] = grad_a
        state.vectors[i, GRAD_H] = grad_h
        state.vectors[i, GRAD_U] = sums.du
        state.vectors[i, GRAD_RHO] = sums.drho
        state.matrices[i, GRAD_B] = grad_b
        state.matrices[i, GRAD_V] = sums.dv
        arrays.grad_h_term[i] = 1.0


@ti.kernel
def remix_balsara(arrays: SPHArrays, state: RemixArrays):
    """The Balsara switch of every particle from its normalised-kernel velocity gradient
    (0 where div v = 0), into arrays.balsara."""
    for i in arrays.position:
        gradient = state.matrices[i, GRAD_V]
        div = gradient[0, 0] + gradient[1, 1] + gradient[2, 2]
        curl = ti.math.vec3(
            gradient[1, 2] - gradient[2, 1], gradient[2, 0] - gradient[0, 2], gradient[0, 1] - gradient[1, 0]
        )
        denominator = ti.abs(div) + curl.norm() + 1e-4 * arrays.sound_speed[i] / arrays.smoothing_length[i]
        arrays.balsara[i] = ti.select(div == 0.0, 0.0, ti.abs(div) / denominator)


@ti.func
def slope_limiters(a_i, a_j):
    """The slope limiters phi_i, phi_j of a pair from its two slopes (their eq. 37, without
    the close-pair factor)."""
    phi = ti.math.vec2(1.0, 1.0)  # both zero
    if a_i == 0.0 and a_j == 0.0:
        pass
    elif a_i == 0.0 or a_j == 0.0 or a_i == -a_j:
        phi = ti.math.vec2(0.0, 0.0)
    else:
        ratio_i = a_i / a_j
        ratio_j = a_j / a_i
        phi = ti.math.vec2(
            ti.math.clamp(4.0 * ratio_i / (1.0 + ratio_i) ** 2, 0.0, 1.0),
            ti.math.clamp(4.0 * ratio_j / (1.0 + ratio_j) ** 2, 0.0, 1.0),
        )
    return phi


@ti.func
def reproducing_gradient(a_i, b_i, grad_a_i, grad_b_i, dx, w_bar, grad_w_bar):
    """grad_i W~_ij = grad_i [A_i (1 + B_i . x_ij) Wbar_ij] (dx = x_ij)."""
    bx = 1.0 + b_i.dot(dx)
    return a_i * bx * grad_w_bar + grad_a_i * (bx * w_bar) + a_i * (b_i + grad_b_i @ dx) * w_bar


@ti.func
def pair_terms(i, j, dx, support_i, p: ti.template()):
    """Acceleration, du/dt, signal speed and (d rho/dt, 0) that j, at separation dx = x_i -
    x_j (nearest image, 0 < r, inside either support), contributes to i: the reference's
    reproducing_gradients and forces for one pair.  p: the ForcePass (p.remix_state:
    the RemixArrays)."""
    r = dx.norm()
    unit = dx / r
    h_i = p.arrays.smoothing_length[i]
    h_j = p.arrays.smoothing_length[j]
    own = kernel_at(p.kind, r, support_i, p.norm, p.alpha2)
    other = kernel_at(p.kind, r, p.gamma * h_j, p.norm, p.alpha2)
    w_bar = 0.5 * (own[0] + other[0])
    dw_bar = 0.5 * (own[1] + other[1]) * unit
    dw_dh_i = -(3.0 * own[0] + r * own[1]) / h_i
    dw_dh_j = -(3.0 * other[0] + r * other[1]) / h_j
    plain = p.remix_state.scalars[i, AT_H_MAX_FLAG] != 0.0 or p.remix_state.scalars[j, AT_H_MAX_FLAG] != 0.0
    g_i = own[1] * unit
    g_j = -other[1] * unit
    if not plain:
        dh_i = p.remix_state.vectors[i, GRAD_H]
        dh_j = p.remix_state.vectors[j, GRAD_H]
        reproduced_i = reproducing_gradient(
            p.remix_state.scalars[i, A],
            p.remix_state.vectors[i, B],
            p.remix_state.vectors[i, GRAD_A],
            p.remix_state.matrices[i, GRAD_B],
            dx,
            w_bar,
            dw_bar + 0.5 * dw_dh_i * dh_i,
        )
        reproduced_j = reproducing_gradient(
            p.remix_state.scalars[j, A],
            p.remix_state.vectors[j, B],
            p.remix_state.vectors[j, GRAD_A],
            p.remix_state.matrices[j, GRAD_B],
            -dx,
            w_bar,
            -dw_bar + 0.5 * dw_dh_j * dh_j,
        )
        vacuum_i = p.remix_state.scalars[i, VACUUM]
        vacuum_j = p.remix_state.scalars[j, VACUUM]
        g_i = vacuum_i * reproduced_i + (1.0 - vacuum_i) * (g_i + dw_dh_i * dh_i)
        g_j = vacuum_j * reproduced_j + (1.0 - vacuum_j) * (g_j + dw_dh_j * dh_j)
    g_mean = 0.5 * (g_i - g_j)

    # viscosity, with the velocities reconstructed to the pair's midpoint
    rho_i = p.arrays.density[i]
    rho_j = p.arrays.density[j]
    c_i = p.arrays.sound_speed[i]
    c_j = p.arrays.sound_speed[j]
    switch_i = p.arrays.balsara[i]
    switch_j = p.arrays.balsara[j]
    v_i = p.arrays.velocity_predicted[i]
    v_j = p.arrays.velocity_predicted[j]
    eta_pair = ti.min(r / h_i, r / h_j)
    close = 1.0
    if eta_pair < p.eta_crit:
        close = ti.exp(-((eta_pair - p.eta_crit) ** 2) / SLOPE_LIMITER_WIDTH)
    v_tilde = ti.math.vec3(0.0)  # as SWIFT: no viscosity where either particle is at h_max
    if not plain:
        dv_i = p.remix_state.matrices[i, GRAD_V]
        dv_j = p.remix_state.matrices[j, GRAD_V]
        phi = slope_limiters(dx.dot(dv_i @ dx), dx.dot(dv_j @ dx))
        weight_i = (1.0 - switch_i) * phi[0] * close
        weight_j = (1.0 - switch_j) * phi[1] * close
        v_tilde = (v_i - 0.5 * weight_i * (dv_i.transpose() @ dx)) - (v_j + 0.5 * weight_j * (dv_j.transpose() @ dx))
    approach = v_tilde.dot(dx)
    r2 = r * r
    mu_i = ti.min(0.0, approach / h_i / (r2 / (h_i * h_i) + VISCOSITY_EPSILON**2))
    mu_j = ti.min(0.0, approach / h_j / (r2 / (h_j * h_j) + VISCOSITY_EPSILON**2))
    q_i = (
        (VISCOSITY_A + VISCOSITY_B * switch_i)
        * 0.5
        * rho_i
        * (-VISCOSITY_ALPHA * c_i * mu_i + VISCOSITY_BETA * mu_i**2)
    )
    q_j = (
        (VISCOSITY_A + VISCOSITY_B * switch_j)
        * 0.5
        * rho_j
        * (-VISCOSITY_ALPHA * c_j * mu_j + VISCOSITY_BETA * mu_j**2)
    )
    v_sig = c_i + c_j - 2.0 * VISCOSITY_BETA / VISCOSITY_ALPHA * ti.min(mu_i, mu_j)

    density_product = rho_i * rho_j
    m_j = p.arrays.mass[j]
    p_i = p.arrays.pressure[i] / density_product
    p_j = p.arrays.pressure[j] / density_product
    acc = -m_j * (p_i + p_j + (q_i + q_j) / density_product) * g_mean
    v_dot_g = (v_i - v_j).dot(g_mean)
    du_dt = m_j * (p_i + q_i / density_product) * v_dot_g
    drho_dt = m_j * (rho_i / rho_j) * v_dot_g

    # the normalising term, and diffusion within one material (none at h_max)
    if not plain:
        mean_rho = 0.5 * (rho_i + rho_j)
        g_norm = g_mean.norm()
        speed = (v_i - v_j).norm()
        drho_dt += (
            NORMALISING_ALPHA
            * m_j
            * speed
            * p.remix_state.scalars[i, VACUUM]
            * (p.remix_state.scalars[i, M0] - 1.0)
            * rho_i
            * g_norm
            / mean_rho
        )
        if p.arrays.material_id[i] == p.arrays.material_id[j]:
            rate = m_j * v_tilde.norm() * g_norm / mean_rho
            mean_switch = 0.5 * (switch_i + switch_j)
            u_i = p.arrays.internal_energy_predicted[i]
            u_j = p.arrays.internal_energy_predicted[j]
            du_dt -= (
                (DIFFUSION_U[0] + DIFFUSION_U[1] * mean_switch)
                * rate
                * reconstructed_jump(
                    u_i, u_j, p.remix_state.vectors[i, GRAD_U].dot(dx), p.remix_state.vectors[j, GRAD_U].dot(dx), close
                )
            )
            drho_dt -= (
                (DIFFUSION_RHO[0] + DIFFUSION_RHO[1] * mean_switch)
                * rate
                * (rho_i / rho_j)
                * reconstructed_jump(
                    rho_i,
                    rho_j,
                    p.remix_state.vectors[i, GRAD_RHO].dot(dx),
                    p.remix_state.vectors[j, GRAD_RHO].dot(dx),
                    close,
                )
            )
    return acc, du_dt, v_sig, ti.math.vec2(drho_dt, 0.0)


@ti.func
def reconstructed_jump(value_i, value_j, slope_i, slope_j, close):
    """value~_i - value~_j: each side's value reconstructed linearly to the pair's midpoint
    (slope = grad value . x_ij), slope-limited."""
    phi = slope_limiters(slope_i, slope_j)
    return (value_i - 0.5 * phi[0] * close * slope_i) - (value_j + 0.5 * phi[1] * close * slope_j)
