"""SPH density and smoothing length (gather; each particle sums its own neighbours).

The smoothing length solves  sum_j m_j w(r_ij / H) = (gamma eta)^3 m_i,  i.e.
h = eta (m / rho)^(1/3), with H = gamma h.  The left side never decreases with h, so a
Newton iteration kept inside a bracket (bisection when Newton leaves it) always
converges; the evaluation at the accepted h gives rho, so no extra pass is needed.  Each
evaluation also sums the velocity differences, so the accepted one gives div v and
|curl v| (for the Balsara switch) without a pass of their own.  The neighbours come from
the shared loop (neighbours.search_grid) in batches; density_batch is what this pass adds.
"""

import taichi as ti

from ..interface import AT_H_MAX, AT_H_MIN, CONVERGED, NOT_CONVERGED
from .grid import GridTables
from .neighbours import Grid, search_grid
from .sph import DensityPass, SPHArrays, kernel_w_dw, neighbour_sums
from .types import Ints, Reals


@ti.func
def store_found(i, found: ti.template(), n_found, stored, neighbour_list: ti.template(), list_capacity):
    """Append the first n_found entries of found to i's neighbour list, which holds stored."""
    for k in range(ti.min(n_found, list_capacity - stored)):
        neighbour_list[i * list_capacity + stored + k] = found[k]


@ti.func
def density_batch(sums, i, x_image, support, found: ti.template(), n_found, before, p: ti.template()):
    """A batch's density and velocity-gradient terms added to sums (as neighbour_sums);
    with p.store, the batch appended to i's neighbour list."""
    sums += neighbour_sums(found, n_found, x_image, p.arrays.velocity_predicted[i], support, p)
    if ti.static(p.store):
        store_found(i, found, n_found, before, p.arrays.neighbour_list, p.list_capacity)
    return sums


@ti.func
def density_sums(i, support, grid: ti.template(), p: ti.template()):
    """The density and velocity-gradient sums over the neighbours of i within support:
    sum_j m_j w(q), sum_j m_j q dw/dq, sum_j m_j (dw/dq / q) (v_i - v_j) . (x_i - x_j)
    (= -H^5 rho div v), the same with the cross product (= H^5 rho curl v), the number of
    neighbours and of candidates.  If p.store, the first list_capacity neighbours found
    (candidates in scan order) are written to the neighbour list from i * list_capacity."""
    zero = ti.Vector([0.0] * 6)
    sums, neighbours, candidates = search_grid(i, p.arrays.position[i], support, grid, True, density_batch, zero, p)
    return (
        ti.math.vec2(sums[0], sums[1]),
        sums[2],
        ti.math.vec3(sums[3], sums[4], sums[5]),
        ti.math.ivec2(neighbours, candidates),
    )


