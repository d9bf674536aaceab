"""Command line: ``planetsim run SCENE.toml --out DIR ...`` (also ``python -m sim``).

Exit codes: 0 done; 1 the run failed (a step failed its checks, the watchdog stopped it,
an output could not be written, an unexpected error, whose traceback goes to
DIR/error.log); 2 bad input (nothing written); 130 and 143 stopped by SIGINT and SIGTERM
(with a checkpoint, once the run has started); 141 the reader of the output went away (a
broken pipe).  No traceback reaches the user unless ``--debug`` (anywhere on the command
line) or PLANETSIM_DEBUG=1 asks for it.
"""

from __future__ import annotations

import argparse
import contextlib
import os
import sys
from dataclasses import replace
from pathlib import Path

from . import files, interrupts, rundir
from .checkpoint import CHECKPOINT, PREVIOUS_CHECKPOINT
from .files import StorageError
from .parallel import abort_on_failure, fail, world  # fail: also sim.cli's, as it was
from .runner import Checkpointing
from .scene import keys_table, load_scene
from .simulation import Simulation, SimulationError
from .vocabulary import SceneError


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
        "--framing",
        choices=("run", "first"),
        default="run",
        help="the viewer's framing: the bound mass of the whole run (default; widened as a live run spreads), "
        "or fixed on the first frame",
    )
    run.add_argument(
        "--checkpoint-every",
        metavar="N|Nm",
        help="write DIR/checkpoint.hdf5 every N steps, or every N wall minutes (Nm)",
    )
    run.add_argument(
        "--checkpoint-at-end",
        action="store_true",
        help="also write DIR/checkpoint.hdf5 at the last step, so that 'resume --t-end' can go on from there",
    )
    run.add_argument("--quiet", action="store_true", help="no progress bar or run log")
    run.add_argument("--no-progress", action="store_true", help="the run log without the progress bar (for a log file)")
    run.add_argument(
        "--overwrite",
        action="store_true",
        help="replace the run already in DIR: remove the files its run.json names (nothing else) first",
    )
    run.add_argument("--force", action="store_true", help="run even where the memory estimate exceeds what is free")
    resume = commands.add_parser("resume", help="continue a run from DIR/checkpoint.hdf5, bit for bit")
    resume.add_argument("out", metavar="DIR", help="the run directory")
    end = resume.add_mutually_exclusive_group()
    end.add_argument("--steps", type=int, help="run until step N (default: the run's own end)")
    end.add_argument("--t-end", type=float, help="run until simulated time T (default: the run's own end)")
    resume.add_argument("--serve", nargs="?", const=9876, type=int, metavar="PORT")
    resume.add_argument("--connect", metavar="URL")
    resume.add_argument("--framing", choices=("run", "first"), default="run")
    resume.add_argument("--quiet", action="store_true")
    resume.add_argument("--no-progress", action="store_true")
    resume.add_argument(
        "--checkpoint",
        metavar="NAME",
        help=f"resume from this checkpoint of DIR (default {CHECKPOINT}; {PREVIOUS_CHECKPOINT} is the one before it)",
    )
    resume.add_argument(
        "--force", action="store_true", help="resume even where the memory estimate exceeds what is free"
    )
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
        "--all",
        action="store_true",
        help="analyse every snapshot_NNNN.hdf5 and write DIR/analysis.csv, analysis.png and analysis.rrd",
    )
    analyse.add_argument(
        "--satellite-density",
        type=float,
        metavar="RHO",
        help="density of a satellite for the Roche radius [code units] (default: the remnant's mean density)",
    )
    analyse.add_argument(
        "--planet-density",
        type=float,
        metavar="RHO",
        help="the remnant's radius from its mass and this mean density [code units], as Canup (2004) does "
        "(default: its mass-weighted mean SPH density)",
    )
    analyse.add_argument(
        "--min-particles",
        type=int,
        default=10,
        metavar="N",
        help="fewest particles of a remnant; a seed binding fewer is skipped (default 10)",
    )
    analyse.add_argument(
        "--body-ranges",
        metavar="START:STOP,...",
        help="the particle IDs of each body (target first), half-open, for snapshots without BodyIDs (SWIFT's own)",
    )
    analyse.add_argument("--quiet", action="store_true", help="no progress lines")
    keys = commands.add_parser("keys", help="print the scene keys as a markdown table")
    keys.add_argument("--update", metavar="FILE", help="rewrite the table between the keys-table markers of FILE")
    commands.add_parser(
        "report", help="error against run time for every accuracy knob (see planetsim report --help)", add_help=False
    )
    from .campaign.commands import add_parsers

    add_parsers(commands)
    return parser


