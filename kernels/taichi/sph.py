"""The SPH pair physics of the Taichi backend: the smoothing kernels' w(q) and dw/dq, the
density pass's sums over a batch of neighbours, and the pressure and viscosity terms of a
pair.  The loops that find the neighbours are in neighbours.py; density.py and forces.py
put the two together.
"""

import collections

import taichi as ti

from ..smoothing_kernels import CUBIC_SPLINE, WENDLAND_C2
from .types import Ints, PairList, Reals, Vectors

SPHArrays = ti.types.argpack(
    position=Vectors,
    velocity_predicted=Vectors,
    internal_energy_predicted=Reals,
    mass=Reals,
    material_id=Ints,
    smoothing_length=Reals,
    density=Reals,
    pressure=Reals,
    sound_speed=Reals,
    grad_h_term=Reals,
    balsara=Reals,
    velocity_divergence=Reals,
    velocity_curl=Reals,
    neighbour_count=Ints,
    candidate_count=Ints,
    iterations=Ints,
    h_status=Ints,
    searched_support=Reals,
    acceleration_hydro=Vectors,
    internal_energy_rate=Reals,
    signal_speed=Reals,
    incoming_count=Ints,
    incoming_offset=Ints,
    incoming=Ints,
    partner_pairs=PairList,
    pair_total=Ints,
    neighbour_list=Ints,
    alpha_viscosity=Reals,
    velocity_divergence_previous=Reals,
    alpha_conduction=Reals,
    internal_energy_laplacian=Reals,
    alpha_viscosity_neighbour_max=Reals,
    active=Ints,
)
"""The particle and work arrays of the SPH passes, as their kernels take them (named as
the backend's arrays; the neighbour list and the partner lists of kernels/taichi/forces.py
included)."""

DensityPass = collections.namedtuple("DensityPass", "kind store arrays norm alpha2 list_capacity")
"""What the density pass's batches read: the kernel, whether to list the neighbours (up to
list_capacity each), the SPHArrays, the kernel's normalisation (and the Gaussian's alpha^2)."""

ForcePass = collections.namedtuple(
    "ForcePass",
    "kind switch conduction arrays gamma norm alpha2 viscosity_alpha viscosity_beta pair remix remix_state eta_crit",
)
"""What the force pass's pair terms read: the kernel, whether viscosity is switched
(alpha per particle) and whether heat is conducted, the SPHArrays, the kernel's support
factor and normalisation (and the Gaussian's alpha^2), the viscosity's parameters, and the
scheme: its pair function (pair_terms here, or kernels/taichi/remix.py's), whether it is
REMIX, its RemixArrays (None otherwise) and 1 / eta, the slope limiter's close-pair scale."""


@ti.func
def kernel_w_dw(kind: ti.template(), q, norm, alpha2):
    """w(q) and dw/dq of the normalised kernel with support 1 (zero for q >= 1)."""
    w = 0.0
    dw = 0.0
    if q < 1.0:
        if ti.static(kind == WENDLAND_C2):
            t = 1.0 - q
            t3 = t * t * t
            w = norm * t3 * t * (1.0 + 4.0 * q)
            dw = -20.0 * norm * q * t3
        elif ti.static(kind == CUBIC_SPLINE):
            if q < 0.5:
                w = norm * (1.0 - 6.0 * q * q + 6.0 * q * q * q)
                dw = norm * (-12.0 * q + 18.0 * q * q)
            else:
                t = 1.0 - q
                w = 2.0 * norm * t * t * t
                dw = -6.0 * norm * t * t
        else:
            w = norm * ti.exp(-alpha2 * q * q)
            dw = -2.0 * alpha2 * q * w
    return ti.math.vec2(w, dw)


@ti.func
def neighbour_sums(found: ti.template(), n_found, x, v, support, p: ti.template()):
    """density_sums' terms of the first n_found neighbours in found (the buffer of
    grid.NEIGHBOUR_BATCH: branch-free, so that the loop vectorises), as one vector:
    w, q dw/dq, the divergence sum, the rotation sum (3 components)."""
    sums = ti.Vector([0.0] * 6)
    for k in range(n_found):
        j = found[k]
        dx = x - p.arrays.position[j]
        r2 = dx.dot(dx)
        q = ti.sqrt(r2) / support
        wd = kernel_w_dw(p.kind, q, p.norm, p.alpha2)
        m_j = p.arrays.mass[j]
        weight = ti.select(r2 > 0.0, m_j * wd[1] / q, 0.0)  # the particle itself adds no gradient
        dv = v - p.arrays.velocity_predicted[j]
        rotation = weight * dv.cross(dx)
        sums += ti.Vector([m_j * wd[0], m_j * q * wd[1], weight * dv.dot(dx), rotation[0], rotation[1], rotation[2]])
    return sums


