"""What a worker does for a sweep: prepare a pair of bodies, and run (or resume) one point
and analyse it into its row.  Plain functions of a job dictionary, with no Dask in them:
the engine submits them, and a test or a script may call them directly.

Every simulation is a ``planetsim`` command in a child process (``mpiexec -n P`` in front
where the sweep asks for ranks), with its output in ``DIR/logs/<point>.log``.  The child
watches its parent (sim.interrupts.stop_with_parent): a worker that is lost takes its run
down with it at the end of a step, with a checkpoint, and the point's next task resumes
from there.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

from .. import files
from ..scene import apply_overrides, read_toml, validate
from .sweepfile import Stop, canonical

ORBIT_KEYS = ("speed", "speed_m_s", "impact_parameter", "impact_angle_deg", "time_to_contact", "separation")
SETTLING_RUN_KEYS = ("backend", "precision", "device")  # the run keys that change a settled body
LOCK_POLL_S = 2.0


class PointInterrupted(Exception):
    """The point's command was stopped by a signal (the sweep is being stopped)."""


def point_scene(job: dict):
    return validate(apply_overrides(read_toml(job["scene_path"]), job["overrides"]), job["scene_path"])


def body_key(scene) -> str | None:
    """What decides a scene's pair of bodies (everything but the orbit and how the run
    runs), hashed; None for scenes that are not two bodies built by type "planets"."""
    values = scene.to_dict()
    ic = values["initial_conditions"]
    if ic["type"] != "planets":
        return None
    recipe = {
        **{section: values[section] for section in ("units", "hydro", "gravity", "timestep", "eos", "external")},
        "initial_conditions": {k: v for k, v in ic.items() if k not in ORBIT_KEYS},
        "run": {k: values["run"][k] for k in SETTLING_RUN_KEYS},
        "seed": values["scene"]["seed"],
    }
    return hashlib.sha256(canonical(recipe).encode()).hexdigest()[:16]


def toml_value(value) -> str:
    """A value written as TOML, for ``--set KEY=VALUE``."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        return (
            "nan"
            if math.isnan(value)
            else ("inf" if value == math.inf else "-inf" if value == -math.inf else repr(value))
        )
    if isinstance(value, int):
        return str(value)
    if isinstance(value, str):
        return json.dumps(value)  # a JSON string is a TOML basic string
    if isinstance(value, list):
        return "[" + ", ".join(toml_value(v) for v in value) + "]"
    if isinstance(value, dict):
        return "{ " + ", ".join(f"{json.dumps(str(k))} = {toml_value(v)}" for k, v in value.items()) + " }"
    raise TypeError(f"cannot write {value!r} as TOML")


def set_options(overrides: dict) -> list[str]:
    return [option for key, value in overrides.items() for option in ("--set", f"{key}={toml_value(value)}")]


def _mpiexec() -> str:
    beside = Path(sys.executable).parent / "mpiexec"
    return str(beside) if beside.exists() else (shutil.which("mpiexec") or "mpiexec")


def _command(job: dict, *arguments: str) -> list[str]:
    command = [sys.executable, "-m", "sim", *arguments]
    ranks = job["settings"]["ranks"]
    return [_mpiexec(), "-n", str(ranks), *command] if ranks > 1 else command


def _execute(command: list[str], log_path: Path) -> int:
    """Run a command with its output appended to the point's log; its exit code."""
    from ..interrupts import STOP_WITH_PARENT

    environment = {**os.environ, STOP_WITH_PARENT: "1", "PYTHONUNBUFFERED": "1"}
    with open(log_path, "a") as log:
        log.write(f"\n$ {' '.join(command)}\n")
        log.flush()
        return subprocess.run(command, stdout=log, stderr=subprocess.STDOUT, env=environment, check=False).returncode


def error_line(log_path: Path) -> str:
    """The last one-line error a command wrote to the log."""
    try:
        lines = log_path.read_text(errors="replace").splitlines()
    except OSError:
        return f"failed (no log at {log_path})"
    for line in reversed(lines):
        if line.startswith("planetsim: error: "):
            return line[len("planetsim: error: ") :]
    return f"failed; see {log_path}"


# --- the bodies ----------------------------------------------------------------------------


def prepare_bodies(job: dict) -> dict:
    """Build and settle one pair of bodies (the settling cache then holds them for every
    run of the pair): {"bodies": {role: {mass, radius, particles}}} or {"error": line}.
    Kept in DIR/bodies/<key>.json, so that a second invocation does not build them again."""
    directory = Path(job["directory"])
    path = directory / "bodies" / f"{job['body_key']}.json"
    if path.exists():
        try:
            return {"bodies": json.loads(path.read_text())}
        except ValueError:
            files.discard(path)
    path.parent.mkdir(exist_ok=True)
    log = directory / "logs" / f"bodies-{job['body_key']}.log"
    command = [
        sys.executable,
        "-m",
        "sim.campaign.bodies",
        job["scene_path"],
        *set_options(job["overrides"]),
        "--json",
        str(path),
    ]
    code = _execute(command, log)
    if code in (130, 143):
        raise PointInterrupted(f"preparing the bodies was stopped (exit {code})")
    if code != 0 or not path.exists():
        return {"error": f"preparing the bodies: {error_line(log)}"}
    return {"bodies": json.loads(path.read_text())}


