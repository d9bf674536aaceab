"""Barnes-Hut gravity with one tree walk per group of particles (interaction lists), and
direct summation, in Warp (as kernels/taichi/gravity.py, whose docstring gives the opening
criterion and the softened multipoles).  The walk counts each group's lists, then fills
and evaluates them in batches of groups whose lists fit the list buffer (batches); the
Taichi walk evaluates each group's lists as it makes them."""

import collections
import functools

import numpy as np
import warp as wp

from ..params import SOFTENING_SUPPORT
from .tree import octree_struct

OPEN, NEWTONIAN, SOFTENED = 0, 1, 2  # what the walk does with a node (accepts)
LIST_CAPACITY = 1 << 22  # interaction-list entries held at once (11 numbers each: 176 MiB in f32)


@functools.cache
def walk_structs(real) -> "WalkStructs":
    """The structs of the tree walk for one precision: its settings, the interaction lists
    of a batch of groups, the per-group list lengths and offsets, and the outputs."""
    vec = wp.types.vector(3, real)
    reals, ints, offsets = wp.array(dtype=real), wp.array(dtype=int), wp.array(dtype=wp.int64)

    @wp.struct
    class WalkSettings:
        box_size: real  # side of the root cell
        theta: real
        softening: real
        constant: real

    @wp.struct
    class InteractionLists:
        node_lists: wp.array2d(dtype=real)  # per multipole: com, mass, quadrupole (6), trace
        source_lists: wp.array2d(dtype=real)  # per particle of an opened leaf: x, m
        source_index: ints
        leaf_lists: wp.array2d(dtype=int)  # per opened leaf: node, first source

    @wp.struct
    class Groups:
        group_node: ints
        node_lengths: ints
        softened_lengths: ints
        particle_lengths: ints
        leaf_lengths: ints
        node_offsets: offsets
        particle_offsets: offsets
        leaf_offsets: offsets

    @wp.struct
    class SubgroupLists:
        leaf_multipoles: wp.array2d(dtype=real)
        kept_lists: wp.array2d(dtype=real)
        kept_index: ints

    @wp.struct
    class GravityOutput:
        acceleration_gravity: wp.array(dtype=vec)
        potential: reals
        interactions: ints

    return WalkStructs(WalkSettings, InteractionLists, Groups, SubgroupLists, GravityOutput)


WalkStructs = collections.namedtuple("WalkStructs", "WalkSettings InteractionLists Groups SubgroupLists GravityOutput")
GravityKernels = collections.namedtuple("GravityKernels", "count_lists fill_lists evaluate_lists direct_gravity")


