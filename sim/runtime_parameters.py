"""Scene keys that may change between two steps of a running simulation, and why the others may not.

Every backend takes the keys of RUNTIME_PARAMETERS as plain kernel arguments on every call, so a
new value needs no recompilation and leaves the particles as they are (Simulation.set_parameter).
"""

from __future__ import annotations

from .scene import validate_change
from .vocabulary import SceneError

# Each key, and where it takes effect.
RUNTIME_PARAMETERS = {
    "hydro.viscosity_alpha": "the Monaghan viscosity of the next force evaluation",
    "hydro.viscosity_beta": "the Monaghan viscosity of the next force evaluation",
    "gravity.theta": "the tree walk (or the fmm's) of the next force evaluation",
    "external.damping": "the external force of the next force evaluation",
    "timestep.cfl": "the time step, recomputed at once",
    "timestep.acceleration_factor": "the time step, recomputed at once",
    "timestep.dt_max": "the time step, recomputed at once",
    "run.t_end": "where a driver of the run (sim.interactive.LiveRun) stops",
    "run.max_steps": "where a driver of the run (sim.interactive.LiveRun) stops",
}
# Why the other keys are refused: the first matching prefix names the reason.
FIXED_PARAMETER_REASONS = (
    ("initial_conditions.", "it builds the initial conditions"),
    ("units.", "the code units are fixed when the run starts"),
    ("run.backend", "the backend holds the particles"),
    ("run.device", "the backend holds the particles"),
    ("run.precision", "the particle arrays and the compiled kernels have this precision"),
    ("run.threads", "the backend's runtime is started with it"),
    ("hydro.kernel", "the kernel is compiled into the backend's kernels"),
    ("hydro.gaussian_cutoff", "the kernel is compiled into the backend's kernels"),
    ("hydro.balsara", "the switch is compiled into the backend's kernels"),
    ("hydro.viscosity_switch", "the switch is compiled into the backend's kernels and its state starts with the run"),
    ("hydro.conduction", "conduction is compiled into the backend's kernels and its switch starts with the run"),
    ("gravity.quadrupole", "the multipole order is compiled into the tree walk"),
    ("eos.", "the material table is packed when the run starts"),
    ("hydro.enabled", "the stages of the pipeline are chosen when the run starts"),
    ("gravity.enabled", "the stages of the pipeline are chosen when the run starts"),
    ("gravity.method", "the stages of the pipeline are chosen when the run starts"),
    ("gravity.softening", "the softening is fixed from the initial smoothing lengths"),
    ("gravity.constant", "the code units are fixed when the run starts"),
)


def check_runtime_parameter(scene, key: str, value):
    """The value a change of key to value during a run would set (converted as a scene file's
    would be), or SceneError naming the key: unknown, refused by the schema, or one that cannot
    change during a run (with the reason and the keys that can)."""
    value = validate_change(scene, key, value)  # an unknown key or a bad value is named first
    if key not in RUNTIME_PARAMETERS:
        reason = next((why for prefix, why in FIXED_PARAMETER_REASONS if key.startswith(prefix)), None)
        raise SceneError(
            f"{key}: cannot change during a run ({reason or 'it is read only when the run starts'}); "
            f"start a new run with it, or change one of: {', '.join(RUNTIME_PARAMETERS)}"
        )
    return value
