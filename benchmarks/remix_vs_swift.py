"""planetsim's REMIX against SWIFT's own REMIX on a verification problem, from the same state.

    python benchmarks/remix_vs_swift.py --swift ~/swift-remix/swift --problem square --resolution 20
    python benchmarks/remix_vs_swift.py --swift ~/swift-remix/swift --problem square --resolution 40 --eta 1.487
    python benchmarks/remix_vs_swift.py --swift ~/swift-remix-7-5/swift --problem sod --resolution 40
    python benchmarks/remix_vs_swift.py --swift ~/swift-remix/swift --problem interface --resolution 10 --json out.json
    python benchmarks/remix_vs_swift.py --swift ~/swift-remix/swift --problem kh_mcnally --resolution 64

SWIFT is the user's own build of its REMIX scheme (docs/performance.md, "Comparing with
SWIFT", for the packages and the checkout):

    ./autogen.sh
    ./configure --with-hydro=remix --with-equation-of-state=planetary --with-kernel=wendland-C2 \\
                --disable-mpi --disable-hand-vec --with-gcc-arch=native
    make -j2

SWIFT's planetary ideal gas (material 0, ``planetary_use_idg_def``) takes the build's
adiabatic index, 5/3 unless configured otherwise: the square's gas is 5/3, Sod's is 1.4 and
needs a second build with ``--with-adiabatic-index=7/5`` added.  The script reads the
binary's configure line (``swift --help``) and refuses a build whose scheme or gamma differ.

Problems (planetsim's verification scenes, with hydro.scheme = "remix" and --eta):
- ``square``: scenes/verify/square.toml, --resolution = initial_conditions.resolution
  (20: 11 096 particles, 40: 88 768); error: std(P / P0) over all particles at t = 1
  (sim/problems/square.py, ``measures().pressure_scatter``).
- ``sod``: scenes/verify/sod.toml, --resolution = 1 / initial_conditions.spacing (the
  report's ladder: 40 is spacing 0.025 in width 0.3, 6480 particles, 80 is 0.0125 in 0.15,
  12 960); error: L1 density in 0.5 < x < 1.5 at t = 0.2 (sim/problems/shock_tube.py,
  ``LADDER.error``).
- ``interface``: scenes/verify/interface.toml (Tillotson iron 100 and granite 101),
  --resolution = initial_conditions.resolution; error: r.m.s. P / P0 - 1 near the
  interfaces at t = 1 (sim/problems/interface.py, ``measures().rms``).
- ``kh_mcnally``: scenes/verify/kelvin_helmholtz.toml (McNally et al.'s density ratio 2,
  ideal gas 5/3), --resolution = initial_conditions.resolution (the report's ladder: 16, 32,
  64 are 2326, 9226, 37 420 particles); error: abs(M / M_ref - 1) at t = 1 against their
  reference (sim/problems/kelvin_helmholtz.py, ``LADDER.error``).
- ``kh_planetary``: scenes/verify/kelvin_helmholtz_planetary.toml (SWIFT's Earth-like
  Kelvin-Helmholtz, ANEOS Fe85Si15 400 between forsterite 402, SWIFT's tables being woma's
  files), --resolution = initial_conditions.resolution (32: 9152 particles with the scene's 6
  layers); to 0.8 tau_KH; error: the mode's growth rate d ln M / dt over 0.2-0.7 tau_KH in
  units of linear theory's sigma (sim/problems/kelvin_helmholtz_planetary.py, ``growth``),
  M taken every 0.05 tau_KH: planetsim's after every step (its ``AmplitudeSeries``),
  SWIFT's from a snapshot every 0.05 tau_KH.  At eta 1.487 (SWIFT's own example) the scene
  needs ``--set initial_conditions.layers=8`` (its thin-box check).

What it does, in OUT (default out/remix_vs_swift/PROBLEM_R_eta):
1. Builds planetsim's initial conditions of the scene and writes them as SWIFT's
   (``ic.hdf5``), with the densities planetsim's REMIX starts its evolved density from
   (``InitialConditions.density``: each lattice's own).  SWIFT needs at least three top-level
   cells of 1.1 kernel supports a side in a periodic box; where the box is narrower than that
   the state is tiled (identical copies side by side, IDs n + 1 ... on), and SWIFT's error is
   taken on the first copy, the particles planetsim has.
2. ``swift.yml``: the same units, end time, eta, h tolerance, CFL number (timestep.cfl),
   h_max (planetsim's: 10 x the largest initial h, at most 0.45 box / gamma_K), periodic box
   and materials; SWIFT's REMIX constants are its own (they are planetsim's too).
3. Runs SWIFT (``--hydro --threads=T``) and then planetsim on the same scene (taichi, the
   scene's f64, ``run.threads = T``), and computes both codes' error with planetsim's measure:
   SWIFT's through a small adapter (``SwiftRun``) that reads its last snapshot in planetsim's
   id order (for kh_planetary, each of its snapshots in turn).

Printed: a markdown table (problem, resolution, particles, eta, both errors, both wall
times: SWIFT's as a process from start-up, planetsim's from building the simulation, Taichi's
compilation included), and for kh_planetary both codes' M / M(0) series and SWIFT's rate in
each copy of its tiled box (identical at the start: their spread is how far rounding alone
moves the measure); ``--json`` writes the same as JSON.  SWIFT steps particles on
individual time steps in float32, planetsim's REMIX on global ones in float64.
"""

