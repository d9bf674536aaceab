"""The compute-backend interface: what every folder under ``kernels/`` implements.

A backend owns the particle arrays (on its device) and runs the stages of one force
evaluation on them.  The simulator in ``sim/`` calls the stages in order and never sees
how a backend stores or computes anything:

    sort(key_box)               Morton keys, stable sort, physical reorder of the arrays
    build_grid(hydro)           per-cell particle ranges of the neighbour grid
    density(hydro)              adaptive (or fixed) smoothing length, density, grad-h term,
                                velocity divergence and curl, neighbour reach
    equation_of_state(floor)    pressure and sound speed of every particle from its own
                                material (set_materials: the run's packed material table)
    sph_forces(hydro)           pressure force, artificial viscosity, du/dt, signal speed
    build_tree(gravity)         octree nodes and multipole moments (not for direct summation)
    gravity(gravity)            tree walk (or direct sum): acceleration, potential
    external(external)          toy-star linear force and velocity damping
    max_timestep(...)           the global CFL / acceleration-criterion time step
    neighbour_min(values)       per particle, the least of an integer over its neighbours
                                (the individual time steps' limiter)
    kick(dt) / kick_drift(dt)   the two halves of the kick-drift-kick leapfrog
    kick_particles(...)         individual time steps: kicks of some particles, and the
    drift_particles(...)        drift and prediction of every particle
    summarise(h_lo, h_hi)       after a step: float64 sums for the conservation diagnostics
                                and counts of particles failing the step checks

Conventions (the same in every backend, the snapshot and the README):

* Units are the scene's code units; nothing here converts units.
* ``smoothing_length`` is SWIFT's h: the kernel support radius is H = gamma_K * h, with
  gamma_K from :mod:`kernels.smoothing_kernels`.  The target is h = eta (m/rho)^(1/3).
* Arrays are in the backend's current order, which ``sort()`` changes; ``id`` travels with
  the particles, so callers that need a fixed order sort by it.
* Every reduction over neighbours is a gather in a fixed order (no float atomics), so the
  same inputs give the same numbers on every run.

The particle arrays are named and described in :mod:`kernels.arrays`; the summary a step
ends with in :mod:`kernels.summary`; the host definitions the device kernels reproduce
(time steps, the individual steps' kick and drift) in :mod:`kernels.host_steps`.
"""

from __future__ import annotations

import abc
from dataclasses import dataclass, field

import numpy as np

from . import host_steps
from .arrays import ALL_ARRAYS, SWITCH_ARRAYS
from .equation_of_state import MaterialTable
from .keys import KeyBox
from .params import ExternalParams, GravityParams, HydroParams
from .summary import SUMMARY_ARRAYS, StateSummary, summarise_arrays
from .switches import INPUT_ARRAYS as SWITCH_INPUT_ARRAYS
from .switches import advance_switches

# Outcome of the smoothing-length solve, per particle (every backend uses these codes).
CONVERGED, AT_H_MIN, AT_H_MAX, NOT_CONVERGED = 0, 1, 2, 3


@dataclass
class StageStats:
    """Counters a stage reports (summed over particles), for logs and benchmarks."""

    values: dict[str, float] = field(default_factory=dict)

    def __getitem__(self, key: str) -> float:
        return self.values[key]


def density_stats(
    neighbours: np.ndarray, candidates: np.ndarray, iterations: np.ndarray, status: np.ndarray
) -> StageStats:
    """The counters density() reports, from its per-particle arrays."""
    return StageStats(
        {
            "neighbours_mean": float(neighbours.mean()),
            "candidates_per_neighbour": float(candidates.sum() / max(neighbours.sum(), 1)),
            "iterations_mean": float(iterations.mean()),
            "iterations_max": int(iterations.max()),
            "h_at_min": int(np.count_nonzero(status == AT_H_MIN)),
            "h_at_max": int(np.count_nonzero(status == AT_H_MAX)),
            "h_not_converged": int(np.count_nonzero(status == NOT_CONVERGED)),
        }
    )


