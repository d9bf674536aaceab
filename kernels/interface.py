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

Particle arrays (name: shape, meaning):

    position (n,3), velocity (n,3)        x, v at the last synchronised time
    velocity_predicted (n,3)              v predicted to the force-evaluation time
    internal_energy, internal_energy_predicted (n,)   u per unit mass
    mass, smoothing_length (n,)           m, h
    id (n,) int                           permanent particle id
    material_id (n,) int                  material, in SWIFT/WoMa numbering (sim/eos/materials.py)
    body_id (n,) int                      the body a particle started in (0 target, 1 impactor, ...)
    density, pressure, sound_speed (n,)   rho, P, c (pressure and sound_speed are written
                                          by equation_of_state() after density())
    grad_h_term (n,)                      Omega = 1 + h/(3 rho) d rho/dh (1 where h is fixed)
    velocity_divergence, velocity_curl (n,)   div v and |curl v| (for the Balsara switch)
    acceleration_hydro, acceleration_gravity, acceleration_external (n,3)
    internal_energy_rate (n,)             du/dt
    density_rate (n,)                     d rho/dt of an evolved density (hydro.scheme = "remix"; zero otherwise)
    signal_speed (n,)                     max_j v_sig,ij
    potential (n,)                        gravitational potential per unit mass
    neighbour_count (n,) int              neighbours inside the support radius
    active (n,) int                       1 for the particles whose individual time step ends now
                                          (sim/timebins.py sets it after each sort); read only by
                                          the stages a backend runs for the active particles alone

The state of the switches (hydro.viscosity_switch, hydro.conduction; zero when off):

    alpha_viscosity (n,)                  the particle's viscosity alpha (Cullen & Dehnen 2010, as in SPHENIX)
    velocity_divergence_previous (n,)     div v at the previous force evaluation, for d(div v)/dt
    alpha_conduction (n,)                 the particle's conduction alpha (Price 2008, switched as in SPHENIX)
    internal_energy_laplacian (n,)        del^2 u from the previous force pass
    alpha_viscosity_neighbour_max (n,)    the largest alpha_viscosity over the neighbours in that pass
