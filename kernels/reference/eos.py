"""The equation-of-state stage in numpy: the definition the Taichi and Warp kernels follow
(kernels/equation_of_state.py describes the families and the clamping policy).

``evaluate`` works on arrays of any floating type and computes in that type, so the f32
reference rounds as the f32 kernels do.
"""

from __future__ import annotations

import numpy as np

from .. import equation_of_state as eos


def evaluate(table: eos.MaterialTable, density, internal_energy, material_id, density_floor: float = 0.0):
    """Pressure, sound speed and internal energy (changed only for barotropic materials)
    of every particle, and the COUNTS of floors and clamps used."""
    real = np.asarray(density).dtype.type
    rho = np.asarray(density, dtype=real)
    u = np.array(internal_energy, dtype=real)
    counts = np.zeros(len(eos.COUNTS), dtype=np.int64)
    floored = rho < real(density_floor)
    counts[eos.DENSITY_FLOOR] = np.count_nonzero(floored)
    rho = np.where(floored, real(density_floor), rho)
    pressure = np.zeros_like(rho)
    sound_speed = np.zeros_like(rho)
    rows = table.rows()
    material_id = np.asarray(material_id)
    for row in range(len(table.ids)):
        mask = material_id == table.ids[row]
        if not mask.any():
            continue
        p = table.parameters[row].astype(real)
        kind = table.kinds[row]
        if kind == eos.IDEAL_GAS:
            pressure[mask], sound_speed[mask] = ideal_gas(p, rho[mask], u[mask])
        elif kind == eos.POLYTROPE:
            pressure[mask], sound_speed[mask], u[mask] = polytrope(p, rho[mask])
        elif kind == eos.TILLOTSON:
            pressure[mask], sound_speed[mask], floors = tillotson(p, rho[mask], u[mask])
            counts[eos.PRESSURE_FLOOR] += floors[0]
            counts[eos.SOUND_SPEED_FLOOR] += floors[1]
        elif kind == eos.HM80:
            pressure[mask], sound_speed[mask], extra = hm80(
                p, table.layout[row], table.values.astype(real), rho[mask], u[mask]
            )
            counts += extra
        elif kind == eos.SESAME:
            pressure[mask], sound_speed[mask], extra = sesame(
                table.layout[row], table.values.astype(real), rho[mask], u[mask]
            )
            counts += extra
    unknown = rows[np.clip(material_id, 0, eos.MAX_MATERIAL_ID)] < 0
    if unknown.any():
        raise ValueError(f"material id {int(material_id[unknown][0])} has no equation of state in this run")
    return pressure, sound_speed, u, counts


def ideal_gas(p, rho, u):
    gamma = p[eos.GAMMA]
    pressure = (gamma - 1) * rho * u
    with np.errstate(invalid="ignore"):  # u < 0 gives NaN, which the step's checks catch
        return pressure, np.sqrt(gamma * (gamma - 1) * u)


def polytrope(p, rho):
    K, n = p[eos.POLYTROPE_K], p[eos.POLYTROPE_N]
    pressure = K * rho ** (1 + 1 / n)
    return pressure, np.sqrt((1 + 1 / n) * pressure / rho), n * K * rho ** (1 / n)


