"""Which rank owns which particles, for the domain decomposition (kernels/mpi/decomposed.py):
the sort over one global key box, the cut of the Morton-ordered top cells (grouped into
units) into the ranks' domains by cost, each particle's cost, the units' ranges and keys,
and the rows moved between the ranks (``Alltoallv`` of packed rows; the gathers of every
particle's arrays in the global order).

``Ownership`` is a mixin of ``DomainDecomposition``: its methods read and set the
decomposition's state (``comm``, ``rank``, ``ranks``, ``own``, ``counts``, ``keys``,
``key_box``, the units' arrays, the byte and second counters).
"""

from __future__ import annotations

import time

import numpy as np

from ..arrays import PERSISTENT_ARRAYS
from ..keys import BITS_PER_AXIS, SAMPLE_SIZE, KeyBox, morton_keys, needs_sample, periodic_key_box
from .domains import top_level_for
from .let import units_of
from .replicated import share_bounds

CELLS_PER_RANK = 32  # top cells per rank at least, so that the cut can balance the cost

REBALANCE_TOLERANCE = 0.05
"""The domains keep their cut while no domain's cost passes the mean by this fraction: a new
cut moves the particles of the units it hands over, through the host."""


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


class Ownership:
    """DomainDecomposition's sort, migration and gathers (module docstring)."""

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