KEYS_START, KEYS_END = "<!-- keys-table:start -->", "<!-- keys-table:end -->"


def update_keys_table(path: Path) -> int:
    try:
        text = path.read_text()
    except (OSError, UnicodeDecodeError) as error:
        return fail(f"--update {path}: cannot be read ({getattr(error, 'strerror', None) or error})", 2)
    if KEYS_START not in text or KEYS_END not in text:
        return fail(f"{path}: no {KEYS_START} ... {KEYS_END} markers", 2)
    head, rest = text.split(KEYS_START, 1)
    _, tail = rest.split(KEYS_END, 1)
    files.write_text(path, f"{head}{KEYS_START}\n{keys_table()}\n{KEYS_END}{tail}")
    return 0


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


def _on_root(check) -> None:
    """Run a check of the output folder on rank 0 alone (the others may not see it alike)
    and raise its one-line error on every rank."""
    w = world()
    error = None
    if w.is_root:
        try:
            check()
        except (SceneError, StorageError) as caught:
            error = caught
    if w.size > 1:
        text = w.comm.bcast(None if error is None else str(error))
        if text is not None and error is None:
            error = SceneError(text)
    if error is not None:
        raise SceneError(str(error))


def _check_memory(scene, force: bool, recording: bool = True) -> None:
    """SceneError (one line, both figures) if the run's peak memory would pass what this
    node has free (sim.memory); --force skips it."""
    if not force:
        from . import memory

        memory.check(scene, ranks=world().size, ranks_on_node=world().ranks_on_node, recording=recording)


def run_command(args, argv: list[str]) -> int:
    overrides = list(args.set)
    if args.backend:
        overrides.append(f"run.backend={args.backend}")
    if args.device:
        overrides.append(f"run.device={args.device}")
    log = _run_log(args.quiet)
    try:
        _check_counts(args)
        checkpointing = replace(Checkpointing.parse(args.checkpoint_every), at_end=args.checkpoint_at_end)
        out = Path(args.out)
        _check_out(out)
        _on_root(lambda: files.check_writable(out))  # before any set-up work
        scene = load_scene(args.scene, overrides)
        _on_root(lambda: rundir.check_new(out, args.overwrite))
        _check_live(args)
        _check_memory(scene, args.force, recording=not args.no_recording)
        simulation = Simulation(scene, log=log)
    except SceneError as error:
        return fail(str(error), 2)
    except SimulationError as error:  # the initial state has no usable time step
        return fail(str(error).splitlines()[0], 2)
    except (RuntimeError, ValueError) as error:  # backend or device not available, bad physics
        _local_failure(error)
        return fail(str(error).splitlines()[0], 2)

    # Only from here on is anything written, and a signal stops the run at the end of a step.
    global _run_folder
    with interrupts.deferred():
        try:
            if world().is_root:
                folder = _run_folder = rundir.RunFolder.create(out, scene, rundir.command_line(argv), args.overwrite)
            else:
                folder = rundir.RunFolder.inert(out)
        except SceneError as error:  # another run took the folder since the check
            _local_failure(error)
            return fail(str(error), 2)
        every = args.every or scene.run.record_every
        snapshot_every = scene.run.snapshot_every if args.snapshot_every is None else args.snapshot_every
        options = {
            "steps": args.steps,
            "t_end": args.t_end,
            "record_every": every,
            "snapshot_every": snapshot_every,
            "checkpointing": checkpointing,
        }
        return _execute(simulation, folder, args, None if args.no_recording else "recording.rrd", options)


