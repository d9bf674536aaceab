"""The equation-of-state stage in Warp: pressure and sound speed of every particle from its
own material's row of the packed table (kernels/equation_of_state.py; the reference
backend's numpy is the definition).  Floors and clamps are counted with integer atomics."""

import functools

import warp as wp

from ..equation_of_state import (
    ABOVE_TABLE,
    BELOW_TABLE,
    DENSITY_FLOOR,
    GAMMA,
    HM80,
    HM80_BULK_MODULUS,
    HM80_GAMMA,
    HM80_LOG_P,
    HM80_LOG_RHO_MIN,
    HM80_LOG_RHO_STEP,
    HM80_LOG_U_MIN,
    HM80_LOG_U_STEP,
    HM80_NUM_RHO,
    HM80_NUM_U,
    HM80_P_C_MIN,
    IDEAL_GAS,
    POLYTROPE,
    POLYTROPE_K,
    POLYTROPE_N,
    PRESSURE_FLOOR,
    SESAME,
    SESAME_LOG_C,
    SESAME_LOG_P,
    SESAME_LOG_RHO,
    SESAME_LOG_U,
    SESAME_NUM_RHO,
    SESAME_NUM_T,
    SOUND_SPEED_FLOOR,
    TIL_A,
    TIL_A_MINUS_B,
    TIL_ALPHA,
    TIL_B,
    TIL_BETA,
    TIL_BULK_A,
    TIL_BULK_B,
    TIL_C2_MIN,
    TIL_ETA_MIN,
    TIL_ETA_ZERO,
    TIL_P_MIN,
    TIL_RHO_0,
    TIL_U_0,
    TIL_U_CV,
    TIL_U_IV,
    TILLOTSON,
)


@functools.cache
def eos_structs(real):
    """The structs of the equation-of-state stage for one precision: the particle arrays it
    reads and writes, and the material table (kernels/equation_of_state.MaterialTable)."""
    reals, ints = wp.array(dtype=real), wp.array(dtype=int)

    @wp.struct
    class EOSParticles:
        density: reals
        internal_energy: reals
        internal_energy_predicted: reals
        material_id: ints
        pressure: reals
        sound_speed: reals

    @wp.struct
    class Materials:
        rows: ints
        kinds: ints
        parameters: wp.array2d(dtype=real)
        layout: wp.array2d(dtype=int)
        values: reals

    return EOSParticles, Materials


