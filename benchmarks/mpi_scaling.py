"""Scaling over MPI ranks: the impact scene under ``mpiexec -n P``, one thread per rank.

    python benchmarks/mpi_scaling.py strong --n 1000000 --ranks 1 2     # same N, more ranks
    python benchmarks/mpi_scaling.py weak --per-rank 500000 --ranks 1 2  # N grows with the ranks
    python benchmarks/mpi_scaling.py volume --n 100000 --ranks 1 2 4 8   # bytes per rank per step
    python benchmarks/mpi_scaling.py plan --n 100000 1000000 --ranks 2 4 8 16 64   # domain scheme's volumes
    python benchmarks/mpi_scaling.py model                                # step time at 1e8, 1e9 on 64-1024 ranks

Each configuration is one ``mpiexec -n P python benchmarks/mpi_scaling.py worker ...`` (the
[mpi] extra's MPICH; P above the core count is oversubscribed, so only the volumes of those
runs mean anything).  A worker builds the scene on every rank, takes one warm-up step and
then times ``--steps`` steps; rank 0 prints one JSON object.

Per stage it reports the slowest rank's seconds per step (a step waits for it), with each
stage's exchanges; of those, ``waiting`` is the wait for the slowest rank after a
stage's local work (load imbalance) and ``exchange`` the time in the exchanges themselves.
``held / (N/P)``: the particles a rank holds (domains: its own, its SPH halo and the
particles of its imported tree), against its share.  At more than one rank, each of
``--decomposition`` (default: domains and replicated, side by side) is run.

``plan`` needs no MPI: it cuts the impact's initial conditions into P domains with
kernels/mpi/domains.py, the plan of the domain decomposition, and counts what each rank
would import (SPH halo, locally essential tree) and the bytes that makes per step, beside
the replicated scheme's.  ``model`` measures the domain scheme's volumes (a rank's halo,
imported tree and bytes received per step, at 1e5 and 1e6 particles on 2-8 ranks), fits
them against particles per rank, takes the per-particle stage costs of a one-rank run, and
predicts the step time and efficiency of both schemes at 1e8 and 1e9 particles on 64-1024
ranks over 100 Gb/s and 10 Gb/s networks (assumptions in model's docstring), plotted beside
the seed paper's Figure 6.
"""

from __future__ import annotations

import argparse
import json
import shutil
import subprocess
import sys
from collections import defaultdict
from functools import cache
from pathlib import Path

import numpy as np
from common import BENCHMARKS, ROOT, commit, log, machine, print_table, pyplot_or_none

from kernels.mpi.decomposed import CELLS_PER_RANK

STAGES = ("sort", "grid", "density", "eos", "sph_forces", "tree", "gravity", "integration")


def worker(args) -> None:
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
    if getattr(simulation, "decomposition", None) == "domains":
        mine["held"] = float(backend.counts[w.rank] + backend.halo_particles
                             + getattr(backend, "imported_tree", {}).get("particles", 0))  # fmt: skip
        mine["particles"] = float(backend.counts[w.rank])
        mine["halo_particles"] = float(backend.halo_particles)
        mine["tree_particles"] = float(getattr(backend, "imported_tree", {}).get("particles", 0))
        mine["tree_nodes"] = float(getattr(backend, "imported_tree", {}).get("nodes", 0))
        mine["density_exchanges"] = float(backend.density_exchanges)
    every = w.comm.gather(mine, root=0) if w.size > 1 else [mine]
    if not w.is_root:
        return
    slowest = {name: max(rank.get(name, 0.0) for rank in every) for name in every[0]}
    print(json.dumps({
        "ranks": w.size, "particles": simulation.n, "steps_timed": args.steps, "precision": args.precision,
        "decomposition": simulation.decomposition or "one process",
        "held_per_share": max(r.get("held", simulation.n) for r in every) / (simulation.n / w.size),
        "per_rank": every, "slowest": slowest, "commit": commit(), "machine": machine(),
    }), flush=True)  # fmt: skip


