"""SPH forces in Warp: the pair terms, partner lists and Balsara factor of
kernels/taichi/forces.py (see there for the equations)."""

import functools

import warp as wp

from .density import smoothing_kernel, to_f64
from .grid import box_cell_count, cell_particles, periodic_functions, search_box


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
def kernels(real, kind: int, balsara_on: bool):
    vec = wp.types.vector(3, real)
    w_dw = smoothing_kernel(real, kind)
    as_f64 = to_f64(real)
    image_offsets, image_count, image_shift, minimum_image = periodic_functions(real)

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

    @wp.kernel(module="unique")
    def collect_incoming(
        position: wp.array(dtype=vec), smoothing_length: wp.array(dtype=real), incoming_count: wp.array(dtype=int),
        incoming_offset: wp.array(dtype=int), incoming_fill: wp.array(dtype=int), incoming: wp.array(dtype=int),
        table_key: wp.array(dtype=wp.uint64), table_range: wp.array(dtype=wp.vec2i), levels: wp.array(dtype=int),
        origin: wp.vec3d, scale: wp.float64, periodic_box: vec, gamma: real,
    ):  # fmt: skip
        i = wp.tid()
        x = position[i]
        support = gamma * smoothing_length[i]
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
                        support_j = gamma * smoothing_length[j]
                        if r2 < support * support and r2 > real(0.0) and r2 >= support_j * support_j:
                            slot = wp.atomic_add(incoming_fill, j, 1)
                            if slot < incoming_count[j]:
                                incoming[incoming_offset[j] + slot] = i

    @wp.func
    def pair_terms(
        i: int, j: int, dx: vec, support_i: real, position: wp.array(dtype=vec), velocity: wp.array(dtype=vec),
        mass: wp.array(dtype=real), smoothing_length: wp.array(dtype=real), density: wp.array(dtype=real),
        pressure: wp.array(dtype=real), sound_speed: wp.array(dtype=real), grad_h_term: wp.array(dtype=real),
        balsara: wp.array(dtype=real), gamma: real, norm: real, alpha2: real, viscosity_alpha: real, viscosity_beta: real,
    ):  # fmt: skip
        r2 = wp.dot(dx, dx)
        r = wp.sqrt(r2)
        h_i = smoothing_length[i]
        h_j = smoothing_length[j]
        support_j = gamma * h_j
        w_i, dw_i = w_dw(r / support_i, norm, alpha2)
        w_j, dw_j = w_dw(r / support_j, norm, alpha2)
        dw_i = dw_i / (support_i * support_i * support_i * support_i)
        dw_j = dw_j / (support_j * support_j * support_j * support_j)
        unit = dx / r
        rho_i = density[i]
        rho_j = density[j]
        a_i = pressure[i] / (grad_h_term[i] * rho_i * rho_i)
        a_j = pressure[j] / (grad_h_term[j] * rho_j * rho_j)
        w = wp.dot(velocity[i] - velocity[j], unit)
        m_j = mass[j]
        c_i = sound_speed[i]
        c_j = sound_speed[j]
        acc = -m_j * (a_i * dw_i + a_j * dw_j) * unit
        du = m_j * a_i * w * dw_i
        if w < real(0.0):
            h_ij = real(0.5) * (h_i + h_j)
            mu = h_ij * w * r / (r2 + real(0.01) * h_ij * h_ij)
            visc = (-viscosity_alpha * real(0.5) * (c_i + c_j) * mu + viscosity_beta * mu * mu) / (
                real(0.5) * (rho_i + rho_j)
            )
            visc *= real(0.5) * (balsara[i] + balsara[j])
            mean_dw = real(0.5) * (dw_i + dw_j)
            acc -= m_j * visc * mean_dw * unit
            du += real(0.5) * m_j * visc * w * mean_dw
        return acc, du, c_i + c_j - real(3.0) * wp.min(w, real(0.0))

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
        x = position[i]
        support_i = gamma * smoothing_length[i]
        acc = vec(real(0.0))
        du = real(0.0)
        v_sig = real(2.0) * sound_speed[i]
        candidates = int(0)
        offsets = image_offsets(x, support_i, periodic_box)
        for image in range(image_count(periodic_box)):
            shift, valid = image_shift(image, offsets)
            if valid:
                x_image = x + shift
                box = search_box(as_f64(x_image), wp.float64(support_i), origin, scale, levels)
                for c in range(box_cell_count(box)):
                    cell = cell_particles(box, c, table_key, table_range, levels)
                    for j in range(cell[0], cell[1]):
                        dx = x_image - position[j]
                        r2 = wp.dot(dx, dx)
                        candidates += 1
                        if r2 < support_i * support_i and r2 > real(0.0):
                            a, d, s = pair_terms(
                                i, j, dx, support_i, position, velocity, mass, smoothing_length, density, pressure, sound_speed,
                                grad_h_term, balsara, gamma, norm, alpha2, viscosity_alpha, viscosity_beta,
                            )  # fmt: skip
                            acc += a
                            du += d
                            v_sig = wp.max(v_sig, s)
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
