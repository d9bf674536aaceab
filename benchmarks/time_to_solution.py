"""Time to solution: the wall time to run a scene to its end, with the conservation it kept.

    python benchmarks/time_to_solution.py                                # impact scene, 1e5 and 1e6
    python benchmarks/time_to_solution.py --n 100000 --max-wall 3600     # the whole run, if it fits
    python benchmarks/time_to_solution.py --scene scenes/rocky_impact.toml --n 100000

Each size runs in this process from its initial conditions (kernels compiled first, by a
run of one step, so that the wall time is the run's).  A run that reaches its scene's
t_end reports the measured wall time; one stopped by --max-wall reports the time it
reached and an estimate of the whole run, wall x t_end / t (the mean step so far, which
the contact of an impact, where steps shrink, makes an underestimate; said in the table).
Each N runs with global and with individual time steps (--steps), one after the other.
Printed per run: particles, time steps, steps (big steps with individual time steps),
particle updates per particle (the active particles summed over sub-steps; every particle
at every global step), simulated time reached, wall seconds, particle updates per wall
second, max |dE/E| over the
steps, |dp| / sum m|v| and |dL| / sum m|x x v| at the end.  Times are wall seconds on this
machine; compare runs made side by side in one invocation.
"""

from __future__ import annotations

import argparse
import sys
import time

import numpy as np
from common import IMPACT_SCENE, commit, machine, markdown_table  # (common puts the simulator on sys.path)

import sim


def conservation_scales(simulation) -> tuple[float, float]:
    """sum m |v| and sum m |x x v| of the current state, the scales of momentum and angular momentum errors."""
    p = simulation.particles("position", "velocity", "mass")
    x, v, m = (p[k].astype(np.float64) for k in ("position", "velocity", "mass"))
    return float(np.sum(m * np.linalg.norm(v, axis=1))), float(np.sum(m * np.linalg.norm(np.cross(x, v), axis=1)))


def run_to_end(scene_path: str, n: int, overrides: list[str], max_wall: float) -> dict:
    """One run from t = 0 to the scene's t_end, or until max_wall seconds have passed."""
    settings = [f"initial_conditions.particles={n}", *overrides]
    sim.Simulation(sim.load_scene(scene_path, settings)).step()  # compiles every kernel this scene uses
    scene = sim.load_scene(scene_path, settings)
    simulation = sim.Simulation(scene)
    start_values = simulation.diagnostics()
    momentum_scale, angular_scale = conservation_scales(simulation)
    e0 = start_values["E_tot"]
    worst_energy = 0.0
    t_end = scene.run.t_end
    start = time.perf_counter()
    last_print = start
    updates = 0
    while simulation.time < t_end and time.perf_counter() - start < max_wall:
        updates += simulation.step(min(simulation.dt, t_end - simulation.time)).updates
        worst_energy = max(worst_energy, abs(simulation.diagnostics()["E_tot"] - e0) / abs(e0))
        if time.perf_counter() - last_print > 60:
            last_print = time.perf_counter()
            print(f"  n = {n}: step {simulation.step_count}, t = {simulation.time:.4g} of {t_end:g}, "
                  f"{last_print - start:.0f} s", file=sys.stderr)  # fmt: skip
    wall = time.perf_counter() - start
    end = simulation.diagnostics()
    dp = np.linalg.norm([end[k] - start_values[k] for k in ("p_x", "p_y", "p_z")])
    dL = np.linalg.norm([end[k] - start_values[k] for k in ("L_x", "L_y", "L_z")])
    finished = simulation.time >= t_end
    return {
        "particles": simulation.n,
        "time steps": "individual" if scene.timestep.individual else "global",
        "steps": simulation.step_count,
        "updates / n": f"{updates / simulation.n:.4g}",
        "t reached": f"{simulation.time:.4g} of {t_end:g}",
        "wall [s]": f"{wall:.1f}",
        "to t_end [s]": f"{wall:.1f}" if finished else f"~{wall * t_end / simulation.time:.3g} (estimate)",
        "updates / s": f"{updates / wall:.3g}",
        "max \\|dE/E\\|": f"{worst_energy:.2e}",
        "\\|dp\\| / sum m\\|v\\|": f"{dp / momentum_scale:.2e}",
        "\\|dL\\| / sum m\\|x x v\\|": f"{dL / angular_scale:.2e}",
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scene", default=str(IMPACT_SCENE))
    parser.add_argument("--n", type=int, nargs="+", default=[100_000, 1_000_000], help="particle counts")
    parser.add_argument("--max-wall", type=float, default=600.0, help="stop a run after this many wall seconds")
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="a scene key for every run")
    parser.add_argument(
        "--steps", nargs="+", choices=("global", "individual"), default=["global", "individual"],
        help="the time-step schemes to run, one after the other for each N (default both)",
    )  # fmt: skip
    args = parser.parse_args()
    rows = []
    for n in args.n:
        for scheme in args.steps:
            print(f"time to solution: {args.scene}, {n} particles, {scheme} steps", file=sys.stderr)
            settings = [*args.set, f"timestep.individual={'true' if scheme == 'individual' else 'false'}"]
            rows.append(run_to_end(args.scene, n, settings, args.max_wall))
    print(f"Time to solution, {args.scene} {' '.join(args.set)}; {machine()}, commit {commit()}\n")
    print(markdown_table(list(rows[0]), [list(r.values()) for r in rows]))


if __name__ == "__main__":
    main()
