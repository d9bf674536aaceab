"""Per-stage time of the impact scene on several backends, side by side, from the same
initial state (same scene and seed), at 1e5 particles on the CPU by default.

    python benchmarks/backends.py                       # taichi and warp, 1e5, f32
    python benchmarks/backends.py --n 20000 --device cuda

Warp runs CPU kernels on one thread and Taichi on all cores, so on the CPU the ratio
measures that as much as the code; on CUDA both are first-class.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from step import CATEGORIES, benchmark  # noqa: E402


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--n", type=int, default=100_000)
    parser.add_argument("--backends", default="taichi,warp")
    parser.add_argument("--steps", type=int, default=2)
    parser.add_argument("--precision", default="f32", choices=["f32", "f64"])
    parser.add_argument("--device", default="cpu", choices=["cpu", "cuda"])
    args = parser.parse_args()
    backends = args.backends.split(",")
    results = [benchmark(args.n, args.steps, args.precision, b, 0, [f"run.device={args.device}"]) for b in backends]
    rows = [*CATEGORIES, "logging"]
    print(
        f"N = {args.n}, {args.precision}, {args.device}, seconds per step ({args.steps} timed steps after one warm-up)"
    )
    print(f"| stage | {' | '.join(backends)} | {backends[1]} / {backends[0]} |")
    print("|---|" + "---|" * (len(backends) + 1))
    for row in rows:
        times = [r["stage_s"][row] for r in results]
        ratio = times[1] / times[0] if times[0] > 0 else float("nan")
        print(f"| {row} | {' | '.join(f'{t:.4f}' for t in times)} | {ratio:.2f} |")
    steps = [r["step_s"] for r in results]
    print(f"| step | {' | '.join(f'{t:.4f}' for t in steps)} | {steps[1] / steps[0]:.2f} |")
    rates = " | ".join(f"{r['particle_steps_per_s']:.3e}" for r in results)
    print(f"| particle-steps/s | {rates} | |")
    threads = ", ".join(
        f"{r['backend']} {1 if r['backend'] == 'warp' and args.device == 'cpu' else r['threads']}" for r in results
    )
    print(f"\nthreads: {threads}; {results[0]['machine']}, commit {results[0]['commit']}")


if __name__ == "__main__":
    main()
