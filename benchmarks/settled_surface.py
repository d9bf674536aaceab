"""A settled planet left alone: how far its radii move from the hydrostatic profile's.

    python benchmarks/settled_surface.py                                  # REMIX, u kept and on the layer's path
    python benchmarks/settled_surface.py --schemes standard remix --energies kept --t-end 6

The rocky impact's Earth without its impactor (scenes/rocky_impact.toml: Tillotson iron under
granite, 300 K, lattice), settled alone for --crossings sound-crossing times under each scheme
and initial_conditions.settle_energy, then free to --t-end.  Printed every time unit: the
radii enclosing 90, 99 and 99.9% of the mass less the profile's, in units of its radius
(tests/test_remix.py asserts the same measure to t = 3).  A settle is cached like any other
($PLANETSIM_CACHE), so a second call starts at once.
"""

import argparse
import json

import numpy as np
from common import ROOT, commit, log, machine, print_table

from sim.planets import layer_specs, radius_offsets, solve_profile
from sim.scene import apply_overrides, read_toml, validate
from sim.simulation import Simulation

FRACTIONS = np.array([0.9, 0.99, 0.999])


def offsets(simulation, profile) -> np.ndarray:
    p = simulation.particles("position", "mass")
    return radius_offsets(profile, p["position"] * simulation.units.length_m, p["mass"], FRACTIONS)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--schemes", nargs="+", default=["remix"], choices=["standard", "remix"])
    parser.add_argument("--energies", nargs="+", default=["kept", "layer_path"], choices=["kept", "layer_path"])
    parser.add_argument("--particles", type=int, default=5000)
    parser.add_argument("--crossings", type=float, default=3.0, help="settling, in sound-crossing times")
    parser.add_argument("--t-end", type=float, default=15.0, help="time free after settling [time]")
    parser.add_argument("--threads", type=int, default=0, help="run.threads (0: all cores)")
    parser.add_argument("--json", type=str, help="also write the series here")
    args = parser.parse_args()
    series = {}
    for scheme in args.schemes:
        for energy in args.energies:
            overrides = {
                "initial_conditions.particles": args.particles,
                "initial_conditions.settle_crossings": args.crossings,
                "initial_conditions.settle_energy": energy,
                "run.precision": "f64",
                "run.threads": args.threads,
                "hydro.scheme": scheme,
            }
            raw = read_toml(ROOT / "scenes/rocky_impact.toml")
            del raw["initial_conditions"]["impactor"]  # the Earth alone
            scene = validate(apply_overrides(raw, overrides))
            simulation = Simulation(scene, log=lambda line: None)
            body = scene.initial_conditions.target
            profile = solve_profile(
                layer_specs(body, simulation.units), body["surface_pressure_Pa"], body["surface_temperature_K"]
            )
            rows = [(0.0, offsets(simulation, profile))]
            while simulation.time < args.t_end * (1 - 1e-12):
                simulation.step(min(simulation.dt, args.t_end - simulation.time))
                if simulation.time >= len(rows) * (1 - 1e-9):
                    rows.append((simulation.time, offsets(simulation, profile)))
            series[f"{scheme}, u {energy}"] = rows
            log(f"{scheme}, u {energy}: {simulation.step_count} steps")
    times = [t for t, _ in next(iter(series.values()))]
    print_table(
        ["t [time]", *series],
        [
            [f"{t:.2f}", *(" / ".join(f"{v:+.3f}" for v in rows[k][1]) for rows in series.values())]
            for k, t in enumerate(times)
        ],
        title=f"radius at 90 / 99 / 99.9% of the mass less the profile's [R]; commit {commit()}, {machine()}",
    )
    if args.json:
        with open(args.json, "w") as file:
            json.dump({name: [(t, v.tolist()) for t, v in rows] for name, rows in series.items()}, file, indent=1)


if __name__ == "__main__":
    main()
