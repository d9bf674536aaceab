"""The replicated-data scheme of the seed paper, on MPI ranks.

Every rank holds every particle, in the same order, and runs every stage that is cheap or
that needs all particles (sort, grid, tree, equation of state, kicks and drift, the time
step, the conservation sums) for all of them, as one process would.  The three stages that
cost (density, SPH forces, gravity) and the external force are shared out: each rank
evaluates them for its own piece of the particles, a contiguous range of the Morton order
holding an equal share of the particles to evaluate, through the local backend's
``active_only`` calls (``Backend.active_stages``), and the ranks then exchange the stage's
outputs (``ACTIVE_STAGE_OUTPUTS``) with one Allgatherv per array.

Because an ``active_only`` call gives each evaluated particle what a call for all would give
it, every rank ends each stage with the arrays that one process computes: the run is the
one-process run, bit for bit, whatever the number of ranks (``tests/test_mpi.py``).

What the scheme costs: the grid and the tree are built by every rank, the whole state is
exchanged at every stage (each rank receives (P - 1)/P of every output array), and memory
per rank is that of one process.  It is the baseline the domain decomposition is measured
against.

Stages run for all particles on every rank rather than shared out (correct, not faster):
a stage the local backend cannot run for some particles alone (not in its
``active_stages``), the density with ``hydro.interface_density`` (its iterations read every
neighbour's density) and the SPH forces with a switch (``hydro.viscosity_switch``,
``hydro.conduction``: the switches' state is written by the force pass too).

A failure inside a shared stage on any rank (a support outgrowing a periodic box) is raised
on every rank, with the lowest failing rank's message, so that all ranks take the same path
(the simulator's retry) and no rank is left waiting in an exchange.
"""

from __future__ import annotations

import time

import numpy as np

from ..arrays import ACTIVE_STAGE_OUTPUTS
from ..interface import Backend, StageStats


