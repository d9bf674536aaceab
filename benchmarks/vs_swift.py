"""planetsim against SWIFT on the same impact, the same cores and the same initial snapshot.

    python benchmarks/vs_swift.py --swift ~/swift/swift --case rocky --n 20000
    python benchmarks/vs_swift.py --swift ~/swift/swift --swift-checks ~/swift-checks/swift --case head_on --n 10000
    python benchmarks/vs_swift.py --swift ~/swift/swift --case rocky --n 20000 --set timestep.individual=true

SWIFT is the user's own build (how to build it: docs/performance.md, "Comparing with SWIFT"):
``--with-hydro=planetary --with-equation-of-state=planetary --with-kernel=wendland-C2
--disable-mpi --with-gcc-arch=native``; ``--swift-checks`` is a second build configured
with ``--enable-gravity-force-checks=100`` as well, which writes the exact forces of the
particles whose ID is a multiple of 100.

What it does, in OUT (default out/vs_swift/CASE_N):
1. ``ic/``: planetsim builds the case's bodies (settled, cached) and writes the initial
   snapshot in a cube of ``--box`` (SWIFT deletes the particles that leave its box).
2. ``planetsim.toml`` starts from that snapshot with the case's scene otherwise unchanged;
   ``swift.yml`` gives SWIFT the same start, units, end time, resolution eta, h tolerance,
   CFL number, h_max (10 x the largest initial h) and softening (planetsim's: the mean
   initial h, Plummer-equivalent in both codes), its Tillotson materials, and its
   production gravity (order-4 multipoles, DemoImpact's adaptive opening criterion:
   epsilon_fmm 1e-3, theta_cr 0.5); its viscosity is its own default (alpha 1.5).
3. Runs both codes ``--repeats`` times, alternately (the order swapped every round), each
   as a fresh process on ``--threads`` threads: the wall time includes start-up.
4. Reads the particle updates (the Updates column of both codes' timesteps.txt), and
   analyses both end states with planetsim's ``analyse`` (SWIFT's snapshot has no BodyIDs:
   the bodies are the initial snapshot's contiguous ID ranges).
5. With ``--swift-checks``: the RMS relative force error of both codes' gravity on the
   initial snapshot against direct summation, over the same particles (IDs that are
   multiples of 100): SWIFT's from its own exact-force file, planetsim's from its
   brute-force reference backend (float64).

Printed: a markdown table (wall time, updates per particle, microseconds per update,
largest remnant, disk, spin, force error) and the ratio of the wall times; ``--json``
writes the same as JSON.  Times are wall seconds on this machine, side by side in one
invocation: compare ratios, not runs made at different times.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import statistics
import subprocess
import sys
import time
from pathlib import Path

import h5py
import numpy as np
from common import ROOT, commit, machine, markdown_table  # (common puts the simulator on sys.path)

from sim.analyse import analyse_snapshot_file
from sim.campaign.tasks import toml_value
from sim.eos.materials import MATERIALS
from sim.eos.woma_data import table_path
from sim.scene import load_scene, read_toml

ROCKY = ROOT / "scenes/rocky_impact.toml"
CASES = {  # scene, its changed keys, and the cube SWIFT runs in [code length] (PLATFORM-NOTES.md: SWIFT as a peer)
    "rocky": (ROCKY, {"run.t_end": 12.0}, 100.0),
    "head_on": (
        ROCKY,
        {
            "run.t_end": 21.0,
            "initial_conditions.impact_angle_deg": 0.0,
            "initial_conditions.speed": 2.0,
            "initial_conditions.target.mass": 0.5,
            "initial_conditions.impactor.mass": 0.5,
        },
        400.0,  # head on at 2 v_esc, up to 8% of the mass reaches beyond 45 R_E by t = 21
    ),
}
SWIFT_MATERIALS = {  # material id -> SWIFT's EoS flag (the closed forms: no table files to fetch)
    0: "planetary_use_idg_def",
    100: "planetary_use_Til_iron",
    101: "planetary_use_Til_granite",
    102: "planetary_use_Til_water",
    103: "planetary_use_Til_basalt",
    104: "planetary_use_Til_ice",
}
SWIFT_TABLES = {400: "ANEOS_forsterite", 401: "ANEOS_iron", 402: "ANEOS_Fe85Si15"}
"""material id -> SWIFT's name of a tabulated material; its table file is woma's (the same file)."""
CHECKED_EVERY = 100  # --enable-gravity-force-checks=100: the particles whose ID is a multiple of this


# -- the initial snapshot and both codes' inputs ---------------------------------------------
def write_initial_snapshot(case: str, n: int, box: float, out: Path) -> Path:
    """planetsim's initial state of the case at n particles, as a snapshot in a cube of side box."""
    scene, changes, _ = CASES[case]
    folder = out / "ic"
    if folder.exists():
        shutil.rmtree(folder)
    settings = {**changes, "initial_conditions.particles": n, "run.snapshot_box": box}
    command = [sys.executable, "-m", "sim", "run", str(scene), "--out", str(folder), "--steps", "0", "--no-progress"]
    for key, value in settings.items():
        command += ["--set", f"{key}={toml_value(value)}"]
    timed(command, ROOT, out / "ic.log")
    return folder / "snapshot_0000.hdf5"