def launch(args, ranks: int, n: int, steps: int, decomposition: str = "auto") -> dict:
    mpiexec = shutil.which("mpiexec", path=str(Path(sys.executable).parent)) or shutil.which("mpiexec")
    if mpiexec is None:
        raise SystemExit('mpi_scaling.py: no mpiexec: pip install -e ".[mpi]"')
    command = [mpiexec, "-n", str(ranks), sys.executable, str(BENCHMARKS / "mpi_scaling.py"), "worker", "--n", str(n),
               "--steps", str(steps), "--precision", args.precision, f"--set=run.decomposition={decomposition}",
               *(f"--set={s}" for s in args.set)]  # fmt: skip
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
    rows.append(["held / (N/P)", *(r["held_per_share"] for r in results)])
    header = [f"{r['ranks']} ranks, {r['decomposition']}, N = {r['particles']}" for r in results]
    print_table(["stage [s per step]", *header], rows, title)


def efficiency(base: dict, result: dict) -> float:
    """Particle-steps per second per rank, against the first configuration's."""
    rate = result["particles"] / result["slowest"]["step"] / result["ranks"]
    return rate / (base["particles"] / base["slowest"]["step"] / base["ranks"])


def configurations(args, particles, steps: int) -> list[dict]:
    """One run per rank count, and for more than one rank one per --decomposition."""
    results = []
    for p in args.ranks:
        for decomposition in args.decomposition if p > 1 else ["auto"]:
            results.append(launch(args, p, particles(p), steps, decomposition))
    return results


def strong(args) -> None:
    results = configurations(args, lambda p: args.n, args.steps)
    stage_table(results, heading(results, f"Strong scaling: N = {args.n}, one thread per rank"))


def weak(args) -> None:
    results = configurations(args, lambda p: args.per_rank * p, args.steps)
    stage_table(results, heading(results, f"Weak scaling: {args.per_rank} particles per rank, one thread per rank"))


def volume(args) -> None:
    results = configurations(args, lambda p: args.n, 1)
    rows = [[r["ranks"], r["decomposition"], r["particles"], r["held_per_share"], r["slowest"].get("sent_bytes", 0.0),
             r["slowest"].get("received_bytes", 0.0), r["slowest"].get("received_bytes", 0.0) / r["particles"]]
            for r in results]  # fmt: skip
    print_table(
        ["ranks", "decomposition", "N", "held / (N/P)", "sent per rank per step [bytes]",
         "received per rank per step [bytes]",
         "received per particle [bytes]"],
        rows, heading(results, f"Communication volume: N = {args.n}"),
    )  # fmt: skip


# Bytes per particle or node sent in each exchange of the domain scheme (f32 reals, i32 ids):
HALO_DENSITY_BYTES = 36  # position, predicted velocity, mass, smoothing length, material
HALO_FORCE_BYTES = 28  # h, density, pressure, sound speed, grad-h term, div v, |curl v|
TREE_NODE_BYTES = 48  # mass, centre of mass, quadrupole (6), size and offset
TREE_PARTICLE_BYTES = 16  # position, mass
REPLICATED_BYTES = 60  # the shared stages' outputs (kernels/mpi/replicated.py)


