"""The Warp backend: the same stages as the Taichi backend, written independently in NVIDIA
Warp, to cross-check it (on CPU Warp runs kernels on one thread) and as a CUDA path.

It builds the same key box, Morton order, grid tables and octree as the Taichi backend
from the same positions, so the two agree to rounding, gravity included.
"""

from __future__ import annotations

import numpy as np
import warp as wp

from ..arrays import ALL_ARRAYS, INTEGER_ARRAYS, PERSISTENT_ARRAYS, VECTOR_ARRAYS
from ..equation_of_state import COUNTS as EOS_COUNTS
from ..equation_of_state import MaterialTable
from ..groups import MULTIPOLE_COMPONENTS, group_nodes
from ..interface import Backend, StageStats, density_stats
from ..keys import SAMPLE_SIZE, needs_sample, periodic_key_box
from ..params import ExternalParams, GravityParams, HydroParams
from ..summary import SUMMARY_COUNTS, SUMMARY_SUMS, StateSummary, finite_range
from . import density as density_kernels
from . import eos as eos_kernels
from . import forces as force_kernels
from . import gravity as gravity_kernels
from . import grid, integrate, tree
from . import remix as remix_kernels
from .bundle import bundle
from .sph import pass_structs

wp.config.log_level = wp.LOG_WARNING  # no line per module load
wp.config.enable_backward = False  # no adjoint kernels: half the compile time
wp.init()


def available_devices() -> list[str]:
    return ["cpu"] + (["cuda"] if wp.get_cuda_device_count() > 0 else [])


