"""What a scene's pipeline is made of: its stages, their parameters, and the backend they run on.

Everything here is decided once, when a run starts (sim.simulation.Simulation), from the scene and
its initial conditions: which stages run (no tree without gravity, no grid without hydro), the
parameters each stage's kernels take, the backend (one process, or MPI domains or replicated data),
and the lines of the run's log that say so.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from kernels import backend_class, create_backend
from kernels.params import ExternalParams, GravityParams, HydroParams

from . import parallel
from .eos.materials import material_name
from .params import external_params, gravity_params, hydro_params
from .problems.toy_star import toy_star_linear_force
from .scene import Scene
from .vocabulary import AUTO, SceneError


def stages(hydro: HydroParams | None, gravity: GravityParams | None, external: ExternalParams | None) -> list[str]:
    """The stages a run with these parameters evaluates, in order (None: the part is left out)."""
    names = []
    uses_tree = gravity and gravity.method != "direct"
    if hydro or uses_tree:
        names.append("sort")
    if hydro:
        names += ["grid", "density", "eos"]
        if hydro.viscosity_switch or hydro.conduction:
            names.append("switches")
        names.append("sph_forces")
    if gravity:
        names += ["tree", "gravity"] if uses_tree else ["gravity"]
    if external:
        names.append("external")
    return names + ["integration"]


# -- the stages' parameters ---------------------------------------------------------------
def scene_hydro_params(scene: Scene, ic) -> HydroParams:
    """hydro.* as the kernels take it; an auto h_max is ten times the largest initial h, kept
    below half a periodic box."""
    s = scene.hydro
    hydro = hydro_params(s)
    if s.h_max == AUTO:
        h_max = 10.0 * float(ic.smoothing_length.max())
        if ic.periodic_box is not None:  # supports must stay below half the box
            h_max = min(h_max, 0.45 * min(ic.periodic_box) / hydro.kernel.gamma)
        hydro = replace(hydro, h_max=h_max)
    return hydro


def scene_gravity_params(scene: Scene, ic, G: float) -> GravityParams:
    return gravity_params(scene.gravity, constant=G, softening=softening_length(scene, ic.smoothing_length))


def scene_external_params(scene: Scene) -> ExternalParams | None:
    """external.*, the toy star's linear force when auto; None when the scene has no external force."""
    s = scene.external
    linear = s.linear_force
    if linear == AUTO:
        ic, e = scene.initial_conditions, scene.eos
        linear = toy_star_linear_force(ic.mass, ic.radius, e.polytrope_constant, e.polytropic_index)
    if linear == 0.0 and s.damping == 0.0 and s.slab_gravity == 0.0:
        return None
    return external_params(s, linear_force=linear)


def softening_length(scene: Scene, smoothing_length: np.ndarray) -> float:
    """gravity.softening, or when auto the mean initial h (0 without hydro)."""
    if scene.gravity.softening != AUTO:
        return scene.gravity.softening
    return float(np.mean(smoothing_length)) if scene.hydro.enabled else 0.0


def check_initial_state(ic, ic_type: str, precision: str) -> None:
    """Finite values, also once cast to the run's precision, and positive masses."""
    real = np.float32 if precision == "f32" else np.float64
    for name in ("position", "velocity", "mass", "internal_energy", "smoothing_length"):
        values = np.asarray(getattr(ic, name), dtype=np.float64)
        with np.errstate(over="ignore"):
            bad = ~np.isfinite(values.astype(real))
        if bad.ndim == 2:
            bad = bad.any(axis=1)
        if bad.any():
            i = int(np.flatnonzero(bad)[0])
            raise SceneError(
                f"initial_conditions ({ic_type}): {name} of particle {i} = {values[i].tolist()} is not finite in {precision}"
            )
    if np.any(ic.mass <= 0):
        i = int(np.flatnonzero(ic.mass <= 0)[0])
        raise SceneError(f"initial_conditions ({ic_type}): mass of particle {i} = {ic.mass[i]}: must be > 0")
    if np.any(ic.material_id < 0):
        i = int(np.flatnonzero(ic.material_id < 0)[0])
        raise SceneError(
            f"initial_conditions ({ic_type}): material id of particle {i} = {ic.material_id[i]}: must be >= 0"
        )


# -- the backend ----------------------------------------------------------------------------
def _check_backend_has(name: str, hydro: HydroParams | None, gravity: GravityParams | None) -> None:
    """SceneError naming the key when the backend lacks the gravity method, the adaptive
    opening criterion or the hydro scheme the scene asks for."""
    backend = backend_class(name)
    if gravity and gravity.method not in backend.gravity_methods:
        raise SceneError(
            f"gravity.method = {gravity.method!r}: the {name} backend has {', '.join(sorted(backend.gravity_methods))}"
        )
    if gravity and gravity.tolerance > 0 and not backend.adaptive_opening:
        raise SceneError(
            f"gravity.tolerance = {gravity.tolerance:g}: the {name} backend has no adaptive opening "
            "criterion (the taichi backend has); set it to 0"
        )
    if hydro and hydro.scheme not in backend.hydro_schemes:
        raise SceneError(
            f"hydro.scheme = {hydro.scheme!r}: the {name} backend has {', '.join(sorted(backend.hydro_schemes))}"
        )


