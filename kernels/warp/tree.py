"""Octree build and multipole moments in Warp: node for node the tree of
kernels/taichi/tree.py (see there), so gravity agrees between backends to rounding."""

import functools

import warp as wp

from ..keys import BITS_PER_AXIS
from .grid import unmorton

DEPTH_MAX = wp.constant(BITS_PER_AXIS)


@wp.func
def digit(key: wp.uint64, depth: int) -> int:
    return int((key >> wp.uint64(3 * (DEPTH_MAX - 1 - depth))) & wp.uint64(7))


@wp.func
def octant_start(keys: wp.array(dtype=wp.uint64), start: int, end: int, depth: int, octant: int) -> int:
    lo = int(start)
    hi = int(end)
    while lo < hi:
        mid = (lo + hi) // 2
        if digit(keys[mid], depth) < octant:
            lo = mid + 1
        else:
            hi = mid
    return lo


@wp.kernel
def set_root(
    node_start: wp.array(dtype=int),
    node_count: wp.array(dtype=int),
    node_parent_count: wp.array(dtype=int),
    node_depth: wp.array(dtype=int),
    node_next: wp.array(dtype=int),
    n: int,
):
    node_start[0] = 0
    node_count[0] = n
    node_parent_count[0] = 2147483647
    node_depth[0] = 0
    node_next[0] = -1


@wp.kernel
def count_children(
    keys: wp.array(dtype=wp.uint64), node_start: wp.array(dtype=int), node_count: wp.array(dtype=int),
    node_depth: wp.array(dtype=int), node_child_count: wp.array(dtype=int), begin: int, leaf_size: int,
):  # fmt: skip
    n = begin + wp.tid()
    start = node_start[n]
    stop = start + node_count[n]
    children = int(0)
    if node_count[n] > leaf_size:
        depth = node_depth[n]
        first = keys[start]
        last = keys[stop - 1]
        while depth < DEPTH_MAX and digit(first, depth) == digit(last, depth):
            depth += 1
        node_depth[n] = depth
        if depth < DEPTH_MAX:
            for octant in range(digit(first, depth), digit(last, depth) + 1):
                if octant_start(keys, start, stop, depth, octant) < octant_start(keys, start, stop, depth, octant + 1):
                    children += 1
    node_child_count[n] = children


@wp.kernel
def assign_children(
    node_child_count: wp.array(dtype=int),
    node_first_child: wp.array(dtype=int),
    begin: int,
    end: int,
    next_free: wp.array(dtype=int),
):
    free = int(end)
    for n in range(begin, end):
        node_first_child[n] = wp.where(node_child_count[n] > 0, free, -1)
        free += node_child_count[n]
    next_free[0] = free


@wp.kernel
def make_children(
    keys: wp.array(dtype=wp.uint64), node_start: wp.array(dtype=int), node_count: wp.array(dtype=int),
    node_parent_count: wp.array(dtype=int), node_depth: wp.array(dtype=int), node_child_count: wp.array(dtype=int),
    node_first_child: wp.array(dtype=int), begin: int,
):  # fmt: skip
    n = begin + wp.tid()
    if node_child_count[n] > 0:
        start = node_start[n]
        stop = start + node_count[n]
        depth = node_depth[n]
        child = node_first_child[n]
        for octant in range(digit(keys[start], depth), digit(keys[stop - 1], depth) + 1):
            lo = octant_start(keys, start, stop, depth, octant)
            hi = octant_start(keys, start, stop, depth, octant + 1)
            if lo < hi:
                node_start[child] = lo
                node_count[child] = hi - lo
                node_parent_count[child] = node_count[n]
                node_depth[child] = depth + 1
                child += 1


@wp.kernel
def link_next(
    node_child_count: wp.array(dtype=int),
    node_first_child: wp.array(dtype=int),
    node_next: wp.array(dtype=int),
    begin: int,
):
    n = begin + wp.tid()
    first = node_first_child[n]
    count = node_child_count[n]
    for k in range(count):
        node_next[first + k] = wp.where(k + 1 < count, first + k + 1, node_next[n])


@functools.cache
def moment_kernel(real):
    vec = wp.types.vector(3, real)
    mat = wp.types.matrix((3, 3), real)

    @wp.func
    def quadrupole_of_point(m: real, d: vec) -> mat:
        return m * (real(3.0) * wp.outer(d, d) - wp.dot(d, d) * wp.identity(3, dtype=real))

    @wp.kernel(module="unique")
    def node_moments(
        position: wp.array(dtype=vec), mass: wp.array(dtype=real), node_start: wp.array(dtype=int),
        node_count: wp.array(dtype=int), node_child_count: wp.array(dtype=int), node_first_child: wp.array(dtype=int),
        node_mass: wp.array(dtype=real), node_com: wp.array(dtype=vec), node_quadrupole: wp.array(dtype=mat),
        node_trace: wp.array(dtype=real), node_lower: wp.array(dtype=vec), node_upper: wp.array(dtype=vec),
        node_offset: wp.array(dtype=real), keys: wp.array(dtype=wp.uint64), node_depth: wp.array(dtype=int), origin: wp.vec3d, scale: wp.float64, offset_guard: int,
        begin: int,
    ):  # fmt: skip
        n = begin + wp.tid()
        total = real(0.0)
        weighted = vec(real(0.0))
        quad = mat(real(0.0))
        trace = real(0.0)
        lower = vec(real(wp.inf))
        upper = vec(real(-wp.inf))
        com = vec(real(0.0))
        if node_child_count[n] == 0:
            start = node_start[n]
            stop = start + node_count[n]
            for j in range(start, stop):
                total += mass[j]
                weighted += mass[j] * position[j]
                lower = wp.min(lower, position[j])
                upper = wp.max(upper, position[j])
            com = weighted / total
            for j in range(start, stop):
                d = position[j] - com
                quad += quadrupole_of_point(mass[j], d)
                trace += mass[j] * wp.dot(d, d)
        else:
            first = node_first_child[n]
            for c in range(first, first + node_child_count[n]):
                total += node_mass[c]
                weighted += node_mass[c] * node_com[c]
                lower = wp.min(lower, node_lower[c])
                upper = wp.max(upper, node_upper[c])
            com = weighted / total
            for c in range(first, first + node_child_count[n]):
                d = node_com[c] - com
                quad += node_quadrupole[c] + quadrupole_of_point(node_mass[c], d)
                trace += node_trace[c] + node_mass[c] * wp.dot(d, d)
        node_com[n] = com
        node_mass[n] = total
        node_quadrupole[n] = quad
        node_trace[n] = trace
        node_lower[n] = lower
        node_upper[n] = upper
        free_bits = DEPTH_MAX - node_depth[n]
        corner = unmorton((keys[node_start[n]] >> wp.uint64(3 * free_bits)) << wp.uint64(3 * free_bits))
        half = wp.float64(0.5) * wp.float64(1 << free_bits)
        centre = (
            origin
            + wp.vec3d(wp.float64(corner[0]) + half, wp.float64(corner[1]) + half, wp.float64(corner[2]) + half) / scale
        )
        node_offset[n] = real(0.0)
        if offset_guard != 0:  # else the walk tests the paper's s/d < theta
            node_offset[n] = real(
                wp.length(wp.vec3d(wp.float64(com[0]), wp.float64(com[1]), wp.float64(com[2])) - centre)
            )

    return node_moments
