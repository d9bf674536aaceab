"""The Taichi backend: data-parallel kernels on CPU threads (or CUDA).

Arrays are Taichi ndarrays owned by the backend object; each stage is one module here.
"""

from __future__ import annotations

import os
from dataclasses import replace

os.environ.setdefault("ENABLE_TAICHI_HEADER_PRINT", "0")  # the run log names the backend
# Taichi's info lines (in a notebook: "Graphical python shell detected", on stderr) say
# nothing to a user; its warnings and errors still show
os.environ.setdefault("TI_LOG_LEVEL", "warn")

import numpy as np  # noqa: E402
import taichi as ti  # noqa: E402

from ..equation_of_state import COUNTS as EOS_COUNTS
from ..equation_of_state import MaterialTable
from ..interface import (
    INTEGER_ARRAYS,
    PERSISTENT_ARRAYS,
    SCALAR_ARRAYS,
    SOFTENING_SUPPORT,
    SUMMARY_COUNTS,
    SUMMARY_SUMS,
    VECTOR_ARRAYS,
    Backend,
    ExternalParams,
    GravityParams,
    HydroParams,
    StageStats,
    StateSummary,
    density_stats,
    finite_range,
)
from ..keys import SAMPLE_SIZE, needs_sample, periodic_key_box
from . import density as density_kernels
from . import eos as eos_kernels
from . import forces as force_kernels
from . import gravity as gravity_kernels
from . import integrate, limiter, partners, runtime
from . import remix as remix_kernels
from .blocks import block_count
from .fmm import FastMultipole
from .gravity import GravityOutput
from .grid import NeighbourGrid, bounding_box, compute_keys, gather
from .remix import RemixArrays
from .sph import SPHArrays
from .tree import Octree
from .types import packed

# The density pass lists each particle's neighbours (up to NEIGHBOUR_LIST_CAPACITY: about
# 56 in the impact scene) so that the force pass need not search the grid again, while the
# list takes at most NEIGHBOUR_LIST_BYTES (64 per particle: up to 4.2e6 particles).
NEIGHBOUR_LIST_CAPACITY = 64
# With active_only, the force pass skips the particles whose support holds no cell of a grid
# over the active ones with an active particle: at most ACTIVE_CELLS cells a side (1.1 MB,
# built on the host), fewer for fewer particles (active_cells_per_axis): below about 1e6
# particles a finer table costs more to build than its filter saves (RESULTS.md).
ACTIVE_CELLS = 64


def active_cells_per_axis(n: int) -> int:
    """Cells a side of the active-particle filter for n particles: 3/4 of n^(1/3), 8 to 64."""
    return min(ACTIVE_CELLS, max(8, int(0.75 * n ** (1.0 / 3.0))))


NEIGHBOUR_LIST_BYTES = 1 << 30


