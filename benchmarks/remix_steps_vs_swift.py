"""planetsim's REMIX against SWIFT's, step by step on one fixed global time step, from the same state.

    python benchmarks/remix_steps_vs_swift.py --swift ~/swift-remix/swift --eta 1.487 --set initial_conditions.layers=8 \\
        --dt 2.5e-4 --steps 256 --every 8

The planetary Kelvin-Helmholtz problem of benchmarks/remix_vs_swift.py (``kh_planetary``; any
of its problems with --problem) is run for --steps steps of --dt by both codes: SWIFT with
every particle on the one step (TimeIntegration dt_max 1.5 dt, time_end steps x dt with steps
a power of 2, so its time bin is dt's; a particle that wants less stops SWIFT), a snapshot
every --every steps; planetsim with ``Simulation.step(dt)``, the scene's precision unless
--precision.  Each SWIFT snapshot is set against planetsim's state at the same step, per
particle in id order (SWIFT's first copy of the tiled box): position, velocity, evolved density
rho, internal energy u and h (SWIFT's snapshots hold the velocity kicked ahead: at t = 0 by
half a step, v0 + a0 dt / 2, planetsim's to 4e-7 U; later by a whole one, v + a dt, with a
fitted 1.0001 dt at resolution 8; so planetsim's is kicked alike), as max and r.m.s. |difference| relative to the quantity's
scale (the bulk value of rho and u, the shear speed U for v, the lattice spacing for x and h),
over three sets: the first 3 rows either side of each interface, the rest ("bulk") and all;
and the mode amplitude M / M(0) of both.  --precision f32 --against f64 compares planetsim
in f32 with planetsim in f64 instead (the rounding's own growth).

Printed: one line per snapshot; --json writes every number and the settings.
"""

from __future__ import annotations

import argparse
import json
import shutil
import sys
from pathlib import Path

import numpy as np
from common import ROOT, commit, machine  # (common puts the simulator on sys.path)
from remix_vs_swift import PROBLEMS, SCENES, SwiftRun, check_build, swift_parameter_file, write_swift_ic
from vs_swift import timed

from sim import Simulation
from sim.problems import kelvin_helmholtz_planetary as kh
from sim.scene import load_scene

FIELDS = ("position", "velocity", "density", "internal_energy", "smoothing_length")
INTERFACE_ROWS = 3  # rows either side of an interface that count as "interface"


def state_of(run, half_kick: float = 0.0) -> dict[str, np.ndarray]:
    """The fields of a run (a Simulation or a SwiftRun) in id order, in float64; with half_kick,
    the velocity kicked by half_kick times the acceleration, as SWIFT writes it."""
    p = run.particles(*FIELDS, "mass")
    out = {name: np.asarray(value, dtype=np.float64) for name, value in p.items()}
    if half_kick:
        a = run.particles("acceleration_hydro", "acceleration_gravity", "acceleration_external")
        out["velocity"] = out["velocity"] + half_kick * sum(np.asarray(v, dtype=np.float64) for v in a.values())
    return out


def differences(a: dict, b: dict, scales: dict, box: np.ndarray, groups: dict) -> dict:
    """max and r.m.s. |a - b| / scale of each field over each group of particles."""
    out = {}
    for name in FIELDS:
        d = a[name] - b[name]
        if name == "position":
            d = d - box * np.round(d / box)  # nearest image
        d = np.abs(d) if d.ndim == 1 else np.linalg.norm(d, axis=1)
        d = d / scales[name]
        for group, chosen in groups.items():
            out[f"{name}/{group}/max"] = float(d[chosen].max())
            out[f"{name}/{group}/rms"] = float(np.sqrt(np.mean(d[chosen] ** 2)))
    return out


def amplitude(b, s) -> float:
    return kh.mode_amplitude(b, s["position"], s["velocity"], s["mass"] / s["density"])


def planetsim_states(scene_file: Path, overrides: list[str], dt: float, steps: int, every: int, half_kick: float):
    """planetsim's state every `every` steps of dt from the start (step 0 included), the
    velocity kicked as SWIFT writes it: by half_kick times the acceleration at step 0 and by
    twice that after (state_of)."""
    simulation = Simulation(load_scene(scene_file, overrides))
    states = {0: state_of(simulation, half_kick)}
    for step in range(1, steps + 1):
        report = simulation.step(dt)
        if abs(report.dt - dt) > 1e-12 * dt:
            raise SystemExit(f"planetsim step {step}: took dt = {report.dt} (a guard's retry), not {dt}")
        if step % every == 0:
            states[step] = state_of(simulation, 2.0 * half_kick)
    return simulation, states


def arguments() -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--swift", help="SWIFT's REMIX binary (benchmarks/remix_vs_swift.py)")
    parser.add_argument("--problem", choices=sorted(PROBLEMS), default="kh_planetary")
    parser.add_argument("--resolution", type=int, default=32)
    parser.add_argument("--eta", type=float, default=1.2348)
    parser.add_argument("--dt", type=float, required=True, help="the one time step (below both codes' CFL steps)")
    parser.add_argument("--steps", type=int, default=128, help="a power of 2")
    parser.add_argument("--every", type=int, default=8, help="steps between compared states")
    parser.add_argument("--precision", choices=("f32", "f64"), help="planetsim's (default: the scene's)")
    parser.add_argument("--against", choices=("swift", "f64"), default="swift",
                        help="compare with SWIFT, or with planetsim in f64")  # fmt: skip
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="a planetsim scene key")
    parser.add_argument("--reuse-swift", action="store_true", help="compare with the SWIFT run already in OUT")
    parser.add_argument("--out", type=Path, help="working folder (default out/remix_steps_vs_swift/PROBLEM_R_eta)")
    parser.add_argument("--json", type=Path)
    args = parser.parse_args()
    if args.steps & (args.steps - 1) or args.steps % args.every:
        parser.error("--steps must be a power of 2 and a multiple of --every")
    if args.against == "swift" and not args.swift:
        parser.error("--swift is needed to compare with SWIFT")
    return args


