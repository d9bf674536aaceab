"""Fast multipole gravity: a dual walk of the octree with mutual cell-cell interactions.

The method is Dehnen's (2002, J. Comput. Phys. 179, 27), the one of falcON, GADGET-4 and
SWIFT.  The walk pairs cells, not particles with cells.  A pair (A, B) of cells with centres
of mass z_A, z_B, d = |z_A - z_B| and radii r_A, r_B (the largest distance of each cell's
particles from its centre of mass) is accepted when r_A + r_B < theta d.  Otherwise the
larger cell is split (a cell paired with itself: all pairs of its children); two leaves
that fail are summed particle by particle with the spline-softened force.  The walk runs
serially, its pairs are grouped by target serially (a fixed order for every sum), and
the lists are then evaluated in parallel, each cell and each leaf gathering what its own
pairs give it; a leaf's near particles are first copied into scratch lists of one array
per component and summed as the tree walk sums its own (gravity.particle_sum).

An accepted pair gives each cell a Taylor expansion of the other's potential about its own
centre of mass: with R = z_A - z_B, D^n = grad^n psi(|R|), psi = 1/r (minus the spline
potential inside the softening support, as SWIFT does: then the trace T_B of B's second
moment enters beside its quadrupole, radial_derivatives and far_field), M_B the mass and
Q_B the traceless quadrupole of B (tree.quadrupole_of_point), Newtonian:

    C0 = M_B D^0 + Q_B : D^2 / 6      C1 = M_B D^1 + Q_B : D^3 / 6
    C2 = M_B D^2                      C3 = M_B D^3,

and a particle at z_A + y then has, with G the constant of gravity,

    potential    = -G (C0 + C1.y + y.C2.y / 2 + C3 yyy / 6)
    acceleration =  G (C1 + C2.y + C3 yy / 2).

The terms kept are those of total order (source moment + target power) at most p = 3, and
the source moments are taken about the centre of mass (no dipole).  That set is symmetric
between source and target, so the force on A from B is minus the force on B from A and
momentum is conserved to rounding (Dehnen 2000, ApJ 536, L39), unlike a tree walk, whose
forces are not mutual.  Without quadrupoles (gravity.quadrupole = false) C3 and the
quadrupole terms are dropped: p = 2, symmetric again.  Each cell's expansion is shifted to
its children (exact for a cubic) and evaluated at each particle of the leaves.
"""

import numpy as np
import taichi as ti

from . import runtime
from .gravity import GravityOutput, particle_sum, softened_derivatives, softened_pair
from .tree import TreeNodes
from .types import Ints, PairList, Reals, Vectors, packed

Coefficients = ti.types.ndarray(ndim=2)  # (nodes, LOCAL_COMPONENTS)

NearLists = ti.types.argpack(
    near_x=Reals,
    near_y=Reals,
    near_z=Reals,
    near_m=Reals,
    near_index=Ints,
    near_capacity=ti.i32,
    near_slots=ti.i32,
    near_needed=Ints,
)
"""The leaves' scratch lists of near particles (capacity per slot, slots of them), and
needed: the most a leaf that did not fit asked for, and a thread id out of range (the
prefix keeps the names apart from a kernel's locals)."""

NEAR_CAPACITY = 4096  # near particles of one leaf: the first capacity (about 2500 at 1e6, theta 0.5)
SCRATCH_BYTES = 1 << 31  # at most this much scratch per launch on a GPU

# The independent components of a symmetric tensor of rank 2 and 3, and the position of
# each index tuple among them: C = [C0, C1 (3), C2 (6), C3 (10)].
RANK_2 = ((0, 0), (0, 1), (0, 2), (1, 1), (1, 2), (2, 2))
RANK_3 = ((0, 0, 0), (0, 0, 1), (0, 0, 2), (0, 1, 1), (0, 1, 2), (0, 2, 2), (1, 1, 1), (1, 1, 2), (1, 2, 2), (2, 2, 2))
C1_AT, C2_AT, C3_AT = 1, 4, 10
LOCAL_COMPONENTS = C3_AT + len(RANK_3)
INDEX_2 = [[C2_AT + RANK_2.index(tuple(sorted((i, j)))) for j in range(3)] for i in range(3)]
INDEX_3 = [[[C3_AT + RANK_3.index(tuple(sorted((i, j, k)))) for k in range(3)] for j in range(3)] for i in range(3)]

# counts[] of the walk: accepted pairs, leaf pairs, and the stack depth it needed
FAR, NEAR, STACK = 0, 1, 2


