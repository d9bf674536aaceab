"""Per-stage time of one step of a scene (default the gaseous impact), and particle-steps per second.

    python benchmarks/step.py                      # 1e5 and 1e6 particles, f32, 3 steps each
    python benchmarks/step.py --n 1000000 --json   # one JSON object per size
    python benchmarks/step.py --scene scenes/rocky_impact.toml --n 100000
    python benchmarks/step.py --scene scenes/verify/interface.toml --n 0 --set initial_conditions.resolution=20

Stages follow the paper's categories: grid initialisation (sort + grid), density, the
equation of state, tree build, gravity, SPH forces, integration, plus logging (diagnostics,
reading the arrays back and one recording frame; ``--no-recording`` leaves the frame out).
Also printed: candidates visited per true neighbour in the density and force passes, and
gravity interactions per particle.
Also: peak resident memory (bytes, and bytes per particle; run one size per process for a
per-size figure: ru_maxrss is the peak of the whole process), set-up time (initial
conditions, backend, kernels compiled, forces at t = 0), the first step's time and the
time from process start to the end of the first step.
Times are wall seconds on this machine; compare ratios measured in one run.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import sys
import tempfile
import time
from collections import defaultdict
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from common import commit, cpu_model, machine, peak_rss_bytes, process_age_s  # noqa: E402

import sim  # noqa: E402


def recording_or_none(path: Path, record: bool):
    """A Rerun recording at path, or (record=False) a context that gives None."""
    if not record:
        return contextlib.nullcontext()
    from viewer import Recording

    return Recording(path)


CATEGORIES = {  # paper category: simulator stages
    "grid": ("sort", "grid"),
    "density": ("density",),
    "eos": ("eos",),
    "tree_build": ("tree",),
    "gravity": ("gravity",),
    "sph_forces": ("sph_forces", "external"),
    "integration": ("integration",),
}


def benchmark(
    n: int, steps: int, precision: str, backend: str, threads: int, overrides: list[str], record: bool = True,
    scene_path: Path = ROOT / "scenes/impact.toml",
) -> dict:  # fmt: skip
    """record=False leaves out the Rerun frame of each step (for machines without rerun-sdk)."""
    scene = sim.load_scene(scene_path, [
        *([f"initial_conditions.particles={n}"] if n else []), f"run.precision={precision}", f"run.backend={backend}", f"run.threads={threads}", *overrides,
    ])  # fmt: skip
    started = time.perf_counter()
    simulation = sim.Simulation(scene)
    setup = time.perf_counter() - started
    start = time.perf_counter()
    simulation.step()  # warm-up: kernels compiled, tables sized
    first_step = time.perf_counter() - start
    to_first_step = process_age_s()
    warm_time = simulation.time
    totals = defaultdict(float)
    logging_s = 0.0
    with tempfile.TemporaryDirectory() as tmp, recording_or_none(Path(tmp) / "bench.rrd", record) as recording:
        for _ in range(steps):
            report = simulation.step()
            for stage, seconds in report.stage_seconds.items():
                totals[stage] += seconds
            totals["wall"] += report.wall_s
            start = time.perf_counter()
            values = simulation.diagnostics()
            p = simulation.particles("position", "density")
            if recording is not None:
                recording.log_particles(simulation.step_count, simulation.time, p["position"], p["density"])
                recording.log_statistics(simulation.step_count, simulation.time, values)
            logging_s += time.perf_counter() - start
        start = time.perf_counter()
        if recording is not None:
            recording.flush()
        logging_s += time.perf_counter() - start
    per_step = {category: sum(totals[s] for s in stages) / steps for category, stages in CATEGORIES.items()}
    per_step["logging"] = logging_s / steps
    step_s = totals["wall"] / steps + per_step["logging"]
    stats = simulation.stage_stats
    return {
        "particles": simulation.n,
        "time_step": (simulation.time - warm_time) / steps,  # the mean dt of the timed steps [time]
        "backend": backend,
        "precision": precision,
        "threads": threads or os.cpu_count(),
        "steps_timed": steps,
        "setup_s": setup,
        "first_step_s": first_step,
        "time_to_first_step_s": to_first_step,  # process start to the end of the first step
        "stage_s": per_step,
        "step_s": step_s,
        "particle_steps_per_s": simulation.n / step_s,
        "density_candidates_per_neighbour": stats.get("density", {}).get("candidates_per_neighbour"),
        "force_candidates_per_neighbour": (
            stats.get("sph_forces", {}).get("candidates_mean", 0.0) / stats["density"]["neighbours_mean"]
        )
        if "density" in stats
        else None,
        "neighbours_mean": stats.get("density", {}).get("neighbours_mean"),
        "gravity_interactions_per_particle": stats.get("gravity", {}).get("interactions_mean"),
        "peak_rss_bytes": peak_rss_bytes(),  # of the process so far
        "bytes_per_particle": peak_rss_bytes() / simulation.n,
        "overrides": list(overrides),
        "scene": str(scene_path),
        "recording": record,
        "commit": commit(),
        "cores": os.cpu_count(),
        "cpu": cpu_model(),
        "machine": machine(),
    }


def print_table(results: list[dict]) -> None:
    columns = [*CATEGORIES, "logging"]
    print("seconds per step, by stage")
    print(f"{'N':>9} " + " ".join(f"{c:>11}" for c in columns) + f" {'step [s]':>9} {'part-steps/s':>13}")
    for r in results:
        print(
            f"{r['particles']:>9} "
            + " ".join(f"{r['stage_s'][c]:>11.4f}" for c in columns)
            + f" {r['step_s']:>9.3f} {r['particle_steps_per_s']:>13.3e}"
        )
    print()
    for r in results:
        print(
            f"N = {r['particles']}: {r['neighbours_mean']:.1f} neighbours, candidates per neighbour "
            f"{r['density_candidates_per_neighbour']:.2f} (density), {r['force_candidates_per_neighbour']:.2f} (forces); "
            f"{r['gravity_interactions_per_particle']:.0f} gravity interactions per particle; setup {r['setup_s']:.1f} s; "
            f"peak RSS {r['peak_rss_bytes'] / 2**20:.0f} MiB ({r['bytes_per_particle']:.0f} bytes per particle)"
        )
    r = results[0]
    print(
        f"\n{r['scene']}: {r['backend']} {r['precision']}, {r['threads']} threads, {r['machine']}, commit {r['commit']}"
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--scene", type=Path, default=ROOT / "scenes/impact.toml", help="scene file (default: the gaseous impact)"
    )
    parser.add_argument(
        "--n",
        type=int,
        nargs="+",
        default=[100_000, 1_000_000],
        help="particle counts (0: the scene's own size, for scenes sized by another key set with --set)",
    )
    parser.add_argument("--steps", type=int, default=3, help="timed steps per size (after one warm-up step)")
    parser.add_argument("--precision", default="f32", choices=["f32", "f64"])
    parser.add_argument("--backend", default="taichi")
    parser.add_argument("--threads", type=int, default=0, help="0: all cores")
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="extra scene overrides")
    parser.add_argument("--json", action="store_true", help="print one JSON object per size instead of the table")
    parser.add_argument(
        "--no-recording", action="store_true", help="leave out the Rerun frame per step (logging: diagnostics only)"
    )
    args = parser.parse_args()
    results = []
    for n in args.n:
        result = benchmark(
            n, args.steps, args.precision, args.backend, args.threads, args.set, not args.no_recording, args.scene
        )
        results.append(result)
        if args.json:
            print(json.dumps(result), flush=True)
        else:
            print(f"... N = {n}: {result['step_s']:.3f} s per step", file=sys.stderr, flush=True)
    if not args.json:
        print_table(results)


if __name__ == "__main__":
    main()
