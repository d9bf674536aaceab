"""Command line: ``planetsim run SCENE.toml --out DIR ...`` (also ``python -m sim``).

Exit codes: 0 done, 1 the run failed (a step failed its checks, the watchdog stopped it),
2 bad input (nothing written).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from .parallel import abort_on_failure, world
from .runner import Checkpointing
from .scene import SceneError, keys_table, load_scene
from .simulation import Simulation, SimulationError


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="planetsim", description="SPH + Barnes-Hut planetary-impact simulator")
    commands = parser.add_subparsers(dest="command", required=True)
    run = commands.add_parser("run", help="run a scene and write DIR/recording.rrd, statistics.csv, snapshot_NNNN.hdf5")
    run.add_argument("scene", help="scene file (TOML)")
    run.add_argument("--out", required=True, help="output directory")
    run.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="override a scene key, e.g. hydro.eta=1.3 (repeatable)",
    )
    end = run.add_mutually_exclusive_group()
    end.add_argument("--steps", type=int, help="run exactly N steps (0: write the initial state and stop)")
    end.add_argument("--t-end", type=float, help="run to simulated time T [code time] (default: run.t_end)")
    run.add_argument(
        "--every", type=int, help="log particles to the recording every K-th step (default: run.record_every)"
    )
    run.add_argument(
        "--snapshot-every", type=int, help="also write a snapshot every K-th step (default: run.snapshot_every)"
    )
    run.add_argument("--backend", help="compute backend (same as --set run.backend=...)")
    run.add_argument("--device", help="cpu or cuda (same as --set run.device=...)")
    run.add_argument(
        "--serve",
        nargs="?",
        const=9876,
        type=int,
        metavar="PORT",
        help="also stream live from a gRPC server on 127.0.0.1:PORT (default 9876)",
    )
    run.add_argument("--connect", metavar="URL", help="also send the recording to a running viewer at URL")
    run.add_argument("--no-recording", action="store_true", help="do not write recording.rrd")
    run.add_argument(
        "--checkpoint-every",
        metavar="N|Nm",
        help="write DIR/checkpoint.hdf5 every N steps, or every N wall minutes (Nm)",
    )
    run.add_argument("--quiet", action="store_true", help="no progress bar or run log")
    resume = commands.add_parser("resume", help="continue a run from DIR/checkpoint.hdf5, bit for bit")
    resume.add_argument("out", metavar="DIR", help="the run directory")
    end = resume.add_mutually_exclusive_group()
    end.add_argument("--steps", type=int, help="run until step N (default: the run's own end)")
    end.add_argument("--t-end", type=float, help="run until simulated time T (default: the run's own end)")
    resume.add_argument("--serve", nargs="?", const=9876, type=int, metavar="PORT")
    resume.add_argument("--connect", metavar="URL")
    resume.add_argument("--quiet", action="store_true")
    resume.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="change a timestep.*, guards.* or run.* key (not run.precision), e.g. to get past a failed step",
    )
    check = commands.add_parser("crosscheck", help="run a scene on two backends from the same state and compare them")
    check.add_argument("scene", help="scene file (TOML)")
    check.add_argument(
        "--backends",
        default="taichi,warp",
        help="comma-separated backends; the first is the reference (default taichi,warp)",
    )
    check.add_argument("--steps", type=int, default=5, help="steps to take before comparing positions (default 5)")
    check.add_argument(
        "--set", action="append", default=[], metavar="KEY=VALUE", help="override a scene key (repeatable)"
    )
    check.add_argument(
        "--tolerance",
        type=float,
        help="largest allowed max relative difference at t = 0 (default 1e-10 in f64, 1e-4 in f32)",
    )
    check.add_argument(
        "--step-tolerance",
        type=float,
        help="the same for positions and velocities after the steps (default: 100 x --tolerance)",
    )
    analyse = commands.add_parser(
        "analyse",
        help="what the collision made: bound remnants, disk, ejecta (DIR's last snapshot, or every one with --all)",
    )
    analyse.add_argument("dir", metavar="DIR", help="the run directory")
    which = analyse.add_mutually_exclusive_group()
    which.add_argument(
        "--snapshot", metavar="FILE", help="analyse this snapshot (a path, or a name in DIR) instead of the last"
    )
    which.add_argument(
        "--all", action="store_true",
        help="analyse every snapshot_NNNN.hdf5 and write DIR/analysis.csv, analysis.png and analysis.rrd",
    )  # fmt: skip
    analyse.add_argument(
        "--satellite-density", type=float, metavar="RHO",
        help="density of a satellite for the Roche radius [code units] (default: the remnant's mean density)",
    )  # fmt: skip
    analyse.add_argument(
        "--planet-density", type=float, metavar="RHO",
        help="the remnant's radius from its mass and this mean density [code units], as Canup (2004) does "
        "(default: its mass-weighted mean SPH density)",
    )  # fmt: skip
    analyse.add_argument(
        "--min-particles", type=int, default=10, metavar="N",
        help="fewest particles of a remnant; a seed binding fewer is skipped (default 10)",
    )  # fmt: skip
    analyse.add_argument("--quiet", action="store_true", help="no progress lines")
    keys = commands.add_parser("keys", help="print the scene keys as a markdown table")
    keys.add_argument(
        "--update", metavar="FILE", help="rewrite the table between the keys-table markers of FILE (the README)"
    )
    commands.add_parser(
        "report", help="error against run time for every accuracy knob (see planetsim report --help)", add_help=False
    )
    return parser


KEYS_START, KEYS_END = "<!-- keys-table:start -->", "<!-- keys-table:end -->"


def update_keys_table(path: Path) -> int:
    text = path.read_text()
    if KEYS_START not in text or KEYS_END not in text:
        return fail(f"{path}: no {KEYS_START} ... {KEYS_END} markers", 2)
    head, rest = text.split(KEYS_START, 1)
    _, tail = rest.split(KEYS_END, 1)
    path.write_text(f"{head}{KEYS_START}\n{keys_table()}\n{KEYS_END}{tail}")
    return 0


def fail(message: str, code: int) -> int:
    """Report an error and return its exit code; under MPI, rank 0 reports an error that
    every rank meets (sim.parallel)."""
    if world().is_root:
        print(f"planetsim: error: {message}", file=sys.stderr)
    return code


def _run_log(quiet: bool):
    """The run log's printer: lines on stderr, from rank 0 alone under MPI."""
    if quiet or not world().is_root:
        return lambda line: None
    return lambda line: print(f"planetsim: {line}", file=sys.stderr)


