"""Barnes-Hut gravity: a stackless walk of the octree for each group of nearby particles.

A node is used as a multipole (monopole, plus quadrupole if enabled) when its cell side s
and the distance d to its centre of mass satisfy s / (d - delta) < theta, where delta is the
distance of the centre of mass from the cell's centre (the usual guard against a centre of
mass near a cell corner; delta = 0, gravity.offset_guard = false, is the paper's s/d <
theta, set in the tree's node offsets), and the particles lie outside the node's particle
bounding box.  The walk is shared by a group of up to
``group_size`` particles (a tree node, Barnes 1990), with d the distance to the group's
bounding box: the tree is walked N / group_size times instead of N.  Otherwise the node is
opened; leaves that are opened are summed particle by particle with the spline-softened
force of GADGET-2.  The group's near field is evaluated per subgroup of up to
``subgroup_size`` particles, which re-tests the group's opened leaves against its own,
smaller box, so fewer leaves are summed particle by particle.  Each group is walked and
evaluated in one pass (walk_and_evaluate): its lists are made in the scratch lists of the
CPU thread that runs it and summed at once, while they are in the cache, rather than
written to memory by one walk and read back by another.  (The measurements behind these
choices: benchmarks/RESULTS.md, "Design choices measured".)

Multipoles whose centre of mass lies within the softening support (2.8 epsilon) of the
group's box are expanded in the softened potential, as SWIFT does, instead of the
Newtonian 1/r: with Phi the spline potential per unit mass, g1 = Phi'/r, g2 = g1'/r,
g3 = g2'/r and L = g2 r^2 + 3 g1 its Laplacian, a node of mass m, traceless quadrupole Q
and second-moment trace T = sum m |x - com|^2, seen at d = com - x, gives
    potential    = m Phi + g2 (d.Q.d) / 6 + T L / 6
    acceleration = (m g1 + g3 (d.Q.d) / 6 + T (L'/r) / 6) d + g2 Q.d / 3.
Beyond the support these reduce to the Newtonian terms (L = 0), which the far multipoles
use without the branches.  Monopole-only runs keep the trace term: it is second order like
Q, but a softened potential does not cancel it.  Expanding these nodes, rather than opening
each one, spares most of the particle pairs near the softening scale.  A group's list holds
its Newtonian multipoles from the front and its softened ones from the back, so one buffer
serves both.
"""

import collections

import taichi as ti

from ..params import SOFTENING_SUPPORT
from .tree import MULTIPOLE_NAMES, WalkLists, WalkNodes
from .types import Ints, Reals, Vectors

GravityOutput = ti.types.argpack(acceleration=Vectors, potential=Reals, interactions=Ints)
"""What the walk writes per particle: acceleration, potential and interaction count."""

WalkSettings = collections.namedtuple("WalkSettings", "box_size theta softening_support adaptive use_quadrupole")
"""The opening test's side of the root cell and theta, the softening's support, whether the
adaptive test applies too, and whether the multipoles have quadrupoles (the order of that
test's error estimate); the last two are compile-time constants."""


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


@ti.func
def softened_derivatives(r, softening_support):
    """g2, g3, the Laplacian L and L'/r of the spline potential per unit mass at r > 0
    (see the module docstring); Newtonian (-3/r^5, 15/r^7, 0, 0) beyond the support."""
    inv_r = 1.0 / r
    inv_r2 = inv_r * inv_r
    g2 = -3.0 * inv_r2 * inv_r2 * inv_r
    g3 = 15.0 * inv_r2 * inv_r2 * inv_r2 * inv_r
    laplacian = 0.0
    laplacian_slope = 0.0
    if r < softening_support:
        h_inv = 1.0 / softening_support
        h_inv3 = h_inv * h_inv * h_inv
        h_inv5 = h_inv3 * h_inv * h_inv
        u = r * h_inv
        if u < 0.5:
            g2 = h_inv5 * (96.0 * u - 76.8)
            g3 = h_inv5 * h_inv * h_inv * 96.0 / u
            laplacian = h_inv3 * (32.0 + u * u * (192.0 * u - 192.0))
            laplacian_slope = h_inv5 * (576.0 * u - 384.0)
        else:
            inv_u = 1.0 / u
            inv_u2 = inv_u * inv_u
            g2 = h_inv5 * (76.8 - 48.0 * inv_u - 32.0 * u + 0.2 * inv_u2 * inv_u2 * inv_u)
            g3 = h_inv5 * h_inv * h_inv * inv_u * (48.0 * inv_u2 - 32.0 - inv_u2 * inv_u2 * inv_u2)
            laplacian = 64.0 * h_inv3 * (1.0 - u) * (1.0 - u) * (1.0 - u)
            laplacian_slope = h_inv5 * (384.0 - 192.0 * inv_u - 192.0 * u)
    return ti.math.vec4(g2, g3, laplacian, laplacian_slope)


