"""What a sweep costs beyond its runs, and runs per hour on 1 and 2 workers.

The same points are run in fresh folders, with the bodies settled and the kernels
compiled beforehand (a shared settling cache and Taichi's own cache, so no way pays for
them):

1. one after another by hand: ``planetsim run`` then ``planetsim analyse`` per point, the
   commands a sweep's worker runs (the baseline), before the sweeps and again after them;
2. ``planetsim sweep --workers 1``: the same work through Dask, one run at a time;
3. ``planetsim sweep --workers 2``: two runs at a time, one thread each.

The overhead is (2) against the mean of (1), the goal <= 5%; runs per hour from (2) and (3).

    python benchmarks/sweep_overhead.py                      # 4 points at 4000 particles to t = 6
    python benchmarks/sweep_overhead.py --points 6 --particles 10000 --t-end 8
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from datetime import UTC, datetime
from pathlib import Path

from common import ROOT, commit, machine, print_table

SCENE = ROOT / "scenes" / "rocky_impact.toml"


def sweep_text(points: int, particles: int, t_end: float) -> str:
    return f"""[sweep]
scene = "{SCENE}"
name = "overhead"
threads = 1

[set]
initial_conditions.particles = {particles}

[axes]
initial_conditions.speed = {{ from = 1.0, to = 1.5, count = {points} }}

[stop]
t_end = {t_end}
"""


def planetsim(*arguments, env) -> None:
    subprocess.run(
        [sys.executable, "-m", "sim", *map(str, arguments)],
        check=True,
        env=env,
        cwd=ROOT,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--points", type=int, default=4)
    parser.add_argument("--particles", type=int, default=4000)
    parser.add_argument("--t-end", type=float, default=6.0)
    args = parser.parse_args()
    sys.path.insert(0, str(ROOT))
    from sim.campaign.sweepfile import load_sweep
    from sim.campaign.tasks import set_options

    work = Path(tempfile.mkdtemp(prefix="planetsim-sweep-overhead-"))
    env = {**os.environ, "PLANETSIM_CACHE": str(work / "cache")}
    path = work / "overhead.toml"
    path.write_text(sweep_text(args.points, args.particles, args.t_end))
    sweep = load_sweep(path)
    print(f"{machine()}; commit {commit()}; {args.points} points at {args.particles} particles to t = {args.t_end:g}")
    # the bodies settled and the kernels compiled (Taichi's cache: the same thread count) once, for every way
    warm = {**sweep.overrides(sweep.points[0]), "run.threads": 1}
    planetsim(
        "run", SCENE, "--out", work / "warm", "--steps", "1", "--no-recording", "--quiet", *set_options(warm), env=env
    )

    def by_hand(folder: Path) -> float:
        started = time.perf_counter()
        for k, point in enumerate(sweep.points):
            out = folder / f"p{k:03d}"
            overrides = {**sweep.overrides(point), "run.threads": 1}
            planetsim(
                "run",
                SCENE,
                "--out",
                out,
                "--quiet",
                "--no-recording",
                "--t-end",
                repr(args.t_end),
                "--checkpoint-every",
                "10m",
                *set_options(overrides),
                env=env,
            )
            planetsim("analyse", out, "--quiet", env=env)
        return time.perf_counter() - started

    def swept(workers: int) -> float:
        started = time.perf_counter()
        planetsim(
            "sweep", path, "--out", work / f"sweep_{workers}", "--workers", workers, "--quiet", "--no-report", env=env
        )
        return time.perf_counter() - started

    # by hand before and after the sweeps, so that a drift of the machine's speed shows
    first = by_hand(work / "by_hand_1")
    one, two = swept(1), swept(2)
    second = by_hand(work / "by_hand_2")
    by_hand_s = 0.5 * (first + second)
    rows = [
        ("one after another, by hand (before the sweeps)", 1, first),
        ("one after another, by hand (after them)", 1, second),
        ("planetsim sweep --workers 1", 1, one),
        ("planetsim sweep --workers 2", 2, two),
    ]
    table = [
        [name, str(workers), f"{seconds:.1f}", f"{seconds / by_hand_s:.3f}", f"{args.points / seconds * 3600:.0f}"]
        for name, workers, seconds in rows
    ]
    print_table(["way", "runs at a time", "wall [s]", "against the mean by hand", "runs per hour"], table)
    print(
        f"\nsweep overhead on 1 worker against the mean by hand: {100 * (one / by_hand_s - 1.0):+.1f}% "
        f"(goal <= 5%); 2 workers: {one / two:.2f}x the runs per hour of 1 ({datetime.now(UTC):%Y-%m-%d})"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
