"""The SPH halo of the domain decomposition (kernels/mpi/decomposed.py): the cell level, the
own cells and their reach, which own rows each other rank needs (by the pair criterion,
with ``_select_halo_periodic`` in a periodic box), and the halo's rows merged with the own
ones into the local work backend of the SPH passes, in the global order.

``Halo`` is a mixin of ``DomainDecomposition``: its methods read and set the
decomposition's state (``comm``, ``rank``, ``keys``, ``key_box``, ``top_level``, the top
cells' prefixes and domains, the work backend) and move rows with ``_send_rows``
(kernels/mpi/ownership.py).
"""

from __future__ import annotations

import time

import numpy as np

from ..keys import BITS_PER_AXIS, lattice_coordinates
from .domains import box_distance, cells_within_reach, nearest_box_distance, nearest_periodic_gap, unprefix
from .replicated import agreed

HALO_MARGIN = 1.25
"""The density halo's reach, in each cell's largest predicted support: room for the
smoothing-length solve to grow h without a second exchange."""

# what a halo particle brings to the density pass (to the force pass: FORCE_VALUE_ARRAYS, kernels/mpi/decomposed.py)
DENSITY_HALO_ARRAYS = ("position", "velocity_predicted", "mass", "smoothing_length", "material_id", "id")