def _local_failure(error: Exception) -> None:
    """Under MPI, an error that one rank may meet alone is raised on (sim.parallel aborts
    the job); in one process it becomes an exit code."""
    if world().size > 1:
        raise error


def _check_counts(args, names=("steps", "every", "snapshot_every", "serve")) -> None:
    for name in names:
        value = getattr(args, name)
        if value is not None and (value < 0 or (value == 0 and name in ("every", "serve"))):
            raise SceneError(
                f"--{name.replace('_', '-')} = {value}: must be {'>= 0' if name in ('steps', 'snapshot_every') else '> 0'}"
            )
    if getattr(args, "t_end", None) is not None and not args.t_end > 0:
        raise SceneError(f"--t-end = {args.t_end}: must be > 0")


def _check_out(out: Path) -> None:
    """--out must be a folder or a path that can become one (no file on the way)."""
    for path in (out, *out.parents):
        if path.exists():
            if not path.is_dir():
                where = "exists and is not a directory" if path == out else f"{path} is a file, not a directory"
                raise SceneError(f"--out {out}: {where}")
            return


def _check_live(args) -> None:
    """--serve and --connect checked before anything is written (ValueError: one line)."""
    from viewer import check_connect_url, check_serve_port

    if args.serve is not None:
        check_serve_port(args.serve)
    if args.connect is not None:
        check_connect_url(args.connect)