@ti.kernel
def radii_and_parents(position: Vectors, tree: TreeNodes, radius: Reals, parent: Ints, n_nodes: ti.i32):
    """Each node's radius (the largest distance of its particles from its centre of mass)
    and parent (-1 for the root)."""
    for n in range(n_nodes):
        com = tree.node_com[n]
        largest = 0.0
        for j in range(tree.node_start[n], tree.node_start[n] + tree.node_count[n]):
            largest = ti.max(largest, (position[j] - com).norm_sqr())
        radius[n] = ti.sqrt(largest)
        if n == 0:
            parent[n] = -1
        first = tree.node_first_child[n]
        for c in range(first, first + tree.node_child_count[n]):
            parent[c] = n


@ti.func
def push(stack: ti.template(), top, a, b):
    if top < stack.shape[0]:
        stack[top] = ti.math.ivec2(a, b)
    return top + 1


@ti.func
def append(pairs: ti.template(), count, a, b):
    if count < pairs.shape[0]:
        pairs[count] = ti.math.ivec2(a, b)
    return count + 1


@ti.kernel
def dual_walk(
    tree: TreeNodes,
    radius: Reals,
    theta: float,
    stack: PairList,
    far: PairList,
    near: PairList,
    counts: Ints,
):
    """The accepted cell pairs (far) and the leaf pairs summed directly (near, a leaf with
    itself once), in a fixed depth-first order.  counts: their numbers and the stack depth
    needed; a list or the stack that was too short holds only its first entries, and the
    walk is then run again with longer ones (FastMultipole.walk)."""
    ti.loop_config(serialize=True)
    for _ in range(1):
        n_far = 0
        n_near = 0
        deepest = 0
        top = push(stack, 0, 0, 0)
        while top > 0:
            deepest = ti.max(deepest, top)
            if top > stack.shape[0]:
                break
            top -= 1
            a = stack[top][0]
            b = stack[top][1]
            a_leaf = tree.node_child_count[a] == 0
            b_leaf = tree.node_child_count[b] == 0
            if a == b:
                if a_leaf:
                    n_near = append(near, n_near, a, a)
                else:
                    first = tree.node_first_child[a]
                    last = first + tree.node_child_count[a]
                    for c1 in range(first, last):
                        for c2 in range(c1, last):
                            top = push(stack, top, c1, c2)
            else:
                reach = radius[a] + radius[b]
                d = (tree.node_com[a] - tree.node_com[b]).norm()
                if reach < theta * d:
                    n_far = append(far, n_far, a, b)
                elif a_leaf and b_leaf:
                    n_near = append(near, n_near, a, b)
                elif b_leaf or (not a_leaf and radius[a] >= radius[b]):
                    first = tree.node_first_child[a]
                    for c in range(first, first + tree.node_child_count[a]):
                        top = push(stack, top, c, b)
                else:
                    first = tree.node_first_child[b]
                    for c in range(first, first + tree.node_child_count[b]):
                        top = push(stack, top, a, c)
        counts[FAR] = n_far
        counts[NEAR] = n_near
        counts[STACK] = deepest


@ti.kernel
def by_target(pairs: PairList, n_pairs: ti.i32, start: Ints, source: Ints, n_nodes: ti.i32):
    """Each pair (a, b) as the two entries a <- b and b <- a (a leaf with itself once),
    grouped by target in walk order (a serial counting sort, so the order of every sum is
    fixed): target n's sources are source[start[n]:start[n + 1]]."""
    ti.loop_config(serialize=True)
    for _ in range(1):
        for n in range(n_nodes + 1):
            start[n] = 0
        for p in range(n_pairs):
            a = pairs[p][0]
            b = pairs[p][1]
            start[a + 1] += 1
            if b != a:
                start[b + 1] += 1
        for n in range(n_nodes):
            start[n + 1] += start[n]
        for p in range(n_pairs):  # start[n] is the next free entry of n ...
            a = pairs[p][0]
            b = pairs[p][1]
            source[start[a]] = b
            start[a] += 1
            if b != a:
                source[start[b]] = a
                start[b] += 1
        for k in range(n_nodes):  # ... and after the fill, the end of n: shift back
            start[n_nodes - k] = start[n_nodes - k - 1]
        start[0] = 0