class Backend(abc.ABC):
    """One compute backend.  Construct it with the particle count and settings, load the
    arrays with ``set_arrays``, then call the stages.  See the module docstring."""

    name: str = "abstract"
    active_stages: frozenset[str] = frozenset()
    """The stages of ACTIVE_STAGE_OUTPUTS this backend can run for the active particles
    alone: called with active_only=True, such a stage gives the active particles what a
    call for all would give them and leaves the others' outputs as they were, so the
    simulator need not give those back (sim.timebins.keep_inactive)."""
    gravity_methods: frozenset[str] = frozenset({"tree", "direct"})
    """The values of GravityParams.method this backend computes."""
    adaptive_opening: bool = False
    """Whether its tree has the adaptive opening criterion (GravityParams.tolerance > 0)."""
    hydro_schemes: frozenset[str] = frozenset({"standard"})
    """The values of HydroParams.scheme its SPH passes compute."""

    def __init__(self, n: int, *, precision: str = "f64", device: str = "cpu", threads: int = 0, periodic_box=None):
        """periodic_box: side of the box [0, L) along each axis that is periodic, 0 along open
        ones (None: all open).  Positions on periodic axes stay inside [0, L); every pair
        separation is that of the nearest image, which is unique while supports stay below
        L/2."""
        if n <= 0:
            raise ValueError(f"particle count must be positive, got {n}")
        if precision not in ("f32", "f64"):
            raise ValueError(f"precision must be 'f32' or 'f64', got {precision!r}")
        self.n = n
        self.precision = precision
        self.device = device
        self.threads = threads
        self.key_box: KeyBox | None = None
        """The box the Morton keys are computed over (None before the first sort; a backend
        that does not sort keeps None).  It is kept from sort to sort, so the order changes
        little, and it is part of a checkpoint: a resumed run sorts as the original did."""
        self.real = np.float32 if precision == "f32" else np.float64
        self.periodic_box = np.zeros(3) if periodic_box is None else np.asarray(periodic_box, dtype=np.float64)

    @property
    def periodic(self) -> bool:
        return bool(np.any(self.periodic_box > 0))

    def sort_state(self) -> KeyBox | None:
        """What the next sort depends on besides the particles (the key box), for a
        checkpoint: with set_sort_state, a resumed run sorts as the original did."""
        return self.key_box

    def set_sort_state(self, state: KeyBox | None) -> None:
        """Sort from now on as the run that gave state (sort_state) did."""
        self.key_box = state

    def check_support(self, support_max: float) -> None:
        """Raise if a support radius is too large for the periodic box."""
        sides = self.periodic_box[self.periodic_box > 0]
        if sides.size and support_max >= sides.min() / 2:
            raise RuntimeError(
                f"support radius {support_max:.4g} reaches half of the periodic box ({sides.min():.4g}); "
                "use more particles or a smaller hydro.h_max"
            )

    # -- particle arrays ---------------------------------------------------------------
    @abc.abstractmethod
    def set_arrays(self, **arrays: np.ndarray) -> None:
        """Copy the given arrays (names from ALL_ARRAYS) into the backend."""

    def set_inactive_arrays(self, **arrays: np.ndarray) -> None:
        """set_arrays with values that differ only for the particles that are not active (the
        outputs of a stage that other MPI ranks computed for them): a backend may keep what
        it derived for the active particles of its last active_only call (the density
        pass's neighbour lists).  This default is set_arrays."""
        self.set_arrays(**arrays)

    @abc.abstractmethod
    def get_arrays(self, *names: str) -> dict[str, np.ndarray]:
        """Return numpy copies of the named arrays, in the backend's current order."""

    def gather_arrays(self, *names: str) -> dict[str, np.ndarray] | None:
        """The named arrays of every particle, in the backend's order, on the rank that
        writes the outputs (rank 0), and None on the other MPI ranks: an output's arrays
        are held by the one rank that writes them.  Collective: under MPI every rank calls
        it.  In one process this is get_arrays."""
        return self.get_arrays(*names)

    def summarise(self, h_lo: float, h_hi: float) -> StateSummary:
        """The StateSummary of the particles now (h_lo <= h_hi: the accepted smoothing
        lengths).  Backends compute it on their device; this default reads the arrays."""
        return summarise_arrays(self.get_arrays(*SUMMARY_ARRAYS), h_lo, h_hi)

    def save_state(self):
        """Everything a step changes, to be given back to restore_state (a step that fails
        its checks is rolled back).  Backends may keep it on their device."""
        return {"arrays": self.get_arrays(*ALL_ARRAYS), "key_box": self.key_box}

    def restore_state(self, saved) -> None:
        self.set_arrays(**saved["arrays"])
        self.key_box = saved["key_box"]

    # -- stages ------------------------------------------------------------------------
    @abc.abstractmethod
    def sort(self, key_box: KeyBox | None = None) -> None:
        """Compute Morton keys over the particles' key box and reorder every persistent
        array so that particles close in space are close in memory.  key_box: use this box
        as it is rather than one chosen for these particles (an MPI domain's particles are
        keyed over the box of all of them, so that its order is the global one)."""

    @abc.abstractmethod
    def build_grid(self, hydro: HydroParams) -> StageStats:
        """Cell tables of the neighbour grid for the current order and smoothing lengths."""

    @abc.abstractmethod
    def density(self, hydro: HydroParams) -> StageStats:
        """Solve for h (or keep it), compute density, grad-h term, div v, |curl v| and the
        neighbour reach used by sph_forces.  Uses velocity_predicted.  With
        hydro.interface_density, the density of a particle with neighbours of another
        material is then its interface density (kernels/interface_density.py), and the
        stats count those particles (interface_particles)."""

    def resize(self, n: int) -> None:
        """Hold n particles from now on, their arrays undefined until set_arrays (then
        sort), keeping what was made for the last count where it still serves (grown
        buffers, compiled state, the material table).  The MPI domains resize their local
        backends every step (kernels/mpi/decomposed.py); a backend that cannot raises
        NotImplementedError, and they make a new one."""
        raise NotImplementedError(f"the {self.name} backend does not resize")

    def interface_density_iteration(self, hydro: HydroParams, first: bool) -> np.ndarray:
        """One of the hydro.interface_iterations iterations that density() runs with
        hydro.interface_density, on the densities the particles hold now (the first finds
        the particles with neighbours of another material); returns each particle's flag
        of being one.  The MPI domains iterate so, exchanging their halo's densities in
        between (kernels/mpi/decomposed.py); a backend that cannot raises
        NotImplementedError."""
        raise NotImplementedError(f"the {self.name} backend does not run the interface density by iteration")

    def density_search_support(self) -> np.ndarray | None:
        """The largest support radius each particle's smoothing-length solve searched in the
        last density pass, or None where a backend does not record it.  An MPI domain's
        density is the one-process density when its halo holds every particle within this
        radius of its own (kernels/mpi/decomposed.py)."""
        return None

    @abc.abstractmethod
    def set_materials(self, table: MaterialTable) -> None:
        """Keep the run's packed material table (kernels/equation_of_state.py) on the device."""

    @abc.abstractmethod
    def equation_of_state(self, density_floor: float = 0.0) -> StageStats:
        """pressure and sound_speed of every particle from density, internal_energy_predicted
        and the row of its material_id (a barotropic material sets internal_energy and
        internal_energy_predicted from rho instead); the pressure of a particle below
        density_floor is taken at the floor.  Returns the equation_of_state.COUNTS of floors
        and clamps."""

    def update_switches(self, hydro: HydroParams, dt: float) -> None:
        """Advance alpha_viscosity and alpha_conduction (kernels/switches.py) for a force
        evaluation a time dt after the previous one (0 at the first).  Needs density() and
        equation_of_state(); only with hydro.viscosity_switch or hydro.conduction.  This
        default runs the host update on copies of the arrays."""
        arrays = self.get_arrays(*SWITCH_INPUT_ARRAYS, *SWITCH_ARRAYS)
        self.set_arrays(**advance_switches(arrays, hydro, dt))

    @abc.abstractmethod
    def sph_forces(self, hydro: HydroParams) -> StageStats:
        """Pressure force plus Monaghan viscosity with the Balsara switch (and alpha per
        particle with hydro.viscosity_switch), artificial conduction with hydro.conduction,
        du/dt and signal speed; with conduction also internal_energy_laplacian and
        alpha_viscosity_neighbour_max, for the next update_switches.  Needs density(), then
        pressure and sound_speed set."""

    @abc.abstractmethod
    def build_tree(self, gravity: GravityParams) -> StageStats:
        """Octree over the current (sorted) order, with multipole moments."""

    def load_tree(self, gravity: GravityParams, nodes: dict[str, np.ndarray], levels, groups) -> None:
        """build_tree with the octree given node by node, in this backend's node layout (an
        MPI domain's locally essential tree, kernels/mpi/let.py); groups: the nodes whose
        particles the walk evaluates.  Backends without it raise NotImplementedError."""
        raise NotImplementedError(f"the {self.name} backend does not take a tree node by node")

    def interaction_counts(self) -> np.ndarray | None:
        """Each particle's gravity interactions in the last tree walk (None where a backend
        does not count them): what an MPI domain's cut weighs its particles by."""
        return None

    def tree_nodes(self, *names: str) -> dict[str, np.ndarray]:
        """The named node arrays of the tree built last (with load_tree)."""
        raise NotImplementedError(f"the {self.name} backend does not give its tree's nodes")

    @abc.abstractmethod
    def gravity(self, gravity: GravityParams) -> StageStats:
        """Gravitational acceleration and potential (tree walk or direct sum)."""

    @abc.abstractmethod
    def external(self, external: ExternalParams) -> None:
        """Acceleration from the linear force and damping (uses velocity_predicted)."""

    @abc.abstractmethod
    def max_timestep(
        self, *, cfl: float, acceleration_factor: float, hydro: bool, softening: float, kernel_gamma: float = 1.0
    ) -> float:
        """min over particles of 2 cfl H / v_sig (with hydro; H = kernel_gamma h) and
        acceleration_factor * sqrt(length / |a|), length = min(h, softening) (h without
        gravity or with zero softening, softening without hydro)."""

    def neighbour_min(self, values: np.ndarray, kernel_gamma: float, only_above: int = -1) -> np.ndarray:
        """For each particle i, the least of values[j] over the particles j within its
        support radius kernel_gamma h_i (i itself included), with the current positions and
        smoothing lengths; values are integers in the backend's order.  A particle whose own
        value is at most only_above is not searched: it gets its own value.  This default
        compares every pair on the host (kernels.host_steps); a backend may do it on its
        device."""
        return host_steps.neighbour_min(self, values, kernel_gamma, only_above)

    def kick_particles(
        self, kicked: np.ndarray, duration: np.ndarray, closing: bool, evolve_internal_energy: bool
    ) -> None:
        """Individual time steps' kick of some particles: v += a duration and u += du/dt
        duration where kicked is non-zero (backend order; duration per particle, in time
        units, may be negative); closing: their predicted v and u are set to the kicked
        values.  This default works on the host in float64 (kernels.host_steps); a backend
        may do it on its device."""
        host_steps.kick_particles(self, kicked, duration, closing, evolve_internal_energy)

    def drift_particles(
        self, dt: float, offset: np.ndarray, evolve_internal_energy: bool, hydro: bool, predict_smoothing_length: bool
    ) -> None:
        """Individual time steps' drift of every particle by dt: x += v dt (wrapped into a
        periodic box), and the predictions v + a offset and u + du/dt offset (offset per
        particle: the time since the middle of its step, backend order); with hydro, rho
        follows div v (rho exp(-div v dt)), and h too (h exp(div v dt / 3)) when
        predict_smoothing_length.  This default works on the host in float64
        (kernels.host_steps); a backend may do it on its device."""
        host_steps.drift_particles(self, dt, offset, evolve_internal_energy, hydro, predict_smoothing_length)

    @abc.abstractmethod
    def kick(self, dt: float, evolve_internal_energy: bool, density_floor: float = 0.0) -> None:
        """Closing half kick: v += a dt/2, u += du/dt dt/2; an evolved density (REMIX) too,
        by d rho/dt dt/2, taking at most half of it and kept at or above density_floor m /
        h^3 (density_floor: the kernel's W(0) h^3, so the floor is a particle's own term of
        its kernel sum, as in SWIFT's REMIX), its rate zeroed where the floor holds it."""

    @abc.abstractmethod
    def kick_drift(
        self,
        dt: float,
        evolve_internal_energy: bool,
        predict_smoothing_length: bool = False,
        density_floor: float = 0.0,
    ) -> None:
        """Opening half kick, drift x += v dt, and prediction of v and u to the end of the
        step (the force evaluation uses the predicted values).  With hydro the smoothing
        length guess is advanced with dh/dt = h div(v)/3.  An evolved density is kicked as
        kick() kicks it, and predicted, above the floor of the predicted h."""
