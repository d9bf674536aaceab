"""The memory estimate (sim/memory.py) against the measured peak resident set of real runs:
``planetsim run SCENE --steps 2 --quiet --no-recording --set ...`` in a child process each,
one at a time, its peak read from that child's rusage (sim.memory.measure_run).

    python benchmarks/memory_estimate.py                         # every configuration at 1e5 and 1e6
    python benchmarks/memory_estimate.py --n 1e4 1e5 3e5 --configs impact plummer

A configuration is a scene and its overrides; N is set through the key that sets the
particle count (for the lattice problems the resolution or spacing nearest to N; the
table gives the count the scene gets).  Planets settle for 0.02 sound-crossing times
instead of the scene's 4, in a fresh settling cache: the settling run's memory does not
depend on how long it runs, its time does.  The estimate is meant to lie between 1 and
1.5 times the measured peak from 1e5 particles on.
"""

from __future__ import annotations

import argparse
import math
import sys
import tempfile
import time
from datetime import UTC, datetime

from common import ROOT, commit, log, machine, print_table

from sim import memory
from sim.scene import load_scene

IMPACT, ROCKY = "scenes/impact.toml", "scenes/rocky_impact.toml"
PLUMMER, SEDOV, NOH = "scenes/verify/plummer.toml", "scenes/verify/sedov.toml", "scenes/verify/noh.toml"
SHORT_SETTLING = ["initial_conditions.settle_crossings=0.02"]

# name -> (scene, overrides, what it runs, MPI ranks, with a recording)
CONFIGURATIONS = {
    "impact": (IMPACT, [], "gas, hydro + tree, f32", 1, False),
    "impact-f64": (IMPACT, ["run.precision=f64"], "gas, hydro + tree, f64", 1, False),
    "impact-fmm": (IMPACT, ["gravity.method=fmm"], "gas, hydro + fmm, f32", 1, False),
    "impact-individual": (IMPACT, ["timestep.individual=true"], "gas, hydro + tree, individual steps, f32", 1, False),
    "impact-recording": (IMPACT, [], "gas, hydro + tree, f32, with the recording", 1, True),
    "rocky": (ROCKY, SHORT_SETTLING, "Tillotson planets settled, hydro + tree, f32", 1, False),
    "rocky-f64": (ROCKY, [*SHORT_SETTLING, "run.precision=f64"], "Tillotson planets settled, f64", 1, False),
    "plummer": (PLUMMER, [], "gravity only (tree), f64", 1, False),
    "plummer-f32": (PLUMMER, ["run.precision=f32"], "gravity only (tree), f32", 1, False),
    "sedov": (SEDOV, [], "hydro only, periodic box, f64", 1, False),
    "sedov-f32": (SEDOV, ["run.precision=f32"], "hydro only, periodic box, f32", 1, False),
    "noh": (NOH, [], "hydro only, open sphere, f64", 1, False),
    "impact-domains-2": (IMPACT, [], "gas, f32, 2 MPI ranks, domains", 2, False),
    "impact-replicated-2": (IMPACT, ["run.decomposition=replicated"], "gas, f32, 2 MPI ranks, replicated", 2, False),
}
DEFAULT_CONFIGS = [name for name in CONFIGURATIONS if "-2" not in name]


def count_override(scene_path: str, n: float) -> str:
    """The --set that gives the scene about n particles."""
    if scene_path == SEDOV:
        return f"initial_conditions.resolution={max(2, round(n ** (1 / 3)))}"
    if scene_path == NOH:
        radius = load_scene(ROOT / NOH).initial_conditions.radius
        return f"initial_conditions.spacing={radius * (4 * math.pi / 3 / n) ** (1 / 3):.4g}"
    return f"initial_conditions.particles={round(n)}"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--n", type=float, nargs="+", default=[1e5, 1e6], help="particle counts (default 1e5 1e6)")
    parser.add_argument(
        "--configs", nargs="+", default=DEFAULT_CONFIGS, choices=list(CONFIGURATIONS), metavar="NAME",
        help=f"configurations (default: all but the MPI ones); one of {', '.join(CONFIGURATIONS)}",
    )  # fmt: skip
    parser.add_argument("--steps", type=int, default=2, help="steps per run (default 2)")
    parser.add_argument(
        "--cold", action="store_true", help="each run with an empty Taichi kernel cache (its compile transient counted)"
    )
    args = parser.parse_args()

    command = "python benchmarks/memory_estimate.py " + " ".join(sys.argv[1:])
    started = time.perf_counter()
    rows = []
    for name in args.configs:
        scene_path, overrides, what, ranks, recording = CONFIGURATIONS[name]
        for n in args.n:
            sets = [count_override(scene_path, n), *overrides]
            scene = load_scene(ROOT / scene_path, sets)
            estimated = memory.estimate(scene, ranks, recording=recording)
            log(f"{name} N = {estimated.particles}: estimate {estimated.peak_bytes / 1e6:.0f} MB")
            with tempfile.TemporaryDirectory(prefix="planetsim-caches-") as caches:  # settle afresh every time
                env = {"PLANETSIM_CACHE": f"{caches}/settled"}
                if args.cold:
                    env["TI_OFFLINE_CACHE_FILE_PATH"] = f"{caches}/taichi"
                measured = memory.measure_run(
                    scene_path, sets, steps=args.steps, recording=recording, ranks=ranks, env=env, cwd=ROOT
                )
            if measured.returncode != 0:
                raise SystemExit(
                    f"{name} at N = {estimated.particles} exited {measured.returncode}:\n{measured.output}"
                )
            rows.append([
                name, what, estimated.particles, round(measured.peak_bytes / 1e6), round(estimated.peak_bytes / 1e6),
                round(estimated.peak_bytes / measured.peak_bytes, 2), round(measured.wall_s, 1),
            ])  # fmt: skip
    date = datetime.now(UTC).strftime("%Y-%m-%d")
    cache = "an empty Taichi kernel cache in each run" if args.cold else "Taichi's kernel cache as it was"
    print(f"`{command}` ({date}, commit {commit()}, {machine()}, {cache}; {time.perf_counter() - started:.0f} s)\n")
    print_table(
        ["configuration", "runs", "N", "measured peak [MB]", "estimate [MB]", "estimate / measured", "run [s]"], rows
    )


if __name__ == "__main__":
    main()
