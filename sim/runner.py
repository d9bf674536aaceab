"""Running a simulation to its end while writing the outputs of a run directory:

recording.rrd         Rerun recording: particles every K-th step, conservation series
statistics.csv        one row per step (the initial state is step 0)
snapshot_NNNN.hdf5    at the end, and every snapshot_every steps
"""

from __future__ import annotations

import csv
import json
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from tqdm import tqdm

from .diagnostics import STATISTICS_COLUMNS
from .simulation import Simulation
from .snapshot import DATASETS, snapshot_path, write_snapshot

SNAPSHOT_ARRAYS = tuple(array for array, _ in DATASETS.values() if array != "id")


@dataclass
class RunSummary:
    steps: int
    time: float
    wall_s: float
    snapshots: list[Path]
    recording: Path | None
    statistics: Path


def write_state_snapshot(simulation: Simulation, directory: Path) -> Path:
    arrays = simulation.particles(*SNAPSHOT_ARRAYS)
    arrays["id"] = np.arange(simulation.n)
    return write_snapshot(
        snapshot_path(directory, simulation.step_count), arrays, time=simulation.time,
        units_cgs=simulation.units.cgs(), scene_text=json.dumps(simulation.scene.to_dict()),
    )  # fmt: skip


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
) -> RunSummary:
    """Step until ``steps`` steps are done, or else until ``t_end`` (the last step is
    shortened to land on it), writing the run directory.  ``recording`` is a
    viewer.Recording (or None for no recording)."""
    out_dir = Path(out_dir)
    scene_run = simulation.scene.run
    t_end = scene_run.t_end if t_end is None else t_end
    max_steps = steps if steps is not None else scene_run.max_steps
    snapshots: list[Path] = []
    statistics_path = out_dir / "statistics.csv"
    started = time.perf_counter()
    with open(statistics_path, "w", newline="") as stats_file:
        writer = csv.writer(stats_file)
        writer.writerow(STATISTICS_COLUMNS)

        def record(dt: float, wall: float) -> None:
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
            stats_file.flush()
            if recording is not None:
                step = simulation.step_count
                recording.log_statistics(step, simulation.time, {**values, "dt": dt})
                if step % record_every == 0 or done():
                    p = simulation.particles("position", "density")
                    recording.log_particles(step, simulation.time, p["position"], p["density"])

        def done() -> bool:
            if steps is not None:
                return simulation.step_count >= steps
            return simulation.time >= t_end * (1.0 - 1e-12) or simulation.step_count >= max_steps

        record(0.0, 0.0)
        bar = tqdm(
            total=steps if steps is not None else t_end, disable=not progress, file=sys.stderr, unit="step" if steps is not None else "t",
            bar_format="{l_bar}{bar}| {n:.4g}/{total:.4g} [{elapsed}<{remaining}{postfix}]", mininterval=0.5,
        )  # fmt: skip
        with bar:
            while not done():
                dt = simulation.dt if steps is not None else min(simulation.dt, t_end - simulation.time)
                report = simulation.step(dt)
                record(dt, report.wall_s)
                if snapshot_every and simulation.step_count % snapshot_every == 0 and not done():
                    snapshots.append(write_state_snapshot(simulation, out_dir))
                elapsed = time.perf_counter() - started
                bar.set_postfix_str(
                    f"step {simulation.step_count}, t = {simulation.time:.4g}, dt = {dt:.3g}, {simulation.step_count / elapsed:.3g} steps/s"
                )
                bar.update(1 if steps is not None else dt)
    snapshots.append(write_state_snapshot(simulation, out_dir))
    if recording is not None:
        recording.flush()
    if steps is None and simulation.time < t_end * (1.0 - 1e-12):
        print(
            f"planetsim: stopped at run.max_steps = {max_steps} before t_end = {t_end:g} (t = {simulation.time:.6g})",
            file=sys.stderr,
        )
    return RunSummary(
        simulation.step_count,
        simulation.time,
        time.perf_counter() - started,
        snapshots,
        getattr(recording, "path", None),
        statistics_path,
    )
