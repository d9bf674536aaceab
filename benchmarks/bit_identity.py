"""Bit-identity of a refactoring: every particle array after a few steps of the cross-check
scenes, saved at one commit and compared, bit for bit, at another.

    python benchmarks/bit_identity.py save /tmp/before --backend taichi     # at the old commit
    python benchmarks/bit_identity.py compare /tmp/before --backend taichi  # at the new one

A refactoring that only moves code must leave every bit of every array as it was: compare
prints each array that differs with its largest difference and exits 1 if any does.

--no-fast-math compiles the Taichi kernels without fast math (for both runs).  With it
(Taichi's default, which the batch loops need to vectorise their sums), LLVM may reassociate
a sum differently once the same code is inlined into another function, so code that is
moved, not changed, can differ in the last bit; without it, it cannot.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import sim
from kernels.arrays import ALL_ARRAYS

CASES = {
    "impact-f32": ("scenes/impact.toml", {"initial_conditions.particles": 2000, "run.precision": "f32"}, 5),
    "impact-f64": ("scenes/impact.toml", {"initial_conditions.particles": 2000, "run.precision": "f64"}, 5),
    "toy_star": ("scenes/toy_star.toml", {"initial_conditions.particles": 1000}, 5),
    "sod_periodic": ("scenes/verify/sod.toml", {}, 5),
    "rocky-f64": ("scenes/rocky_impact.toml", {"initial_conditions.particles": 2000, "run.precision": "f64"}, 3),
}


def run_case(name: str, backend: str) -> dict[str, np.ndarray]:
    scene_file, overrides, steps = CASES[name]
    simulation = sim.Simulation(sim.load_scene(scene_file, {**overrides, "run.backend": backend}))
    for _ in range(steps):
        simulation.step()
    arrays = simulation.backend.get_arrays(*ALL_ARRAYS)
    order = np.argsort(arrays["id"], kind="stable")
    return {key: value[order] for key, value in arrays.items()}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("action", choices=["save", "compare"])
    parser.add_argument("folder", type=Path)
    parser.add_argument("--backend", default="taichi")
    parser.add_argument("--case", action="append", choices=list(CASES), help="default: all")
    parser.add_argument("--no-fast-math", action="store_true", help="Taichi kernels compiled without fast math")
    args = parser.parse_args()
    if args.no_fast_math:
        import taichi as ti

        init = ti.init
        ti.init = lambda **options: init(fast_math=False, **options)
    args.folder.mkdir(parents=True, exist_ok=True)
    differing = 0
    for name in args.case or CASES:
        arrays = run_case(name, args.backend)
        path = args.folder / f"{name}-{args.backend}{'-exact' if args.no_fast_math else ''}.npz"
        if args.action == "save":
            np.savez(path, **arrays)
            print(f"{name}: saved {len(arrays)} arrays to {path}")
            continue
        saved = np.load(path)
        bad = [key for key in saved.files if not np.array_equal(saved[key], arrays[key], equal_nan=True)]
        for key in bad:
            diff = np.max(np.abs(saved[key].astype(np.float64) - arrays[key].astype(np.float64)))
            print(f"{name}: {key} differs (max |difference| {diff:.3g})")
        print(f"{name}: {'identical' if not bad else f'{len(bad)} arrays differ'} ({len(saved.files)} compared)")
        differing += len(bad)
    return 1 if differing else 0


if __name__ == "__main__":
    sys.exit(main())
