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

from . import remix as remix_kernels
from .grid import NEIGHBOUR_BATCH, GridTables, minimum_image
from .neighbours import Grid, scan_list, search_grid
from .partners import append_partners
from .remix import RemixArrays
from .sph import ForcePass, SPHArrays, pair_terms
from .types import Reals


@ti.kernel
def balsara_factor(
    enabled: ti.template(),
    divergence: Reals,
    curl: Reals,
    sound_speed: Reals,
    smoothing_length: Reals,
    factor: Reals,
):
    for i in factor:
        if ti.static(enabled):
            div = ti.abs(divergence[i])
            denominator = div + curl[i] + 1e-4 * sound_speed[i] / smoothing_length[i]
            factor[i] = ti.select(denominator > 0.0, div / denominator, 0.0)
        else:
            factor[i] = 1.0


@ti.kernel
def update_switches(
    switch: ti.template(),
    conduction: ti.template(),
    arrays: SPHArrays,
    dt: float,
    gamma: float,
    alpha_max: float,
    alpha_min: float,
    decay: float,
    conduction_alpha_max: float,
    conduction_alpha_min: float,
    conduction_beta: float,
):
    """kernels/switches.py's advance_switches on the device: alpha_viscosity and
    alpha_conduction a time dt after the previous force evaluation."""
    for i in arrays.position:
        support = gamma * arrays.smoothing_length[i]
        c = arrays.sound_speed[i]
        if ti.static(switch):
            div = arrays.velocity_divergence[i]
            div_dt = 0.0
            if dt > 0.0:
                div_dt = (div - arrays.velocity_divergence_previous[i]) / dt
            source = 0.0
            if div < 0.0:
                source = support * support * ti.max(0.0, -div_dt)
            alpha_loc = 0.0
            if source > 0.0:
                alpha_loc = alpha_max * source / (c * c + source)
            alpha = arrays.alpha_viscosity[i]
            ratio = dt * decay * c / support
            if alpha_loc > alpha:
                alpha = alpha_loc
            else:
                alpha = (alpha + alpha_loc * ratio) / (1.0 + ratio)
            arrays.alpha_viscosity[i] = ti.max(alpha, alpha_min)
            arrays.velocity_divergence_previous[i] = div
        if ti.static(conduction):
            u = arrays.internal_energy_predicted[i]
            growth = 0.0
            if u > 0.0:
                growth = conduction_beta * support * arrays.internal_energy_laplacian[i] / ti.sqrt(u)
            alpha_c = arrays.alpha_conduction[i]
            decay_rate = (alpha_c - conduction_alpha_min) * arrays.signal_speed[i] / support
            alpha_c = ti.math.clamp(alpha_c + (growth - decay_rate) * dt, conduction_alpha_min, conduction_alpha_max)
            if ti.static(switch):
                viscous = 1.0 - arrays.alpha_viscosity_neighbour_max[i] / alpha_max
                alpha_c = ti.min(alpha_c, conduction_alpha_max * ti.max(viscous, 0.0))
            arrays.alpha_conduction[i] = alpha_c


@ti.func
def partner_pairs_and_signal(i, x_image, found: ti.template(), signal: ti.template(), n_found, p: ti.template()):
    """Append (j, i) for each of the first n_found neighbours j in found whose support
    does not hold i (see sph_forces), and return the largest of their signal speeds (in
    signal, as batch_terms' first loop left them).  The batch's pairs reserve their slots
    with one atomic on the shared pair counter: one per pair, from every thread on one
    cache line, took 7% of the force pass."""
    v_sig = 0.0
    partners = ti.Vector([0] * NEIGHBOUR_BATCH, dt=ti.i32)
    n_partners = 0
    for k in range(n_found):
        j = found[k]
        v_sig = ti.max(v_sig, signal[k])
        dx = x_image - p.arrays.position[j]
        support_j = p.gamma * p.arrays.smoothing_length[j]
        partners[n_partners] = j  # kept only if a partner: no branch
        n_partners += ti.select(dx.dot(dx) >= support_j * support_j, 1, 0)
    append_partners(i, partners, n_partners, p)
    return v_sig


@ti.func
def batch_terms(i, x_image, found: ti.template(), n_found, support_i, p: ti.template()):
    """Acceleration and du/dt (a vec4) summed over the first n_found neighbours in found
    (the buffer of grid.NEIGHBOUR_BATCH), their largest signal speed, and their del^2 u
    terms and largest alpha_viscosity (conduction) or d rho/dt terms (REMIX); their partner
    pairs are appended on the way.  The first loop stores the signal speeds and the second
    takes their max, so that the first vectorises."""
    terms = ti.math.vec4(0.0)
    laplacian = 0.0
    alpha_max = 0.0
    signal = ti.Vector([0.0] * NEIGHBOUR_BATCH)
    for k in range(n_found):
        j = found[k]
        a, d, s, switch_terms = p.pair(i, j, x_image - p.arrays.position[j], support_i, p)
        terms += ti.math.vec4(a, d)
        signal[k] = s
        if ti.static(p.conduction or p.remix):
            laplacian += switch_terms[0]
            alpha_max = ti.max(alpha_max, switch_terms[1])
    v_sig = partner_pairs_and_signal(i, x_image, found, signal, n_found, p)
    return terms, v_sig, ti.math.vec2(laplacian, alpha_max)