from __future__ import annotations

import argparse
import json
import math
import re
import shlex
import shutil
import subprocess
import sys
from collections.abc import Callable
from pathlib import Path
from typing import NamedTuple

import h5py
import numpy as np
from common import ROOT, commit, machine, markdown_table  # (common puts the simulator on sys.path)
from vs_swift import internal_units, last_snapshot, parameter_text, swift_eos, timed

from sim import eos as eos_module
from sim import initial_conditions, pipeline
from sim.eos.ideal_gas import IdealGas
from sim.problems import interface, kelvin_helmholtz, shock_tube, square
from sim.problems import kelvin_helmholtz_planetary as kh
from sim.report.runs import run_scene
from sim.scene import load_scene
from sim.snapshot import write_snapshot
from sim.units import Units

SCENES = ROOT / "scenes/verify"
CELL_STRETCH = 1.1  # SWIFT's space_stretch: a top-level cell is at least this many kernel supports
MIN_CELLS = 3  # top-level cells per periodic dimension SWIFT needs
H_GROWTH = 1.25  # room for h to grow in the run before SWIFT's box would be too small


def sod_levels(resolution: int) -> dict:
    """Sod's spacing 1 / resolution, in the width the report's ladder gives it (else 12 spacings)."""
    spacing = 1.0 / resolution
    for level in (*shock_tube.LADDER.levels, *shock_tube.LADDER.quick_levels):
        if abs(level["initial_conditions.spacing"] - spacing) < 1e-9 * spacing:
            return dict(level)
    return {"initial_conditions.spacing": spacing, "initial_conditions.width": 12 * spacing}


class History(NamedTuple):
    """A problem measured on its history rather than its end state: observer(scene) is called
    on the initial state, after every step of planetsim's run and on every SWIFT snapshot
    (its ``every``: the snapshots' spacing); t_end(scene) is the run's end; the problem's
    error reads the observer."""

    observer: Callable
    t_end: Callable[..., float]


KH_END = 0.8  # kh_planetary's end, in tau_KH


def by_resolution(resolution: int) -> dict:
    """The overrides of a problem whose --resolution is initial_conditions.resolution."""
    return {"initial_conditions.resolution": resolution}


def kh_tau(scene) -> float:
    return 2.0 * math.pi / kh.bands(scene).growth_rate


def kh_rate(series: kh.AmplitudeSeries) -> float:
    return kh.growth(series.bands, series.times, series.amplitudes).rate


