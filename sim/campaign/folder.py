"""The folder of a sweep (``DIR``): its manifest ``sweep.json``, the points' names, the
rows written so far, and the lock that keeps two sweeps from running in one folder.

A second invocation of the same sweep (same base scene, same keys for every run, same
axes) continues it: points with a row are done, the others run or resume.  A sweep may
grow: a point not yet in ``sweep.json`` gets the next free name.  A different campaign is
refused in one line, naming what differs."""

from __future__ import annotations

import datetime
import fcntl
import json
import os
import socket
from pathlib import Path

from .. import files
from ..rundir import version
from ..vocabulary import SceneError
from .sweepfile import Sweep, canonical

FORMAT = "planetsim sweep folder 1"
MANIFEST = "sweep.json"


def _now() -> str:
    return datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds")


class SweepFolder:
    def __init__(self, directory: Path, manifest: dict):
        self.directory = Path(directory)
        self.manifest = manifest
        self._lock = None

    @property
    def runs(self) -> Path:
        return self.directory / "runs"

    def run_folder(self, name: str) -> Path:
        return self.runs / name

    def row_path(self, name: str) -> Path:
        return self.directory / "rows" / f"{name}.json"

    def log_path(self, name: str) -> Path:
        return self.directory / "logs" / f"{name}.log"

    @classmethod
    def claim(cls, directory: Path, sweep: Sweep, command: list[str]) -> SweepFolder:
        """Open (or make) the folder for this sweep: lock it, check that it holds this
        campaign, name the new points and enter the session."""
        directory = Path(directory)
        try:
            directory.mkdir(parents=True, exist_ok=True)
            for sub in ("runs", "rows", "logs"):
                (directory / sub).mkdir(exist_ok=True)
        except OSError as error:
            raise files.StorageError(directory, error) from None
        path = directory / MANIFEST
        manifest = None
        if path.exists():
            manifest = read_manifest(path)
        elif any(p.name not in ("runs", "rows", "logs") for p in directory.iterdir()):
            stray = sorted(p.name for p in directory.iterdir() if p.name not in ("runs", "rows", "logs"))
            raise SceneError(
                f"--out {directory}: holds other files ({', '.join(stray[:3])}) and no {MANIFEST}: "
                "a sweep needs a folder of its own"
            )
        folder = cls(directory, manifest or {})
        folder._take_lock()
        try:
            identity = sweep.identity
            if manifest is not None and manifest.get("identity") != identity:
                raise SceneError(f"--out {directory} holds another sweep: {difference(manifest['identity'], identity)}")
            if manifest is None:
                folder.manifest = {"format": FORMAT, "identity": identity, "points": [], "sessions": []}
            known = {canonical(p["values"]): p["name"] for p in folder.manifest["points"]}
            for point in sweep.points:
                if point.identity not in known:
                    name = f"p{len(folder.manifest['points']):03d}"
                    folder.manifest["points"].append({"name": name, "values": point.values})
                    known[point.identity] = name
                point.name = known[point.identity]
            folder.manifest.update(
                planetsim=version(),
                sweep_file=str(sweep.path),
                scene=str(sweep.scene_path),
                name=sweep.name,
                description=sweep.description,
                settings=sweep.settings,
                updated=_now(),
            )
            folder.manifest["sessions"].append(
                {
                    "command": command,
                    "started": _now(),
                    "host": socket.gethostname(),
                    "pid": os.getpid(),
                    "points": len(sweep.points),
                }
            )
            folder.save()
        except BaseException:
            folder.release()
            raise
        return folder

    def _take_lock(self) -> None:
        descriptor = os.open(self.directory, os.O_RDONLY | os.O_DIRECTORY)
        try:
            fcntl.flock(descriptor, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            os.close(descriptor)
            sessions = self.manifest.get("sessions") or [{}]
            who = f"pid {sessions[-1].get('pid', '?')} on {sessions[-1].get('host', '?')}"
            raise SceneError(f"--out {self.directory}: a sweep is running in this folder now ({who})") from None
        self._lock = descriptor

    def release(self) -> None:
        if self._lock is not None:
            os.close(self._lock)
            self._lock = None

    def save(self) -> None:
        self.manifest["updated"] = _now()
        files.write_text(self.directory / MANIFEST, json.dumps(self.manifest, indent=1, default=str) + "\n")

    def end_session(self, summary: dict) -> None:
        self.manifest["sessions"][-1].update(ended=_now(), **summary)
        self.save()

    # --- rows -------------------------------------------------------------------------
    def row(self, name: str) -> dict | None:
        try:
            return json.loads(self.row_path(name).read_text())
        except (OSError, ValueError):
            return None

    def rows(self) -> list[dict]:
        """Every row written so far, of every point the folder has run."""
        found = []
        for entry in self.manifest["points"]:
            row = self.row(entry["name"])
            if row is not None:
                found.append(row)
        return found


def read_manifest(path: Path) -> dict:
    try:
        manifest = json.loads(path.read_text())
        if manifest.get("format") != FORMAT or not isinstance(manifest.get("points"), list):
            raise ValueError("not a planetsim sweep manifest")
    except (OSError, ValueError, AttributeError) as error:
        raise SceneError(f"{path}: cannot be read as a sweep manifest ({error})") from None
    return manifest


def difference(old: dict, new: dict) -> str:
    """What differs between two sweeps' identities, in words."""
    if old.get("scene_sha256") != new.get("scene_sha256"):
        return "its base scene differs; choose another --out"
    if old.get("axes") != new.get("axes"):
        return f"it sweeps {', '.join(old.get('axes', []))}, not {', '.join(new['axes'])}; choose another --out"
    for key in sorted(set(old.get("common", {})) | set(new["common"])):
        a, b = old.get("common", {}).get(key, "(unset)"), new["common"].get(key, "(unset)")
        if a != b:
            return f"its runs have {key} = {a}, not {b}; choose another --out"
    if old.get("stop") != new.get("stop"):
        return f"its runs stop by {old.get('stop')}, not {new['stop']}; choose another --out"
    return f"its runs are made with {old.get('runs_with')}, not {new['runs_with']}; choose another --out"
