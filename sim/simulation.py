"""The step pipeline: assembled from a scene, holding only the stages the scene needs.

One step is a kick-drift-kick leapfrog with a global time step:

    kick_drift(dt)     v += a dt/2, x += v dt, predict v and u at t + dt
    forces             [sort] [grid, density, eos, sph_forces] [tree, gravity] [external]
    kick(dt)           v += a dt/2, u += du/dt dt/2
    dt_next            min(CFL on the signal speed, acceleration criterion, dt_max)

Without gravity no tree is built; without hydro no grid, density or force pass runs.
"""

from __future__ import annotations

import math
import time
from collections import defaultdict
from dataclasses import dataclass

import numpy as np

from kernels import create_backend
from kernels.interface import ExternalParams, GravityParams, HydroParams
from kernels.smoothing_kernels import get_kernel

from . import eos as eos_module
from . import initial_conditions
from .diagnostics import DIAGNOSTIC_ARRAYS, conserved_quantities
from .scene import AUTO, Scene, SceneError
from .units import Units


class SimulationError(RuntimeError):
    """A run that cannot go on (non-finite state, collapsed time step)."""


@dataclass(frozen=True)
class StepReport:
    step: int
    time: float
    dt: float
    wall_s: float  # wall-clock seconds of the step's computation
    stage_seconds: dict[str, float]


