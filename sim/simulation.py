"""The step pipeline: assembled from a scene, holding only the stages the scene needs.

One step is a kick-drift-kick leapfrog with a global time step:

    kick_drift(dt)     v += a dt/2, x += v dt, predict v and u at t + dt
    forces             [sort] [grid, density, eos, sph_forces] [tree, gravity] [external]
                       (eos: pressure and sound speed from each particle's own material, on the device)
    kick(dt)           v += a dt/2, u += du/dt dt/2
    dt_next            min(CFL on the signal speed, acceleration criterion, dt_max)

Without gravity no tree is built; without hydro no grid, density or force pass runs.
"""

from __future__ import annotations

import math
import time
from collections import defaultdict
from dataclasses import dataclass, replace

import numpy as np

from kernels.arrays import ALL_ARRAYS
from kernels.interface import StageStats
from kernels.params import ExternalParams, GravityParams, HydroParams
from kernels.switches import initial_switches

from . import eos as eos_module
from . import initial_conditions, parallel, pipeline
from .diagnostics import conserved_quantities
from .guards import (  # SimulationError: also sim.simulation's, as it was
    GUARDED_ARRAYS,
    Failure,
    SimulationError,
    check_state,
    failing_particles,
    smoothing_length_range,
)
from .params import from_record, hydro_record, resolved_theta
from .runtime_parameters import RUNTIME_PARAMETERS, check_runtime_parameter
from .scene import Scene, validate
from .timebins import BigStep, BlockSteps, big_step_span, keep_inactive
from .units import Units, gravitational_constant  # (also sim.simulation's, as it was)
from .vocabulary import AUTO, SceneError

# the equation of state's counts (kernels/equation_of_state.COUNTS): their floor_counts key and log text
EOS_FLOOR_KEYS = {
    "density_floor": "density",
    "below_table": "below_table",
    "above_table": "above_table",
    "pressure_floor": "pressure",
    "sound_speed_floor": "sound_speed",
}
EOS_EVENTS = {
    "below_table": "below the range of their material's table (clamped to its edge)",
    "above_table": "above the range of their material's table (clamped to its edge)",
    "pressure_floor": "at the Tillotson pressure floor P_min",
    "sound_speed_floor": "at their material's sound-speed floor",
}


class StepFailed(SimulationError):
    """A step failed its checks on every retry; the state was rolled back to before it."""


@dataclass(frozen=True)
class StepReport:
    step: int
    time: float
    dt: float
    wall_s: float  # wall-clock seconds of the step's computation
    stage_seconds: dict[str, float]
    updates: int = 0  # particle updates: n for a global step, the active particles summed over sub-steps
    substeps: int = 1  # force evaluations in the step (individual time steps: its sub-steps)


