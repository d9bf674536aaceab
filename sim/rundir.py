"""A run folder holds one run, whole.

``DIR/run.json``, the manifest, is written before any other output and names every file the
run owns: its recordings, statistics.csv, timesteps.txt, snapshots, checkpoints, the
analysis outputs and error.log.  Each name is entered in the manifest before the file is
created, so a run killed at any moment still names all it wrote.  Readers (``resume``,
``analyse``, the viewer's helpers) take only the files the manifest names; ``run
--overwrite`` removes those files (and their ``.partial`` temporaries) and nothing else.

While a run writes, it holds an exclusive lock on the folder itself (flock), so a
second ``run --overwrite`` or ``resume`` of the same folder is refused instead of writing
into it.  A manifest whose status is "running" with nobody holding the lock is a run that
was killed (SIGKILL, a crash, a lost node): its last checkpoint resumes it.

The manifest's fields: ``format``, ``planetsim`` (version), ``scene`` (source, name and the
SHA-256 of the validated scene), ``command``, ``started``, ``status`` (running, complete,
interrupted, failed), ``step`` and ``time`` (the state last written), ``updated``, ``files``
and ``sessions`` (one entry per run or resume: command, start, end, status, steps).
"""

from __future__ import annotations

import datetime
import fcntl
import hashlib
import json
import os
import re
import socket
import sys
from pathlib import Path

from . import files
from .vocabulary import SceneError

MANIFEST = "run.json"
ERROR_LOG = "error.log"
FORMAT = "planetsim run folder 1"
# what `planetsim analyse` derives from a run's snapshots: part of that run (an overwrite
# removes them with it) without an entry of their own, since analyse may write them while
# the run still runs and holds the manifest
DERIVED = ("analysis.csv", "analysis.png", "analysis.rrd")
SNAPSHOT_NAME = re.compile(r"^snapshot_(\d+)\.hdf5$")
# names a planetsim run writes: a folder holding one of them without a manifest holds an
# unknown run's outputs, which a new run must neither mix with nor remove
RUN_OUTPUT = re.compile(
    r"^(recording(_\d+)?\.rrd|statistics\.csv|timesteps\.txt|snapshot_\d+\.hdf5|checkpoint(_previous)?\.hdf5)$"
)


def version() -> str:
    try:
        from importlib.metadata import version as package_version

        return package_version("planetsim")
    except Exception:  # noqa: BLE001 - a source tree without installed metadata
        return "unknown"


def scene_digest(scene) -> str:
    return hashlib.sha256(json.dumps(scene.to_dict(), sort_keys=True).encode()).hexdigest()


def now() -> str:
    return datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds")


def _read_manifest(path: Path) -> dict:
    try:
        manifest = json.loads(path.read_text())
        if (
            not isinstance(manifest, dict)
            or manifest.get("format") != FORMAT
            or not isinstance(manifest.get("files"), list)
        ):
            raise ValueError("not a planetsim manifest")
    except (OSError, ValueError, UnicodeDecodeError) as error:
        raise SceneError(f"{path}: cannot be read as a run manifest ({error})") from None
    return manifest