@ti.func
def radial_derivatives(r, softening_support):
    """psi, g1, g2, g3 of the pair potential per unit mass and G, psi = 1/|r| beyond the
    softening support and minus the spline potential inside it, with g1 = psi'/|r|,
    g2 = g1'/|r|, g3 = g2'/|r|: grad psi = g1 r, grad^2 psi = g2 r r + g1 I and
    grad^3 psi = g3 r r r + g2 (r I + its two other orderings)."""
    r2 = r.dot(r)
    distance = ti.sqrt(r2)
    out = ti.math.vec4(0.0)
    if distance < softening_support:
        pair = softened_pair(r, r2, 1.0, softening_support)
        slopes = softened_derivatives(distance, softening_support)
        out = ti.math.vec4(-pair[1], -pair[0], -slopes[0], -slopes[1])
    else:
        inv_r = 1.0 / distance
        inv_r2 = inv_r * inv_r
        g1 = -inv_r * inv_r2
        out = ti.math.vec4(inv_r, g1, -3.0 * g1 * inv_r2, 15.0 * g1 * inv_r2 * inv_r2)
    return out


@ti.kernel
def far_field(
    use_quadrupole: ti.template(),
    tree: TreeNodes,
    start: Ints,
    source: Ints,
    coefficients: Coefficients,
    softening_support: float,
    n_nodes: ti.i32,
):
    """Each node's expansion coefficients C from its accepted pairs (module docstring)."""
    for n in range(n_nodes):
        c = ti.Vector([0.0] * LOCAL_COMPONENTS)
        z = tree.node_com[n]
        for e in range(start[n], start[n + 1]):
            b = source[e]
            r = z - tree.node_com[b]
            m = tree.node_mass[b]
            psi, g1, g2, g3 = radial_derivatives(r, softening_support)
            c[0] += m * psi
            for i in ti.static(range(3)):
                c[C1_AT + i] += m * g1 * r[i]
            for k in ti.static(range(len(RANK_2))):
                i, j = ti.static(RANK_2[k][0], RANK_2[k][1])
                c[C2_AT + k] += m * (g2 * r[i] * r[j] + ti.static(float(i == j)) * g1)
            if ti.static(use_quadrupole):
                # the source's second moment S = (Q + T I) / 3 enters as S : D / 2
                trace = tree.node_trace[b]
                q_r = tree.node_quadrupole[b] @ r
                r_q_r = r.dot(q_r)
                r2 = r.dot(r)
                c[0] += (g2 * r_q_r + trace * (g2 * r2 + 3.0 * g1)) / 6.0
                for i in ti.static(range(3)):
                    c[C1_AT + i] += ((g3 * r_q_r + trace * (g3 * r2 + 5.0 * g2)) * r[i] + 2.0 * g2 * q_r[i]) / 6.0
                for k in ti.static(range(len(RANK_3))):
                    i, j, l3 = ti.static(RANK_3[k])
                    delta_terms = 0.0
                    if ti.static(j == l3):
                        delta_terms += r[i]
                    if ti.static(i == l3):
                        delta_terms += r[j]
                    if ti.static(i == j):
                        delta_terms += r[l3]
                    c[C3_AT + k] += m * (g3 * r[i] * r[j] * r[l3] + g2 * delta_terms)
        for k in ti.static(range(LOCAL_COMPONENTS)):
            coefficients[n, k] = c[k]


@ti.func
def shifted(use_quadrupole: ti.template(), coefficients: ti.template(), n, y):
    """Node n's expansion re-centred at y from its centre of mass: the coefficients of the
    same cubic (or quadratic) about the new point."""
    c = ti.Vector([0.0] * LOCAL_COMPONENTS)
    for k in ti.static(range(LOCAL_COMPONENTS)):
        c[k] = coefficients[n, k]
    out = c
    for i in ti.static(range(3)):
        for j in ti.static(range(3)):
            # C1_i += C2_ij y_j ;  C0 += C1_i y_i + C2_ij y_i y_j / 2
            out[C1_AT + i] += c[INDEX_2[i][j]] * y[j]
            out[0] += 0.5 * c[INDEX_2[i][j]] * y[i] * y[j]
        out[0] += c[C1_AT + i] * y[i]
    if ti.static(use_quadrupole):
        for k in ti.static(range(len(RANK_2))):
            i, j = ti.static(RANK_2[k])
            for m in ti.static(range(3)):
                out[C2_AT + k] += c[INDEX_3[i][j][m]] * y[m]
        for i in ti.static(range(3)):
            for j in ti.static(range(3)):
                for m in ti.static(range(3)):
                    out[C1_AT + i] += 0.5 * c[INDEX_3[i][j][m]] * y[j] * y[m]
                    out[0] += c[INDEX_3[i][j][m]] * y[i] * y[j] * y[m] / 6.0
    return out


