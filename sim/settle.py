"""Settling a built body alone before an impact: the particles of a profile are not yet in
SPH equilibrium (the kernel smooths the density, the lattice or shells are not relaxed), so
each body runs by itself with every particle's u fixed (its specific entropy, for a given
density) and the velocities damped, a = -v / t_cross, for some sound-crossing times
t_cross = R / <c>.  The result is cached under the hash of everything that determines it,
so a second run of the scene does not repeat it.

Cache: $PLANETSIM_CACHE, or ~/.cache/planetsim (sim.files.cache_root), folder settled/ (one HDF5 file per body).
"""

from __future__ import annotations

import hashlib
import json
import sys
import time
from pathlib import Path

import h5py
import numpy as np
from tqdm import tqdm

from kernels.params import ExternalParams

from .files import StorageError, atomic_path, cache_root

CACHE_VERSION = 1  # part of the hash: changing how settling works invalidates the cache
DAMPING = 2.5  # the damping rate in units of 1 / t_cross
ARRAYS = ("position", "velocity", "mass", "internal_energy", "smoothing_length", "material_id")
EVOLVED = ("density",)  # also kept where the density is evolved (hydro.scheme = "remix"): the settled one


def kept_arrays(scene) -> tuple[str, ...]:
    """The arrays of a settled body: ARRAYS, and the evolved density under REMIX, which the
    run then starts from (a kernel sum in its place would undo the settling)."""
    return ARRAYS + (EVOLVED if scene.hydro.scheme == "remix" else ())


def cache_folder() -> Path:
    return cache_root() / "settled"


def cache_key(scene, role: str, body, crossings: float, layer_path: bool = False) -> str:
    """Hash of the scene sections and the body's particles that decide the settled state."""
    h = hashlib.sha256()
    recipe = {
        "version": CACHE_VERSION,
        "role": role,
        "crossings": crossings,
        "damping": DAMPING,
        **({"energy": "layer_path"} if layer_path else {}),  # absent for kept u: the caches of before stay valid
        **{section: scene.values[section] for section in ("units", "hydro", "gravity", "timestep", "eos")},
        "run": {k: scene.run.__dict__[k] for k in ("backend", "precision", "device")},
    }
    h.update(json.dumps(recipe, sort_keys=True, default=str).encode())
    for name in ARRAYS:
        h.update(np.ascontiguousarray(getattr(body, name)).tobytes())
    return h.hexdigest()[:24]


def settle_body(scene, role: str, body, radius: float, crossings: float, path_energy=None):
    """The body settled (from the cache when it is there), at rest in its centre-of-mass
    frame, and lines for the run log.  path_energy(density, material_id) -> u, in code
    units, if given: after every step each particle takes that u (settle_energy =
    "layer_path"); else each keeps its own."""
    from .initial_conditions import InitialConditions
    from .simulation import Simulation

    path = cache_folder() / f"{role}_{cache_key(scene, role, body, crossings, path_energy is not None)}.hdf5"
    names = kept_arrays(scene)
    unreadable = []
    if path.is_file():
        try:
            with h5py.File(path, "r") as f:
                arrays = {name: f[name][()] for name in names}
                line = f"{role}: settled state from the cache {path} ({f.attrs['summary']})"
            return InitialConditions(**arrays), [line]
        except (OSError, KeyError, ValueError) as error:  # damaged: settled again and rewritten
            unreadable = [f"{role}: the cached {path} does not read ({str(error).splitlines()[0]}): settled again"]
    started = time.perf_counter()
    simulation = Simulation(scene, initial=body, fixed_internal_energy=True)
    c = simulation.particles("sound_speed", "mass")
    crossing_time = radius / float(np.average(c["sound_speed"], weights=c["mass"]))
    simulation.external = ExternalParams(linear_force=0.0, damping=DAMPING / crossing_time)
    end = crossings * crossing_time
    # a progress bar on a terminal only (disable=None): settling takes minutes, then is cached
    bar_format = "{desc}: {percentage:3.0f}%|{bar}| {n:.3g}/{total:.3g} [time] [{elapsed}<{remaining}]"
    with tqdm(
        total=end,
        desc=f"settling the {role} (once; then cached)",
        file=sys.stderr,
        disable=None,
        mininterval=0.5,
        bar_format=bar_format,
    ) as bar:
        while simulation.time < end:
            report = simulation.step(min(simulation.dt, end - simulation.time))
            if path_energy is not None:
                state = simulation.backend.get_arrays("density", "material_id")
                u = path_energy(state["density"], state["material_id"])
                simulation.backend.set_arrays(internal_energy=u, internal_energy_predicted=u)
            bar.update(report.dt)
    p = simulation.particles(*names)
    weights = p["mass"] / p["mass"].sum()
    v_rms = float(np.sqrt(weights @ np.sum(p["velocity"] ** 2, axis=1)))
    v_esc = (
        float(np.sqrt(2.0 * simulation.gravity.constant * p["mass"].sum() / radius))
        if simulation.gravity
        else float("nan")
    )
    summary = (
        f"{crossings:g} crossing times of {crossing_time:.4g} [time] in {simulation.step_count} steps, "
        f"{time.perf_counter() - started:.1f} s; v_rms = {v_rms / v_esc:.2e} v_esc at the end"
    )
    p["position"] = p["position"] - weights @ p["position"]
    p["velocity"] = np.zeros_like(p["velocity"])
    try:  # the cache only saves time: a run goes on without it
        path.parent.mkdir(parents=True, exist_ok=True)
        with atomic_path(path) as temporary, h5py.File(temporary, "w") as f:
            for name in names:
                f.create_dataset(name, data=p[name])
            f.attrs["summary"] = summary
    except (OSError, StorageError) as error:
        return InitialConditions(**p), [*unreadable, f"{role}: settled, {summary}; not cached ({error})"]
    return InitialConditions(**p), [*unreadable, f"{role}: settled, {summary}; cached in {path}"]