OPEN, NEWTONIAN, SOFTENED = 0, 1, 2  # what the walk does with a node (accepts)


@ti.func
def accepts(node, group, group_lower, group_upper, tree: ti.template(), settings: ti.template()):
    """Whether node may be used as a multipole for every particle of the tree node group
    (in its box [group_lower, group_upper]), and which kind (see the module docstring):
    OPEN, NEWTONIAN or SOFTENED.  With settings.adaptive, the node must also pass the
    adaptive test: its truncation error, estimated as M (b/d)^p / d^2 (b: the largest
    distance from its centre of mass to its particle box's corners, d: to the group's box;
    p = 3 with quadrupoles, 2 without), at most the group's allowed error (the tree's
    node_least_acceleration, set by tree.least_accelerations: the tolerance times the least
    |a| / G of the group's particles at the previous evaluation; GADGET-2's relative
    criterion, SWIFT's adaptive one)."""
    com = tree.node_com[node]
    nearest = ti.max(group_lower - com, 0.0, com - group_upper).norm()
    side = settings.box_size / ti.cast(1 << tree.node_depth[node], float)
    apart = any(tree.node_lower[node] > group_upper) or any(tree.node_upper[node] < group_lower)
    kind = OPEN
    if apart and side < settings.theta * (nearest - tree.node_offset[node]):
        accurate = True
        if ti.static(settings.adaptive):
            reach = ti.max(tree.node_upper[node] - com, com - tree.node_lower[node]).norm() / nearest
            error = tree.node_mass[node] * reach * reach / (nearest * nearest)
            if ti.static(settings.use_quadrupole):
                error *= reach
            accurate = error <= tree.node_least_acceleration[group]
        if accurate:
            kind = ti.select(nearest >= settings.softening_support, NEWTONIAN, SOFTENED)
    return kind


@ti.func
def walk(
    group,
    node_base,
    node_capacity,
    leaf_base,
    leaf_capacity,
    leaf_node: ti.template(),
    multipoles: ti.template(),
    tree: ti.template(),
    settings: ti.template(),
):
    """Walk the tree for one group: copy the multipoles it accepts into the list
    [node_base, node_base + node_capacity), Newtonian ones from the front and softened ones
    from the back, so that evaluating them reads memory in order, and the opened leaves'
    nodes into the leaf list at leaf_base (their particles are copied per subgroup, by
    evaluate_group).  Return the lengths (multipoles, of which softened, particles of opened
    leaves, opened leaves); entries beyond a capacity are counted, not written.  A node is
    accepted for the whole group when the criterion holds at the distance from its centre
    of mass to the group's bounding box, the nearest any group particle can be (so each
    particle is treated at least as accurately as by a walk of its own), and its particle
    box does not overlap the group's."""
    group_lower = tree.node_lower[group]
    group_upper = tree.node_upper[group]
    nodes = 0
    softened = 0
    particles = 0
    leaves = 0
    node = 0
    while node >= 0:
        kind = accepts(node, group, group_lower, group_upper, tree, settings)
        if kind != OPEN:
            if nodes < node_capacity:
                slot = node_base + nodes - softened
                if kind == SOFTENED:
                    slot = node_base + node_capacity - 1 - softened
                copy_multipole(node, slot, tree, multipoles)
            nodes += 1
            softened += ti.select(kind == SOFTENED, 1, 0)
            node = tree.node_next[node]
        elif tree.node_first_child[node] < 0:
            if leaves < leaf_capacity:
                leaf_node[leaf_base + leaves] = node
            particles += tree.node_count[node]
            leaves += 1
            node = tree.node_next[node]
        else:
            node = tree.node_first_child[node]
    return ti.math.ivec4(nodes, softened, particles, leaves)


