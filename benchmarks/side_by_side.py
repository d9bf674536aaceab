"""Stage times of two versions of the Taichi kernels side by side, in one process, on the
same particles.

    python benchmarks/side_by_side.py --base 2ba2caa                      # 1e6 particles
    python benchmarks/side_by_side.py --base 2ba2caa --n 300000 --repeats 8
    python benchmarks/side_by_side.py --base HEAD --stages "sort + grid" density
    python benchmarks/side_by_side.py --base HEAD --set hydro.conduction=true       # an option's cost

The ``kernels`` package of the base commit is read from git into a temporary directory and
imported under another name, sharing this tree's Taichi runtime.  Both backends get the same
arrays (this tree's impact scene after one step, f32), and their stages are called in turn,
round after round, so that both see the same load on a shared machine: sort and grid,
density (one evaluation per particle at the current h, so both do the same work), SPH
forces, tree and gravity, time step.  Printed per stage: the best and the median time of
each, the ratio of the best times and the median of the per-round ratios (base / this tree:
above 1, this tree is faster), and whether each output is bit-identical.  Both versions must
have the Backend interface of kernels/interface.py.
"""

from __future__ import annotations

import argparse
import dataclasses
import importlib
import io
import os
import subprocess
import sys
import tarfile
import tempfile
import time
from pathlib import Path

import numpy as np
import taichi as ti
from common import ROOT, commit, machine, print_table

import kernels.taichi.runtime  # noqa: E402
import sim  # noqa: E402
from kernels.arrays import ALL_ARRAYS  # noqa: E402
from kernels.switches import initial_switches  # noqa: E402
from sim.params import hydro_params, hydro_record  # noqa: E402
from sim.scene import parse_override  # noqa: E402

OUTPUTS = ("density", "smoothing_length", "acceleration_hydro", "internal_energy_rate", "signal_speed",
           "acceleration_gravity", "potential")  # fmt: skip


def import_base_kernels(revision: str, directory: Path):
    """The Taichi backend class of ``revision``'s kernels package, imported as kernels_base."""
    archive = subprocess.run(["git", "archive", "--format=tar", revision, "kernels"], cwd=ROOT, capture_output=True)
    if archive.returncode != 0:
        raise SystemExit(f"--base {revision}: {archive.stderr.decode().strip()}")
    with tarfile.open(fileobj=io.BytesIO(archive.stdout)) as tar:
        tar.extractall(directory, filter="data")
    (directory / "kernels").rename(directory / "kernels_base")
    sys.path.insert(0, str(directory))
    # one Taichi runtime per process: the base must not initialise (and reset) its own
    sys.modules["kernels_base.taichi.runtime"] = kernels.taichi.runtime
    return importlib.import_module("kernels_base.taichi").TaichiBackend


def base_hydro(simulation):
    """The run's SPH settings as the base's HydroParams: by field name, from the record a
    checkpoint keeps (an older base names the smoothing kernel and its Gaussian cut-off; a
    newer one takes the resolved kernel)."""
    record = hydro_record(simulation.hydro, simulation.scene.hydro.gaussian_cutoff)
    base_params = importlib.import_module("kernels_base.interface").HydroParams
    names = {f.name for f in dataclasses.fields(base_params)}
    if "gaussian_cutoff" not in names:  # a base that carries the resolved kernel
        record["kernel"] = simulation.hydro.kernel
    return base_params(**{name: record[name] for name in names})


