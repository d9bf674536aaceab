"""The locally essential tree's host builder (kernels/mpi/let.py) against the backend's own:
cut into units and rebuilt as top tree plus subtrees, the tree has the backend's nodes in
the backend's numbering, and loaded node by node it has the backend's moments, bit for bit."""

from __future__ import annotations

import numpy as np
import pytest

from kernels.keys import BITS_PER_AXIS, choose_key_box, morton_keys
from kernels.mpi import let
from kernels.params import GravityParams
from kernels.taichi import TaichiBackend

STRUCTURE = ("start", "count", "parent_count", "depth", "child_count", "first_child")


def clumpy_particles(n: int, seed: int = 3):
    rng = np.random.default_rng(seed)
    x = np.concatenate([rng.normal(size=(n // 2, 3)) * 0.3, rng.normal(size=(n - n // 2, 3)) * 0.1 + 1.0])
    x[:5] *= 40.0  # a few far particles: long one-child chains, skipped digits
    m = rng.uniform(0.5, 1.5, n)
    box = choose_key_box(x.min(0), x.max(0), sample=x[::5])
    keys = morton_keys(x, box)
    order = np.argsort(keys, kind="stable")
    return keys[order], x[order], m[order], box


@pytest.mark.parametrize("top_level", [2, 4, 6])
def test_units_top_tree_and_subtrees_are_the_backends_tree(top_level):
    keys, x, m, box = clumpy_particles(20000)
    gravity = GravityParams(constant=1.0, theta=0.7, offset_guard=True, softening=0.01, quadrupole=True,
                            leaf_size=16, group_size=128, subgroup_size=32, method="tree")  # fmt: skip
    backend = TaichiBackend(len(keys), precision="f64")
    backend.set_arrays(position=x, mass=m)
    backend.sort(box)
    backend.build_tree(gravity)
    reference = backend.tree_nodes(*STRUCTURE, "key", *let.MOMENTS)

    shift = np.uint64(3 * (BITS_PER_AXIS - top_level))
    top, counts = np.unique(keys >> shift, return_counts=True)
    unit, _, _ = let.units_of(top, counts, top_level, gravity.group_size)
    unit_count = np.bincount(unit, weights=counts).astype(np.int64)
    unit_start = np.concatenate([[0], np.cumsum(unit_count)[:-1]])
    table = let.top_tree(keys[unit_start], keys[unit_start + unit_count - 1], unit_count, gravity.leaf_size)
    rows = np.flatnonzero(table.unit >= 0)
    table.start[rows] = unit_start[table.unit[rows]]
    top_nodes = len(table)
    table.attach(let.subtrees(keys, table, rows, gravity.leaf_size), rows)
    new, levels, first_child, child_count = let.numbered(table)
    order = np.argsort(new)
    built = {"start": table.start[order], "count": table.count[order], "parent_count": table.parent_count[order],
             "depth": table.depth[order], "child_count": child_count, "first_child": first_child}  # fmt: skip
    assert len(table) == len(reference["count"])
    inside_units = np.zeros(len(table), dtype=bool)
    inside_units[new[rows]] = True
    inside_units[new[top_nodes:]] = True
    for name in STRUCTURE:
        if name == "start":  # the top tree's nodes have no particle range of their own here
            assert np.array_equal(built[name][inside_units], reference[name][inside_units])
        else:
            assert np.array_equal(built[name], reference[name]), name
    # every group and every leaf lies inside one unit
    groups = (reference["count"] <= 128) & (reference["parent_count"] > 128)
    assert np.all(inside_units[groups])

    loaded = TaichiBackend(len(keys), precision="f64")
    loaded.set_arrays(position=x, mass=m)
    loaded.sort(box)
    nodes = {name: values.astype(np.int32) for name, values in built.items()}
    nodes["key"] = table.key[order]
    loaded.load_tree(gravity, nodes, levels, np.zeros(0))
    moments = loaded.tree_nodes(*let.MOMENTS)
    for name in let.MOMENTS:
        assert np.array_equal(moments[name], reference[name]), name


def test_accepted_for_boxes_is_the_walks_test_for_every_box_inside():
    """A node accepted for boxes is accepted for any box inside one of them, and a node
    whose particle box overlaps a box is not."""
    rng = np.random.default_rng(5)
    com = rng.uniform(-4, 4, size=(2000, 3))
    depth = rng.integers(1, 6, size=2000)
    lower, upper = com - 0.05, com + 0.05
    offset = rng.uniform(0, 0.05, size=2000)
    box_lower, box_upper = np.array([[0.0, 0, 0], [1.0, 1, 1]]), np.array([[0.5, 0.5, 0.5], [1.5, 1.5, 1.5]])
    accepted = let.accepted_for_boxes(com, depth, lower, upper, offset, box_lower, box_upper, 8.0, 0.7)
    inner_lower, inner_upper = box_lower[:1] + 0.1, box_upper[:1] - 0.1
    inner = let.accepted_for_boxes(com, depth, lower, upper, offset, inner_lower, inner_upper, 8.0, 0.7)
    assert accepted.any() and not accepted.all()
    assert np.all(inner[accepted])
    overlapping = np.all((lower <= box_upper[0]) & (upper >= box_lower[0]), axis=1)
    assert not np.any(accepted & overlapping)