def share_bounds(weights: np.ndarray, ranks: int) -> np.ndarray:
    """Cut points 0 = b_0 <= ... <= b_P = n of a range of n particles into P contiguous pieces
    of nearly equal total weight (weights >= 0; all zero: equal counts)."""
    n = len(weights)
    total = np.cumsum(weights, dtype=np.float64)
    if n == 0 or total[-1] <= 0:
        return np.array([n * r // ranks for r in range(ranks + 1)], dtype=np.int64)
    targets = total[-1] * np.arange(1, ranks) / ranks
    inner = np.searchsorted(total, targets, side="right")  # each piece ends at its share of the weight
    return np.concatenate(([0], inner, [n])).astype(np.int64)


def agreed(comm, evaluate, seconds: dict[str, float]):
    """evaluate() on every rank; if it raised RuntimeError on any, raise it on all (with
    the lowest failing rank's message), so that every rank takes the same path.  The wait
    for the slowest rank is added to seconds["waiting"]."""
    error, result = None, None
    try:
        result = evaluate()
    except RuntimeError as failure:
        error = str(failure).splitlines()[0] or type(failure).__name__
    start = time.perf_counter()
    errors = comm.allgather(error)
    seconds["waiting"] += time.perf_counter() - start
    failed = [(rank, message) for rank, message in enumerate(errors) if message is not None]
    if failed:
        rank, message = failed[0]
        raise RuntimeError(f"{message} (on rank {rank} of {comm.Get_size()})")
    return result


class ReplicatedData(Backend):
    """A local backend on one MPI rank of ``comm`` (an mpi4py communicator), with the
    costly stages shared out between the ranks (module docstring)."""

    def __init__(self, local: Backend, comm):
        super().__init__(
            local.n,
            precision=local.precision,
            device=local.device,
            threads=local.threads,
            periodic_box=local.periodic_box,
        )
        self.local = local
        self.comm = comm
        self.rank = comm.Get_rank()
        self.ranks = comm.Get_size()
        self.name = local.name
        self.active_stages = local.active_stages
        self.gravity_methods = local.gravity_methods
        self.received_bytes = 0  # by this rank in the stages' exchanges, since it was made
        self.sent_bytes = 0
        self.seconds = {"waiting": 0.0, "exchange": 0.0}
        """Wall seconds of this rank in the agreement after each shared stage (waiting for
        the slowest rank: the load imbalance) and in the exchanges that follow it."""

    # -- what every rank does for every particle, as one process does ---------------------
    def set_arrays(self, **arrays: np.ndarray) -> None:
        self.local.set_arrays(**arrays)

    def get_arrays(self, *names: str) -> dict[str, np.ndarray]:
        return self.local.get_arrays(*names)

    def gather_arrays(self, *names: str) -> dict[str, np.ndarray] | None:
        """Rank 0's copy (every rank holds every particle); None on the others."""
        return self.local.get_arrays(*names) if self.comm.Get_rank() == 0 else None

    def summarise(self, h_lo: float, h_hi: float):
        return self.local.summarise(h_lo, h_hi)

    def save_state(self):
        return self.local.save_state()

    def restore_state(self, saved) -> None:
        self.local.restore_state(saved)

    def sort_state(self):
        return self.local.sort_state()

    def set_sort_state(self, state) -> None:
        self.local.set_sort_state(state)

    def sort(self, key_box=None) -> None:
        self.local.sort(key_box)

    def build_grid(self, hydro) -> StageStats:
        return self.local.build_grid(hydro)

    def set_materials(self, table) -> None:
        self.local.set_materials(table)

    def equation_of_state(self, density_floor: float = 0.0) -> StageStats:
        return self.local.equation_of_state(density_floor)

    def update_switches(self, hydro, dt: float) -> None:
        self.local.update_switches(hydro, dt)

    def build_tree(self, gravity) -> StageStats:
        return self.local.build_tree(gravity)

    def max_timestep(self, **criteria) -> float:
        return self.local.max_timestep(**criteria)

    def neighbour_min(self, values, kernel_gamma: float, only_above: int = -1):
        return self.local.neighbour_min(values, kernel_gamma, only_above)

    def kick_particles(self, kicked, duration, closing: bool, evolve_internal_energy: bool) -> None:
        self.local.kick_particles(kicked, duration, closing, evolve_internal_energy)

    def drift_particles(self, dt, offset, evolve_internal_energy, hydro, predict_smoothing_length) -> None:
        self.local.drift_particles(dt, offset, evolve_internal_energy, hydro, predict_smoothing_length)

    def kick(self, dt: float, evolve_internal_energy: bool, density_floor: float = 0.0) -> None:
        self.local.kick(dt, evolve_internal_energy, density_floor)

    def kick_drift(self, dt, evolve_internal_energy, predict_smoothing_length=False, density_floor=0.0) -> None:
        self.local.kick_drift(dt, evolve_internal_energy, predict_smoothing_length, density_floor)

    # -- the stages shared out ------------------------------------------------------------
    def density(self, hydro, active_only: bool = False) -> StageStats:
        whole = hydro.interface_density
        return self._shared("density", self.local.density, hydro, active_only=active_only, whole=whole)

    def sph_forces(self, hydro, active_only: bool = False) -> StageStats:
        whole = hydro.viscosity_switch or hydro.conduction
        return self._shared("sph_forces", self.local.sph_forces, hydro, active_only=active_only, whole=whole)

    def gravity(self, gravity, active_only: bool = False) -> StageStats:
        return self._shared("gravity", self.local.gravity, gravity, active_only=active_only)

    def external(self, external, active_only: bool = False) -> None:
        self._shared("external", self.local.external, external, active_only=active_only)

    def _shared(self, stage: str, call, params, *, active_only: bool, whole: bool = False):
        """Run a stage for this rank's piece of the particles to evaluate (all, or the active
        ones with active_only) and give every rank every piece's outputs.  The stats of a
        shared stage would count only this rank's piece: it returns none."""
        if whole or stage not in self.local.active_stages:
            return self._agreed(lambda: self._whole(call, params, active_only))
        active = self.local.get_arrays("active")["active"] if active_only else None
        wanted = np.ones(self.n, dtype=np.int32) if active is None else (active != 0).astype(np.int32)
        bounds = share_bounds(wanted, self.ranks)
        lo, hi = int(bounds[self.rank]), int(bounds[self.rank + 1])
        mine = np.zeros(self.n, dtype=np.int32)
        mine[lo:hi] = wanted[lo:hi]

        def evaluate():
            self.local.set_arrays(active=mine)
            call(params, active_only=True)

        try:
            self._agreed(evaluate)
            self._exchange(ACTIVE_STAGE_OUTPUTS[stage], bounds)
        finally:
            self.local.set_arrays(active=wanted if active is None else active)
        return StageStats({})

    @staticmethod
    def _whole(call, params, active_only: bool):
        return call(params, active_only=True) if active_only else call(params)

    def _agreed(self, evaluate):
        return agreed(self.comm, evaluate, self.seconds)

    def _exchange(self, names, bounds: np.ndarray) -> None:
        """Every rank's piece [bounds[r], bounds[r + 1]) of each named array to every rank."""
        start = time.perf_counter()
        arrays = self.local.get_arrays(*names)
        counts_per_particle = {name: int(np.prod(values.shape[1:], dtype=np.int64)) for name, values in arrays.items()}
        lo, hi = int(bounds[self.rank]), int(bounds[self.rank + 1])
        pieces = np.diff(bounds)
        for name, values in arrays.items():
            width = counts_per_particle[name]
            gathered = np.empty_like(values)
            send = np.ascontiguousarray(values[lo:hi])
            counts = pieces * width
            displacements = bounds[:-1] * width
            self.comm.Allgatherv(send, [gathered, (counts, displacements)])
            arrays[name] = gathered
            self.received_bytes += (values.nbytes // self.n) * (self.n - (hi - lo))
            self.sent_bytes += send.nbytes * (self.ranks - 1)
        self.local.set_inactive_arrays(**arrays)  # this rank's own piece comes back as it was
        self.seconds["exchange"] += time.perf_counter() - start