PROBLEMS = {  # scene, its overrides at a resolution, the error of a finished run (or of a History's observer),
    # what it measures, and the History where the error is of one
    "square": (
        "square.toml",
        by_resolution,
        lambda s: square.measures(s).pressure_scatter,
        "std(P / P0), t = 1",
        None,
    ),
    "sod": ("sod.toml", sod_levels, shock_tube.LADDER.error, "L1 density, 0.5 < x < 1.5, t = 0.2", None),
    "interface": (
        "interface.toml",
        by_resolution,
        lambda s: interface.measures(s).rms,
        "r.m.s. P / P0 - 1 near the interfaces, t = 1",
        None,
    ),
    "kh_mcnally": (
        "kelvin_helmholtz.toml",
        lambda resolution: {**by_resolution(resolution), "run.t_end": kelvin_helmholtz.LADDER.levels[0]["run.t_end"]},
        kelvin_helmholtz.LADDER.error,
        kelvin_helmholtz.LADDER.measure,
        None,
    ),
    "kh_planetary": (
        "kelvin_helmholtz_planetary.toml",
        by_resolution,
        kh_rate,
        f"growth rate of M over {kh.FIT_WINDOW[0]:g}-{kh.FIT_WINDOW[1]:g} tau_KH [sigma], to {KH_END:g} tau_KH",
        History(lambda scene: kh.AmplitudeSeries(kh.bands(scene)), lambda scene: KH_END * kh_tau(scene)),
    ),
}


# -- SWIFT's build, initial conditions and parameters --------------------------------------------
def swift_configuration(binary: str) -> str:
    """The configure line SWIFT prints in its banner."""
    result = subprocess.run([binary, "--help"], capture_output=True, text=True, check=False)
    found = re.search(r"Config\. options: '([^']*)'", result.stdout + result.stderr)
    return found.group(1) if found else ""


def check_build(binary: str, scene, material_ids: np.ndarray) -> str:
    """SWIFT's configure line; stops when it is not REMIX with the planetary EoS, or when the
    problem has ideal gas (material 0) at another gamma than the build's adiabatic index."""
    options = swift_configuration(binary)
    words = shlex.split(options)
    if "--with-hydro=remix" not in words or "--with-equation-of-state=planetary" not in words:
        raise SystemExit(f"{binary}: not a REMIX build with the planetary EoS (configured with {options!r})")
    if np.any(material_ids == 0):
        index = next((w.split("=", 1)[1] for w in words if w.startswith("--with-adiabatic-index=")), "5/3")
        top, bottom = index.split("/") if "/" in index else (index, "1")
        if abs(float(top) / float(bottom) - scene.eos.gamma) > 1e-9:
            raise SystemExit(
                f"{binary}: its ideal gas has gamma {index}, the problem's {scene.eos.gamma:g}: build SWIFT with "
                f"--with-adiabatic-index={'7/5' if abs(scene.eos.gamma - 1.4) < 1e-9 else '...'}"
            )
    return options


def tiles(box: np.ndarray, h: np.ndarray, gamma_kernel: float) -> np.ndarray:
    """Copies of the periodic box along each axis for SWIFT's three top-level cells."""
    cell = CELL_STRETCH * gamma_kernel * H_GROWTH * float(h.max())
    return np.maximum(1, np.ceil(MIN_CELLS * cell / box)).astype(int)


def write_swift_ic(scene, path: Path) -> dict:
    """planetsim's initial conditions of the scene as SWIFT's, tiled where the box is too narrow."""
    gas = eos_module.create(scene.eos)
    ic = initial_conditions.build(scene, gas, 0.0)
    if ic.periodic_box is None or ic.density is None:
        raise SystemExit(f"{scene.scene.name}: a periodic problem whose builder gives the density is needed")
    hydro = pipeline.scene_hydro_params(scene, ic)
    box = np.asarray(ic.periodic_box, dtype=np.float64)
    copies = tiles(box, ic.smoothing_length, hydro.kernel.gamma)
    offsets = np.array([(i, j, k) for i in range(copies[0]) for j in range(copies[1]) for k in range(copies[2])])
    n = ic.n
    arrays = {
        "position": np.concatenate([ic.position + offset * box for offset in offsets]),
        "velocity": np.tile(ic.velocity, (len(offsets), 1)),
        **{
            name: np.tile(np.asarray(value), len(offsets))
            for name, value in (
                ("mass", ic.mass),
                ("internal_energy", ic.internal_energy),
                ("smoothing_length", ic.smoothing_length),
                ("density", ic.density),
                ("material_id", ic.material_id),
            )
        },
        "id": np.arange(1, n * len(offsets) + 1),  # planetsim's id + 1 in the first copy
    }
    write_snapshot(path, arrays, time=0.0, units=Units.from_scene(scene.units), periodic_box=tuple(copies * box))
    return {
        "n": n,
        "copies": copies.tolist(),
        "box": box,
        "swift_box": copies * box,
        "position": ic.position,
        "h_max": hydro.h_max,
        "material_id": ic.material_id,
    }