def _execute(simulation, folder, args, recording_name, run_options: dict, resumed: bool = False) -> int:
    """Run with a recording, turning a failed run into one line and exit code 1, and an
    interrupted one into one line and 128 + the signal's number."""
    from viewer import Recording

    from .runner import RunInterrupted, run

    global _run_folder
    _run_folder = folder
    recording = None
    recording_path = None if recording_name is None else folder.path(recording_name)
    try:
        if world().is_root and (recording_path is not None or args.serve or args.connect):
            if recording_name is not None:
                folder.own(recording_name)
            units = simulation.units
            t_end = run_options["t_end"] if run_options["t_end"] is not None else simulation.scene.run.t_end
            recording = Recording(
                None if recording_path is None else files.partial_path(recording_path),
                serve_port=args.serve,
                connect_url=args.connect,
                recording_name=simulation.scene.scene.name,
                time_unit_s=units.time_s,
                duration=None if run_options["steps"] is not None else t_end,
                density_label="density [kg/m^3]",
                density_scale=units.density_si,
                framing=args.framing,
            )
            if recording.server_uri:
                print(
                    f"planetsim: live recording at {recording.server_uri}  (open with: rerun {recording.server_uri})",
                    file=sys.stderr,
                )
        try:
            summary = run(
                simulation,
                folder.directory,
                recording=recording,
                progress=not (args.quiet or args.no_progress),
                resumed=resumed,
                folder=folder,
                **run_options,
            )
        except StorageError:
            if recording is not None:
                recording.abandon()  # left under its temporary name: resume repairs it
            raise
        except BaseException:  # interrupted, or failed: what was recorded is whole once closed
            if recording is not None:
                recording.close()
                with contextlib.suppress(StorageError):
                    _publish_recording(recording_path)
            raise
        if recording is not None:
            recording.close()
            _publish_recording(recording_path)
    except RunInterrupted as stop:  # every rank stops at the same step
        if world().is_root:
            print(f"planetsim: {stop}", file=sys.stderr)
        return 128 + stop.signum
    except SimulationError as error:  # from the state every rank holds alike
        return fail(str(error).splitlines()[0], 1)
    except (RuntimeError, FloatingPointError, StorageError) as error:
        _local_failure(error)
        return fail(str(error).splitlines()[0], 1)
    finally:
        folder.release()
    if not args.quiet and world().is_root:
        print(
            f"planetsim: done: {summary.steps} steps to t = {summary.time:.6g} in {summary.wall_s:.1f} s; "
            f"wrote {folder.directory}",
            file=sys.stderr,
        )
    return 0


# what a resume may change: how the run steps, not what it simulates
RESUMABLE_SECTIONS = ("timestep.", "guards.", "run.")


def _resume_target(args, state: dict, manifest: dict) -> None:
    """SceneError unless the resume has somewhere to go past what its run has written: a
    target at or before it would drop steps already computed."""
    step, time_now, info = state["step"], state["time"], state["run"]
    reached_step, reached_time = max(step, manifest.get("step", 0)), max(time_now, manifest.get("time", 0.0))
    where = (
        f"the checkpoint is at step {step}, t = {time_now:.6g}"
        if reached_step == step
        else f"the run has reached step {reached_step}, t = {reached_time:.6g} (its checkpoint: step {step})"
    )
    if args.steps is not None and args.steps <= reached_step:
        raise SceneError(f"resume --steps {args.steps}: {where} already; ask for a later step")
    if args.t_end is not None and args.t_end <= reached_time * (1.0 + 1e-12):
        raise SceneError(f"resume --t-end {args.t_end:g}: {where} already; ask for a later time")
    if args.steps is None and args.t_end is None:
        end = f"step {info['steps']}" if info["steps"] is not None else f"t = {info['t_end']:g}"
        if manifest.get("status") == "complete" or (
            reached_step >= info["steps"]
            if info["steps"] is not None
            else reached_time >= info["t_end"] * (1.0 - 1e-12)
        ):
            raise SceneError(
                f"resume {args.out}: the run is complete, at its own end ({end}): {where}; give --steps or --t-end"
                " past it to go on"
            )


def _read_resumable(folder, name: str) -> dict:
    """The checkpoint ``name`` of the run folder; one line naming another checkpoint a
    resume could use where this one is missing or damaged."""
    from .checkpoint import read_checkpoint

    if not folder.owns(name):
        raise SceneError(f"resume --checkpoint {name}: not a checkpoint of the run in {folder.directory}")
    path = folder.path(name)
    other = PREVIOUS_CHECKPOINT if name == CHECKPOINT else CHECKPOINT

    def alternative() -> str:
        if not folder.path(other).exists():
            return ""
        try:
            info = read_checkpoint(folder.path(other))  # as the resume would read it, every array verified
        except SceneError:
            return ""
        return (
            f"; {other} (step {info['step']}, t = {info['time']:.6g}) is intact: "
            f"planetsim resume {folder.directory} --checkpoint {other}"
        )

    if not path.exists():
        raise SceneError(
            f"resume {folder.directory}: no {name}: the run wrote none (a run writes one on --checkpoint-every, on "
            f"SIGINT or SIGTERM, and when a step fails){alternative()}"
        )
    try:
        return read_checkpoint(path)
    except SceneError as error:
        raise SceneError(f"{error}{alternative()}") from None