class Simulation:
    """A scene made runnable: initial conditions on a backend, forces evaluated at t = 0."""

    def __init__(
        self,
        scene: Scene,
        log=None,
        *,
        checkpoint: dict | None = None,
        initial=None,
        fixed_internal_energy: bool = False,
    ):
        """Build the initial conditions and evaluate the forces at t = 0; or, given a
        checkpoint (sim.checkpoint.read_checkpoint), continue exactly where it stopped.
        initial: InitialConditions to start from instead of the scene's; with
        fixed_internal_energy every particle keeps its u (settling a body)."""
        self._initial = initial
        self._fixed_internal_energy = fixed_internal_energy
        self._stepping = False  # the forces of the initial state are being evaluated
        self.scene = scene
        self.log = log or (lambda line: None)
        self.units = Units.from_scene(scene.units)
        self.eos = eos_module.create(scene.eos)  # the gas of initial conditions that name no material
        self.stage_seconds: dict[str, float] = defaultdict(float)
        self.stage_stats: dict[str, dict] = {}
        self.floor_counts: dict[str, int] = defaultdict(int)  # particles raised to a floor, summed over steps
        self._cached = None  # (step, diagnostics)
        self._energy_warned = False
        if checkpoint is None:
            self._start(scene)
        else:
            self._continue(checkpoint)

    def _start(self, scene: Scene) -> None:
        G = gravitational_constant(scene)
        if self._initial is None:
            ic = initial_conditions.build(scene, self.eos, G)
        else:
            ic = initial_conditions.with_defaults(self._initial, self.eos)
        pipeline.check_initial_state(ic, scene.initial_conditions.type, scene.run.precision)
        parallel.check_same_on_every_rank(
            "the initial conditions", ic.position, ic.velocity, ic.mass, ic.internal_energy, ic.material_id
        )
        self.initial_conditions = ic  # as built, before the first force evaluation
        self.n = ic.n
        self.hydro = pipeline.scene_hydro_params(scene, ic) if scene.hydro.enabled else None
        self.gravity = pipeline.scene_gravity_params(scene, ic, G) if scene.gravity.enabled else None
        self.external = pipeline.scene_external_params(scene)
        self._make_backend(ic.periodic_box)
        self._set_materials(ic.material_id)
        if self.hydro and self.hydro.interface_density and len(self.materials.ids) < 2:
            # one material has no interface: the treatment would search every particle to change none
            self.hydro = replace(self.hydro, interface_density=False)
            self.log("hydro.interface_density: one material, no interface to treat: left out")
        h = ic.smoothing_length
        if self.hydro and not self.hydro.adaptive and scene.hydro.smoothing_length != AUTO:
            h = np.full(self.n, scene.hydro.smoothing_length)
        self.backend.set_arrays(
            position=ic.position,
            velocity=ic.velocity,
            velocity_predicted=ic.velocity,
            mass=ic.mass,
            internal_energy=ic.internal_energy,
            internal_energy_predicted=ic.internal_energy,
            smoothing_length=h,
            id=np.arange(self.n),
            material_id=ic.material_id,
            body_id=ic.body_id,
        )
        if "switches" in self.stages:
            self.backend.set_arrays(**initial_switches(self.hydro, self.n))
        if self.hydro and self.hydro.scheme == "remix" and ic.density is not None:
            self.backend.set_arrays(density=ic.density)  # the evolved density starts as the builder's
        self.time = 0.0
        self.step_count = 0
        for line in ic.info + self.describe():
            self.log(line)
        self._evaluate_forces()
        failure = self._check(0)
        if failure is not None:
            raise SceneError("initial state: " + failure.message(0))
        self.initial_energy = self.diagnostics()["E_tot"]
        self.dt = self._next_timestep()

    def _continue(self, checkpoint: dict) -> None:
        """The state, parameters and clock of a checkpoint, in the backend's order, so the
        run goes on bit for bit as if it had never stopped."""
        params = checkpoint["params"]
        self.n = checkpoint["n"]
        self.hydro, self.gravity, self.external = (
            from_record(cls, params[name], checkpoint["scene"][name]) if params[name] else None
            for cls, name in ((HydroParams, "hydro"), (GravityParams, "gravity"), (ExternalParams, "external"))
        )
        self._make_backend(checkpoint["periodic_box"])
        self._set_materials(checkpoint["arrays"]["material_id"])
        self.backend.set_arrays(**checkpoint["arrays"])
        self.backend.set_sort_state(checkpoint["key_box"])
        self.time = checkpoint["time"]
        self.step_count = checkpoint["step"]
        self.dt = checkpoint["dt"]
        self.initial_energy = checkpoint["initial_energy"]
        self.floor_counts.update(checkpoint["floor_counts"])
        if validate(checkpoint["scene"]).timestep != self.scene.timestep:  # resumed with new step controls
            self.dt = self._next_timestep()
        for line in [f"resumed at step {self.step_count}, t = {self.time:.6g}", *self.describe()]:
            self.log(line)

    def _make_backend(self, periodic_box) -> None:
        ts = self.scene.timestep
        self._block_steps = BlockSteps(self, ts.limiter) if ts.individual else None
        self._last_big_step: BigStep | None = None
        self.kernel_gamma = self.hydro.kernel.gamma if self.hydro else 1.0
        self.periodic_box = periodic_box
        self.world, self.decomposition, self.backend = pipeline.build_backend(
            self.scene, self.n, self.hydro, self.gravity, periodic_box
        )

    def _set_materials(self, material_id: np.ndarray) -> None:
        """The packed table of the run's materials, on the backend (SceneError for an id
        without an equation of state, or a table that is not installed)."""
        try:
            self.materials = eos_module.material_table(material_id, self.eos, self.units)
        except ValueError as error:
            raise SceneError(f"initial_conditions: {error}") from None
        self.backend.set_materials(self.materials)
        self._eos_reported: set[str] = set()

    def checkpoint_state(self) -> dict:
        """What a checkpoint holds (see sim.checkpoint); under MPI its arrays are gathered
        on rank 0 alone (None on the others, which write nothing)."""
        from dataclasses import asdict

        return {
            "n": self.n,
            "arrays": self.backend.gather_arrays(*ALL_ARRAYS),
            "key_box": self.backend.sort_state(),
            "periodic_box": self.periodic_box,
            "time": self.time,
            "step": self.step_count,
            "dt": self.dt,
            "initial_energy": self.initial_energy,
            "floor_counts": dict(self.floor_counts),
            "params": {
                "hydro": hydro_record(self.hydro, self.scene.hydro.gaussian_cutoff) if self.hydro else None,
                "gravity": asdict(self.gravity) if self.gravity else None,
                "external": asdict(self.external) if self.external else None,
            },
            "scene": self.scene.to_dict(),
        }

    # -- parameters that change between steps --------------------------------------------
    def check_parameter(self, key: str, value):
        """The value that set_parameter(key, value) would set, or SceneError naming the key
        (sim.runtime_parameters.check_runtime_parameter)."""
        return check_runtime_parameter(self.scene, key, value)

    def set_parameter(self, key: str, value) -> None:
        """Change one scene parameter between two steps ("hydro.viscosity_alpha", 0.5).

        Only the keys of RUNTIME_PARAMETERS can change: each is a plain argument of the
        backends' kernels (or of the time-step controller), so the change needs no
        recompilation and is exact: the next force evaluation, or the time step recomputed
        at once, uses the new value, and the scene (hence checkpoints and snapshots) records
        it.  The accelerations of the current state were computed with the old value, so the
        first half kick of the next step still uses them.  Any other key raises SceneError
        naming the key and why it is fixed (build a new Simulation with it instead); a value
        the schema refuses raises SceneError as a scene file would (check_parameter)."""
        value = self.check_parameter(key, value)
        section, name = key.split(".")
        self.scene.values[section][name] = value
        setattr(getattr(self.scene, section), name, value)
        if section == "hydro" and self.hydro is not None:
            self.hydro = replace(self.hydro, **{name: value})
        elif section == "gravity" and self.gravity is not None:
            resolved = resolved_theta(value, self.gravity.method) if key == "gravity.theta" else value
            self.gravity = replace(self.gravity, **{name: resolved})
        elif section == "external":
            if self.external is None:  # no external stage yet: damping alone adds one
                self.external = ExternalParams(linear_force=0.0, damping=value) if value else None
            else:
                self.external = replace(self.external, damping=value)
        elif section == "timestep":
            self.dt = self._next_timestep()
        shown = value if isinstance(value, str) else f"{value:g}"
        self.log(f"step {self.step_count}: {key} = {shown} (takes effect in {RUNTIME_PARAMETERS[key]})")

    @property
    def stages(self) -> list[str]:
        """The stages this scene runs, in order."""
        return pipeline.stages(self.hydro, self.gravity, self.external)

    def describe(self) -> list[str]:
        return pipeline.describe(self)

    # -- the step ----------------------------------------------------------------------
    def _timed(self, stage: str, call, *args):
        start = time.perf_counter()
        result = call(*args)
        self.stage_seconds[stage] += time.perf_counter() - start
        if result is not None and hasattr(result, "values"):
            self.stage_stats[stage] = result.values
        return result

    def _evaluate_forces(self, dt: float = 0.0, mark_active=None) -> None:
        """Every force of the scene at the current state, dt after the previous evaluation.
        mark_active (individual time steps): called once the particles are in their order
        for this evaluation, it returns which are active (a boolean array in that order);
        only those take new densities, forces and accelerations."""
        b = self.backend
        stages = self.stages
        if "sort" in stages:
            self._timed("sort", b.sort)
        active = None if mark_active is None else mark_active()

        def per_particle(stage: str, call, *args):
            if active is None:
                return self._timed(stage, call, *args)
            return self._timed(stage, keep_inactive, b, stage, active, call, *args)

        if self.hydro:
            self._timed("grid", b.build_grid, self.hydro)
            per_particle("density", b.density, self.hydro)
            self._timed("eos", self._equation_of_state)
            if "switches" in stages:
                self._timed("switches", b.update_switches, self.hydro, dt)
            per_particle("sph_forces", b.sph_forces, self.hydro)
        if self.gravity:
            if "tree" in stages:
                self._timed("tree", b.build_tree, self.gravity)
            per_particle("gravity", b.gravity, self.gravity)
        if self.external:
            per_particle("external", b.external, self.external)

    def _equation_of_state(self) -> StageStats:
        stats = self.backend.equation_of_state(self.scene.hydro.density_floor)
        for name, count in stats.values.items():
            if not count:
                continue
            key = EOS_FLOOR_KEYS[name]
            self.floor_counts[key] += count
            where = f"step {self.step_count + 1}" if self._stepping else "initial state"
            if name == "density_floor":
                floor = self.scene.hydro.density_floor
                self.log(f"{where}: density floor {floor:g} used for {count} particles")
            elif name not in self._eos_reported:  # once per kind; the totals are logged at the end
                self._eos_reported.add(name)
                self.log(f"{where}: equation of state: {count} particles {EOS_EVENTS[name]}")
        return stats

    def _next_timestep(self) -> float:
        """The next (global, or big) step: for a global step the least particle step, for
        individual time steps the span of the next big step (timebins.big_step_span)."""
        ts = self.scene.timestep
        if self._block_steps is not None:
            own = self._block_steps.own_timesteps()
            self._block_steps._check_collapse(own, 0.0)
            dt = big_step_span(own, ts.dt_max, ts.bins)
        else:
            dt = self.backend.max_timestep(
                cfl=ts.cfl,
                acceleration_factor=ts.acceleration_factor,
                hydro=self.hydro is not None,
                softening=self.gravity.softening if self.gravity else 0.0,
                kernel_gamma=self.kernel_gamma,
            )
        dt = min(dt, ts.dt_max)
        if not (dt > 0.0 and math.isfinite(dt)):
            raise SimulationError(f"step {self.step_count}: no usable time step (dt = {dt}); set timestep.dt_max")
        if dt < ts.dt_min:
            raise SimulationError(
                f"step {self.step_count}: the time step collapsed to {dt:.3e}, below timestep.dt_min = {ts.dt_min:g}"
            )
        return dt

    @property
    def _density_floor(self) -> float:
        """The evolved density's floor per unit m / h^3 (REMIX: the kernel's W(0) h^3, a
        particle's own term of its kernel sum, as in SWIFT); 0 otherwise."""
        if not (self.hydro and self.hydro.scheme == "remix"):
            return 0.0
        kernel = self.hydro.kernel
        return float(kernel.w(np.zeros(1))[0]) / kernel.gamma**3

    @property
    def evolves_internal_energy(self) -> bool:
        return bool(self.hydro) and not self.materials.barotropic and not self._fixed_internal_energy

    def _advance(self, dt: float) -> None:
        self._stepping = True
        if self._block_steps is not None:
            self._last_big_step = self._block_steps.run(dt)
            return
        evolve_u = self.evolves_internal_energy
        adaptive, floor = bool(self.hydro and self.hydro.adaptive), self._density_floor
        self._timed("integration", self.backend.kick_drift, dt, evolve_u, adaptive, floor)
        self._evaluate_forces(dt)
        self._timed("integration", self.backend.kick, dt, evolve_u, floor)
        if self.scene.hydro.internal_energy_floor > 0 and self.hydro:
            self._apply_internal_energy_floor()

    def step(self, dt: float | None = None) -> StepReport:
        """Advance one step of dt (default: the adaptive step).  A step whose state fails
        the checks of sim/guards.py is rolled back and retried with dt/4, up to
        guards.retries times; then StepFailed is raised with the state as before the step."""
        dt = self.dt if dt is None else dt
        self.stage_seconds = defaultdict(float)
        start = time.perf_counter()
        retries = self.scene.guards.retries
        saved = self.backend.save_state() if retries > 0 else None
        for attempt in range(retries + 1):
            try:
                self._advance(dt)
                failure = self._check(self.step_count + 1)
            except RuntimeError as error:  # e.g. a support outgrowing the periodic box
                failure = Failure(str(error).splitlines()[0], 0, [], [], [])
            if failure is None:
                break
            if saved is not None:
                self.backend.restore_state(saved)
                self._cached = None
            if attempt == retries:
                raise StepFailed(
                    failure.message(self.step_count + 1)
                    + (f"; {retries} retries with smaller time steps failed" if retries else "")
                )
            dt *= 0.25
            self.log(
                f"step {self.step_count + 1}: {failure.check}; retrying with dt = {dt:.4g} ({attempt + 1}/{retries})"
            )
        self.time += dt
        self.step_count += 1
        self.dt = self._next_timestep()
        self._watch_energy()
        wall = time.perf_counter() - start
        big = self._last_big_step
        updates, substeps = (big.updates, big.substeps) if big is not None else (self.n, 1)
        return StepReport(self.step_count, self.time, dt, wall, dict(self.stage_seconds), updates, substeps)

    def _check(self, step: int):
        """One pass on the backend's device checks the state and sums the diagnostics, which
        are kept; the arrays are read back only to name the particles of a failed check."""
        summary = self.backend.summarise(*smoothing_length_range(self.hydro))
        failing = failing_particles(summary, hydro=self.hydro, evolves_internal_energy=self.evolves_internal_energy)
        failure = None
        if failing:
            arrays = self.backend.get_arrays(*GUARDED_ARRAYS)
            failure = check_state(arrays, hydro=self.hydro, evolves_internal_energy=self.evolves_internal_energy)
            if failure is None:  # a bug: the two definitions of the checks must agree
                failure = Failure(
                    f"{failing} particles fail the backend's step checks and none the host's", 0, [], [], []
                )
        self._cached = None if failure else (step, self._conserved(summary))
        return failure

    def _apply_internal_energy_floor(self) -> None:
        floor = self.scene.hydro.internal_energy_floor
        arrays = self.backend.get_arrays("internal_energy", "internal_energy_predicted")
        low = arrays["internal_energy"] < floor
        if low.any():
            self.backend.set_arrays(**{name: np.maximum(values, floor) for name, values in arrays.items()})
            self.floor_counts["internal_energy"] += int(low.sum())
            self.log(f"step {self.step_count + 1}: internal-energy floor {floor:g} raised {int(low.sum())} particles")

    def _watch_energy(self) -> None:
        """Stop (or warn once) when |E - E0| / |E0| passes guards.energy_tolerance."""
        tolerance = self.scene.guards.energy_tolerance
        if not math.isfinite(tolerance):
            return
        error = abs(self.diagnostics()["E_tot"] - self.initial_energy) / abs(self.initial_energy)
        if error <= tolerance:
            return
        message = f"step {self.step_count}: relative total-energy error {error:.3e} exceeds guards.energy_tolerance = {tolerance:g}"
        if self.scene.guards.on_energy_error == "stop":
            raise SimulationError(message)
        if not self._energy_warned:
            self.log("warning: " + message + " (guards.on_energy_error = warn: going on)")
            self._energy_warned = True

    # -- reading the state -------------------------------------------------------------
    def particles(self, *names: str) -> dict[str, np.ndarray]:
        """Particle arrays in id order (names from kernels.arrays).  Under MPI every rank
        calls it and gets every particle's (an output should use gathered_particles)."""
        return in_id_order(self.backend.get_arrays("id", *names), names)

    def gathered_particles(self, *names: str) -> dict[str, np.ndarray] | None:
        """particles() for an output: on the rank that writes it (rank 0, or the one
        process), and None on the other MPI ranks, which only take part in the gather."""
        arrays = self.backend.gather_arrays("id", *names)
        return None if arrays is None else in_id_order(arrays, names)

    def diagnostics(self) -> dict[str, float]:
        """Energies, momentum and angular momentum now (computed by the step's checks, or
        read afresh)."""
        if self._cached is not None and self._cached[0] == self.step_count:
            return self._cached[1]
        values = self._conserved(self.backend.summarise(*smoothing_length_range(self.hydro)))
        self._cached = (self.step_count, values)
        return values

    def _conserved(self, summary) -> dict[str, float]:
        external = self.external
        return conserved_quantities(
            summary,
            gravity=self.gravity is not None,
            linear_force=external.linear_force if external else 0.0,
            slab_gravity=external.slab_gravity if external else 0.0,
        )


def in_id_order(arrays: dict[str, np.ndarray], names) -> dict[str, np.ndarray]:
    """The named arrays put in id order by arrays["id"].  The ids are a permutation of
    0 .. n-1 (set at the start, checked in checkpoints), so putting each value at its id is
    the order: a scatter, a third of the time of sorting the ids."""
    ids = arrays["id"]
    ordered = {}
    for name in names:
        ordered[name] = np.empty_like(arrays[name])
        ordered[name][ids] = arrays[name]
    return ordered
