"""Running a simulation to its end while writing the outputs of a run directory:

run.json              the manifest: every file below, entered before it is written (sim.rundir)
recording.rrd         Rerun recording: particles every K-th step, conservation series
statistics.csv        one row per step (the initial state is step 0)
timesteps.txt         SWIFT-style per-step log: step, time, dt, updates, wall-clock ms
snapshot_NNNN.hdf5    at the end, and with snapshot_every = K at step 0 and every K-th step (SWIFT's format)
checkpoint.hdf5       on request, on SIGINT or SIGTERM, and before a failed step
                      (checkpoint_previous.hdf5: the one it replaced)

The streamed files grow under ``.NAME.partial`` and take their names when the session
ends (sim.files); the others are written whole and renamed.
"""

from __future__ import annotations

import csv
import json
import os
import sys
import time
from contextlib import suppress
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from tqdm import tqdm

from . import interrupts
from .checkpoint import CHECKPOINT, PREVIOUS_CHECKPOINT, write_checkpoint
from .diagnostics import STATISTICS_COLUMNS
from .eos.materials import material_name
from .files import StorageError, atomic_path, discard, final_path, partial_path, publish, write_text
from .parallel import world
from .rundir import RunFolder, command_line
from .simulation import Simulation, StepFailed
from .snapshot import FIELDS, snapshot_path, write_snapshot

FLOOR_EVENTS = {
    "density": "the density floor acted",
    "internal_energy": "the internal-energy floor acted",
    "below_table": "the equation of state clamped a state to its table's lower edge",
    "above_table": "the equation of state clamped a state to its table's upper edge",
    "pressure": "the Tillotson pressure floor acted",
    "sound_speed": "a sound-speed floor acted",
}
SNAPSHOT_ARRAYS = tuple(field.array for field in FIELDS.values() if field.array != "id")
TIMESTEPS = "timesteps.txt"


@dataclass
class RunSummary:
    steps: int
    time: float
    wall_s: float
    snapshots: list[Path]
    recording: Path | None
    statistics: Path


def write_state_snapshot(simulation: Simulation, directory: Path) -> Path:
    """The snapshot of the state now; under MPI every rank calls it (the particles are
    gathered from their owners onto rank 0) and rank 0 writes it."""
    arrays = simulation.gathered_particles(*SNAPSHOT_ARRAYS)
    if arrays is None:
        return snapshot_path(directory, simulation.step_count)
    arrays["id"] = np.arange(simulation.n)
    return write_snapshot(
        snapshot_path(directory, simulation.step_count),
        arrays,
        time=simulation.time,
        units=simulation.units,
        scene_text=json.dumps(simulation.scene.to_dict()),
        periodic_box=simulation.periodic_box,
        open_box=simulation.scene.run.snapshot_box,
    )


def timesteps_header(simulation: Simulation) -> str:
    """The commented header of timesteps.txt: what the run is, the columns and their units."""
    units = simulation.units
    return (
        f"# planetsim per-step log (after SWIFT's timesteps file): {simulation.scene.scene.name}, "
        f"{simulation.n} particles, backend {simulation.scene.run.backend}\n"
        f"# Time and Time-step in code time units (1 = {units.time_s:.6g} s); Updates: particles updated "
        "(all of them in a global step; with individual time steps the active particles summed over the "
        "step's sub-steps); Wall-clock time: the step's computation\n"
        f"# {'Step':>6} {'Time':>24} {'Time-step':>24} {'Updates':>12} {'Wall-clock time':>16} [ms]\n"
    )


def timesteps_line(step: int, time_now: float, dt: float, updates: int, wall_s: float) -> str:
    return f"  {step:6d} {time_now!r:>24} {dt!r:>24} {updates:12d} {wall_s * 1e3:16.3f}\n"


@dataclass(frozen=True)
class Checkpointing:
    """When to write a checkpoint: every ``steps`` steps and/or every ``minutes`` of wall
    time, and at the run's last step with ``at_end`` (so that a resume can go on past it)."""

    steps: int = 0
    minutes: float = 0.0
    at_end: bool = False

    @classmethod
    def parse(cls, text: str | None) -> Checkpointing:
        """'N' (steps) or 'Nm' (wall minutes)."""
        if not text:
            return cls()
        try:
            if text.endswith("m"):
                minutes = float(text[:-1])
                if minutes > 0:
                    return cls(minutes=minutes)
            elif int(text) > 0:
                return cls(steps=int(text))
        except ValueError:
            pass
        from .vocabulary import SceneError

        raise SceneError(f"--checkpoint-every = {text}: must be a positive step count N or wall minutes Nm")


