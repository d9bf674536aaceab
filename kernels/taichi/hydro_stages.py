"""The Taichi backend's SPH stages: the neighbour grid, the density pass (with REMIX's gradient passes
and the interface density), the equation of state, the switches and the force pass.

A part of TaichiBackend (kernels/taichi/__init__.py), which owns the particle arrays
(``_arrays``), the grid (``_grid``) and the work arrays these methods use; they are kept here,
apart from the arrays and the integration, so that the hydro stages read in one sitting.
"""

from __future__ import annotations

import numpy as np
import taichi as ti

from ..equation_of_state import COUNTS as EOS_COUNTS
from ..equation_of_state import MaterialTable
from ..interface import StageStats, density_stats
from ..params import HydroParams
from . import density as density_kernels
from . import eos as eos_kernels
from . import forces as force_kernels
from . import partners, runtime
from . import remix as remix_kernels
from .remix import RemixArrays
from .sph import SPHArrays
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


class HydroStages:
    """build_grid, density, equation_of_state, update_switches and sph_forces of TaichiBackend."""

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