def write_planetsim_scene(case: str, snapshot: Path, path: Path, overrides: list[str]) -> Path:
    """The case's scene, started from the snapshot (every other key as the case has it)."""
    scene, changes, _ = CASES[case]
    raw = read_toml(scene)
    for key, value in changes.items():
        section, name = key.split(".", 1)
        if section != "initial_conditions":
            raw.setdefault(section, {})[name] = value
    raw["initial_conditions"] = {"type": "snapshot", "file": str(snapshot.resolve())}
    lines = []
    for section, table in raw.items():
        lines.append(f"[{section}]")
        lines += [f"{key} = {toml_value(value)}" for key, value in table.items()]
        lines.append("")
    path.write_text("\n".join(lines))
    load_scene(path, overrides)  # a bad --set stops here, before anything runs
    return path


def internal_units(snapshot: Path) -> dict[str, float]:
    """SWIFT's InternalUnitSystem section: the snapshot's own units (its Units group, cgs)."""
    with h5py.File(snapshot) as f:
        units = {key: float(f["Units"].attrs[key][0]) for key in f["Units"].attrs}
    length, mass, seconds = (
        units["Unit length in cgs (U_L)"],
        units["Unit mass in cgs (U_M)"],
        units["Unit time in cgs (U_t)"],
    )
    return {
        "UnitMass_in_cgs": mass, "UnitLength_in_cgs": length, "UnitVelocity_in_cgs": length / seconds,
        "UnitCurrent_in_cgs": 1, "UnitTemp_in_cgs": 1,
    }  # fmt: skip


def swift_eos(snapshot: Path) -> dict[str, int | str]:
    """SWIFT's EoS section: the flag of each material in the snapshot (the closed forms, and
    the ANEOS tables, pointed at woma's files)."""
    with h5py.File(snapshot) as f:
        materials = sorted(int(m) for m in np.unique(f["PartType0/MaterialIDs"][()]))
    unknown = [m for m in materials if m not in SWIFT_MATERIALS and m not in SWIFT_TABLES]
    if unknown:
        raise SystemExit(
            f"material ids {unknown}: the SWIFT comparisons give SWIFT closed-form materials and ANEOS only "
            f"({sorted(SWIFT_MATERIALS)}, {sorted(SWIFT_TABLES)})"
        )
    section: dict[str, int | str] = {}
    for m in materials:
        if m in SWIFT_TABLES:
            name = SWIFT_TABLES[m]
            section[f"planetary_use_{name}"] = 1
            section[f"planetary_{name}_table_file"] = str(table_path(MATERIALS[m]))
        else:
            section[SWIFT_MATERIALS[m]] = 1
    return section


