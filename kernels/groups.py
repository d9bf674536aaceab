"""The groups of the tree walk, shared by every backend: which nodes are walked once for
all their particles, and how their interaction lists are cut into batches that fit the
list buffer (the Warp backend's; the Taichi walk evaluates each group's lists as it makes
them).  Host-side numpy on the node arrays; the walks themselves are kernels."""

from __future__ import annotations

import numpy as np

MULTIPOLE_COMPONENTS = 11  # a multipole in a list: centre of mass (3), mass, quadrupole (6), trace
LIST_CAPACITY = 1 << 22  # interaction-list entries held at once (11 numbers each: 176 MiB in f32)


def group_nodes(start, count, parent_count, child_count, group_size: int) -> np.ndarray:
    """The largest nodes with at most group_size particles, plus leaves that could not be
    split below it, in particle order: they partition the particles into contiguous ranges."""
    is_group = ((count <= group_size) & (parent_count > group_size)) | ((count > group_size) & (child_count == 0))
    nodes = np.flatnonzero(is_group)
    return nodes[np.argsort(start[nodes], kind="stable")].astype(np.int32)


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
