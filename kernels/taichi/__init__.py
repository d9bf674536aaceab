"""The Taichi backend: data-parallel kernels on CPU threads (or CUDA).

Arrays are Taichi ndarrays owned by the backend object.  This module holds them (allocation,
set and get, the sort, the roll-back of a failed step) and the integration; the SPH stages are in
hydro_stages.py and the gravity stages in gravity_stages.py, parts of the one TaichiBackend class;
the kernels each stage launches are in the modules named after it.
"""

from __future__ import annotations

import os

os.environ.setdefault("ENABLE_TAICHI_HEADER_PRINT", "0")  # the run log names the backend
# Taichi's info lines (in a notebook: "Graphical python shell detected", on stderr) say
# nothing to a user; its warnings and errors still show
os.environ.setdefault("TI_LOG_LEVEL", "warn")

import numpy as np  # noqa: E402
import taichi as ti  # noqa: E402

from ..arrays import INTEGER_ARRAYS, PERSISTENT_ARRAYS, SCALAR_ARRAYS, VECTOR_ARRAYS
from ..equation_of_state import COUNTS as EOS_COUNTS
from ..interface import Backend
from ..keys import SAMPLE_SIZE, needs_sample, periodic_key_box
from ..params import ExternalParams
from ..summary import SUMMARY_COUNTS, SUMMARY_SUMS, StateSummary, finite_range
from . import integrate, limiter, runtime
from .blocks import block_count
from .fmm import FastMultipole
from .gravity_stages import GravityStages
from .grid import NeighbourGrid, bounding_box, compute_keys, gather
from .hydro_stages import NEIGHBOUR_LIST_BYTES, NEIGHBOUR_LIST_CAPACITY, HydroStages
from .tree import Octree
from .types import packed