def swift_parameter_file(
    scene, ic_path: Path, box: np.ndarray, h_max: float, options: dict[str, str], every: float | None = None
) -> str:
    """SWIFT's parameter file for the scene from ic_path, in SWIFT's (tiled) box; SWIFT wants at least
    3 x its aspect ratio top-level cells along the longest side.  A snapshot at the end, or with
    every, one every that from t = 0 on."""
    t_end = scene.run.t_end
    snapshots = {"time_first": t_end, "delta_time": t_end} if every is None else {"time_first": 0, "delta_time": every}
    if scene.hydro.h_min > 0:
        print(f"  note: hydro.h_min = {scene.hydro.h_min:g} is not given to SWIFT", file=sys.stderr)
    sections = {
        "InternalUnitSystem": internal_units(ic_path),
        "InitialConditions": {"file_name": str(ic_path.resolve()), "periodic": 1},
        "TimeIntegration": {"time_begin": 0, "time_end": t_end, "dt_min": 1e-9 * t_end, "dt_max": t_end / 16},
        "Snapshots": {"basename": "snapshot", **snapshots},
        "Statistics": {"time_first": 0, "delta_time": t_end / 4},
        "Restarts": {"enable": 0},
        "SPH": {
            "resolution_eta": scene.hydro.eta, "h_tolerance": scene.hydro.h_tolerance,
            "CFL_condition": scene.timestep.cfl, "h_max": h_max,
        },
        "Scheduler": {"max_top_level_cells": max(16, math.ceil(MIN_CELLS * box.max() / box.min()))},
        "EoS": swift_eos(ic_path),
    }  # fmt: skip
    return parameter_text(sections, options)


# -- SWIFT's end state as planetsim's measures read a simulation -----------------------------------
class SwiftRun:
    """What the problems' measures read of a finished simulation (``scene``, ``n``, ``time``,
    ``particles(*names)`` in planetsim's id order), from SWIFT's last snapshot: the first copy's
    particles (SWIFT IDs 1 ... n; copy k's: k n + 1 ... (k + 1) n), positions wrapped into
    planetsim's box."""

    DATASETS = {
        "position": "Coordinates", "velocity": "Velocities", "density": "Densities", "pressure": "Pressures",
        "internal_energy": "InternalEnergies", "material_id": "MaterialIDs", "mass": "Masses",
        "smoothing_length": "SmoothingLengths",
    }  # fmt: skip

    def __init__(self, snapshot: Path, scene, n: int, box: np.ndarray, copy: int = 0):
        self.scene, self.n, self.box = scene, n, box
        self.units = Units.from_scene(scene.units)
        with h5py.File(snapshot) as f:
            self.time = float(np.atleast_1d(f["Header"].attrs["Time"])[0])
            ids = f["PartType0/ParticleIDs"][()].astype(np.int64).ravel() - copy * n
            mine = np.flatnonzero((ids >= 1) & (ids <= n))
            if len(mine) != n or not np.array_equal(np.sort(ids[mine]), np.arange(1, n + 1)):
                raise SystemExit(f"{snapshot}: copy {copy}'s IDs are not all there (SWIFT lost particles?)")
            order = mine[np.argsort(ids[mine])]
            self._data = {name: np.asarray(f["PartType0/" + key][()])[order] for name, key in self.DATASETS.items()}
        self._data["position"] = np.mod(self._data["position"].astype(np.float64), box)
        self._data["material_id"] = self._data["material_id"].astype(np.int32)

    def sound_speed(self) -> np.ndarray:
        """c from SWIFT's density and u by planetsim's EoS of each particle's material."""
        rho = self._data["density"].astype(np.float64)
        u = self._data["internal_energy"].astype(np.float64)
        c = np.empty_like(rho)
        gas = eos_module.create(self.scene.eos)
        for material in np.unique(self._data["material_id"]):
            chosen = self._data["material_id"] == material
            eos = eos_module.for_material(int(material), gas if self.scene.eos.type == "ideal_gas" else None)
            if isinstance(eos, IdealGas):
                c[chosen] = eos.pressure_sound_speed(rho[chosen], u[chosen])[1]  # unit-free
            else:
                si = eos.pressure_sound_speed(
                    rho[chosen] * self.units.density_si, u[chosen] * self.units.specific_energy_si
                )[1]
                c[chosen] = si / self.units.speed_si
        return c

    def particles(self, *names: str) -> dict[str, np.ndarray]:
        out = {}
        for name in names:
            if name == "sound_speed":
                out[name] = self.sound_speed()
            elif name in self._data:
                value = self._data[name]
                out[name] = value.ravel() if value.ndim == 2 and value.shape[1] == 1 else value
            else:
                raise KeyError(f"SwiftRun: SWIFT's snapshot gives no {name!r}")
        return out


