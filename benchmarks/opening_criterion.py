"""Two opening criteria (or gravity methods) timed side by side: the gravity of the
impact's initial conditions with each setting in turn, repeated, so that all see the same
machine load.

    python benchmarks/opening_criterion.py --n 1000000 --repeats 5
    python benchmarks/opening_criterion.py --settings 0.7:1:tree 0.5:1:fmm

Settings are given as THETA:GUARD[:METHOD] (GUARD 1: s/(d - delta) < theta, the default;
0: the paper's s/d < theta; METHOD tree, the default, or fmm, whose theta bounds
(r_A + r_B)/d and which has no guard).  Prints per setting the best and median time of the
tree build and the walk (and, for the fmm, its evaluation) together, and the interactions
per particle.  The accuracy of each setting is
gravity_vs_pytreegrav.py's table; this script only decides between settings of equal
accuracy by their cost.
"""

from __future__ import annotations

import argparse
import sys
import time
from dataclasses import replace

import numpy as np
from common import IMPACT_SCENE, commit, machine, markdown_table  # (common puts the simulator on sys.path)

import sim


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--n", type=int, default=1_000_000)
    parser.add_argument("--settings", nargs="+", default=["0.7:1", "0.65:0"], help="THETA:GUARD[:METHOD]")
    parser.add_argument("--repeats", type=int, default=5)
    args = parser.parse_args()
    scene = sim.load_scene(IMPACT_SCENE, [f"initial_conditions.particles={args.n}", 'run.precision="f32"'])
    simulation = sim.Simulation(scene)
    backend = simulation.backend
    settings = []
    for text in args.settings:
        theta, guard, method = (text.split(":") + ["tree"])[:3]
        settings.append(replace(simulation.gravity, theta=float(theta), offset_guard=guard == "1", method=method))
    times = {k: [] for k in range(len(settings))}
    interactions = {}
    for repeat in range(args.repeats + 1):  # the first round compiles
        for k, gravity in enumerate(settings):
            start = time.perf_counter()
            backend.build_tree(gravity)
            stats = backend.gravity(gravity)
            if repeat:
                times[k].append(time.perf_counter() - start)
            interactions[k] = stats["interactions_mean"]
        print(f"  round {repeat}", file=sys.stderr)
    print(f"Gravity (tree build and walk), impact initial conditions, N = {args.n}, taichi f32, "
          f"{args.repeats} alternating rounds; {machine()}, commit {commit()}\n")  # fmt: skip
    rows = []
    for k, gravity in enumerate(settings):
        rows.append([
            gravity.method, f"{gravity.theta:g}",
            "(r_A + r_B)/d" if gravity.method == "fmm" else "s/(d - delta)" if gravity.offset_guard else "s/d",
            f"{min(times[k]):.3f}",
            f"{np.median(times[k]):.3f}", f"{interactions[k]:.4g}",
        ])  # fmt: skip
    columns = ["method", "theta", "used when ... < theta", "best [s]", "median [s]", "interactions per particle"]
    print(markdown_table(columns, rows))


if __name__ == "__main__":
    main()
