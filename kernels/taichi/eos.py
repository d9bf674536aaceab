"""The equation-of-state stage: pressure and sound speed of every particle from its own
material's row of the packed table (kernels/equation_of_state.py; the reference backend's
numpy is the definition these functions follow).  Floors and clamps are counted with
integer atomics, which give the same totals in any order."""

import taichi as ti

from .. import equation_of_state as eos
from .types import Ints, Reals

Table = ti.types.ndarray(ndim=2)  # (materials, slots), run precision
Layout = ti.types.ndarray(dtype=ti.i32, ndim=2)

EOSParticles = ti.types.argpack(
    density=Reals,
    internal_energy=Reals,
    internal_energy_predicted=Reals,
    material_id=Ints,
    pressure=Reals,
    sound_speed=Reals,
)
"""The particle arrays the stage reads and writes."""

Materials = ti.types.argpack(rows=Ints, kinds=Ints, parameters=Table, layout=Layout, values=Reals)
"""The material table (kernels/equation_of_state.MaterialTable) on the device."""


@ti.func
def ideal_gas(parameters: ti.template(), row, rho, u):
    gamma = parameters[row, eos.GAMMA]
    return (gamma - 1.0) * rho * u, ti.sqrt(gamma * (gamma - 1.0) * u)


@ti.func
def polytrope(parameters: ti.template(), row, rho):
    K = parameters[row, eos.POLYTROPE_K]
    n = parameters[row, eos.POLYTROPE_N]
    pressure = K * ti.pow(rho, 1.0 + 1.0 / n)
    return pressure, ti.sqrt((1.0 + 1.0 / n) * pressure / rho), n * K * ti.pow(rho, 1.0 / n)


@ti.func
def tillotson(parameters: ti.template(), row, rho, u, counts: ti.template()):
    rho_0 = parameters[row, eos.TIL_RHO_0]
    a = parameters[row, eos.TIL_A]
    b = parameters[row, eos.TIL_B]
    A = parameters[row, eos.TIL_BULK_A]
    B = parameters[row, eos.TIL_BULK_B]
    u_0 = parameters[row, eos.TIL_U_0]
    u_iv = parameters[row, eos.TIL_U_IV]
    u_cv = parameters[row, eos.TIL_U_CV]
    alpha = parameters[row, eos.TIL_ALPHA]
    beta = parameters[row, eos.TIL_BETA]
    eta_min = parameters[row, eos.TIL_ETA_MIN]
    eta_zero = parameters[row, eos.TIL_ETA_ZERO]
    A_minus_B = parameters[row, eos.TIL_A_MINUS_B]
    eta = rho / rho_0
    eta_sq = eta * eta
    mu = eta - 1.0
    nu = 1.0 / eta - 1.0
    w_inv = 1.0 / (u / (u_0 * eta_sq) + 1.0)
    exp_beta = ti.exp(-beta * nu)
    exp_alpha = ti.exp(-alpha * nu * nu)
    P_c = (a + b * w_inv) * rho * u + mu * (A_minus_B + B * eta)
    if eta < eta_zero:
        P_c = 0.0
    elif eta < eta_min:
        P_c *= (eta - eta_zero) / (eta_min - eta_zero)
    P_e = a * rho * u + (b * rho * u * w_inv + A * mu * exp_beta) * exp_alpha
    c2_c = (
        P_c / rho * (1.0 + a + b * w_inv)
        + b * (1.0 - w_inv) * w_inv * (2.0 * u - P_c / rho)
        + (A_minus_B + B * eta_sq) / rho
    )
    c2_e = P_e / rho * (1.0 + a + b * w_inv * exp_alpha)
    if exp_alpha > 0.0:
        c2_e += (
            b
            * rho
            * u
            * w_inv
            / (u / u_0 + eta_sq)
            * ((2.0 * u - P_e / rho) / (u_0 * rho) + 2.0 * alpha * (nu / w_inv) / rho_0)
            + A / rho_0 * (1.0 + mu / eta_sq * (beta + 2.0 * alpha * nu - eta)) * exp_beta
        ) * exp_alpha
    pressure = P_c
    c2 = c2_c
    if not (eta > 1.0 or u < u_iv):
        if eta < 1.0 and u > u_cv:
            pressure = P_e
            c2 = c2_e
        else:
            weight_e = (u - u_iv) / (u_cv - u_iv)
            weight_c = (u_cv - u) / (u_cv - u_iv)
            pressure = weight_e * P_e + weight_c * P_c
            c2 = weight_e * c2_e + weight_c * c2_c
    P_min = parameters[row, eos.TIL_P_MIN]
    c2_min = parameters[row, eos.TIL_C2_MIN]
    if not (pressure >= P_min):
        pressure = P_min
        ti.atomic_add(counts[eos.PRESSURE_FLOOR], 1)
    if not (c2 >= c2_min):
        c2 = c2_min
        ti.atomic_add(counts[eos.SOUND_SPEED_FLOOR], 1)
    return pressure, ti.sqrt(c2)