@ti.func
def copy_multipole(node, k, tree: ti.template(), multipoles: ti.template()):
    """Entry k of a multipole list (the arrays of Octree.lists, in their order)."""
    com = tree.node_com[node]
    q = tree.node_quadrupole[node]
    multipoles[0][k] = com[0]
    multipoles[1][k] = com[1]
    multipoles[2][k] = com[2]
    multipoles[3][k] = tree.node_mass[node]
    multipoles[4][k] = q[0, 0]
    multipoles[5][k] = q[0, 1]
    multipoles[6][k] = q[0, 2]
    multipoles[7][k] = q[1, 1]
    multipoles[8][k] = q[1, 2]
    multipoles[9][k] = q[2, 2]
    multipoles[10][k] = tree.node_trace[node]


@ti.func
def quadrupole_dot(multipoles: ti.template(), k, dx, dy, dz):
    """Q.d for entry k of a multipole list."""
    qx = multipoles[4][k] * dx + multipoles[5][k] * dy + multipoles[6][k] * dz
    qy = multipoles[5][k] * dx + multipoles[7][k] * dy + multipoles[8][k] * dz
    qz = multipoles[6][k] * dx + multipoles[8][k] * dy + multipoles[9][k] * dz
    return ti.math.vec3(qx, qy, qz)


@ti.func
def multipole_sum(
    softened: ti.template(), use_quadrupole: ti.template(), x, begin, end, multipoles: ti.template(), softening_support
):
    """Acceleration (G = 1) and potential at x of the multipoles [begin, end) of a list,
    Newtonian or softened (the formulas of the module docstring).  Contiguous loads, and
    the Newtonian loop has no branch, so it vectorises."""
    ax = 0.0
    ay = 0.0
    az = 0.0
    phi = 0.0
    for k in range(begin, end):
        dx = multipoles[0][k] - x[0]
        dy = multipoles[1][k] - x[1]
        dz = multipoles[2][k] - x[2]
        r2 = dx * dx + dy * dy + dz * dz
        f = 0.0
        p = 0.0
        if ti.static(softened):
            monopole = softened_pair(ti.math.vec3(dx, dy, dz), r2, multipoles[3][k], softening_support)
            higher = softened_derivatives(ti.sqrt(r2), softening_support)
            trace = multipoles[10][k]
            f = monopole[0] + trace * higher[3] / 6.0
            p = monopole[1] + trace * higher[2] / 6.0
            if ti.static(use_quadrupole):
                q = quadrupole_dot(multipoles, k, dx, dy, dz)
                dqd = dx * q[0] + dy * q[1] + dz * q[2]
                f += higher[1] * dqd / 6.0
                p += higher[0] * dqd / 6.0
                ax += higher[0] * q[0] / 3.0
                ay += higher[0] * q[1] / 3.0
                az += higher[0] * q[2] / 3.0
        else:
            inv_r = 1.0 / ti.sqrt(r2)
            inv_r2 = inv_r * inv_r
            m = multipoles[3][k]
            f = m * inv_r * inv_r2
            p = -m * inv_r
            if ti.static(use_quadrupole):
                q = quadrupole_dot(multipoles, k, dx, dy, dz)
                inv_r5 = inv_r2 * inv_r2 * inv_r
                dqd = dx * q[0] + dy * q[1] + dz * q[2]
                f += 2.5 * dqd * inv_r2 * inv_r5
                ax -= q[0] * inv_r5
                ay -= q[1] * inv_r5
                az -= q[2] * inv_r5
                p -= 0.5 * dqd * inv_r5
        ax += f * dx
        ay += f * dy
        az += f * dz
        phi += p
    return ti.math.vec4(ax, ay, az, phi)


@ti.func
def particle_sum(i, x, begin, end, sources: ti.template(), softening_support):
    """Acceleration (G = 1) and potential at particle i (at x) of the particles [begin,
    end) of a list (sources: its x, y, z, mass and index arrays), softened, i itself left
    out."""
    ax = 0.0
    ay = 0.0
    az = 0.0
    phi = 0.0
    for k in range(begin, end):
        dx = sources[0][k] - x[0]
        dy = sources[1][k] - x[1]
        dz = sources[2][k] - x[2]
        pair = softened_pair(ti.math.vec3(dx, dy, dz), dx * dx + dy * dy + dz * dz, sources[3][k], softening_support)
        if sources[4][k] != i:
            ax += pair[0] * dx
            ay += pair[0] * dy
            az += pair[0] * dz
            phi += pair[1]
    return ti.math.vec4(ax, ay, az, phi)


