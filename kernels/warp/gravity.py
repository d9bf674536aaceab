"""Barnes-Hut tree walk and direct summation in Warp (as kernels/taichi/gravity.py)."""

import functools

import warp as wp

SOFTENING_SUPPORT = 2.8


@functools.cache
def kernels(real, use_quadrupole: bool):
    vec = wp.types.vector(3, real)
    mat = wp.types.matrix((3, 3), real)

    @wp.func
    def softened_pair(d: vec, r2: real, m: real, softening_support: real):
        factor = real(0.0)
        phi = real(0.0)
        r = wp.sqrt(r2)
        if r < softening_support:
            h_inv = real(1.0) / softening_support
            u = r * h_inv
            h_inv3 = h_inv * h_inv * h_inv
            if u < real(0.5):
                factor = m * h_inv3 * (real(10.666666666667) + u * u * (real(32.0) * u - real(38.4)))
                phi = m * h_inv * (real(-2.8) + u * u * (real(5.333333333333) + u * u * (real(6.4) * u - real(9.6))))
            else:
                factor = m * h_inv3 * (
                    real(21.333333333333) - real(48.0) * u + real(38.4) * u * u - real(10.666666666667) * u * u * u
                    - real(0.066666666667) / (u * u * u)
                )  # fmt: skip
                phi = m * h_inv * (
                    real(-3.2) + real(0.066666666667) / u
                    + u * u * (real(10.666666666667) + u * (real(-16.0) + u * (real(9.6) - real(2.133333333333) * u)))
                )  # fmt: skip
        elif r2 > real(0.0):
            factor = m / (r2 * r)
            phi = -m / r
        return factor, phi

    @wp.kernel(module="unique")
    def tree_gravity(
        position: wp.array(dtype=vec), mass: wp.array(dtype=real), node_start: wp.array(dtype=int),
        node_count: wp.array(dtype=int), node_depth: wp.array(dtype=int), node_first_child: wp.array(dtype=int),
        node_next: wp.array(dtype=int), node_mass: wp.array(dtype=real), node_com: wp.array(dtype=vec),
        node_quadrupole: wp.array(dtype=mat), node_lower: wp.array(dtype=vec), node_upper: wp.array(dtype=vec),
        node_offset: wp.array(dtype=real), acceleration: wp.array(dtype=vec), potential: wp.array(dtype=real),
        interactions: wp.array(dtype=int), box_size: real, theta: real, constant: real, softening: real,
    ):  # fmt: skip
        i = wp.tid()
        softening_support = real(SOFTENING_SUPPORT) * softening
        x = position[i]
        acc = vec(real(0.0))
        phi = real(0.0)
        count = int(0)
        node = int(0)
        while node >= 0:
            d = node_com[node] - x
            r2 = wp.dot(d, d)
            side = box_size / real(1 << node_depth[node])
            r = wp.sqrt(r2)
            lower = node_lower[node]
            upper = node_upper[node]
            inside = (
                x[0] >= lower[0]
                and x[1] >= lower[1]
                and x[2] >= lower[2]
                and x[0] <= upper[0]
                and x[1] <= upper[1]
                and x[2] <= upper[2]
            )
            if side < theta * (r - node_offset[node]) and r >= softening_support and not inside:
                m = node_mass[node]
                acc += m / (r2 * r) * d
                phi -= m / r
                if wp.static(use_quadrupole):
                    qd = node_quadrupole[node] * d
                    dqd = wp.dot(d, qd)
                    r5 = r2 * r2 * r
                    acc += -qd / r5 + real(2.5) * dqd / (r5 * r2) * d
                    phi -= real(0.5) * dqd / r5
                count += 1
                node = node_next[node]
            elif node_first_child[node] < 0:
                start = node_start[node]
                for j in range(start, start + node_count[node]):
                    if j != i:
                        dj = position[j] - x
                        f, p = softened_pair(dj, wp.dot(dj, dj), mass[j], softening_support)
                        acc += f * dj
                        phi += p
                        count += 1
                node = node_next[node]
            else:
                node = node_first_child[node]
        acceleration[i] = constant * acc
        potential[i] = constant * phi
        interactions[i] = count

    @wp.kernel(module="unique")
    def direct_gravity(
        position: wp.array(dtype=vec),
        mass: wp.array(dtype=real),
        acceleration: wp.array(dtype=vec),
        potential: wp.array(dtype=real),
        constant: real,
        softening: real,
    ):
        i = wp.tid()
        softening_support = real(SOFTENING_SUPPORT) * softening
        x = position[i]
        acc = vec(real(0.0))
        phi = real(0.0)
        for j in range(position.shape[0]):
            if j != i:
                dj = position[j] - x
                f, p = softened_pair(dj, wp.dot(dj, dj), mass[j], softening_support)
                acc += f * dj
                phi += p
        acceleration[i] = constant * acc
        potential[i] = constant * phi

    return tree_gravity, direct_gravity
