"""Octree over Morton-sorted particles: build, multipole moments, walk order.

Every node is a contiguous range of the sorted particles that shares the first ``depth``
octal digits of its keys; its cell has side box_size / 2^depth.  Nodes are built one tree
level at a time: a node with more than ``leaf_size`` particles is split into the non-empty
octants of the next digit, after skipping digits that all its particles share (so chains of
one-child nodes never exist).  The children of a node are stored next to each other, and
each node stores ``next``, the node to visit after it when it is not opened, so the walk
needs no stack.  Node numbering is fixed by the keys alone, so every backend builds the
same tree from the same keys.
"""

import numpy as np
import taichi as ti

from ..groups import MULTIPOLE_COMPONENTS, group_nodes
from ..keys import BITS_PER_AXIS
from .grid import unmorton
from .types import Doubles, Ints, Keys, Matrices, Reals, Vectors, packed

# The walk's scratch lists (gravity.walk_and_evaluate) hold one group at a time: their
# first capacities, grown to what a group needs (at 1e6 particles, impact scene, the largest
# group needs 907 multipoles, 220 opened leaves and 1131 of their particles: about 100 KB in
# f32); one set per CPU thread, or on a GPU one per group of a launch, up to SCRATCH_BYTES.
TreeNodes = ti.types.argpack(
    node_start=Ints,
    node_count=Ints,
    node_child_count=Ints,
    node_depth=Ints,
    node_first_child=Ints,
    node_next=Ints,
    node_mass=Reals,
    node_com=Vectors,
    node_quadrupole=Matrices,
    node_trace=Reals,
    node_lower=Vectors,
    node_upper=Vectors,
    node_offset=Reals,
    node_key=Keys,
    node_least_acceleration=Reals,
)
"""The octree's node arrays (Octree, without the prefix), as the moments and the walk take
them (the prefix keeps the names of a kernel's arguments and locals apart): each node's
particle range, child count, depth, first child, next node in depth-first order (-1 at the
end), mass, centre of mass, quadrupole, trace, particle bounding box, centre-of-mass
offset from its cell centre, a Morton key inside its cell, and the error the adaptive
opening criterion allows a walk from it: the tolerance times the least |a| / G of gravity
among its particles at the previous evaluation (least_accelerations; zero until then)."""

WALK_NODE_ARRAYS = (
    "start",
    "count",
    "depth",
    "first_child",
    "next",
    "mass",
    "com",
    "quadrupole",
    "trace",
    "lower",
    "upper",
    "offset",
    "least_acceleration",
)
WalkNodes = ti.types.argpack(**{f"node_{name}": TreeNodes.members[f"node_{name}"] for name in WALK_NODE_ARRAYS})
"""The node arrays the gravity walk reads (TreeNodes less the child counts and keys: a
kernel's arguments hold at most 64 elements on the CPU, and the walk's are near that)."""

MULTIPOLE_NAMES = ("x", "y", "z", "m", "qxx", "qxy", "qxz", "qyy", "qyz", "qzz", "tr")  # MULTIPOLE_COMPONENTS

WalkLists = ti.types.argpack(
    group_node=Ints,
    needed=Ints,
    slots=ti.i32,
    node_capacity=ti.i32,
    leaf_capacity=ti.i32,
    kept_capacity=ti.i32,
    **{f"node_{name}": Reals for name in MULTIPOLE_NAMES},
    leaf_node=Ints,
    **{f"leaf_{name}": Reals for name in MULTIPOLE_NAMES},
    kept_x=Reals,
    kept_y=Reals,
    kept_z=Reals,
    kept_m=Reals,
    kept_index=Ints,
)
"""The walk's groups (the node of each) and its scratch lists (Octree.scratch), with their
capacities per slot, the number of slots, and needed (what a group that did not fit asked
for)."""

SCRATCH_CAPACITY = {"multipoles": 1024, "leaves": 256, "particles": 2048}
SCRATCH_BYTES = 1 << 31


@ti.func
def digit(key, depth):
    """Octal digit of key at tree depth (0 = top three bits)."""
    return ti.cast((key >> ti.u64(3 * (BITS_PER_AXIS - 1 - depth))) & ti.u64(7), ti.i32)


@ti.func
def octant_start(keys: ti.template(), start, end, depth, octant):
    """First index in [start, end) whose digit at depth is >= octant (keys sorted)."""
    lo = start
    hi = end
    while lo < hi:
        mid = (lo + hi) // 2
        if digit(keys[mid], depth) < octant:
            lo = mid + 1
        else:
            hi = mid
    return lo