# --- one point -----------------------------------------------------------------------------


def _manifest(folder: Path) -> dict | None:
    try:
        return json.loads((folder / "run.json").read_text())
    except (OSError, ValueError):
        return None


def _wait_until_free(folder: Path, log_path: Path) -> None:
    """Wait while another process writes the run folder (the run of a lost worker, finishing
    its step and its checkpoint)."""
    from ..rundir import _lock_holder

    told = False
    while folder.is_dir() and (holder := _lock_holder(folder)):
        if not told:
            with open(log_path, "a") as log:
                log.write(f"waiting: {folder} is being written by {holder}\n")
            told = True
        time.sleep(LOCK_POLL_S)


def _reach(job: dict, folder: Path, t: float, log_path: Path) -> str | None:
    """Run or resume the point's run folder until simulated time t; None when it got
    there, else the run's one-line error."""
    _wait_until_free(folder, log_path)
    manifest = _manifest(folder)
    settings, stop = job["settings"], Stop(**job["stop"])
    if manifest is not None:
        if manifest.get("status") == "complete" and manifest.get("time", 0.0) >= t * (1.0 - 1e-9):
            return None
        if manifest.get("status") == "failed" and not job.get("retry"):
            return error_line(log_path)
    resumable = manifest is not None and manifest.get("status") != "failed" and (folder / "checkpoint.hdf5").exists()
    if resumable:
        command = _command(job, "resume", str(folder), "--no-progress", "--t-end", repr(t))
    else:
        overrides = dict(job["overrides"])
        overrides.setdefault("run.threads", settings["threads"])
        command = _command(
            job,
            "run",
            job["scene_path"],
            "--out",
            str(folder),
            "--no-progress",
            "--t-end",
            repr(t),
            "--checkpoint-every",
            settings["checkpoint_every"],
            *set_options(overrides),
            *([] if settings["recording"] else ["--no-recording"]),
            *(["--checkpoint-at-end"] if stop.converging else []),
            *(["--overwrite"] if manifest is not None else []),
        )
    code = _execute(command, log_path)
    if code == 0:
        return None
    if code in (130, 143):
        raise PointInterrupted(f"{folder.name}: stopped by a signal (exit {code})")
    return error_line(log_path)


def _snapshot_at(folder: Path, t: float) -> Path | None:
    """The run folder's snapshot written at simulated time t (a run's last step lands on it)."""
    import h5py

    from ..rundir import RunFolder

    best, distance = None, math.inf
    for _, path in RunFolder.open(folder, "analyse").snapshots():
        with h5py.File(path, "r") as f:
            gap = abs(float(f["Header"].attrs["Time"][0]) - t)
        if gap < distance:
            best, distance = path, gap
    return best if distance <= 1e-9 * max(1.0, abs(t)) else None


def run_point(job: dict, prepared: dict | None = None) -> dict:
    """Run one point to its end (or until its largest remnant settles), resuming whatever
    an earlier task left, analyse it, and write its row to DIR/rows/<point>.json; the row.
    A failed run gives a row with status "failed" and its one-line error."""
    from ..analyse import analyse_snapshot_file
    from .table import impact_inputs, outcome, run_statistics

    started = time.perf_counter()
    directory = Path(job["directory"])
    name = job["name"]
    folder, log_path = directory / "runs" / name, directory / "logs" / f"{name}.log"
    stop = Stop(**job["stop"])
    scene = point_scene(job)
    bodies = (prepared or {}).get("bodies")
    row = {"point": name, "status": "failed", "error": "", **job["values"], **impact_inputs(scene, bodies)}
    error = (prepared or {}).get("error")
    history: list[tuple[float, float]] = []
    converged = None
    analysis = units = None
    if error is None:
        for t in stop.check_times():
            error = _reach(job, folder, t, log_path)
            if error is not None:
                break
            snapshot = _snapshot_at(folder, t)
            if snapshot is None:
                error = f"no snapshot at t = {t:g} in {folder}"
                break
            analysis, units, _ = analyse_snapshot_file(snapshot)
            history.append((t, analysis.largest.mass if analysis.largest else 0.0))
            if stop.converging and len(history) >= 2:
                (_, before), (_, now) = history[-2:]
                if abs(now - before) <= stop.change * max(before, 1e-300):
                    converged = True
                    break
        else:
            converged = False if stop.converging else None
    row.update(run_statistics(folder / "statistics.csv"))
    if error is None:
        row.update(status="complete", converged=converged, **outcome(analysis, units))
        row["steps"] = int(_manifest(folder).get("step", row["steps"]))
    else:
        row["error"] = error
    row["task_wall_s"] = time.perf_counter() - started
    files.write_text(directory / "rows" / f"{name}.json", json.dumps(row, indent=1) + "\n")
    return row