@ti.kernel
def solve_density(
    kind: ti.template(),
    adaptive: ti.template(),
    store: ti.template(),
    active_only: ti.template(),
    keep_density: ti.template(),
    arrays: SPHArrays,
    tables: GridTables,
    periodic_box: ti.math.vec3,
    list_capacity: ti.i32,
    gamma: float,
    norm: float,
    alpha2: float,
    eta: float,
    h_min: float,
    h_max: float,
    tolerance: float,
    max_iterations: ti.i32,
):
    """Solve each particle's smoothing length (the bracketed Newton iteration above) and
    store its density, Omega, div v and |curl v|, with the neighbour and candidate counts,
    the iterations, the outcome and the largest support searched; with store, list its
    neighbours for the force pass.  With active_only, a particle that is not active keeps
    everything (and counts no iterations or candidates).  With keep_density (an evolved
    density: REMIX), the density is not replaced by the kernel sum, which sets h alone, and
    div v and |curl v| are those of the kept density."""
    grid = ti.static(Grid(tables, periodic_box))
    p = ti.static(DensityPass(kind, store, arrays, norm, alpha2, list_capacity))
    for i in arrays.position:
        if ti.static(active_only):
            if arrays.active[i] == 0:
                arrays.iterations[i] = 0
                arrays.candidate_count[i] = 0
                arrays.h_status[i] = CONVERGED
                continue
        target = (gamma * eta) ** 3 * arrays.mass[i]
        h = ti.math.clamp(arrays.smoothing_length[i], h_min, h_max)
        lo = h_min
        hi = h_max
        lo_evaluated = False
        hi_evaluated = False
        last_step = ti.math.inf
        outcome = NOT_CONVERGED
        sums, divergence_sum, rotation_sum, counts = density_sums(i, gamma * h, grid, p)
        searched = gamma * h
        it = 1
        if ti.static(not adaptive):
            outcome = CONVERGED
        else:
            while outcome == NOT_CONVERGED:
                excess = sums[0] - target  # increases with h
                if excess < 0.0 and h >= h_max:
                    outcome = AT_H_MAX
                elif excess > 0.0 and h <= h_min:
                    outcome = AT_H_MIN
                else:
                    if excess > 0.0:
                        hi = h
                        hi_evaluated = True
                    else:
                        lo = h
                        lo_evaluated = True
                    slope = -sums[1] / h  # d(excess)/dh >= 0
                    h_new = h
                    if slope > 0.0:
                        h_new = ti.math.clamp(h - excess / slope, 0.5 * h, 2.0 * h)
                    else:  # only the particle itself inside the support
                        h_new = ti.select(excess < 0.0, 2.0 * h, 0.5 * h)
                    bracketed = lo_evaluated and hi_evaluated
                    if ti.abs(h_new - h) <= tolerance * h or (bracketed and hi - lo <= tolerance * h):
                        outcome = CONVERGED
                    elif it >= max_iterations:
                        break
                    else:
                        # Newton inside the bracket while it converges fast; else bisection
                        # (needed where the kernel is cut off, as the Gaussian's, and the
                        # sum jumps).  An unevaluated bound is tried before bisecting to it.
                        if h_new >= hi:
                            h_new = ti.select(hi_evaluated, 0.5 * (lo + hi), hi)
                        elif h_new <= lo:
                            h_new = ti.select(lo_evaluated, 0.5 * (lo + hi), lo)
                        elif bracketed and ti.abs(h_new - h) > 0.5 * last_step:
                            h_new = 0.5 * (lo + hi)
                        last_step = ti.abs(h_new - h)
                        h = h_new
                        sums, divergence_sum, rotation_sum, counts = density_sums(i, gamma * h, grid, p)
                        searched = ti.max(searched, gamma * h)
                        it += 1
        support = gamma * h
        arrays.smoothing_length[i] = h
        rho = sums[0] / (support * support * support)
        if ti.static(keep_density):
            rho = arrays.density[i]
        else:
            arrays.density[i] = rho
        # Omega = 1 + h/(3 rho) d rho/dh; exactly 1 where h does not follow rho.
        omega = 1.0
        if ti.static(adaptive):
            if outcome == CONVERGED or outcome == NOT_CONVERGED:
                omega = -sums[1] / (3.0 * sums[0])
        arrays.grad_h_term[i] = omega
        gradient_scale = 1.0 / (support**5 * rho)  # grad W = (dw/dq / q) dx / H^5
        arrays.velocity_divergence[i] = -divergence_sum * gradient_scale
        arrays.velocity_curl[i] = rotation_sum.norm() * gradient_scale
        arrays.neighbour_count[i] = counts[0]
        arrays.candidate_count[i] = counts[1]
        arrays.iterations[i] = it
        arrays.h_status[i] = outcome
        arrays.searched_support[i] = searched


@ti.func
def interface_batch(sums, i, x_image, support, found: ti.template(), n_found, before, p: ti.template()):
    """A batch's terms of the interface density (interface_density), added to sums:
    sum m_j w over the neighbours of i's own material, sum V_j w over them and over all,
    and the number of neighbours of other materials."""
    material = p.arrays.material_id[i]
    for k in range(n_found):
        j = found[k]
        dx = x_image - p.arrays.position[j]
        w = kernel_w_dw(p.kind, ti.sqrt(dx.dot(dx)) / support, p.norm, p.alpha2)[0]
        m_j = p.arrays.mass[j]
        volume = m_j / p.arrays.density[j] * w
        same = ti.select(p.arrays.material_id[j] == material, 1.0, 0.0)
        sums += ti.Vector([same * m_j * w, same * volume, volume, 1.0 - same])
    return sums


@ti.kernel
def interface_density(
    kind: ti.template(),
    first: ti.template(),
    arrays: SPHArrays,
    tables: GridTables,
    periodic_box: ti.math.vec3,
    gamma: float,
    norm: float,
    alpha2: float,
    corrected: Reals,
    at_interface: Ints,
):
    """One iteration of the interface density (kernels/interface_density.py): corrected[i]
    from the densities in arrays.density, for each particle with neighbours of another
    material; the others keep theirs.  The first iteration finds those particles
    (at_interface[i] = 1), the later ones search only from them."""
    grid = ti.static(Grid(tables, periodic_box))
    p = ti.static(DensityPass(kind, False, arrays, norm, alpha2, 0))
    for i in arrays.position:
        rho = arrays.density[i]
        searched = True
        if ti.static(not first):
            searched = at_interface[i] == 1
        if searched:
            support = gamma * arrays.smoothing_length[i]
            zero = ti.Vector([0.0] * 4)
            sums, _, _ = search_grid(i, arrays.position[i], support, grid, True, interface_batch, zero, p)
            if sums[3] > 0.0:
                rho = sums[0] * sums[2] / (sums[1] * support * support * support)
            if ti.static(first):
                at_interface[i] = ti.select(sums[3] > 0.0, 1, 0)
        corrected[i] = rho