def parameter_text(sections: dict[str, dict], options: dict[str, str]) -> str:
    """A SWIFT parameter file from its sections, with options ({"SECTION:KEY": value}) over them."""
    sections = {section: dict(table) for section, table in sections.items()}
    for key, value in options.items():
        section, name = key.split(":", 1)
        sections.setdefault(section, {})[name] = value
    return "".join(
        f"{section}:\n" + "".join(f"    {name}: {value}\n" for name, value in table.items()) + "\n"
        for section, table in sections.items()
    )


def swift_parameters(snapshot: Path, t_end: float, softening: float, h_max: float, options: dict[str, str]) -> str:
    """SWIFT's parameter file for a run from the snapshot to t_end, in the snapshot's units."""
    sections = {
        "InternalUnitSystem": internal_units(snapshot),
        "InitialConditions": {"file_name": str(snapshot.resolve()), "periodic": 0},
        "TimeIntegration": {"time_begin": 0, "time_end": t_end, "dt_min": 1e-10, "dt_max": t_end / 16},
        "Snapshots": {"basename": "snapshot", "time_first": t_end, "delta_time": t_end},
        "Statistics": {"time_first": 0, "delta_time": t_end / 4},
        "Restarts": {"enable": 0},
        "SPH": {"resolution_eta": 1.2348, "h_tolerance": 1e-4, "CFL_condition": 0.2, "h_max": h_max},
        "Gravity": {
            "eta": 0.025, "MAC": "adaptive", "epsilon_fmm": 0.001, "theta_cr": 0.5,
            "max_physical_baryon_softening": softening,
        },
        "Scheduler": {"max_top_level_cells": 16},
        "EoS": swift_eos(snapshot),
    }  # fmt: skip
    return parameter_text(sections, options)


# -- running and reading ------------------------------------------------------------------------
def timed(command: list[str], cwd: Path, log: Path, env: dict | None = None) -> float:
    """Run a command to its end (output to log); its wall seconds, start-up included."""
    start = time.perf_counter()
    with open(log, "w") as output:
        result = subprocess.run(command, check=False, cwd=cwd, stdout=output, stderr=subprocess.STDOUT, env=env)
    wall = time.perf_counter() - start
    if result.returncode != 0:
        raise SystemExit(f"{' '.join(command)} failed (exit {result.returncode}); see {log}")
    return wall


def updates_in(timesteps: Path, column: int) -> int:
    """The sum of a timesteps.txt's Updates column (planetsim's or SWIFT's), the initial
    force evaluation (step 0) left out."""
    total = 0
    for line in timesteps.read_text().splitlines():
        fields = line.split()
        if fields and not line.startswith("#") and int(fields[0]) > 0:
            total += int(fields[column])
    return total


def outcome(snapshot: Path, body_ranges: list[tuple[int, int]]) -> dict[str, float]:
    """planetsim's analysis of an end state: the largest remnant's bound mass, its disk and
    spin period, in code units (hours for the spin)."""
    analysis, units, _ = analyse_snapshot_file(snapshot, body_ranges=body_ranges)
    largest = analysis.largest
    return {
        "largest_remnant": largest.bound_mass if largest else 0.0,
        "disk": largest.orbiting_mass if largest else 0.0,
        "spin_h": largest.period * units.time_s / 3600.0 if largest else float("nan"),
        "total": analysis.total_mass,
    }


def last_snapshot(folder: Path, pattern: str) -> Path:
    found = sorted(folder.glob(pattern))
    if not found:
        raise SystemExit(f"no {pattern} in {folder}")
    return found[-1]


# -- force accuracy -------------------------------------------------------------------------------
def rms_relative(approximate: np.ndarray, exact: np.ndarray) -> float:
    error = np.linalg.norm(approximate - exact, axis=1) / np.linalg.norm(exact, axis=1)
    return float(np.sqrt(np.mean(error**2)))


