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

The parts, each a mixin of ``DomainDecomposition``: kernels/mpi/ownership.py (the sort, the
cut, the migration and the gathers), kernels/mpi/halo.py (the SPH halo) and
kernels/mpi/distributed_gravity.py (the locally essential tree's exchange and walk; the
gathered gravity); here, the local backends, the SPH stages and the element-by-element ones.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import replace

import numpy as np

from ..arrays import ACTIVE_STAGE_OUTPUTS, SWITCH_ARRAYS
from ..interface import Backend, StageStats
from ..summary import SUMMARY_COUNTS, StateSummary
from .distributed_gravity import DistributedGravity
from .halo import Halo
from .ownership import CELLS_PER_RANK, Ownership, Rows, nonempty_bounds
from .replicated import agreed

__all__ = ["CELLS_PER_RANK", "DomainDecomposition", "Rows", "nonempty_bounds"]

REGROWTH = 1.25
"""Where a solve searched beyond its cell's reach, the reach of the next exchange, in the
largest support searched there (the reach grows at every repetition, so they end)."""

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


class DomainDecomposition(Ownership, Halo, DistributedGravity, Backend):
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