@ti.kernel
def count_children(
    keys: Keys,
    node_start: Ints,
    node_count: Ints,
    node_depth: Ints,
    node_child_count: Ints,
    begin: ti.i32,
    end: ti.i32,
    leaf_size: ti.i32,
):
    for n in range(begin, end):
        start = node_start[n]
        stop = start + node_count[n]
        children = 0
        if node_count[n] > leaf_size:
            depth = node_depth[n]
            first = keys[start]
            last = keys[stop - 1]
            while depth < BITS_PER_AXIS and digit(first, depth) == digit(last, depth):
                depth += 1
            node_depth[n] = depth
            if depth < BITS_PER_AXIS:  # else all particles share one lattice cell: a leaf
                for octant in range(digit(first, depth), digit(last, depth) + 1):
                    if octant_start(keys, start, stop, depth, octant) < octant_start(
                        keys, start, stop, depth, octant + 1
                    ):
                        children += 1
        node_child_count[n] = children


@ti.kernel
def assign_children(
    node_child_count: Ints,
    node_first_child: Ints,
    begin: ti.i32,
    end: ti.i32,
    next_free: Ints,
):
    """Give the children of the level's nodes consecutive indices after the level (serial);
    next_free[0] = the first index after them."""
    free = end
    ti.loop_config(serialize=True)
    for n in range(begin, end):
        node_first_child[n] = ti.select(node_child_count[n] > 0, free, -1)
        free += node_child_count[n]
    next_free[0] = free


@ti.kernel
def make_children(
    keys: Keys,
    node_start: Ints,
    node_count: Ints,
    node_parent_count: Ints,
    node_depth: Ints,
    node_child_count: Ints,
    node_first_child: Ints,
    node_key: Keys,
    begin: ti.i32,
    end: ti.i32,
):
    for n in range(begin, end):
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
                    node_key[child] = keys[lo]
                    child += 1


@ti.func
def quadrupole_of_point(m, d):
    """m (3 d d^T - |d|^2 I): the traceless quadrupole of a point mass at offset d."""
    return m * (3.0 * d.outer_product(d) - d.dot(d) * ti.math.eye(3))


@ti.kernel
def node_moments(
    position: Vectors,
    mass: Reals,
    tree: TreeNodes,
    grid_meta: Doubles,
    offset_guard: ti.i32,
    begin: ti.i32,
    end: ti.i32,
):
    """Mass, centre of mass, traceless quadrupole about it and the trace of the second
    moment (sum m |x - com|^2, which softened multipoles need: see gravity.py), particle
    bounding box and the offset of the centre of mass from the cell's geometric centre
    (zero unless offset_guard: the walk then tests the paper's s/d < theta), for the nodes
    of one level (their children are done first).  A node of no particles keeps its
    moments: it is one another MPI rank computed (Octree.load)."""
    for n in range(begin, end):
        if tree.node_count[n] == 0:
            continue
        total = 0.0
        weighted = ti.math.vec3(0.0)
        quad = ti.math.mat3(0.0)
        trace = 0.0
        lower = ti.math.vec3(ti.math.inf)
        upper = ti.math.vec3(-ti.math.inf)
        if tree.node_child_count[n] == 0:
            start = tree.node_start[n]
            stop = start + tree.node_count[n]
            for j in range(start, stop):
                total += mass[j]
                weighted += mass[j] * position[j]
                lower = ti.min(lower, position[j])
                upper = ti.max(upper, position[j])
            com = weighted / total
            for j in range(start, stop):
                d = position[j] - com
                quad += quadrupole_of_point(mass[j], d)
                trace += mass[j] * d.dot(d)
            tree.node_com[n] = com
        else:
            first = tree.node_first_child[n]
            for c in range(first, first + tree.node_child_count[n]):
                total += tree.node_mass[c]
                weighted += tree.node_mass[c] * tree.node_com[c]
                lower = ti.min(lower, tree.node_lower[c])
                upper = ti.max(upper, tree.node_upper[c])
            com = weighted / total
            for c in range(first, first + tree.node_child_count[n]):
                d = tree.node_com[c] - com
                quad += tree.node_quadrupole[c] + quadrupole_of_point(tree.node_mass[c], d)
                trace += tree.node_trace[c] + tree.node_mass[c] * d.dot(d)
            tree.node_com[n] = com
        tree.node_mass[n] = total
        tree.node_quadrupole[n] = quad
        tree.node_trace[n] = trace
        # cell of the node: the first key with its low 3 (21 - depth) bits cleared
        free_bits = BITS_PER_AXIS - tree.node_depth[n]
        corner = unmorton((tree.node_key[n] >> ti.u64(3 * free_bits)) << ti.u64(3 * free_bits))
        cell_lattice = ti.cast(1 << free_bits, ti.f64)
        origin = ti.Vector([grid_meta[0], grid_meta[1], grid_meta[2]], dt=ti.f64)
        centre = origin + (ti.cast(corner, ti.f64) + 0.5 * cell_lattice) / grid_meta[3]
        offset = ti.cast((ti.cast(tree.node_com[n], ti.f64) - centre).norm(), float)
        tree.node_offset[n] = ti.select(offset_guard != 0, offset, 0.0)
        tree.node_lower[n] = lower
        tree.node_upper[n] = upper