@ti.func
def evaluate_group(
    use_quadrupole: ti.template(),
    subgroup_size,
    group,
    node_base,
    node_capacity,
    newtonian,
    softened,
    leaf_base,
    leaf_count,
    kept_base,
    lists: ti.template(),
    position: ti.template(),
    mass: ti.template(),
    tree: ti.template(),
    out: ti.template(),
    constant,
    settings: ti.template(),
    active_only: ti.template(),
    active: ti.template(),
):
    """Each particle of the group sums the group's lists in order (a gather: no atomics).
    A group larger than subgroup_size is evaluated by the nodes of at most subgroup_size
    particles below it (subgroups): each re-tests the group's opened leaves against its own,
    smaller box, uses those that pass as multipoles (the leaves list: Newtonian from the
    front, softened from the back) and keeps the particles of the others (kept_*), so the
    near field costs what a walk per subgroup would give, without the walks.  lists: the
    walk's lists as MultipoleLists.  With active_only, only the active particles are
    evaluated (the others keep their values), and subgroups without one are skipped."""
    softening_support = settings.softening_support
    leaves = ti.static(lists.leaves)
    kept = ti.static(lists.kept)
    node_end = node_base + node_capacity
    leaf_end = leaf_base + leaf_count
    sub = group
    while sub != tree.node_next[group]:
        if tree.node_count[sub] > subgroup_size and tree.node_first_child[sub] >= 0:
            sub = tree.node_first_child[sub]
        else:
            if any_active(active_only, active, tree.node_start[sub], tree.node_start[sub] + tree.node_count[sub]):
                newtonian_stop = leaf_base
                softened_start = leaf_end
                kept_stop = kept_base
                lower = tree.node_lower[sub]
                upper = tree.node_upper[sub]
                for l in range(leaf_base, leaf_end):
                    leaf = lists.leaf_node[l]
                    kind = OPEN  # the group's own box failed the test in the walk
                    if sub != group:
                        kind = accepts(leaf, sub, lower, upper, tree, settings)
                    if kind == NEWTONIAN:
                        copy_multipole(leaf, newtonian_stop, tree, leaves)
                        newtonian_stop += 1
                    elif kind == SOFTENED:
                        softened_start -= 1
                        copy_multipole(leaf, softened_start, tree, leaves)
                    else:  # straight from the sorted particles: a leaf is a contiguous range
                        for j in range(tree.node_start[leaf], tree.node_start[leaf] + tree.node_count[leaf]):
                            xj = position[j]
                            kept[0][kept_stop] = xj[0]
                            kept[1][kept_stop] = xj[1]
                            kept[2][kept_stop] = xj[2]
                            kept[3][kept_stop] = mass[j]
                            kept[4][kept_stop] = j
                            kept_stop += 1
                for i in range(tree.node_start[sub], tree.node_start[sub] + tree.node_count[sub]):
                    if any_active(active_only, active, i, i + 1):
                        evaluate_particle(
                            use_quadrupole,
                            i,
                            position,
                            node_base,
                            newtonian,
                            node_end,
                            softened,
                            leaf_base,
                            newtonian_stop,
                            softened_start,
                            leaf_end,
                            kept_base,
                            kept_stop,
                            lists,
                            out,
                            constant,
                            softening_support,
                        )
            sub = tree.node_next[sub]


@ti.func
def any_active(active_only: ti.template(), active: ti.template(), begin, end):
    """Whether one of the particles [begin, end) is active (always, without active_only)."""
    found = True
    if ti.static(active_only):
        found = False
        for i in range(begin, end):
            if active[i] != 0:
                found = True
    return found


@ti.func
def evaluate_particle(
    use_quadrupole: ti.template(),
    i,
    position: ti.template(),
    node_base,
    newtonian,
    node_end,
    softened,
    leaf_base,
    newtonian_stop,
    softened_start,
    leaf_end,
    kept_base,
    kept_stop,
    lists: ti.template(),
    out: ti.template(),
    constant,
    softening_support,
):
    """Particle i's sums over its subgroup's lists (evaluate_group)."""
    nodes = ti.static(lists.nodes)
    leaves = ti.static(lists.leaves)
    kept = ti.static(lists.kept)
    x = position[i]
    total = multipole_sum(False, use_quadrupole, x, node_base, node_base + newtonian, nodes, softening_support)
    total += multipole_sum(True, use_quadrupole, x, node_end - softened, node_end, nodes, softening_support)
    total += multipole_sum(False, use_quadrupole, x, leaf_base, newtonian_stop, leaves, softening_support)
    total += multipole_sum(True, use_quadrupole, x, softened_start, leaf_end, leaves, softening_support)
    total += particle_sum(i, x, kept_base, kept_stop, kept, softening_support)
    sources = (newtonian_stop - leaf_base) + (leaf_end - softened_start) + (kept_stop - kept_base)
    out.acceleration[i] = constant * ti.math.vec3(total[0], total[1], total[2])
    out.potential[i] = constant * total[3]
    out.interactions[i] = newtonian + softened + sources - 1