class Simulation:
    """A scene made runnable: initial conditions on a backend, forces evaluated at t = 0."""

    def __init__(self, scene: Scene, log=None):
        self.scene = scene
        self.log = log or (lambda line: None)
        self.units = Units.from_scene(scene.units)
        G = self.units.gravitational_constant if scene.gravity.constant == AUTO else scene.gravity.constant
        self.eos = eos_module.create(scene.eos)
        ic = initial_conditions.build(scene, self.eos, G)
        _check_initial_state(ic)
        self.n = ic.n
        self.hydro = self._hydro_params(ic) if scene.hydro.enabled else None
        self.gravity = self._gravity_params(ic, G) if scene.gravity.enabled else None
        self.external = self._external_params()
        self.kernel_gamma = get_kernel(self.hydro.kernel, self.hydro.gaussian_cutoff).gamma if self.hydro else 1.0
        run = scene.run
        self.periodic_box = ic.periodic_box
        self.backend = create_backend(
            run.backend,
            self.n,
            precision=run.precision,
            device=run.device,
            threads=run.threads,
            periodic_box=ic.periodic_box,
        )
        h = ic.smoothing_length
        if self.hydro and not self.hydro.adaptive and scene.hydro.smoothing_length != AUTO:
            h = np.full(self.n, scene.hydro.smoothing_length)
        self.backend.set_arrays(
            position=ic.position, velocity=ic.velocity, velocity_predicted=ic.velocity, mass=ic.mass,
            internal_energy=ic.internal_energy, internal_energy_predicted=ic.internal_energy,
            smoothing_length=h, id=np.arange(self.n), material_id=ic.material_id,
        )  # fmt: skip
        self.time = 0.0
        self.step_count = 0
        self.stage_seconds: dict[str, float] = defaultdict(float)
        self.stage_stats: dict[str, dict] = {}
        for line in ic.info + self.describe():
            self.log(line)
        self._evaluate_forces()
        self.dt = self._next_timestep()

    # -- set-up ------------------------------------------------------------------------
    def _hydro_params(self, ic) -> HydroParams:
        s = self.scene.hydro
        h_max = 10.0 * float(ic.smoothing_length.max()) if s.h_max == AUTO else s.h_max
        return HydroParams(
            kernel=s.kernel, gaussian_cutoff=s.gaussian_cutoff, eta=s.eta, adaptive=s.adaptive,
            h_min=s.h_min, h_max=h_max, h_tolerance=s.h_tolerance, h_max_iterations=s.h_max_iterations,
            viscosity_alpha=s.viscosity_alpha, viscosity_beta=s.viscosity_beta, balsara=s.balsara,
            cells_per_support=s.grid_cells_per_support,
        )  # fmt: skip

    def _gravity_params(self, ic, G: float) -> GravityParams:
        s = self.scene.gravity
        softening = s.softening
        if softening == AUTO:
            softening = float(np.mean(ic.smoothing_length)) if self.scene.hydro.enabled else 0.0
        return GravityParams(
            constant=G,
            theta=s.theta,
            softening=softening,
            quadrupole=s.quadrupole,
            leaf_size=s.leaf_size,
            method=s.method,
        )

    def _external_params(self) -> ExternalParams | None:
        s = self.scene.external
        linear = s.linear_force
        if linear == AUTO:
            ic, e = self.scene.initial_conditions, self.scene.eos
            linear = initial_conditions.toy_star_linear_force(
                ic.mass, ic.radius, e.polytrope_constant, e.polytropic_index
            )
        if linear == 0.0 and s.damping == 0.0:
            return None
        return ExternalParams(linear_force=linear, damping=s.damping)

    @property
    def stages(self) -> list[str]:
        """The stages this scene runs, in order."""
        stages = []
        if self.hydro or (self.gravity and self.gravity.method == "tree"):
            stages.append("sort")
        if self.hydro:
            stages += ["grid", "density", "eos", "sph_forces"]
        if self.gravity:
            stages += ["tree", "gravity"] if self.gravity.method == "tree" else ["gravity"]
        if self.external:
            stages.append("external")
        return stages + ["integration"]

    def describe(self) -> list[str]:
        run = self.scene.run
        lines = [
            f"backend {run.backend} on {run.device}, {run.precision}, {self.n} particles",
            "stages: " + ", ".join(self.stages),
        ]
        if self.hydro:
            h = self.hydro
            lines.append(
                f"hydro: {h.kernel} kernel, eta = {h.eta:g}, h {'adaptive' if h.adaptive else 'fixed'} in [{h.h_min:g}, {h.h_max:g}], "
                f"viscosity alpha = {h.viscosity_alpha:g} beta = {h.viscosity_beta:g}, Balsara {'on' if h.balsara else 'off'}, eos {self.scene.eos.type}"
            )
        if self.gravity:
            g = self.gravity
            method = (
                f"tree (theta = {g.theta:g}, {'quadrupole' if g.quadrupole else 'monopole'}, leaf size {g.leaf_size})"
                if g.method == "tree"
                else "direct sum"
            )
            lines.append(f"gravity: {method}, G = {g.constant:.6g}, softening = {g.softening:.4g}")
        if self.external:
            lines.append(
                f"external: linear force lambda = {self.external.linear_force:.6g}, damping nu = {self.external.damping:g}"
            )
        lines.append(
            f"units: length {self.units.length_m:g} m, mass {self.units.mass_kg:g} kg, time {self.units.time_s:.6g} s"
        )
        return lines

    # -- the step ----------------------------------------------------------------------
    def _timed(self, stage: str, call, *args):
        start = time.perf_counter()
        result = call(*args)
        self.stage_seconds[stage] += time.perf_counter() - start
        if result is not None and hasattr(result, "values"):
            self.stage_stats[stage] = result.values
        return result

    def _evaluate_forces(self) -> None:
        b = self.backend
        if "sort" in self.stages:
            self._timed("sort", b.sort)
        if self.hydro:
            self._timed("grid", b.build_grid, self.hydro)
            self._timed("density", b.density, self.hydro)
            self._timed("eos", self._equation_of_state)
            self._timed("sph_forces", b.sph_forces, self.hydro)
        if self.gravity:
            if self.gravity.method == "tree":
                self._timed("tree", b.build_tree, self.gravity)
            self._timed("gravity", b.gravity, self.gravity)
        if self.external:
            self._timed("external", b.external, self.external)

    def _equation_of_state(self) -> None:
        arrays = self.backend.get_arrays("density", "internal_energy_predicted")
        rho = arrays["density"]
        if self.eos.evolves_internal_energy:
            pressure, sound_speed = self.eos.pressure_sound_speed(rho, arrays["internal_energy_predicted"])
            self.backend.set_arrays(pressure=pressure, sound_speed=sound_speed)
        else:
            u = self.eos.internal_energy(rho)
            pressure, sound_speed = self.eos.pressure_sound_speed(rho)
            self.backend.set_arrays(
                pressure=pressure, sound_speed=sound_speed, internal_energy=u, internal_energy_predicted=u
            )

    def _next_timestep(self) -> float:
        ts = self.scene.timestep
        dt = self.backend.max_timestep(
            cfl=ts.cfl, acceleration_factor=ts.acceleration_factor, hydro=self.hydro is not None,
            softening=self.gravity.softening if self.gravity else 0.0, kernel_gamma=self.kernel_gamma,
        )  # fmt: skip
        dt = min(dt, ts.dt_max)
        if not (dt > 0.0 and math.isfinite(dt)):
            raise SimulationError(f"step {self.step_count}: no usable time step (dt = {dt}); set timestep.dt_max")
        return dt

    def step(self, dt: float | None = None) -> StepReport:
        """Advance one step of dt (default: the adaptive step)."""
        dt = self.dt if dt is None else dt
        self.stage_seconds = defaultdict(float)
        start = time.perf_counter()
        evolve_u = bool(self.hydro) and self.eos.evolves_internal_energy
        self._timed("integration", self.backend.kick_drift, dt, evolve_u, bool(self.hydro and self.hydro.adaptive))
        self._evaluate_forces()
        self._timed("integration", self.backend.kick, dt, evolve_u)
        self.time += dt
        self.step_count += 1
        self.dt = self._next_timestep()
        wall = time.perf_counter() - start
        return StepReport(self.step_count, self.time, dt, wall, dict(self.stage_seconds))

    # -- reading the state -------------------------------------------------------------
    def particles(self, *names: str) -> dict[str, np.ndarray]:
        """Particle arrays in id order (names from kernels.interface)."""
        arrays = self.backend.get_arrays("id", *names)
        order = np.argsort(arrays.pop("id"), kind="stable")
        return {name: arrays[name][order] for name in names}

    def diagnostics(self) -> dict[str, float]:
        """Energies, momentum and angular momentum now; raises SimulationError on a
        non-finite state."""
        arrays = self.backend.get_arrays("id", *DIAGNOSTIC_ARRAYS)
        for name in ("position", "velocity", "internal_energy", "potential"):
            bad = ~np.isfinite(arrays[name])
            if bad.ndim == 2:
                bad = bad.any(axis=1)
            if bad.any():
                first = int(np.flatnonzero(bad)[0])
                raise SimulationError(
                    f"step {self.step_count}: {int(bad.sum())} particles have non-finite {name}, "
                    f"e.g. id {int(arrays['id'][first])} at {arrays['position'][first].tolist()}"
                )
        return conserved_quantities(
            arrays, gravity=self.gravity is not None, linear_force=self.external.linear_force if self.external else 0.0
        )


def _check_initial_state(ic) -> None:
    for name in ("position", "velocity", "mass", "internal_energy", "smoothing_length"):
        values = getattr(ic, name)
        bad = ~np.isfinite(values)
        if bad.ndim == 2:
            bad = bad.any(axis=1)
        if bad.any():
            i = int(np.flatnonzero(bad)[0])
            raise SceneError(f"initial {name} of particle {i} is not finite ({getattr(ic, name)[i].tolist()})")
    if np.any(ic.mass <= 0):
        i = int(np.flatnonzero(ic.mass <= 0)[0])
        raise SceneError(f"initial mass of particle {i} = {ic.mass[i]}: must be > 0")