class OtherRanksRecording:
    """What an MPI rank other than 0 logs to: nothing, but it gathers the same particles as
    rank 0's recording does (the gathers of a domain decomposition take every rank)."""

    path = None

    def log_particles(self, *args, **kwargs) -> None:
        pass

    log_statistics = log_materials = log_particles

    def flush(self) -> None:
        pass


def log_frame(recording, simulation: Simulation, step: int) -> None:
    """The particles to the recording: positions, density, masses and, with hydrodynamics,
    the smoothing lengths (the points' sizes and the cross-sections' thickness)."""
    names = ("position", "density", "mass") + (("smoothing_length",) if simulation.hydro else ())
    p = simulation.gathered_particles(*names)
    if p is None:  # another MPI rank than 0: it took part in the gather
        return
    recording.log_particles(
        step, simulation.time, p["position"], p["density"], mass=p["mass"], smoothing_length=p.get("smoothing_length")
    )


class Streams:
    """statistics.csv and timesteps.txt, appended step by step under their temporary names
    and published (renamed onto their own names) when the run session ends, however it
    ends; a run killed before that leaves them as ``.NAME.partial``, which a resume takes
    up, cut back to its checkpoint's step."""

    NAMES = ("statistics.csv", TIMESTEPS)

    def __init__(self, folder: RunFolder, simulation: Simulation, resumed: bool):
        self.folder = folder
        self.final = {name: folder.path(name) for name in self.NAMES}
        self.partial = {name: partial_path(path) for name, path in self.final.items()}
        self.handles = {}
        if not folder.writes:
            self.handles = {name: open(os.devnull, "w", newline="") for name in self.NAMES}  # noqa: SIM115
            return
        folder.own(*self.NAMES)
        for name in self.NAMES:
            final, partial = self.final[name], self.partial[name]
            if resumed and final.exists() and not partial.exists():
                os.replace(final, partial)  # a finished session's file: the resume appends to it
            else:
                discard(final)  # older than the partial one, or (a new run) not there
            if resumed and partial.exists():
                (truncate_statistics if name == "statistics.csv" else truncate_timesteps)(
                    partial, simulation.step_count
                )
            elif not resumed:
                discard(partial)
            self.handles[name] = open(partial, "a", newline="")  # noqa: SIM115 - closed by publish()
        if self.handles["statistics.csv"].tell() == 0:
            csv.writer(self.handles["statistics.csv"]).writerow(STATISTICS_COLUMNS)
        if self.handles[TIMESTEPS].tell() == 0:
            self.handles[TIMESTEPS].write(timesteps_header(simulation))

    @property
    def statistics(self):
        return self.handles["statistics.csv"]

    @property
    def timesteps(self):
        return self.handles[TIMESTEPS]

    def flush(self) -> None:
        for name, handle in self.handles.items():
            try:
                handle.flush()
            except OSError as error:
                raise StorageError(self.partial[name], error) from None

    def close(self) -> None:
        """Close both files, leaving them under their temporary names."""
        for handle in self.handles.values():
            with suppress(OSError):
                handle.close()

    def publish(self) -> None:
        """Close both files and rename them onto their own names (best effort after an
        earlier storage fault: the first error is the one reported)."""
        first = None
        for name, handle in self.handles.items():
            try:
                handle.close()
                if self.folder.writes:
                    publish(self.partial[name], self.final[name])
            except (OSError, StorageError) as error:
                first = first or (error if isinstance(error, StorageError) else StorageError(self.partial[name], error))
        if first is not None:
            raise first


@dataclass
class RunInterrupted(Exception):
    """A signal stopped the run at the end of a step; its checkpoint is written."""

    signum: int
    step: int
    time: float
    checkpoint: Path

    def __str__(self) -> str:
        return f"interrupted at step {self.step}, t = {self.time:.6g}; continue with: planetsim resume {self.checkpoint.parent}"


