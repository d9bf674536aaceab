"""``planetsim report``: every sweep in one run, written to <out>/index.md and <out>/plots/, and as
records to <out>/results.json (sim/report/results.py)."""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from ..problems import CONVERGENCE
from .convergence import convergence_figures, convergence_study, rows, slope_table
from .gravity import gravity_sweep
from .integration import integration_sweep
from .plots import error_time_plot
from .precision import precision_rows
from .results import records
from .results import write as write_results
from .sph import sph_sweep
from .tables import pareto, table
from .verification import VerificationRun, verification_problems, verification_table

SECTIONS = ("gravity", "sph", "integration", "precision", "verification", "convergence")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="planetsim report", description="error against run time for every accuracy knob"
    )
    parser.add_argument("--quick", action="store_true", help="smaller problems (a few minutes on 2 cores)")
    parser.add_argument("--out", default="report", help="output folder (default report/)")
    parser.add_argument("--backend", default="taichi", help="compute backend of every run (default taichi)")
    parser.add_argument(
        "--only",
        nargs="+",
        choices=SECTIONS,
        metavar="SECTION",
        help=f"only these sections ({', '.join(SECTIONS)}; default: all)",
    )
    parser.add_argument(
        "--problems",
        nargs="+",
        choices=tuple(CONVERGENCE),
        metavar="PROBLEM",
        help=f"the convergence section's problems ({', '.join(CONVERGENCE)}; default: all)",
    )
    args = parser.parse_args(argv)
    from kernels import BACKENDS, backend_class

    try:
        if args.backend not in BACKENDS:
            raise RuntimeError(f"no such backend (one of {', '.join(BACKENDS)})")
        backend_class(args.backend)
    except RuntimeError as error:
        print(f"planetsim: error: --backend {args.backend}: {str(error).splitlines()[0]}", file=sys.stderr)
        return 2
    chosen = set(args.only or SECTIONS)
    ladders = {name: CONVERGENCE[name] for name in args.problems or CONVERGENCE}
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        print('planetsim: error: the report needs matplotlib (pip install -e ".[report]")', file=sys.stderr)
        return 2
    out = Path(args.out)
    plots = out / "plots"
    plots.mkdir(parents=True, exist_ok=True)
    recordings = out / "recordings"
    recordings.mkdir(exist_ok=True)
    started = time.perf_counter()

    def log(line: str) -> None:
        print(f"[{time.perf_counter() - started:7.1f} s] {line}", flush=True)

    quick = args.quick
    n_gravity, n_sph, n_integration = (20_000, 5000, 2000) if quick else (100_000, 20_000, 5000)
    gravity = gravity_sweep(n_gravity, args.backend, "f64", log) if "gravity" in chosen else []
    sph = sph_sweep(n_sph, args.backend, "f64", log) if "sph" in chosen else []
    integration = integration_sweep(n_integration, args.backend, "f64", log) if "integration" in chosen else []
    precision = precision_rows(quick, args.backend, log) if "precision" in chosen else []
    verify = VerificationRun(quick, args.backend, "f64", plots, plt, recordings, log)
    if "verification" in chosen:
        verification_problems(verify)
    points = convergence_study(ladders, quick, args.backend, log) if "convergence" in chosen else []
    convergence_plots = convergence_figures(plt, points, plots, ladders) if points else []

    for rows_, *plot in (
        (
            gravity,
            plots / "gravity.png",
            "wall time of tree build + walk [s]",
            "RMS relative force error",
            lambda r: r.setting.split(" theta")[0] + (" quadrupole" if "quadrupole" in r.setting else " monopole"),
        ),
        (
            sph,
            plots / "sph.png",
            "wall time of grid + density + forces [s]",
            "L1 density error (r < 0.8 R)",
            lambda r: r.setting.split(" ")[0],
        ),
        (
            integration,
            plots / "integration.png",
            "wall time of the run [s]",
            "max |dE/E|",
            lambda r: r.setting.split(" ")[1],
        ),
    ):
        if rows_:
            path, xlabel, ylabel, split = plot
            error_time_plot(plt, rows_, path, xlabel, ylabel, split=split)

    convergence = rows(points)
    parts = {
        "gravity": [
            f"## Gravity: Plummer sphere, {n_gravity} particles, softening 1e-3\n\nError against direct summation (RMS, 99th percentile and maximum relative force error); time of one tree build and walk (best of 3). pytreegrav runs on the same positions with numba threads, its JIT compilation excluded.\n",
            table(
                gravity,
                "RMS relative error",
                [("p99", "99th percentile"), ("max", "maximum"), ("interactions", "interactions per particle")],
            ),
            "\n![gravity](plots/gravity.png)",
        ],
        "sph": [
            "## SPH: kernel and neighbour number on a static n = 1 polytrope\n\nL1 density error against Lane-Emden inside 0.8 R; RMS error of the pressure acceleration against the hydrostatic G M(r)/r^2, relative to its RMS; time of one grid + density + force pass.\n",
            table(sph, "L1 density error", [("acceleration", "acceleration error"), ("neighbours", "neighbours")]),
            "\n![sph](plots/sph.png)",
        ],
        "integration": [
            "## Time integration: Evrard collapse to t = 1.5\n\nMaximum |dE/E| over the run against its wall time.\n",
            table(integration, "max abs(dE/E)", [("steps", "steps")]),
            "\n![integration](plots/integration.png)",
        ],
        "precision": ["## Precision: f32 against f64\n", table(precision, "error", [("steps", "steps")])],
        "verification": [
            "## Verification problems\n",
            verification_table(verify.rows),
            "\n".join(f"![{name}](plots/{name}.png)" for name in verify.figures),
            "Each verification run's conservation series (every step) and its first and last particle frames are in `recordings/<problem>.rrd`.",
        ],
        "convergence": [
            "## Convergence: every hydro scheme at three resolutions\n\nEach problem's error at resolutions a factor 2 in spacing apart, for the plain scheme (constant alpha with the Balsara factor), the viscosity switch, the switch with artificial conduction (and, with several materials, the interface density); the slope is that of log error against log N (a first-order error in the spacing: -1/3 where the box is fixed), the order that of log error against log spacing.\n",
            slope_table(points, ladders),
            "\n".join(f"![{name}](plots/{name}.png)" for name in convergence_plots),
        ],
    }
    command = (
        "planetsim report" + (" --quick" if quick else "") + (" --only " + " ".join(args.only) if args.only else "")
    )
    command += " --problems " + " ".join(args.problems) if args.problems else ""
    sections = [
        "# planetsim: error against run time",
        (
            f"Generated by `{command}` in {time.perf_counter() - started:.0f} s with the {args.backend} backend "
            "(wall times on this machine, measured in one run). Rows marked * are on the Pareto front: no other "
            "setting is both more accurate and faster."
        ),
        *(text for name in SECTIONS if name in chosen for text in parts[name]),
        "## Pareto front over all sweeps\n\n"
        + "\n".join(
            f"- {r.group}: {r.setting} (error {r.error:.2e}, {r.seconds:.3f} s)"
            for r in pareto(gravity)
            + pareto(sph)
            + pareto(integration)
            + [
                front
                for problem in ladders
                for front in pareto([r for r in convergence if r.group == f"convergence {problem}"])
            ]
        ),
    ]
    (out / "index.md").write_text("\n\n".join(sections) + "\n")
    sweeps = {"gravity": (gravity, n_gravity), "sph": (sph, n_sph), "integration": (integration, n_integration)}
    write_results(out / "results.json", records(sweeps, precision, verify.rows, points, ladders))
    log(f"wrote {out / 'index.md'} and {out / 'results.json'}")
    return 0
