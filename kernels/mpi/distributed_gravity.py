"""Gravity under the domain decomposition (kernels/mpi/decomposed.py): with the tree method,
the locally essential tree (kernels/mpi/let.py) exchanged between the ranks
(``_essential_tree_gravity``), assembled and walked by the own groups
(``_assemble_and_walk``); with the fmm and direct methods, every particle's position and
mass gathered on every rank, the own particles' share evaluated.

``DistributedGravity`` is a mixin of ``DomainDecomposition``: its methods read the
decomposition's state (``comm``, ``rank``, ``ranks``, ``own``, ``keys``, ``key_box``, the
units' arrays) and move rows with ``_send_rows`` (kernels/mpi/ownership.py).
"""

from __future__ import annotations

import time

import numpy as np

from ..arrays import ACTIVE_STAGE_OUTPUTS
from ..interface import StageStats
from .let import (
    FRONTIER,
    LEAF,
    MOMENT_WIDTHS,
    MOMENTS,
    NodeTable,
    export,
    moment_rows,
    moments_of_rows,
    numbered,
    ranges,
    subtrees,
    top_tree,
)
from .replicated import agreed


class DistributedGravity:
    """DomainDecomposition's gravity stages (module docstring)."""

    # -- gravity -----------------------------------------------------------------------------
    def build_tree(self, gravity) -> StageStats:
        """The tree method: the locally essential tree, built in gravity().  The others
        (fmm, direct): every particle's position and mass gathered on every rank."""
        if gravity.method == "tree":
            return StageStats({})
        arrays = self.get_arrays("position", "mass")
        if self._gravity_local is None or self._gravity_local.n != self.n:
            self._gravity_local = self._new_local(self.n)
        self._gravity_local.set_arrays(**arrays)
        self._gravity_local.sort(self.key_box)
        return self._gravity_local.build_tree(gravity)

    def gravity(self, gravity, active_only: bool = False) -> StageStats:
        """The own particles' gravity (with active_only, the active ones')."""
        evaluated = self._evaluated(active_only)
        if gravity.method == "tree":
            self._essential_tree_gravity(gravity, evaluated)
            return StageStats({})
        if gravity.method == "direct":
            self.build_tree(gravity)
        local = self._gravity_local
        lo, hi = self.offset, self.offset + int(self.counts[self.rank])
        active = np.zeros(self.n, dtype=np.int32)
        active[lo:hi] = evaluated
        local.set_arrays(active=active)
        agreed(self.comm, lambda: local.gravity(gravity, active_only=True), self.seconds)
        result = local.get_arrays(*ACTIVE_STAGE_OUTPUTS["gravity"])
        self._set_own_outputs({name: values[lo:hi] for name, values in result.items()}, evaluated)
        return StageStats({})

    def _node_arrays(
        self, table: NodeTable, numbering, count: np.ndarray, start: np.ndarray, given: np.ndarray | None = None
    ) -> dict[str, np.ndarray]:
        """The backend's node arrays of a numbered table (count and start per table node;
        given: moment rows for the nodes of count 0, else zeros)."""
        new, _, first_child, child_count = numbering
        order = np.argsort(new)
        arrays = {
            "start": start[order],
            "count": count[order],
            "parent_count": table.parent_count[order],
            "depth": table.depth[order],
            "child_count": child_count,
            "first_child": first_child,
        }
        arrays = {name: np.minimum(values, 2**31 - 1).astype(np.int32) for name, values in arrays.items()}
        arrays["key"] = table.key[order]
        if given is not None:
            arrays.update(moments_of_rows(given[order], self.real))
        return arrays

    def _essential_tree_gravity(self, gravity, evaluated: np.ndarray) -> None:
        """Gravity of the own particles evaluated (a mask) from the locally essential tree
        (kernels/mpi/let.py)."""
        leaf = gravity.leaf_size
        units = len(self.unit_count)
        table = top_tree(self.unit_first_key, self.unit_last_key, self.unit_count, leaf)
        unit_rows = np.zeros(units, dtype=np.int64)
        unit_rows[table.unit[table.unit >= 0]] = np.flatnonzero(table.unit >= 0)
        own_units = np.flatnonzero(self.unit_domain == self.rank)
        own_rows = unit_rows[own_units]
        table.start[own_rows] = self.unit_start[own_units]
        top_nodes = len(table)
        table.attach(subtrees(self.keys, table, own_rows, leaf), own_rows)
        own_nodes = np.concatenate([own_rows, np.arange(top_nodes, len(table))])
        foreign_rows = unit_rows[self.unit_domain != self.rank]

        # the own subtrees' moments, on the own particles (the other units hold none here)
        numbering = numbered(table)
        count = table.count.copy()
        count[foreign_rows] = 0
        own_tree = self._node_arrays(table, numbering, count, table.start)

        def own_moments():
            self.own.sort(self.key_box)  # already in key order: it sets the keys and the grid's box
            self.own.load_tree(gravity, own_tree, numbering[1], np.zeros(0))

        agreed(self.comm, own_moments, self.seconds)
        nodes = {**own_tree, **self.own.tree_nodes(*MOMENTS)}
        new = numbering[0]
        unit_moments = np.zeros((units, sum(MOMENT_WIDTHS.values())))
        start = time.perf_counter()
        for their_units, rows in self.comm.allgather((own_units, moment_rows(nodes, new[own_rows]))):
            unit_moments[their_units] = rows
        self.seconds["exchange"] += time.perf_counter() - start

        # what each other domain needs of the own subtrees, and what this one needs of theirs
        widths = np.cumsum([0, *MOMENT_WIDTHS.values()])
        lower = slice(*widths[[MOMENTS.index("lower"), MOMENTS.index("lower") + 1]])
        upper = slice(*widths[[MOMENTS.index("upper"), MOMENTS.index("upper") + 1]])
        exports, particles = [], []
        for d in range(self.ranks):
            boxes = unit_moments[self.unit_domain == d]
            roots = new[own_rows] if d != self.rank else np.zeros(0, np.int64)  # nothing for this rank itself
            rows = export(nodes, roots, own_units, boxes[:, lower], boxes[:, upper], self.key_box.size, gravity.theta)
            exports.append(rows)
            leaves = rows["kind"] == LEAF
            particles.append(ranges(rows["start"][leaves], rows["count"][leaves]))
        sent_rows = np.array([len(rows["unit"]) for rows in exports], dtype=np.int64)
        all_rows = {name: np.concatenate([rows[name] for rows in exports]) for name in exports[0]}
        imported = self._send_rows(all_rows, np.arange(int(sent_rows.sum())), sent_rows)
        received_rows = self._received_counts
        sent_particles = np.array([len(index) for index in particles], dtype=np.int64)
        own_particles = {**self._own_arrays(("position", "mass")), "key": self.keys}
        imported_particles = self._send_rows(own_particles, np.concatenate(particles), sent_particles)
        self._assemble_and_walk(
            gravity,
            table,
            unit_rows,
            own_nodes,
            foreign_rows,
            unit_moments,
            imported,
            received_rows,
            own_particles,
            imported_particles,
            evaluated,
        )

    def _assemble_and_walk(
        self,
        gravity,
        table,
        unit_rows,
        own_nodes,
        foreign_rows,
        unit_moments,
        imported,
        received_rows,
        own_particles,
        imported_particles,
        evaluated,
    ) -> None:
        """The locally essential tree (the top tree, the own subtrees, the imported ones),
        its particles (own and imported, in key order) and the walk of the own groups that
        hold an evaluated particle."""
        n_own = len(self.keys)
        rows = imported
        n_rows = len(rows["unit"])
        source_first = np.repeat(np.concatenate([[0], np.cumsum(received_rows)[:-1]]), received_rows)
        is_root = rows["parent"] < 0
        raw = np.empty(n_rows, dtype=np.int64)  # each imported row's node in the table
        raw[is_root] = unit_rows[rows["unit"][is_root]]
        n_table = len(table)
        below = ~is_root
        n_below = int(below.sum())
        raw[below] = n_table + np.arange(n_below)
        parent = raw[source_first[below] + rows["parent"][below]]
        table.extend(
            NodeTable(
                parent=parent,
                sibling=rows["sibling"][below],
                level=table.level[unit_rows[rows["unit"][below]]] + rows["round"][below],
                start=np.zeros(n_below, np.int64),
                count=rows["count"][below],
                parent_count=np.zeros(n_below, np.int64),
                depth=rows["depth"][below],
                key=rows["key"][below],
                unit=np.full(n_below, -1, np.int64),
            )
        )
        table.parent_count[n_table:] = table.count[parent]  # a parent may be one of these nodes

        # the particles: own and imported, in key order (the own ones stay one range)
        keys = np.concatenate([self.keys, imported_particles["key"]])
        order = np.argsort(keys, kind="stable")
        where = np.empty(len(order), dtype=np.int64)
        where[order] = np.arange(len(order))
        before = int(where[0]) if n_own else 0
        if n_own and not np.array_equal(where[:n_own], np.arange(before, before + n_own)):
            raise RuntimeError("domain decomposition: imported particles inside the own domain")
        leaf_rows = np.flatnonzero(rows["kind"] == LEAF)
        lengths = rows["count"][leaf_rows]
        first_particle = np.concatenate([[0], np.cumsum(lengths)[:-1]]).astype(np.int64)
        start = table.start.copy()
        start[own_nodes] += before
        start[raw[leaf_rows]] = where[n_own + first_particle]
        count = table.count.copy()
        given = np.zeros((len(table), unit_moments.shape[1]))
        expanded = np.zeros(len(table), dtype=bool)
        expanded[raw[is_root]] = True
        frontier_units = foreign_rows[~expanded[foreign_rows]]
        count[frontier_units] = 0
        given[frontier_units] = unit_moments[table.unit[frontier_units]]
        frontier = raw[rows["kind"] == FRONTIER]
        count[frontier] = 0
        given[frontier] = rows["moments"][rows["kind"] == FRONTIER]

        numbering = numbered(table)
        nodes = self._node_arrays(table, numbering, count, start, given)
        new = numbering[0]
        own_new = new[own_nodes]
        own_count, own_parent = count[own_nodes], table.parent_count[own_nodes]
        own_children = nodes["child_count"][own_new]
        size = gravity.group_size
        is_group = ((own_count <= size) & (own_parent > size)) | ((own_count > size) & (own_children == 0))
        groups = own_new[is_group][np.argsort(start[own_nodes][is_group], kind="stable")]

        n_local = len(order)
        particles = {
            name: np.concatenate([own_particles[name], imported_particles[name]])[order]
            for name in ("position", "mass")
        }
        active = np.zeros(n_local, dtype=np.int32)
        active[before : before + n_own] = evaluated
        self.imported_tree = {"nodes": int(np.count_nonzero(~is_root)), "particles": int(n_local - n_own)}

        def walk():
            local = self._kept_local("walk", n_local)
            local.set_arrays(**particles, active=active, id=np.arange(n_local, dtype=np.int32))
            local.sort(self.key_box)
            if not np.array_equal(local.get_arrays("id")["id"], np.arange(n_local)):
                raise RuntimeError("domain decomposition: a local backend's Morton keys differ from the host's")
            local.load_tree(gravity, nodes, numbering[1], groups)
            started = time.perf_counter()
            local.gravity(gravity, active_only=True)
            self.stage_work["gravity"] = time.perf_counter() - started
            counts = local.interaction_counts()
            self._gravity_interactions = np.zeros(n_own) if counts is None else counts[before : before + n_own]
            return local.get_arrays(*ACTIVE_STAGE_OUTPUTS["gravity"])

        result = agreed(self.comm, walk, self.seconds)
        self._set_own_outputs({name: values[before : before + n_own] for name, values in result.items()}, evaluated)