@ti.func
def force_batch(sums, i, x_image, support, found: ti.template(), n_found, before, p: ti.template()):
    """A batch's acceleration and du/dt added to sums[0:4], its largest signal speed taken
    into sums[4]; with p.conduction its del^2 u terms added to sums[5] and its largest
    alpha_viscosity taken into sums[6], under REMIX its d rho/dt added to sums[5]; its
    partner pairs appended (batch_terms)."""
    terms, signal, switch_terms = batch_terms(i, x_image, found, n_found, support, p)
    return ti.Vector(
        [
            sums[0] + terms[0],
            sums[1] + terms[1],
            sums[2] + terms[2],
            sums[3] + terms[3],
            ti.max(sums[4], signal),
            sums[5] + switch_terms[0],
            ti.max(sums[6], switch_terms[1]),
        ]
    )


@ti.func
def active_partner_batch(sums, i, x_image, support, found: ti.template(), n_found, before, p: ti.template()):
    """For a particle that is not active: only the partner pairs (j, i) of the active
    neighbours j whose support does not hold i, which those need from i's side."""
    partners = ti.Vector([0] * NEIGHBOUR_BATCH, dt=ti.i32)
    n_partners = 0
    for k in range(n_found):
        j = found[k]
        dx = x_image - p.arrays.position[j]
        support_j = p.gamma * p.arrays.smoothing_length[j]
        partners[n_partners] = j  # kept only if an active partner: no branch
        n_partners += ti.select(dx.dot(dx) >= support_j * support_j and p.arrays.active[j] != 0, 1, 0)
    append_partners(i, partners, n_partners, p)
    return sums


@ti.func
def active_in_cube(counts: ti.template(), origin, cell_size, x, half_side):
    """The active particles in the coarse cells that the cube of half side half_side around
    x touches, from the summed-area table counts (counts[a, b, c]: those in the cells below
    a, b, c along each axis); none where the cube misses the coarse grid (the cell indices
    are compared as floats, so a far particle's do not overflow)."""
    cells = counts.shape[0] - 1
    lo_cell = (x - half_side - origin) / cell_size
    hi_cell = (x + half_side - origin) / cell_size
    total = 0
    if hi_cell.min() >= 0.0 and lo_cell.max() < cells:
        lo = ti.cast(ti.floor(ti.math.clamp(lo_cell, 0.0, cells - 1.0)), ti.i32)
        hi = ti.cast(ti.floor(ti.math.clamp(hi_cell, 0.0, cells - 1.0)), ti.i32) + 1
        total = (
            counts[hi[0], hi[1], hi[2]]
            - counts[lo[0], hi[1], hi[2]]
            - counts[hi[0], lo[1], hi[2]]
            - counts[hi[0], hi[1], lo[2]]
            + counts[lo[0], lo[1], hi[2]]
            + counts[lo[0], hi[1], lo[2]]
            + counts[hi[0], lo[1], lo[2]]
            - counts[lo[0], lo[1], lo[2]]
        )
    return total


def force_pass(kind, switch, conduction, remix, arrays, remix_state, parameters):
    """The ForcePass of a kernel's arguments (parameters: gamma, norm, alpha2, the
    viscosity's alpha and beta, and REMIX's 1 / eta), evaluated with ti.static."""
    pair = remix_kernels.pair_terms if remix else pair_terms
    state = remix_state if remix else None
    return ForcePass(kind, switch, conduction, arrays, *parameters[:5], pair, remix, state, parameters[5])