def _lock_holder(directory: Path) -> str | None:
    """Who holds the folder's lock (from its manifest's last session), or None if nobody
    does."""
    try:
        descriptor = os.open(directory, os.O_RDONLY | os.O_DIRECTORY)
    except OSError:
        return None
    try:
        fcntl.flock(descriptor, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        try:
            session = json.loads((directory / MANIFEST).read_text())["sessions"][-1]
            return f"pid {session.get('pid', '?')} on {session.get('host', '?')}"
        except (OSError, ValueError, KeyError, IndexError, TypeError):
            return "another process"
    finally:
        os.close(descriptor)  # closing drops the lock this test may have taken
    return None


def describe(manifest: dict) -> str:
    scene = manifest.get("scene", {})
    return (
        f"{scene.get('source', '?')}, started {manifest.get('started', '?')}, "
        f"{manifest.get('status', '?')} at step {manifest.get('step', '?')}"
    )


def stray_outputs(directory: Path) -> list[str]:
    """The names of planetsim outputs in a folder that has no manifest."""
    if not directory.is_dir():
        return []
    return sorted(p.name for p in directory.iterdir() if RUN_OUTPUT.match(p.name))


def check_new(out: Path, overwrite: bool, locked_by_us: bool = False) -> None:
    """SceneError (one line) unless a new run may write ``out``: the folder holds no other
    run, or it holds one and ``overwrite`` is given (and that run is not running)."""
    manifest_path = out / MANIFEST
    if manifest_path.exists():
        manifest = _read_manifest(manifest_path)
        holder = None if locked_by_us else _lock_holder(out)
        if holder:
            raise SceneError(f"--out {out}: a run is writing this folder now ({holder}; {describe(manifest)})")
        if not overwrite:
            resumable = any(name.startswith("checkpoint") and (out / name).exists() for name in manifest["files"])
            continuing = f"continue it with 'planetsim resume {out}', or " if resumable else "choose another --out, or "
            raise SceneError(
                f"--out {out} holds another run ({describe(manifest)}): {continuing}"
                "add --overwrite to replace it (removes that run's files, nothing else)"
            )
        return
    stray = stray_outputs(out)
    if stray:
        shown = ", ".join(stray[:3]) + (f" and {len(stray) - 3} more" if len(stray) > 3 else "")
        raise SceneError(
            f"--out {out} holds planetsim outputs but no {MANIFEST} ({shown}): they belong to an unknown run; "
            "choose another folder or move them away (--overwrite removes only the files a manifest names)"
        )


class RunFolder:
    """The manifest of a run folder and its lock.  Under MPI only rank 0 creates one; the
    other ranks use ``RunFolder.inert(out)``, which writes nothing."""

    def __init__(self, directory: Path, manifest: dict | None, writes: bool = True):
        self.directory = Path(directory)
        self.manifest = manifest
        self.writes = writes and manifest is not None
        self._lock = None

    @classmethod
    def inert(cls, directory: Path) -> RunFolder:
        return cls(directory, None, writes=False)

    # --- creating and opening ---------------------------------------------------------
    @classmethod
    def create(cls, out: Path, scene, command: list[str], overwrite: bool) -> RunFolder:
        """Claim ``out`` for a new run: make the folder, take its lock, remove the previous
        run's files where ``overwrite`` allows it, and write the new manifest."""
        out = Path(out)
        try:
            out.mkdir(parents=True, exist_ok=True)
        except OSError as error:
            raise files.StorageError(out, error) from None
        folder = cls(out, None)
        folder._take_lock()
        try:
            check_new(out, overwrite, locked_by_us=True)  # again, under the lock
            if (out / MANIFEST).exists():
                cls(out, _read_manifest(out / MANIFEST)).remove_files()
            stamp = now()
            folder.manifest = {
                "format": FORMAT,
                "planetsim": version(),
                "scene": {"source": scene.source, "name": scene.scene.name, "sha256": scene_digest(scene)},
                "command": command,
                "started": stamp,
                "status": "running",
                "step": 0,
                "time": 0.0,
                "updated": stamp,
                "files": [],
                "sessions": [session(command, stamp)],
            }
            folder.writes = True
            folder.save()
        except BaseException:
            folder.release()
            raise
        return folder

    @classmethod
    def open(cls, directory: Path, what: str = "resume") -> RunFolder:
        """The run of an existing folder (SceneError, one line, if it is not a run folder)."""
        directory = Path(directory)
        if not directory.is_dir():
            raise SceneError(f"{what} {directory}: no such directory")
        if not (directory / MANIFEST).exists():
            stray = stray_outputs(directory)
            hint = f" (it holds {', '.join(stray[:3])}, written without a manifest)" if stray else ""
            raise SceneError(f"{what} {directory}: not a planetsim run folder: no {MANIFEST}{hint}")
        return cls(directory, _read_manifest(directory / MANIFEST))

    def check_not_in_use(self, what: str = "resume") -> None:
        """SceneError if a command is writing the folder now."""
        holder = _lock_holder(self.directory)
        if holder:
            raise SceneError(f"{what} {self.directory}: a run is writing this folder now ({holder})")

    def begin_session(self, command: list[str]) -> None:
        """Lock the folder for a resume and enter the new session in the manifest."""
        self.check_not_in_use()
        self._take_lock()
        self.manifest["sessions"].append(session(command, now()))
        self.manifest["status"] = "running"
        self.save()

    # --- the lock ---------------------------------------------------------------------
    def _take_lock(self) -> None:
        """An exclusive flock on the folder itself (no lock file to leave behind), held
        until release() or the end of the process."""
        try:
            descriptor = os.open(self.directory, os.O_RDONLY | os.O_DIRECTORY)
        except OSError as error:
            raise files.StorageError(self.directory, error) from None
        try:
            fcntl.flock(descriptor, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            os.close(descriptor)
            raise SceneError(f"{self.directory}: a run is writing this folder now") from None
        self._lock = descriptor

    def release(self) -> None:
        if self._lock is not None:
            os.close(self._lock)  # closing drops the flock
            self._lock = None

    # --- the manifest -----------------------------------------------------------------
    def save(self) -> None:
        if not self.writes:
            return
        self.manifest["updated"] = now()
        files.write_text(self.directory / MANIFEST, json.dumps(self.manifest, indent=1) + "\n")

    def own(self, *names: str) -> None:
        """Enter files in the manifest (before they are created)."""
        if not self.writes:
            return
        new = [name for name in names if name not in self.manifest["files"]]
        if new:
            self.manifest["files"] = sorted(self.manifest["files"] + new)
            self.save()

    def owns(self, name: str) -> bool:
        return self.manifest is not None and (name in self.manifest["files"] or name in DERIVED)

    def path(self, name: str) -> Path:
        return self.directory / name

    def record_state(self, step: int, time: float, status: str | None = None) -> None:
        if not self.writes:
            return
        self.manifest.update(step=int(step), time=float(time))
        if status is not None:
            self.manifest["status"] = status
            session = self.manifest["sessions"][-1]
            session.update(status=status, ended=now(), step=int(step))
        self.save()

    def snapshots(self) -> list[tuple[int, Path]]:
        """(step, path) of the run's snapshots that exist, by step."""
        found = []
        for name in self.manifest["files"]:
            match = SNAPSHOT_NAME.match(name)
            if match and (self.directory / name).is_file():
                found.append((int(match.group(1)), self.directory / name))
        return sorted(found)

    def next_recording_name(self) -> str:
        """The first recording_K.rrd (K >= 1) that no session of this run has claimed."""
        k = 1
        while f"recording_{k}.rrd" in self.manifest["files"] or (self.directory / f"recording_{k}.rrd").exists():
            k += 1
        return f"recording_{k}.rrd"

    def remove_files(self) -> None:
        """Remove the files this manifest names, their temporaries, and the manifest."""
        for name in [*self.manifest["files"], *DERIVED]:
            if name == MANIFEST or "/" in name or name.startswith(".."):
                continue
            for path in (self.directory / name, files.partial_path(self.directory / name)):
                try:
                    path.unlink()
                except FileNotFoundError:
                    pass
                except OSError as error:
                    raise files.StorageError(path, error) from None
        files.discard(self.directory / MANIFEST)


def session(command: list[str], started: str) -> dict:
    """The manifest's entry for one run or resume of the folder."""
    return {
        "command": command,
        "started": started,
        "status": "running",
        "host": socket.gethostname(),
        "pid": os.getpid(),
    }


def command_line(argv: list[str] | None = None) -> list[str]:
    return ["planetsim", *(sys.argv[1:] if argv is None else argv)]