def run_command(args) -> int:
    overrides = list(args.set)
    if args.backend:
        overrides.append(f"run.backend={args.backend}")
    if args.device:
        overrides.append(f"run.device={args.device}")
    log = _run_log(args.quiet)
    try:
        _check_counts(args)
        checkpointing = Checkpointing.parse(args.checkpoint_every)
        scene = load_scene(args.scene, overrides)
        out = Path(args.out)
        _check_out(out)
        _check_live(args)
        simulation = Simulation(scene, log=log)
    except SceneError as error:
        return fail(str(error), 2)
    except SimulationError as error:  # the initial state has no usable time step
        return fail(str(error).splitlines()[0], 2)
    except (RuntimeError, ValueError) as error:  # backend or device not available, bad physics
        _local_failure(error)
        return fail(str(error).splitlines()[0], 2)

    # Only from here on is anything written.
    if world().is_root:
        out.mkdir(parents=True, exist_ok=True)
    every = args.every or scene.run.record_every
    snapshot_every = scene.run.snapshot_every if args.snapshot_every is None else args.snapshot_every
    path = None if args.no_recording else out / "recording.rrd"
    return _execute(simulation, out, args, path, dict(steps=args.steps, t_end=args.t_end, record_every=every,
                                                      snapshot_every=snapshot_every, checkpointing=checkpointing))  # fmt: skip


def _execute(simulation, out: Path, args, recording_path, run_options: dict, resumed: bool = False) -> int:
    """Run with a recording, turning a failed run into one line and exit code 1."""
    from viewer import Recording

    from .runner import run

    recording = None
    if world().is_root and (recording_path is not None or args.serve or args.connect):
        units = simulation.units
        t_end = run_options["t_end"] if run_options["t_end"] is not None else simulation.scene.run.t_end
        recording = Recording(
            recording_path,
            serve_port=args.serve,
            connect_url=args.connect,
            recording_name=simulation.scene.scene.name,
            time_unit_s=units.time_s,
            duration=None if run_options["steps"] is not None else t_end,
            density_label="density [kg/m^3]",
            density_scale=units.density_si,
        )
        if recording.server_uri:
            print(
                f"planetsim: live recording at {recording.server_uri}  (open with: rerun {recording.server_uri})",
                file=sys.stderr,
            )
    try:
        summary = run(simulation, out, recording=recording, progress=not args.quiet, resumed=resumed, **run_options)
    except SimulationError as error:  # from the state every rank holds alike
        return fail(str(error).splitlines()[0], 1)
    except (RuntimeError, FloatingPointError) as error:
        _local_failure(error)
        return fail(str(error).splitlines()[0], 1)
    finally:
        if recording is not None:
            recording.close()
    if not args.quiet and world().is_root:
        print(
            f"planetsim: done: {summary.steps} steps to t = {summary.time:.6g} in {summary.wall_s:.1f} s; wrote {out}",
            file=sys.stderr,
        )
    return 0


# what a resume may change: how the run steps, not what it simulates
RESUMABLE_SECTIONS = ("timestep.", "guards.", "run.")


def resume_command(args) -> int:
    from .checkpoint import CHECKPOINT, read_checkpoint
    from .runner import Checkpointing, next_recording_path, truncate_statistics
    from .scene import apply_overrides, parse_override, validate

    out = Path(args.out)
    log = _run_log(args.quiet)
    try:
        _check_counts(args, ("steps",))
        state = read_checkpoint(out / CHECKPOINT)
        for text in args.set:
            key = parse_override(text)[0]
            if not key.startswith(RESUMABLE_SECTIONS) or key == "run.precision":
                raise SceneError(
                    f"resume --set {key}: only timestep.*, guards.* and run.* keys (not run.precision) can change"
                    " on resume; the particles and the physics come from the checkpoint"
                )
        scene = validate(apply_overrides(state["scene"], args.set), str(out / CHECKPOINT))
        _check_live(args)
        simulation = Simulation(scene, log=log, checkpoint=state)
    except SceneError as error:
        return fail(str(error), 2)
    except (RuntimeError, ValueError) as error:
        _local_failure(error)
        return fail(str(error).splitlines()[0], 2)
    info = state["run"]
    if (out / "statistics.csv").exists() and world().is_root:
        truncate_statistics(out / "statistics.csv", simulation.step_count)
    steps = args.steps if args.steps is not None else (info["steps"] if args.t_end is None else None)
    options = dict(
        steps=steps, t_end=args.t_end if args.t_end is not None else info["t_end"], record_every=info["record_every"],
        snapshot_every=info["snapshot_every"], checkpointing=Checkpointing(info["checkpoint_steps"], info["checkpoint_minutes"]),
    )  # fmt: skip
    return _execute(simulation, out, args, next_recording_path(out), options, resumed=True)