def run(
    simulation: Simulation,
    out_dir: Path,
    *,
    steps: int | None = None,
    t_end: float | None = None,
    record_every: int = 1,
    snapshot_every: int = 0,
    recording=None,
    progress: bool = True,
    checkpointing: Checkpointing = Checkpointing(),
    resumed: bool = False,
    folder: RunFolder | None = None,
) -> RunSummary:
    """Step until step ``steps`` is reached, or else until ``t_end`` (the last step is
    shortened to land on it), writing the run folder (``folder``; by default a new run
    folder claimed at ``out_dir``).  ``recording`` is a viewer.Recording (or None).  A
    resumed run appends to statistics.csv.  Under MPI every rank steps and rank 0 alone
    writes.  A SIGINT or SIGTERM (sim.interrupts) stops the run at the end of its step
    with a checkpoint: RunInterrupted.  A storage fault is a StorageError."""
    out_dir = Path(out_dir)
    mpi = world()
    writes = mpi.is_root
    claimed_here = folder is None
    if folder is None:
        folder = (
            RunFolder.create(out_dir, simulation.scene, command_line(), False) if writes else RunFolder.inert(out_dir)
        )
    if mpi.size > 1 and mpi.comm.bcast(recording is not None) and recording is None:
        recording = OtherRanksRecording()
    scene_run = simulation.scene.run
    t_end = scene_run.t_end if t_end is None else t_end
    max_steps = steps if steps is not None else scene_run.max_steps
    snapshots: list[Path] = []
    started = time.perf_counter()
    run_info = {
        "steps": steps,
        "t_end": t_end,
        "record_every": record_every,
        "snapshot_every": snapshot_every,
        "checkpoint_steps": checkpointing.steps,
        "checkpoint_minutes": checkpointing.minutes,
        "checkpoint_at_end": checkpointing.at_end,
    }
    last_checkpoint = time.perf_counter()
    checkpoint_step = None
    folder.own(CHECKPOINT, PREVIOUS_CHECKPOINT)

    def checkpoint() -> Path:
        nonlocal last_checkpoint, checkpoint_step
        streams.flush()
        flush_recording(recording)  # a killed run keeps every step logged so far
        state = simulation.checkpoint_state()  # every rank takes part; rank 0 holds the arrays
        if writes:
            write_checkpoint(out_dir / CHECKPOINT, state, run_info)
            folder.record_state(simulation.step_count, simulation.time)
        last_checkpoint = time.perf_counter()
        checkpoint_step = simulation.step_count
        return out_dir / CHECKPOINT

    def snapshot() -> None:
        folder.own(snapshot_path(out_dir, simulation.step_count).name)
        snapshots.append(write_state_snapshot(simulation, out_dir))
        folder.record_state(simulation.step_count, simulation.time)

    streams = Streams(folder, simulation, resumed)
    status = "failed"
    try:
        writer = csv.writer(streams.statistics)

        def record(dt: float, wall: float, updates: int) -> None:
            values = simulation.diagnostics()
            writer.writerow(
                [
                    simulation.step_count,
                    repr(simulation.time),
                    repr(dt),
                    *(repr(values[c]) for c in STATISTICS_COLUMNS[3:-1]),
                    repr(wall),
                ]
            )
            streams.timesteps.write(timesteps_line(simulation.step_count, simulation.time, dt, updates, wall))
            streams.flush()
            if recording is not None:
                step = simulation.step_count
                recording.log_statistics(step, simulation.time, {**values, "dt": dt})
                if step % record_every == 0 or done() or (resumed and step == first_step):
                    log_frame(recording, simulation, step)

        def done() -> bool:
            if steps is not None:
                return simulation.step_count >= steps
            return simulation.time >= t_end * (1.0 - 1e-12) or simulation.step_count >= max_steps

        first_step = simulation.step_count
        if recording is not None:  # the material view: each particle's material, once (it does not change)
            p = simulation.gathered_particles("material_id")
            if p is not None:
                ids = p["material_id"]
                recording.log_materials(ids, {int(i): material_name(i) for i in np.unique(ids)})
        if resumed:
            if recording is not None:  # the first frame of the new recording: where it resumed
                log_frame(recording, simulation, first_step)
        else:
            record(0.0, 0.0, simulation.n)
            if snapshot_every and not done():  # the initial state too (a run of no steps writes it at its end)
                snapshot()
        total = steps if steps is not None else t_end
        bar = tqdm(
            total=total,
            initial=simulation.step_count if steps is not None else simulation.time,
            disable=not (progress and writes),
            file=sys.stderr,
            unit="step" if steps is not None else "t",
            mininterval=0.5,
            bar_format="{l_bar}{bar}| {n:.4g}/{total:.4g} [{elapsed}<{remaining}{postfix}]",
        )
        with bar, interrupts.deferred():
            while not done():
                dt = simulation.dt if steps is not None else min(simulation.dt, t_end - simulation.time)
                try:
                    report = simulation.step(dt)
                except StepFailed as error:
                    checkpoint()  # of the state before the failed step
                    raise StepFailed(
                        f"{error}; checkpoint of step {simulation.step_count} written to {out_dir / CHECKPOINT}"
                    ) from None
                record(dt, report.wall_s, report.updates)
                if snapshot_every and simulation.step_count % snapshot_every == 0 and not done():
                    snapshot()
                if (checkpointing.steps and simulation.step_count % checkpointing.steps == 0) or (
                    checkpointing.minutes and time.perf_counter() - last_checkpoint >= 60.0 * checkpointing.minutes
                ):
                    checkpoint()
                signum = interrupts.requested(mpi.comm if mpi.size > 1 else None)
                if signum is not None and not done():
                    bar.close()
                    path = checkpoint() if checkpoint_step != simulation.step_count else out_dir / CHECKPOINT
                    status = "interrupted"
                    raise RunInterrupted(signum, simulation.step_count, simulation.time, path)
                elapsed = time.perf_counter() - started
                bar.set_postfix_str(
                    f"step {simulation.step_count}, t = {simulation.time:.4g}, dt = {dt:.3g}, {(simulation.step_count - first_step) / elapsed:.3g} steps/s"
                )
                bar.update(1 if steps is not None else dt)
            flush_recording(recording)
            if checkpointing.at_end and checkpoint_step != simulation.step_count:
                checkpoint()
            snapshot()
        status = "complete"
    except StorageError as error:
        status = "stopped: storage"
        raise StorageError(error.path, f"{error.reason}{resume_advice(folder)}") from None
    finally:
        if status == "stopped: storage":  # what was being written may be cut short: resume takes it up
            with suppress(StorageError):
                streams.close()
                folder.record_state(simulation.step_count, simulation.time, "failed")
        else:
            try:
                streams.publish()
            finally:
                folder.record_state(simulation.step_count, simulation.time, status)
        if claimed_here:
            folder.release()
    if writes:
        report_end(simulation, steps, t_end, max_steps)
    return RunSummary(
        simulation.step_count,
        simulation.time,
        time.perf_counter() - started,
        snapshots,
        getattr(recording, "path", None),
        folder.path("statistics.csv"),
    )