@ti.func
def hm80(parameters: ti.template(), layout: ti.template(), values: ti.template(), row, rho, u, counts: ti.template()):
    n_rho = layout[row, eos.HM80_NUM_RHO]
    n_u = layout[row, eos.HM80_NUM_U]
    start = layout[row, eos.HM80_LOG_P]
    lo_rho = parameters[row, eos.HM80_LOG_RHO_MIN]
    step_rho = parameters[row, eos.HM80_LOG_RHO_STEP]
    lo_u = parameters[row, eos.HM80_LOG_U_MIN]
    step_u = parameters[row, eos.HM80_LOG_U_STEP]
    hi_rho = lo_rho + (n_rho - 1) * step_rho
    hi_u = lo_u + (n_u - 1) * step_u
    x = ti.log(rho)
    y = lo_u
    if u > 0.0:
        y = ti.log(u)
    if x < lo_rho or not (u > 0.0 and y >= lo_u):
        ti.atomic_add(counts[eos.BELOW_TABLE], 1)
    if x > hi_rho or (u > 0.0 and y > hi_u):
        ti.atomic_add(counts[eos.ABOVE_TABLE], 1)
    x = ti.min(ti.max(x, lo_rho), hi_rho)
    y = ti.min(ti.max(y, lo_u), hi_u)
    i = ti.min(ti.max(ti.cast(ti.floor((x - lo_rho) / step_rho), ti.i32), 0), n_rho - 2)
    j = ti.min(ti.max(ti.cast(ti.floor((y - lo_u) / step_u), ti.i32), 0), n_u - 2)
    f = (x - lo_rho - i * step_rho) / step_rho
    g = (y - lo_u - j * step_u) / step_u
    k = start + i * n_u + j
    pressure = ti.exp(
        (1.0 - f) * ((1.0 - g) * values[k] + g * values[k + 1])
        + f * ((1.0 - g) * values[k + n_u] + g * values[k + n_u + 1])
    )
    bulk = parameters[row, eos.HM80_BULK_MODULUS]
    c = ti.sqrt(bulk / rho)
    if bulk == 0.0:
        gamma = parameters[row, eos.HM80_GAMMA]
        c = ti.sqrt(gamma * pressure / rho)
        if not (c > 0.0):
            c = ti.sqrt(gamma * parameters[row, eos.HM80_P_C_MIN] / rho)
            ti.atomic_add(counts[eos.SOUND_SPEED_FLOOR], 1)
    return pressure, c


@ti.func
def bisect(values: ti.template(), start, count, x):
    """Last index j in [0, count - 2] with values[start + j] <= x (SWIFT's bisection)."""
    low = 0
    high = count
    while high - low > 1:
        mid = (low + high) // 2
        if values[start + mid] <= x:
            low = mid
        else:
            high = mid
    return ti.min(low, count - 2)


@ti.func
def fraction(lower, upper, x):
    result = 1.0
    if upper != lower:
        result = (x - lower) / (upper - lower)
    return result


@ti.func
def row_position(values: ti.template(), start, n_T, y, below_row):
    """Index and fraction of log u = y in one density row; the fraction is -1 below it."""
    j = 0
    f = -1.0
    if not below_row:
        y_row = ti.min(y, values[start + n_T - 1])
        j = bisect(values, start, n_T, y_row)
        f = fraction(values[start + j], values[start + j + 1], y_row)
    return j, f