def main() -> None:
    args = arguments()
    scene_file, levels, _, _, _ = PROBLEMS[args.problem]
    t_end = args.steps * args.dt
    overrides = {**levels(args.resolution), "hydro.scheme": "remix", "hydro.eta": args.eta, "run.threads": 1,
                 "run.t_end": t_end}  # fmt: skip
    overrides = [f"{key}={json.dumps(value)}" for key, value in overrides.items()] + args.set
    scene = load_scene(SCENES / scene_file, overrides)
    out = (args.out or ROOT / "out/remix_steps_vs_swift" / f"{args.problem}_{args.resolution}_{args.eta:g}").resolve()
    folder = out / "swift"
    out.mkdir(parents=True, exist_ok=True)
    ic_path = folder / "ic.hdf5"
    b = kh.bands(scene) if args.problem == "kh_planetary" else None

    if args.against == "swift":
        if not args.reuse_swift:
            shutil.rmtree(folder, ignore_errors=True)
            folder.mkdir(parents=True)
        state = write_swift_ic(scene, ic_path)
        check_build(args.swift, scene, state["material_id"])
        options = {"TimeIntegration:dt_max": 1.5 * args.dt, "TimeIntegration:dt_min": 0.5 * args.dt}
        parameters = swift_parameter_file(
            scene, ic_path, state["swift_box"], state["h_max"], options, args.every * args.dt
        )
        if not args.reuse_swift:
            (folder / "swift.yml").write_text(parameters)
            print(f"  SWIFT: {args.steps} steps of {args.dt:g}", file=sys.stderr)
            timed([str(Path(shutil.which(args.swift)).resolve()), "--hydro", "--threads=1", "swift.yml"], folder,
                  folder / "swift.log")  # fmt: skip
        n, box = state["n"], np.asarray(state["box"])
        others = {}
        for snapshot in sorted(folder.glob("snapshot_*.hdf5")):
            run = SwiftRun(snapshot, scene, n, box)
            step = round(run.time / args.dt)
            if abs(run.time - step * args.dt) < 1e-6 * args.dt and step % args.every == 0:
                others[step] = state_of(run)
    print(f"  planetsim ({args.precision or scene.run.precision})", file=sys.stderr)
    mine = overrides + ([f'run.precision="{args.precision}"'] if args.precision else [])
    half_kick = 0.5 * args.dt if args.against == "swift" else 0.0  # SWIFT writes v0 + a0 dt / 2, then v + a dt
    simulation, states = planetsim_states(SCENES / scene_file, mine, args.dt, args.steps, args.every, half_kick)
    if args.against == "f64":
        _, others = planetsim_states(SCENES / scene_file, [*overrides, 'run.precision="f64"'], args.dt, args.steps,
                                     args.every, 0.0)  # fmt: skip
    box = np.asarray(simulation.periodic_box, dtype=np.float64)

    start = states[0]
    spacing = 1.0 / args.resolution
    scales = {"position": spacing, "smoothing_length": spacing}
    if b is not None:
        y0 = np.mod(start["position"][:, 1], box[1])
        lower, upper = b.lattices.interfaces
        near = np.minimum(np.abs(y0 - lower), np.abs(y0 - upper)) < INTERFACE_ROWS * spacing
        scales |= {"velocity": b.speed, "density": b.density_outer, "internal_energy": b.internal_energy_outer}
    else:
        near = np.zeros(simulation.n, dtype=bool)
        scales |= {"velocity": 1.0, "density": float(np.median(start["density"])),
                   "internal_energy": float(np.median(start["internal_energy"]))}  # fmt: skip
    groups = {"interface": near, "bulk": ~near, "all": np.ones(simulation.n, dtype=bool)}
    groups = {name: chosen for name, chosen in groups.items() if chosen.any()}
    rows = []
    for step in sorted(set(states) & set(others)):
        row = {"step": step, "t": step * args.dt, **differences(states[step], others[step], scales, box, groups)}
        if b is not None:
            row["M_planetsim"] = amplitude(b, states[step]) / amplitude(b, states[0])
            row["M_other"] = amplitude(b, others[step]) / amplitude(b, others[0])
        rows.append(row)
        shown = "  ".join(
            f"{name[:4]} {row.get(f'{name}/interface/max', np.nan):.1e}/{row.get(f'{name}/bulk/max', np.nan):.1e}"
            for name in FIELDS
        )
        mode = f"  M {row['M_planetsim']:.4f} {row['M_other']:.4f}" if b is not None else ""
        print(f"step {step:4d}  max |d| interface/bulk: {shown}{mode}")
    if args.json:
        settings = {"planetsim_settings": mine, "against": args.against, "dt": args.dt, "steps": args.steps,
                    "machine": machine(), "commit": commit()}  # fmt: skip
        args.json.write_text(json.dumps({"rows": rows, **settings}, indent=2))


if __name__ == "__main__":
    main()