@ti.kernel
def least_accelerations(acceleration: Vectors, factor: float, tree: TreeNodes, begin: ti.i32, end: ti.i32):
    """Each node's least |a| among its particles times factor (acceleration: gravity's, at
    the previous evaluation), for the nodes of one level (their children are done first);
    a node of no particles (another MPI rank's) is never a walk group and keeps zero."""
    for n in range(begin, end):
        least = 0.0
        if tree.node_count[n] > 0:
            least = ti.math.inf
            if tree.node_child_count[n] == 0:
                for j in range(tree.node_start[n], tree.node_start[n] + tree.node_count[n]):
                    least = ti.min(least, factor * acceleration[j].norm())
            else:
                first = tree.node_first_child[n]
                for c in range(first, first + tree.node_child_count[n]):
                    if tree.node_count[c] > 0:
                        least = ti.min(least, tree.node_least_acceleration[c])
        tree.node_least_acceleration[n] = least


@ti.kernel
def link_next(
    node_child_count: Ints,
    node_first_child: Ints,
    node_next: Ints,
    begin: ti.i32,
    end: ti.i32,
):
    """next of each child: its next sibling, or its parent's next for the last child."""
    for n in range(begin, end):
        first = node_first_child[n]
        count = node_child_count[n]
        for k in range(count):
            node_next[first + k] = ti.select(k + 1 < count, first + k + 1, node_next[n])


