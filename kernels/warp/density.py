"""SPH density, smoothing length and velocity gradients in Warp: the same bracketed Newton
solve as kernels/taichi/density.py, with the neighbour passes arranged differently.  Here
div v and curl v, and the partners whose support holds a particle (kernels/warp/forces.py),
each take a neighbour pass of their own, as Taichi's did before it folded them into the
density and force passes; the cross-check therefore compares two arrangements of the same
sums (which agree to rounding), not one code twice."""

import functools

import warp as wp

from ..interface import AT_H_MAX, AT_H_MIN, CONVERGED, NOT_CONVERGED
from .grid import box_cell_count, cell_particles, periodic_functions, search_box

WENDLAND_C2, CUBIC_SPLINE, GAUSSIAN = 0, 1, 2
KERNEL_IDS = {"wendland_c2": WENDLAND_C2, "cubic_spline": CUBIC_SPLINE, "gaussian": GAUSSIAN}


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


def to_f64(real):
    vec = wp.types.vector(3, real)

    @wp.func
    def convert(x: vec) -> wp.vec3d:
        return wp.vec3d(wp.float64(x[0]), wp.float64(x[1]), wp.float64(x[2]))

    return convert


@functools.cache
def kernels(real, kind: int, adaptive: bool):
    vec = wp.types.vector(3, real)
    w_dw = smoothing_kernel(real, kind)
    as_f64 = to_f64(real)
    image_offsets, image_count, image_shift, _ = periodic_functions(real)

    @wp.func
    def density_sums(
        i: int, support: real, position: wp.array(dtype=vec), mass: wp.array(dtype=real),
        table_key: wp.array(dtype=wp.uint64), table_range: wp.array(dtype=wp.vec2i), levels: wp.array(dtype=int),
        origin: wp.vec3d, scale: wp.float64, periodic_box: vec, norm: real, alpha2: real,
    ):  # fmt: skip
        x = position[i]
        sum_w = real(0.0)
        sum_q_dw = real(0.0)
        neighbours = int(0)
        candidates = int(0)
        offsets = image_offsets(x, support, periodic_box)
        for image in range(image_count(periodic_box)):
            shift, valid = image_shift(image, offsets)
            if valid:
                x_image = x + shift
                box = search_box(as_f64(x_image), wp.float64(support), origin, scale, levels)
                for c in range(box_cell_count(box)):
                    cell = cell_particles(box, c, table_key, table_range, levels)
                    for j in range(cell[0], cell[1]):
                        dx = x_image - position[j]
                        r2 = wp.dot(dx, dx)
                        candidates += 1
                        if r2 < support * support:
                            q = wp.sqrt(r2) / support
                            w, dw = w_dw(q, norm, alpha2)
                            sum_w += mass[j] * w
                            sum_q_dw += mass[j] * q * dw
                            neighbours += 1
        return sum_w, sum_q_dw, neighbours, candidates

    @wp.kernel(module="unique")
    def solve_density(
        position: wp.array(dtype=vec), mass: wp.array(dtype=real), smoothing_length: wp.array(dtype=real),
        density: wp.array(dtype=real), grad_h_term: wp.array(dtype=real), neighbour_count: wp.array(dtype=int),
        candidate_count: wp.array(dtype=int), iterations: wp.array(dtype=int), status: wp.array(dtype=int),
        table_key: wp.array(dtype=wp.uint64), table_range: wp.array(dtype=wp.vec2i), levels: wp.array(dtype=int),
        origin: wp.vec3d, scale: wp.float64, periodic_box: vec, gamma: real, norm: real, alpha2: real, eta: real, h_min: real,
        h_max: real, tolerance: real, max_iterations: int,
    ):  # fmt: skip
        i = wp.tid()
        target = (gamma * eta) * (gamma * eta) * (gamma * eta) * mass[i]
        h = wp.clamp(smoothing_length[i], h_min, h_max)
        lo = real(h_min)
        hi = real(h_max)
        lo_evaluated = bool(False)
        hi_evaluated = bool(False)
        last_step = real(wp.inf)
        outcome = int(NOT_CONVERGED)
        sum_w, sum_q_dw, neighbours, candidates = density_sums(
            i, gamma * h, position, mass, table_key, table_range, levels, origin, scale, periodic_box, norm, alpha2
        )
        it = int(1)
        if wp.static(not adaptive):
            outcome = CONVERGED
        while outcome == NOT_CONVERGED:
            excess = sum_w - target  # increases with h
            if excess < real(0.0) and h >= h_max:
                outcome = AT_H_MAX
            elif excess > real(0.0) and h <= h_min:
                outcome = AT_H_MIN
            else:
                if excess > real(0.0):
                    hi = h
                    hi_evaluated = True
                else:
                    lo = h
                    lo_evaluated = True
                slope = -sum_q_dw / h
                h_new = h
                if slope > real(0.0):
                    h_new = wp.clamp(h - excess / slope, real(0.5) * h, real(2.0) * h)
                else:
                    h_new = wp.where(excess < real(0.0), real(2.0) * h, real(0.5) * h)
                bracketed = lo_evaluated and hi_evaluated
                if wp.abs(h_new - h) <= tolerance * h or (bracketed and hi - lo <= tolerance * h):
                    outcome = CONVERGED
                elif it >= max_iterations:
                    break
                else:
                    if h_new >= hi:
                        h_new = wp.where(hi_evaluated, real(0.5) * (lo + hi), hi)
                    elif h_new <= lo:
                        h_new = wp.where(lo_evaluated, real(0.5) * (lo + hi), lo)
                    elif bracketed and wp.abs(h_new - h) > real(0.5) * last_step:
                        h_new = real(0.5) * (lo + hi)
                    last_step = wp.abs(h_new - h)
                    h = h_new
                    sum_w, sum_q_dw, neighbours, candidates = density_sums(
                        i,
                        gamma * h,
                        position,
                        mass,
                        table_key,
                        table_range,
                        levels,
                        origin,
                        scale,
                        periodic_box,
                        norm,
                        alpha2,
                    )
                    it += 1
        support = gamma * h
        smoothing_length[i] = h
        density[i] = sum_w / (support * support * support)
        omega = real(1.0)
        if wp.static(adaptive):
            if outcome == CONVERGED or outcome == NOT_CONVERGED:
                omega = -sum_q_dw / (real(3.0) * sum_w)
        grad_h_term[i] = omega
        neighbour_count[i] = neighbours
        candidate_count[i] = candidates
        iterations[i] = it
        status[i] = outcome

    @wp.kernel(module="unique")
    def velocity_gradients(
        position: wp.array(dtype=vec), velocity: wp.array(dtype=vec), mass: wp.array(dtype=real),
        smoothing_length: wp.array(dtype=real), density: wp.array(dtype=real), divergence: wp.array(dtype=real),
        curl: wp.array(dtype=real), incoming_count: wp.array(dtype=int), table_key: wp.array(dtype=wp.uint64),
        table_range: wp.array(dtype=wp.vec2i), levels: wp.array(dtype=int), origin: wp.vec3d, scale: wp.float64,
        periodic_box: vec, gamma: real, norm: real, alpha2: real,
    ):  # fmt: skip
        i = wp.tid()
        x = position[i]
        v = velocity[i]
        support = gamma * smoothing_length[i]
        div = real(0.0)
        rot = vec(real(0.0))
        offsets = image_offsets(x, support, periodic_box)
        for image in range(image_count(periodic_box)):
            shift, valid = image_shift(image, offsets)
            if valid:
                x_image = x + shift
                box = search_box(as_f64(x_image), wp.float64(support), origin, scale, levels)
                for c in range(box_cell_count(box)):
                    cell = cell_particles(box, c, table_key, table_range, levels)
                    for j in range(cell[0], cell[1]):
                        dx = x_image - position[j]
                        r2 = wp.dot(dx, dx)
                        if r2 < support * support and r2 > real(0.0):
                            r = wp.sqrt(r2)
                            w, dw = w_dw(r / support, norm, alpha2)
                            grad = (dw / (support * support * support * support) / r) * dx
                            dv = v - velocity[j]
                            div -= mass[j] * wp.dot(dv, grad)
                            rot += mass[j] * wp.cross(dv, grad)
                            support_j = gamma * smoothing_length[j]
                            if r2 >= support_j * support_j:
                                wp.atomic_add(incoming_count, j, 1)
        divergence[i] = div / density[i]
        curl[i] = wp.length(rot) / density[i]

    return solve_density, velocity_gradients