def _check_decomposition_has(
    decomposition: str | None, ranks: int, hydro: HydroParams | None, gravity: GravityParams | None
) -> None:
    if decomposition is not None and hydro and hydro.scheme == "remix":
        raise SceneError(
            f'hydro.scheme = "remix": not yet under MPI ({ranks} ranks; its gradient passes have no halo '
            "exchange); run it in one process"
        )
    if decomposition == "domains" and gravity and gravity.tolerance > 0:
        raise SceneError(
            f"gravity.tolerance = {gravity.tolerance:g}: not yet under MPI domains (the locally essential "
            'tree is cut by theta alone); set run.decomposition = "replicated" or the tolerance to 0'
        )


def build_backend(scene: Scene, n: int, hydro: HydroParams | None, gravity: GravityParams | None, periodic_box):
    """(world, decomposition, backend) for n particles: the scene's backend in one process, or
    under MPI the decomposition run.decomposition asks for (auto: domains; None in one process)."""
    run = scene.run
    _check_backend_has(run.backend, hydro, gravity)
    world = parallel.world()
    threads = world.threads(run.threads)

    def local(count: int):
        return create_backend(
            run.backend, count, precision=run.precision, device=run.device, threads=threads, periodic_box=periodic_box
        )

    decomposition = None
    if world.size > 1:
        decomposition = "domains" if run.decomposition == "auto" else run.decomposition
    _check_decomposition_has(decomposition, world.size, hydro, gravity)
    if decomposition == "domains":
        from kernels.mpi import DomainDecomposition

        tree = gravity is not None and gravity.method != "direct"
        try:
            backend = DomainDecomposition(
                local,
                world.comm,
                n,
                precision=run.precision,
                device=run.device,
                threads=threads,
                unit_size=max(gravity.group_size, gravity.leaf_size) if tree else 0,
                periodic_box=periodic_box,
            )
        except ValueError as error:
            raise SceneError(str(error)) from None
    elif decomposition == "replicated":
        from kernels.mpi import ReplicatedData

        backend = ReplicatedData(local(n), world.comm)
    else:
        backend = local(n)
    return world, decomposition, backend


# -- the run's description ------------------------------------------------------------------
def describe(simulation) -> list[str]:
    """The log lines that say what a Simulation runs: backend, stages, MPI, hydro, gravity,
    external force, time steps and units."""
    s = simulation
    run = s.scene.run
    lines = [
        f"backend {run.backend} on {run.device}, {run.precision}, {s.n} particles",
        "stages: " + ", ".join(s.stages),
    ]
    if s.world.size > 1:
        threads = s.world.threads(run.threads)
        gravity = (
            "the locally essential tree"
            if s.gravity and s.gravity.method == "tree"
            else ("every particle's position and mass, gathered")
        )
        scheme = {
            "replicated": "every rank holds every particle and evaluates the densities, forces and gravity of its "
            "share",
            "domains": f"each rank owns a Morton domain and imports SPH halos by cell; gravity from {gravity}",
        }[s.decomposition]
        lines.append(
            f"MPI: {s.world.size} ranks ({s.world.ranks_on_node} on this node, {threads} threads each), "
            f"decomposition {s.decomposition}: {scheme}"
        )
    if s.hydro:
        h = s.hydro
        viscosity = (
            "REMIX (evolved density, reproducing kernels, its own viscosity and diffusion)"
            if h.scheme == "remix"
            else f"viscosity alpha = {h.viscosity_alpha:g} beta = {h.viscosity_beta:g}, "
            f"Balsara {'on' if h.balsara else 'off'}"
        )
        lines.append(
            f"hydro: {h.kernel.name} kernel, eta = {h.eta:g}, h {'adaptive' if h.adaptive else 'fixed'} in [{h.h_min:g}, {h.h_max:g}], "
            f"{viscosity}"
        )
        lines.append("materials: " + ", ".join(f"{i} {material_name(i)}" for i in s.materials.ids))
    if s.gravity:
        g = s.gravity
        method = {
            "tree": f"tree (theta = {g.theta:g}"
            + (f" and adaptive opening at tolerance {g.tolerance:g}" if g.tolerance > 0 else "")
            + f", {'quadrupole' if g.quadrupole else 'monopole'}, leaf size "
            f"{g.leaf_size}, walk groups of {g.group_size}, subgroups of {g.subgroup_size})",
            "fmm": f"fast multipole (cell pairs used when (r_A + r_B)/d < theta = {g.theta:g}, expansion order "
            f"{3 if g.quadrupole else 2}, leaf size {g.leaf_size})",
            "direct": "direct sum",
        }[g.method]
        lines.append(f"gravity: {method}, G = {g.constant:.6g}, softening = {g.softening:.4g}")
    if s.external:
        e = s.external
        slab = f", slab gravity g = {e.slab_gravity:g} towards y = {e.slab_plane:g}" if e.slab_gravity else ""
        lines.append(f"external: linear force lambda = {e.linear_force:.6g}, damping nu = {e.damping:g}{slab}")
    ts = s.scene.timestep
    if ts.individual:
        limiter = f"limiter {ts.limiter}x" if ts.limiter and s.hydro else "no limiter"
        lines.append(f"time steps: individual, power-of-two bins (up to {ts.bins} at a big step's start), {limiter}")
    lines.append(f"units: length {s.units.length_m:g} m, mass {s.units.mass_kg:g} kg, time {s.units.time_s:.6g} s")
    return lines