@ti.func
def bilinear(values: ti.template(), grid, n_T, i, j1, j2, f_rho, f1, f2):
    """SWIFT's interpolation of log P or log c at rows i, i + 1 of a (rho, T) grid."""
    v1 = values[grid + i * n_T + j1]
    v2 = values[grid + i * n_T + j1 + 1]
    v3 = values[grid + (i + 1) * n_T + j2]
    v4 = values[grid + (i + 1) * n_T + j2 + 1]
    g1 = ti.max(f1, 0.0)
    g2 = ti.max(f2, 0.0)
    if i > 0 and (f1 < 0.0 or f2 < 0.0 or v1 > v2 or v3 > v4):  # use the lowest-T values
        g1 = 0.0
        g2 = 0.0
    return ti.exp((1.0 - f_rho) * ((1.0 - g1) * v1 + g1 * v2) + f_rho * ((1.0 - g2) * v3 + g2 * v4))


@ti.func
def sesame(layout: ti.template(), values: ti.template(), row, rho, u, counts: ti.template()):
    n_rho = layout[row, eos.SESAME_NUM_RHO]
    n_T = layout[row, eos.SESAME_NUM_T]
    axis = layout[row, eos.SESAME_LOG_RHO]
    grid_u = layout[row, eos.SESAME_LOG_U]
    x = ti.log(rho)
    below = x < values[axis]
    above = x > values[axis + n_rho - 1]
    x = ti.min(ti.max(x, values[axis]), values[axis + n_rho - 1])
    i = bisect(values, axis, n_rho, x)
    f_rho = fraction(values[axis + i], values[axis + i + 1], x)
    y = values[grid_u + i * n_T]
    if u > 0.0:
        y = ti.log(u)
    below_1 = not (u > 0.0 and y >= values[grid_u + i * n_T])
    below_2 = not (u > 0.0 and y >= values[grid_u + (i + 1) * n_T])
    above = above or (
        u > 0.0 and (y > values[grid_u + i * n_T + n_T - 1] or y > values[grid_u + (i + 1) * n_T + n_T - 1])
    )
    if below or below_1 or below_2:
        ti.atomic_add(counts[eos.BELOW_TABLE], 1)
    if above:
        ti.atomic_add(counts[eos.ABOVE_TABLE], 1)
    j1, f1 = row_position(values, grid_u + i * n_T, n_T, y, below_1)
    j2, f2 = row_position(values, grid_u + (i + 1) * n_T, n_T, y, below_2)
    pressure = bilinear(values, layout[row, eos.SESAME_LOG_P], n_T, i, j1, j2, f_rho, f1, f2)
    sound_speed = bilinear(values, layout[row, eos.SESAME_LOG_C], n_T, i, j1, j2, f_rho, f1, f2)
    return pressure, sound_speed


@ti.kernel
def equation_of_state(particles: EOSParticles, table: Materials, density_floor: float, counts: Ints):
    """P and c at the predicted u; a barotropic material's u is set from rho instead."""
    for i in particles.density:
        rho = particles.density[i]
        if rho < density_floor:  # the pressure at the floor; the SPH density stays
            rho = density_floor
            ti.atomic_add(counts[eos.DENSITY_FLOOR], 1)
        row = table.rows[particles.material_id[i]]
        kind = table.kinds[row]
        u = particles.internal_energy_predicted[i]
        P = 0.0
        c = 0.0
        if kind == eos.IDEAL_GAS:
            P, c = ideal_gas(table.parameters, row, rho, u)
        elif kind == eos.POLYTROPE:
            P, c, u_barotropic = polytrope(table.parameters, row, rho)
            particles.internal_energy[i] = u_barotropic
            particles.internal_energy_predicted[i] = u_barotropic
        elif kind == eos.TILLOTSON:
            P, c = tillotson(table.parameters, row, rho, u, counts)
        elif kind == eos.HM80:
            P, c = hm80(table.parameters, table.layout, table.values, row, rho, u, counts)
        elif kind == eos.SESAME:
            P, c = sesame(table.layout, table.values, row, rho, u, counts)
        particles.pressure[i] = P
        particles.sound_speed[i] = c
