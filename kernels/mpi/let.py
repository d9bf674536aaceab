"""The locally essential tree of an MPI domain: the part of the one-process octree that the
walks of the domain's own groups visit, with the same nodes, numbers and moments.

The one-process tree (kernels/taichi/tree.py) is fixed by the keys: a node is the set of
particles sharing its first digits, split into octants when it holds more than leaf_size.
Here it is cut into three parts (host numpy, on every rank):

* **Units** (``units_of``): for each top cell, the coarsest octree cell above it that holds
  at most ``threshold`` (the walk's group size, or the leaf size if larger) particles, or
  the top cell itself.  Each unit's particles are one node of the tree, every group and
  every leaf lies inside one unit, and domains are cut between units, so no group or leaf
  is shared by two ranks.
* **The top tree** (``top_tree``): the nodes above the units, built from the units' first
  and last keys and counts alone, the same on every rank; its moments come from the units'
  moments, which every rank gathers.
* **The own subtrees** (``subtrees``): the nodes of the own units, built from the own keys
  as the backend's builder builds them.

From each other rank come, for each of its units that some group of this domain may open,
the pruned subtree below it (``export``): nodes accepted for every unit box of this domain
(by the walk's own test, with a margin for the walk's rounding) are sent as moments, opened
leaves with their particles.  A walk of an own group on the assembled tree (``assemble``)
then visits what it visits in one process, in the same order, with the same numbers.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass

import numpy as np

from ..keys import BITS_PER_AXIS

MOMENTS = ("mass", "com", "quadrupole", "trace", "lower", "upper", "offset")
MOMENT_WIDTHS = {"mass": 1, "com": 3, "quadrupole": 9, "trace": 1, "lower": 3, "upper": 3, "offset": 1}
ROOT_PARENT_COUNT = 2**31 - 1  # the root has no parent (tree.set_root)
ACCEPT_MARGIN = 1e-5
"""The host's test of a node against a domain asks for this relative room, so that a node
it accepts is accepted by the walk's own arithmetic (float32) for every group."""
FRONTIER, LEAF, INTERNAL = 0, 1, 2  # what an exported node is: moments only, with particles, with children


def digit(keys: np.ndarray, depth) -> np.ndarray:
    """Octal digit of keys at tree depth (0: the top three bits), as tree.digit."""
    return (
        (keys >> (np.uint64(3) * (np.uint64(BITS_PER_AXIS - 1) - np.asarray(depth, dtype=np.uint64)))) & np.uint64(7)
    ).astype(np.int64)


def offsets_within(lengths: np.ndarray) -> np.ndarray:
    """0, 1, .., n_k - 1 for each length n_k in turn: each item's place in its run."""
    lengths = np.asarray(lengths, dtype=np.int64)
    return np.arange(lengths.sum()) - np.repeat(np.cumsum(lengths) - lengths, lengths)


def ranges(starts: np.ndarray, lengths: np.ndarray) -> np.ndarray:
    """The indices start_k .. start_k + n_k - 1 of each range in turn."""
    return np.repeat(np.asarray(starts, dtype=np.int64), lengths) + offsets_within(lengths)