def crosscheck_command(args) -> int:
    from .crosscheck import TOLERANCE, crosscheck, format_table

    backends = [b.strip() for b in args.backends.split(",") if b.strip()]
    try:
        if len(backends) < 2:
            raise SceneError(f"--backends {args.backends}: name at least two backends")
        if args.steps < 0:
            raise SceneError(f"--steps = {args.steps}: must be >= 0")
        scene = load_scene(args.scene, args.set)
        initial, final = crosscheck(scene, backends, args.steps)
    except SceneError as error:
        return fail(str(error), 2)
    except (RuntimeError, ValueError) as error:
        return fail(str(error).splitlines()[0], 2)
    tolerance = args.tolerance if args.tolerance is not None else TOLERANCE[scene.run.precision]
    step_tolerance = args.step_tolerance if args.step_tolerance is not None else 100.0 * tolerance
    print(
        f"{scene.source}: {', '.join(backends)}, {scene.run.precision}; differences per particle relative to the RMS of the quantity"
    )
    print(format_table(initial + final, backends[0]))
    worst = max((d.max_relative for d in initial), default=0.0)
    worst_steps = max((d.max_relative for d in final), default=0.0)
    ok = worst <= tolerance and worst_steps <= step_tolerance
    print(f"{'agree' if ok else 'DISAGREE'}: worst {worst:.2e} at t = 0 (tolerance {tolerance:.0e}), "
          f"{worst_steps:.2e} after {args.steps} steps (tolerance {step_tolerance:.0e})")  # fmt: skip
    return 0 if ok else 1


def analyse_command(args) -> int:
    from .analyse import analyse_run, analyse_snapshot_file, format_table, select_snapshots, time_table

    log = (lambda line: None) if args.quiet else (lambda line: print(f"planetsim: {line}", file=sys.stderr))
    try:
        for name in ("satellite_density", "planet_density"):
            value = getattr(args, name)
            if value is not None and not 0 < value < float("inf"):
                raise SceneError(f"--{name.replace('_', '-')} = {value}: must be finite and > 0")
        if args.min_particles < 1:
            raise SceneError(f"--min-particles = {args.min_particles}: must be >= 1")
        files = select_snapshots(args.dir, args.snapshot, args.all)
        options = dict(satellite_density=args.satellite_density, planet_density=args.planet_density,
                       min_particles=args.min_particles)  # fmt: skip
        if args.all:
            rows, analysis, units, plotted = analyse_run(args.dir, files, log=log, **options)
        else:
            analysis, units, _ = analyse_snapshot_file(files[0][1], **options)
    except SceneError as error:
        return fail(str(error), 2)
    except (OSError, KeyError) as error:  # a file that opens as HDF5 but does not read as a snapshot
        return fail(f"{str(error).splitlines()[0] if str(error) else type(error).__name__}", 2)
    print(format_table(analysis, units, files[-1][1].name))
    if args.all:
        print()
        print(time_table(rows))
        written = ["analysis.csv", "analysis.rrd"] + (["analysis.png"] if plotted else [])
        if not plotted:
            print(
                'planetsim: matplotlib is not installed (pip install -e ".[report]"): no analysis.png', file=sys.stderr
            )
        log(f"wrote {', '.join(str(Path(args.dir) / name) for name in written)}")
    return 0


def main(argv: list[str] | None = None) -> int:
    """The command line; under MPI a failure of one rank aborts the job (sim.parallel)."""
    return abort_on_failure(lambda: _main(argv))


# commands that run under mpiexec (the others are one process's work)
MPI_COMMANDS = ("run", "resume")


def _main(argv: list[str] | None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if world().size > 1 and argv[:1] and argv[0] not in MPI_COMMANDS:
        return fail(f"{argv[0]} runs in one process; under mpiexec only {' and '.join(MPI_COMMANDS)} do", 2)
    if argv[:1] == ["report"]:
        from .report import main as report_main

        return report_main(argv[1:])
    args = _parser().parse_args(argv)
    if args.command == "keys":
        if args.update:
            return update_keys_table(Path(args.update))
        print(keys_table())
        return 0
    if args.command == "crosscheck":
        return crosscheck_command(args)
    if args.command == "resume":
        return resume_command(args)
    if args.command == "analyse":
        return analyse_command(args)
    return run_command(args)


if __name__ == "__main__":
    sys.exit(main())