def resume_command(args, argv: list[str]) -> int:
    from .scene import apply_overrides, parse_override, validate

    out = Path(args.out)
    log = _run_log(args.quiet)
    try:
        _check_counts(args, ("steps",))
        folder = rundir.RunFolder.open(out)
        _on_root(folder.check_not_in_use)  # rank 0 alone: the others would see its own lock later on
        state = _read_resumable(folder, args.checkpoint or CHECKPOINT)
        for text in args.set:
            key = parse_override(text)[0]
            if not key.startswith(RESUMABLE_SECTIONS) or key == "run.precision":
                raise SceneError(
                    f"resume --set {key}: only timestep.*, guards.* and run.* keys (not run.precision) can change"
                    " on resume; the particles and the physics come from the checkpoint"
                )
        scene = validate(apply_overrides(state["scene"], args.set), str(folder.path(args.checkpoint or CHECKPOINT)))
        _resume_target(args, state, folder.manifest)
        _on_root(lambda: files.check_writable(out))
        _check_live(args)
        _check_memory(scene, args.force)
        simulation = Simulation(scene, log=log, checkpoint=state)
    except SceneError as error:
        return fail(str(error), 2)
    except (RuntimeError, ValueError) as error:
        _local_failure(error)
        return fail(str(error).splitlines()[0], 2)
    with interrupts.deferred():  # from here on things are written
        return _resume(simulation, folder, args, argv, state, log)


def _resume(simulation, folder, args, argv, state: dict, log) -> int:
    """Take the folder for a new session and run it from the checkpoint's state."""
    global _run_folder
    out = folder.directory
    try:
        if world().is_root:
            folder.begin_session(rundir.command_line(argv))
            _run_folder = folder
            recover_recordings(folder, log)
        else:  # reads the manifest, writes nothing
            folder = rundir.RunFolder(out, folder.manifest, writes=False)
    except SceneError as error:  # another run is writing the folder
        _local_failure(error)
        return fail(str(error), 2)
    info = state["run"]
    steps = args.steps if args.steps is not None else (info["steps"] if args.t_end is None else None)
    options = dict(
        steps=steps,
        t_end=args.t_end if args.t_end is not None else info["t_end"],
        record_every=info["record_every"],
        snapshot_every=info["snapshot_every"],
        checkpointing=Checkpointing(
            info["checkpoint_steps"], info["checkpoint_minutes"], info.get("checkpoint_at_end", False)
        ),
    )
    return _execute(simulation, folder, args, folder.next_recording_name(), options, resumed=True)


def _publish_recording(path: Path | None) -> None:
    """Rename the closed recording onto its name; StorageError if Rerun could not finish
    the file (it reports a failed write only in its log)."""
    from viewer import recording_is_complete

    if path is None or not files.partial_path(path).exists():
        return
    if not recording_is_complete(files.partial_path(path)):
        raise StorageError(path, "the recording could not be written to its end (is the disk full?)")
    files.publish(files.partial_path(path), path)


def recover_recordings(folder, log) -> None:
    """A recording that an earlier session left cut short under its temporary name (it
    was killed, or its disk was full) is rewritten whole up to its last complete message
    under its own name."""
    from viewer import repair_recording

    for name in folder.manifest["files"]:
        path, partial = folder.path(name), files.partial_path(folder.path(name))
        if not (name.endswith(".rrd") and partial.exists()):
            continue
        repaired = path.with_name(f".{name}.repaired")
        if not repair_recording(partial, repaired):
            files.discard(repaired)
            log(f"{partial}: left as it is: Rerun could not read it")
            continue
        files.publish(repaired, path)
        files.discard(partial)
        log(f"{name}: the earlier session's recording, cut short, repaired up to its last complete message")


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
    print(
        f"{'agree' if ok else 'DISAGREE'}: worst {worst:.2e} at t = 0 (tolerance {tolerance:.0e}), "
        f"{worst_steps:.2e} after {args.steps} steps (tolerance {step_tolerance:.0e})"
    )
    return 0 if ok else 1


