"""Barnes-Hut gravity: a stackless walk of the octree for each particle.

A node is used as a multipole (monopole, plus quadrupole if enabled) when its cell side s
and the distance d to its centre of mass satisfy s / (d - delta) < theta, where delta is the
distance of the centre of mass from the cell's centre (the usual guard against a centre of
mass near a cell corner; delta = 0 recovers the paper's s/d < theta), the particle lies outside
the node's particle bounding box, and d is beyond the softening kernel (2.8 epsilon), where
the multipole formulas are exact Newtonian.  Otherwise the node is opened; leaves that are
opened are summed particle by particle with the spline-softened force of GADGET-2.
"""

import taichi as ti

from .types import Ints, Matrices, Reals, Vectors

SOFTENING_SUPPORT = 2.8  # spline support / Plummer-equivalent softening


@ti.func
def softened_pair(d, r2, m, softening_support):
    """Acceleration factor and potential of mass m at separation d (|d|^2 = r2), G = 1:
    acceleration = factor * d, potential = phi.  Finite at r = 0 when softened; zero there
    when unsoftened (exactly coincident point masses do not interact)."""
    factor = 0.0
    phi = 0.0
    r = ti.sqrt(r2)
    if r < softening_support:
        h_inv = 1.0 / softening_support
        u = r * h_inv
        if u < 0.5:
            factor = m * h_inv**3 * (10.666666666667 + u * u * (32.0 * u - 38.4))
            phi = m * h_inv * (-2.8 + u * u * (5.333333333333 + u * u * (6.4 * u - 9.6)))
        else:
            factor = (
                m
                * h_inv**3
                * (
                    21.333333333333
                    - 48.0 * u
                    + 38.4 * u * u
                    - 10.666666666667 * u * u * u
                    - 0.066666666667 / (u * u * u)
                )
            )
            phi = (
                m
                * h_inv
                * (-3.2 + 0.066666666667 / u + u * u * (10.666666666667 + u * (-16.0 + u * (9.6 - 2.133333333333 * u))))
            )
    elif r2 > 0.0:
        factor = m / (r2 * r)
        phi = -m / r
    return ti.math.vec2(factor, phi)


@ti.kernel
def tree_gravity(
    use_quadrupole: ti.template(),
    position: Vectors,
    mass: Reals,
    node_start: Ints,
    node_count: Ints,
    node_depth: Ints,
    node_first_child: Ints,
    node_next: Ints,
    node_mass: Reals,
    node_com: Vectors,
    node_quadrupole: Matrices,
    node_lower: Vectors,
    node_upper: Vectors,
    node_offset: Reals,
    acceleration: Vectors,
    potential: Reals,
    interactions: Ints,
    box_size: float,
    theta: float,
    constant: float,
    softening: float,
):
    softening_support = SOFTENING_SUPPORT * softening
    for i in position:
        x = position[i]
        acc = ti.math.vec3(0.0)
        phi = 0.0
        count = 0
        node = 0
        while node >= 0:
            d = node_com[node] - x
            r2 = d.dot(d)
            side = box_size / ti.cast(1 << node_depth[node], float)
            r = ti.sqrt(r2)
            inside = all(x >= node_lower[node]) and all(x <= node_upper[node])
            if side < theta * (r - node_offset[node]) and r >= softening_support and not inside:
                m = node_mass[node]
                acc += m / (r2 * r) * d
                phi -= m / r
                if ti.static(use_quadrupole):
                    qd = node_quadrupole[node] @ d
                    dqd = d.dot(qd)
                    r5 = r2 * r2 * r
                    acc += -qd / r5 + 2.5 * dqd / (r5 * r2) * d
                    phi -= 0.5 * dqd / r5
                count += 1
                node = node_next[node]
            elif node_first_child[node] < 0:
                start = node_start[node]
                for j in range(start, start + node_count[node]):
                    if j != i:
                        dj = position[j] - x
                        pair = softened_pair(dj, dj.dot(dj), mass[j], softening_support)
                        acc += pair[0] * dj
                        phi += pair[1]
                        count += 1
                node = node_next[node]
            else:
                node = node_first_child[node]
        acceleration[i] = constant * acc
        potential[i] = constant * phi
        interactions[i] = count


@ti.kernel
def direct_gravity(
    position: Vectors,
    mass: Reals,
    acceleration: Vectors,
    potential: Reals,
    constant: float,
    softening: float,
):
    """O(N^2) summation in index order, with the same softened pair as the tree."""
    softening_support = SOFTENING_SUPPORT * softening
    for i in position:
        x = position[i]
        acc = ti.math.vec3(0.0)
        phi = 0.0
        for j in range(position.shape[0]):
            if j != i:
                dj = position[j] - x
                pair = softened_pair(dj, dj.dot(dj), mass[j], softening_support)
                acc += pair[0] * dj
                phi += pair[1]
        acceleration[i] = constant * acc
        potential[i] = constant * phi
