"""Strong and work scaling of the impact scene; every configuration runs ``step.py --json``
in a fresh process (Taichi fixes its thread count at start-up; peak RSS is per process).

    python benchmarks/scaling.py strong                  # 1e5 particles, 1 vs 2 threads, per stage
    python benchmarks/scaling.py strong --n 1000000 --threads 1 2
    python benchmarks/scaling.py work                    # N = 1e4 ... 1e6: time per step against N
    python benchmarks/scaling.py work --max-n 10000000   # also 3e6 and 1e7
    python benchmarks/scaling.py work --n 3000 10000     # explicit sizes

strong prints seconds per step of each stage at each thread count and the speedup over the
first thread count.  work prints time per step against N, the seconds of each stage at
each N (the issue's per-stage breakdown at 1e7 comes from here), the fitted slope of log t
against log N beside that of N log N over the same range, the slope of each stage, peak
RSS and bytes per particle at each N (and the per-particle slope of peak RSS against N),
and writes a log-log plot (default benchmarks/results/work_scaling.png).
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
from common import BENCHMARKS, add_run_options, commit, log, print_table, step_json

LADDER = [10_000, 30_000, 100_000, 300_000, 1_000_000, 3_000_000, 10_000_000]


def measure(args, n: int, threads: int) -> dict:
    return step_json(
        n, steps=args.steps, threads=threads, precision=args.precision, backend=args.backend, overrides=args.set
    )


def strong(args) -> None:
    results = [measure(args, args.n, t) for t in args.threads]
    base, others = results[0], results[1:]

    def row(name: str, values: list[float], higher_is_better: bool = False) -> list:
        ratios = [(v / values[0] if higher_is_better else values[0] / v) if v > 0 else None for v in values[1:]]
        return [name, *values, *ratios]

    headers = ["stage", *(f"{r['threads']} thread{'s' * (r['threads'] != 1)} [s]" for r in results)]
    headers += [f"speedup {r['threads']}/{base['threads']} threads" for r in others]
    rows = [row(stage, [r["stage_s"][stage] for r in results]) for stage in base["stage_s"]]
    rows.append(row("step", [r["step_s"] for r in results]))
    rows.append(row("particle-steps/s", [r["particle_steps_per_s"] for r in results], higher_is_better=True))
    print_table(
        headers,
        rows,
        f"Strong scaling: N = {base['particles']}, {args.backend} {args.precision}, seconds per step "
        f"({args.steps} timed steps after one warm-up); {base['machine']}, commit {base['commit']}",
    )


def slope(x, y) -> float:
    return float(np.polyfit(np.log(x), np.log(y), 1)[0])


def work(args) -> None:
    sizes = args.n or [n for n in LADDER if n <= args.max_n]
    results = [measure(args, n, args.threads) for n in sizes]
    n = np.array([r["particles"] for r in results], dtype=float)
    t = np.array([r["step_s"] for r in results])
    per_nlogn = t / (n * np.log(n))
    head = results[0]
    rows = [[r["particles"], r["step_s"], r["particle_steps_per_s"], per_nlogn[i] / per_nlogn[0], r["peak_rss_bytes"],
             r["bytes_per_particle"]] for i, r in enumerate(results)]  # fmt: skip
    print_table(
        ["N", "step [s]", "particle-steps/s", "t / (N ln N), relative", "peak RSS [bytes]", "bytes per particle"],
        rows,
        f"Work scaling: {args.backend} {args.precision}, {head['threads']} threads, {args.steps} timed steps per N, "
        f"each N in its own process; {head['machine']}, commit {head['commit']}",
    )
    stages = list(head["stage_s"])
    print_table(
        ["N", *(f"{stage} [s]" for stage in stages), "step [s]"],
        [[r["particles"], *(r["stage_s"][stage] for stage in stages), r["step_s"]] for r in results],
        "Seconds per step by stage, the same runs",
    )
    if len(n) < 2:
        log("one size only: no slope fitted and no plot written")
        return
    fitted, nlogn = slope(n, t), slope(n, n * np.log(n))
    marginal, fixed = np.polyfit(n, [r["peak_rss_bytes"] for r in results], 1)
    print(
        f"log t against log N: slope {fitted:.3f}; N log N has slope {nlogn:.3f} over N = {int(n[0])} ... "
        f"{int(n[-1])} (1 would be linear).\nPeak RSS against N: {marginal:.0f} bytes per particle + "
        f"{fixed / 2**20:.0f} MiB fixed.\n"
    )
    rows = [[s, slope(n, [max(r["stage_s"][s], 1e-9) for r in results])] for s in stages]
    print_table(["stage", "slope of log t against log N"], rows)
    title = f"{args.backend} {args.precision}, {head['threads']} threads, commit {commit()}"
    plot(n, t, fitted, nlogn, Path(args.plot), title)


def plot(n, t, fitted: float, nlogn: float, path: Path, title: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 4.5))
    ax.loglog(n, t, "o", color="C0", label="measured")
    coefficients = np.polyfit(np.log(n), np.log(t), 1)
    grid = np.geomspace(n[0], n[-1], 50)
    ax.loglog(grid, np.exp(np.polyval(coefficients, np.log(grid))), "-", color="C0", label=f"fit: slope {fitted:.2f}")
    middle = len(n) // 2
    reference = grid * np.log(grid) * t[middle] / (n[middle] * np.log(n[middle]))
    ax.loglog(grid, reference, "--", color="gray", label=f"N log N (slope {nlogn:.2f})")
    ax.set_xlabel("particles N")
    ax.set_ylabel("time per step [s]")
    ax.set_title(title, fontsize=9)
    ax.grid(True, which="both", alpha=0.3)
    ax.legend()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    log(f"wrote {path}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="mode", required=True)
    p = sub.add_parser("strong", help="same N, several thread counts, per stage")
    p.add_argument("--n", type=int, default=100_000)
    p.add_argument("--threads", type=int, nargs="+", default=[1, 2], help="thread counts; speedups are over the first")
    add_run_options(p)
    p.set_defaults(run=strong)
    p = sub.add_parser("work", help="time per step against N, fitted slope, bytes per particle")
    p.add_argument("--n", type=int, nargs="+", help="particle counts (default: 1e4, 3e4, ... up to --max-n)")
    p.add_argument("--max-n", type=float, default=1e6, help="largest N of the default ladder (3e6, 1e7 go beyond)")
    p.add_argument("--threads", type=int, default=0, help="0: all cores")
    p.add_argument("--plot", default=str(BENCHMARKS / "results/work_scaling.png"), help="log-log PNG")
    add_run_options(p)
    p.set_defaults(run=work)
    args = parser.parse_args()
    args.run(args)


if __name__ == "__main__":
    main()
