"""SPH forces in Warp: the pair terms, partner lists and Balsara factor of
kernels/taichi/forces.py (see there for the equations)."""

import collections
import functools

import warp as wp

from . import remix as remix_kernels
from .grid import periodic_functions
from .neighbours import grid_tables, search_grid
from .sph import pair_force_terms, pass_structs


@wp.kernel
def exclusive_scan(counts: wp.array(dtype=int), offsets: wp.array(dtype=int), total: wp.array(dtype=int)):
    running = int(0)
    for i in range(counts.shape[0]):
        offsets[i] = running
        running += counts[i]
    total[0] = running


@wp.kernel
def sort_partner_lists(
    incoming_count: wp.array(dtype=int),
    incoming_offset: wp.array(dtype=int),
    incoming_fill: wp.array(dtype=int),
    incoming: wp.array(dtype=int),
    dropped: wp.array(dtype=int),
):
    j = wp.tid()
    if incoming_fill[j] > incoming_count[j]:
        wp.atomic_add(dropped, 0, incoming_fill[j] - incoming_count[j])
        incoming_fill[j] = incoming_count[j]
    start = incoming_offset[j]
    for a in range(start + 1, start + incoming_fill[j]):
        value = incoming[a]
        b = a - 1
        while b >= start and incoming[b] > value:
            incoming[b + 1] = incoming[b]
            b -= 1
        incoming[b + 1] = value


ForceKernels = collections.namedtuple("ForceKernels", "balsara_factor collect_incoming sph_forces")


@functools.cache
def kernels(real, kind: int, balsara_on: bool, switch: bool, conduction: bool, remix: bool = False) -> ForceKernels:
    """The force pass's kernels; with remix, REMIX's pair terms (kernels/warp/remix.py) and
    its context, and d rho/dt summed beside du/dt."""
    vec = wp.types.vector(3, real)
    _, _, _, minimum_image = periodic_functions(real)
    tables = grid_tables(real)
    structs = pass_structs(real)
    PartnerContext, PartnerSums = structs.PartnerContext, structs.PartnerSums
    ForceContext, ForceSums = structs.ForceContext, structs.ForceSums
    pair_terms = pair_force_terms(real, kind, switch, conduction)
    if remix:
        pair_terms = remix_kernels.pair_force_terms(real, kind)
        ForceContext = remix_kernels.remix_structs(real).ForceContext

    @wp.kernel(module="unique")
    def balsara_factor(
        divergence: wp.array(dtype=real),
        curl: wp.array(dtype=real),
        sound_speed: wp.array(dtype=real),
        smoothing_length: wp.array(dtype=real),
        factor: wp.array(dtype=real),
    ):
        i = wp.tid()
        if wp.static(balsara_on):
            div = wp.abs(divergence[i])
            denominator = div + curl[i] + real(1e-4) * sound_speed[i] / smoothing_length[i]
            factor[i] = wp.where(denominator > real(0.0), div / denominator, real(0.0))
        else:
            factor[i] = real(1.0)

    @wp.func
    def partner_pair(sums: PartnerSums, i: int, j: int, dx: vec, r2: real, support: real, c: PartnerContext):
        """i into the list of its neighbour j if j's support does not hold it."""
        out = sums
        support_j = c.gamma * c.smoothing_length[j]
        if r2 >= support_j * support_j:
            slot = wp.atomic_add(c.incoming_fill, j, 1)
            if slot < c.incoming_count[j]:
                c.incoming[c.incoming_offset[j] + slot] = i
            out.partners += 1
        return out

    search_partners = search_grid(real, partner_pair, PartnerSums, PartnerContext, False)

    @wp.kernel(module="unique")
    def collect_incoming(c: PartnerContext, grid: tables):
        i = wp.tid()
        search_partners(i, grid.position[i], c.gamma * c.smoothing_length[i], grid, PartnerSums(), c)

    @wp.func
    def force_pair(sums: ForceSums, i: int, j: int, dx: vec, r2: real, support: real, c: ForceContext):
        a, d, s, extra, alpha_j = pair_terms(i, j, dx, support, c)  # extra: del^2 u term, or d rho/dt
        out = sums
        out.acceleration += a
        out.du += d
        out.signal = wp.max(out.signal, s)
        if wp.static(conduction):
            out.laplacian += extra
            out.alpha_max = wp.max(out.alpha_max, alpha_j)
        if wp.static(remix):
            out.density_rate += extra
        return out

    search_forces = search_grid(real, force_pair, ForceSums, ForceContext, False)

    @wp.kernel(module="unique")
    def sph_forces(c: ForceContext, grid: tables):
        i = wp.tid()
        x = c.position[i]
        support_i = c.gamma * c.smoothing_length[i]
        start_sums = ForceSums()
        start_sums.signal = real(2.0) * c.sound_speed[i]
        sums, candidates = search_forces(i, x, support_i, grid, start_sums, c)
        acc = sums.acceleration
        du = sums.du
        v_sig = sums.signal
        alpha_max = wp.max(c.alpha_viscosity[i], sums.alpha_max)
        density_rate = sums.density_rate
        start = c.incoming_offset[i]
        for k in range(start, start + c.incoming_fill[i]):
            partner = c.incoming[k]
            dx = minimum_image(x - c.position[partner], c.periodic_box)
            a, d, s, extra, alpha_j = pair_terms(i, partner, dx, support_i, c)  # no del^2 u term: outside H_i
            acc += a
            du += d
            v_sig = wp.max(v_sig, s)
            alpha_max = wp.max(alpha_max, alpha_j)
            density_rate += extra
        c.acceleration_hydro[i] = acc
        c.internal_energy_rate[i] = du
        c.signal_speed[i] = v_sig
        c.candidate_count[i] = candidates + c.incoming_fill[i]
        if wp.static(conduction):
            c.internal_energy_laplacian[i] = sums.laplacian
            c.alpha_viscosity_neighbour_max[i] = alpha_max
        if wp.static(remix):
            c.density_rate[i] = density_rate

    return ForceKernels(balsara_factor, collect_incoming, sph_forces)
