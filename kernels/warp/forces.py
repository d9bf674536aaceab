"""SPH forces in Warp: the pair terms, partner lists and Balsara factor of
kernels/taichi/forces.py (see there for the equations)."""

import functools

import warp as wp

from .grid import periodic_functions
from .neighbours import grid_builder, search_grid
from .sph import pair_force_terms


@wp.kernel
def exclusive_scan(counts: wp.array(dtype=int), offsets: wp.array(dtype=int), total: wp.array(dtype=int)):
    running = int(0)
    for i in range(counts.shape[0]):
        offsets[i] = running
        running += counts[i]
    total[0] = running


@wp.kernel
def sort_partner_lists(
    incoming_count: wp.array(dtype=int), incoming_offset: wp.array(dtype=int), incoming_fill: wp.array(dtype=int),
    incoming: wp.array(dtype=int), dropped: wp.array(dtype=int),
):  # fmt: skip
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


@functools.cache
def pass_types(real):
    """The structs of the force passes for one precision: what their pair functions read,
    and what they sum."""
    vec = wp.types.vector(3, real)

    @wp.struct
    class PartnerContext:
        smoothing_length: wp.array(dtype=real)
        incoming_count: wp.array(dtype=int)
        incoming_offset: wp.array(dtype=int)
        incoming_fill: wp.array(dtype=int)
        incoming: wp.array(dtype=int)
        gamma: real

    @wp.struct
    class PartnerSums:
        partners: int

    @wp.struct
    class ForceContext:
        position: wp.array(dtype=vec)
        velocity: wp.array(dtype=vec)
        mass: wp.array(dtype=real)
        smoothing_length: wp.array(dtype=real)
        density: wp.array(dtype=real)
        pressure: wp.array(dtype=real)
        sound_speed: wp.array(dtype=real)
        grad_h_term: wp.array(dtype=real)
        balsara: wp.array(dtype=real)
        gamma: real
        norm: real
        alpha2: real
        viscosity_alpha: real
        viscosity_beta: real

    @wp.struct
    class ForceSums:
        acceleration: vec
        du: real
        signal: real

    return PartnerContext, PartnerSums, ForceContext, ForceSums


@functools.cache
def kernels(real, kind: int, balsara_on: bool):
    vec = wp.types.vector(3, real)
    pair_terms = pair_force_terms(real, kind)
    _, _, _, minimum_image = periodic_functions(real)
    make_grid = grid_builder(real)
    PartnerContext, PartnerSums, ForceContext, ForceSums = pass_types(real)

    @wp.kernel(module="unique")
    def balsara_factor(
        divergence: wp.array(dtype=real), curl: wp.array(dtype=real), sound_speed: wp.array(dtype=real),
        smoothing_length: wp.array(dtype=real), factor: wp.array(dtype=real),
    ):  # fmt: skip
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
    def collect_incoming(
        position: wp.array(dtype=vec), smoothing_length: wp.array(dtype=real), incoming_count: wp.array(dtype=int),
        incoming_offset: wp.array(dtype=int), incoming_fill: wp.array(dtype=int), incoming: wp.array(dtype=int),
        table_key: wp.array(dtype=wp.uint64), table_range: wp.array(dtype=wp.vec2i), levels: wp.array(dtype=int),
        origin: wp.vec3d, scale: wp.float64, periodic_box: vec, gamma: real,
    ):  # fmt: skip
        i = wp.tid()
        grid = make_grid(position, table_key, table_range, levels, origin, scale, periodic_box)
        c = PartnerContext()
        c.smoothing_length = smoothing_length
        c.incoming_count = incoming_count
        c.incoming_offset = incoming_offset
        c.incoming_fill = incoming_fill
        c.incoming = incoming
        c.gamma = gamma
        search_partners(i, position[i], gamma * smoothing_length[i], grid, PartnerSums(), c)

    @wp.func
    def force_pair(sums: ForceSums, i: int, j: int, dx: vec, r2: real, support: real, c: ForceContext):
        a, d, s = pair_terms(
            i, j, dx, support, c.position, c.velocity, c.mass, c.smoothing_length, c.density, c.pressure,
            c.sound_speed, c.grad_h_term, c.balsara, c.gamma, c.norm, c.alpha2, c.viscosity_alpha, c.viscosity_beta,
        )  # fmt: skip
        out = sums
        out.acceleration += a
        out.du += d
        out.signal = wp.max(out.signal, s)
        return out

    search_forces = search_grid(real, force_pair, ForceSums, ForceContext, False)

    @wp.kernel(module="unique")
    def sph_forces(
        position: wp.array(dtype=vec), velocity: wp.array(dtype=vec), mass: wp.array(dtype=real),
        smoothing_length: wp.array(dtype=real), density: wp.array(dtype=real), pressure: wp.array(dtype=real),
        sound_speed: wp.array(dtype=real), grad_h_term: wp.array(dtype=real), balsara: wp.array(dtype=real),
        incoming_offset: wp.array(dtype=int), incoming_fill: wp.array(dtype=int), incoming: wp.array(dtype=int),
        acceleration: wp.array(dtype=vec), internal_energy_rate: wp.array(dtype=real), signal_speed: wp.array(dtype=real),
        candidate_count: wp.array(dtype=int), table_key: wp.array(dtype=wp.uint64), table_range: wp.array(dtype=wp.vec2i),
        levels: wp.array(dtype=int), origin: wp.vec3d, scale: wp.float64, periodic_box: vec, gamma: real, norm: real,
        alpha2: real, viscosity_alpha: real, viscosity_beta: real,
    ):  # fmt: skip
        i = wp.tid()
        grid = make_grid(position, table_key, table_range, levels, origin, scale, periodic_box)
        c = ForceContext()
        c.position = position
        c.velocity = velocity
        c.mass = mass
        c.smoothing_length = smoothing_length
        c.density = density
        c.pressure = pressure
        c.sound_speed = sound_speed
        c.grad_h_term = grad_h_term
        c.balsara = balsara
        c.gamma = gamma
        c.norm = norm
        c.alpha2 = alpha2
        c.viscosity_alpha = viscosity_alpha
        c.viscosity_beta = viscosity_beta
        x = position[i]
        support_i = gamma * smoothing_length[i]
        start_sums = ForceSums()
        start_sums.signal = real(2.0) * sound_speed[i]
        sums, candidates = search_forces(i, x, support_i, grid, start_sums, c)
        acc = sums.acceleration
        du = sums.du
        v_sig = sums.signal
        start = incoming_offset[i]
        for k in range(start, start + incoming_fill[i]):
            partner = incoming[k]
            a, d, s = pair_terms(
                i, partner, minimum_image(x - position[partner], periodic_box), support_i, position, velocity, mass, smoothing_length, density, pressure, sound_speed,
                grad_h_term, balsara, gamma, norm, alpha2, viscosity_alpha, viscosity_beta,
            )  # fmt: skip
            acc += a
            du += d
            v_sig = wp.max(v_sig, s)
        acceleration[i] = acc
        internal_energy_rate[i] = du
        signal_speed[i] = v_sig
        candidate_count[i] = candidates + incoming_fill[i]

    return balsara_factor, collect_incoming, sph_forces
