"""How the rocky impact's mixing converges with resolution, for each hydro scheme.

    python benchmarks/mixing.py                                   # 1e4, 2e4, 4e4, 8e4; every scheme; t = 12
    python benchmarks/mixing.py --n 10000 20000 --schemes plain switch --t-end 30
    python benchmarks/mixing.py --n 10000 20000 --schemes remix --set hydro.eta=1.487

For each particle count and scheme, ``scenes/rocky_impact.toml`` runs to ``--t-end`` in a
fresh process (``planetsim run``; the settled bodies come from the cache after the first
run at that count), and ``planetsim analyse``'s analysis of its last snapshot gives what the
mixing across the material interfaces decides: the impactor's share of the largest
remnant's mantle (every material but iron) and of the disk, the disk's iron fraction, the
disk's mass and the remnant's spin period.  A quantity that converges changes less and less
from one resolution to the next; the table shows each resolution's value beside the
change from the one before.  ``--json`` writes the rows too.

The schemes are the hydro options of the report's convergence study
(sim/report/convergence.py): the plain scheme, the viscosity switch, the switch with
artificial conduction, REMIX (whose bodies are settled under REMIX, sim/settle.py), and the
switch with conduction and the interface density.
"""

import argparse
import json
import math
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from common import ROOT, commit, log, machine, print_table

from sim.analyse import DISK, LARGEST, analyse_snapshot_file
from sim.report.convergence import INTERFACE_SCHEME, SCHEMES
from sim.scene import parse_override

SCENE = ROOT / "scenes/rocky_impact.toml"
ALL_SCHEMES = {**SCHEMES, INTERFACE_SCHEME[0]: INTERFACE_SCHEME[1]}
QUANTITIES = (
    ("mantle_impactor", "impactor in the remnant's mantle"),
    ("disk_impactor", "impactor in the disk"),
    ("disk_iron", "iron in the disk"),
    ("disk_mass", "disk [M_E]"),
    ("spin_h", "spin [h]"),
)


def run(n: int, keys: dict, t_end: float, threads: int, folder: Path) -> tuple[float, Path]:
    """Run the scene at n particles with the scheme's keys; its wall seconds and last snapshot."""
    settings = {"initial_conditions.particles": n, "run.t_end": t_end, "run.threads": threads, **keys}
    command = [sys.executable, "-m", "sim", "run", str(SCENE), "--out", str(folder), "--no-recording", "--quiet"]
    for key, value in settings.items():
        command += ["--set", f"{key}={json.dumps(value)}"]
    start = time.perf_counter()
    result = subprocess.run(command, check=False, capture_output=True, text=True, cwd=ROOT)
    seconds = time.perf_counter() - start
    if result.returncode != 0:
        raise SystemExit(f"{' '.join(command)} failed (exit {result.returncode}): {result.stderr.strip()[-500:]}")
    return seconds, max(folder.glob("snapshot_*.hdf5"))


def mixing(snapshot: Path) -> dict[str, float]:
    """The quantities of QUANTITIES at a snapshot."""
    analysis, units, _ = analyse_snapshot_file(snapshot)
    largest = analysis.largest
    return {
        "mantle_impactor": analysis.impactor_fraction(LARGEST, mantle=True),
        "disk_impactor": analysis.impactor_fraction(DISK),
        "disk_iron": analysis.iron_fraction(DISK),
        "disk_mass": largest.orbiting_mass if largest else math.nan,
        "spin_h": largest.period * units.time_s / 3600.0 if largest else math.nan,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--n", type=int, nargs="+", default=[10_000, 20_000, 40_000, 80_000], help="particle counts")
    parser.add_argument(
        "--schemes",
        nargs="+",
        choices=tuple(ALL_SCHEMES),
        default=list(ALL_SCHEMES),
        metavar="S",
        help=f"hydro schemes ({', '.join(ALL_SCHEMES)}; default: all)",
    )
    parser.add_argument("--t-end", type=float, default=12.0, help="end time [code time, 805 s]")
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--json", type=Path, help="also write the rows here")
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                        help="a scene key for every run, over the scheme's (e.g. hydro.eta=1.487)")  # fmt: skip
    args = parser.parse_args()
    extra = dict(parse_override(text) for text in args.set)
    if any(n < 1000 for n in args.n):
        raise SystemExit(f"--n {args.n}: at least 1000 particles each")

    rows, records = [], []
    with tempfile.TemporaryDirectory() as scratch:
        for scheme in args.schemes:
            previous = None
            for n in sorted(args.n):
                seconds, snapshot = run(
                    n, {**ALL_SCHEMES[scheme], **extra}, args.t_end, args.threads, Path(scratch) / f"{scheme}_{n}"
                )
                values = mixing(snapshot)
                log(f"{scheme}, {n}: {seconds:.0f} s, " + ", ".join(f"{k} {v:.4g}" for k, v in values.items()))
                cells = []
                for key, _ in QUANTITIES:
                    change = values[key] - previous[key] if previous else math.nan
                    cells.append(f"{values[key]:.4g}" + (f" ({change:+.2g})" if previous else ""))
                rows.append([scheme, n, seconds, *cells])
                records.append({"scheme": scheme, "particles": n, "wall_time_s": seconds, **values})
                previous = values
    print_table(
        ["scheme", "particles", "wall [s]", *(title for _, title in QUANTITIES)],
        rows,
        f"Rocky impact to t = {args.t_end:g}, {args.threads} threads; in brackets the change from the resolution "
        f"before; {machine()}, commit {commit()}",
    )
    if args.json:
        args.json.write_text(json.dumps(records, indent=1) + "\n")


if __name__ == "__main__":
    main()
