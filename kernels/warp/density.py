"""SPH density, smoothing length and velocity gradients in Warp: the same bracketed Newton
solve as kernels/taichi/density.py, with the neighbour passes arranged differently.  Here
div v and curl v, and the partners whose support holds a particle (kernels/warp/forces.py),
each take a neighbour pass of their own, as Taichi's did before it folded them into the
density and force passes; the cross-check therefore compares two arrangements of the same
sums (which agree to rounding), not one code twice."""

import functools

import warp as wp

from ..interface import AT_H_MAX, AT_H_MIN, CONVERGED, NOT_CONVERGED
from .neighbours import grid_builder, grid_tables, search_grid
from .sph import smoothing_kernel


@functools.cache
def pass_types(real):
    """The structs of the density passes for one precision: what their pair functions read,
    and what they sum."""
    vec = wp.types.vector(3, real)

    @wp.struct
    class DensityContext:
        mass: wp.array(dtype=real)
        norm: real
        alpha2: real

    @wp.struct
    class DensitySums:
        w: real
        q_dw: real
        neighbours: int

    @wp.struct
    class GradientContext:
        velocity: wp.array(dtype=vec)
        mass: wp.array(dtype=real)
        smoothing_length: wp.array(dtype=real)
        incoming_count: wp.array(dtype=int)
        own_velocity: vec
        gamma: real
        norm: real
        alpha2: real

    @wp.struct
    class GradientSums:
        divergence: real
        rotation: vec

    return DensityContext, DensitySums, GradientContext, GradientSums


@functools.cache
def kernels(real, kind: int, adaptive: bool):
    vec = wp.types.vector(3, real)
    w_dw = smoothing_kernel(real, kind)
    tables = grid_tables(real)
    make_grid = grid_builder(real)
    DensityContext, DensitySums, GradientContext, GradientSums = pass_types(real)

    @wp.func
    def density_pair(sums: DensitySums, i: int, j: int, dx: vec, r2: real, support: real, c: DensityContext):
        out = sums
        q = wp.sqrt(r2) / support
        w, dw = w_dw(q, c.norm, c.alpha2)
        out.w += c.mass[j] * w
        out.q_dw += c.mass[j] * q * dw
        out.neighbours += 1
        return out

    search_density = search_grid(real, density_pair, DensitySums, DensityContext, True)

    @wp.func
    def density_sums(i: int, support: real, grid: tables, c: DensityContext):
        sums, candidates = search_density(i, grid.position[i], support, grid, DensitySums(), c)
        return sums.w, sums.q_dw, sums.neighbours, candidates

    @wp.func
    def gradient_pair(sums: GradientSums, i: int, j: int, dx: vec, r2: real, support: real, c: GradientContext):
        out = sums
        r = wp.sqrt(r2)
        w, dw = w_dw(r / support, c.norm, c.alpha2)
        grad = (dw / (support * support * support * support) / r) * dx
        dv = c.own_velocity - c.velocity[j]
        out.divergence -= c.mass[j] * wp.dot(dv, grad)
        out.rotation += c.mass[j] * wp.cross(dv, grad)
        support_j = c.gamma * c.smoothing_length[j]
        if r2 >= support_j * support_j:
            wp.atomic_add(c.incoming_count, j, 1)
        return out

    search_gradients = search_grid(real, gradient_pair, GradientSums, GradientContext, False)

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
        grid = make_grid(position, table_key, table_range, levels, origin, scale, periodic_box)
        c = DensityContext()
        c.mass = mass
        c.norm = norm
        c.alpha2 = alpha2
        target = (gamma * eta) * (gamma * eta) * (gamma * eta) * mass[i]
        h = wp.clamp(smoothing_length[i], h_min, h_max)
        lo = real(h_min)
        hi = real(h_max)
        lo_evaluated = bool(False)
        hi_evaluated = bool(False)
        last_step = real(wp.inf)
        outcome = int(NOT_CONVERGED)
        sum_w, sum_q_dw, neighbours, candidates = density_sums(i, gamma * h, grid, c)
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
                    sum_w, sum_q_dw, neighbours, candidates = density_sums(i, gamma * h, grid, c)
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
        grid = make_grid(position, table_key, table_range, levels, origin, scale, periodic_box)
        c = GradientContext()
        c.velocity = velocity
        c.mass = mass
        c.smoothing_length = smoothing_length
        c.incoming_count = incoming_count
        c.own_velocity = velocity[i]
        c.gamma = gamma
        c.norm = norm
        c.alpha2 = alpha2
        support = gamma * smoothing_length[i]
        sums, _ = search_gradients(i, position[i], support, grid, GradientSums(), c)
        div = sums.divergence
        rot = sums.rotation
        divergence[i] = div / density[i]
        curl[i] = wp.length(rot) / density[i]

    return solve_density, velocity_gradients