@cache
def impact_particles(n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Positions, masses and supports H of the impact's initial conditions at n particles
    (built once per n: every rank count plans the same particles)."""
    from common import impact_initial_conditions

    from kernels.smoothing_kernels import get_kernel

    ic, _, _ = impact_initial_conditions(n)
    gamma = get_kernel("wendland_c2", 0.0).gamma  # the impact scene's kernel
    return ic.position, ic.mass, gamma * ic.smoothing_length


def plan_volumes(n: int, ranks: int) -> dict:
    """The domain plan of the impact's initial conditions at n particles over ranks: per
    rank (the largest) particles, halo, imported tree and bytes per step."""
    from kernels.mpi.domains import plan

    p = plan(*impact_particles(n), ranks)
    share = n / ranks
    halo_bytes = p.halo_particles * (HALO_DENSITY_BYTES + HALO_FORCE_BYTES)
    tree_bytes = p.tree_nodes * TREE_NODE_BYTES + p.tree_particles * TREE_PARTICLE_BYTES
    top_bytes = p.top_cells * TREE_NODE_BYTES * (ranks - 1) / ranks
    received = halo_bytes + tree_bytes + top_bytes
    return {
        "n": n, "ranks": ranks, "share": share, "imbalance": float(p.particles.max() / share),
        "halo_fraction": float(p.halo_particles.max() / share),
        "halo_fraction_mean": float(p.halo_particles.mean() / share),
        "tree_nodes": int(p.tree_nodes.max()), "tree_particle_fraction": float(p.tree_particles.max() / share),
        "top_cells": p.top_cells, "received_bytes": float(received.max()),
        "replicated_bytes": REPLICATED_BYTES * n * (ranks - 1) / ranks,
    }  # fmt: skip


def plan_command(args) -> None:
    rows = []
    for n in args.n:
        for ranks in args.ranks:
            log(f"plan: N = {n}, P = {ranks}")
            v = plan_volumes(n, ranks)
            rows.append([n, ranks, v["share"], v["imbalance"], v["halo_fraction"], v["halo_fraction_mean"],
                         v["tree_nodes"], v["tree_particle_fraction"], v["top_cells"], v["received_bytes"],
                         v["replicated_bytes"], 1.0 * ranks])  # fmt: skip
    print_table(
        ["N", "P", "N/P", "largest / (N/P)", "halo / (N/P), largest", "halo / (N/P), mean", "tree nodes imported",
         "tree particles / (N/P)", "top cells", "received per step [bytes], domains", "replicated [bytes]",
         "held / (N/P), replicated"],
        rows, f"Domain decomposition planned on the impact's initial conditions (kernels/mpi/domains.py, theta 0.7, "
        f"leaf size 16); largest rank; commit {commit()}",
    )  # fmt: skip


NETWORKS = {"100 Gb/s": (100e9 / 8, 2e-6), "10 Gb/s": (10e9 / 8, 30e-6)}  # bytes/s, latency per message [s]
BYTES_PER_PARTICLE = 600  # memory per particle held (benchmarks/RESULTS.md, work scaling at 1e7: 591)
PAPER_FIGURE_6 = (4, 0.5)  # Kashi et al.: 50% efficiency at 4 nodes (2.5e6 particles, replicated data)


def power_law(x: np.ndarray, y: np.ndarray) -> tuple[float, float]:
    """(a, b) of y = a x^b, fitted in log-log."""
    b, log_a = np.polyfit(np.log(x), np.log(y), 1)
    return float(np.exp(log_a)), float(b)


MEASURED_VOLUMES = ((100_000, (2, 4, 8)), (1_000_000, (2, 4)))
"""The domain runs whose volumes the model is fitted on: (N, rank counts); above 2 ranks
oversubscribed, which changes the times but not what is sent and held."""


def measured_volumes(args) -> list[dict]:
    """What the largest rank of the domain scheme held and received per step, measured in
    one timed step of each MEASURED_VOLUMES configuration, per particle of its share."""
    rows = []
    for n, rank_counts in MEASURED_VOLUMES:
        for ranks in rank_counts:
            every = launch(args, ranks, n, 1, "domains")["per_rank"]
            share = n / ranks

            def largest(name: str) -> float:
                return max(rank[name] for rank in every)

            rows.append({
                "n": n, "ranks": ranks, "share": share, "imbalance": largest("particles") / share,
                "halo_fraction": largest("halo_particles") / share,
                "tree_particle_fraction": largest("tree_particles") / share, "tree_nodes": largest("tree_nodes"),
                "received_per_particle": largest("received_bytes") / share,
            })  # fmt: skip
    return rows


def model_command(args) -> None:
    """Step time and efficiency of both schemes at N = 1e8 and 1e9 on 64-1024 ranks.

    Assumptions:
    - Compute per particle, from one-rank runs at 1e5 and 1e6 on this machine, one thread:
      density and forces cost c_sph per particle; gravity costs a + b log10 N per particle
      (the walk's interactions grow with the depth); the sort, grid, tree build, equation of
      state and integration cost c_local per particle held.
    - The domain scheme's volumes, measured (MEASURED_VOLUMES: 1e5 particles on 2, 4 and 8
      ranks, 1e6 on 2 and 4, the largest rank of each): the halo, the imported tree's
      particles and nodes, and the bytes received per step (migration, both halo exchanges,
      the imported tree), each a power law in the particles per rank n = N/P, fitted and
      extrapolated (from n = 1.25e4-5e5 to 1e5-1.6e7).  Besides, every rank receives the
      moments of every unit (32 per rank).  The imbalance is the largest measured.
    - Each rank evaluates its own particles (a fixed number of neighbours and interactions
      per particle, as in one process); the halo and imported particles add to its local
      stages only.
    - What the stages above do not cover (the host's copies in migration and in assembling
      the halo and the tree, the wait for the slowest rank; for the replicated scheme its
      own host work on all N) is a cost per particle held, calibrated on each scheme's
      measured 2-rank step at 1e6 on this machine: the step beyond the modelled one,
      divided by the particles a rank holds.
    - Messages: three exchanges per step (density halo, force halo, imported tree) with at
      most 26 neighbouring domains each, plus an all-gather of the units' moments (log2 P
      messages); the replicated scheme's three Allgatherv (60 bytes per particle of N, as
      measured), log2 P messages each.  Time per message: latency + bytes / bandwidth; no
      overlap of communication with compute.
    - Memory: 600 bytes per particle held.
    """
    base = {n: launch(args, 1, n, args.steps) for n in (100_000, 1_000_000)}
    per_particle = {n: {k: v / n for k, v in r["slowest"].items()} for n, r in base.items()}
    c_sph = per_particle[1_000_000]["density"] + per_particle[1_000_000]["sph_forces"]
    c_local = sum(per_particle[1_000_000].get(k, 0.0) for k in ("sort", "grid", "eos", "tree", "integration"))
    g5, g6 = per_particle[100_000]["gravity"], per_particle[1_000_000]["gravity"]
    gravity_per_decade = g6 - g5

    def c_gravity(n_total: float) -> float:
        return g6 + gravity_per_decade * np.log10(n_total / 1e6)

    volumes = measured_volumes(args)
    print_table(
        ["N", "P", "N/P", "largest / (N/P)", "halo / (N/P)", "tree particles / (N/P)", "tree nodes imported",
         "received per step / (N/P) [bytes]"],
        [[v["n"], v["ranks"], v["share"], v["imbalance"], v["halo_fraction"], v["tree_particle_fraction"],
          v["tree_nodes"], v["received_per_particle"]] for v in volumes],
        f"Measured volumes of the domain scheme, largest rank, one step; commit {commit()}",
    )  # fmt: skip
    share = np.array([v["share"] for v in volumes])
    fits = {name: power_law(share, np.array([max(v[name], 1e-12) for v in volumes]))
            for name in ("halo_fraction", "tree_particle_fraction", "tree_nodes", "received_per_particle")}  # fmt: skip
    imbalance = max(v["imbalance"] for v in volumes)
    overhead = {"domains": 0.0, "replicated": 0.0}  # seconds per particle held, calibrated below

    def domains(n_total: float, ranks: int, bandwidth: float, latency: float) -> tuple[float, float]:
        n = n_total / ranks

        def fitted(name: str) -> float:
            a, b = fits[name]
            return a * n**b

        halo, tree_particles = fitted("halo_fraction") * n, fitted("tree_particle_fraction") * n
        held = n + halo + tree_particles
        compute = imbalance * (n * (c_sph + c_gravity(n_total)) + held * (c_local + overhead["domains"]))
        received = fitted("received_per_particle") * n + CELLS_PER_RANK * ranks * TREE_NODE_BYTES
        messages = 3 * min(ranks - 1, 26) + np.log2(ranks)
        return compute + messages * latency + received / bandwidth, held * BYTES_PER_PARTICLE

    def replicated(n_total: float, ranks: int, bandwidth: float, latency: float) -> tuple[float, float]:
        compute = n_total * (c_sph + c_gravity(n_total)) / ranks + n_total * (c_local + overhead["replicated"])
        communication = 3 * np.log2(ranks) * latency + REPLICATED_BYTES * n_total * (ranks - 1) / ranks / bandwidth
        return compute + communication, n_total * BYTES_PER_PARTICLE

    # each scheme's overhead: its measured 2-rank step at 1e6 beyond the modelled one, per particle held
    bandwidth, latency = NETWORKS["100 Gb/s"]
    measured, bare = {}, {}
    for scheme, model in (("domains", domains), ("replicated", replicated)):
        result = launch(args, 2, 1_000_000, args.steps, scheme)
        measured[scheme] = efficiency(base[1_000_000], result)
        step, memory = model(1e6, 2, bandwidth, latency)
        bare[scheme] = base[1_000_000]["slowest"]["step"] / (2 * step)
        overhead[scheme] = max(result["slowest"]["step"] - step, 0.0) / (memory / BYTES_PER_PARTICLE)
        log(f"{scheme}, 1e6 particles, 2 ranks: measured efficiency {measured[scheme]:.3f}, modelled without "
            f"overhead {bare[scheme]:.3f}: overhead {overhead[scheme]:.3g} s per particle held")  # fmt: skip

    rows, curves = [], {}
    for n_total in (1e8, 1e9):
        one = n_total * (c_sph + c_gravity(n_total) + c_local)
        for network, (bandwidth, latency) in NETWORKS.items():
            for scheme, model in (("domains", domains), ("replicated", replicated)):
                points = []
                for ranks in (64, 128, 256, 512, 1024):
                    step, memory = model(n_total, ranks, bandwidth, latency)
                    modelled = one / (ranks * step)
                    points.append((ranks, modelled))
                    rows.append([f"{n_total:.0e}", ranks, network, scheme, step, modelled, memory / 2**30])
                curves[(n_total, network, scheme)] = points
    fitted = ", ".join(f"{name} = {a:.3g} n^{b:.3f}" for name, (a, b) in fits.items())
    print_table(
        ["N", "ranks", "network", "scheme", "step [s]", "efficiency", "memory per rank [GiB]"], rows,
        f"Model (assumptions: mpi_scaling.py model); per particle at 1 thread: c_sph {c_sph:.3g} s, gravity "
        f"{g6:.3g} s at 1e6 + {gravity_per_decade:.3g} s per decade of N, c_local {c_local:.3g} s; fitted on "
        f"n = N/P: {fitted}; largest imbalance {imbalance:.3f}; overhead per particle held: "
        f"{overhead['domains']:.3g} s (domains), {overhead['replicated']:.3g} s (replicated); commit {commit()}",
    )  # fmt: skip
    for scheme in measured:
        print(f"\n{scheme}, 1e6 particles, 2 ranks on this machine: measured efficiency {measured[scheme]:.3f}, "
              f"modelled without the overhead {bare[scheme]:.3f}")  # fmt: skip
    plot_model(curves, args.plot, measured)


def plot_model(curves: dict, path: Path, measured: dict[str, float]) -> None:
    plt = pyplot_or_none()
    if plt is None:
        return
    figure, axis = plt.subplots(figsize=(10, 4.5))
    styles = {"domains": "-", "replicated": "--"}
    for (n_total, network, scheme), points in curves.items():
        ranks, efficiency = zip(*points)
        axis.plot(ranks, efficiency, styles[scheme], marker="o", markersize=3,
                  label=f"{scheme}, N = {n_total:.0e}, {network}")  # fmt: skip
    axis.plot(*PAPER_FIGURE_6, "k*", markersize=12, label="seed paper, Figure 6: 2.5e6 particles, 4 nodes")
    for (scheme, value), marker in zip(measured.items(), ("rs", "bD")):
        axis.plot(2, value, marker, markersize=7, label=f"measured: {scheme}, 1e6 particles, 2 ranks, this machine")
    axis.set_xscale("log", base=2)
    axis.set_xlabel("MPI ranks (one core each)")
    axis.set_ylabel("parallel efficiency")
    axis.set_ylim(0, 1.05)
    axis.legend(fontsize=7, loc="center left", bbox_to_anchor=(1.02, 0.5))
    axis.set_title("Modelled strong-scaling efficiency of one impact step")
    path.parent.mkdir(parents=True, exist_ok=True)
    figure.tight_layout()
    figure.savefig(path, dpi=120)
    log(f"wrote {path}")


def heading(results: list[dict], text: str) -> str:
    r = results[0]
    return f"{text}; {r['precision']}, {r['steps_timed']} timed steps; {r['machine']}, commit {r['commit']}"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    commands = parser.add_subparsers(dest="command", required=True)
    model_parser = commands.add_parser("model")
    model_parser.add_argument("--precision", default="f32", choices=["f32", "f64"])
    model_parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    model_parser.add_argument("--steps", type=int, default=2)
    model_parser.add_argument("--plot", type=Path, default=BENCHMARKS / "results" / "mpi_model.png")
    plan_parser = commands.add_parser("plan")
    plan_parser.add_argument("--n", type=int, nargs="+", default=[100_000, 1_000_000])
    plan_parser.add_argument("--ranks", type=int, nargs="+", default=[2, 4, 8, 16, 64])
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
        if name != "worker":
            sub.add_argument("--decomposition", nargs="+", default=["domains", "replicated"],
                             choices=["domains", "replicated"],
                             help="the schemes compared at more than one rank")  # fmt: skip
    args = parser.parse_args()
    commands = {"strong": strong, "weak": weak, "volume": volume, "worker": worker, "plan": plan_command,
                "model": model_command}  # fmt: skip
    commands[args.command](args)


if __name__ == "__main__":
    main()