@ti.func
def pair_terms(i, j, dx, support_i, p: ti.template()):
    """Acceleration, du/dt and signal speed that j, at separation dx = x_i - x_j (of the
    nearest image), contributes to i; each kernel gradient is zero outside its own support.
    With p.conduction also j's terms of del^2 u_i (from j of i's material) and j's
    alpha_viscosity (a vec2, zero otherwise), for the next update of the switches.
    p: the ForcePass."""
    r2 = dx.dot(dx)
    r = ti.sqrt(r2)
    h_i = p.arrays.smoothing_length[i]
    h_j = p.arrays.smoothing_length[j]
    support_j = p.gamma * h_j
    dw_i = kernel_w_dw(p.kind, r / support_i, p.norm, p.alpha2)[1] / support_i**4
    dw_j = kernel_w_dw(p.kind, r / support_j, p.norm, p.alpha2)[1] / support_j**4
    unit = dx / r
    rho_i = p.arrays.density[i]
    rho_j = p.arrays.density[j]
    a_i = p.arrays.pressure[i] / (p.arrays.grad_h_term[i] * rho_i * rho_i)
    a_j = p.arrays.pressure[j] / (p.arrays.grad_h_term[j] * rho_j * rho_j)
    w = (p.arrays.velocity_predicted[i] - p.arrays.velocity_predicted[j]).dot(unit)  # < 0 when approaching
    m_j = p.arrays.mass[j]
    c_i = p.arrays.sound_speed[i]
    c_j = p.arrays.sound_speed[j]
    acc = -m_j * (a_i * dw_i + a_j * dw_j) * unit
    du = m_j * a_i * w * dw_i
    # Viscosity only for approaching pairs: mu = 0 when w >= 0, so the term needs no branch
    # (the first loop of batch_terms stays branch-free).
    h_ij = 0.5 * (h_i + h_j)
    mu = h_ij * ti.min(w, 0.0) * r / (r2 + 0.01 * h_ij * h_ij)
    visc = (-p.viscosity_alpha * 0.5 * (c_i + c_j) * mu + p.viscosity_beta * mu * mu) / (0.5 * (rho_i + rho_j))
    visc *= 0.5 * (p.arrays.balsara[i] + p.arrays.balsara[j])
    if ti.static(p.switch):  # alpha_ij / alpha_max scales both terms: beta / alpha stays as set
        visc *= 0.5 * (p.arrays.alpha_viscosity[i] + p.arrays.alpha_viscosity[j]) / p.viscosity_alpha
    mean_dw = 0.5 * (dw_i + dw_j)
    acc -= m_j * visc * mean_dw * unit
    du += 0.5 * m_j * visc * w * mean_dw
    switch_terms = ti.math.vec2(0.0)
    if ti.static(p.conduction):
        # between particles of one material only: across an interface the materials differ in u
        # at one pressure, and conduction would carry them out of pressure equilibrium (REMIX)
        same = ti.select(p.arrays.material_id[i] == p.arrays.material_id[j], 1.0, 0.0)
        u_jump = same * (p.arrays.internal_energy_predicted[i] - p.arrays.internal_energy_predicted[j])
        gradient = dw_i / (p.arrays.grad_h_term[i] * rho_i) + dw_j / (p.arrays.grad_h_term[j] * rho_j)
        du += m_j * conduction_coefficient(i, j, w, p) * u_jump * gradient
        switch_terms = ti.math.vec2(2.0 * m_j * u_jump * dw_i / (rho_j * r), p.arrays.alpha_viscosity[j])
    return acc, du, c_i + c_j - 3.0 * ti.min(w, 0.0), switch_terms


@ti.func
def conduction_coefficient(i, j, w, p: ti.template()):
    """alpha_ij v_diff of the conduction term D_ij = alpha_ij v_diff (u_i - u_j)
    (grad W_i / (Omega_i rho_i) + grad W_j / (Omega_j rho_j)) . x_ij / r (SPHENIX): alpha_ij
    weighted by pressure, so that the particle at the higher pressure decides, and
    v_diff = (sqrt(2 |P_i - P_j| / (rho_i + rho_j)) + |v_ij . x_ij| / r) / 2.  Symmetric in i
    and j, so the pair exchanges heat and conserves energy.  Negative pressures (a stiff
    material in tension) weigh nothing."""
    weight_i = ti.max(p.arrays.pressure[i], 0.0)
    weight_j = ti.max(p.arrays.pressure[j], 0.0)
    alpha_i = p.arrays.alpha_conduction[i]
    alpha_j = p.arrays.alpha_conduction[j]
    weight_sum = weight_i + weight_j
    weighted = (weight_i * alpha_i + weight_j * alpha_j) / ti.select(weight_sum > 0.0, weight_sum, 1.0)
    alpha = ti.select(weight_sum > 0.0, weighted, 0.5 * (alpha_i + alpha_j))  # no branch: the batch vectorises
    jump = ti.abs(p.arrays.pressure[i] - p.arrays.pressure[j])
    return alpha * 0.5 * (ti.sqrt(2.0 * jump / (p.arrays.density[i] + p.arrays.density[j])) + ti.abs(w))