@ti.kernel
def shift_down(use_quadrupole: ti.template(), tree: TreeNodes, coefficients: Coefficients, begin: ti.i32, end: ti.i32):
    """Add each node's expansion (of its pairs and its ancestors') to its children's, for
    the nodes of one level (the levels above first)."""
    for n in range(begin, end):
        first = tree.node_first_child[n]
        for child in range(first, first + tree.node_child_count[n]):
            c = shifted(use_quadrupole, coefficients, n, tree.node_com[child] - tree.node_com[n])
            for k in ti.static(range(LOCAL_COMPONENTS)):
                coefficients[child, k] += c[k]


@ti.kernel
def evaluate_leaves(
    use_quadrupole: ti.template(),
    per_thread: ti.template(),
    first_leaf: ti.i32,
    end_leaf: ti.i32,
    leaves: Ints,
    kept: NearLists,
    position: Vectors,
    mass: Reals,
    active: Ints,
    active_only: ti.i32,
    tree: TreeNodes,
    parent: Ints,
    coefficients: Coefficients,
    start: Ints,
    source: Ints,
    far_start: Ints,
    output: GravityOutput,
    constant: float,
    softening_support: float,
):
    """Each particle's acceleration and potential: its leaf's expansion at its position,
    plus the particles of its leaf's near pairs (itself left out), summed as the tree walk
    sums its kept particles (gravity.particle_sum) from scratch lists of one array per
    component: those of the CPU thread that runs the leaf (per_thread) or, on a GPU, the
    leaf's own (slot = leaf - first_leaf).  A leaf whose near particles do not fit is
    skipped and raises kept.near_needed[0]; the caller grows the lists and runs again.
    interactions = the particles summed plus the accepted pairs of the leaf and its
    ancestors."""
    sources = ti.static((kept.near_x, kept.near_y, kept.near_z, kept.near_m, kept.near_index))
    for k in range(first_leaf, end_leaf):
        n = leaves[k]
        slot = k - first_leaf
        if ti.static(per_thread):
            slot = ti.global_thread_idx()
        near_terms = 0
        for e in range(start[n], start[n + 1]):
            near_terms += tree.node_count[source[e]]
        if slot >= kept.near_slots:
            kept.near_needed[1] = 1
        elif near_terms > kept.near_capacity:
            ti.atomic_max(kept.near_needed[0], near_terms)
        else:
            base = slot * kept.near_capacity
            stop = base
            for e in range(start[n], start[n + 1]):
                b = source[e]
                for j in range(tree.node_start[b], tree.node_start[b] + tree.node_count[b]):
                    xj = position[j]
                    kept.near_x[stop] = xj[0]
                    kept.near_y[stop] = xj[1]
                    kept.near_z[stop] = xj[2]
                    kept.near_m[stop] = mass[j]
                    kept.near_index[stop] = j
                    stop += 1
            far_terms = 0
            ancestor = n
            while ancestor >= 0:
                far_terms += far_start[ancestor + 1] - far_start[ancestor]
                ancestor = parent[ancestor]
            for i in range(tree.node_start[n], tree.node_start[n] + tree.node_count[n]):
                if active_only == 0 or active[i] != 0:
                    x = position[i]
                    c = shifted(use_quadrupole, coefficients, n, x - tree.node_com[n])
                    near = particle_sum(i, x, base, stop, sources, softening_support)
                    acc = ti.math.vec3(c[C1_AT] + near[0], c[C1_AT + 1] + near[1], c[C1_AT + 2] + near[2])
                    output.acceleration[i] = constant * acc
                    output.potential[i] = constant * (near[3] - c[0])
                    output.interactions[i] = near_terms - 1 + far_terms