MultipoleLists = collections.namedtuple("MultipoleLists", "nodes leaf_node leaves kept")
"""The walk's scratch lists as its functions take them: tuples of one array per component
(MULTIPOLE_NAMES; the kept particles' x, y, z, mass, index), built with ti.static."""


def multipole_lists(lists):
    """The MultipoleLists of a kernel's WalkLists argument (called at compile time)."""
    return MultipoleLists(
        tuple(getattr(lists, f"node_{name}") for name in MULTIPOLE_NAMES),
        lists.leaf_node,
        tuple(getattr(lists, f"leaf_{name}") for name in MULTIPOLE_NAMES),
        (lists.kept_x, lists.kept_y, lists.kept_z, lists.kept_m, lists.kept_index),
    )


@ti.kernel
def walk_and_evaluate(
    use_quadrupole: ti.template(),
    per_thread: ti.template(),
    subgroup_size: ti.i32,
    first_group: ti.i32,
    end_group: ti.i32,
    walk_lists: WalkLists,
    position: Vectors,
    mass: Reals,
    tree: WalkNodes,
    out: GravityOutput,
    constant: float,
    box_size: float,
    theta: float,
    softening: float,
    adaptive: ti.template(),
    active_only: ti.template(),
    active: Ints,
):
    """Walk and evaluate the groups [first_group, end_group) (with active_only, only their
    active particles: evaluate_group).  Each group's lists are made
    in scratch lists (node_capacity multipoles, leaf_capacity opened leaves, kept_capacity
    particles) and evaluated at once, while they are in the cache, so no walk is needed to
    size them first.  The scratch lists are those of the CPU thread that runs the group
    (per_thread) or, on a GPU, the group's own (slot g - first_group).  A group whose lists
    do not fit is skipped and its lengths raise needed[0:3] (an integer maximum: the same
    whatever the schedule); the caller grows the scratch and runs again.  Which scratch a
    group uses changes no number.  A thread id at or beyond slots (which Taichi does not
    give on the CPU) would touch no scratch: it sets needed[3], and the caller raises.
    adaptive: the adaptive opening test too (accepts)."""
    softening_support = SOFTENING_SUPPORT * softening
    settings = ti.static(WalkSettings(box_size, theta, softening_support, adaptive, use_quadrupole))
    lists = ti.static(multipole_lists(walk_lists))
    for g in range(first_group, end_group):
        slot = g - first_group
        if ti.static(per_thread):
            slot = ti.global_thread_idx()
        node_base = slot * walk_lists.node_capacity
        leaf_base = slot * walk_lists.leaf_capacity
        kept_base = slot * walk_lists.kept_capacity
        group = walk_lists.group_node[g]
        if slot >= walk_lists.slots:
            walk_lists.needed[3] = 1
        else:
            lengths = walk(
                group,
                node_base,
                walk_lists.node_capacity,
                leaf_base,
                walk_lists.leaf_capacity,
                lists.leaf_node,
                lists.nodes,
                tree,
                settings,
            )
            if (
                lengths[0] > walk_lists.node_capacity
                or lengths[2] > walk_lists.kept_capacity
                or lengths[3] > walk_lists.leaf_capacity
            ):
                ti.atomic_max(walk_lists.needed[0], lengths[0])
                ti.atomic_max(walk_lists.needed[1], lengths[3])
                ti.atomic_max(walk_lists.needed[2], lengths[2])
            else:
                newtonian = lengths[0] - lengths[1]
                evaluate_group(
                    use_quadrupole,
                    subgroup_size,
                    group,
                    node_base,
                    walk_lists.node_capacity,
                    newtonian,
                    lengths[1],
                    leaf_base,
                    lengths[3],
                    kept_base,
                    lists,
                    position,
                    mass,
                    tree,
                    out,
                    constant,
                    settings,
                    active_only,
                    active,
                )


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