@ti.kernel
def sph_forces(
    kind: ti.template(),
    use_list: ti.template(),
    switch: ti.template(),
    conduction: ti.template(),
    remix: ti.template(),
    active_only: ti.template(),
    arrays: SPHArrays,
    remix_state: RemixArrays,
    tables: GridTables,
    periodic_box: ti.math.vec3,
    list_capacity: ti.i32,
    active_cells: ti.types.ndarray(dtype=ti.i32, ndim=3),
    cells_origin: ti.math.vec3,
    cell_size: float,
    gamma: float,
    norm: float,
    alpha2: float,
    viscosity_alpha: float,
    viscosity_beta: float,
    eta_crit: float,
):
    """The pair terms of every neighbour inside i's own support, found in the grid.  A
    neighbour j whose support does not hold i (r_ij >= H_j) will not find i in its own
    search, so the pair (j, i) is appended to partner_pairs (while it has room: pair_total
    counts them all) and incoming_count[j] counts it (both zero on entry); partner_forces
    adds those terms.  The two tests use one r_ij, so every pair is taken exactly once from
    each side.  The neighbours come from the shared loop (neighbours.py) in batches.  With
    use_list, a particle whose neighbours the density pass listed (all of them: at most
    list_capacity) takes them from the list, in the order of the search, instead of
    searching again.  With active_only, a particle that is not active keeps its values and
    only appends the pairs its active partners need (active_partner_batch), and searches
    only if the cube around its support holds an active particle (active_cells: counts of
    active particles on a coarse grid, summed over every corner box, as a summed-area
    table; one cell holds every particle when the filter is off)."""
    grid = ti.static(Grid(tables, periodic_box))
    parameters = ti.static((gamma, norm, alpha2, viscosity_alpha, viscosity_beta, eta_crit))
    p = ti.static(force_pass(kind, switch, conduction, remix, arrays, remix_state, parameters))
    for i in arrays.position:
        x = arrays.position[i]
        support_i = gamma * arrays.smoothing_length[i]
        if ti.static(active_only):
            if arrays.active[i] == 0:
                if active_in_cube(active_cells, cells_origin, cell_size, x, support_i) > 0:
                    search_grid(i, x, support_i, grid, False, active_partner_batch, ti.Vector([0.0]), p)
                continue
        # acceleration, du/dt, signal speed; del^2 u and the neighbours' largest alpha_viscosity
        sums = ti.Vector([0.0, 0.0, 0.0, 0.0, 2.0 * arrays.sound_speed[i], 0.0, 0.0])
        candidates = 0
        listed = False
        if ti.static(use_list):
            if arrays.neighbour_count[i] <= list_capacity:
                listed = True
                candidates = arrays.neighbour_count[i]
                start = i * list_capacity
                sums, _ = scan_list(
                    i, x, support_i, arrays.neighbour_list, start, candidates, grid, False, force_batch, sums, p
                )
        if not listed:
            sums, _, candidates = search_grid(i, x, support_i, grid, False, force_batch, sums, p)
        arrays.acceleration_hydro[i] = ti.math.vec3(sums[0], sums[1], sums[2])
        arrays.internal_energy_rate[i] = sums[3]
        arrays.signal_speed[i] = sums[4]
        arrays.candidate_count[i] = candidates
        if ti.static(conduction):
            arrays.internal_energy_laplacian[i] = sums[5]
            arrays.alpha_viscosity_neighbour_max[i] = ti.max(arrays.alpha_viscosity[i], sums[6])
        if ti.static(remix):
            remix_state.density_rate[i] = sums[5]


@ti.kernel
def partner_forces(
    kind: ti.template(),
    switch: ti.template(),
    conduction: ti.template(),
    remix: ti.template(),
    active_only: ti.template(),
    arrays: SPHArrays,
    remix_state: RemixArrays,
    periodic_box: ti.math.vec3,
    gamma: float,
    norm: float,
    alpha2: float,
    viscosity_alpha: float,
    viscosity_beta: float,
    eta_crit: float,
):
    """Add to each particle the pair terms of its listed partners (list_partners), whose
    larger support holds it, after those of its own neighbours (with active_only, to the
    active particles alone)."""
    parameters = ti.static((gamma, norm, alpha2, viscosity_alpha, viscosity_beta, eta_crit))
    p = ti.static(force_pass(kind, switch, conduction, remix, arrays, remix_state, parameters))
    for i in arrays.position:
        if ti.static(active_only):
            if arrays.active[i] == 0:
                continue
        x = arrays.position[i]
        support_i = gamma * arrays.smoothing_length[i]
        acc = arrays.acceleration_hydro[i]
        du_dt = arrays.internal_energy_rate[i]
        v_sig = arrays.signal_speed[i]
        alpha_max = 0.0
        drho_dt = 0.0
        start = arrays.incoming_offset[i]
        for k in range(start, start + arrays.incoming_count[i]):
            partner = arrays.incoming[k]
            dx = minimum_image(x - arrays.position[partner], periodic_box)
            a, d, s, switch_terms = p.pair(i, partner, dx, support_i, p)
            acc += a
            du_dt += d
            v_sig = ti.max(v_sig, s)
            alpha_max = ti.max(alpha_max, switch_terms[1])  # (a partner is outside H_i: no del^2 u term)
            drho_dt += switch_terms[0]  # (REMIX's d rho/dt; zero otherwise)
        arrays.acceleration_hydro[i] = acc
        arrays.internal_energy_rate[i] = du_dt
        arrays.signal_speed[i] = v_sig
        if ti.static(remix):
            remix_state.density_rate[i] += drho_dt
        if ti.static(conduction):
            arrays.alpha_viscosity_neighbour_max[i] = ti.max(arrays.alpha_viscosity_neighbour_max[i], alpha_max)
        arrays.candidate_count[i] += arrays.incoming_count[i]