def stages(simulation, hydro):
    hydro = dataclasses.replace(hydro, adaptive=False)
    gravity = simulation.gravity
    step = simulation.scene.timestep
    switches = {}
    if hydro.viscosity_switch or hydro.conduction:
        switches["switches"] = lambda b: b.update_switches(hydro, simulation.dt)
    return {
        "sort + grid": lambda b: (b.sort(), b.build_grid(hydro)),
        "density": lambda b: b.density(hydro),
        **switches,
        "SPH forces": lambda b: b.sph_forces(hydro),
        "tree + gravity": lambda b: (b.build_tree(gravity), b.gravity(gravity)),
        "time step": lambda b: b.max_timestep(
            cfl=step.cfl,
            acceleration_factor=step.acceleration_factor,
            hydro=True,
            softening=gravity.softening,
            kernel_gamma=simulation.kernel_gamma,
        ),  # fmt: skip
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--base", required=True, help="commit whose kernels are the base")
    parser.add_argument("--n", type=int, default=1_000_000, help="particles (impact scene)")
    parser.add_argument("--repeats", type=int, default=5, help="timed rounds (after one warm-up round)")
    parser.add_argument("--threads", type=int, default=0, help="0: all cores")
    parser.add_argument("--stages", nargs="+", metavar="STAGE", help="only these stages (default: all)")
    parser.add_argument(
        "--set", action="append", default=[], metavar="hydro.KEY=VALUE",
        help="a hydro key for this tree's side only (the cost of an option: --base HEAD --set hydro.conduction=true)",
    )  # fmt: skip
    args = parser.parse_args()
    changes = dict(parse_override(text) for text in args.set)
    if any(not key.startswith("hydro.") for key in changes):
        raise SystemExit(f"--set: only hydro keys, got {', '.join(changes)}")

    scene = sim.load_scene(ROOT / "scenes/impact.toml", [
        f"initial_conditions.particles={args.n}", "run.precision=f32", f"run.threads={args.threads}",
    ])  # fmt: skip
    simulation = sim.Simulation(scene)
    simulation.step()
    ours = simulation.backend
    with tempfile.TemporaryDirectory() as tmp:
        base = import_base_kernels(args.base, Path(tmp))(ours.n, precision="f32", threads=ours.threads)
        known = importlib.import_module("kernels_base.interface").ALL_ARRAYS  # an older base may know fewer arrays
        base.set_arrays(**ours.get_arrays(*(name for name in ALL_ARRAYS if name in known)))
        base.key_box = ours.sort_state()  # the run's key box, so that both sort alike
        hydro = hydro_params(simulation.scene.hydro, **{key[len("hydro.") :]: value for key, value in changes.items()})
        hydro = dataclasses.replace(hydro, h_max=simulation.hydro.h_max, h_min=simulation.hydro.h_min)
        if hydro.viscosity_switch or hydro.conduction:
            ours.set_arrays(**initial_switches(hydro, ours.n))
        calls = stages(simulation, hydro)
        base_calls = stages(simulation, base_hydro(simulation))
        base_calls.pop("switches", None)  # the base runs the plain scheme
        unknown = set(args.stages or ()) - set(calls)
        if unknown:
            raise SystemExit(f"--stages: unknown {', '.join(sorted(unknown))}; known: {', '.join(calls)}")
        base_calls["sort + grid"](base)  # keys, grid and key box for stages run without the sort
        calls["sort + grid"](ours)
        calls = {stage: call for stage, call in calls.items() if not args.stages or stage in args.stages}
        times = {(stage, who): [] for stage in calls for who in ("base", "this")}
        for round_ in range(args.repeats + 1):
            for who, backend, own_calls in (("base", base, base_calls), ("this", ours, calls)):
                for stage in calls:
                    if stage not in own_calls:
                        continue
                    start = time.perf_counter()
                    own_calls[stage](backend)
                    ti.sync()
                    if round_ > 0:
                        times[(stage, who)].append(time.perf_counter() - start)
            print(f"... round {round_} of {args.repeats}", file=sys.stderr, flush=True)
        outputs = ours.get_arrays(*OUTPUTS), base.get_arrays(*OUTPUTS)
    rows = []
    for stage in calls:
        b, t = np.array(times[(stage, "base")]), np.array(times[(stage, "this")])
        if not b.size:  # a stage of this side's options only
            rows.append([stage, "-", "-", t.min(), np.median(t), "-", "-"])
            continue
        rows.append([stage, b.min(), np.median(b), t.min(), np.median(t), b.min() / t.min(), np.median(b / t)])
    print_table(
        ["stage", "base best [s]", "base median [s]", "this best [s]", "this median [s]", "best base / this",
         "median of base / this"],
        rows,
        f"Side by side: kernels of {args.base} (base) against {commit()} (this"
        + (f", with {' '.join(args.set)}" if args.set else "")
        + f"), impact scene, N = {ours.n}, "
        f"taichi f32, {ours.threads or os.cpu_count()} threads, {args.repeats} rounds; {machine()}",
    )  # fmt: skip
    for name in OUTPUTS:
        a, b = outputs[0][name], outputs[1][name]
        same = np.array_equal(a, b)
        scale = float(np.max(np.abs(a))) or 1.0
        print(
            f"{name}: "
            + ("bit-identical" if same else f"max abs difference {np.max(np.abs(a - b)) / scale:.2e} of max abs")
        )


if __name__ == "__main__":
    main()