"""

from __future__ import annotations

import abc
from dataclasses import dataclass, field

import numpy as np

from .equation_of_state import MaterialTable
from .keys import KeyBox
from .params import ExternalParams, GravityParams, HydroParams  # the stages' settings, re-exported
from .switches import INPUT_ARRAYS as SWITCH_INPUT_ARRAYS
from .switches import advance_switches

VECTOR_ARRAYS = (
    "position",
    "velocity",
    "velocity_predicted",
    "acceleration_hydro",
    "acceleration_gravity",
    "acceleration_external",
)
SCALAR_ARRAYS = (
    "internal_energy",
    "internal_energy_predicted",
    "mass",
    "smoothing_length",
    "density",
    "pressure",
    "sound_speed",
    "grad_h_term",
    "velocity_divergence",
    "velocity_curl",
    "internal_energy_rate",
    "density_rate",
    "signal_speed",
    "potential",
    "alpha_viscosity",
    "velocity_divergence_previous",
    "alpha_conduction",
    "internal_energy_laplacian",
    "alpha_viscosity_neighbour_max",
)
INTEGER_ARRAYS = ("id", "material_id", "body_id", "neighbour_count", "active")
ALL_ARRAYS = VECTOR_ARRAYS + SCALAR_ARRAYS + INTEGER_ARRAYS

ACTIVE_STAGE_OUTPUTS = {
    "density": (
        "smoothing_length",
        "density",
        "grad_h_term",
        "velocity_divergence",
        "velocity_curl",
        "neighbour_count",
    ),
    "sph_forces": ("acceleration_hydro", "internal_energy_rate", "signal_speed"),
    "gravity": ("acceleration_gravity", "potential"),
    "external": ("acceleration_external",),
}
"""What each stage writes per particle, which a particle that is not active keeps from its
last evaluation (its density and smoothing length as drifted since: sim/timebins.py)."""

SWITCH_ARRAYS = (
    "alpha_viscosity",
    "velocity_divergence_previous",
    "alpha_conduction",
    "internal_energy_laplacian",
    "alpha_viscosity_neighbour_max",
)
"""The state of the viscosity and conduction switches (update_switches), carried from one
force evaluation to the next."""

# The arrays that carry state from one step to the next, which sort() reorders: the
# particles' state, the switches' and the stage outputs (with individual time steps a
# particle that is not active keeps them across sub-steps, and so across sorts).  Pressure
# and sound speed are recomputed for every particle at every evaluation.
PERSISTENT_ARRAYS = (
    "position",
    "velocity",
    "velocity_predicted",
    "internal_energy",
    "internal_energy_predicted",
    "mass",
    "smoothing_length",
    "id",
    "material_id",
    "body_id",
    *SWITCH_ARRAYS,
    *(name for outputs in ACTIVE_STAGE_OUTPUTS.values() for name in outputs if name != "smoothing_length"),
)


KICK_ARRAYS = (
    "velocity",
    "velocity_predicted",
    "internal_energy",
    "internal_energy_predicted",
    "internal_energy_rate",
    "acceleration_hydro",
    "acceleration_gravity",
    "acceleration_external",
)
DRIFT_ARRAYS = KICK_ARRAYS + ("position", "smoothing_length", "density", "velocity_divergence")
"""What Backend.kick_particles and drift_particles read."""

SOFTENING_SUPPORT = 2.8  # spline support / Plummer-equivalent softening (GADGET-2)
LIMITED_ENERGY_LOSS = 0.5  # a kick takes at most this fraction of a particle's u (every backend)


def limited_change(u, change):
    """A kick's change of u, limited to take at most half of it, as SWIFT's planetary and
    minimal schemes limit theirs: a cold, compressed particle that expands (du/dt =
    -(P / rho) div v with P > 0 down to u = 0 in the Tillotson and ANEOS forms) approaches
    u = 0 instead of overshooting below it in one step, which the guards would stop as a
    failed step.  The limit never acts where u changes by less than half in a kick, so
    runs that never meet it are unchanged, bit for bit; where it acts it adds back a little
    energy, which the energy error shows."""
    return np.maximum(change, -LIMITED_ENERGY_LOSS * u)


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


# summarise(): the arrays it reads, and the layout of the per-block rows the kernels write
SUMMARY_ARRAYS = ("position", "velocity", "mass", "internal_energy", "potential", "density", "smoothing_length")
SUMMARY_SUMS = 16  # m v (3), m x_a v_b (9, row-major), m |v|^2, m u, m phi, m |x|^2
SUMMARY_COUNTS = ("non_finite", "bad_density", "smoothing_length_outside", "negative_internal_energy")
SUMMARY_CHUNK = 1 << 15  # particles converted to float64 at a time on the host: they stay in the cache


@dataclass(frozen=True)
class StateSummary:
    """The simulator's view of the particles after a step, from one pass over them:
    float64 sums for the conservation diagnostics, and the number of particles that fail
    each step check (sim/guards.py), so that a step reads no particle array back unless a
    check fails.

    momentum = sum m v; moments[a, b] = sum m x_a v_b; twice_kinetic = sum m |v|^2;
    internal = sum m u; twice_potential = sum m phi; mass_radius2 = sum m |x|^2.
    counts: non_finite (x, v, u or phi not finite), bad_density (not finite and > 0),
    smoothing_length_outside (h outside [h_lo, h_hi], or not a number),
    negative_internal_energy (u < 0)."""

    momentum: np.ndarray
    moments: np.ndarray
    twice_kinetic: float
    internal: float
    twice_potential: float
    mass_radius2: float
    counts: dict[str, int]

    @classmethod
    def from_rows(cls, sums: np.ndarray, counts: np.ndarray) -> StateSummary:
        """From rows of partial sums (rows x SUMMARY_SUMS) and counts (rows x SUMMARY_COUNTS),
        added in row order, so that the result does not depend on thread scheduling."""
        total = np.asarray(sums, dtype=np.float64).sum(axis=0)
        count = np.asarray(counts, dtype=np.int64).sum(axis=0)
        return cls(
            total[0:3].copy(),
            total[3:12].reshape(3, 3).copy(),
            *(float(value) for value in total[12:16]),
            dict(zip(SUMMARY_COUNTS, (int(c) for c in count))),
        )


def finite_range(lo: float, hi: float) -> tuple[float, float]:
    """[lo, hi] with infinite ends replaced by the largest float64s, for kernels: compiled
    with fast-math flags, they may assume that no operand is infinite."""
    largest = float(np.finfo(np.float64).max)
    return max(lo, -largest), min(hi, largest)


def summarise_arrays(arrays: dict[str, np.ndarray], h_lo: float, h_hi: float) -> StateSummary:
    """StateSummary of host arrays (SUMMARY_ARRAYS): the definition that the device kernels
    of the backends reproduce.  BLAS products over chunks converted to float64."""
    h_lo, h_hi = finite_range(h_lo, h_hi)  # as the kernels see them: an infinite h is outside
    n = len(arrays["mass"])
    sums = np.zeros(((n + SUMMARY_CHUNK - 1) // SUMMARY_CHUNK, SUMMARY_SUMS))
    counts = np.zeros((len(sums), len(SUMMARY_COUNTS)), dtype=np.int64)
    with np.errstate(invalid="ignore", over="ignore"):  # a non-finite value is counted, not warned of
        for row, first in enumerate(range(0, n, SUMMARY_CHUNK)):
            chunk = {name: arrays[name][first : first + SUMMARY_CHUNK].astype(np.float64) for name in SUMMARY_ARRAYS}
            x, v, m, u, phi = (chunk[k] for k in ("position", "velocity", "mass", "internal_energy", "potential"))
            momentum = v * m[:, None]
            sums[row, 0:3] = m @ v
            sums[row, 3:12] = (x.T @ momentum).ravel()
            sums[row, 12:16] = np.vdot(momentum, v), m @ u, m @ phi, np.vdot(x * m[:, None], x)
            finite = np.isfinite(x).all(axis=1) & np.isfinite(v).all(axis=1) & np.isfinite(u) & np.isfinite(phi)
            rho, h = chunk["density"], chunk["smoothing_length"]
            counts[row] = (
                np.count_nonzero(~finite),
                np.count_nonzero(~(np.isfinite(rho) & (rho > 0))),
                np.count_nonzero(~((h >= h_lo) & (h <= h_hi))),
                np.count_nonzero(u < 0),
            )
    return StateSummary.from_rows(sums, counts)


TIMESTEP_ARRAYS = (
    "acceleration_hydro",
    "acceleration_gravity",
    "acceleration_external",
    "smoothing_length",
    "signal_speed",
)


def particle_timesteps(
    arrays: dict[str, np.ndarray],
    *,
    cfl: float,
    acceleration_factor: float,
    hydro: bool,
    softening: float,
    kernel_gamma: float = 1.0,
) -> np.ndarray:
    """Each particle's own time step from host arrays (TIMESTEP_ARRAYS): the smaller of the
    CFL step 2 cfl H / v_sig (with hydro; H = kernel_gamma h) and acceleration_factor
    sqrt(length / |a|), length = min(h, softening) (h without gravity or with zero softening,
    softening without hydro); inf where neither applies.  Backend.max_timestep is its
    minimum, which the device kernels reproduce."""
    acceleration = arrays["acceleration_hydro"] + arrays["acceleration_gravity"] + arrays["acceleration_external"]
    magnitude = np.linalg.norm(acceleration.astype(np.float64), axis=1)
    h = arrays["smoothing_length"].astype(np.float64)
    length = h if hydro else np.full(len(h), softening)
    if hydro and softening > 0:
        length = np.minimum(length, softening)
    dt = np.full(len(h), np.inf)
    with np.errstate(divide="ignore", invalid="ignore"):
        if hydro:
            speed = arrays["signal_speed"].astype(np.float64)
            fast = speed > 0
            dt[fast] = 2.0 * cfl * kernel_gamma * h[fast] / speed[fast]
        usable = (magnitude > 0) & (length > 0)
        dt[usable] = np.minimum(dt[usable], acceleration_factor * np.sqrt(length[usable] / magnitude[usable]))
    return dt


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
        compares every pair on the host, in chunks (for small runs and cross-checks); a
        backend may do it on its device."""
        arrays = self.get_arrays("position", "smoothing_length")
        x = arrays["position"].astype(np.float64)
        support = kernel_gamma * arrays["smoothing_length"].astype(np.float64)
        values = np.asarray(values)
        least = np.empty_like(values)
        rows = max(1, (1 << 22) // self.n)
        for first in range(0, self.n, rows):
            dx = x[first : first + rows, None, :] - x[None, :, :]
            for d in np.flatnonzero(self.periodic_box > 0):
                dx[..., d] -= self.periodic_box[d] * np.round(dx[..., d] / self.periodic_box[d])
            inside = np.einsum("ijk,ijk->ij", dx, dx) < support[first : first + rows, None] ** 2
            inside[np.arange(len(inside)), np.arange(first, first + len(inside))] = True
            least[first : first + rows] = np.where(inside, values[None, :], np.iinfo(values.dtype).max).min(axis=1)
        return np.where(values <= only_above, values, least)

    def kick_particles(
        self, kicked: np.ndarray, duration: np.ndarray, closing: bool, evolve_internal_energy: bool
    ) -> None:
        """Individual time steps' kick of some particles: v += a duration and u += du/dt
        duration where kicked is non-zero (backend order; duration per particle, in time
        units, may be negative); closing: their predicted v and u are set to the kicked
        values.  This default works on the host in float64; a backend may do it on its
        device."""
        a = self.get_arrays(*KICK_ARRAYS)
        which = np.asarray(kicked) != 0
        duration = np.asarray(duration, dtype=np.float64)[which]
        acceleration = (a["acceleration_hydro"] + a["acceleration_gravity"] + a["acceleration_external"])[which]
        velocity = a["velocity"].astype(np.float64)
        velocity[which] += duration[:, None] * acceleration
        changed = {"velocity": velocity}
        if closing:
            predicted = a["velocity_predicted"].astype(np.float64)
            predicted[which] = velocity[which]
            changed["velocity_predicted"] = predicted
        if evolve_internal_energy:
            u = a["internal_energy"].astype(np.float64)
            change = duration * a["internal_energy_rate"][which]
            # a negative duration takes back part of a kick, as it was
            u[which] += np.where(duration > 0, limited_change(u[which], change), change)
            changed["internal_energy"] = u
            if closing:
                u_predicted = a["internal_energy_predicted"].astype(np.float64)
                u_predicted[which] = u[which]
                changed["internal_energy_predicted"] = u_predicted
        self.set_arrays(**changed)

    def drift_particles(
        self, dt: float, offset: np.ndarray, evolve_internal_energy: bool, hydro: bool, predict_smoothing_length: bool
    ) -> None:
        """Individual time steps' drift of every particle by dt: x += v dt (wrapped into a
        periodic box), and the predictions v + a offset and u + du/dt offset (offset per
        particle: the time since the middle of its step, backend order); with hydro, rho
        follows div v (rho exp(-div v dt)), and h too (h exp(div v dt / 3)) when
        predict_smoothing_length.  This default works on the host in float64; a backend
        may do it on its device."""
        a = self.get_arrays(*DRIFT_ARRAYS)
        offset = np.asarray(offset, dtype=np.float64)
        x = a["position"].astype(np.float64) + dt * a["velocity"].astype(np.float64)
        for d in np.flatnonzero(self.periodic_box > 0):
            x[:, d] -= self.periodic_box[d] * np.floor(x[:, d] / self.periodic_box[d])
        acceleration = a["acceleration_hydro"] + a["acceleration_gravity"] + a["acceleration_external"]
        changed = {"position": x, "velocity_predicted": a["velocity"] + offset[:, None] * acceleration}
        if evolve_internal_energy:
            u = a["internal_energy"]
            changed["internal_energy_predicted"] = u + limited_change(u, offset * a["internal_energy_rate"])
        if hydro:
            divergence = a["velocity_divergence"].astype(np.float64)
            if predict_smoothing_length:
                changed["smoothing_length"] = a["smoothing_length"] * np.exp(divergence * dt / 3.0)
            changed["density"] = a["density"] * np.exp(-divergence * dt)
        self.set_arrays(**changed)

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