def history_of(series: kh.AmplitudeSeries) -> dict[str, list[float]]:
    """t / tau_KH and M / M(0) of an amplitude series (for the JSON and the log)."""
    g = kh.growth(series.bands, series.times, series.amplitudes)
    return {"t_tau": [round(float(t), 4) for t in g.time], "M_over_M0": [round(float(m), 4) for m in g.amplitude]}


# -- the comparison -----------------------------------------------------------------------------
def arguments() -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--swift", required=True, help="SWIFT's REMIX binary (see the docstring for its build)")
    parser.add_argument("--problem", choices=sorted(PROBLEMS), required=True)
    parser.add_argument("--resolution", type=int, required=True, help="the problem's resolution (see above)")
    parser.add_argument("--eta", type=float, default=1.2348, help="resolution eta of both codes")
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="a planetsim scene key")
    parser.add_argument("--swift-set", action="append", default=[], metavar="SECTION:KEY=VALUE",
                        help="a SWIFT parameter over the script's, e.g. SPH:CFL_condition=0.1")  # fmt: skip
    parser.add_argument("--skip-planetsim", action="store_true", help="run SWIFT only")
    parser.add_argument("--reuse-swift", action="store_true",
                        help="measure the SWIFT run already in OUT (same parameters) instead of running it again")  # fmt: skip
    parser.add_argument("--out", type=Path, help="working folder (default out/remix_vs_swift/PROBLEM_R_eta)")
    parser.add_argument("--json", type=Path, help="also write the results here")
    args = parser.parse_args()
    if shutil.which(args.swift) is None:
        parser.error(f"--swift {args.swift}: no such executable")
    if any("=" not in option or ":" not in option.split("=", 1)[0] for option in args.swift_set):
        parser.error(f"--swift-set {args.swift_set}: each must be SECTION:KEY=VALUE")
    return args


