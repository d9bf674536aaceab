"""The Taichi backend's gravity stages: the octree (built, or loaded node by node), the tree walk with
the adaptive opening criterion, the fast multipole method and the direct sum.

A part of TaichiBackend (kernels/taichi/__init__.py), which owns the particle arrays
(``_arrays``), the Morton keys and the grid's metadata these methods use.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from ..interface import StageStats
from ..params import SOFTENING_SUPPORT, GravityParams
from . import gravity as gravity_kernels
from . import runtime
from .fmm import FastMultipole
from .gravity import GravityOutput
from .tree import Octree
from .types import packed


class GravityStages:
    """build_tree, load_tree and gravity of TaichiBackend."""

    def build_tree(self, gravity: GravityParams) -> StageStats:
        runtime.check_generation(self._generation)
        if gravity.method == "direct":
            return StageStats({})
        if self._tree is None:
            self._tree = Octree(self.n, self._ti_real)
        a = self._arrays
        self._tree.build(
            self._keys, a["position"], a["mass"], gravity.leaf_size, self._grid.grid_meta, gravity.offset_guard
        )
        return StageStats({"tree_nodes": self._tree.node_count, "tree_levels": len(self._tree.levels)})

    def load_tree(self, gravity: GravityParams, nodes: dict[str, np.ndarray], levels, groups) -> None:
        """build_tree with the tree given node by node (Octree.load)."""
        runtime.check_generation(self._generation)
        if self._tree is None:
            self._tree = Octree(self.n, self._ti_real)
        a = self._arrays
        self._tree.load(nodes, levels, groups, a["position"], a["mass"], self._grid.grid_meta, gravity.offset_guard)

    def interaction_counts(self) -> np.ndarray:
        """Each particle's gravity interactions in the last tree walk."""
        return self._interactions.to_numpy()

    def tree_nodes(self, *names: str) -> dict[str, np.ndarray]:
        """The named node arrays of the tree built last (Octree.NODE_ARRAYS)."""
        return self._tree.read(*names)

    def gravity(self, gravity: GravityParams, active_only: bool = False) -> StageStats:
        """With active_only, the tree walk runs only for the groups that hold an active
        particle (the others keep their values)."""
        runtime.check_generation(self._generation)
        a = self._arrays
        if gravity.method == "direct":
            gravity_kernels.direct_gravity(
                a["position"], a["mass"], a["acceleration_gravity"], a["potential"], gravity.constant, gravity.softening
            )
            return StageStats({"interactions_mean": float(self.n - 1)})
        tree = self._tree
        if tree is None or not tree.levels:
            raise RuntimeError("build_tree() must run before gravity()")
        output = packed(
            GravityOutput,
            self,
            acceleration=a["acceleration_gravity"],
            potential=a["potential"],
            interactions=self._interactions,
        )
        if gravity.method == "fmm":
            return self._fast_multipole(gravity, output, active_only)
        if gravity.tolerance > 0:  # the adaptive criterion's scale: each node's least |a| at the last evaluation
            if not self._gravity_known:  # the first evaluation: theta alone gives that scale
                self._tree_walk(replace(gravity, tolerance=0.0), output, False)
            tree.set_least_accelerations(a["acceleration_gravity"], gravity.tolerance / gravity.constant)
        stats = self._tree_walk(gravity, output, active_only)
        self._gravity_known = True
        return stats

    def _tree_walk(self, gravity: GravityParams, output, active_only: bool) -> StageStats:
        """The tree walk and evaluation of gravity (gravity.walk_and_evaluate)."""
        a, tree = self._arrays, self._tree
        tree.walk_groups(gravity.group_size, a["active"].to_numpy() != 0 if active_only else None)
        if tree.n_groups == 0:
            return StageStats({"interactions_mean": 0.0})
        nodes = tree.walk_nodes()
        threads = runtime.cpu_threads()  # scratch lists per CPU thread; on a GPU, per group of a launch
        while True:  # again with larger scratch lists if a group's did not fit (once per run, if at all)
            slots = threads or tree.scratch_slots()
            tree.scratch_needed.fill(0)
            walk_lists = tree.walk_lists(slots)
            per_launch = tree.n_groups if threads else slots
            for first_group in range(0, tree.n_groups, per_launch):
                end_group = min(tree.n_groups, first_group + per_launch)
                gravity_kernels.walk_and_evaluate(
                    gravity.quadrupole,
                    bool(threads),
                    gravity.subgroup_size,
                    first_group,
                    end_group,
                    walk_lists,
                    a["position"],
                    a["mass"],
                    nodes,
                    output,
                    gravity.constant,
                    self.key_box.size,
                    gravity.theta,
                    gravity.softening,
                    gravity.tolerance > 0,
                    active_only,
                    a["active"],
                )
            needed = tree.scratch_needed.to_numpy()
            if needed[3]:
                raise RuntimeError(f"a gravity group ran on a CPU thread id beyond the {slots} configured threads")
            if not needed.any():
                break
            tree.grow_scratch(needed[:3])
        return StageStats({"interactions_mean": float(self._interactions.to_numpy().mean())})

    def _fast_multipole(self, gravity: GravityParams, output, active_only: bool) -> StageStats:
        """Gravity by the fast multipole method (fmm.py); with active_only, evaluated only
        at the active particles (the walk and the expansions are those of all)."""
        if self._fmm is None:
            self._fmm = FastMultipole(self._ti_real)
        a, support = self._arrays, SOFTENING_SUPPORT * gravity.softening
        self._fmm.walk(self._tree, a["position"], gravity.theta)
        self._fmm.evaluate(
            gravity.quadrupole,
            self._tree,
            a["position"],
            a["mass"],
            a["active"],
            active_only,
            output,
            gravity.constant,
            support,
        )
        interactions = self._interactions.to_numpy()
        if active_only:
            interactions = interactions[a["active"].to_numpy() != 0]
        return StageStats(
            {
                "interactions_mean": float(interactions.mean()) if interactions.size else 0.0,
                "fmm_far_pairs": self._fmm.far_pairs,
                "fmm_near_pairs": self._fmm.near_pairs,
            }
        )