class Octree:
    """Node arrays of one backend, rebuilt from the sorted keys every step."""

    NODE_ARRAYS = (
        "start",
        "count",
        "parent_count",
        "depth",
        "child_count",
        "first_child",
        "next",
        "mass",
        "com",
        "quadrupole",
        "trace",
        "lower",
        "upper",
        "offset",
        "key",
        "least_acceleration",
    )

    def __init__(self, n_particles: int, real):
        self._real = real
        self.capacity = 0
        # a start that fits typical trees (about N / 4 nodes with leaves of 16); build() grows it
        self._allocate(n_particles // 2 + 64)
        self.n_particles = n_particles
        self._next_free = ti.ndarray(ti.i32, 1)
        self.levels: list[tuple[int, int]] = []
        # the walk's groups (kernels.groups), and the scratch lists of gravity.walk_and_evaluate
        self.group_node = ti.ndarray(ti.i32, n_particles)
        self.n_groups = 0
        self.given_groups = None  # the groups of a tree given by load()
        self.scratch_capacity = dict(SCRATCH_CAPACITY)
        self.scratch_needed = ti.ndarray(ti.i32, 4)  # multipoles, leaves, particles; a thread id out of range
        self._scratch = None
        self._scratch_shape = None

    def resize(self, n_particles: int) -> None:
        """Serve n_particles from now on; the node arrays are kept (build() or load() follows)."""
        self.n_particles = n_particles
        self.group_node = ti.ndarray(ti.i32, n_particles)
        self.n_groups = 0
        self.levels = []
        self.given_groups = None

    def _allocate(self, capacity: int) -> None:
        """Node arrays for capacity nodes, keeping the first self.capacity nodes' values."""
        real, old = self._real, {name: getattr(self, name, None) for name in self.NODE_ARRAYS}
        for name in self.NODE_ARRAYS:
            if name in ("mass", "trace", "offset", "least_acceleration"):
                array = ti.ndarray(real, capacity)
            elif name in ("com", "lower", "upper"):
                array = ti.Vector.ndarray(3, real, capacity)
            elif name == "quadrupole":
                array = ti.Matrix.ndarray(3, 3, real, capacity)
            elif name == "key":
                array = ti.ndarray(ti.u64, capacity)
            else:
                array = ti.ndarray(ti.i32, capacity)
            if old[name] is not None:
                values = array.to_numpy()
                values[: self.capacity] = old[name].to_numpy()
                array.from_numpy(values)
            setattr(self, name, array)
        self.capacity = capacity

    def walk_groups(self, group_size: int, active: np.ndarray | None = None) -> None:
        """Choose the groups of the walk (kernels.groups.group_nodes) for this tree; given
        which particles are active (in the sorted order), only the groups holding one."""
        m = self.node_count
        arrays = [a.to_numpy()[:m] for a in (self.start, self.count, self.parent_count, self.child_count)]
        nodes = group_nodes(*arrays, group_size) if self.given_groups is None else self.given_groups
        if active is not None:
            before = np.concatenate([[0], np.cumsum(active, dtype=np.int64)])
            start, count = arrays[0][nodes], arrays[1][nodes]
            nodes = nodes[before[start + count] > before[start]]
        self.n_groups = len(nodes)
        self.group_node.from_numpy(np.resize(nodes, self.group_node.shape[0]))

    def scratch_slot_bytes(self) -> int:
        """Bytes of one set of scratch lists at the current capacities (8 per entry: f64)."""
        c = self.scratch_capacity
        return 8 * (
            MULTIPOLE_COMPONENTS * c["multipoles"] + (MULTIPOLE_COMPONENTS + 1) * c["leaves"] + 5 * c["particles"]
        )

    def scratch_slots(self) -> int:
        """Groups evaluated at once on a GPU: all of them, or as many as SCRATCH_BYTES holds."""
        return max(1, min(self.n_groups, SCRATCH_BYTES // self.scratch_slot_bytes()))

    def scratch(self, slots: int) -> tuple:
        """The scratch lists of gravity.walk_and_evaluate for slots groups at a time, one
        array per component (contiguous loads).  Per slot: scratch_capacity["multipoles"]
        entries of x, y, z, mass, Qxx, Qxy, Qxz, Qyy, Qyz, Qzz, trace; as many entries as
        there are "leaves" for the opened leaves' nodes and for the leaves a subgroup uses
        as multipoles (the same 11 components); and "particles" entries for the particles a
        subgroup keeps (x, y, z, mass, index).  Reallocated only when the slots or the
        capacities change."""
        c = self.scratch_capacity
        shape = (slots, c["multipoles"], c["leaves"], c["particles"])
        if self._scratch_shape != shape:
            real = self._real
            nodes = tuple(ti.ndarray(real, slots * c["multipoles"]) for _ in range(MULTIPOLE_COMPONENTS))
            leaf_node = ti.ndarray(ti.i32, slots * c["leaves"])
            leaves = tuple(ti.ndarray(real, slots * c["leaves"]) for _ in range(MULTIPOLE_COMPONENTS))
            kept = tuple(ti.ndarray(real, slots * c["particles"]) for _ in range(4))
            kept += (ti.ndarray(ti.i32, slots * c["particles"]),)
            self._scratch, self._scratch_shape = (nodes, leaf_node, leaves, kept), shape
        return self._scratch

    def grow_scratch(self, needed) -> None:
        """Capacities for at least the needed lengths (multipoles, leaves, particles), with
        a quarter to spare."""
        for key, length in zip(("multipoles", "leaves", "particles"), needed):
            if length > self.scratch_capacity[key]:
                self.scratch_capacity[key] = int(length) + int(length) // 4

    def nodes(self):
        """The TreeNodes argument pack of the node arrays."""
        return packed(
            TreeNodes, self, **{name: getattr(self, name.removeprefix("node_")) for name in TreeNodes.members}
        )

    def walk_nodes(self):
        """The WalkNodes argument pack of the node arrays the walk reads."""
        return packed(WalkNodes, self, **{f"node_{name}": getattr(self, name) for name in WALK_NODE_ARRAYS})

    def walk_lists(self, slots: int):
        """The WalkLists argument pack: the groups, and the scratch lists for slots groups
        at a time."""
        c = self.scratch_capacity
        node_lists, leaf_node, leaf_multipoles, kept = self.scratch(slots)
        lists = {
            "group_node": self.group_node,
            "needed": self.scratch_needed,
            "slots": slots,
            "node_capacity": c["multipoles"],
            "leaf_capacity": c["leaves"],
            "kept_capacity": c["particles"],
            "leaf_node": leaf_node,
        }
        lists.update((f"node_{name}", array) for name, array in zip(MULTIPOLE_NAMES, node_lists))
        lists.update((f"leaf_{name}", array) for name, array in zip(MULTIPOLE_NAMES, leaf_multipoles))
        lists.update(zip(("kept_x", "kept_y", "kept_z", "kept_m", "kept_index"), kept))
        return packed(WalkLists, self, **lists)

    @property
    def node_count(self) -> int:
        return self.levels[-1][1] if self.levels else 0

    def load(
        self,
        nodes: dict[str, np.ndarray],
        levels: list[tuple[int, int]],
        groups: np.ndarray,
        position,
        mass,
        grid_meta,
        offset_guard: bool,
    ) -> None:
        """A tree given node by node (an MPI domain's locally essential tree: see
        kernels/mpi/let.py): nodes holds start, count, parent_count, depth, child_count,
        first_child and key of each node, numbered level by level (levels: the ranges),
        children consecutive; the moments (mass, com, quadrupole, trace, lower, upper,
        offset) of the nodes of no particles, which keep them; the others' are computed
        here as build() computes them.  groups: the nodes walked (with their particles)."""
        m = len(nodes["count"])
        if m > self.capacity:
            self._allocate(max(m, self.capacity * 3 // 2))
        for name, values in nodes.items():
            array = getattr(self, name)
            full = np.zeros((self.capacity, *values.shape[1:]), dtype=values.dtype)
            full[:m] = values
            array.from_numpy(full)
        self.levels = list(levels)
        self.given_groups = np.asarray(groups, dtype=np.int32)
        for begin, end in reversed(self.levels):
            node_moments(position, mass, self.nodes(), grid_meta, int(offset_guard), begin, end)
        next_node = np.full(self.capacity, -1, dtype=np.int32)
        self.next.from_numpy(next_node)
        for begin, end in self.levels:
            link_next(self.child_count, self.first_child, self.next, begin, end)

    def set_least_accelerations(self, acceleration, factor: float) -> None:
        """node_least_acceleration of every node: factor times the least |a| of the
        particles' gravity (sorted order) among its own."""
        for begin, end in reversed(self.levels):
            least_accelerations(acceleration, factor, self.nodes(), begin, end)

    def read(self, *names: str) -> dict[str, np.ndarray]:
        """The node arrays named (Octree.NODE_ARRAYS), for the nodes built."""
        return {name: getattr(self, name).to_numpy()[: self.node_count] for name in names}

    def build(self, keys, position, mass, leaf_size: int, grid_meta, offset_guard: bool) -> None:
        self.given_groups = None
        set_root(keys, self.start, self.count, self.parent_count, self.depth, self.next, self.key, self.n_particles)
        self.levels = []
        begin, end = 0, 1
        while begin < end:
            self.levels.append((begin, end))
            count_children(keys, self.start, self.count, self.depth, self.child_count, begin, end, leaf_size)
            assign_children(self.child_count, self.first_child, begin, end, self._next_free)
            new_end = int(self._next_free.to_numpy()[0])
            if new_end > self.capacity:
                self._allocate(max(new_end, self.capacity * 3 // 2))
            children = (self.start, self.count, self.parent_count, self.depth, self.child_count, self.first_child)
            make_children(keys, *children, self.key, begin, end)
            begin, end = end, new_end
        for begin, end in reversed(self.levels):
            node_moments(position, mass, self.nodes(), grid_meta, int(offset_guard), begin, end)
        for begin, end in self.levels:
            link_next(self.child_count, self.first_child, self.next, begin, end)


@ti.kernel
def set_root(
    keys: Keys,
    node_start: Ints,
    node_count: Ints,
    node_parent_count: Ints,
    node_depth: Ints,
    node_next: Ints,
    node_key: Keys,
    n: ti.i32,
):
    for _ in range(1):
        node_key[0] = keys[0]
        node_start[0] = 0
        node_count[0] = n
        node_parent_count[0] = 2**31 - 1  # the root has no parent: a group if small enough
        node_depth[0] = 0
        node_next[0] = -1
