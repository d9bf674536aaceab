"""The SPH pair physics of the Warp backend: the smoothing kernels' w(q) and dw/dq and the
pressure and viscosity terms of a pair, as Warp functions for one precision (and kernel).
The loop that finds the neighbours is in neighbours.py; density.py and forces.py put the
two together.
"""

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
def pair_force_terms(real, kind: int):
    """pair_terms(i, j, dx, support_i, arrays..., parameters...) -> (acceleration, du/dt,
    signal speed) that j, at separation dx = x_i - x_j, contributes to i (the equations of
    kernels/taichi/forces.py)."""
    vec = wp.types.vector(3, real)
    w_dw = smoothing_kernel(real, kind)

    @wp.func
    def pair_terms(
        i: int, j: int, dx: vec, support_i: real, position: wp.array(dtype=vec), velocity: wp.array(dtype=vec),
        mass: wp.array(dtype=real), smoothing_length: wp.array(dtype=real), density: wp.array(dtype=real),
        pressure: wp.array(dtype=real), sound_speed: wp.array(dtype=real), grad_h_term: wp.array(dtype=real),
        balsara: wp.array(dtype=real), gamma: real, norm: real, alpha2: real, viscosity_alpha: real, viscosity_beta: real,
    ):  # fmt: skip
        r2 = wp.dot(dx, dx)
        r = wp.sqrt(r2)
        h_i = smoothing_length[i]
        h_j = smoothing_length[j]
        support_j = gamma * h_j
        w_i, dw_i = w_dw(r / support_i, norm, alpha2)
        w_j, dw_j = w_dw(r / support_j, norm, alpha2)
        dw_i = dw_i / (support_i * support_i * support_i * support_i)
        dw_j = dw_j / (support_j * support_j * support_j * support_j)
        unit = dx / r
        rho_i = density[i]
        rho_j = density[j]
        a_i = pressure[i] / (grad_h_term[i] * rho_i * rho_i)
        a_j = pressure[j] / (grad_h_term[j] * rho_j * rho_j)
        w = wp.dot(velocity[i] - velocity[j], unit)
        m_j = mass[j]
        c_i = sound_speed[i]
        c_j = sound_speed[j]
        acc = -m_j * (a_i * dw_i + a_j * dw_j) * unit
        du = m_j * a_i * w * dw_i
        if w < real(0.0):
            h_ij = real(0.5) * (h_i + h_j)
            mu = h_ij * w * r / (r2 + real(0.01) * h_ij * h_ij)
            visc = (-viscosity_alpha * real(0.5) * (c_i + c_j) * mu + viscosity_beta * mu * mu) / (
                real(0.5) * (rho_i + rho_j)
            )
            visc *= real(0.5) * (balsara[i] + balsara[j])
            mean_dw = real(0.5) * (dw_i + dw_j)
            acc -= m_j * visc * mean_dw * unit
            du += real(0.5) * m_j * visc * w * mean_dw
        return acc, du, c_i + c_j - real(3.0) * wp.min(w, real(0.0))

    return pair_terms
