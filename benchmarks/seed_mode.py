"""The seed paper's configuration against planetsim's default on the impact scene, same N,
in particle-steps per second per thread beside the paper's 7.2e3 (3e6 particles, 419 s per
step on 1 thread).

    python benchmarks/seed_mode.py                         # 1e5 particles, 1 thread
    python benchmarks/seed_mode.py --n 1000000 --threads 2
    python benchmarks/seed_mode.py --neighbours 200        # a cheaper seed mode

Seed mode (docs/methods.md: hydro.adaptive = false): the paper's Gaussian kernel (hydro.kernel =
gaussian, support hydro.gaussian_cutoff x H_paper) with one fixed smoothing length for all
particles (hydro.smoothing_length), chosen on the initial conditions so that the mean
neighbour count is --neighbours (the paper's ~1850; less where the support is not small
against the planets).  The default: Wendland C2,
h solved per particle at eta = 1.2348 (~57 neighbours).  Gravity is the same in both
(the scene's theta and quadrupoles).  Each configuration runs in its own process.
"""

from __future__ import annotations

import argparse

import numpy as np
from common import PAPER, add_run_options, impact_initial_conditions, print_table, step_json


def fixed_smoothing_length(n: int, neighbours: float, cutoff: float, overrides: list[str]) -> float:
    """One h whose Gaussian support holds `neighbours` particles (itself included) on
    average over the initial conditions, from the distances of 128 random particles to all."""
    from kernels.smoothing_kernels import get_kernel

    ic, _, _ = impact_initial_conditions(n, overrides)
    x = ic.position
    keep = min(len(x), int(8 * neighbours))  # the nearest distances of each sampled particle
    sample = np.random.default_rng(3).choice(len(x), min(len(x), 128), replace=False)
    nearest = np.sort([np.partition(np.linalg.norm(x - x[i], axis=1), keep - 1)[:keep] for i in sample], axis=1)

    def mean_count(support: float) -> float:
        return float(np.mean([np.searchsorted(d, support, side="right") for d in nearest]))

    low, high = 0.0, float(nearest[:, -1].min())
    for _ in range(50):  # bisection: the mean count grows with the support
        middle = 0.5 * (low + high)
        low, high = (middle, high) if mean_count(middle) < neighbours else (low, middle)
    return high / get_kernel("gaussian", cutoff).gamma


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--n", type=int, default=100_000)
    parser.add_argument("--threads", type=int, default=1, help="the paper's figure is for 1 thread; 0: all cores")
    parser.add_argument("--neighbours", type=float, default=PAPER["neighbours"], help="seed mode's mean neighbours")
    parser.add_argument("--gaussian-cutoff", type=float, default=3.0, help="hydro.gaussian_cutoff in seed mode")
    add_run_options(parser)
    args = parser.parse_args()
    h = fixed_smoothing_length(args.n, args.neighbours, args.gaussian_cutoff, args.set)
    seed = ["hydro.kernel=gaussian", f"hydro.gaussian_cutoff={args.gaussian_cutoff}", "hydro.adaptive=false",
            f"hydro.smoothing_length={h:.6g}"]  # fmt: skip
    configurations = {"planetsim default": [], "seed mode": seed}
    results = {
        name: step_json(
            args.n,
            steps=args.steps,
            threads=args.threads,
            precision=args.precision,
            backend=args.backend,
            overrides=[*overrides, *args.set],
        )  # fmt: skip
        for name, overrides in configurations.items()
    }
    paper = PAPER["particle_steps_per_s_per_thread"]
    rows = [["paper (Kashi et al. 2022)", PAPER["particles"], PAPER["threads"], PAPER["neighbours"],
             PAPER["gravity_terms"], PAPER["step_s"], PAPER["particles"] / PAPER["step_s"], paper, 1.0]]  # fmt: skip
    for name, r in results.items():
        per_thread = r["particle_steps_per_s"] / r["threads"]
        rows.append([name, r["particles"], r["threads"], r["neighbours_mean"], r["gravity_interactions_per_particle"],
                     r["step_s"], r["particle_steps_per_s"], per_thread, per_thread / paper])  # fmt: skip
    first = next(iter(results.values()))
    print_table(
        ["configuration", "N", "threads", "neighbours per particle", "gravity interactions per particle", "step [s]",
         "particle-steps/s", "particle-steps/s per thread", "per thread / paper"],
        rows,
        f"Seed mode: Gaussian kernel (cutoff {args.gaussian_cutoff:g}), fixed h = {h:.4g} for every particle; "
        f"{args.backend} {args.precision}, {args.steps} timed steps; {first['machine']}, commit {first['commit']}",
    )  # fmt: skip
    names = list(results)
    print_table(
        ["stage", *(f"{name} [s]" for name in names)],
        [[stage, *(results[name]["stage_s"][stage] for name in names)] for stage in first["stage_s"]],
        "Seconds per step, by stage",
    )


if __name__ == "__main__":
    main()