def exact_gravity(scene_path: Path, overrides: list[str]) -> np.ndarray:
    """Direct summation at the initial state by the reference backend in float64, in id order."""
    import sim

    settings = [*overrides, 'run.backend="reference"', 'run.precision="f64"', 'gravity.method="direct"']
    simulation = sim.Simulation(sim.load_scene(scene_path, settings))
    return simulation.particles("acceleration_gravity")["acceleration_gravity"]


def planetsim_force_error(scene_path: Path, overrides: list[str], exact: np.ndarray, rounds: int = 3):
    """RMS relative error of planetsim's gravity at the initial state against the exact one,
    over the IDs that SWIFT's force checks take (in id order: the file's ParticleIDs, 0 ..
    n-1), and the best time of the tree build and walk over rounds."""
    import sim

    simulation = sim.Simulation(sim.load_scene(scene_path, overrides))
    approximate = simulation.particles("acceleration_gravity")["acceleration_gravity"].astype(np.float64)
    best = np.inf
    for _ in range(rounds):
        start = time.perf_counter()
        simulation.backend.build_tree(simulation.gravity)
        simulation.backend.gravity(simulation.gravity)
        best = min(best, time.perf_counter() - start)
    chosen = np.arange(len(exact)) % CHECKED_EVERY == 0
    return rms_relative(approximate[chosen], exact[chosen]), best


def swift_force_error(binary: str, parameters: str, folder: Path, threads: int) -> float:
    """RMS relative error of SWIFT's gravity at step 0 against its own exact sum (a build
    with --enable-gravity-force-checks), matched by particle ID."""
    if folder.exists():
        shutil.rmtree(folder)  # SWIFT reuses an exact-force file it finds: start clean
    folder.mkdir(parents=True)
    (folder / "swift.yml").write_text(parameters)
    timed([binary, "--hydro", "--self-gravity", f"--threads={threads}", "-n", "1", "swift.yml"], folder,
          folder / "swift.log")  # fmt: skip
    exact = np.loadtxt(last_snapshot(folder, "gravity_checks_exact_step0000.dat"))
    approximate = np.loadtxt(last_snapshot(folder, "gravity_checks_swift_step0000_order*.dat"))
    exact = exact[np.argsort(exact[:, 0])]
    approximate = approximate[np.argsort(approximate[:, 0])]
    if not np.array_equal(exact[:, 0], approximate[:, 0]):
        raise SystemExit(f"{folder}: the exact and SWIFT force files hold different particles")
    return rms_relative(approximate[:, 4:7], exact[:, 4:7])


# -- the comparison ------------------------------------------------------------------------------
def arguments() -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--swift", required=True, help="the SWIFT binary (planetary hydro and EoS, Wendland C2)")
    parser.add_argument("--swift-checks", help="a SWIFT binary built with --enable-gravity-force-checks=100")
    parser.add_argument("--case", choices=sorted(CASES), default="rocky")
    parser.add_argument("--n", type=int, default=20_000, help="particles")
    parser.add_argument("--box", type=float, help="side of SWIFT's cube [code length] (default: the case's)")
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--repeats", type=int, default=1, help="runs of each code, alternating")
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="a planetsim scene key")
    parser.add_argument("--swift-set", action="append", default=[], metavar="SECTION:KEY=VALUE",
                        help="a SWIFT parameter, e.g. Gravity:MAC=geometric")  # fmt: skip
    parser.add_argument("--theta", type=float, nargs="*", default=[],
                        help="with --swift-checks: also planetsim's force error at these opening angles")  # fmt: skip
    parser.add_argument("--tolerance", type=float, nargs="*", default=[],
                        help="with --swift-checks: also planetsim's force error at these gravity.tolerance values")  # fmt: skip
    parser.add_argument("--forces-only", action="store_true", help="only the force accuracy (needs --swift-checks)")
    parser.add_argument("--out", type=Path, help="working folder (default out/vs_swift/CASE_N)")
    parser.add_argument("--json", type=Path, help="also write the results here")
    args = parser.parse_args()
    for option, binary in (("--swift", args.swift), ("--swift-checks", args.swift_checks)):
        if binary is not None and shutil.which(binary) is None:
            parser.error(f"{option} {binary}: no such executable")
    if args.forces_only and not args.swift_checks:
        parser.error("--forces-only: needs --swift-checks")
    if any("=" not in option or ":" not in option.split("=", 1)[0] for option in args.swift_set):
        parser.error(f"--swift-set {args.swift_set}: each must be SECTION:KEY=VALUE")
    return args


