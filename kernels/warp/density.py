"""SPH density, smoothing length and velocity gradients in Warp: the same bracketed Newton
solve as kernels/taichi/density.py, with the neighbour passes arranged differently.  Here
div v and curl v, and the partners whose support holds a particle (kernels/warp/forces.py),
each take a neighbour pass of their own, as Taichi's did before it folded them into the
density and force passes; the cross-check therefore compares two arrangements of the same
sums (which agree to rounding), not one code twice."""

import collections
import functools

import warp as wp

from ..interface import AT_H_MAX, AT_H_MIN, CONVERGED, NOT_CONVERGED
from .neighbours import grid_tables, search_grid
from .sph import pass_structs, smoothing_kernel

DensityKernels = collections.namedtuple(
    "DensityKernels", "solve_density velocity_gradients count_incoming interface_density"
)


@functools.cache
def kernels(real, kind: int, adaptive: bool, keep_density: bool = False) -> DensityKernels:
    """The density passes; with keep_density (an evolved density: REMIX) the solve sets h
    alone, and the velocity gradients take the kept density."""
    vec = wp.types.vector(3, real)
    w_dw = smoothing_kernel(real, kind)
    tables = grid_tables(real)
    structs = pass_structs(real)
    DensityContext, DensitySums = structs.DensityContext, structs.DensitySums
    GradientContext, GradientSums = structs.GradientContext, structs.GradientSums
    InterfaceContext, InterfaceSums = structs.InterfaceContext, structs.InterfaceSums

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
        dv = c.velocity_predicted[i] - c.velocity_predicted[j]
        out.divergence -= c.mass[j] * wp.dot(dv, grad)
        out.rotation += c.mass[j] * wp.cross(dv, grad)
        support_j = c.gamma * c.smoothing_length[j]
        if r2 >= support_j * support_j:
            wp.atomic_add(c.incoming_count, j, 1)
        return out

    search_gradients = search_grid(real, gradient_pair, GradientSums, GradientContext, False)

    @wp.func
    def incoming_pair(sums: GradientSums, i: int, j: int, dx: vec, r2: real, support: real, c: GradientContext):
        support_j = c.gamma * c.smoothing_length[j]
        if r2 >= support_j * support_j:
            wp.atomic_add(c.incoming_count, j, 1)
        return sums

    search_incoming = search_grid(real, incoming_pair, GradientSums, GradientContext, False)

    @wp.kernel(module="unique")
    def solve_density(c: DensityContext, grid: tables):
        i = wp.tid()
        gamma = c.gamma
        h_min = c.h_min
        h_max = c.h_max
        tolerance = c.h_tolerance
        target = (gamma * c.eta) * (gamma * c.eta) * (gamma * c.eta) * c.mass[i]
        h = wp.clamp(c.smoothing_length[i], h_min, h_max)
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
                elif it >= c.h_max_iterations:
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
        c.smoothing_length[i] = h
        if wp.static(not keep_density):
            c.density[i] = sum_w / (support * support * support)
        omega = real(1.0)
        if wp.static(adaptive):
            if outcome == CONVERGED or outcome == NOT_CONVERGED:
                omega = -sum_q_dw / (real(3.0) * sum_w)
        c.grad_h_term[i] = omega
        c.neighbour_count[i] = neighbours
        c.candidate_count[i] = candidates
        c.iterations[i] = it
        c.h_status[i] = outcome

    @wp.kernel(module="unique")
    def velocity_gradients(c: GradientContext, grid: tables):
        i = wp.tid()
        support = c.gamma * c.smoothing_length[i]
        sums, _ = search_gradients(i, grid.position[i], support, grid, GradientSums(), c)
        c.velocity_divergence[i] = sums.divergence / c.density[i]
        c.velocity_curl[i] = wp.length(sums.rotation) / c.density[i]

    @wp.kernel(module="unique")
    def count_incoming(c: GradientContext, grid: tables):
        """The partner counts of velocity_gradients alone: again after the smoothing lengths
        changed since (individual time steps give the inactive particles theirs back)."""
        i = wp.tid()
        search_incoming(i, grid.position[i], c.gamma * c.smoothing_length[i], grid, GradientSums(), c)

    @wp.func
    def interface_pair(sums: InterfaceSums, i: int, j: int, dx: vec, r2: real, support: real, c: InterfaceContext):
        out = sums
        w, _ = w_dw(wp.sqrt(r2) / support, c.norm, c.alpha2)
        volume = c.mass[j] / c.density[j] * w
        out.volume += volume
        if c.material_id[j] == c.material_id[i]:
            out.same_mass += c.mass[j] * w
            out.same_volume += volume
        else:
            out.foreign += 1
        return out

    search_interface = search_grid(real, interface_pair, InterfaceSums, InterfaceContext, True)

    @wp.kernel(module="unique")
    def interface_density(c: InterfaceContext, grid: tables):
        """One iteration of kernels/interface_density.py into c.corrected_density; the first
        finds the particles with neighbours of another material (c.at_interface), the later
        ones search only from them."""
        i = wp.tid()
        rho = c.density[i]
        if c.first == 1 or c.at_interface[i] == 1:
            support = c.gamma * c.smoothing_length[i]
            sums, _ = search_interface(i, grid.position[i], support, grid, InterfaceSums(), c)
            if sums.foreign > 0:
                rho = sums.same_mass * sums.volume / (sums.same_volume * support * support * support)
            if c.first == 1:
                c.at_interface[i] = wp.where(sums.foreign > 0, 1, 0)
        c.corrected_density[i] = rho

    return DensityKernels(solve_density, velocity_gradients, count_incoming, interface_density)
