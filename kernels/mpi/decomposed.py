"""The domain decomposition on MPI ranks: each rank owns the particles of one domain.

Domains follow the Morton curve.  At every sort the ranks key their particles over one
global key box (the box one process would choose), group the top cells (the octree cells
at ``top_level``) into units that hold whole walk groups (kernels/mpi/let.py), cut the
units into P contiguous pieces of equal cost (each particle's share of the last step's SPH
and gravity seconds, by its neighbour and interaction counts), and move each particle to the rank that owns its unit
(``Alltoallv``).  A rank's particles are then the global Morton order's particles of its
domain, in that order, so the ranks' particles one after the other are the one-process
order: ``gather_arrays`` gathers one process's arrays on rank 0 for the outputs (snapshots,
checkpoints, recording frames), and ``get_arrays`` on every rank where the simulator reads
the state itself (a failed check's particles, the internal-energy floor).

What each rank evaluates, and what it imports (gathers only; each own particle's outputs
come from one local backend call, ``active_only`` for the own particles):

* **SPH halo.**  The other ranks' cells (octree cells at ``cell_level``) closer to an own
  cell than the larger of the two cells' reaches (the pair criterion r < max(H_i, H_j)),
  a cell reaching HALO_MARGIN times its largest predicted support.  Each rank publishes
  only its cells whose reach touches another domain's top cell, and tests its own cells'
  reach against the other domains' top cells.  Two exchanges: the density pass's inputs,
  then, after the pass, the halo's solved state (h, density, pressure, switches) for the
  force pass, which reuses the density pass's neighbour lists.  After the density pass
  every own particle's solve must have searched inside its cell's reach
  (``Backend.density_search_support``); where one did not, the reach of its cell grows
  and the exchange and the pass are repeated, so the density is the one-process density
  whatever h does.
* **Gravity.**  With the tree method, the locally essential tree (kernels/mpi/let.py):
  the top tree from every unit's keys and moments, the own subtrees, and from each other
  rank the parts of its subtrees that a walk from this domain's units may open (nodes'
  moments, opened leaves' particles).  The fmm and direct methods gather every particle's
  position and mass on every rank and evaluate the own particles' share.
* **Equation of state, switches, external force, kicks, drift, time step, sums**: own
  particles only, element by element, then a reduction where the simulator needs one.

Equality with one process (tests/test_mpi.py): every particle sees the same neighbours and
tree nodes as in one process, summed in the same order, so the state after 10 steps is
one process's bit for bit; the conserved sums add the ranks' partial sums, so they agree to
rounding.

Individual time steps: the stages of a sub-step evaluate the active own particles alone
(``active_stages``; the others keep their outputs bit for bit), the kicks and drifts take
the own slice of the simulator's arrays, and the time-step limiter's neighbour minimum
(``neighbour_min``) runs on the own particles and the halo of their supports.

The interface density: its iterations run on the work backend of the density pass, the
halo's densities exchanged from their owners before each (one exchange per iteration).

Periodic boxes: the halo's cells are paired between their nearest periodic images, by
brute force over the cells (``_select_halo_periodic``: the periodic problems are small);
the local backends share the box and take the images in their own searches.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import replace

import numpy as np

from ..interface import (
    ACTIVE_STAGE_OUTPUTS,
    PERSISTENT_ARRAYS,
    SUMMARY_COUNTS,
    SWITCH_ARRAYS,
    Backend,
    StageStats,
    StateSummary,
)
from ..keys import BITS_PER_AXIS, SAMPLE_SIZE, KeyBox, lattice_coordinates, morton_keys, needs_sample, periodic_key_box
from .domains import (
    box_distance,
    cells_within_reach,
    nearest_box_distance,
    nearest_periodic_gap,
    top_level_for,
    unprefix,
)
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
    units_of,
)
from .replicated import agreed, share_bounds

HALO_MARGIN = 1.25
"""The density halo's reach, in each cell's largest predicted support: room for the
smoothing-length solve to grow h without a second exchange."""

REGROWTH = 1.25
"""Where a solve searched beyond its cell's reach, the reach of the next exchange, in the
largest support searched there (the reach grows at every repetition, so they end)."""

CELLS_PER_RANK = 32  # top cells per rank at least, so that the cut can balance the cost

REBALANCE_TOLERANCE = 0.05
"""The domains keep their cut while no domain's cost passes the mean by this fraction: a new
cut moves the particles of the units it hands over, through the host."""

DENSITY_HALO_ARRAYS = ("position", "velocity_predicted", "mass", "smoothing_length", "material_id", "id")
FORCE_VALUE_ARRAYS = (
    "internal_energy_predicted",
    "smoothing_length",
    "density",
    "pressure",
    "sound_speed",
    "grad_h_term",
    "velocity_divergence",
    "velocity_curl",
    *SWITCH_ARRAYS,
)
"""What a halo particle brings: what the density pass reads of a neighbour (and its id,
h and material), then what has changed since for the force pass (its solved state, as its
owner computed it)."""
SWITCH_FORCE_OUTPUTS = ("internal_energy_laplacian", "alpha_viscosity_neighbour_max")


def nonempty_bounds(cost: np.ndarray, ranks: int) -> np.ndarray:
    """share_bounds of cost, moved so that each of the ranks pieces holds at least one item."""
    bounds = share_bounds(cost, ranks)
    n = len(cost)
    for r in range(1, ranks):
        bounds[r] = min(max(bounds[r], bounds[r - 1] + 1), n - (ranks - r))
    return bounds


class Rows:
    """Particle arrays packed into one byte row per particle, for one Alltoallv."""

    def __init__(self, arrays: dict[str, np.ndarray]):
        self.layout = [(name, values.dtype, values.shape[1:]) for name, values in arrays.items()]
        n = len(next(iter(arrays.values())))
        columns = [
            np.ascontiguousarray(values).reshape(n, int(np.prod(values.shape[1:], dtype=np.int64))).view(np.uint8)
            for values in arrays.values()
        ]
        self.data = np.concatenate(columns, axis=1)

    def unpack(self, data: np.ndarray) -> dict[str, np.ndarray]:
        arrays, column = {}, 0
        for name, dtype, shape in self.layout:
            width = int(np.prod(shape, dtype=np.int64)) * dtype.itemsize
            values = np.ascontiguousarray(data[:, column : column + width]).view(dtype)
            arrays[name] = values.reshape((len(data), *shape))
            column += width
        return arrays


class DomainDecomposition(Backend):
    """The particles of one domain, on one MPI rank of ``comm``, behind the Backend
    interface (module docstring).  make_local(n) makes a local backend for n particles
    (every local backend of this rank has the same settings)."""

    def __init__(
        self,
        make_local: Callable[[int], Backend],
        comm,
        n: int,
        *,
        precision: str,
        device: str,
        threads: int,
        unit_size: int = 0,
        periodic_box=None,
    ):
        """unit_size: the most particles of a unit (kernels/mpi/let.py): the gravity tree's
        larger of group and leaf size, 0 without one.  periodic_box: as the local backends'."""
        super().__init__(n, precision=precision, device=device, threads=threads, periodic_box=periodic_box)
        self.unit_size = unit_size
        self.make_local = make_local
        self.comm = comm
        self.rank = comm.Get_rank()
        self.ranks = comm.Get_size()
        probe = make_local(1)
        self.name = probe.name
        self.gravity_methods = probe.gravity_methods
        self.active_stages = probe.active_stages & {"density", "sph_forces", "gravity"}
        if probe.density_search_support.__func__ is Backend.density_search_support:
            raise ValueError(
                f"run.decomposition = domains needs a backend that records its density search "
                f"(taichi); the {probe.name} backend does not"
            )
        self.own: Backend | None = None  # this rank's particles, in the global order
        self.counts = np.zeros(self.ranks, dtype=np.int64)  # particles per rank
        self.table = None  # the material table, for every local backend made
        self.top_level: int | None = None
        self._cut_prefixes: np.ndarray | None = None  # the first top cell of each domain, from the last cut
        self.keys = None  # the own particles' Morton keys (sorted), from the last sort
        self._hydro = None
        self._work: Backend | None = None  # own particles and a halo, for the SPH passes (None: not made this step)
        self._kept: dict[str, Backend] = {}  # the local backends resized from step to step (_kept_local)
        self._work_own = slice(0, 0)  # where the own particles lie in it
        self._gravity_local: Backend | None = None  # every particle's position and mass (fmm, direct)
        self.received_bytes = 0
        self.sent_bytes = 0
        self.seconds = {"waiting": 0.0, "exchange": 0.0}
        self.halo_particles = 0  # imported in the last evaluation
        self.stage_work = {"sph": 0.0, "gravity": 0.0}  # this rank's seconds of local work in the last evaluation
        self._gravity_interactions = np.zeros(0)  # per own particle, from the last walk
        self.density_exchanges = 0  # in the last evaluation (1, or more where h outgrew the halo)

    # -- ownership -----------------------------------------------------------------------
    @property
    def offset(self) -> int:
        return int(self.counts[: self.rank].sum())

    def _new_local(self, n: int) -> Backend:
        local = self.make_local(n)
        if self.table is not None:
            local.set_materials(self.table)
        return local

    def _kept_local(self, role: str, n: int) -> Backend:
        """The local backend kept for role ("work": own and halo; "walk": own and imported
        tree), resized to n particles: its grown buffers and compiled state carry over
        from step to step (a new one where the backend cannot resize)."""
        local = self._kept.get(role)
        if local is not None:
            try:
                local.resize(n)
                return local
            except NotImplementedError:
                pass
        self._kept[role] = self._new_local(n)
        return self._kept[role]

    def _own_arrays(self, names) -> dict[str, np.ndarray]:
        return self.own.get_arrays(*names)

    def set_arrays(self, **arrays: np.ndarray) -> None:
        """Arrays of all n particles in the global order; this rank keeps its own (before the
        first sort: an equal share of the given order)."""
        if self.own is None:
            self.counts = np.diff([self.n * r // self.ranks for r in range(self.ranks + 1)]).astype(np.int64)
            self.own = self._new_local(int(self.counts[self.rank]))
        lo, hi = self.offset, self.offset + int(self.counts[self.rank])
        self.own.set_arrays(**{name: values[lo:hi] for name, values in arrays.items()})

    def get_arrays(self, *names: str) -> dict[str, np.ndarray]:
        """Every particle's arrays in the global order, on every rank (collective: every
        rank calls it).  For the simulator's state checks; its outputs use gather_arrays."""
        return self._gathered(self._own_arrays(names), everywhere=True)

    def gather_arrays(self, *names: str) -> dict[str, np.ndarray] | None:
        """Every particle's arrays in the global order on rank 0, None on the others
        (collective): an output's N particles are held by the rank that writes it alone."""
        return self._gathered(self._own_arrays(names), everywhere=False)

    def _gathered(self, mine: dict[str, np.ndarray], everywhere: bool) -> dict[str, np.ndarray] | None:
        """The ranks' own arrays, one after the other (the global order), on every rank
        (everywhere) or on rank 0 alone (None on the others)."""
        start = time.perf_counter()
        receives = everywhere or self.rank == 0
        own = int(self.counts[self.rank])
        arrays = {}
        for name, values in mine.items():
            width = int(np.prod(values.shape[1:], dtype=np.int64))
            gathered = np.empty((self.n, *values.shape[1:]), dtype=values.dtype) if receives else None
            counts = self.counts * width
            displacements = np.concatenate(([0], np.cumsum(counts)[:-1]))
            received = [gathered, (counts, displacements)] if receives else None
            if everywhere:
                self.comm.Allgatherv(np.ascontiguousarray(values), received)
            else:
                self.comm.Gatherv(np.ascontiguousarray(values), received, root=0)
            arrays[name] = gathered
            row = values.nbytes // max(own, 1)
            self.received_bytes += row * (self.n - own) if receives else 0
            self.sent_bytes += values.nbytes * ((self.ranks - 1) if everywhere else (self.rank != 0))
        self.seconds["exchange"] += time.perf_counter() - start
        return arrays if receives else None

    def set_materials(self, table) -> None:
        self.table = table
        for local in (self.own, *self._kept.values()):
            if local is not None:
                local.set_materials(table)

    def save_state(self):
        return {
            "own": self.own,
            "saved": self.own.save_state(),
            "counts": self.counts.copy(),
            "key_box": self.key_box,
            "keys": self.keys,
        }

    def restore_state(self, saved) -> None:
        self.own, self.counts, self.key_box, self.keys = saved["own"], saved["counts"], saved["key_box"], saved["keys"]
        self.own.restore_state(saved["saved"])

    # -- the sort: one key box, domains cut by cost, particles moved to their owners -------
    def sort(self, key_box: KeyBox | None = None) -> None:
        position = self._own_arrays(("position",))["position"].astype(np.float64)
        self.key_box = key_box or self._global_key_box(position)
        keys = morton_keys(position, self.key_box)
        if self.top_level is None:
            self.top_level = self._top_level(keys)
        shift = np.uint64(3 * (BITS_PER_AXIS - self.top_level))
        cost = self._particle_cost()
        prefixes, inverse = np.unique(keys >> shift, return_inverse=True)
        mine = np.stack(
            [
                np.bincount(inverse, weights=cost, minlength=len(prefixes)),
                np.bincount(inverse, minlength=len(prefixes)).astype(np.float64),
            ],
            axis=1,
        )
        all_prefixes = np.concatenate(self.comm.allgather(prefixes))
        all_weights = np.concatenate(self.comm.allgather(mine))
        top, where = np.unique(all_prefixes, return_inverse=True)
        top_cost = np.bincount(where, weights=all_weights[:, 0], minlength=len(top))
        top_count = np.bincount(where, weights=all_weights[:, 1], minlength=len(top)).astype(np.int64)
        unit, self.unit_level, self.unit_prefix = units_of(top, top_count, self.top_level, self.unit_size)
        self.unit_count = np.bincount(unit, weights=top_count).astype(np.int64)
        if len(self.unit_count) < self.ranks:
            raise RuntimeError(
                f"domain decomposition: {len(self.unit_count)} units of the top cells for {self.ranks} ranks"
            )
        first_top = top[np.flatnonzero(np.diff(unit, prepend=-1))]  # each unit's first top cell
        self.unit_domain = self._cut(first_top, np.bincount(unit, weights=top_cost))
        self.top_prefixes = top
        self.top_domain = self.unit_domain[unit]
        destination = self.top_domain[np.searchsorted(top, keys >> shift)]
        staying = destination == self.rank
        leaving = np.flatnonzero(~staying)
        self._work = None
        if not any(self.comm.allgather(len(leaving) > 0)):  # no particle changes rank: sort on the device
            self._sort_in_place(keys)
            self._unit_ranges()
            return
        order = leaving[np.argsort(destination[leaving], kind="stable")]
        sent = np.bincount(destination[leaving], minlength=self.ranks)
        arrays = self._own_arrays(PERSISTENT_ARRAYS)
        arrays["key"] = keys
        arrays["gravity_interactions"] = self._gravity_interactions
        arrived = self._send_rows(arrays, order, sent)
        below = int(self._received_counts[: self.rank].sum())  # from lower ranks: before the staying ones
        received = {
            name: np.concatenate([arrived[name][:below], values[staying], arrived[name][below:]])
            for name, values in arrays.items()
        }
        keys = received.pop("key")
        self._gravity_interactions = received.pop("gravity_interactions")
        order = np.argsort(keys, kind="stable")
        self.keys = keys[order]
        self._gravity_interactions = self._gravity_interactions[order]
        self.own = self._new_local(len(order))
        self.own.set_arrays(**{name: values[order] for name, values in received.items()})
        self.counts = np.array(self.comm.allgather(len(order)), dtype=np.int64)
        self._unit_ranges()

    def _cut(self, first_top: np.ndarray, unit_cost: np.ndarray) -> np.ndarray:
        """Each unit's domain (units by their first top cell's prefix and their cost): the
        last cut, kept while no domain's cost passes the mean by REBALANCE_TOLERANCE, or a
        new one into P pieces of equal cost."""
        if self._cut_prefixes is not None:
            kept = np.searchsorted(self._cut_prefixes, first_top, side="right") - 1
            cost = np.bincount(kept, weights=unit_cost, minlength=self.ranks)
            if (
                np.all(np.bincount(kept, minlength=self.ranks) > 0)
                and cost.max() <= (1 + REBALANCE_TOLERANCE) * cost.mean()
            ):
                return kept
        bounds = nonempty_bounds(unit_cost, self.ranks)
        self._cut_prefixes = first_top[bounds[:-1]]
        self._cut_prefixes[0] = 0
        return np.searchsorted(bounds, np.arange(len(unit_cost)), side="right") - 1

    def _sort_in_place(self, keys: np.ndarray) -> None:
        """The own particles put in key order by the own backend (no particle came or left)."""
        order = np.argsort(keys, kind="stable")
        ids = self._own_arrays(("id",))["id"]
        self.own.sort(self.key_box)
        if not np.array_equal(self._own_arrays(("id",))["id"], ids[order]):
            raise RuntimeError("domain decomposition: a local backend's Morton keys differ from the host's")
        self.keys = keys[order]
        self._gravity_interactions = self._gravity_interactions[order]

    def _particle_cost(self) -> np.ndarray:
        """Each own particle's cost in seconds: the last evaluation's SPH and gravity time
        (of all ranks, each its local work without the wait for the others) shared out by
        neighbour and interaction counts (before one: one plus the neighbour count).  The
        rates are global: one rank's own rates jitter with the machine's noise, and a cut
        that follows them swings by a tenth of the particles from step to step."""
        neighbours = np.zeros(len(self.keys) if self.keys is not None else self.own.n)
        if self._hydro is not None:
            neighbours = self._own_arrays(("neighbour_count",))["neighbour_count"].astype(np.float64)
        if len(self._gravity_interactions) != len(neighbours):
            self._gravity_interactions = np.zeros(len(neighbours))
        mine = [self.stage_work["sph"], neighbours.sum(), self.stage_work["gravity"], self._gravity_interactions.sum()]
        sph_seconds, all_neighbours, gravity_seconds, all_interactions = np.sum(self.comm.allgather(mine), axis=0)
        if sph_seconds + gravity_seconds == 0:
            return 1.0 + neighbours
        per_neighbour = sph_seconds / max(all_neighbours, 1.0)
        per_interaction = gravity_seconds / max(all_interactions, 1.0)
        return 1e-9 + per_neighbour * neighbours + per_interaction * self._gravity_interactions

    def _unit_ranges(self) -> None:
        """Each own unit's range of the own particles, and every unit's first and last key
        (gathered: the top tree is built from them)."""
        own = np.flatnonzero(self.unit_domain == self.rank)
        shift = np.uint64(3) * (np.uint64(BITS_PER_AXIS) - self.unit_level[own].astype(np.uint64))
        lo = np.searchsorted(self.keys, self.unit_prefix[own] << shift)
        hi = np.searchsorted(self.keys, (self.unit_prefix[own] + np.uint64(1)) << shift)
        if not np.array_equal(hi - lo, self.unit_count[own]):
            raise RuntimeError("domain decomposition: the units' particles did not all reach their rank")
        self.unit_start = np.zeros(len(self.unit_count), dtype=np.int64)
        self.unit_start[own] = lo
        first_last = np.zeros((len(self.unit_count), 2), dtype=np.uint64)
        for units, keys in self.comm.allgather((own, np.stack([self.keys[lo], self.keys[hi - 1]], axis=1))):
            first_last[units] = keys
        self.unit_first_key, self.unit_last_key = first_last[:, 0], first_last[:, 1]

    def _global_key_box(self, position: np.ndarray) -> KeyBox:
        """The key box one process would choose for all particles: from the global bounds
        and, when it must choose anew, the same sample of positions (every stride-th of the
        global order)."""
        lo = np.min(self.comm.allgather(position.min(axis=0)), axis=0)
        hi = np.max(self.comm.allgather(position.max(axis=0)), axis=0)
        sample = None
        if needs_sample(lo, hi, self.key_box):
            stride = max(1, self.n // SAMPLE_SIZE)
            first = -self.offset % stride
            sample = np.concatenate(self.comm.allgather(position[first::stride]))
        return periodic_key_box(lo, hi, self.periodic_box, self.key_box, sample)

    def _top_level(self, keys: np.ndarray) -> int:
        """The coarsest level with CELLS_PER_RANK occupied cells per rank (counted over the
        ranks' particles as they lie now)."""
        for level in range(1, BITS_PER_AXIS):
            shift = np.uint64(3 * (BITS_PER_AXIS - level))
            occupied = np.unique(np.concatenate(self.comm.allgather(np.unique(keys >> shift))))
            if len(occupied) >= CELLS_PER_RANK * self.ranks:
                return level
        return top_level_for(keys, 1)

    def _send_rows(self, arrays: dict[str, np.ndarray], order: np.ndarray, sent: np.ndarray) -> dict[str, np.ndarray]:
        """Alltoallv of the particles order lists (sent[d] of them, in turn, to each rank d);
        what arrives is in the order of the sending ranks, each in its own order."""
        start = time.perf_counter()
        rows = Rows({name: values[order] for name, values in arrays.items()})
        width = rows.data.shape[1]
        received = np.array(self.comm.alltoall([int(c) for c in sent]), dtype=np.int64)
        data = np.empty((int(received.sum()), width), dtype=np.uint8)
        send_displ = np.concatenate(([0], np.cumsum(sent)[:-1])) * width
        recv_displ = np.concatenate(([0], np.cumsum(received)[:-1])) * width
        self.comm.Alltoallv([rows.data, (sent * width, send_displ)], [data, (received * width, recv_displ)])
        self.sent_bytes += int((sent.sum() - sent[self.rank]) * width)
        self.received_bytes += int((received.sum() - received[self.rank]) * width)
        self._received_counts = received
        self.seconds["exchange"] += time.perf_counter() - start
        return rows.unpack(data)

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

    def _local_work(self, kind: str, evaluate: Callable[[], object]):
        """evaluate() on every rank (agreed), its seconds on this rank alone, without the
        wait for the others, added to stage_work[kind]: the cost of the next cut."""

        def timed():
            started = time.perf_counter()
            result = evaluate()
            self.stage_work[kind] += time.perf_counter() - started
            return result

        return agreed(self.comm, timed, self.seconds)

    def build_grid(self, hydro) -> StageStats:
        """The grid is built with the halo, in density()."""
        self._hydro = hydro
        return StageStats({})

    def _halo_cells(self, support: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The own cells for a halo of the given supports (the own particles'): their first
        particle, count and reach (HALO_MARGIN times the largest support in each)."""
        self._choose_cell_level(support)
        coords, first, count, largest = self._cells(support)
        self._own_cells = (coords, first, count)
        return first, count, HALO_MARGIN * largest

    def _evaluated(self, active_only: bool) -> np.ndarray:
        """Which own particles a stage evaluates: the active ones, or all."""
        if not active_only:
            return np.ones(len(self.keys), dtype=bool)
        return self._own_arrays(("active",))["active"] != 0

    def _set_own_outputs(self, outputs: dict[str, np.ndarray], evaluated: np.ndarray) -> None:
        """The own particles' outputs of a stage, taken only where evaluated: the others keep
        theirs, bit for bit (Backend.active_stages)."""
        if not evaluated.all():
            current = self._own_arrays(outputs)
            outputs = {
                name: np.where(evaluated.reshape(-1, *([1] * (values.ndim - 1))), values, current[name])
                for name, values in outputs.items()
            }
        self.own.set_arrays(**outputs)

    def density(self, hydro, active_only: bool = False) -> StageStats:
        """Select the halo (by the pair criterion, each cell reaching HALO_MARGIN times its
        largest predicted support), import its density inputs and solve the own particles
        (with active_only, the active ones); again with the reach grown where a solve
        searched beyond it.  With hydro.interface_density, its iterations follow, the halo's
        densities exchanged before each."""
        interface, hydro = hydro.interface_density, replace(hydro, interface_density=False)
        h = self._own_arrays(("smoothing_length",))["smoothing_length"].astype(np.float64)
        first, count, reach = self._halo_cells(hydro.kernel.gamma * np.clip(h, hydro.h_min, hydro.h_max))
        self.density_exchanges = 0
        self.stage_work["sph"] = 0.0
        names = ACTIVE_STAGE_OUTPUTS["density"]
        self._own_evaluated = self._evaluated(active_only)
        pending = self._own_evaluated.copy()  # own particles whose solve is still to be done
        solved = {} if pending.all() else self._own_arrays(names)  # the others keep theirs
        while True:
            self._select_halo(reach)
            self._make_work(pending)
            self.density_exchanges += 1
            self._local_work("sph", lambda: self._work.density(hydro, active_only=True))
            searched = self._work.density_search_support()[self._work_own].astype(np.float64)
            needed = np.maximum.reduceat(np.where(pending, searched, 0.0), first)
            short = needed > reach
            result = {name: values[self._work_own] for name, values in self._work.get_arrays(*names).items()}
            for name, values in result.items():
                solved.setdefault(name, values.copy())[pending] = values[pending]
            if not any(self.comm.allgather(bool(short.any()))):
                break
            reach = np.where(short, REGROWTH * needed, reach)
            pending &= np.repeat(short, count)  # the others searched inside their cell's reach: exact
        self.own.set_arrays(**solved)
        if self.density_exchanges > 1:  # the last pass solved some: give the work backend every own result
            arrays = self._work.get_arrays(*names)
            for name, values in arrays.items():
                values[self._work_own] = solved[name]
            active = np.zeros(len(arrays["density"]), dtype=np.int32)
            active[self._work_own] = self._own_evaluated
            self._work.set_arrays(**arrays, active=active)  # its neighbour lists are dropped: they are partial
        if interface:
            return StageStats({"interface_particles": self._interface_density(hydro)})
        return StageStats({})

    def _interface_density(self, hydro) -> int:
        """The interface density's iterations on the work backend, every own particle's
        (as in one process), each from the densities of the last: the halo's from their
        owners, exchanged before each.  Returns the particles at an interface (all ranks')."""
        at_interface = None
        for iteration in range(hydro.interface_iterations):
            self._work.set_inactive_arrays(**self._with_halo(self._own_arrays(("density",))))
            flags = self._local_work("sph", lambda: self._work.interface_density_iteration(hydro, iteration == 0))
            self.own.set_arrays(density=self._work.get_arrays("density")["density"][self._work_own])
            if at_interface is None:
                at_interface = int(np.count_nonzero(flags[self._work_own]))
        return int(sum(self.comm.allgather(at_interface or 0)))

    def equation_of_state(self, density_floor: float = 0.0) -> StageStats:
        stats = self.own.equation_of_state(density_floor)
        totals = np.sum(self.comm.allgather(np.array(list(stats.values.values()), dtype=np.int64)), axis=0)
        return StageStats(dict(zip(stats.values, (int(c) for c in totals))))

    def update_switches(self, hydro, dt: float) -> None:
        self.own.update_switches(hydro, dt)

    def sph_forces(self, hydro, active_only: bool = False) -> StageStats:
        """The halo's state as its owners solved it (the same particles as the density
        pass's: every support lies inside its cell's reach), then the forces of the own
        particles that the density pass solved (with active_only, the active ones), with
        its neighbour lists."""
        self._work.set_inactive_arrays(**self._with_halo(self._own_arrays(FORCE_VALUE_ARRAYS)))
        switched = hydro.viscosity_switch or hydro.conduction
        outputs = ACTIVE_STAGE_OUTPUTS["sph_forces"] + (SWITCH_FORCE_OUTPUTS if switched else ())
        self._local_work("sph", lambda: self._work.sph_forces(hydro, active_only=True))
        result = self._work.get_arrays(*outputs)
        self._set_own_outputs({name: values[self._work_own] for name, values in result.items()}, self._own_evaluated)
        self._work = None
        return StageStats({})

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

    # -- own particles, element by element -------------------------------------------------
    def external(self, external, active_only: bool = False) -> None:
        self.own.external(external)

    def kick(self, dt: float, evolve_internal_energy: bool, density_floor: float = 0.0) -> None:
        self.own.kick(dt, evolve_internal_energy, density_floor)

    def kick_drift(self, dt, evolve_internal_energy, predict_smoothing_length=False, density_floor=0.0) -> None:
        self.own.kick_drift(dt, evolve_internal_energy, predict_smoothing_length, density_floor)

    def max_timestep(self, **criteria) -> float:
        return float(min(self.comm.allgather(self.own.max_timestep(**criteria))))

    def summarise(self, h_lo: float, h_hi: float) -> StateSummary:
        """The ranks' sums added in rank order."""
        mine = self.own.summarise(h_lo, h_hi)
        energies = [mine.twice_kinetic, mine.internal, mine.twice_potential, mine.mass_radius2]
        row = np.concatenate([mine.momentum, mine.moments.ravel(), energies])
        counts = np.array([mine.counts[name] for name in SUMMARY_COUNTS], dtype=np.int64)
        rows = self.comm.allgather((row, counts))
        return StateSummary.from_rows(np.array([r for r, _ in rows]), np.array([c for _, c in rows]))

    def _own_slice(self) -> slice:
        return slice(self.offset, self.offset + int(self.counts[self.rank]))

    def kick_particles(self, kicked, duration, closing: bool, evolve_internal_energy: bool) -> None:
        mine = self._own_slice()
        self.own.kick_particles(kicked[mine], duration[mine], closing, evolve_internal_energy)

    def drift_particles(
        self, dt: float, offset, evolve_internal_energy: bool, hydro: bool, predict_smoothing_length: bool
    ) -> None:
        self.own.drift_particles(dt, offset[self._own_slice()], evolve_internal_energy, hydro, predict_smoothing_length)

    def neighbour_min(self, values, kernel_gamma: float, only_above: int = -1) -> np.ndarray:
        """Every particle's least value within its support (the time-step limiter), in the
        global order on every rank: each rank takes its own particles' from a local backend
        of its own particles and the halo of their supports."""
        h = self._own_arrays(("smoothing_length",))["smoothing_length"].astype(np.float64)
        _, _, reach = self._halo_cells(kernel_gamma * h)
        self._select_halo(reach)
        self._make_work(np.ones(len(self.keys), dtype=bool))
        merged = self._with_halo({"values": np.asarray(values, dtype=np.int32)[self._own_slice()]})["values"]
        least = agreed(self.comm, lambda: self._work.neighbour_min(merged, kernel_gamma, only_above), self.seconds)
        self._work = None
        return self._gathered({"least": least[self._work_own]}, everywhere=True)["least"]