def analyse_command(args) -> int:
    from .analyse import (
        analyse_run,
        analyse_snapshot_file,
        format_table,
        parse_body_ranges,
        select_snapshots,
        time_table,
    )

    log = (lambda line: None) if args.quiet else (lambda line: print(f"planetsim: {line}", file=sys.stderr))
    try:
        for name in ("satellite_density", "planet_density"):
            value = getattr(args, name)
            if value is not None and not 0 < value < float("inf"):
                raise SceneError(f"--{name.replace('_', '-')} = {value}: must be finite and > 0")
        if args.min_particles < 1:
            raise SceneError(f"--min-particles = {args.min_particles}: must be >= 1")
        snapshots = select_snapshots(args.dir, args.snapshot, args.all)
        if args.all:  # it writes DIR/analysis.*: said before the work, not after it
            files.check_writable(Path(args.dir))
        options = dict(
            satellite_density=args.satellite_density,
            planet_density=args.planet_density,
            min_particles=args.min_particles,
            body_ranges=parse_body_ranges(args.body_ranges) if args.body_ranges else None,
        )
        if args.all:
            rows, analysis, units, plotted = analyse_run(args.dir, snapshots, log=log, **options)
        else:
            analysis, units, _ = analyse_snapshot_file(snapshots[0][1], **options)
    except (SceneError, StorageError) as error:
        return fail(str(error), 2)
    except (OSError, KeyError) as error:  # a file that opens as HDF5 but does not read as a snapshot
        return fail(f"{str(error).splitlines()[0] if str(error) else type(error).__name__}", 2)
    print(format_table(analysis, units, snapshots[-1][1].name))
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


_run_folder = None  # the run folder of the command, once known: where error.log goes


def main(argv: list[str] | None = None) -> int:
    """The command line; under MPI a failure of one rank aborts the job (sim.parallel).
    No traceback reaches the user: an unexpected error is one line, exit 1, and its
    traceback in DIR/error.log (or shown, with --debug)."""
    global _run_folder
    argv = list(sys.argv[1:] if argv is None else argv)
    debug = "--debug" in argv or os.environ.get("PLANETSIM_DEBUG", "") not in ("", "0")
    argv = [a for a in argv if a != "--debug"]
    # Rerun reports a failed file write in its log (and at most a RuntimeError from a flush);
    # the command checks the file itself and reports it in its own one line
    # (cli._publish_recording, runner.flush_recording)
    os.environ.setdefault("RUST_LOG", "warn,re_log_encoding=off,re_sdk::recording_stream=off")
    _run_folder = None
    with interrupts.handling():
        if os.environ.get(interrupts.STOP_WITH_PARENT):
            interrupts.stop_with_parent()
        try:
            code = abort_on_failure(lambda: _main(argv))
            sys.stdout.flush()  # a reader that went away shows here, not at exit
            return code
        except interrupts.Interrupted as stop:  # during set-up: nothing written
            if debug:
                raise
            return fail(str(stop), stop.exit_code)
        except BrokenPipeError:
            _silence_stdout()
            return 141
        except StorageError as error:
            return fail(str(error), 1)
        except KeyboardInterrupt:  # the handlers could not be installed (off the main thread)
            return fail("interrupted", 130)
        except Exception as error:
            if debug:
                raise
            return fail(f"{_internal_error(error, argv)}", 1)
        finally:
            if _run_folder is not None:
                _run_folder.release()


def _silence_stdout() -> None:
    """Point stdout at the null device, so that the interpreter's final flush does not
    fail on the closed pipe again."""
    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
    except (OSError, ValueError):
        pass


def _internal_error(error: Exception, argv: list[str]) -> str:
    """The one line for an unexpected exception; its traceback goes to DIR/error.log of the
    command's run folder, or to a file in the temporary directory."""
    import datetime
    import tempfile
    import traceback

    text = (
        f"planetsim {rundir.version()}, {datetime.datetime.now().isoformat(timespec='seconds')}\n"
        f"command: {' '.join(rundir.command_line(argv))}\n\n{traceback.format_exc()}"
    )
    where = None
    if _run_folder is not None and _run_folder.writes:
        try:
            _run_folder.own(rundir.ERROR_LOG)
            where = files.write_text(_run_folder.path(rundir.ERROR_LOG), text)
        except (StorageError, OSError):
            where = None
    if where is None:
        try:
            handle, name = tempfile.mkstemp(prefix="planetsim-error-", suffix=".log")
            with os.fdopen(handle, "w") as f:
                f.write(text)
            where = name
        except OSError:
            where = None
    reason = str(error).splitlines()[0] if str(error) else ""
    told = f"; the traceback is in {where}" if where else ""
    return f"internal error: {type(error).__name__}: {reason}{told} (run again with --debug to see it)"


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
        return resume_command(args, argv)
    if args.command == "analyse":
        return analyse_command(args)
    if args.command in ("sweep", "sweep-report"):
        from .campaign import commands

        return commands.sweep_command(args, argv) if args.command == "sweep" else commands.sweep_report_command(args)
    return run_command(args, argv)


if __name__ == "__main__":
    sys.exit(main())