class TaichiBackend(Backend):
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

    def _kernel_constants(self, hydro: HydroParams):
        kernel = hydro.kernel
        return kernel, kernel.id, (kernel.gamma, kernel.normalisation, kernel.gaussian_alpha**2)

    def _sph_arrays(self):
        """The SPHArrays argument pack of the current arrays (a sort swaps them)."""
        work = {
            "candidate_count": self._candidates,
            "iterations": self._iterations,
            "h_status": self._h_status,
            "searched_support": self._searched_support,
            "balsara": self._balsara,
            "incoming_count": self._incoming_count,
            "incoming_offset": self._incoming_offset,
            "incoming": self._incoming,
            "partner_pairs": self._partner_pairs,
            "pair_total": self._pair_total,
            "neighbour_list": self._candidates if self._neighbour_list is None else self._neighbour_list,
        }
        sources = {**self._arrays, **work}
        return packed(SPHArrays, self, **{name: sources[name] for name in SPHArrays.members})

    def build_grid(self, hydro: HydroParams) -> StageStats:
        runtime.check_generation(self._generation)
        gamma = hydro.kernel.gamma
        h = self._arrays["smoothing_length"].to_numpy()
        h_lo = max(float(h.min()), hydro.h_min)
        h_hi = min(float(h.max()), hydro.h_max)
        self.check_support(gamma * h_hi)
        self._grid.build(
            self._keys, self._arrays["position"], self.key_box, gamma * h_lo, gamma * h_hi, hydro.cells_per_support
        )
        return StageStats({"grid_levels": self._grid.level_range, "cells_per_level": self._grid.cells_per_level})

    def density(self, hydro: HydroParams, active_only: bool = False) -> StageStats:
        """With active_only, only the active particles are solved (their neighbour lists
        alone are fresh, so the force pass searches the grid)."""
        runtime.check_generation(self._generation)
        if self._grid.table_key is None:
            raise RuntimeError("build_grid() must run before density()")
        a = self._arrays
        _, kind, constants = self._kernel_constants(hydro)
        if self._neighbour_list is None and self._lists_fit:
            self._neighbour_list = ti.ndarray(ti.i32, self.n * NEIGHBOUR_LIST_CAPACITY)
        store = self._neighbour_list is not None
        remix = hydro.scheme == "remix"
        density_kernels.solve_density(
            kind,
            hydro.adaptive,
            store,
            active_only,
            remix and (self._evolves_density or self._density_given),
            self._sph_arrays(),
            self._grid.tables(),
            self._periodic_box,
            NEIGHBOUR_LIST_CAPACITY,
            *constants,
            hydro.eta,
            hydro.h_min,
            hydro.h_max,
            hydro.h_tolerance,
            hydro.h_max_iterations,
        )
        self._listed = constants[0] if store else None
        self._listed_active_only = active_only
        if self.periodic:
            self.check_support(constants[0] * float(a["smoothing_length"].to_numpy().max()))
        if remix:
            self._evolves_density = True
            grid = (self._grid.tables(), self._periodic_box, NEIGHBOUR_LIST_CAPACITY, *constants)
            state = self._remix_arrays()
            self._partner_lists(lambda: remix_kernels.normalising_sums(kind, store, self._sph_arrays(), state, *grid))
            sums_type = remix_kernels.moment_sums(self._ti_real)
            remix_kernels.kernel_state(kind, store, sums_type, self._sph_arrays(), state, *grid, hydro.h_max)
        stats = density_stats(
            a["neighbour_count"].to_numpy(),
            self._candidates.to_numpy(),
            self._iterations.to_numpy(),
            self._h_status.to_numpy(),
        )
        if hydro.interface_density:
            stats.values["interface_particles"] = self._interface_density(hydro, kind, constants)
        return stats

    def _remix_arrays(self):
        """The RemixArrays pack (made on first use); a pack of one-element arrays, which no
        kernel reads, for the standard scheme."""
        if self._remix_state is None:
            self._remix_state = self._new_remix_arrays(self.n)
        return packed(RemixArrays, self, **self._remix_state)

    def _new_remix_arrays(self, n: int) -> dict:
        real = self._ti_real
        arrays = {
            "scalars": ti.ndarray(real, (n, len(remix_kernels.SCALARS))),
            "vectors": ti.Vector.ndarray(3, real, (n, len(remix_kernels.VECTORS))),
            "matrices": ti.Matrix.ndarray(3, 3, real, (n, len(remix_kernels.MATRICES))),
            "density_rate": self._arrays["density_rate"],
        }
        assert arrays.keys() == RemixArrays.members.keys()
        return arrays

    def _no_remix_arrays(self):
        if self._remix_state is not None:
            return self._remix_arrays()
        if getattr(self, "_remix_placeholder", None) is None:
            self._remix_placeholder = self._new_remix_arrays(1)
        return packed(RemixArrays, self, **self._remix_placeholder)

    def density_search_support(self) -> np.ndarray:
        """The largest support radius each particle's smoothing-length solve searched in the
        last density pass (its iterates' gamma h)."""
        runtime.check_generation(self._generation)
        return self._searched_support.to_numpy()

    def _interface_density(self, hydro: HydroParams, kind, constants) -> int:
        """Replace the density of every particle with neighbours of another material by its
        interface density; return how many there are."""
        for iteration in range(hydro.interface_iterations):
            self._interface_iteration(kind, constants, iteration == 0)
        return int(self._at_interface.to_numpy().sum())

    def _interface_iteration(self, kind, constants, first: bool) -> None:
        if self._corrected_density is None:
            self._corrected_density = ti.ndarray(self._ti_real, self.n)
            self._at_interface = ti.ndarray(ti.i32, self.n)
        density_kernels.interface_density(
            kind,
            first,
            self._sph_arrays(),
            self._grid.tables(),
            self._periodic_box,
            *constants,
            self._corrected_density,
            self._at_interface,
        )
        self._arrays["density"].copy_from(self._corrected_density)

    def interface_density_iteration(self, hydro: HydroParams, first: bool) -> np.ndarray:
        """One iteration of the interface density on the current densities (the first
        finds the particles at an interface); each particle's flag: at an interface."""
        runtime.check_generation(self._generation)
        _, kind, constants = self._kernel_constants(hydro)
        self._interface_iteration(kind, constants, first)
        return self._at_interface.to_numpy()

    def set_materials(self, table: MaterialTable) -> None:
        runtime.check_generation(self._generation)
        arrays = {
            "rows": (table.rows(), ti.i32),
            "kinds": (table.kinds.astype(np.int32), ti.i32),
            "parameters": (table.parameters.astype(self.real), self._ti_real),
            "layout": (table.layout.astype(np.int32), ti.i32),
            "values": (table.values.astype(self.real) if table.values.size else np.zeros(1, self.real), self._ti_real),
        }
        self._materials = {}
        for name, (values, dtype) in arrays.items():
            self._materials[name] = ti.ndarray(dtype, values.shape)
            self._materials[name].from_numpy(np.ascontiguousarray(values))

    def equation_of_state(self, density_floor: float = 0.0) -> StageStats:
        runtime.check_generation(self._generation)
        if self._materials is None:
            raise RuntimeError("set_materials() must run before equation_of_state()")
        self._eos_counts.fill(0)
        particles = packed(
            eos_kernels.EOSParticles, self, **{name: self._arrays[name] for name in eos_kernels.EOSParticles.members}
        )
        table = packed(eos_kernels.Materials, self, **self._materials)
        eos_kernels.equation_of_state(particles, table, density_floor, self._eos_counts)
        return StageStats(dict(zip(EOS_COUNTS, (int(c) for c in self._eos_counts.to_numpy()))))

    def update_switches(self, hydro: HydroParams, dt: float) -> None:
        runtime.check_generation(self._generation)
        force_kernels.update_switches(
            hydro.viscosity_switch,
            hydro.conduction,
            self._sph_arrays(),
            dt,
            hydro.kernel.gamma,
            hydro.viscosity_alpha_max,
            hydro.viscosity_alpha_min,
            hydro.viscosity_decay,
            hydro.conduction_alpha_max,
            hydro.conduction_alpha_min,
            hydro.conduction_beta,
        )

    def sph_forces(self, hydro: HydroParams, active_only: bool = False) -> StageStats:
        """With active_only, only the active particles get forces; the others search only
        for the partner pairs the active ones need from their side."""
        runtime.check_generation(self._generation)
        a = self._arrays
        _, kind, constants = self._kernel_constants(hydro)
        remix = hydro.scheme == "remix"
        if remix:
            remix_state = self._remix_arrays()
            remix_kernels.remix_balsara(self._sph_arrays(), remix_state)
        else:
            remix_state = self._no_remix_arrays()
            force_kernels.balsara_factor(
                hydro.balsara,
                a["velocity_divergence"],
                a["velocity_curl"],
                a["sound_speed"],
                a["smoothing_length"],
                self._balsara,
            )
        parameters = (*constants, hydro.viscosity_alpha, hydro.viscosity_beta, 1.0 / hydro.eta)
        # the lists of an active_only density pass are fresh for the same active particles
        use_list = self._listed == constants[0] and (active_only or not self._listed_active_only)
        active_cells = self._active_cells(active_only)
        total = self._partner_lists(
            lambda: force_kernels.sph_forces(
                kind,
                use_list,
                hydro.viscosity_switch,
                hydro.conduction,
                remix,
                active_only,
                self._sph_arrays(),
                remix_state,
                self._grid.tables(),
                self._periodic_box,
                NEIGHBOUR_LIST_CAPACITY,
                *active_cells,
                *parameters,
            )
        )
        force_kernels.partner_forces(
            kind,
            hydro.viscosity_switch,
            hydro.conduction,
            remix,
            active_only,
            self._sph_arrays(),
            remix_state,
            self._periodic_box,
            *parameters,
        )
        return StageStats(
            {
                "candidates_mean": float(self._candidates.to_numpy().mean()),
                "listed_partners_mean": total / self.n,
            }
        )

    def _partner_lists(self, search) -> int:
        """Run search, a pass that appends partner pairs (kernels/taichi/partners.py), once,
        or again with a longer pair list while its pairs did not fit; then sort them into
        one list per particle.  Returns the number of pairs."""
        while True:
            self._incoming_count.fill(0)
            self._pair_total.fill(0)
            search()
            total = int(self._pair_total.to_numpy()[0])
            if total <= self._partner_pairs.shape[0]:
                break
            self._partner_pairs = ti.Vector.ndarray(2, ti.i32, int(total * 1.25) + 1)
        partners.exclusive_scan(self._incoming_count, self._incoming_offset, self._pair_total)
        if total > self._incoming.shape[0]:
            self._incoming = ti.ndarray(ti.i32, int(total * 1.25) + 1)
        self._incoming_fill.fill(0)
        partners.list_partners(
            self._partner_pairs,
            self._pair_total,
            self._incoming_count,
            self._incoming_offset,
            self._incoming_fill,
            self._incoming,
        )
        return total

    def _active_cells(self, active_only: bool) -> tuple:
        """sph_forces' filter of the particles that are not active (forces.active_in_cube):
        the summed-area table of the active particles on a grid of ACTIVE_CELLS^3 over
        their bounding box, its origin and cell size.  Without active_only, or with a
        periodic axis (a partner may lie across the box's faces), one cell that every
        particle reaches."""
        everywhere = (self._one_cell, np.zeros(3), np.inf)
        if not active_only or self.periodic:
            return everywhere
        arrays = self.get_arrays("position", "active")
        active = arrays["position"][arrays["active"] != 0].astype(np.float64)
        if len(active) == 0:
            return everywhere
        origin = active.min(axis=0)
        extent = float((active.max(axis=0) - origin).max())
        floor = 1e-6 * (1.0 + float(np.abs(origin).max()))  # cells of some size, when the active ones coincide
        cells = active_cells_per_axis(self.n)
        size = max(extent / cells, floor) * (1 + 1e-6)
        cell = np.minimum(((active - origin) / size).astype(np.int64), cells - 1)
        side = cells + 1  # a zero plane below each axis, for the table's differences
        flat = ((cell[:, 0] + 1) * side + cell[:, 1] + 1) * side + cell[:, 2] + 1
        counts = np.bincount(flat, minlength=side**3).reshape(side, side, side)
        if self._active_table is None or self._active_table.shape != (side, side, side):
            self._active_table = ti.ndarray(ti.i32, (side, side, side))
        self._active_table.from_numpy(counts.cumsum(0).cumsum(1).cumsum(2).astype(np.int32))
        return self._active_table, origin, size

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

    def external(self, external: ExternalParams) -> None:
        runtime.check_generation(self._generation)
        a = self._arrays
        integrate.external_forces(
            a["position"], a["velocity_predicted"], a["acceleration_external"], external.linear_force, external.damping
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