def common_digits(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """How many leading octal digits keys a and b share (0 .. BITS_PER_AXIS)."""
    shared = np.zeros(np.shape(a), dtype=np.int64)
    still = np.ones(np.shape(a), dtype=bool)
    for depth in range(BITS_PER_AXIS):
        still &= digit(a, depth) == digit(b, depth)
        shared += still
    return shared


def units_of(top_prefix: np.ndarray, top_count: np.ndarray, top_level: int, threshold: int):
    """For the occupied top cells (sorted prefixes at top_level, particle counts): the unit
    of each (an index into the units), and the units' levels and prefixes (module
    docstring)."""
    level = np.full(len(top_prefix), top_level, dtype=np.int64)
    for coarser in range(top_level, -1, -1):
        ancestor = top_prefix >> np.uint64(3 * (top_level - coarser))
        prefixes, inverse = np.unique(ancestor, return_inverse=True)
        counts = np.bincount(inverse, weights=top_count, minlength=len(prefixes))
        level[counts[inverse] <= threshold] = coarser
    prefix = top_prefix >> (np.uint64(3) * (np.uint64(top_level) - level.astype(np.uint64)))
    change = np.ones(len(top_prefix), dtype=bool)
    change[1:] = (level[1:] != level[:-1]) | (prefix[1:] != prefix[:-1])
    unit = np.cumsum(change) - 1
    return unit, level[change], prefix[change]


@dataclass
class NodeTable:
    """Nodes in no particular numbering: each one's parent (an index here, -1 for the
    root), rank among its siblings (octant order), tree level (root 0), and the fields of
    the backend's tree (start, count, parent_count, depth, key); unit: the unit a node is
    the node of (-1 otherwise)."""

    parent: np.ndarray
    sibling: np.ndarray
    level: np.ndarray
    start: np.ndarray
    count: np.ndarray
    parent_count: np.ndarray
    depth: np.ndarray
    key: np.ndarray
    unit: np.ndarray

    @classmethod
    def empty(cls) -> NodeTable:
        return cls(*(np.zeros(0, np.uint64 if name == "key" else np.int64) for name in cls.__dataclass_fields__))

    def __len__(self) -> int:
        return len(self.parent)

    def extend(self, other: NodeTable) -> None:
        """Add other's nodes as they are (their parents already index this table)."""
        for name in self.__dataclass_fields__:
            setattr(self, name, np.concatenate([getattr(self, name), getattr(other, name)]))

    def attach(self, other: NodeTable, roots: np.ndarray) -> None:
        """Add other's nodes below this table's nodes roots: a parent p >= 0 of other is its
        node p, a parent -2 - k this table's node roots[k]."""
        below_root = other.parent < 0
        parent = other.parent + len(self)
        parent[below_root] = roots[-2 - other.parent[below_root]]
        self.extend(NodeTable(**{**vars(other), "parent": parent}))


def top_tree(first_key: np.ndarray, last_key: np.ndarray, count: np.ndarray, leaf_size: int) -> NodeTable:
    """The nodes above the units and the units' own nodes (module docstring), from the
    units' first and last keys and particle counts (Morton order)."""
    rows = []  # parent, sibling, level, count, parent_count, depth, key, unit
    pending = deque([(0, len(count), -1, 0, 0, 0, ROOT_PARENT_COUNT)])  # units [a, b), parent, sibling, level, ...
    while pending:
        a, b, parent, sibling, level, start_depth, parent_count = pending.popleft()
        total = int(count[a:b].sum())
        index = len(rows)
        if b - a == 1:  # a unit's node: split (later) as the builder splits it
            depth = start_depth
            if total > leaf_size:
                depth = max(start_depth, int(common_digits(first_key[a], last_key[a])))
            rows.append((parent, sibling, level, total, parent_count, depth, first_key[a], a))
            continue
        depth = max(start_depth, int(common_digits(first_key[a], last_key[b - 1])))
        rows.append((parent, sibling, level, total, parent_count, depth, first_key[a], -1))
        octant = digit(first_key[a:b], depth)
        edges = np.flatnonzero(np.diff(octant)) + 1
        bounds = np.concatenate([[0], edges, [b - a]]) + a
        for k in range(len(bounds) - 1):
            pending.append((int(bounds[k]), int(bounds[k + 1]), index, k, level + 1, depth + 1, total))
    parent, sibling, level, total, parent_count, depth, key, unit = (np.array(c) for c in zip(*rows))
    return NodeTable(
        parent.astype(np.int64),
        sibling.astype(np.int64),
        level.astype(np.int64),
        np.zeros(len(rows), np.int64),
        total.astype(np.int64),
        parent_count.astype(np.int64),
        depth.astype(np.int64),
        key.astype(np.uint64),
        unit.astype(np.int64),
    )


def subtrees(keys: np.ndarray, roots: NodeTable, root_index: np.ndarray, leaf_size: int) -> NodeTable:
    """The nodes below the given roots (nodes of table roots at root_index, with start and
    count into keys, sorted), split as the backend's builder splits them: a node of more
    than leaf_size particles takes the depth of its particles' first differing digit and
    one child per occupied octant there.  The roots' depths are updated in roots; parents
    of the nodes returned index roots (as -2 - position in root_index) or the nodes."""
    table = NodeTable.empty()
    start = roots.start[root_index]
    count = roots.count[root_index]
    depth = roots.depth[root_index].copy()
    parent_in_table = -2 - np.arange(len(root_index))
    level = roots.level[root_index]
    first_index = 0  # index in table of the current level's first node (for the roots: none)
    is_root = True
    while len(start):
        split = count > leaf_size
        shared = common_digits(keys[start], keys[start + count - 1])
        # a root's depth was set from the same keys (top_tree); a child starts at its parent's split + 1
        depth = np.where(split, np.maximum(depth, shared), depth)
        if not is_root:
            table.depth[first_index : first_index + len(start)] = depth
        splitting = np.flatnonzero(split & (depth < BITS_PER_AXIS))
        if splitting.size == 0:
            break
        lengths = count[splitting]
        owner = np.repeat(splitting, lengths)
        index = ranges(start[splitting], lengths)
        octant = digit(keys[index], depth[owner])
        change = np.ones(len(index), dtype=bool)
        change[1:] = (owner[1:] != owner[:-1]) | (octant[1:] != octant[:-1])
        child_start = index[change]
        child_owner = owner[change]
        child_count = np.diff(np.concatenate([np.flatnonzero(change), [len(index)]]))
        first_of_owner = np.flatnonzero(np.concatenate([[True], child_owner[1:] != child_owner[:-1]]))
        sibling = offsets_within(np.diff(np.append(first_of_owner, len(child_owner))))
        parents = parent_in_table[child_owner] if is_root else first_index + child_owner
        children = NodeTable(
            parent=parents.astype(np.int64),
            sibling=sibling.astype(np.int64),
            level=(level[child_owner] + 1).astype(np.int64),
            start=child_start.astype(np.int64),
            count=child_count.astype(np.int64),
            parent_count=count[child_owner].astype(np.int64),
            depth=(depth[child_owner] + 1).astype(np.int64),
            key=keys[child_start],
            unit=np.full(len(child_owner), -1, np.int64),
        )
        if is_root:
            roots.depth[root_index] = depth
        first_index = len(table)
        table.extend(children)
        start, count, depth, level = children.start, children.count, children.depth.copy(), children.level
        is_root = False
    if is_root:
        roots.depth[root_index] = depth
    return table


def numbered(table: NodeTable):
    """The nodes numbered level by level, siblings consecutive in octant order, as the
    backend's builder numbers them: (new index of each node, level ranges, first child
    and child count per new index)."""
    n = len(table)
    new = np.full(n, -1, dtype=np.int64)
    levels = []
    next_index = 0
    for level in range(int(table.level.max()) + 1):
        members = np.flatnonzero(table.level == level)
        parent_new = new[table.parent[members]] if level > 0 else np.zeros(len(members), np.int64)
        order = members[np.lexsort((table.sibling[members], parent_new))]
        new[order] = np.arange(next_index, next_index + len(order))
        levels.append((next_index, next_index + len(order)))
        next_index += len(order)
    first_child = np.full(n, -1, dtype=np.int64)
    child_count = np.zeros(n, dtype=np.int64)
    has_parent = table.parent >= 0
    parents = new[table.parent[has_parent]]
    children = new[has_parent]
    np.add.at(child_count, parents, 1)
    first = np.full(n, np.iinfo(np.int64).max)
    np.minimum.at(first, parents, children)
    first_child[child_count > 0] = first[child_count > 0]
    return new, levels, first_child, child_count


def accepted_for_boxes(
    com, depth, lower, upper, offset, box_lower, box_upper, box_size: float, theta: float
) -> np.ndarray:
    """Whether each node (its centre of mass, depth, particle box and offset) would be used
    as a multipole by a walk from any box inside one of the given boxes (gravity.accepts,
    with ACCEPT_MARGIN): its particle box apart from every box, and its side below theta
    times its distance to each box less its offset."""
    result = np.ones(len(com), dtype=bool)
    if len(box_lower) == 0 or len(com) == 0:
        return result
    side = box_size / np.exp2(depth.astype(np.float64))
    rows = max(1, (1 << 20) // len(box_lower))
    for first in range(0, len(com), rows):
        c = com[first : first + rows, None, :]
        gap = np.maximum(np.maximum(box_lower[None] - c, 0.0), c - box_upper[None])
        nearest = np.sqrt((gap * gap).sum(axis=-1))
        apart = np.any(lower[first : first + rows, None, :] > box_upper[None], axis=-1) | np.any(
            upper[first : first + rows, None, :] < box_lower[None], axis=-1
        )
        room = theta * (nearest - offset[first : first + rows, None]) * (1.0 - ACCEPT_MARGIN)
        close_enough = side[first : first + rows, None] * (1.0 + ACCEPT_MARGIN) < room
        result[first : first + rows] = np.all(apart & close_enough, axis=1)
    return result


def moment_rows(nodes: dict[str, np.ndarray], which: np.ndarray) -> np.ndarray:
    """The moments (MOMENTS) of the nodes which, as rows of float64 (exact for float32)."""
    return np.concatenate(
        [nodes[name][which].reshape(len(which), MOMENT_WIDTHS[name]).astype(np.float64) for name in MOMENTS], axis=1
    )


def moments_of_rows(rows: np.ndarray, real) -> dict[str, np.ndarray]:
    """The MOMENTS arrays of moment_rows' rows, in the backend's precision."""
    shapes = {"com": (3,), "quadrupole": (3, 3), "lower": (3,), "upper": (3,)}
    out, column = {}, 0
    for name in MOMENTS:
        width = MOMENT_WIDTHS[name]
        out[name] = rows[:, column : column + width].astype(real).reshape((len(rows), *shapes.get(name, ())))
        if name not in shapes:
            out[name] = out[name].reshape(len(rows))
        column += width
    return out


def export(
    nodes: dict[str, np.ndarray],
    roots: np.ndarray,
    units: np.ndarray,
    box_lower: np.ndarray,
    box_upper: np.ndarray,
    box_size: float,
    theta: float,
) -> dict[str, np.ndarray]:
    """What a domain with the unit boxes [box_lower, box_upper] needs of the subtrees below
    the nodes roots (the units units) of a numbered tree (nodes: the backend's arrays):
    breadth first from each root not accepted for every box, each child accepted (moments,
    FRONTIER), an opened leaf (LEAF, with its particles) or opened with children (INTERNAL).
    Rows: unit, parent (a row, -1 for a root), round (0 for a root), sibling, depth, count,
    key, kind, first particle (own index), moments; none for no roots."""

    def accepted(which):
        com, lower, upper, offset = (
            nodes[name][which].astype(np.float64) for name in ("com", "lower", "upper", "offset")
        )
        depth = nodes["depth"][which]
        return accepted_for_boxes(com, depth, lower, upper, offset, box_lower, box_upper, box_size, theta)

    opened = ~accepted(roots)
    current = roots[opened]
    parent_row = np.full(len(current), -1, dtype=np.int64)
    unit = units[opened]
    sibling = np.zeros(len(current), dtype=np.int64)
    kind = np.where(nodes["child_count"][current] > 0, INTERNAL, LEAF)
    pieces = []
    round_number = 0
    row_base = 0
    while len(current):
        rounds = np.full(len(current), round_number)
        pieces.append(
            {"node": current, "unit": unit, "parent": parent_row, "round": rounds, "sibling": sibling, "kind": kind}
        )
        expand = np.flatnonzero(kind == INTERNAL)
        counts = nodes["child_count"][current[expand]]
        owner = np.repeat(expand, counts)
        offsets = offsets_within(counts)
        children = nodes["first_child"][current[owner]] + offsets
        is_accepted = accepted(children)
        kind = np.where(is_accepted, FRONTIER, np.where(nodes["child_count"][children] > 0, INTERNAL, LEAF))
        parent_row = row_base + owner
        unit = unit[owner]
        sibling = offsets
        row_base += len(current)
        current = children
        round_number += 1
    empty = np.zeros(0, np.int64)
    pieces = pieces or [
        {"node": empty, "unit": empty, "parent": empty, "round": empty, "sibling": empty, "kind": empty}
    ]
    rows = {name: np.concatenate([piece[name] for piece in pieces]) for name in pieces[0]}
    node = rows.pop("node")
    for name in ("depth", "count", "key", "start"):
        rows[name] = nodes[name][node].astype(np.uint64 if name == "key" else np.int64)
    rows["moments"] = moment_rows(nodes, node)
    return rows