def main() -> None:
    args = arguments()
    scene_file, levels, error, measure, history = PROBLEMS[args.problem]
    overrides = {
        **levels(args.resolution),
        "hydro.scheme": "remix",
        "hydro.eta": args.eta,
        "run.threads": args.threads,
    }
    overrides = [f"{key}={json.dumps(value)}" for key, value in overrides.items()] + args.set
    scene = load_scene(SCENES / scene_file, overrides)
    if history is not None:
        overrides.append(f"run.t_end={json.dumps(history.t_end(scene))}")
        scene = load_scene(SCENES / scene_file, overrides)
    every = history.observer(scene).every if history is not None else None
    out = (args.out or ROOT / "out/remix_vs_swift" / f"{args.problem}_{args.resolution}_{args.eta:g}").resolve()
    swift_folder = out / "swift"
    reuse = args.reuse_swift and any(swift_folder.glob("snapshot_*.hdf5"))
    if not reuse:
        if swift_folder.exists():
            shutil.rmtree(swift_folder)
        swift_folder.mkdir(parents=True)

    ic_path = swift_folder / "ic.hdf5"
    state = write_swift_ic(scene, ic_path)
    configuration = check_build(args.swift, scene, state["material_id"])
    options = dict(option.split("=", 1) for option in args.swift_set)
    parameters = swift_parameter_file(scene, ic_path, state["swift_box"], state["h_max"], options, every)
    copies = int(np.prod(state["copies"]))
    print(f"  SWIFT: {state['n'] * copies} particles ({state['copies']} copies of the box)", file=sys.stderr)
    if reuse:
        if (swift_folder / "swift.yml").read_text() != parameters:
            raise SystemExit(f"--reuse-swift: {swift_folder / 'swift.yml'} is not this run's parameter file")
        done = re.findall(r"^\[(\d+\.\d+)\] main: done", (swift_folder / "swift.log").read_text(), re.M)
        swift_wall = float(done[-1]) if done else float("nan")  # SWIFT's own clock, from its start
    else:
        (swift_folder / "swift.yml").write_text(parameters)
        binary = str(Path(shutil.which(args.swift)).resolve())
        swift_wall = timed([binary, "--hydro", f"--threads={args.threads}", "swift.yml"], swift_folder,
                           swift_folder / "swift.log")  # fmt: skip
    swift = SwiftRun(last_snapshot(swift_folder, "snapshot_*.hdf5"), scene, state["n"], state["box"])
    measured, copy_errors = swift, []
    if history is not None:  # every snapshot in turn, of each copy (the copies' spread: how chaotic the measure is)
        for copy in range(copies):
            observer = history.observer(scene)
            for snapshot in sorted(swift_folder.glob("snapshot_*.hdf5")):
                observer(SwiftRun(snapshot, scene, state["n"], state["box"], copy))
            measured = observer if copy == 0 else measured
            copy_errors.append(float(error(observer)))
    result = {
        "problem": args.problem, "resolution": args.resolution, "particles": state["n"], "eta": args.eta,
        "measure": measure, "swift_error": float(error(measured)), "swift_wall_s": swift_wall,
        "swift_time": swift.time, "swift_copies": state["copies"], "swift_particles": state["n"] * copies,
        "threads": args.threads,
    }  # fmt: skip
    if history is not None:
        result["swift_history"] = history_of(measured)
        result["swift_copy_errors"] = copy_errors
    if not args.skip_planetsim:
        print("  planetsim", file=sys.stderr)
        observer = history.observer(scene) if history is not None else None
        simulation, seconds, _, _ = run_scene(SCENES / scene_file, overrides, observe=observer)
        start = simulation.initial_conditions
        if simulation.n != state["n"] or not np.array_equal(start.position, state["position"]):
            raise SystemExit("planetsim's initial state is not the one given to SWIFT (its first copy)")
        result.update(
            planetsim_error=float(error(simulation if observer is None else observer)), planetsim_wall_s=seconds,
            planetsim_time=simulation.time, planetsim_steps=simulation.step_count,
        )  # fmt: skip
        if observer is not None:
            result["planetsim_history"] = history_of(observer)

    print(f"{measure}; {args.threads} thread(s) each; {machine()}, commit {commit()}\n")
    columns = ["problem", "resolution", "particles", "eta", "planetsim REMIX", "SWIFT REMIX", "planetsim wall [s]",
               "SWIFT wall [s]"]  # fmt: skip

    def shown(key: str, form: str) -> str:
        return f"{result[key]:{form}}" if key in result else "-"

    particles = f"{state['n']}" + (f" ({state['n'] * copies} in SWIFT)" if copies > 1 else "")
    row = [args.problem, str(args.resolution), particles, f"{args.eta:g}", shown("planetsim_error", ".4f"),
           shown("swift_error", ".4f"), shown("planetsim_wall_s", ".1f"), shown("swift_wall_s", ".1f")]  # fmt: skip
    print(markdown_table(columns, [row]))
    for code in ("planetsim", "swift"):
        if f"{code}_history" in result:
            shown_history = result[f"{code}_history"]
            pairs = ", ".join(f"{t:.2f}: {m:.3f}" for t, m in zip(shown_history["t_tau"], shown_history["M_over_M0"]))
            print(f"\n{code} M / M(0) at t / tau_KH = {pairs}")
    if len(result.get("swift_copy_errors", [])) > 1:
        print(f"\nSWIFT's error in each copy of the box: {', '.join(f'{e:.4f}' for e in result['swift_copy_errors'])}")
    if args.json:
        settings = {"planetsim_settings": overrides, "swift_settings": options, "swift_configuration": configuration,
                    "machine": machine(), "commit": commit()}  # fmt: skip
        args.json.write_text(json.dumps({**result, **settings}, indent=2, default=str))


if __name__ == "__main__":
    main()
