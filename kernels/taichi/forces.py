"""SPH forces: pressure gradient with grad-h terms, Monaghan viscosity, du/dt, signal speed.

For the pair (i, j), with A_i = P_i / (Omega_i rho_i^2) and the kernel gradients taken
with each particle's own h,

    dv_i/dt = -sum_j m_j [A_i grad W(h_i) + A_j grad W(h_j) + Pi_ij (grad W(h_i) + grad W(h_j))/2]
    du_i/dt =  sum_j m_j [A_i v_ij . grad W(h_i) + Pi_ij v_ij . (grad W(h_i) + grad W(h_j))/4]

(Springel & Hernquist 2002; Monaghan 1997).  Every pair term is antisymmetric in i, j, so
momentum is conserved to rounding and the total energy E_kin + E_int is conserved by the
continuous equations.  Pi_ij = (-alpha c_ij mu_ij + beta mu_ij^2) / rho_ij for approaching
pairs, times the mean Balsara factor (Balsara 1995), which switches viscosity off in shear.
"""


import taichi as ti

from .density import kernel_w_dw
from .grid import box_cell_count, cell_particles, search_box


@ti.kernel
def balsara_factor(
    enabled: ti.template(),
    divergence: ti.types.ndarray(ndim=1),
    curl: ti.types.ndarray(ndim=1),
    sound_speed: ti.types.ndarray(ndim=1),
    smoothing_length: ti.types.ndarray(ndim=1),
    factor: ti.types.ndarray(ndim=1),
):
    for i in factor:
        if ti.static(enabled):
            div = ti.abs(divergence[i])
            denominator = div + curl[i] + 1e-4 * sound_speed[i] / smoothing_length[i]
            factor[i] = ti.select(denominator > 0.0, div / denominator, 0.0)
        else:
            factor[i] = 1.0


@ti.kernel
def sph_forces(
    kind: ti.template(),
    position: ti.types.ndarray(dtype=ti.math.vec3, ndim=1),
    velocity: ti.types.ndarray(dtype=ti.math.vec3, ndim=1),
    mass: ti.types.ndarray(ndim=1),
    smoothing_length: ti.types.ndarray(ndim=1),
    density: ti.types.ndarray(ndim=1),
    pressure: ti.types.ndarray(ndim=1),
    sound_speed: ti.types.ndarray(ndim=1),
    grad_h_term: ti.types.ndarray(ndim=1),
    balsara: ti.types.ndarray(ndim=1),
    reach: ti.types.ndarray(ndim=1),
    acceleration: ti.types.ndarray(dtype=ti.math.vec3, ndim=1),
    internal_energy_rate: ti.types.ndarray(ndim=1),
    signal_speed: ti.types.ndarray(ndim=1),
    candidate_count: ti.types.ndarray(dtype=ti.i32, ndim=1),
    table_key: ti.types.ndarray(dtype=ti.u64, ndim=1),
    table_range: ti.types.ndarray(dtype=ti.math.ivec2, ndim=1),
    levels: ti.types.ndarray(dtype=ti.i32, ndim=1),
    grid_meta: ti.types.ndarray(dtype=ti.f64, ndim=1),
    gamma: float,
    norm: float,
    alpha2: float,
    viscosity_alpha: float,
    viscosity_beta: float,
):
    for i in position:
        x = position[i]
        v = velocity[i]
        h_i = smoothing_length[i]
        support_i = gamma * h_i
        rho_i = density[i]
        c_i = sound_speed[i]
        a_i = pressure[i] / (grad_h_term[i] * rho_i * rho_i)
        radius = reach[i]
        acc = ti.math.vec3(0.0)
        du = 0.0
        v_sig = 2.0 * c_i
        candidates = 0
        box = search_box(x, radius, grid_meta, levels)
        for c in range(box_cell_count(box)):
            cell = cell_particles(box, c, table_key, table_range, levels)
            for j in range(cell[0], cell[1]):
                dx = x - position[j]
                r2 = dx.dot(dx)
                candidates += 1
                h_j = smoothing_length[j]
                support_j = gamma * h_j
                if j != i and r2 > 0.0 and (r2 < support_i * support_i or r2 < support_j * support_j):
                    r = ti.sqrt(r2)
                    dw_i = kernel_w_dw(kind, r / support_i, norm, alpha2)[1] / support_i**4
                    dw_j = kernel_w_dw(kind, r / support_j, norm, alpha2)[1] / support_j**4
                    unit = dx / r
                    rho_j = density[j]
                    a_j = pressure[j] / (grad_h_term[j] * rho_j * rho_j)
                    w = (v - velocity[j]).dot(unit)  # < 0 when approaching
                    m_j = mass[j]
                    acc -= m_j * (a_i * dw_i + a_j * dw_j) * unit
                    du += m_j * a_i * w * dw_i
                    c_j = sound_speed[j]
                    if w < 0.0:
                        h_ij = 0.5 * (h_i + h_j)
                        mu = h_ij * w * r / (r2 + 0.01 * h_ij * h_ij)
                        visc = (-viscosity_alpha * 0.5 * (c_i + c_j) * mu + viscosity_beta * mu * mu) / (0.5 * (rho_i + rho_j))
                        visc *= 0.5 * (balsara[i] + balsara[j])
                        mean_dw = 0.5 * (dw_i + dw_j)
                        acc -= m_j * visc * mean_dw * unit
                        du += 0.5 * m_j * visc * w * mean_dw
                    v_sig = ti.max(v_sig, c_i + c_j - 3.0 * ti.min(w, 0.0))
        acceleration[i] = acc
        internal_energy_rate[i] = du
        signal_speed[i] = v_sig
        candidate_count[i] = candidates