@functools.cache
def kernel(real):
    """The stage's kernel for one precision."""
    EOSParticles, Materials = eos_structs(real)
    one = real(1.0)
    zero = real(0.0)

    @wp.func
    def tillotson(parameters: wp.array2d(dtype=real), row: int, rho: real, u: real, counts: wp.array(dtype=int)):
        rho_0 = parameters[row, TIL_RHO_0]
        a = parameters[row, TIL_A]
        b = parameters[row, TIL_B]
        A = parameters[row, TIL_BULK_A]
        B = parameters[row, TIL_BULK_B]
        u_0 = parameters[row, TIL_U_0]
        u_iv = parameters[row, TIL_U_IV]
        u_cv = parameters[row, TIL_U_CV]
        alpha = parameters[row, TIL_ALPHA]
        beta = parameters[row, TIL_BETA]
        eta_min = parameters[row, TIL_ETA_MIN]
        eta_zero = parameters[row, TIL_ETA_ZERO]
        A_minus_B = parameters[row, TIL_A_MINUS_B]
        eta = rho / rho_0
        eta_sq = eta * eta
        mu = eta - one
        nu = one / eta - one
        w_inv = one / (u / (u_0 * eta_sq) + one)
        exp_beta = wp.exp(-beta * nu)
        exp_alpha = wp.exp(-alpha * nu * nu)
        P_c = (a + b * w_inv) * rho * u + mu * (A_minus_B + B * eta)
        if eta < eta_zero:
            P_c = zero
        elif eta < eta_min:
            P_c = P_c * (eta - eta_zero) / (eta_min - eta_zero)
        P_e = a * rho * u + (b * rho * u * w_inv + A * mu * exp_beta) * exp_alpha
        two = real(2.0)
        c2_c = (
            P_c / rho * (one + a + b * w_inv)
            + b * (one - w_inv) * w_inv * (two * u - P_c / rho)
            + (A_minus_B + B * eta_sq) / rho
        )
        c2_e = P_e / rho * (one + a + b * w_inv * exp_alpha)
        if exp_alpha > zero:
            c2_e = (
                c2_e
                + (
                    b
                    * rho
                    * u
                    * w_inv
                    / (u / u_0 + eta_sq)
                    * ((two * u - P_e / rho) / (u_0 * rho) + two * alpha * (nu / w_inv) / rho_0)
                    + A / rho_0 * (one + mu / eta_sq * (beta + two * alpha * nu - eta)) * exp_beta
                )
                * exp_alpha
            )
        pressure = P_c
        c2 = c2_c
        if not (eta > one or u < u_iv):
            if eta < one and u > u_cv:
                pressure = P_e
                c2 = c2_e
            else:
                weight_e = (u - u_iv) / (u_cv - u_iv)
                weight_c = (u_cv - u) / (u_cv - u_iv)
                pressure = weight_e * P_e + weight_c * P_c
                c2 = weight_e * c2_e + weight_c * c2_c
        P_min = parameters[row, TIL_P_MIN]
        c2_min = parameters[row, TIL_C2_MIN]
        if not (pressure >= P_min):
            pressure = P_min
            wp.atomic_add(counts, PRESSURE_FLOOR, 1)
        if not (c2 >= c2_min):
            c2 = c2_min
            wp.atomic_add(counts, SOUND_SPEED_FLOOR, 1)
        return pressure, wp.sqrt(c2)

    @wp.func
    def hm80(table: Materials, row: int, rho: real, u: real, counts: wp.array(dtype=int)):
        n_rho = table.layout[row, HM80_NUM_RHO]
        n_u = table.layout[row, HM80_NUM_U]
        start = table.layout[row, HM80_LOG_P]
        lo_rho = table.parameters[row, HM80_LOG_RHO_MIN]
        step_rho = table.parameters[row, HM80_LOG_RHO_STEP]
        lo_u = table.parameters[row, HM80_LOG_U_MIN]
        step_u = table.parameters[row, HM80_LOG_U_STEP]
        hi_rho = lo_rho + real(n_rho - 1) * step_rho
        hi_u = lo_u + real(n_u - 1) * step_u
        x = wp.log(rho)
        y = lo_u
        if u > zero:
            y = wp.log(u)
        if x < lo_rho or not (u > zero and y >= lo_u):
            wp.atomic_add(counts, BELOW_TABLE, 1)
        if x > hi_rho or (u > zero and y > hi_u):
            wp.atomic_add(counts, ABOVE_TABLE, 1)
        x = wp.min(wp.max(x, lo_rho), hi_rho)
        y = wp.min(wp.max(y, lo_u), hi_u)
        i = wp.min(wp.max(int(wp.floor((x - lo_rho) / step_rho)), 0), n_rho - 2)
        j = wp.min(wp.max(int(wp.floor((y - lo_u) / step_u)), 0), n_u - 2)
        f = (x - lo_rho - real(i) * step_rho) / step_rho
        g = (y - lo_u - real(j) * step_u) / step_u
        k = start + i * n_u + j
        pressure = wp.exp(
            (one - f) * ((one - g) * table.values[k] + g * table.values[k + 1])
            + f * ((one - g) * table.values[k + n_u] + g * table.values[k + n_u + 1])
        )
        bulk = table.parameters[row, HM80_BULK_MODULUS]
        c = wp.sqrt(bulk / rho)
        if bulk == zero:
            gamma = table.parameters[row, HM80_GAMMA]
            c = wp.sqrt(gamma * pressure / rho)
            if not (c > zero):
                c = wp.sqrt(gamma * table.parameters[row, HM80_P_C_MIN] / rho)
                wp.atomic_add(counts, SOUND_SPEED_FLOOR, 1)
        return pressure, c

    @wp.func
    def bisect(values: wp.array(dtype=real), start: int, count: int, x: real):
        low = int(0)
        high = count
        while high - low > 1:
            mid = (low + high) // 2
            if values[start + mid] <= x:
                low = mid
            else:
                high = mid
        return wp.min(low, count - 2)

    @wp.func
    def fraction(lower: real, upper: real, x: real):
        result = one
        if upper != lower:
            result = (x - lower) / (upper - lower)
        return result

    @wp.func
    def row_index(values: wp.array(dtype=real), start: int, n_T: int, y: real, below_row: bool):
        j = int(0)
        if not below_row:
            j = bisect(values, start, n_T, wp.min(y, values[start + n_T - 1]))
        return j

    @wp.func
    def row_fraction(values: wp.array(dtype=real), start: int, n_T: int, j: int, y: real, below_row: bool):
        f = -one
        if not below_row:
            f = fraction(values[start + j], values[start + j + 1], wp.min(y, values[start + n_T - 1]))
        return f

    @wp.func
    def bilinear(
        values: wp.array(dtype=real), grid: int, n_T: int, i: int, j1: int, j2: int, f_rho: real, f1: real, f2: real
    ):
        v1 = values[grid + i * n_T + j1]
        v2 = values[grid + i * n_T + j1 + 1]
        v3 = values[grid + (i + 1) * n_T + j2]
        v4 = values[grid + (i + 1) * n_T + j2 + 1]
        g1 = wp.max(f1, zero)
        g2 = wp.max(f2, zero)
        if i > 0 and (f1 < zero or f2 < zero or v1 > v2 or v3 > v4):  # SWIFT: the lowest-T values
            g1 = zero
            g2 = zero
        return wp.exp((one - f_rho) * ((one - g1) * v1 + g1 * v2) + f_rho * ((one - g2) * v3 + g2 * v4))

    @wp.func
    def sesame(table: Materials, row: int, rho: real, u: real, counts: wp.array(dtype=int)):
        n_rho = table.layout[row, SESAME_NUM_RHO]
        n_T = table.layout[row, SESAME_NUM_T]
        axis = table.layout[row, SESAME_LOG_RHO]
        grid_u = table.layout[row, SESAME_LOG_U]
        x = wp.log(rho)
        below = x < table.values[axis]
        above = x > table.values[axis + n_rho - 1]
        x = wp.min(wp.max(x, table.values[axis]), table.values[axis + n_rho - 1])
        i = bisect(table.values, axis, n_rho, x)
        f_rho = fraction(table.values[axis + i], table.values[axis + i + 1], x)
        row_1 = grid_u + i * n_T
        row_2 = grid_u + (i + 1) * n_T
        y = table.values[row_1]
        if u > zero:
            y = wp.log(u)
        below_1 = not (u > zero and y >= table.values[row_1])
        below_2 = not (u > zero and y >= table.values[row_2])
        if u > zero and (y > table.values[row_1 + n_T - 1] or y > table.values[row_2 + n_T - 1]):
            above = True
        if below or below_1 or below_2:
            wp.atomic_add(counts, BELOW_TABLE, 1)
        if above:
            wp.atomic_add(counts, ABOVE_TABLE, 1)
        j1 = row_index(table.values, row_1, n_T, y, below_1)
        j2 = row_index(table.values, row_2, n_T, y, below_2)
        f1 = row_fraction(table.values, row_1, n_T, j1, y, below_1)
        f2 = row_fraction(table.values, row_2, n_T, j2, y, below_2)
        pressure = bilinear(table.values, table.layout[row, SESAME_LOG_P], n_T, i, j1, j2, f_rho, f1, f2)
        sound_speed = bilinear(table.values, table.layout[row, SESAME_LOG_C], n_T, i, j1, j2, f_rho, f1, f2)
        return pressure, sound_speed

    @wp.kernel(module="unique")
    def equation_of_state(p: EOSParticles, table: Materials, density_floor: real, counts: wp.array(dtype=int)):
        i = wp.tid()
        rho = p.density[i]
        if rho < density_floor:  # the pressure at the floor; the SPH density stays
            rho = density_floor
            wp.atomic_add(counts, DENSITY_FLOOR, 1)
        row = table.rows[p.material_id[i]]
        kind = table.kinds[row]
        u = p.internal_energy_predicted[i]
        P = zero
        c = zero
        if kind == IDEAL_GAS:
            gamma = table.parameters[row, GAMMA]
            P = (gamma - one) * rho * u
            c = wp.sqrt(gamma * (gamma - one) * u)
        elif kind == POLYTROPE:
            K = table.parameters[row, POLYTROPE_K]
            n = table.parameters[row, POLYTROPE_N]
            P = K * wp.pow(rho, one + one / n)
            c = wp.sqrt((one + one / n) * P / rho)
            u_barotropic = n * K * wp.pow(rho, one / n)
            p.internal_energy[i] = u_barotropic
            p.internal_energy_predicted[i] = u_barotropic
        elif kind == TILLOTSON:
            P, c = tillotson(table.parameters, row, rho, u, counts)
        elif kind == HM80:
            P, c = hm80(table, row, rho, u, counts)
        elif kind == SESAME:
            P, c = sesame(table, row, rho, u, counts)
        p.pressure[i] = P
        p.sound_speed[i] = c

    return equation_of_state