def flush_recording(recording) -> None:
    """Flush the recording (None: nothing); Rerun's failure to write its file, which it
    raises as RuntimeError, is a StorageError naming the file."""
    if recording is None:
        return
    try:
        recording.flush()
    except RuntimeError as error:
        path = final_path(recording.path) if getattr(recording, "path", None) else "the recording"
        reason = str(error).splitlines()[0] if str(error) else type(error).__name__
        raise StorageError(path, f"Rerun could not write it ({reason}; is the disk full?)") from None


def resume_advice(folder: RunFolder) -> str:
    """What the one line of a storage fault adds: the checkpoint a resume would take."""
    path = folder.path(CHECKPOINT)
    if not path.exists():
        return "; no checkpoint was written yet (--checkpoint-every N writes them)"
    try:
        from .checkpoint import peek_checkpoint

        info = peek_checkpoint(path)
    except Exception:  # noqa: BLE001 - the advice must not hide the fault itself
        return ""
    return f"; the last checkpoint (step {info['step']}) is intact: planetsim resume {folder.directory} once the folder can be written again"


def report_end(simulation: Simulation, steps: int | None, t_end: float, max_steps: int) -> None:
    """What the log says when a run ends: a stop before t_end, and the floors that acted."""
    if steps is None and simulation.time < t_end * (1.0 - 1e-12):
        print(
            f"planetsim: stopped at run.max_steps = {max_steps} before t_end = {t_end:g} (t = {simulation.time:.6g})",
            file=sys.stderr,
        )
    for name, count in simulation.floor_counts.items():
        print(f"planetsim: {FLOOR_EVENTS[name]} {count} times (particles x steps)", file=sys.stderr)


def truncate_statistics(path: Path, last_step: int) -> None:
    """Drop the rows after last_step (written by a run that was killed after its checkpoint)."""
    with open(path, newline="") as f:
        rows = list(csv.reader(f))
    kept = [rows[0]] + [
        row for row in rows[1:] if len(row) == len(rows[0]) and row[0].isdigit() and int(row[0]) <= last_step
    ]
    with atomic_path(path) as temporary, open(temporary, "w", newline="") as f:
        csv.writer(f).writerows(kept)


def truncate_timesteps(path: Path, last_step: int) -> None:
    """Drop the lines of timesteps.txt after last_step, as truncate_statistics does (and a
    line cut short by a kill)."""

    def keep(line: str) -> bool:
        if line.startswith("#"):
            return True
        fields = line.split()
        return line.endswith("\n") and len(fields) == 5 and fields[0].isdigit() and int(fields[0]) <= last_step

    kept = [line for line in path.read_text().splitlines(keepends=True) if keep(line)]
    write_text(path, "".join(kept))
