"""How much individual time steps can save on a scene: the spread of the particles' own steps.

    python benchmarks/time_bins.py                                  # impact, 1e5, t = 0 to 2.5
    python benchmarks/time_bins.py --n 1000000 --times 0 1 2

Runs the scene with global steps and, at each of --times, bins every particle's own step
(kernels.host_steps.particle_timesteps) by powers of two from the shortest.  The update
ratio N x 2^(deepest bin) / sum 2^(bin) is how many fewer particle updates individual steps
need than global ones at that moment, before the limiter (which only shortens steps) and
before any fixed cost per sub-step: an upper bound on their gain.
"""

from __future__ import annotations

import argparse
import sys

import numpy as np
from common import IMPACT_SCENE, commit, machine, markdown_table  # (common puts the simulator on sys.path)

import sim
from kernels.arrays import TIMESTEP_ARRAYS
from kernels.host_steps import particle_timesteps


def own_steps(simulation) -> np.ndarray:
    ts = simulation.scene.timestep
    return particle_timesteps(
        simulation.backend.get_arrays(*TIMESTEP_ARRAYS), cfl=ts.cfl, acceleration_factor=ts.acceleration_factor,
        hydro=simulation.hydro is not None, softening=simulation.gravity.softening if simulation.gravity else 0.0,
        kernel_gamma=simulation.kernel_gamma,
    )  # fmt: skip


def spread(simulation) -> list:
    """A table row: the time, the particles per bin (shortest first) and the update ratio."""
    dt = own_steps(simulation)
    dt = dt[np.isfinite(dt)]
    bins = np.floor(np.log2(dt / dt.min()) + 1e-12).astype(np.int64)
    ratio = len(dt) / np.sum(2.0 ** (-bins))
    counts = ", ".join(str(c) for c in np.bincount(bins))
    return [f"{simulation.time:.3g}", f"{simulation.step_count}", f"{dt.min():.3e}", counts, f"{ratio:.2f}"]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scene", default=str(IMPACT_SCENE))
    parser.add_argument("--n", type=int, default=100_000, help="particles")
    parser.add_argument("--times", type=float, nargs="+", default=[0.0, 0.5, 1.0, 1.5, 2.0, 2.5])
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="a scene key")
    args = parser.parse_args()
    scene = sim.load_scene(args.scene, [f"initial_conditions.particles={args.n}", *args.set])
    simulation = sim.Simulation(scene)
    rows = []
    for stop in sorted(args.times):
        while simulation.time < stop:
            simulation.step(min(simulation.dt, stop - simulation.time))
        rows.append(spread(simulation))
        print(f"  t = {simulation.time:.4g}: update ratio {rows[-1][-1]}", file=sys.stderr)
    print(
        f"Own time steps, {args.scene} with {args.n} particles {' '.join(args.set)}; {machine()}, commit {commit()}\n"
    )
    header = ["t", "global steps", "shortest step", "particles per bin (shortest first)", "update ratio"]
    print(markdown_table(header, rows))


if __name__ == "__main__":
    main()
