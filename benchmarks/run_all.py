"""Run every benchmark and write benchmarks/RESULTS.md: date, commit, machine, the exact
commands and their tables.

    python benchmarks/run_all.py                         # the full set (tens of minutes on 2 cores)
    python benchmarks/run_all.py --quick --out /tmp/bench/RESULTS.md   # smoke test: small N, 1 step
    python benchmarks/run_all.py --only step gravity     # some sections

Each benchmark runs as its own process; its tables (stdout) go into the file and its
progress (stderr) to the terminal.  The work-scaling plot is written to results/ beside
the output file.  A section that fails is reported in the file and the exit code is 1.
"""

from __future__ import annotations

import argparse
import datetime
import platform
import subprocess
import sys
import time
from importlib import metadata
from pathlib import Path

from common import BENCHMARKS, ROOT, commit, machine

# name: (title, script and arguments of the full run, of the quick run, output is markdown)
SECTIONS = {
    "step": ("Per-stage time of one step", ["step.py", "--n", "100000", "1000000"],
             ["step.py", "--n", "10000", "--steps", "1"], False),
    "eos": ("The equation-of-state stage alone", ["eos_stage.py", "--n", "1000000", "--materials", "0", "101", "100", "400", "402", "200"],
            ["eos_stage.py", "--n", "10000", "--repeats", "1"], True),
    "rocky": ("Per-stage time of one step: the rocky impact (Tillotson, bodies not settled)",
              ["step.py", "--scene", "scenes/rocky_impact.toml", "--n", "100000", "1000000", "--set", "initial_conditions.settle_crossings=0"],
              ["step.py", "--scene", "scenes/rocky_impact.toml", "--n", "10000", "--steps", "1", "--set", "initial_conditions.settle_crossings=0"], False),
    "moon": ("Per-stage time of one step: the Moon-forming impact (ANEOS, SEAGen, bodies not settled)",
             ["step.py", "--scene", "scenes/moon_forming.toml", "--n", "100000", "1000000", "--set", "initial_conditions.settle_crossings=0"],
             ["step.py", "--scene", "scenes/moon_forming.toml", "--n", "10000", "--steps", "1", "--set", "initial_conditions.settle_crossings=0"], False),
    "strong": ("Strong scaling: 1 against 2 threads", ["scaling.py", "strong", "--n", "100000"],
               ["scaling.py", "strong", "--n", "10000", "--steps", "1"], True),
    "work": ("Work scaling: time per step against N", ["scaling.py", "work"],
             ["scaling.py", "work", "--n", "3000", "10000", "30000", "--steps", "1"], True),
    "gravity": ("Tree gravity against pytreegrav", ["gravity_vs_pytreegrav.py", "--n", "1000000"],
                ["gravity_vs_pytreegrav.py", "--n", "10000", "--repeats", "1", "--sample", "300"], True),
    "roofline": ("Tree gravity against its terms summed directly", ["roofline.py"],
                 ["roofline.py", "--n", "20000", "--direct", "2000", "--repeats", "1"], True),
    "seed": ("Seed-paper configuration against the default", ["seed_mode.py"],
             ["seed_mode.py", "--n", "10000", "--steps", "1"], True),
    "compile": ("Kernel compile time and time to first step", ["compile_time.py"],
                ["compile_time.py", "--n", "10000"], True),
    "bins": ("How much individual time steps can save: the spread of the particles' own steps", ["time_bins.py"],
             ["time_bins.py", "--n", "2000", "--times", "0", "0.05"], True),
    "solution": ("Time to solution, global against individual steps",
                 ["time_to_solution.py", "--n", "100000", "--set", "run.t_end=1.5"],
                 ["time_to_solution.py", "--n", "2000", "--set", "run.t_end=0.05"], True),
}  # fmt: skip
PACKAGES = ["taichi", "warp-lang", "numpy", "numba", "pytreegrav", "woma", "seagen"]


def versions() -> str:
    found = []
    for name in PACKAGES:
        try:
            found.append(f"{name} {metadata.version(name)}")
        except metadata.PackageNotFoundError:
            pass
    return ", ".join([f"Python {platform.python_version()}", *found])


def interpreter() -> str:
    python = Path(sys.executable)
    return str(python.relative_to(ROOT)) if python.is_relative_to(ROOT) else str(python)


def run_section(arguments: list[str]) -> tuple[str, int, float]:
    """stdout (Taichi's start-up banner dropped), exit code and wall seconds of one benchmark."""
    started = time.perf_counter()
    done = subprocess.run([sys.executable, str(BENCHMARKS / arguments[0]), *arguments[1:]], cwd=ROOT,
                          stdout=subprocess.PIPE, text=True)  # fmt: skip
    output = "\n".join(line for line in done.stdout.splitlines() if not line.startswith("[Taichi]")).strip()
    return output, done.returncode, time.perf_counter() - started


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="small N and 1 step: a smoke test of every script")
    parser.add_argument("--out", default=str(BENCHMARKS / "RESULTS.md"), help="the markdown file to write")
    parser.add_argument("--only", nargs="+", choices=list(SECTIONS), help="run only these sections")
    parser.add_argument("--max-n", help="largest N of the work scaling (e.g. 10000000; full run only)")
    args = parser.parse_args()
    out = Path(args.out).resolve()
    plot = out.parent / "results/work_scaling.png"
    started = time.perf_counter()
    header = [
        "# planetsim benchmarks" + (" (quick smoke run: small N, not for quoting)" if args.quick else ""),
        "",
        f"- date: {datetime.datetime.now().astimezone().isoformat(timespec='seconds')}",
        f"- commit: {commit()}",
        f"- machine: {machine()} ({platform.platform()})",
        f"- software: {versions()}",
        f"- reproduce: `{interpreter()} {' '.join(['benchmarks/run_all.py', *sys.argv[1:]])}`",
        "",
        "Times are wall seconds on this machine; the machine may be shared, so compare ratios measured in one run.",
    ]
    body, failed = [], []
    for name in args.only or SECTIONS:
        title, full, quick, markdown = SECTIONS[name]
        arguments = list(quick if args.quick else full)
        if name == "work":
            arguments += ["--plot", str(plot)] + (["--max-n", args.max_n] if args.max_n and not args.quick else [])
        command = f"{interpreter()} benchmarks/{' '.join(arguments)}"
        print(f"== {name}: {command}", file=sys.stderr, flush=True)
        section_started = time.time()
        output, code, seconds = run_section(arguments)
        print(output + "\n", flush=True)
        body += [f"## {title}", "", f"`{command}` ({seconds:.0f} s)", ""]
        if code != 0:
            failed.append(name)
            body += [f"**Failed with exit code {code}** (its error is on the terminal).", ""]
        body += [output if markdown else f"```text\n{output}\n```", ""]
        if name == "work" and code == 0 and plot.exists() and plot.stat().st_mtime >= section_started:
            body += [f"![time per step against N]({plot.relative_to(out.parent)})", ""]
    total = time.perf_counter() - started
    header.append(f"\nTotal: {total:.0f} s.\n")
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text("\n".join(header + body))
    print(f"wrote {out} in {total:.0f} s" + (f"; failed: {', '.join(failed)}" if failed else ""), file=sys.stderr)
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