@functools.cache
def kernels(real, use_quadrupole: bool) -> GravityKernels:
    vec = wp.types.vector(3, real)
    Octree = octree_struct(real)
    WalkSettings, InteractionLists, Groups, SubgroupLists, GravityOutput = walk_structs(real)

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
                factor = (
                    m
                    * h_inv3
                    * (
                        real(21.333333333333)
                        - real(48.0) * u
                        + real(38.4) * u * u
                        - real(10.666666666667) * u * u * u
                        - real(0.066666666667) / (u * u * u)
                    )
                )
                phi = (
                    m
                    * h_inv
                    * (
                        real(-3.2)
                        + real(0.066666666667) / u
                        + u
                        * u
                        * (real(10.666666666667) + u * (real(-16.0) + u * (real(9.6) - real(2.133333333333) * u)))
                    )
                )
        elif r2 > real(0.0):
            factor = m / (r2 * r)
            phi = -m / r
        return factor, phi

    vec4 = wp.types.vector(4, real)

    @wp.func
    def softened_derivatives(r: real, softening_support: real):
        inv_r = real(1.0) / r
        inv_r2 = inv_r * inv_r
        g2 = real(-3.0) * inv_r2 * inv_r2 * inv_r
        g3 = real(15.0) * inv_r2 * inv_r2 * inv_r2 * inv_r
        laplacian = real(0.0)
        laplacian_slope = real(0.0)
        if r < softening_support:
            h_inv = real(1.0) / softening_support
            h_inv3 = h_inv * h_inv * h_inv
            h_inv5 = h_inv3 * h_inv * h_inv
            u = r * h_inv
            if u < real(0.5):
                g2 = h_inv5 * (real(96.0) * u - real(76.8))
                g3 = h_inv5 * h_inv * h_inv * real(96.0) / u
                laplacian = h_inv3 * (real(32.0) + u * u * (real(192.0) * u - real(192.0)))
                laplacian_slope = h_inv5 * (real(576.0) * u - real(384.0))
            else:
                inv_u = real(1.0) / u
                inv_u2 = inv_u * inv_u
                g2 = h_inv5 * (real(76.8) - real(48.0) * inv_u - real(32.0) * u + real(0.2) * inv_u2 * inv_u2 * inv_u)
                g3 = h_inv5 * h_inv * h_inv * inv_u * (real(48.0) * inv_u2 - real(32.0) - inv_u2 * inv_u2 * inv_u2)
                laplacian = real(64.0) * h_inv3 * (real(1.0) - u) * (real(1.0) - u) * (real(1.0) - u)
                laplacian_slope = h_inv5 * (real(384.0) - real(192.0) * inv_u - real(192.0) * u)
        return vec4(g2, g3, laplacian, laplacian_slope)

    @wp.func
    def accepts(node: int, group_lower: vec, group_upper: vec, t: Octree, w: WalkSettings, softening_support: real):
        com = t.node_com[node]
        nearest = wp.length(wp.max(wp.max(group_lower - com, com - group_upper), vec(real(0.0))))
        side = w.box_size / real(1 << t.node_depth[node])
        lower = t.node_lower[node]
        upper = t.node_upper[node]
        apart = (
            lower[0] > group_upper[0]
            or lower[1] > group_upper[1]
            or lower[2] > group_upper[2]
            or upper[0] < group_lower[0]
            or upper[1] < group_lower[1]
            or upper[2] < group_lower[2]
        )
        kind = OPEN
        if apart and side < w.theta * (nearest - t.node_offset[node]):
            kind = wp.where(nearest >= softening_support, NEWTONIAN, SOFTENED)
        return kind

    @wp.func
    def copy_multipole(node: int, k: int, t: Octree, lists: wp.array2d(dtype=real)):
        com = t.node_com[node]
        q = t.node_quadrupole[node]
        lists[0, k] = com[0]
        lists[1, k] = com[1]
        lists[2, k] = com[2]
        lists[3, k] = t.node_mass[node]
        lists[4, k] = q[0, 0]
        lists[5, k] = q[0, 1]
        lists[6, k] = q[0, 2]
        lists[7, k] = q[1, 1]
        lists[8, k] = q[1, 2]
        lists[9, k] = q[2, 2]
        lists[10, k] = t.node_trace[node]

    @wp.func
    def walk(
        group: int,
        fill: bool,
        node_base: int,
        node_end: int,
        particle_base: int,
        leaf_base: int,
        lists: InteractionLists,
        t: Octree,
        w: WalkSettings,
        softening_support: real,
    ):
        group_lower = t.node_lower[group]
        group_upper = t.node_upper[group]
        nodes = int(0)
        softened = int(0)
        particles = int(0)
        leaves = int(0)
        node = int(0)
        while node >= 0:
            kind = accepts(node, group_lower, group_upper, t, w, softening_support)
            if kind != OPEN:
                if fill:
                    slot = node_base + nodes - softened
                    if kind == SOFTENED:
                        slot = node_end - 1 - softened
                    copy_multipole(node, slot, t, lists.node_lists)
                nodes += 1
                if kind == SOFTENED:
                    softened += 1
                node = t.node_next[node]
            elif t.node_first_child[node] < 0:
                if fill:
                    lists.leaf_lists[0, leaf_base + leaves] = node
                    lists.leaf_lists[1, leaf_base + leaves] = particle_base + particles
                    for j in range(t.node_start[node], t.node_start[node] + t.node_count[node]):
                        k = particle_base + particles + j - t.node_start[node]
                        xj = t.position[j]
                        lists.source_lists[0, k] = xj[0]
                        lists.source_lists[1, k] = xj[1]
                        lists.source_lists[2, k] = xj[2]
                        lists.source_lists[3, k] = t.mass[j]
                        lists.source_index[k] = j
                particles += t.node_count[node]
                leaves += 1
                node = t.node_next[node]
            else:
                node = t.node_first_child[node]
        return wp.vec4i(nodes, softened, particles, leaves)

    @wp.kernel(module="unique")
    def count_lists(groups: Groups, lists: InteractionLists, t: Octree, w: WalkSettings):
        g = wp.tid()
        softening_support = real(SOFTENING_SUPPORT) * w.softening
        lengths = walk(groups.group_node[g], False, 0, 0, 0, 0, lists, t, w, softening_support)
        groups.node_lengths[g] = lengths[0]
        groups.softened_lengths[g] = lengths[1]
        groups.particle_lengths[g] = lengths[2]
        groups.leaf_lengths[g] = lengths[3]

    @wp.kernel(module="unique")
    def fill_lists(groups: Groups, first_group: int, lists: InteractionLists, t: Octree, w: WalkSettings):
        g = first_group + wp.tid()
        node_base = int(groups.node_offsets[g] - groups.node_offsets[first_group])
        node_end = int(groups.node_offsets[g + 1] - groups.node_offsets[first_group])
        particle_base = int(groups.particle_offsets[g] - groups.particle_offsets[first_group])
        leaf_base = int(groups.leaf_offsets[g] - groups.leaf_offsets[first_group])
        softening_support = real(SOFTENING_SUPPORT) * w.softening
        walk(groups.group_node[g], True, node_base, node_end, particle_base, leaf_base, lists, t, w, softening_support)

    @wp.func
    def quadrupole_dot(lists: wp.array2d(dtype=real), k: int, d: vec):
        return vec(
            lists[4, k] * d[0] + lists[5, k] * d[1] + lists[6, k] * d[2],
            lists[5, k] * d[0] + lists[7, k] * d[1] + lists[8, k] * d[2],
            lists[6, k] * d[0] + lists[8, k] * d[1] + lists[9, k] * d[2],
        )

    @wp.func
    def multipole_sum(
        x: vec, begin: int, end: int, lists: wp.array2d(dtype=real), softened: bool, softening_support: real
    ):
        ax = real(0.0)
        ay = real(0.0)
        az = real(0.0)
        phi = real(0.0)
        for k in range(begin, end):
            dx = lists[0, k] - x[0]
            dy = lists[1, k] - x[1]
            dz = lists[2, k] - x[2]
            r2 = dx * dx + dy * dy + dz * dz
            f = real(0.0)
            p = real(0.0)
            if softened:
                fm, pm = softened_pair(vec(dx, dy, dz), r2, lists[3, k], softening_support)
                higher = softened_derivatives(wp.sqrt(r2), softening_support)
                trace = lists[10, k]
                f = fm + trace * higher[3] / real(6.0)
                p = pm + trace * higher[2] / real(6.0)
                if wp.static(use_quadrupole):
                    q = quadrupole_dot(lists, k, vec(dx, dy, dz))
                    dqd = dx * q[0] + dy * q[1] + dz * q[2]
                    f += higher[1] * dqd / real(6.0)
                    p += higher[0] * dqd / real(6.0)
                    ax += higher[0] * q[0] / real(3.0)
                    ay += higher[0] * q[1] / real(3.0)
                    az += higher[0] * q[2] / real(3.0)
            else:
                inv_r = real(1.0) / wp.sqrt(r2)
                inv_r2 = inv_r * inv_r
                m = lists[3, k]
                f = m * inv_r * inv_r2
                p = -m * inv_r
                if wp.static(use_quadrupole):
                    q = quadrupole_dot(lists, k, vec(dx, dy, dz))
                    inv_r5 = inv_r2 * inv_r2 * inv_r
                    dqd = dx * q[0] + dy * q[1] + dz * q[2]
                    f += real(2.5) * dqd * inv_r2 * inv_r5
                    ax -= q[0] * inv_r5
                    ay -= q[1] * inv_r5
                    az -= q[2] * inv_r5
                    p -= real(0.5) * dqd * inv_r5
            ax += f * dx
            ay += f * dy
            az += f * dz
            phi += p
        return vec4(ax, ay, az, phi)

    @wp.func
    def particle_sum(
        i: int,
        x: vec,
        begin: int,
        end: int,
        lists: wp.array2d(dtype=real),
        index: wp.array(dtype=int),
        softening_support: real,
    ):
        ax = real(0.0)
        ay = real(0.0)
        az = real(0.0)
        phi = real(0.0)
        for k in range(begin, end):
            dx = lists[0, k] - x[0]
            dy = lists[1, k] - x[1]
            dz = lists[2, k] - x[2]
            fs, ps = softened_pair(vec(dx, dy, dz), dx * dx + dy * dy + dz * dz, lists[3, k], softening_support)
            if index[k] != i:
                ax += fs * dx
                ay += fs * dy
                az += fs * dz
                phi += ps
        return vec4(ax, ay, az, phi)

    @wp.kernel(module="unique")
    def evaluate_lists(
        subgroup_size: int,
        groups: Groups,
        first_group: int,
        lists: InteractionLists,
        subgroup_lists: SubgroupLists,
        t: Octree,
        w: WalkSettings,
        out: GravityOutput,
    ):
        """As kernels/taichi/gravity.py evaluate_lists: subgroups re-test the group's leaves,
        and the sums are taken in the same order."""
        g = first_group + wp.tid()
        softening_support = real(SOFTENING_SUPPORT) * w.softening
        node_lists = lists.node_lists
        source_lists = lists.source_lists
        source_index = lists.source_index
        leaf_lists = lists.leaf_lists
        leaf_multipoles = subgroup_lists.leaf_multipoles
        kept_lists = subgroup_lists.kept_lists
        kept_index = subgroup_lists.kept_index
        group = groups.group_node[g]
        node_begin = int(groups.node_offsets[g] - groups.node_offsets[first_group])
        node_end = int(groups.node_offsets[g + 1] - groups.node_offsets[first_group])
        softened_begin = node_end - groups.softened_lengths[g]
        source_begin = int(groups.particle_offsets[g] - groups.particle_offsets[first_group])
        source_end = int(groups.particle_offsets[g + 1] - groups.particle_offsets[first_group])
        leaf_begin = int(groups.leaf_offsets[g] - groups.leaf_offsets[first_group])
        leaf_end = int(groups.leaf_offsets[g + 1] - groups.leaf_offsets[first_group])
        sub = group
        while sub != t.node_next[group]:
            if t.node_count[sub] > subgroup_size and t.node_first_child[sub] >= 0:
                sub = t.node_first_child[sub]
            else:
                newtonian_stop = leaf_begin
                softened_start = leaf_end
                kept_stop = source_begin
                if sub != group:
                    lower = t.node_lower[sub]
                    upper = t.node_upper[sub]
                    for l in range(leaf_begin, leaf_end):
                        leaf = leaf_lists[0, l]
                        kind = accepts(leaf, lower, upper, t, w, softening_support)
                        if kind == NEWTONIAN:
                            copy_multipole(leaf, newtonian_stop, t, leaf_multipoles)
                            newtonian_stop += 1
                        elif kind == SOFTENED:
                            softened_start -= 1
                            copy_multipole(leaf, softened_start, t, leaf_multipoles)
                        else:
                            first = leaf_lists[1, l]
                            for k in range(first, first + t.node_count[leaf]):
                                kept_lists[0, kept_stop] = source_lists[0, k]
                                kept_lists[1, kept_stop] = source_lists[1, k]
                                kept_lists[2, kept_stop] = source_lists[2, k]
                                kept_lists[3, kept_stop] = source_lists[3, k]
                                kept_index[kept_stop] = source_index[k]
                                kept_stop += 1
                for i in range(t.node_start[sub], t.node_start[sub] + t.node_count[sub]):
                    x = t.position[i]
                    total = multipole_sum(x, node_begin, softened_begin, node_lists, False, softening_support)
                    total += multipole_sum(x, softened_begin, node_end, node_lists, True, softening_support)
                    sources = int(0)
                    if sub == group:
                        total += particle_sum(
                            i, x, source_begin, source_end, source_lists, source_index, softening_support
                        )
                        sources = source_end - source_begin
                    else:
                        total += multipole_sum(x, leaf_begin, newtonian_stop, leaf_multipoles, False, softening_support)
                        total += multipole_sum(x, softened_start, leaf_end, leaf_multipoles, True, softening_support)
                        total += particle_sum(i, x, source_begin, kept_stop, kept_lists, kept_index, softening_support)
                        sources = (
                            (newtonian_stop - leaf_begin) + (leaf_end - softened_start) + (kept_stop - source_begin)
                        )
                    out.acceleration_gravity[i] = w.constant * vec(total[0], total[1], total[2])
                    out.potential[i] = w.constant * total[3]
                    out.interactions[i] = (node_end - node_begin) + sources - 1
                sub = t.node_next[sub]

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

    return GravityKernels(count_lists, fill_lists, evaluate_lists, direct_gravity)


def list_offsets(lengths: np.ndarray) -> np.ndarray:
    """Exclusive prefix sum of the list lengths, n + 1 entries (int64: the sum may pass 2^31)."""
    return np.concatenate([[0], np.cumsum(lengths, dtype=np.int64)])


def batches(*offsets: np.ndarray, capacity: int = LIST_CAPACITY) -> list[tuple[int, int]]:
    """Consecutive group ranges [g0, g1) whose lists (one offsets array per kind of list)
    each fit in capacity entries; a single group longer than capacity gets a batch of its
    own and a larger buffer."""
    out, g0, n = [], 0, len(offsets[0]) - 1
    while g0 < n:
        g1 = min(int(np.searchsorted(o, o[g0] + capacity, side="right")) - 1 for o in offsets)
        g1 = min(max(g1, g0 + 1), n)
        out.append((g0, g1))
        g0 = g1
    return out