def tillotson(p, rho, u):
    """SWIFT's Til_pressure_from_internal_energy and Til_soundspeed_from_internal_energy,
    written without cancellation or overflow at low density (kernels/equation_of_state.py)."""
    rho_0, a, b, A, B = (p[s] for s in (eos.TIL_RHO_0, eos.TIL_A, eos.TIL_B, eos.TIL_BULK_A, eos.TIL_BULK_B))
    u_0, u_iv, u_cv, alpha, beta = (
        p[s] for s in (eos.TIL_U_0, eos.TIL_U_IV, eos.TIL_U_CV, eos.TIL_ALPHA, eos.TIL_BETA)
    )
    eta_min, eta_zero, P_min, c2_min = (
        p[s] for s in (eos.TIL_ETA_MIN, eos.TIL_ETA_ZERO, eos.TIL_P_MIN, eos.TIL_C2_MIN)
    )
    A_minus_B = p[eos.TIL_A_MINUS_B]
    one = rho.dtype.type(1)
    with np.errstate(over="ignore", divide="ignore", invalid="ignore", under="ignore"):
        eta = rho / rho_0
        eta_sq = eta * eta
        mu = eta - one
        nu = one / eta - one
        w_inv = one / (u / (u_0 * eta_sq) + one)
        exp_beta = np.exp(-beta * nu)
        exp_alpha = np.exp(-alpha * nu * nu)
        P_c = (a + b * w_inv) * rho * u + mu * (A_minus_B + B * eta)
        P_c = np.where(eta < eta_zero, 0, np.where(eta < eta_min, P_c * (eta - eta_zero) / (eta_min - eta_zero), P_c))
        P_e = a * rho * u + (b * rho * u * w_inv + A * mu * exp_beta) * exp_alpha
        c2_c = (
            P_c / rho * (one + a + b * w_inv)
            + b * (one - w_inv) * w_inv * (2 * u - P_c / rho)
            + (A_minus_B + B * eta_sq) / rho
        )
        w_times_nu = nu / w_inv
        correction = (
            b
            * rho
            * u
            * w_inv
            / (u / u_0 + eta_sq)
            * ((2 * u - P_e / rho) / (u_0 * rho) + 2 * alpha * w_times_nu / rho_0)
            + A / rho_0 * (one + mu / eta_sq * (beta + 2 * alpha * nu - eta)) * exp_beta
        ) * exp_alpha
        c2_e = P_e / rho * (one + a + b * w_inv * exp_alpha) + np.where(exp_alpha > 0, correction, 0)
    cold = (eta > one) | (u < u_iv)
    hot = ~cold & (eta < one) & (u > u_cv)
    weight_e = (u - u_iv) / (u_cv - u_iv)
    weight_c = (u_cv - u) / (u_cv - u_iv)
    pressure = np.where(cold, P_c, np.where(hot, P_e, weight_e * P_e + weight_c * P_c))
    c2 = np.where(cold, c2_c, np.where(hot, c2_e, weight_e * c2_e + weight_c * c2_c))
    low_p = ~(pressure >= P_min)
    low_c = ~(c2 >= c2_min)
    pressure = np.where(low_p, P_min, pressure)
    c2 = np.where(low_c, c2_min, c2)
    return pressure, np.sqrt(c2), (int(np.count_nonzero(low_p)), int(np.count_nonzero(low_c)))


def hm80(p, layout, values, rho, u):
    """SWIFT's HM80 pressure and sound speed, with rho and u clamped into the grid."""
    counts = np.zeros(len(eos.COUNTS), dtype=np.int64)
    n_rho, n_u = int(layout[eos.HM80_NUM_RHO]), int(layout[eos.HM80_NUM_U])
    log_P = values[layout[eos.HM80_LOG_P] : layout[eos.HM80_LOG_P] + n_rho * n_u]
    step_rho, step_u = p[eos.HM80_LOG_RHO_STEP], p[eos.HM80_LOG_U_STEP]
    lo_rho, lo_u = p[eos.HM80_LOG_RHO_MIN], p[eos.HM80_LOG_U_MIN]
    hi_rho, hi_u = lo_rho + (n_rho - 1) * step_rho, lo_u + (n_u - 1) * step_u
    with np.errstate(divide="ignore", invalid="ignore"):
        x, y = np.log(rho), np.log(np.maximum(u, 0))
    counts[eos.BELOW_TABLE] = np.count_nonzero((x < lo_rho) | ~(y >= lo_u))
    counts[eos.ABOVE_TABLE] = np.count_nonzero((x > hi_rho) | (y > hi_u))
    x, y = np.clip(x, lo_rho, hi_rho), np.clip(np.nan_to_num(y, nan=lo_u, neginf=lo_u), lo_u, hi_u)
    i = np.clip(np.floor((x - lo_rho) / step_rho).astype(np.int64), 0, n_rho - 2)
    j = np.clip(np.floor((y - lo_u) / step_u).astype(np.int64), 0, n_u - 2)
    f = (x - lo_rho - i * step_rho) / step_rho
    g = (y - lo_u - j * step_u) / step_u
    k = i * n_u + j
    one = rho.dtype.type(1)
    pressure = np.exp(
        (one - f) * ((one - g) * log_P[k] + g * log_P[k + 1])
        + f * ((one - g) * log_P[k + n_u] + g * log_P[k + n_u + 1])
    )
    if p[eos.HM80_BULK_MODULUS] != 0:
        return pressure, np.sqrt(p[eos.HM80_BULK_MODULUS] / rho), counts
    gamma = p[eos.HM80_GAMMA]
    c = np.sqrt(gamma * pressure / rho)
    low = ~(c > 0)
    counts[eos.SOUND_SPEED_FLOOR] = np.count_nonzero(low)
    return pressure, np.where(low, np.sqrt(gamma * p[eos.HM80_P_C_MIN] / rho), c), counts