def prepare(args) -> dict:
    """The initial snapshot, both codes' inputs, and what the comparison needs to know of them."""
    out = (args.out or ROOT / "out/vs_swift" / f"{args.case}_{args.n}").resolve()
    out.mkdir(parents=True, exist_ok=True)
    box = args.box or CASES[args.case][2]
    print(f"  writing the initial snapshot ({args.n} particles, box {box:g})", file=sys.stderr)
    snapshot = write_initial_snapshot(args.case, args.n, box, out)
    scene_path = write_planetsim_scene(args.case, snapshot, out / "planetsim.toml", args.set)
    scene = load_scene(scene_path, args.set)
    with h5py.File(snapshot) as f:
        h = f["PartType0/SmoothingLengths"][()].astype(np.float64)
        ids = f["PartType0/ParticleIDs"][()]
        body = f["PartType0/BodyIDs"][()]
    target = int(np.count_nonzero(body == 0))
    if not (np.array_equal(ids, np.arange(len(ids))) and np.all(body[:target] == 0)):
        raise SystemExit(f"{snapshot}: particle IDs are not contiguous per body")
    softening = float(h.mean()) if scene.gravity.softening == "auto" else float(scene.gravity.softening)
    swift_options = dict(option.split("=", 1) for option in args.swift_set)
    parameters = swift_parameters(snapshot, scene.run.t_end, softening, 10.0 * float(h.max()), swift_options)
    (out / "swift.yml").write_text(parameters)
    return {
        "out": out, "box": box, "scene_path": scene_path, "t_end": scene.run.t_end, "n": len(ids),
        "body_ranges": [(0, target), (target, len(ids))], "parameters": parameters, "swift_options": swift_options,
    }  # fmt: skip


def run_both(args, case: dict) -> dict:
    """Both codes run alternately, args.repeats times each: wall times, updates, end states."""
    out = case["out"]
    env = {**os.environ, "OMP_NUM_THREADS": str(args.threads)}
    planetsim_command = [sys.executable, "-m", "sim", "run", str(case["scene_path"]), "--no-progress", "--overwrite",
                         "--set", f"run.threads={args.threads}", *(o for s in args.set for o in ("--set", s)),
                         "--out", str(out / "planetsim")]  # fmt: skip
    swift_command = [str(Path(shutil.which(args.swift)).resolve()), "--hydro", "--self-gravity",
                     f"--threads={args.threads}", "swift.yml"]  # fmt: skip
    walls = {"planetsim": [], "swift": []}
    for repeat in range(args.repeats):
        for code in ("planetsim", "swift") if repeat % 2 == 0 else ("swift", "planetsim"):
            print(f"  round {repeat + 1}/{args.repeats}: {code}", file=sys.stderr)
            if code == "planetsim":
                walls[code].append(timed(planetsim_command, ROOT, out / "planetsim.log", env))
                continue
            folder = out / "swift"
            if folder.exists():
                shutil.rmtree(folder)
            folder.mkdir()
            (folder / "swift.yml").write_text(case["parameters"])
            walls[code].append(timed(swift_command, folder, out / "swift.log", env))
    results = {}
    for code, column, pattern in (("planetsim", 3, "snapshot_*.hdf5"), ("swift", 7, "snapshot_*.hdf5")):
        updates = updates_in(out / code / "timesteps.txt", column)
        wall = min(walls[code])
        results[code] = {
            "wall_s": wall, "walls_s": walls[code], "median_wall_s": statistics.median(walls[code]),
            "updates_per_particle": updates / case["n"], "us_per_update": 1e6 * wall / updates,
            **outcome(last_snapshot(out / code, pattern), case["body_ranges"]),
        }  # fmt: skip
    return results


