"""REMIX SPH (kernels/remix.py) for the reference backend: brute-force numpy over row chunks
of the pair matrix, float64."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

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


@dataclass
class KernelState:
    """Per particle: what the force pass needs from the density and gradient passes."""

    m0: np.ndarray  # (n,) sum_j V_j W_ij(h_i), the self term included
    A: np.ndarray  # (n,)
    B: np.ndarray  # (n, 3)
    grad_A: np.ndarray  # (n, 3)
    grad_B: np.ndarray  # (n, 3, 3): [a, b] = d B_b / d x_a
    vacuum: np.ndarray  # (n,) the vacuum switch S
    dh: np.ndarray  # (n, 3) grad h
    dv: np.ndarray  # (n, 3, 3): [a, b] = d v_b / d x_a
    du: np.ndarray  # (n, 3) grad u (from particles of one's own material)
    drho: np.ndarray  # (n, 3) grad rho (likewise)
    at_h_max: np.ndarray  # (n,) bool


def _kernel(kernel, r, support):
    """W and dW/dr of the kernel of support H = support at separations r (arrays that broadcast)."""
    q = r / support
    return kernel.w(q) / support**3, kernel.dw_dq(q) / support**4


def kernel_state(pairs, kernel, gamma: float, state: dict, h_max: float) -> KernelState:
    """The density pass's m0 and grad m0 (the j within i's support) and the gradient
    pass's moments, reproducing kernel and gradients (the j within either support, as
    SWIFT's gradient loop takes them).  pairs() yields (rows, dx, r) for row chunks (dx = x_i - x_j,
    nearest image); state: the arrays (float64) position, velocity_predicted,
    internal_energy_predicted, density (the evolved one), mass, smoothing_length,
    material_id."""
    h, m, rho = state["smoothing_length"], state["mass"], state["density"]
    u, v, material = state["internal_energy_predicted"], state["velocity_predicted"], state["material_id"]
    n = len(m)
    volume = m / rho
    support = gamma * h
    w_self = kernel.w(np.zeros(1))[0] / support**3

    m0 = volume * w_self
    grad_m0 = np.zeros((n, 3))
    m0_bar = volume * w_self
    m1_bar = np.zeros((n, 3))
    m2_bar = np.zeros((n, 6))
    grad_m0_bar = np.zeros((n, 3))
    grad_m1_bar = np.zeros((n, 3, 3))  # [a, b]: d/dx_a of m1_b
    grad_m2_bar = np.zeros((n, 3, 6))
    dh_term_m0 = -1.5 * volume * w_self / h  # the self term of sum_j V_j dWbar/dh_i
    dh_term_m1 = np.zeros((n, 3))
    dh_term_m2 = np.zeros((n, 6))
    dh, dv, du, drho = np.zeros((n, 3)), np.zeros((n, 3, 3)), np.zeros((n, 3)), np.zeros((n, 3))
    for rows, dx, r in pairs():  # a row chunk holds every j of its rows
        near = (r > 0) & (r < support[rows, None])
        w_i, dw_i = _kernel(kernel, r, support[rows, None])
        w_j, dw_j = _kernel(kernel, r, support[None, :])
        unit = np.where(near[..., None], dx / np.where(r > 0, r, 1.0)[..., None], 0.0)
        # the density pass's extras (own kernel), which the normalised kernel below needs
        m0[rows] += np.where(near, w_i, 0.0) @ volume
        grad_m0[rows] = np.einsum("ij,ijk->ik", np.where(near, dw_i, 0.0) * volume[None, :], unit)
        # the gradient pass: every j within either support (the mean kernel is not zero where j's
        # alone reaches i; the terms of i's own kernel are)
        either = (r > 0) & ((r < support[rows, None]) | (r < support[None, :]))
        vj = np.where(either, volume[None, :], 0.0)
        w_bar = 0.5 * (w_i + w_j) * vj
        unit_either = np.where(either[..., None], dx / np.where(r > 0, r, 1.0)[..., None], 0.0)
        dw_bar = 0.5 * (dw_i + dw_j)[..., None] * unit_either * vj[..., None]  # V_j grad_i Wbar
        dw_dh = 0.5 * (-(3.0 * w_i + r * dw_i) / h[rows, None]) * vj  # V_j dWbar/dh_i (W_j has no h_i)
        xx = np.stack([dx[..., a] * dx[..., b] for a, b in PAIRS], axis=-1)
        m0_bar[rows] += w_bar.sum(axis=1)
        m1_bar[rows] += np.einsum("ij,ijk->ik", w_bar, dx)
        m2_bar[rows] += np.einsum("ij,ijk->ik", w_bar, xx)
        grad_m0_bar[rows] = dw_bar.sum(axis=1)
        grad_m1_bar[rows] = np.einsum("ija,ijb->iab", dw_bar, dx)
        grad_m2_bar[rows] = np.einsum("ija,ijk->iak", dw_bar, xx)
        dh_term_m0[rows] += dw_dh.sum(axis=1)
        dh_term_m1[rows] = np.einsum("ij,ijk->ik", dw_dh, dx)
        dh_term_m2[rows] = np.einsum("ij,ijk->ik", dw_dh, xx)
        # gradients with the normalised kernel W_ij / m0_i: grad_i of it, times V_j
        normalised = (
            (dw_i / m0[rows, None])[..., None] * unit - (w_i / m0[rows, None] ** 2)[..., None] * grad_m0[rows, None, :]
        ) * vj[..., None]
        same = material[rows, None] == material[None, :]
        dh[rows] = np.einsum("ij,ija->ia", h[None, :] - h[rows, None], normalised)
        du[rows] = np.einsum("ij,ija->ia", np.where(same, u[None, :] - u[rows, None], 0.0), normalised)
        drho[rows] = np.einsum("ij,ija->ia", np.where(same, rho[None, :] - rho[rows, None], 0.0), normalised)
        dv[rows] = np.einsum("ijb,ija->iab", v[None, :, :] - v[rows, None, :], normalised)

    # the grad-h parts of the moments' gradients, through grad h (the second term of their eq. 29)
    grad_m0_bar += dh_term_m0[:, None] * dh
    grad_m1_bar += dh[:, :, None] * dh_term_m1[:, None, :]
    grad_m2_bar += dh[:, :, None] * dh_term_m2[:, None, :]
    # d/dx_a of x_ij x_ij and x_ij (their eqs. B.11, B.12): the moments' own terms
    for a in range(3):
        grad_m1_bar[:, a, a] += m0_bar
        for k, (b, c) in enumerate(PAIRS):
            grad_m2_bar[:, a, k] += (m1_bar[:, c] if a == b else 0.0) + (m1_bar[:, b] if a == c else 0.0)

    m2 = _full(m2_bar)
    scale = h[:, None, None] ** 2  # invert the dimensionless m2 / h^2, as SWIFT does
    m2_inverse = np.linalg.inv(m2 / scale) / scale
    m2_inverse_m1 = np.einsum("iab,ib->ia", m2_inverse, m1_bar)
    A = 1.0 / (m0_bar - np.einsum("ia,ia->i", m2_inverse_m1, m1_bar))
    B = -m2_inverse_m1
    grad_m2 = np.stack([_full(grad_m2_bar[:, a]) for a in range(3)], axis=1)  # (n, 3, 3, 3)
    # (M2^-1 dM2/dx_a M2^-1) m1
    sandwich_m1 = np.einsum("ibc,iacd,ide,ie->iab", m2_inverse, grad_m2, m2_inverse, m1_bar)
    grad_A = -(A**2)[:, None] * (
        grad_m0_bar
        - 2.0 * np.einsum("ib,iab->ia", m2_inverse_m1, grad_m1_bar)
        + np.einsum("iab,ib->ia", sandwich_m1, m1_bar)
    )
    grad_B = -np.einsum("ibc,iac->iab", m2_inverse, grad_m1_bar) + sandwich_m1
    reach = h * np.linalg.norm(B, axis=1)
    vacuum = np.where(reach > VACUUM_OFFSET, np.exp(-((reach - VACUUM_OFFSET) ** 2) / (2.0 * VACUUM_WIDTH**2)), 1.0)
    at_h_max = h > AT_H_MAX * h_max
    A = np.where(at_h_max, 1.0, A)
    for array in (B, grad_A, grad_B):
        array[at_h_max] = 0.0
    vacuum = np.where(at_h_max, 1.0, vacuum)
    return KernelState(m0, A, B, grad_A, grad_B, vacuum, dh, dv, du, drho, at_h_max)


def _full(packed):
    """(..., 6) symmetric components -> (..., 3, 3)."""
    out = np.empty((*packed.shape[:-1], 3, 3))
    for k, (a, b) in enumerate(PAIRS):
        out[..., a, b] = packed[..., k]
        out[..., b, a] = packed[..., k]
    return out


def reproducing_gradients(kernel, gamma: float, h, k: KernelState, rows, dx, r):
    """For the rows' pairs (dx = x_i - x_j, r = |dx|): which are pairs (within either
    support, r > 0), G_ij = grad_i W~_ij and G_ji = grad_j W~_ji
    (their eq. 28 with the vacuum switch's blend, eq. 32; the standard kernel gradient where
    either particle is at h_max), and that h_max mask."""
    support = gamma * h
    pair = (r > 0) & ((r < support[rows, None]) | (r < support[None, :]))
    safe_r = np.where(r > 0, r, 1.0)
    unit = np.where(pair[..., None], dx / safe_r[..., None], 0.0)
    w_i, dw_i = _kernel(kernel, r, support[rows, None])
    w_j, dw_j = _kernel(kernel, r, support[None, :])
    w_bar = 0.5 * (w_i + w_j)
    dw_bar = 0.5 * (dw_i + dw_j)[..., None] * unit
    dw_dh_i = (-(3.0 * w_i + r * dw_i) / h[rows, None])[..., None]
    dw_dh_j = (-(3.0 * w_j + r * dw_j) / h[None, :])[..., None]
    grad_i = dw_bar + 0.5 * dw_dh_i * k.dh[rows, None, :]  # grad_i Wbar, its h_i part through grad h
    grad_j = -dw_bar + 0.5 * dw_dh_j * k.dh[None, :, :]
    a_i, a_j = k.A[rows, None], k.A[None, :]
    b_i, b_j = k.B[rows, None, :], k.B[None, :, :]
    bx_i = np.einsum("ib,ijb->ij", k.B[rows], dx)  # B_i . x_ij
    bx_j = -np.einsum("jb,ijb->ij", k.B, dx)  # B_j . x_ji
    gb_i = np.einsum("iab,ijb->ija", k.grad_B[rows], dx)  # (grad B_i) . x_ij
    gb_j = -np.einsum("jab,ijb->ija", k.grad_B, dx)
    g_i = (
        a_i[..., None] * (1.0 + bx_i)[..., None] * grad_i
        + k.grad_A[rows, None, :] * ((1.0 + bx_i) * w_bar)[..., None]
        + a_i[..., None] * (b_i + gb_i) * w_bar[..., None]
    )
    g_j = (
        a_j[..., None] * (1.0 + bx_j)[..., None] * grad_j
        + k.grad_A[None, :, :] * ((1.0 + bx_j) * w_bar)[..., None]
        + a_j[..., None] * (b_j + gb_j) * w_bar[..., None]
    )
    standard_i = dw_i[..., None] * unit + dw_dh_i * k.dh[rows, None, :]
    standard_j = -dw_j[..., None] * unit + dw_dh_j * k.dh[None, :, :]
    s_i, s_j = k.vacuum[rows, None, None], k.vacuum[None, :, None]
    g_i = s_i * g_i + (1.0 - s_i) * standard_i
    g_j = s_j * g_j + (1.0 - s_j) * standard_j
    plain = (k.at_h_max[rows, None] | k.at_h_max[None, :])[..., None]
    g_i = np.where(plain, dw_i[..., None] * unit, g_i)
    g_j = np.where(plain, -dw_j[..., None] * unit, g_j)
    return pair, g_i, g_j, plain[..., 0]


def balsara(k: KernelState, sound_speed, h):
    """|div v| / (|div v| + |curl v| + 1e-4 c / h) from the normalised-kernel velocity gradient (0 where div v = 0)."""
    div = np.einsum("iaa->i", k.dv)
    curl = np.stack([k.dv[:, 1, 2] - k.dv[:, 2, 1], k.dv[:, 2, 0] - k.dv[:, 0, 2], k.dv[:, 0, 1] - k.dv[:, 1, 0]], 1)
    denominator = np.abs(div) + np.linalg.norm(curl, axis=1) + 1e-4 * sound_speed / h
    return np.where(div == 0.0, 0.0, np.abs(div) / denominator)


def _limiter(a_i, a_j):
    """The slope limiters phi_i, phi_j of a pair from A_i and A_j (their eq. 37, without the close-pair factor)."""
    both_zero = (a_i == 0.0) & (a_j == 0.0)
    one_zero = ((a_i == 0.0) ^ (a_j == 0.0)) | (a_i == -a_j)
    with np.errstate(divide="ignore", invalid="ignore"):
        ratio_i = a_i / a_j
        ratio_j = a_j / a_i
        phi_i = np.clip(4.0 * ratio_i / (1.0 + ratio_i) ** 2, 0.0, 1.0)
        phi_j = np.clip(4.0 * ratio_j / (1.0 + ratio_j) ** 2, 0.0, 1.0)
    phi_i = np.where(both_zero, 1.0, np.where(one_zero, 0.0, phi_i))
    phi_j = np.where(both_zero, 1.0, np.where(one_zero, 0.0, phi_j))
    return phi_i, phi_j


def forces(pairs, kernel, gamma: float, state: dict, k: KernelState, eta: float):
    """Acceleration, du/dt, d rho/dt and signal speed of every particle (the module's
    docstring).  state: as kernel_state's plus pressure and sound_speed."""
    h, m, rho = state["smoothing_length"], state["mass"], state["density"]
    u, v, material = state["internal_energy_predicted"], state["velocity_predicted"], state["material_id"]
    pressure, c = state["pressure"], state["sound_speed"]
    n = len(m)
    switch = balsara(k, c, h)
    eta_crit = 1.0 / eta
    acceleration, du_dt, drho_dt = np.zeros((n, 3)), np.zeros(n), np.zeros(n)
    signal = 2.0 * c.copy()
    for rows, dx, r in pairs():
        pair, g_i, g_j, plain = reproducing_gradients(kernel, gamma, h, k, rows, dx, r)
        g_mean = np.where(pair[..., None], 0.5 * (g_i - g_j), 0.0)

        # viscosity with velocities reconstructed to the midpoint
        reconstructed = ~plain
        eta_pair = np.minimum(r / h[rows, None], r / h[None, :])
        close = np.where(eta_pair < eta_crit, np.exp(-((eta_pair - eta_crit) ** 2) / SLOPE_LIMITER_WIDTH), 1.0)
        dv_i, dv_j = k.dv[rows], k.dv
        slope_i = np.einsum("iab,ija,ijb->ij", dv_i, dx, dx)
        slope_j = np.einsum("jab,ija,ijb->ij", dv_j, dx, dx)
        phi_i, phi_j = _limiter(slope_i, slope_j)
        half_i = -0.5 * np.einsum("iab,ija->ijb", dv_i, dx)
        half_j = 0.5 * np.einsum("jab,ija->ijb", dv_j, dx)
        weight_i = ((1.0 - switch[rows, None]) * phi_i * close * reconstructed)[..., None]
        weight_j = ((1.0 - switch[None, :]) * phi_j * close * reconstructed)[..., None]
        v_tilde = (v[rows, None, :] + weight_i * half_i) - (v[None, :, :] + weight_j * half_j)
        v_tilde = np.where(plain[..., None], 0.0, v_tilde)  # as SWIFT: no viscosity where either particle is at h_max
        approach = np.einsum("ija,ija->ij", v_tilde, dx)
        r2 = r * r
        mu_i = np.minimum(0.0, approach / h[rows, None] / (r2 / h[rows, None] ** 2 + VISCOSITY_EPSILON**2))
        mu_j = np.minimum(0.0, approach / h[None, :] / (r2 / h[None, :] ** 2 + VISCOSITY_EPSILON**2))
        q_i = (
            (VISCOSITY_A + VISCOSITY_B * switch[rows, None])
            * 0.5
            * rho[rows, None]
            * (-VISCOSITY_ALPHA * c[rows, None] * mu_i + VISCOSITY_BETA * mu_i**2)
        )
        q_j = (
            (VISCOSITY_A + VISCOSITY_B * switch[None, :])
            * 0.5
            * rho[None, :]
            * (-VISCOSITY_ALPHA * c[None, :] * mu_j + VISCOSITY_BETA * mu_j**2)
        )
        v_sig = c[rows, None] + c[None, :] - 2.0 * VISCOSITY_BETA / VISCOSITY_ALPHA * np.minimum(mu_i, mu_j)
        signal[rows] = np.maximum(signal[rows], np.where(pair, v_sig, 0.0).max(axis=1))

        density_product = rho[rows, None] * rho[None, :]
        p_i, p_j = pressure[rows, None] / density_product, pressure[None, :] / density_product
        qi, qj = q_i / density_product, q_j / density_product
        mj = np.where(pair, m[None, :], 0.0)
        acceleration[rows] = -np.einsum("ij,ija->ia", mj * (p_i + p_j + qi + qj), g_mean)
        v_dot_g = np.einsum("ija,ija->ij", v[rows, None, :] - v[None, :, :], g_mean)
        du = mj * (p_i + qi) * v_dot_g
        drho = mj * (rho[rows, None] / rho[None, :]) * v_dot_g

        # the normalising term, and diffusion within one material (none at h_max)
        extra = pair & reconstructed
        mean_rho = 0.5 * (rho[rows, None] + rho[None, :])
        g_norm = np.linalg.norm(g_mean, axis=2)
        speed = np.linalg.norm(v[rows, None, :] - v[None, :, :], axis=2)
        drho += np.where(
            extra,
            NORMALISING_ALPHA
            * mj
            * speed
            * k.vacuum[rows, None]
            * (k.m0[rows, None] - 1.0)
            * rho[rows, None]
            * g_norm
            / mean_rho,
            0.0,
        )
        same = extra & (material[rows, None] == material[None, :])
        mean_switch = 0.5 * (switch[rows, None] + switch[None, :])
        difn_speed = np.linalg.norm(v_tilde, axis=2)
        for quantity, gradient, (a, b), target in (
            (u, k.du, DIFFUSION_U, du),
            (rho, k.drho, DIFFUSION_RHO, drho),
        ):
            slope_i = np.einsum("ia,ija->ij", gradient[rows], dx)
            slope_j = np.einsum("ja,ija->ij", gradient, dx)
            phi_i, phi_j = _limiter(slope_i, slope_j)
            tilde_i = quantity[rows, None] - 0.5 * phi_i * close * slope_i
            tilde_j = quantity[None, :] + 0.5 * phi_j * close * slope_j
            factor = 1.0 if quantity is u else rho[rows, None] / rho[None, :]
            target -= np.where(
                same, (a + b * mean_switch) * mj * factor * difn_speed * (tilde_i - tilde_j) * g_norm / mean_rho, 0.0
            )
        du_dt[rows] = du.sum(axis=1)
        drho_dt[rows] = drho.sum(axis=1)
    return acceleration, du_dt, drho_dt, signal
