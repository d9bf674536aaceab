"""The resolution eta of the convergence study's problems, under each hydro scheme: error and cost.

    python benchmarks/remix_eta.py                                     # square and interface, REMIX, eta 1.2348 and 1.487
    python benchmarks/remix_eta.py --problems Sod Noh --schemes plain remix --quick
    python benchmarks/remix_eta.py --problems square --etas 1.487 --levels 1   # the second resolution alone
    python benchmarks/remix_eta.py --problems Gresho --etas 1.487 --quick --set initial_conditions.layers=8

eta sets the smoothing length, h = eta (m/rho)^(1/3), and with it the neighbour number: about
57 at planetsim's default 1.2348 and 100 at SWIFT's REMIX examples' 1.487 (Wendland C2). Each
problem runs at the resolutions of its convergence ladder (sim/problems/__init__.py
CONVERGENCE; ``--quick``: the quick report's) in this process, one after another, and the
problem's own error measure of the finished run is printed beside the mean neighbour number,
the steps and the wall time.  ``--json`` writes the rows too.
"""

import argparse
import json

from common import commit, log, machine, print_table

from sim.problems import CONVERGENCE
from sim.report.convergence import INTERFACE_SCHEME, SCHEMES
from sim.report.runs import SCENES, run_scene
from sim.scene import parse_override

ALL_SCHEMES = {**SCHEMES, INTERFACE_SCHEME[0]: INTERFACE_SCHEME[1]}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--problems", nargs="+", default=["square", "interface"], choices=list(CONVERGENCE))
    parser.add_argument("--schemes", nargs="+", default=["remix"], choices=list(ALL_SCHEMES))
    parser.add_argument("--etas", nargs="+", type=float, default=[1.2348, 1.487])
    parser.add_argument("--quick", action="store_true", help="the quick report's resolutions")
    parser.add_argument("--levels", nargs="+", type=int, help="only these of the ladder's levels (0: coarsest)")
    parser.add_argument("--threads", type=int, default=0, help="run.threads (0: all cores)")
    parser.add_argument("--json", type=str, help="also write the rows here")
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                        help="a scene key for every run, e.g. initial_conditions.layers=8 (thin boxes at eta 1.487)")  # fmt: skip
    args = parser.parse_args()
    records = []
    for problem in args.problems:
        ladder = CONVERGENCE[problem]
        levels = ladder.quick_levels if args.quick else ladder.levels
        chosen = [levels[i] for i in args.levels] if args.levels else list(levels)
        for scheme in args.schemes:
            for eta in args.etas:
                for level in chosen:
                    overrides = {**level, **ALL_SCHEMES[scheme], "hydro.eta": eta, "run.threads": args.threads}
                    overrides.update(parse_override(text) for text in args.set)
                    simulation, seconds, _, _ = run_scene(SCENES / ladder.scene, overrides)
                    error = float(ladder.error(simulation))
                    neighbours = float(simulation.particles("neighbour_count")["neighbour_count"].mean())
                    record = dict(
                        problem=problem,
                        scheme=scheme,
                        eta=eta,
                        particles=simulation.n,
                        neighbours=round(neighbours, 1),
                        error=error,
                        steps=simulation.step_count,
                        wall_s=round(seconds, 1),
                    )
                    log(json.dumps(record))
                    records.append(record)
    print_table(
        ["problem", "scheme", "eta", "particles", "neighbours", "error", "steps", "wall [s]"],
        [list(record.values()) for record in records],
        title=f"commit {commit()}, {machine()}; error: each problem's convergence measure",
    )
    if args.json:
        with open(args.json, "w") as file:
            json.dump(records, file, indent=1)


if __name__ == "__main__":
    main()