def force_accuracy(args, case: dict) -> dict:
    """Both codes' RMS relative force error on the initial snapshot, and planetsim's at args.theta."""
    print("  force accuracy on the initial snapshot", file=sys.stderr)
    exact = exact_gravity(case["scene_path"], args.set)
    rms, seconds = planetsim_force_error(case["scene_path"], args.set, exact)
    swift = swift_force_error(args.swift_checks, case["parameters"], case["out"] / "swift_checks", args.threads)
    return {
        "planetsim": {"force_rms": rms, "gravity_s": seconds},
        "swift": {"force_rms": swift},
        "planetsim_by_setting": {
            setting: planetsim_force_error(case["scene_path"], [*args.set, setting], exact)
            for setting in [
                *(f"gravity.theta={t}" for t in args.theta),
                *(f"gravity.tolerance={t}" for t in args.tolerance),
            ]
        },
    }


def report(args, case: dict, results: dict) -> None:
    print(f"{args.case} impact, {case['n']} particles to t = {case['t_end']:g}, {args.threads} threads each, "
          f"{args.repeats} alternating round(s), best wall time; {machine()}, commit {commit()}\n")  # fmt: skip
    rows = []
    for code in ("planetsim", "swift"):
        r = results.get(code, {})
        rows.append([code, *(f"{r[key]:{form}}" if key in r else "-" for key, form in (
            ("wall_s", ".1f"), ("updates_per_particle", ".0f"), ("us_per_update", ".2f"), ("largest_remnant", ".4f"),
            ("disk", ".4f"), ("spin_h", ".2f"), ("force_rms", ".2e")))])  # fmt: skip
    columns = ["code", "wall [s]", "updates per particle", "us per update", "largest remnant [M_E]", "disk [M_E]",
               "spin [h]", "RMS force error"]  # fmt: skip
    print(markdown_table(columns, rows))
    if "wall_s" in results.get("swift", {}):
        planetsim, swift = results["planetsim"], results["swift"]
        difference = abs(planetsim["largest_remnant"] / swift["largest_remnant"] - 1)
        print(f"\nplanetsim / SWIFT wall time: {planetsim['wall_s'] / swift['wall_s']:.2f} (goal <= 0.5); "
              f"largest remnants differ by {difference:.2%}")  # fmt: skip
    if "gravity_s" in results.get("planetsim", {}):
        print(
            f"planetsim's gravity (tree build and walk) at the initial state: {results['planetsim']['gravity_s']:.4f} s"
        )
    for setting, (rms, seconds) in results.get("planetsim_by_setting", {}).items():
        print(f"planetsim with {setting}: RMS force error {rms:.2e}, gravity {seconds:.4f} s")


def main() -> None:
    args = arguments()
    case = prepare(args)
    results = {} if args.forces_only else run_both(args, case)
    if args.swift_checks:
        for key, value in force_accuracy(args, case).items():
            results[key] = {**results.get(key, {}), **value} if isinstance(value, dict) and key in results else value
    report(args, case, results)
    if args.json:
        settings = {"case": args.case, "particles": case["n"], "threads": args.threads, "t_end": case["t_end"],
                    "box": case["box"], "planetsim_settings": args.set, "swift_settings": case["swift_options"],
                    "machine": machine(), "commit": commit()}  # fmt: skip
        args.json.write_text(json.dumps({**settings, **results}, indent=2, default=str))


if __name__ == "__main__":
    main()
