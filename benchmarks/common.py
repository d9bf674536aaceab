"""Helpers shared by the benchmark scripts: the commit and machine, peak memory, running
``step.py --json`` in a fresh process, the impact scene's initial conditions, and
markdown tables.  Not a benchmark itself."""

from __future__ import annotations

import json
import os
import platform
import resource
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:  # the simulator's packages (sim, kernels, viewer)
    sys.path.insert(0, str(ROOT))
BENCHMARKS = ROOT / "benchmarks"
IMPACT_SCENE = ROOT / "scenes/impact.toml"
PAPER = {  # Kashi et al. 2022, 3e6 particles on 1 thread (/work/shared/PLATFORM-NOTES.md)
    "particles": 3_000_000,
    "step_s": 419.0,
    "threads": 1,
    "neighbours": 1850,
    "gravity_terms": 234,
    "particle_steps_per_s_per_thread": 7.2e3,
}


def commit() -> str:
    """Short hash of HEAD, with "+dirty" when tracked files differ from it (read-only git calls)."""
    try:
        head = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=ROOT, capture_output=True, text=True)
        dirty = subprocess.run(["git", "diff-index", "--quiet", "HEAD", "--"], cwd=ROOT, capture_output=True)
    except OSError:
        return "unknown"
    return (head.stdout.strip() or "unknown") + ("+dirty" if dirty.returncode == 1 else "")


def cpu_model() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def memory_bytes() -> int | None:
    try:
        for line in Path("/proc/meminfo").read_text().splitlines():
            if line.startswith("MemTotal:"):
                return int(line.split()[1]) * 1024
    except OSError:
        pass
    return None


def machine() -> str:
    memory = memory_bytes()
    return f"{cpu_model()}, {os.cpu_count()} cores" + (f", {memory / 2**30:.0f} GiB" if memory else "")


def peak_rss_bytes() -> int:
    """Peak resident set size of this process so far (ru_maxrss is KiB on Linux)."""
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024


def process_age_s() -> float | None:
    """Seconds since this process started (Linux /proc, 10 ms resolution), interpreter start-up included."""
    try:
        start_ticks = int(Path("/proc/self/stat").read_text().rsplit(")", 1)[1].split()[19])
        uptime = float(Path("/proc/uptime").read_text().split()[0])
    except (OSError, IndexError, ValueError):
        return None
    return uptime - start_ticks / os.sysconf("SC_CLK_TCK")


# -- fresh processes -------------------------------------------------------------------------
def run_json(script: str, args: list[str], env: dict[str, str] | None = None) -> list[dict]:
    """Run ``python benchmarks/SCRIPT ARGS`` in a fresh process and return the JSON objects
    it printed, one per stdout line (other lines, e.g. Taichi's banner, are skipped)."""
    command = [sys.executable, str(BENCHMARKS / script), *map(str, args)]
    started = time.perf_counter()
    done = subprocess.run(command, capture_output=True, text=True, cwd=ROOT, env={**os.environ, **(env or {})})
    if done.returncode != 0:
        tail = "\n".join(done.stderr.strip().splitlines()[-15:])
        raise RuntimeError(f"{' '.join(command)} exited {done.returncode}:\n{tail}")
    objects = [json.loads(line) for line in done.stdout.splitlines() if line.startswith("{")]
    for obj in objects:
        obj["process_wall_s"] = time.perf_counter() - started
    return objects


def step_json(n: int, *, steps: int = 1, threads: int = 0, precision: str = "f32", backend: str = "taichi",
              overrides: list[str] = (), env: dict[str, str] | None = None) -> dict:  # fmt: skip
    """One ``step.py --json`` measurement of the impact scene in its own process (so the
    thread count and the peak RSS belong to this configuration alone)."""
    args = ["--json", "--n", n, "--steps", steps, "--threads", threads, "--precision", precision, "--backend", backend]
    for override in overrides:
        args += ["--set", override]
    log(f"step.py {' '.join(map(str, args))}")
    (result,) = run_json("step.py", args, env)
    return result


def add_run_options(parser, steps: int = 2) -> None:
    """Options every script that calls step.py shares."""
    parser.add_argument("--steps", type=int, default=steps, help="timed steps per run (after one warm-up step)")
    parser.add_argument("--precision", default="f32", choices=["f32", "f64"])
    parser.add_argument("--backend", default="taichi")
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="extra scene overrides")


def impact_initial_conditions(n: int, overrides: list[str] = ()):
    """The impact scene's initial conditions at n particles (no backend, no forces), G and
    the softening the simulator would use."""
    from sim import eos, initial_conditions, load_scene
    from sim.pipeline import softening_length
    from sim.units import gravitational_constant

    scene = load_scene(IMPACT_SCENE, [f"initial_conditions.particles={n}", *overrides])
    G = gravitational_constant(scene)
    ic = initial_conditions.build(scene, eos.create(scene.eos), G)
    return ic, G, softening_length(scene, ic.smoothing_length)


# -- output ----------------------------------------------------------------------------------
def pyplot_or_none():
    """matplotlib.pyplot on the file backend, or None (with a line saying why) when
    matplotlib is not installed."""
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        log('no plot: matplotlib is not installed (pip install -e ".[report]")')
        return None
    return plt


def log(line: str) -> None:
    print(f"... {line}", file=sys.stderr, flush=True)


def fmt(value, digits: int = 3) -> str:
    """Table cells: strings and integers as they are, floats to 3 significant digits."""
    if value is None or (isinstance(value, float) and value != value):  # missing or NaN
        return "-"
    if isinstance(value, (str, int)):
        return str(value)
    return f"{value:.{digits}g}"


def markdown_table(headers: list[str], rows: list[list]) -> str:
    cells = [[fmt(c) for c in row] for row in rows]
    widths = [max(len(h), *(len(r[i]) for r in cells)) for i, h in enumerate(headers)]
    lines = ["| " + " | ".join(h.ljust(w) for h, w in zip(headers, widths)) + " |"]
    lines.append("|" + "|".join("-" * (w + 2) for w in widths) + "|")
    for row, raw in zip(cells, rows):  # text to the left, numbers to the right
        lines.append(
            "| "
            + " | ".join(c.ljust(w) if isinstance(r, str) else c.rjust(w) for c, r, w in zip(row, raw, widths))
            + " |"
        )
    return "\n".join(lines)


def print_table(headers: list[str], rows: list[list], title: str | None = None) -> None:
    if title:
        print(title + "\n")
    print(markdown_table(headers, rows) + "\n", flush=True)