class TaichiBackend(HydroStages, GravityStages, Backend):
    name = "taichi"
    active_stages = frozenset({"density", "sph_forces", "gravity"})
    gravity_methods = frozenset({"tree", "fmm", "direct"})
    hydro_schemes = frozenset({"standard", "remix"})
    adaptive_opening = True

    def __init__(self, n: int, *, precision: str = "f64", device: str = "cpu", threads: int = 0, periodic_box=None):
        super().__init__(n, precision=precision, device=device, threads=threads, periodic_box=periodic_box)
        self._generation = runtime.init(device, precision, threads)
        self._ti_real = ti.f32 if precision == "f32" else ti.f64
        self._incoming = ti.ndarray(ti.i32, n)  # partners whose support holds a particle, grown on demand
        self._partner_pairs = ti.Vector.ndarray(2, ti.i32, n)  # (j, i), appended by sph_forces, grown on demand
        self._pair_total = ti.ndarray(ti.i32, 1)
        self._grid = NeighbourGrid()
        self._materials = None  # the material table's device arrays (set_materials)
        self._gravity_known = False  # whether acceleration_gravity holds an evaluation (gravity())
        self._eos_counts = ti.ndarray(ti.i32, len(EOS_COUNTS))
        self._neighbour_list = None  # made by the first density pass (a backend for gravity alone has none)
        self._listed_active_only = False  # the list is fresh for the active particles alone
        self._active_table = None  # sph_forces' filter (_active_cells), made when first needed
        self._one_cell = ti.ndarray(ti.i32, (2, 2, 2))  # the filter off: one cell, holding every particle
        self._one_cell.from_numpy(np.pad(np.ones((1, 1, 1), np.int32), ((1, 0), (1, 0), (1, 0))))
        self._tree: Octree | None = None  # built only when gravity uses it
        self._fmm: FastMultipole | None = None  # made only when gravity.method is fmm
        self._periodic_box = ti.math.vec3(*self.periodic_box)
        # hydro.scheme = "remix": whether the kicks integrate density_rate (known from a
        # checkpoint's rates too), and whether the density array holds a density to evolve
        # (given by set_arrays) rather than one for the first density pass to sum
        self._evolves_density = False
        self._density_given = False
        self._allocate_particles()
        runtime.register(self)

    def _allocate_particles(self) -> None:
        """The arrays of self.n particles; of the rest, what was made for another count."""
        n, real = self.n, self._ti_real
        self._arrays = {name: self._new_array(name) for name in VECTOR_ARRAYS + SCALAR_ARRAYS + INTEGER_ARRAYS}
        self._scratch = {kind: self._new_array(kind) for kind in ("position", "mass", "id")}
        self._incoming_count = ti.ndarray(ti.i32, n)
        self._incoming_offset = ti.ndarray(ti.i32, n)
        self._incoming_fill = ti.ndarray(ti.i32, n)
        self._balsara = ti.ndarray(real, n)
        self._candidates = ti.ndarray(ti.i32, n)
        self._iterations = ti.ndarray(ti.i32, n)
        self._h_status = ti.ndarray(ti.i32, n)
        self._searched_support = ti.ndarray(real, n)
        self._interactions = ti.ndarray(ti.i32, n)
        self._keys = ti.ndarray(ti.u64, n)
        self._order = ti.ndarray(ti.i32, n)
        self._bounds = ti.ndarray(ti.f64, 6 * block_count(n))  # per block of particles
        self._dt = ti.ndarray(real, block_count(n))
        self._summary_sums = ti.ndarray(ti.f64, (block_count(n), SUMMARY_SUMS))
        self._summary_counts = ti.ndarray(ti.i32, (block_count(n), len(SUMMARY_COUNTS)))
        # the neighbours the density pass finds, for the force pass (open boxes, while it fits);
        # a longer list than n needs serves (each particle's slots start at i * capacity)
        self._lists_fit = n * NEIGHBOUR_LIST_CAPACITY * 4 <= NEIGHBOUR_LIST_BYTES and not self.periodic
        if self._neighbour_list is not None and self._neighbour_list.shape[0] < n * NEIGHBOUR_LIST_CAPACITY:
            self._neighbour_list = None
        self._listed = None  # the kernel gamma of the list, if it is that of the current particles and h
        if self._tree is not None:
            self._tree.resize(n)
        # made when first needed, for this n: the interface density's output and flags,
        # neighbour_min's input and output, kick_particles' and drift_particles' inputs, the
        # sample of positions for the key box, and the device copies that roll a failed step back
        self._corrected_density = self._at_interface = None
        self._limiter_arrays = self._host_inputs = self._sample_order = self._backup = None
        self._remix_state = None  # REMIX's RemixArrays (remix_arrays)
        self._density_evolved = None  # REMIX's density at the half kick (integrate.kick_drift)

    def resize(self, n: int) -> None:
        """Hold n particles from now on, their arrays undefined until set_arrays (then sort).
        The buffers that do not scale with n exactly are kept: the partner pairs and the
        neighbour list while long enough, the grid's hash table, the tree's nodes, the
        material table.  A backend resized every step (an MPI rank's own particles and
        halo) then allocates only its particle arrays, and its pair list grows once."""
        runtime.check_generation(self._generation)
        if n != self.n:
            self.n = n
            self._allocate_particles()

    def save_state(self):
        """Copies of every particle array, kept on the device."""
        if self._backup is None:
            self._backup = {name: self._new_array(name) for name in self._arrays}
        for name, array in self._arrays.items():
            self._backup[name].copy_from(array)
        return {"key_box": self.key_box}

    def restore_state(self, saved) -> None:
        runtime.check_generation(self._generation)
        self._listed = None
        for name, array in self._arrays.items():
            array.copy_from(self._backup[name])
        self.key_box = saved["key_box"]

    def release(self) -> None:
        """Drop every Taichi array (called before Taichi is re-initialised)."""
        for name in list(vars(self)):
            if name not in ("n", "precision", "device", "threads", "real", "_generation", "key_box", "periodic_box"):
                delattr(self, name)

    # -- arrays ------------------------------------------------------------------------
    def _kind(self, name: str) -> str:
        if name in VECTOR_ARRAYS:
            return "position"
        return "id" if name in INTEGER_ARRAYS else "mass"

    def _new_array(self, name: str):
        kind = self._kind(name)
        if kind == "position":
            return ti.Vector.ndarray(3, self._ti_real, self.n)
        return ti.ndarray(ti.i32 if kind == "id" else self._ti_real, self.n)

    def set_arrays(self, **arrays: np.ndarray) -> None:
        runtime.check_generation(self._generation)
        if {"position", "smoothing_length", "neighbour_count"} & set(arrays):
            self._listed = None  # the neighbour list depends on these (the equation of state sets others)
        for name, value in arrays.items():
            if name not in self._arrays:
                raise KeyError(f"unknown particle array {name!r}")
            if name == "acceleration_gravity":
                self._gravity_known = True  # a previous evaluation's (a checkpoint's): the adaptive criterion's scale
            if name == "density":
                self._density_given = True
            if name == "density_rate" and np.any(np.asarray(value) != 0):
                self._evolves_density = True  # a REMIX run's checkpoint
            dtype = np.int32 if self._kind(name) == "id" else self.real
            shape = (self.n, 3) if self._kind(name) == "position" else (self.n,)
            value = np.ascontiguousarray(value, dtype=dtype)
            if value.shape != shape:
                raise ValueError(f"array {name!r} has shape {value.shape}, expected {shape}")
            self._arrays[name].from_numpy(value)

    def set_inactive_arrays(self, **arrays: np.ndarray) -> None:
        """Lists of an active_only density pass stay fresh: they are the active particles'."""
        listed = self._listed if self._listed_active_only else None
        self.set_arrays(**arrays)
        self._listed = listed

    def get_arrays(self, *names: str) -> dict[str, np.ndarray]:
        runtime.check_generation(self._generation)
        return {name: self._arrays[name].to_numpy() for name in names}

    # -- stages ------------------------------------------------------------------------
    def sort(self, key_box=None) -> None:
        runtime.check_generation(self._generation)
        self._listed = None
        a = self._arrays
        if key_box is None:
            bounding_box(a["position"], self._bounds)
            blocks = self._bounds.to_numpy().reshape(-1, 6)
            bounds = np.concatenate([blocks[:, :3].min(axis=0), blocks[:, 3:].max(axis=0)])
            sample = self._position_sample() if needs_sample(bounds[:3], bounds[3:], self.key_box) else None
            key_box = periodic_key_box(bounds[:3], bounds[3:], self.periodic_box, self.key_box, sample)
        self.key_box = key_box
        self._grid.set_box(self.key_box)
        compute_keys(a["position"], self._keys, self._grid.grid_meta)
        keys = self._keys.to_numpy()
        order = np.argsort(keys, kind="stable")
        self._keys.from_numpy(keys[order])
        if np.array_equal(order, np.arange(self.n)):
            return
        self._order.from_numpy(order.astype(np.int32))
        for name in PERSISTENT_ARRAYS:
            kind = self._kind(name)
            gather(self._arrays[name], self._scratch[kind], self._order)
            self._arrays[name], self._scratch[kind] = self._scratch[kind], self._arrays[name]
        if self._density_evolved is not None:  # a sort comes between kick_drift and kick
            gather(self._density_evolved, self._scratch["mass"], self._order)
            self._density_evolved, self._scratch["mass"] = self._scratch["mass"], self._density_evolved

    def _position_sample(self) -> np.ndarray:
        """Positions of every (n / SAMPLE_SIZE)-th particle, for the key box."""
        if self._sample_order is None:
            stride = max(1, self.n // SAMPLE_SIZE)
            indices = np.arange(0, self.n, stride, dtype=np.int32)
            self._sample_order = ti.ndarray(ti.i32, len(indices))
            self._sample_order.from_numpy(indices)
            self._sample = ti.Vector.ndarray(3, self._ti_real, len(indices))
        gather(self._arrays["position"], self._sample, self._sample_order)
        return self._sample.to_numpy()

    def external(self, external: ExternalParams) -> None:
        runtime.check_generation(self._generation)
        a = self._arrays
        integrate.external_forces(
            a["position"],
            a["velocity_predicted"],
            a["acceleration_external"],
            a["potential"],
            external.linear_force,
            external.damping,
            external.slab_gravity,
            external.slab_plane,
            float(self.periodic_box[1]),
        )

    def max_timestep(
        self, *, cfl: float, acceleration_factor: float, hydro: bool, softening: float, kernel_gamma: float = 1.0
    ) -> float:
        runtime.check_generation(self._generation)
        particles = self._particles()
        integrate.max_timestep(hydro, particles, cfl, kernel_gamma, acceleration_factor, softening, self._dt)
        return float(self._dt.to_numpy().min())

    def neighbour_min(self, values: np.ndarray, kernel_gamma: float, only_above: int = -1) -> np.ndarray:
        runtime.check_generation(self._generation)
        if self._grid.table_key is None:
            raise RuntimeError("build_grid() must run before neighbour_min()")
        if self._limiter_arrays is None:
            self._limiter_arrays = (ti.ndarray(ti.i32, self.n), ti.ndarray(ti.i32, self.n))
        given, least = self._limiter_arrays
        given.from_numpy(np.ascontiguousarray(values, dtype=np.int32))
        a = self._arrays
        limiter.neighbour_min(
            a["position"],
            a["smoothing_length"],
            given,
            least,
            self._grid.tables(),
            self._periodic_box,
            kernel_gamma,
            only_above,
        )
        return least.to_numpy()

    def summarise(self, h_lo: float, h_hi: float) -> StateSummary:
        runtime.check_generation(self._generation)
        bounds = finite_range(h_lo, h_hi)
        integrate.summarise(self._particles(), *bounds, self._summary_sums, self._summary_counts)
        return StateSummary.from_rows(self._summary_sums.to_numpy(), self._summary_counts.to_numpy())

    def _particles(self):
        """The integrator's Particles argument pack of the current arrays (a sort swaps them)."""
        if self._evolves_density and self._density_evolved is None:
            self._density_evolved = ti.ndarray(self._ti_real, self.n)
        evolved = self._arrays["density"] if self._density_evolved is None else self._density_evolved
        sources = {**self._arrays, "density_evolved": evolved}
        return packed(integrate.Particles, self, **{name: sources[name] for name in integrate.Particles.members})

    def kick(self, dt: float, evolve_internal_energy: bool, density_floor: float = 0.0) -> None:
        runtime.check_generation(self._generation)
        integrate.kick(evolve_internal_energy, self._evolves_density, self._particles(), dt, density_floor)

    def kick_particles(self, kicked, duration, closing: bool, evolve_internal_energy: bool) -> None:
        runtime.check_generation(self._generation)
        kicked_on_device, duration_on_device = self._per_particle_inputs()
        kicked_on_device.from_numpy(np.ascontiguousarray(kicked, dtype=np.int32))
        duration_on_device.from_numpy(np.ascontiguousarray(duration, dtype=self.real))
        particles = self._particles()
        integrate.kick_particles(evolve_internal_energy, closing, particles, kicked_on_device, duration_on_device)

    def drift_particles(
        self, dt: float, offset, evolve_internal_energy: bool, hydro: bool, predict_smoothing_length: bool
    ) -> None:
        runtime.check_generation(self._generation)
        self._listed = None
        _, offset_on_device = self._per_particle_inputs()
        offset_on_device.from_numpy(np.ascontiguousarray(offset, dtype=self.real))
        integrate.drift_particles(
            evolve_internal_energy,
            hydro,
            predict_smoothing_length,
            self._particles(),
            self._periodic_box,
            dt,
            offset_on_device,
        )

    def _per_particle_inputs(self):
        """A device integer and a real array of n, for the host's per-particle inputs."""
        if self._host_inputs is None:
            self._host_inputs = (ti.ndarray(ti.i32, self.n), ti.ndarray(self._ti_real, self.n))
        return self._host_inputs

    def kick_drift(self, dt, evolve_internal_energy, predict_smoothing_length=False, density_floor=0.0) -> None:
        runtime.check_generation(self._generation)
        self._listed = None
        particles = self._particles()
        integrate.kick_drift(
            evolve_internal_energy,
            predict_smoothing_length,
            self._evolves_density,
            particles,
            self._periodic_box,
            dt,
            density_floor,
        )