class FastMultipole:
    """The walk's lists and the expansions of one backend, grown as the trees need."""

    def __init__(self, real):
        self._real = real
        self._counts = ti.ndarray(ti.i32, 3)
        self._capacity = {"stack": 1 << 12, "far": 0, "near": 0}
        self._lists = {}
        self._nodes = 0
        self.n_leaves = 0
        self.far_pairs = 0
        self.near_pairs = 0
        self._near_capacity = NEAR_CAPACITY
        self._near = None
        self._near_shape = None
        self._needed = ti.ndarray(ti.i32, 2)

    def _array(self, name: str, length: int, dtype=ti.i32, shape=None):
        """The array name with room for length entries (reallocated only to grow)."""
        array = self._lists.get(name)
        if array is None or array.shape[0] < length:
            capacity = length + length // 4
            if shape == "pairs":
                array = ti.Vector.ndarray(2, ti.i32, capacity)
            elif shape == "coefficients":
                array = ti.ndarray(self._real, (capacity, LOCAL_COMPONENTS))
            else:
                array = ti.ndarray(dtype, capacity)
            self._lists[name] = array
        return array

    def walk(self, tree, position, theta: float) -> None:
        """Radii, parents and the dual walk's pair lists, grouped by target."""
        n_nodes = tree.node_count
        nodes = tree.nodes()
        radius = self._array("radius", n_nodes, self._real)
        parent = self._array("parent", n_nodes)
        radii_and_parents(position, nodes, radius, parent, n_nodes)
        capacity = self._capacity
        capacity["far"] = capacity["far"] or 16 * n_nodes  # a first guess; then what the last walk needed
        capacity["near"] = capacity["near"] or 8 * n_nodes
        while True:  # again with longer lists if one was too short (rarely after the first step)
            stack = self._array("stack", capacity["stack"], shape="pairs")
            far = self._array("far", capacity["far"], shape="pairs")
            near = self._array("near", capacity["near"], shape="pairs")
            dual_walk(nodes, radius, theta, stack, far, near, self._counts)
            n_far, n_near, deepest = (int(v) for v in self._counts.to_numpy())
            fits = n_far <= far.shape[0] and n_near <= near.shape[0] and deepest <= stack.shape[0]
            capacity.update(far=max(n_far, capacity["far"]), near=max(n_near, capacity["near"]))
            if deepest > stack.shape[0]:  # a walk cut off by its stack knows only a lower bound of its depth
                capacity["stack"] = 2 * deepest
            if fits:
                break
        self.far_pairs, self.near_pairs, self._nodes = n_far, n_near, n_nodes
        leaves = np.flatnonzero(tree.child_count.to_numpy()[:n_nodes] == 0).astype(np.int32)
        self.n_leaves = len(leaves)
        self._array("leaves", self.n_leaves).from_numpy(np.resize(leaves, self._lists["leaves"].shape[0]))
        for name, pairs, n_pairs in (("far", far, n_far), ("near", near, n_near)):
            start = self._array(f"{name}_start", n_nodes + 1)
            source = self._array(f"{name}_source", 2 * n_pairs + 1)
            by_target(pairs, n_pairs, start, source, n_nodes)

    def evaluate(
        self,
        use_quadrupole: bool,
        tree,
        position,
        mass,
        active,
        active_only: bool,
        output,
        constant,
        softening_support: float,
    ) -> None:
        """Acceleration, potential and interaction counts of every (active) particle from
        the lists of the last walk."""
        n_nodes, nodes, lists = self._nodes, tree.nodes(), self._lists
        coefficients = self._array("coefficients", n_nodes, shape="coefficients")
        far_field(
            use_quadrupole, nodes, lists["far_start"], lists["far_source"], coefficients, softening_support, n_nodes
        )
        for begin, end in tree.levels:
            shift_down(use_quadrupole, nodes, coefficients, begin, end)
        threads = runtime.cpu_threads()  # scratch lists per CPU thread; on a GPU, per leaf of a launch
        while True:  # again with longer lists if a leaf's near particles did not fit (rarely after the first)
            slots = threads or max(1, min(self.n_leaves, SCRATCH_BYTES // (20 * self._near_capacity)))
            kept = self._near_lists(slots)
            per_launch = self.n_leaves if threads else slots
            for first in range(0, self.n_leaves, per_launch):
                evaluate_leaves(
                    use_quadrupole,
                    bool(threads),
                    first,
                    min(self.n_leaves, first + per_launch),
                    lists["leaves"],
                    kept,
                    position,
                    mass,
                    active,
                    int(active_only),
                    nodes,
                    lists["parent"],
                    coefficients,
                    lists["near_start"],
                    lists["near_source"],
                    lists["far_start"],
                    output,
                    constant,
                    softening_support,
                )
            needed = self._needed.to_numpy()
            if needed[1]:
                raise RuntimeError(f"an fmm leaf ran on a CPU thread id beyond the {slots} configured threads")
            if not needed[0]:
                break
            self._near_capacity = int(needed[0]) + int(needed[0]) // 4

    def _near_lists(self, slots: int):
        """The NearLists argument pack for slots leaves at a time (reallocated only when
        the slots or the capacity change)."""
        shape = (slots, self._near_capacity)
        if self._near_shape != shape:
            length = slots * self._near_capacity
            self._near = [ti.ndarray(self._real, length) for _ in range(4)] + [ti.ndarray(ti.i32, length)]
            self._near_shape = shape
        self._needed.fill(0)
        x, y, z, m, index = self._near
        return packed(
            NearLists,
            self,
            near_x=x,
            near_y=y,
            near_z=z,
            near_m=m,
            near_index=index,
            near_capacity=self._near_capacity,
            near_slots=slots,
            near_needed=self._needed,
        )