class WarpBackend(Backend):
    name = "warp"
    hydro_schemes = frozenset({"standard", "remix"})

    def __init__(self, n: int, *, precision: str = "f64", device: str = "cpu", threads: int = 0, periodic_box=None):
        super().__init__(n, precision=precision, device=device, threads=threads, periodic_box=periodic_box)
        if device not in available_devices():
            raise RuntimeError(
                f"device {device!r} is not available to the warp backend here; available: {', '.join(available_devices())}"
            )
        self._device = "cuda:0" if device == "cuda" else "cpu"
        self._wp_real = wp.float32 if precision == "f32" else wp.float64
        self._vec = wp.types.vector(3, self._wp_real)
        self._arrays = {name: self._zeros(self._kind(name)) for name in ALL_ARRAYS}
        self._scratch = {kind: self._zeros(kind) for kind in ("vector", "real", "int")}
        self._candidates, self._iterations, self._h_status, self._interactions = (self._zeros("int") for _ in range(4))
        self._balsara = self._zeros("real")
        self._corrected_density = None  # the interface density pass's work arrays, made when first needed
        self._incoming_count, self._incoming_offset, self._incoming_fill = (self._zeros("int") for _ in range(3))
        self._incoming = wp.zeros(1, dtype=int, device=self._device)
        self._partners_counted = False  # whether incoming_count holds the current particles' partners
        self._partners_listed = None  # the pair count of partner lists that hold for the current particles
        self._small = {name: wp.zeros(1, dtype=int, device=self._device) for name in ("total", "dropped")}
        self._keys = wp.zeros(2 * n, dtype=wp.uint64, device=self._device)  # radix sort needs 2n
        self._order = wp.zeros(2 * n, dtype=int, device=self._device)
        self._grid = grid.NeighbourGrid(self._wp_real, self._device)
        self._tree = None  # tree.Octree, built when gravity uses the tree
        self._backup = None  # device copies for rolling a failed step back
        self._periodic_box = self._vec(*self.periodic_box)
        self._materials = None  # the material table's device arrays (set_materials)
        self._eos_counts = wp.zeros(len(EOS_COUNTS), dtype=int, device=self._device)
        # hydro.scheme = "remix" (as the Taichi backend's): its state's arrays, made when first
        # needed; whether the kicks integrate density_rate; whether the density array holds a
        # density to evolve (given by set_arrays) rather than one for the first pass to sum
        self._remix = None
        self._density_evolved = None
        self._evolves_density = False
        self._density_given = False

    # -- arrays ------------------------------------------------------------------------
    def _kind(self, name: str) -> str:
        if name in VECTOR_ARRAYS:
            return "vector"
        return "int" if name in INTEGER_ARRAYS else "real"

    def _zeros(self, kind: str, size: int | None = None):
        dtype = {"vector": self._vec, "real": self._wp_real, "int": int}[kind]
        return wp.zeros(self.n if size is None else size, dtype=dtype, device=self._device)

    def set_arrays(self, **arrays: np.ndarray) -> None:
        if {"position", "smoothing_length"} & set(arrays):
            self._partners_counted = False  # the density pass's partner counts no longer hold
            self._partners_listed = None
        for name, value in arrays.items():
            if name not in self._arrays:
                raise KeyError(f"unknown particle array {name!r}")
            kind = self._kind(name)
            dtype = np.int32 if kind == "int" else self.real
            shape = (self.n, 3) if kind == "vector" else (self.n,)
            value = np.ascontiguousarray(value, dtype=dtype)
            if value.shape != shape:
                raise ValueError(f"array {name!r} has shape {value.shape}, expected {shape}")
            wp.copy(self._arrays[name], wp.array(value, dtype=self._arrays[name].dtype, device=self._device))
            if name == "density":
                self._density_given = True
            if name == "density_rate" and np.any(value != 0):
                self._evolves_density = True  # a REMIX run's checkpoint

    def get_arrays(self, *names: str) -> dict[str, np.ndarray]:
        return {name: self._arrays[name].numpy().copy() for name in names}

    def save_state(self):
        """Copies of every particle array, kept on the device."""
        if self._backup is None:
            self._backup = {name: wp.empty_like(array) for name, array in self._arrays.items()}
        for name, array in self._arrays.items():
            wp.copy(self._backup[name], array)
        return {"key_box": self.key_box}

    def restore_state(self, saved) -> None:
        self._partners_counted = False
        self._partners_listed = None
        for name, array in self._arrays.items():
            wp.copy(array, self._backup[name])
        self.key_box = saved["key_box"]

    def _launch(self, kernel, dim: int, *inputs) -> None:
        if dim > 0:
            wp.launch(kernel, dim=dim, inputs=list(inputs), device=self._device)

    # -- stages ------------------------------------------------------------------------
    def sort(self, key_box=None) -> None:
        self._partners_counted = False
        self._partners_listed = None
        a = self._arrays
        position_kernels = grid.kernels(self._wp_real)
        if key_box is None:
            bounds = wp.array(np.array([np.inf] * 3 + [-np.inf] * 3), dtype=wp.float64, device=self._device)
            self._launch(position_kernels.bounding_box, self.n, a["position"], bounds)
            b = bounds.numpy()
            sample = None
            if needs_sample(b[:3], b[3:], self.key_box):
                stride = max(1, self.n // SAMPLE_SIZE)
                sample = a["position"].numpy()[::stride].copy()
            key_box = periodic_key_box(b[:3], b[3:], self.periodic_box, self.key_box, sample)
        self.key_box = key_box
        self._origin = wp.vec3d(*self.key_box.origin)
        self._scale = wp.float64(self.key_box.scale)
        self._launch(position_kernels.compute_keys, self.n, a["position"], self._keys, self._origin, self._scale)
        wp.copy(self._order, wp.array(np.arange(self.n, dtype=np.int32), dtype=int, device=self._device))
        wp.utils.radix_sort_pairs(self._keys, self._order, self.n)  # stable, as numpy's argsort
        for name in PERSISTENT_ARRAYS:
            kind = self._kind(name)
            self._launch(
                grid.gather_kernel(self._arrays[name].dtype),
                self.n,
                self._arrays[name],
                self._scratch[kind],
                self._order,
            )
            self._arrays[name], self._scratch[kind] = self._scratch[kind], self._arrays[name]
        if self._density_evolved is not None:  # a sort comes between kick_drift and kick
            gather = grid.gather_kernel(self._density_evolved.dtype)
            self._launch(gather, self.n, self._density_evolved, self._scratch["real"], self._order)
            self._density_evolved, self._scratch["real"] = self._scratch["real"], self._density_evolved

    def _sph_sources(self, hydro: HydroParams) -> dict:
        """Everything an SPH pass's context may name: the particle arrays, the work arrays
        and the settings, with the smoothing kernel's constants."""
        kernel = hydro.kernel
        return {
            **self._arrays,
            "candidate_count": self._candidates,
            "iterations": self._iterations,
            "h_status": self._h_status,
            "balsara": self._balsara,
            "incoming_count": self._incoming_count,
            "incoming_offset": self._incoming_offset,
            "incoming_fill": self._incoming_fill,
            "incoming": self._incoming,
            "periodic_box": self._periodic_box,
            "gamma": kernel.gamma,
            "norm": kernel.normalisation,
            "alpha2": kernel.gaussian_alpha**2,
            **{name: getattr(hydro, name) for name in ("eta", "h_min", "h_max", "h_tolerance", "h_max_iterations")},
            **{name: getattr(hydro, name) for name in ("viscosity_alpha", "viscosity_beta")},
            **(self._remix or {}),
            "eta_crit": 1.0 / hydro.eta,
        }

    def _remix_arrays(self) -> dict:
        """REMIX's state (kernels/warp/remix.py), one array each, made on first use."""
        if self._remix is None:
            mat = wp.types.matrix(shape=(3, 3), dtype=self._wp_real)
            self._remix = {name: self._zeros("real") for name in remix_kernels.SCALARS}
            self._remix |= {name: self._zeros("vector") for name in remix_kernels.VECTORS}
            self._remix |= {name: wp.zeros(self.n, dtype=mat, device=self._device) for name in remix_kernels.MATRICES}
            self._remix |= {name: self._zeros("int") for name in remix_kernels.FLAGS}
        return self._remix

    def _grid_tables(self):
        return self._grid.tables(self._arrays["position"], self._periodic_box)

    def build_grid(self, hydro: HydroParams) -> StageStats:
        gamma = hydro.kernel.gamma
        h = self._arrays["smoothing_length"].numpy()
        support_lo = gamma * max(float(h.min()), hydro.h_min)
        support_hi = gamma * min(float(h.max()), hydro.h_max)
        self.check_support(support_hi)
        levels, cells = self._grid.build(
            self._keys[: self.n], self.key_box, support_lo, support_hi, hydro.cells_per_support
        )
        return StageStats({"grid_levels": levels, "cells_per_level": cells})

    def density(self, hydro: HydroParams) -> StageStats:
        if not self._grid.built:
            raise RuntimeError("build_grid() must run before density()")
        kernel = hydro.kernel
        remix = hydro.scheme == "remix"
        keep_density = remix and (self._evolves_density or self._density_given)
        passes = density_kernels.kernels(self._wp_real, kernel.id, hydro.adaptive, keep_density)
        if remix:
            self._remix_arrays()
        sources = self._sph_sources(hydro)
        structs = pass_structs(self._wp_real)
        tables = self._grid_tables()
        self._launch(passes.solve_density, self.n, bundle(structs.DensityContext, sources), tables)
        self._incoming_count.zero_()
        self._partners_listed = None
        self._launch(passes.velocity_gradients, self.n, bundle(structs.GradientContext, sources), tables)
        self._partners_counted = True
        if remix:
            self._evolves_density = True
            remix_passes = remix_kernels.kernels(self._wp_real, kernel.id)
            structs = remix_kernels.remix_structs(self._wp_real)
            self._launch(remix_passes.normalising_sums, self.n, bundle(structs.RemixContext, sources), tables)
            forces = force_kernels.kernels(self._wp_real, kernel.id, hydro.balsara, False, False, True)
            self._partner_lists(hydro, forces)  # the moments take every j within either support
            context = bundle(structs.RemixContext, self._sph_sources(hydro))  # (the lists may have grown)
            self._launch(remix_passes.kernel_state, self.n, context, tables)
        a = self._arrays
        if self.periodic:
            self.check_support(kernel.gamma * float(a["smoothing_length"].numpy().max()))
        stats = density_stats(
            a["neighbour_count"].numpy(), self._candidates.numpy(), self._iterations.numpy(), self._h_status.numpy()
        )
        if hydro.interface_density:
            if self._corrected_density is None:
                self._corrected_density = self._zeros("real")
                self._at_interface = self._zeros("int")
            corrected, at_interface = self._corrected_density, self._at_interface
            for iteration in range(hydro.interface_iterations):
                work = {"corrected_density": corrected, "at_interface": at_interface, "first": int(iteration == 0)}
                self._launch(
                    passes.interface_density, self.n, bundle(structs.InterfaceContext, {**sources, **work}), tables
                )
                wp.copy(a["density"], corrected)
            stats.values["interface_particles"] = int(at_interface.numpy().sum())
        return stats

    def set_materials(self, table: MaterialTable) -> None:
        values = table.values if table.values.size else np.zeros(1)
        self._materials = eos_kernels.eos_structs(self._wp_real)[1]()
        self._materials.rows = wp.array(table.rows(), dtype=int, device=self._device)
        self._materials.kinds = wp.array(table.kinds.astype(np.int32), dtype=int, device=self._device)
        parameters = table.parameters.astype(self.real)
        self._materials.parameters = wp.array2d(parameters, dtype=self._wp_real, device=self._device)
        self._materials.layout = wp.array2d(table.layout.astype(np.int32), dtype=int, device=self._device)
        self._materials.values = wp.array(values.astype(self.real), dtype=self._wp_real, device=self._device)

    def equation_of_state(self, density_floor: float = 0.0) -> StageStats:
        if self._materials is None:
            raise RuntimeError("set_materials() must run before equation_of_state()")
        self._eos_counts.zero_()
        particles = bundle(eos_kernels.eos_structs(self._wp_real)[0], self._arrays)
        floor = self._wp_real(density_floor)
        self._launch(eos_kernels.kernel(self._wp_real), self.n, particles, self._materials, floor, self._eos_counts)
        return StageStats(dict(zip(EOS_COUNTS, (int(c) for c in self._eos_counts.numpy()))))

    def sph_forces(self, hydro: HydroParams) -> StageStats:
        a = self._arrays
        kernel = hydro.kernel
        remix = hydro.scheme == "remix"
        passes = force_kernels.kernels(
            self._wp_real, kernel.id, hydro.balsara, hydro.viscosity_switch, hydro.conduction, remix
        )
        if remix:
            remix_passes = remix_kernels.kernels(self._wp_real, kernel.id)
            context = bundle(remix_kernels.remix_structs(self._wp_real).RemixContext, self._sph_sources(hydro))
            self._launch(remix_passes.balsara, self.n, context)
        else:
            self._launch(
                passes.balsara_factor,
                self.n,
                a["velocity_divergence"],
                a["velocity_curl"],
                a["sound_speed"],
                a["smoothing_length"],
                self._balsara,
            )
        total = self._partner_lists(hydro, passes)
        sources = self._sph_sources(hydro)
        structs = pass_structs(self._wp_real)
        tables = self._grid_tables()
        force_context = remix_kernels.remix_structs(self._wp_real).ForceContext if remix else structs.ForceContext
        self._launch(passes.sph_forces, self.n, bundle(force_context, sources), tables)
        return StageStats(
            {
                "candidates_mean": float(self._candidates.numpy().mean()),
                "listed_partners_mean": total / self.n,
                "boundary_pairs_dropped": int(self._small["dropped"].numpy()[0]),
            }
        )

    def _partner_lists(self, hydro: HydroParams, passes) -> int:
        """Each particle's list of the neighbours whose support alone holds it (counted by the
        density pass, or again here), in increasing index; passes: the force kernels.
        Returns the number of pairs.  Lists made for the current particles (by REMIX's
        gradient pass, before the force pass) are kept."""
        if self._partners_listed is not None:
            return self._partners_listed
        kernel = hydro.kernel
        if not self._partners_counted:
            self._incoming_count.zero_()
            counting = density_kernels.kernels(self._wp_real, kernel.id, hydro.adaptive).count_incoming
            sources = self._sph_sources(hydro)
            self._launch(
                counting, self.n, bundle(pass_structs(self._wp_real).GradientContext, sources), self._grid_tables()
            )
            self._partners_counted = True
        self._launch(force_kernels.exclusive_scan, 1, self._incoming_count, self._incoming_offset, self._small["total"])
        total = int(self._small["total"].numpy()[0])
        if total > self._incoming.shape[0]:
            self._incoming = wp.zeros(int(total * 1.25) + 1, dtype=int, device=self._device)
        self._incoming_fill.zero_()
        self._small["dropped"].zero_()
        sources = self._sph_sources(hydro)
        tables = self._grid_tables()
        self._launch(
            passes.collect_incoming, self.n, bundle(pass_structs(self._wp_real).PartnerContext, sources), tables
        )
        self._launch(
            force_kernels.sort_partner_lists,
            self.n,
            self._incoming_count,
            self._incoming_offset,
            self._incoming_fill,
            self._incoming,
            self._small["dropped"],
        )
        self._partners_listed = total
        return total

    def build_tree(self, gravity: GravityParams) -> StageStats:
        if gravity.method == "direct":
            return StageStats({})
        if self._tree is None:
            self._tree = tree.Octree(self._wp_real, self._device, self.n // 2 + 64)  # about N / 4 nodes, grown
        a = self._arrays
        keys = self._keys[: self.n]
        self._tree.build(
            keys, a["position"], a["mass"], self._origin, self._scale, gravity.leaf_size, gravity.offset_guard
        )
        return StageStats({"tree_nodes": self._tree.node_count, "tree_levels": len(self._tree.levels)})

    def gravity(self, gravity: GravityParams) -> StageStats:
        a = self._arrays
        real = self._wp_real
        walk = gravity_kernels.kernels(real, gravity.quadrupole)
        if gravity.method == "direct":
            self._launch(
                walk.direct_gravity,
                self.n,
                a["position"],
                a["mass"],
                a["acceleration_gravity"],
                a["potential"],
                real(gravity.constant),
                real(gravity.softening),
            )
            return StageStats({"interactions_mean": float(self.n - 1)})
        if self._tree is None or not self._tree.levels:
            raise RuntimeError("build_tree() must run before gravity()")
        nodes = self._tree.nodes
        m = self._tree.node_count
        group_node = group_nodes(
            *(nodes[k].numpy()[:m] for k in ("start", "count", "parent_count", "child_count")), gravity.group_size
        )
        device = self._device
        structs = gravity_kernels.walk_structs(real)
        octree = self._tree.struct(a["position"], a["mass"])
        settings = structs.WalkSettings()
        settings.box_size, settings.theta = self.key_box.size, gravity.theta
        settings.softening, settings.constant = gravity.softening, gravity.constant
        groups = structs.Groups()
        groups.group_node = wp.array(group_node, dtype=int, device=device)
        lengths = ("node_lengths", "softened_lengths", "particle_lengths", "leaf_lengths")
        for name in lengths:
            setattr(groups, name, wp.zeros(len(group_node), dtype=int, device=device))
        self._launch(walk.count_lists, len(group_node), groups, self._interaction_lists(1, 1, 1), octree, settings)
        offsets_host = [gravity_kernels.list_offsets(getattr(groups, lengths[k]).numpy()) for k in (0, 2, 3)]
        for name, offsets in zip(("node_offsets", "particle_offsets", "leaf_offsets"), offsets_host):
            setattr(groups, name, wp.array(offsets, dtype=wp.int64, device=device))
        output = bundle(structs.GravityOutput, {**a, "interactions": self._interactions})
        for first_group, end_group in gravity_kernels.batches(*offsets_host):
            n_nodes, n_sources, n_leaves = (max(int(o[end_group] - o[first_group]), 1) for o in offsets_host)
            lists = self._interaction_lists(n_nodes, n_sources, n_leaves)
            subgroup_lists = structs.SubgroupLists()
            subgroup_lists.leaf_multipoles = wp.empty((MULTIPOLE_COMPONENTS, n_leaves), dtype=real, device=device)
            subgroup_lists.kept_lists = wp.empty((4, n_sources), dtype=real, device=device)
            subgroup_lists.kept_index = wp.empty(n_sources, dtype=int, device=device)
            count = end_group - first_group
            self._launch(walk.fill_lists, count, groups, first_group, lists, octree, settings)
            self._launch(
                walk.evaluate_lists,
                count,
                gravity.subgroup_size,
                groups,
                first_group,
                lists,
                subgroup_lists,
                octree,
                settings,
                output,
            )
        return StageStats({"interactions_mean": float(self._interactions.numpy().mean())})

    def _interaction_lists(self, n_nodes: int, n_sources: int, n_leaves: int):
        """Uninitialised interaction lists for a batch of groups with these totals."""
        real, device = self._wp_real, self._device
        lists = gravity_kernels.walk_structs(real).InteractionLists()
        lists.node_lists = wp.empty((MULTIPOLE_COMPONENTS, n_nodes), dtype=real, device=device)
        lists.source_lists = wp.empty((4, n_sources), dtype=real, device=device)
        lists.source_index = wp.empty(n_sources, dtype=int, device=device)
        lists.leaf_lists = wp.empty((2, n_leaves), dtype=int, device=device)
        return lists

    def external(self, external: ExternalParams) -> None:
        a = self._arrays
        real = self._wp_real
        kernel = integrate.external_kernel(real)
        self._launch(
            kernel,
            self.n,
            a["position"],
            a["velocity_predicted"],
            a["acceleration_external"],
            a["potential"],
            real(external.linear_force),
            real(external.damping),
            real(external.slab_gravity),
            real(external.slab_plane),
            real(self.periodic_box[1]),
        )

    def _particles(self):
        """The integrator's struct of the particle arrays (after a sort, new arrays)."""
        if self._evolves_density and self._density_evolved is None:
            self._density_evolved = self._zeros("real")
        evolved = self._arrays["density"] if self._density_evolved is None else self._density_evolved
        sources = {**self._arrays, "periodic_box": self._periodic_box, "density_evolved": evolved}
        return bundle(integrate.particles_struct(self._wp_real), sources)

    def max_timestep(self, *, cfl, acceleration_factor, hydro, softening, kernel_gamma=1.0) -> float:
        real = self._wp_real
        kernel = integrate.timestep_kernel(real, hydro)
        result = wp.array(np.array([np.inf], dtype=self.real), dtype=real, device=self._device)
        settings = (real(cfl), real(kernel_gamma), real(acceleration_factor), real(softening))
        self._launch(kernel, self.n, self._particles(), *settings, result)
        return float(result.numpy()[0])

    def summarise(self, h_lo: float, h_hi: float) -> StateSummary:
        rows = (self.n + integrate.SUMMARY_BLOCK - 1) // integrate.SUMMARY_BLOCK
        sums = wp.zeros((rows, SUMMARY_SUMS), dtype=wp.float64, device=self._device)
        counts = wp.zeros((rows, len(SUMMARY_COUNTS)), dtype=int, device=self._device)
        bounds = (wp.float64(bound) for bound in finite_range(h_lo, h_hi))
        self._launch(integrate.summary_kernel(self._wp_real), rows, self._particles(), *bounds, sums, counts)
        return StateSummary.from_rows(sums.numpy(), counts.numpy())

    def kick(self, dt: float, evolve_internal_energy: bool, density_floor: float = 0.0) -> None:
        kernel = integrate.kick_kernel(self._wp_real, evolve_internal_energy, self._evolves_density)
        self._launch(kernel, self.n, self._particles(), self._wp_real(dt), self._wp_real(density_floor))

    def kick_drift(self, dt, evolve_internal_energy, predict_smoothing_length=False, density_floor=0.0) -> None:
        kernel = integrate.kick_drift_kernel(
            self._wp_real, evolve_internal_energy, predict_smoothing_length, self._evolves_density
        )
        self._launch(kernel, self.n, self._particles(), self._wp_real(dt), self._wp_real(density_floor))
