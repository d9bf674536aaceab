"""Scaling over MPI ranks: the impact scene under ``mpiexec -n P``, one thread per rank.

    python benchmarks/mpi_scaling.py strong --n 1000000 --ranks 1 2     # same N, more ranks
    python benchmarks/mpi_scaling.py weak --per-rank 500000 --ranks 1 2  # N grows with the ranks
    python benchmarks/mpi_scaling.py volume --n 100000 --ranks 1 2 4 8   # bytes per rank per step

Each configuration is one ``mpiexec -n P python benchmarks/mpi_scaling.py worker ...`` (the
[mpi] extra's MPICH; P above the core count is oversubscribed, so only the volumes of those
runs mean anything).  A worker builds the scene on every rank, takes one warm-up step and
then times ``--steps`` steps; rank 0 prints one JSON object.

Per stage it reports the slowest rank's seconds per step (a step waits for it).  The shared
stages (density, SPH forces, gravity) include their exchange; of that time, ``waiting`` is
the wait for the slowest rank after a shared stage (load imbalance) and ``exchange`` the
Allgatherv of its outputs.  ``held / (N/P)``: the particles a rank holds, against its share.
Decomposition: run.decomposition (today: replicated, the seed paper's scheme).
"""

from __future__ import annotations

import argparse
import json
import shutil
import subprocess
import sys
from collections import defaultdict
from pathlib import Path

from common import BENCHMARKS, ROOT, commit, log, machine, print_table

STAGES = ("sort", "grid", "density", "eos", "sph_forces", "tree", "gravity", "integration")


def worker(args) -> None:
    sys.path.insert(0, str(ROOT))
    import sim
    from sim.parallel import world

    w = world()
    scene = sim.load_scene(ROOT / "scenes/impact.toml", [
        f"initial_conditions.particles={args.n}", f"run.precision={args.precision}", "run.threads=1", *args.set,
    ])  # fmt: skip
    simulation = sim.Simulation(scene)
    simulation.step()  # warm-up: kernels compiled, tables sized
    backend = simulation.backend
    counters = (lambda: (dict(backend.seconds), backend.sent_bytes, backend.received_bytes)) if w.size > 1 else None
    before = counters() if counters else None
    totals = defaultdict(float)
    for _ in range(args.steps):
        report = simulation.step()
        for stage, seconds in report.stage_seconds.items():
            totals[stage] += seconds
        totals["step"] += report.wall_s
    mine = {name: value / args.steps for name, value in totals.items()}
    if counters:
        after = counters()
        for name in ("waiting", "exchange"):
            mine[name] = (after[0][name] - before[0][name]) / args.steps
        mine["sent_bytes"] = (after[1] - before[1]) / args.steps
        mine["received_bytes"] = (after[2] - before[2]) / args.steps
    every = w.comm.gather(mine, root=0) if w.size > 1 else [mine]
    if not w.is_root:
        return
    slowest = {name: max(rank.get(name, 0.0) for rank in every) for name in every[0]}
    print(json.dumps({
        "ranks": w.size, "particles": simulation.n, "steps_timed": args.steps, "precision": args.precision,
        "decomposition": scene.run.decomposition, "held_per_share": float(w.size),
        "per_rank": every, "slowest": slowest, "commit": commit(), "machine": machine(),
    }), flush=True)  # fmt: skip


def launch(args, ranks: int, n: int, steps: int) -> dict:
    mpiexec = shutil.which("mpiexec", path=str(Path(sys.executable).parent)) or shutil.which("mpiexec")
    if mpiexec is None:
        raise SystemExit('mpi_scaling.py: no mpiexec: pip install -e ".[mpi]"')
    command = [mpiexec, "-n", str(ranks), sys.executable, str(BENCHMARKS / "mpi_scaling.py"), "worker", "--n", str(n),
               "--steps", str(steps), "--precision", args.precision, *(f"--set={s}" for s in args.set)]  # fmt: skip
    log(" ".join(command[1:3] + command[4:]))
    done = subprocess.run(command, capture_output=True, text=True, cwd=ROOT)
    if done.returncode != 0:
        raise RuntimeError(f"{' '.join(command)} exited {done.returncode}:\n{done.stderr[-3000:]}")
    (result,) = [json.loads(line) for line in done.stdout.splitlines() if line.startswith("{")]
    return result


def stage_table(results: list[dict], title: str) -> None:
    names = [s for s in STAGES if s in results[0]["slowest"]] + ["waiting", "exchange", "step"]
    base = results[0]
    rows = []
    for name in names:
        values = [r["slowest"].get(name, 0.0) for r in results]
        rows.append([name, *values])
    rows.append(["particle-steps/s", *(r["particles"] / r["slowest"]["step"] for r in results)])
    rows.append(["efficiency", *(efficiency(base, r) for r in results)])
    print_table(["stage [s per step]", *(f"{r['ranks']} ranks, N = {r['particles']}" for r in results)], rows, title)


def efficiency(base: dict, result: dict) -> float:
    """Particle-steps per second per rank, against the first configuration's."""
    rate = result["particles"] / result["slowest"]["step"] / result["ranks"]
    return rate / (base["particles"] / base["slowest"]["step"] / base["ranks"])


def strong(args) -> None:
    results = [launch(args, p, args.n, args.steps) for p in args.ranks]
    stage_table(results, heading(results, f"Strong scaling: N = {args.n}, one thread per rank"))


def weak(args) -> None:
    results = [launch(args, p, args.per_rank * p, args.steps) for p in args.ranks]
    stage_table(results, heading(results, f"Weak scaling: {args.per_rank} particles per rank, one thread per rank"))


def volume(args) -> None:
    results = [launch(args, p, args.n, 1) for p in args.ranks]
    rows = [[r["ranks"], r["particles"], r["held_per_share"], r["slowest"].get("sent_bytes", 0.0),
             r["slowest"].get("received_bytes", 0.0), r["slowest"].get("received_bytes", 0.0) / r["particles"]]
            for r in results]  # fmt: skip
    print_table(
        ["ranks", "N", "held / (N/P)", "sent per rank per step [bytes]", "received per rank per step [bytes]",
         "received per particle [bytes]"],
        rows, heading(results, f"Communication volume: N = {args.n}"),
    )  # fmt: skip


def heading(results: list[dict], text: str) -> str:
    r = results[0]
    return (
        f"{text}; {r['decomposition']} data, {r['precision']}, {r['steps_timed']} timed steps; "
        f"{r['machine']}, commit {r['commit']}"
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    commands = parser.add_subparsers(dest="command", required=True)
    for name in ("strong", "weak", "volume", "worker"):
        sub = commands.add_parser(name)
        sub.add_argument("--precision", default="f32", choices=["f32", "f64"])
        sub.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="extra scene overrides")
        sub.add_argument("--steps", type=int, default=2, help="timed steps (after one warm-up step)")
        if name != "weak":
            sub.add_argument("--n", type=int, default=1_000_000 if name == "strong" else 100_000)
        if name != "worker":
            sub.add_argument("--ranks", type=int, nargs="+", default=[1, 2, 4, 8] if name == "volume" else [1, 2])
        if name == "weak":
            sub.add_argument("--per-rank", type=int, default=500_000)
    args = parser.parse_args()
    {"strong": strong, "weak": weak, "volume": volume, "worker": worker}[args.command](args)


if __name__ == "__main__":
    main()