class Halo:
    """DomainDecomposition's SPH halo (module docstring)."""

    # -- halos -----------------------------------------------------------------------------
    def _cells(self, support: np.ndarray):
        """The own cells at cell_level: lattice coordinates, first particle, count and
        largest support (the own keys are sorted, so a cell is a range)."""
        shift = np.uint64(3 * (BITS_PER_AXIS - self.cell_level))
        prefix, first, count = np.unique(self.keys >> shift, return_index=True, return_counts=True)
        position = self._own_arrays(("position",))["position"].astype(np.float64)
        coords = lattice_coordinates(position[first], self.key_box) >> np.uint64(BITS_PER_AXIS - self.cell_level)
        return coords.astype(np.int64), first, count, np.maximum.reduceat(support, first)

    def _choose_cell_level(self, support: np.ndarray) -> None:
        """Cells of at least the median reach (HALO_MARGIN times the median support, of the
        ranks' medians): most cells then reach only their neighbours, which keeps the
        search of cell pairs short (finer cells import fewer particles they do not need, at
        a search of (2k + 1)^3 cells for a reach of k cells)."""
        median = float(np.median(self.comm.allgather(float(np.median(support)))))
        level = int(np.floor(np.log2(self.key_box.size / max(HALO_MARGIN * median, 1e-300))))
        self.cell_level = int(np.clip(level, self.top_level, BITS_PER_AXIS))

    def _select_halo(self, reach: np.ndarray) -> None:
        """Which own particles each other rank d needs (self._halo_rows, self._halo_sent):
        those of the own cells closer to one of d's cells than the larger of the two
        cells' reaches.  Where the own cell's reach decides, it is tested against d's top
        cells; where d's decides, against the cells d publishes: those whose reach touches
        another domain's top cell (a pair of the second kind has its d cell among them)."""
        if self.periodic:
            self._select_halo_periodic(reach)
            return
        coords, first, _ = self._own_cells
        side = self.key_box.size / (1 << self.cell_level)
        top_side = self.key_box.size / (1 << self.top_level)
        centres = (coords + 0.5) * side
        half_diagonal = 0.5 * np.sqrt(3.0) * side

        def distance_to_tops(cells: np.ndarray, domains) -> np.ndarray:
            tops = self.top_prefixes[domains]
            corners = unprefix(tops, self.top_level).astype(np.float64) * top_side
            return nearest_box_distance(centres[cells], corners, top_side) - half_diagonal

        # a cell is no nearer another domain than its top cell is: test only the cells that reach that far
        top_coords = unprefix(self.top_prefixes, self.top_level)
        foreign = self.top_domain != self.rank
        top_gap = np.full(len(self.top_prefixes), np.inf)
        for t in np.flatnonzero(~foreign):
            top_gap[t] = box_distance(top_coords[t], top_coords[foreign], top_side).min(initial=np.inf)
        cell_prefix = self.keys[first] >> np.uint64(3 * (BITS_PER_AXIS - self.top_level))
        near = np.flatnonzero(reach > top_gap[np.searchsorted(self.top_prefixes, cell_prefix)])
        published = near[distance_to_tops(near, foreign) < reach[near]]

        def reached_by(their_coords: np.ndarray, their_reach: np.ndarray) -> np.ndarray:
            return cells_within_reach(their_coords, their_reach, coords, side, self.cell_level)[1]

        self._set_halo_rows(published, reach, distance_to_tops, reached_by)

    def _select_halo_periodic(self, reach: np.ndarray) -> None:
        """_select_halo in a periodic box: each pair of cells (or of a cell and a top cell)
        taken between its nearest periodic images, by brute force over the cells."""
        coords, _, count = self._own_cells
        side = self.key_box.size / (1 << self.cell_level)
        top_side = self.key_box.size / (1 << self.top_level)
        origin = np.asarray(self.key_box.origin)
        cell_lo = origin + coords * side
        top_lo = origin + unprefix(self.top_prefixes, self.top_level) * top_side

        def gap_to_tops(cells: np.ndarray, domains) -> np.ndarray:
            return nearest_periodic_gap(cell_lo[cells], side, top_lo[domains], top_side, self.periodic_box)

        everything = np.arange(len(count))
        published = everything[gap_to_tops(everything, self.top_domain != self.rank) < reach]

        def reached_by(their_coords: np.ndarray, their_reach: np.ndarray) -> np.ndarray:
            theirs = nearest_periodic_gap(
                cell_lo, side, origin + their_coords * side, side, self.periodic_box, their_reach
            )
            return theirs < 0

        self._set_halo_rows(published, reach, gap_to_tops, reached_by)

    def _set_halo_rows(self, published: np.ndarray, reach: np.ndarray, distance_to_tops, reached_by) -> None:
        """The own particles each other rank d needs, as the rows to send and their counts:
        those of the published own cells (indices) within their reach of d's top cells
        (distance_to_tops(cells, domains mask)), and of the own cells within the reach of
        one of the cells d publishes (reached_by(their coordinates, their reaches): the
        own cells, as indices or a mask)."""
        coords, _, count = self._own_cells
        start = time.perf_counter()
        tables = self.comm.allgather((coords[published], reach[published]))
        self.seconds["exchange"] += time.perf_counter() - start
        rows = []
        for d, (their_coords, their_reach) in enumerate(tables):
            needed = np.zeros(len(count), dtype=bool)
            if d != self.rank:
                needed[published[distance_to_tops(published, self.top_domain == d) < reach[published]]] = True
                needed[reached_by(their_coords, their_reach)] = True
            rows.append(np.flatnonzero(np.repeat(needed, count)))
        self._halo_rows = np.concatenate(rows)
        self._halo_sent = np.array([len(r) for r in rows], dtype=np.int64)

    def _with_halo(self, own: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        """The own particles' arrays (own) and those of the selected halo particles, from
        their owners, in the local backend's order."""
        received = self._send_rows(own, self._halo_rows, self._halo_sent)
        return self._merged({name: values[self._halo_order] for name, values in received.items()}, own)

    def _merged(self, halo: dict[str, np.ndarray], own: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        """Own and halo arrays in the local backend's order: the halo of lower ranks, the
        own particles, the halo of higher ranks (the global order)."""
        before = self._work_own.start
        return {
            name: np.concatenate([halo[name][:before], values, halo[name][before:]]) for name, values in own.items()
        }

    def _make_work(self, solving: np.ndarray) -> None:
        """The local backend of the own particles and the selected halo, in the global order
        (so the own particles are one range of it), sorted over the global key box, with
        its grid; the own particles solving (a mask) are its active ones."""
        arrays = self._own_arrays(DENSITY_HALO_ARRAYS)
        global_index = self.offset + np.arange(len(self.keys), dtype=np.int64)
        received = self._send_rows({**arrays, "global_index": global_index}, self._halo_rows, self._halo_sent)
        index = received.pop("global_index")
        self._halo_order = np.argsort(index, kind="stable")  # it arrives by rank; put it in the global order
        before = int(np.count_nonzero(index < self.offset))
        n_own = len(self.keys)
        self._work_own = slice(before, before + n_own)
        halo = {name: values[self._halo_order] for name, values in received.items()}
        merged = self._merged(halo, arrays)
        active = np.zeros(n_own + len(index), dtype=np.int32)
        active[self._work_own] = solving
        self.halo_particles = len(index)

        def build():
            self._work = self._kept_local("work", len(active))
            self._work.set_arrays(**merged, active=active)
            self._work.sort(self.key_box)
            if not np.array_equal(self._work.get_arrays("id")["id"], merged["id"]):  # host keys = backend keys
                raise RuntimeError("domain decomposition: a local backend's Morton keys differ from the host's")
            self._work.build_grid(self._hydro)

        agreed(self.comm, build, self.seconds)

    def _halo_cells(self, support: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The own cells for a halo of the given supports (the own particles'): their first
        particle, count and reach (HALO_MARGIN times the largest support in each)."""
        self._choose_cell_level(support)
        coords, first, count, largest = self._cells(support)
        self._own_cells = (coords, first, count)
        return first, count, HALO_MARGIN * largest