def _bisect(rows_values, x):
    """For each particle, the last index j with rows_values[k, j] <= x[k], clamped to
    [0, columns - 2]: the bisection of SWIFT's find_value_in_monot_incr_array."""
    low = np.zeros(len(x), dtype=np.int64)
    high = np.full(len(x), rows_values.shape[1], dtype=np.int64)
    while np.any(high - low > 1):
        mid = (low + high) // 2
        active = high - low > 1
        take = active & (rows_values[np.arange(len(x)), np.minimum(mid, rows_values.shape[1] - 1)] <= x)
        low = np.where(take, mid, low)
        high = np.where(active & ~take, mid, high)
    return np.minimum(low, rows_values.shape[1] - 2)


def _fraction(lower, upper, x):
    span = upper - lower
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(span != 0, (x - lower) / span, np.ones_like(span))


def sesame(layout, values, rho, u):
    """SWIFT's SESAME_pressure_from_internal_energy and ..._soundspeed_..., with rho clamped
    to the density axis and u to each density row (tables prepared by sim.eos.tables)."""
    counts = np.zeros(len(eos.COUNTS), dtype=np.int64)
    n_rho, n_T = int(layout[eos.SESAME_NUM_RHO]), int(layout[eos.SESAME_NUM_T])
    log_rho = values[layout[eos.SESAME_LOG_RHO] : layout[eos.SESAME_LOG_RHO] + n_rho]
    log_u, log_P, log_c = (
        values[layout[s] : layout[s] + n_rho * n_T].reshape(n_rho, n_T)
        for s in (eos.SESAME_LOG_U, eos.SESAME_LOG_P, eos.SESAME_LOG_C)
    )
    one = rho.dtype.type(1)
    with np.errstate(divide="ignore", invalid="ignore"):
        x, y = np.log(rho), np.log(np.maximum(u, 0))
    outside_rho = (x < log_rho[0], x > log_rho[-1])
    x = np.clip(x, log_rho[0], log_rho[-1])
    i = _bisect(np.broadcast_to(log_rho, (len(x), n_rho)), x)
    f_rho = _fraction(log_rho[i], log_rho[i + 1], x)
    below, above = outside_rho
    j, f_u = [], []
    for row in (i, i + 1):
        lo, hi = log_u[row, 0], log_u[row, -1]
        row_below = ~(y >= lo)  # u below the row, or u <= 0
        below, above = below | row_below, above | (y > hi)
        y_row = np.where(row_below, lo, np.minimum(y, hi))
        jj = np.where(row_below, 0, _bisect(log_u[row], y_row))
        j.append(jj)
        f_u.append(np.where(row_below, -one, _fraction(log_u[row, jj], log_u[row, jj + 1], y_row)))
    counts[eos.BELOW_TABLE] = np.count_nonzero(below)
    counts[eos.ABOVE_TABLE] = np.count_nonzero(above)
    results = []
    for grid in (log_P, log_c):
        v1, v2 = grid[i, j[0]], grid[i, j[0] + 1]
        v3, v4 = grid[i + 1, j[1]], grid[i + 1, j[1] + 1]
        lowest = (i > 0) & ((f_u[0] < 0) | (f_u[1] < 0) | (v1 > v2) | (v3 > v4))  # SWIFT: use the lowest T
        f1 = np.where(lowest, 0, np.maximum(f_u[0], 0))
        f2 = np.where(lowest, 0, np.maximum(f_u[1], 0))
        results.append(np.exp((one - f_rho) * ((one - f1) * v1 + f1 * v2) + f_rho * ((one - f2) * v3 + f2 * v4)))
    return results[0], results[1], counts
