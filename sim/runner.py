"""Running a simulation to its end while writing the outputs of a run directory:

recording.rrd         Rerun recording: particles every K-th step, conservation series
statistics.csv        one row per step (the initial state is step 0)
timesteps.txt         SWIFT-style per-step log: step, time, dt, updates, wall-clock ms
snapshot_NNNN.hdf5    at the end, and every snapshot_every steps (SWIFT's format)
"""

from __future__ import annotations

import csv
import json
import os
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from tqdm import tqdm

from .checkpoint import CHECKPOINT, write_checkpoint
from .diagnostics import STATISTICS_COLUMNS
from .eos.materials import material_name
from .parallel import world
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
        snapshot_path(directory, simulation.step_count), arrays, time=simulation.time, units=simulation.units,
        scene_text=json.dumps(simulation.scene.to_dict()), periodic_box=simulation.periodic_box,
    )  # fmt: skip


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
    """When to write a checkpoint: every ``steps`` steps and/or every ``minutes`` of wall time."""

    steps: int = 0
    minutes: float = 0.0

    @classmethod
    def parse(cls, text: str | None) -> "Checkpointing":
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
        from .scene import SceneError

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
) -> RunSummary:
    """Step until step ``steps`` is reached, or else until ``t_end`` (the last step is
    shortened to land on it), writing the run directory.  ``recording`` is a
    viewer.Recording (or None).  A resumed run appends to statistics.csv.  Under MPI every
    rank steps and rank 0 alone writes (the others write their lines to the null device)."""
    out_dir = Path(out_dir)
    mpi = world()
    writes = mpi.is_root
    if mpi.size > 1 and mpi.comm.bcast(recording is not None) and recording is None:
        recording = OtherRanksRecording()
    scene_run = simulation.scene.run
    t_end = scene_run.t_end if t_end is None else t_end
    max_steps = steps if steps is not None else scene_run.max_steps
    snapshots: list[Path] = []
    statistics_path = out_dir / "statistics.csv"
    timesteps_path = out_dir / TIMESTEPS
    started = time.perf_counter()
    run_info = {"steps": steps, "t_end": t_end, "record_every": record_every, "snapshot_every": snapshot_every,
                "checkpoint_steps": checkpointing.steps, "checkpoint_minutes": checkpointing.minutes}  # fmt: skip
    last_checkpoint = time.perf_counter()

    def checkpoint() -> None:
        nonlocal last_checkpoint
        stats_file.flush()
        steps_file.flush()
        if recording is not None:
            recording.flush()  # a killed run keeps every step logged so far
        state = simulation.checkpoint_state()  # every rank takes part; rank 0 holds the arrays
        if writes:
            write_checkpoint(out_dir / CHECKPOINT, state, run_info)
        last_checkpoint = time.perf_counter()

    if resumed and timesteps_path.exists() and writes:
        truncate_timesteps(timesteps_path, simulation.step_count)
    appending = resumed and timesteps_path.exists()
    with (
        open(statistics_path if writes else os.devnull, "a" if resumed else "w", newline="") as stats_file,
        open(timesteps_path if writes else os.devnull, "a" if appending else "w") as steps_file,
    ):
        writer = csv.writer(stats_file)
        if not resumed:
            writer.writerow(STATISTICS_COLUMNS)
        if steps_file.tell() == 0:
            steps_file.write(timesteps_header(simulation))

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
            steps_file.write(timesteps_line(simulation.step_count, simulation.time, dt, updates, wall))
            stats_file.flush()
            steps_file.flush()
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
        total = steps if steps is not None else t_end
        bar = tqdm(
            total=total, initial=simulation.step_count if steps is not None else simulation.time,
            disable=not (progress and writes),
            file=sys.stderr, unit="step" if steps is not None else "t", mininterval=0.5,
            bar_format="{l_bar}{bar}| {n:.4g}/{total:.4g} [{elapsed}<{remaining}{postfix}]",
        )  # fmt: skip
        with bar:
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
                    snapshots.append(write_state_snapshot(simulation, out_dir))
                if (checkpointing.steps and simulation.step_count % checkpointing.steps == 0) or (
                    checkpointing.minutes and time.perf_counter() - last_checkpoint >= 60.0 * checkpointing.minutes
                ):
                    checkpoint()
                elapsed = time.perf_counter() - started
                bar.set_postfix_str(
                    f"step {simulation.step_count}, t = {simulation.time:.4g}, dt = {dt:.3g}, {(simulation.step_count - first_step) / elapsed:.3g} steps/s"
                )
                bar.update(1 if steps is not None else dt)
    if recording is not None:
        recording.flush()
    snapshots.append(write_state_snapshot(simulation, out_dir))
    if writes:
        report_end(simulation, steps, t_end, max_steps)
    return RunSummary(
        simulation.step_count,
        simulation.time,
        time.perf_counter() - started,
        snapshots,
        getattr(recording, "path", None),
        statistics_path,
    )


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
    kept = [rows[0]] + [row for row in rows[1:] if row and int(row[0]) <= last_step]
    temporary = path.with_name(f".{path.name}.partial")
    with open(temporary, "w", newline="") as f:
        csv.writer(f).writerows(kept)
    temporary.replace(path)


def truncate_timesteps(path: Path, last_step: int) -> None:
    """Drop the lines of timesteps.txt after last_step, as truncate_statistics does (and a
    line cut short by a kill)."""

    def keep(line: str) -> bool:
        if line.startswith("#"):
            return True
        fields = line.split()
        return line.endswith("\n") and len(fields) == 5 and fields[0].isdigit() and int(fields[0]) <= last_step

    kept = [line for line in path.read_text().splitlines(keepends=True) if keep(line)]
    temporary = path.with_name(f".{path.name}.partial")
    temporary.write_text("".join(kept))
    temporary.replace(path)


def next_recording_path(out_dir: Path) -> Path:
    k = 1
    while (out_dir / f"recording_{k}.rrd").exists():
        k += 1
    return out_dir / f"recording_{k}.rrd"
