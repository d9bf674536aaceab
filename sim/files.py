"""Writing files so that no half-written file ever carries its final name, and storage
faults that end a run in one line.

Every output is written to ``partial_path(path)`` (``.NAME.partial`` beside it), flushed to
the disk and renamed onto ``path`` (``publish``): a kill, a full disk or a removed folder
leaves at worst a ``.partial`` file, never a damaged file under a name a reader trusts.
A failed write raises ``StorageError``, whose text is the one line the user sees: the path
and the operating system's reason.
"""

from __future__ import annotations

import errno
import os
from contextlib import contextmanager
from pathlib import Path


class StorageError(Exception):
    """An output could not be written: one line naming the path and the OS error."""

    def __init__(self, path: Path | str, error: OSError | str):
        reason = error if isinstance(error, str) else (error.strerror or str(error))
        code = (
            "" if isinstance(error, str) or not error.errno else f" [{errno.errorcode.get(error.errno, error.errno)}]"
        )
        super().__init__(f"cannot write {path}: {reason}{code}")
        self.path = Path(path)
        self.reason = f"{reason}{code}"


def partial_path(path: Path | str) -> Path:
    """Where ``path`` is written before it is published."""
    path = Path(path)
    return path.with_name(f".{path.name}.partial")


def final_path(path: Path | str) -> Path:
    """The name that ``path``, a temporary name from partial_path, is published under."""
    path = Path(path)
    if path.name.startswith(".") and path.name.endswith(".partial"):
        return path.with_name(path.name[1 : -len(".partial")])
    return path


def _fsync_directory(directory: Path) -> None:
    try:
        descriptor = os.open(directory, os.O_RDONLY | os.O_DIRECTORY)
    except OSError:  # a file system without directory handles: the rename is all there is
        return
    try:
        os.fsync(descriptor)
    except OSError:
        pass
    finally:
        os.close(descriptor)


def publish(temporary: Path | str, path: Path | str) -> Path:
    """Flush ``temporary`` to the disk and rename it onto ``path`` (atomic on POSIX)."""
    temporary, path = Path(temporary), Path(path)
    try:
        with open(temporary, "rb+") as f:
            os.fsync(f.fileno())
        os.replace(temporary, path)
    except OSError as error:
        raise StorageError(path, error) from None
    _fsync_directory(path.parent)
    return path


def discard(path: Path | str) -> None:
    """Remove ``path`` if it is there (a temporary file after a failed write)."""
    try:
        Path(path).unlink()
    except FileNotFoundError:
        pass
    except OSError:  # the folder went away or turned read-only: nothing more can be done
        pass


@contextmanager
def atomic_path(path: Path | str):
    """Yields the temporary path to write ``path`` to; on success publishes it, on any
    failure removes it (an OSError becomes a StorageError naming ``path``)."""
    path = Path(path)
    temporary = partial_path(path)
    try:
        yield temporary
    except OSError as error:
        discard(temporary)
        raise StorageError(path, error) from None
    except BaseException:
        discard(temporary)
        raise
    try:
        publish(temporary, path)
    except StorageError:
        discard(temporary)
        raise


def write_text(path: Path | str, text: str) -> Path:
    """Write a whole text file atomically."""
    with atomic_path(path) as temporary, open(temporary, "w") as f:
        f.write(text)
    return Path(path)


def check_writable(out: Path) -> None:
    """StorageError unless ``out`` is, or can become, a folder this process can write in:
    a file is created and removed in it, or in its nearest existing parent."""
    out = Path(out)
    existing = next((p for p in (out, *out.parents) if p.exists()), Path("."))
    probe = existing / f".planetsim-write-test-{os.getpid()}"
    try:
        with open(probe, "w") as f:
            f.write("x")
    except OSError as error:
        raise StorageError(existing if existing == out else out, error) from None
    finally:
        discard(probe)


def cache_root() -> Path:
    """The folder of what planetsim computes once and keeps: $PLANETSIM_CACHE, or
    ~/.cache/planetsim (settled bodies in settled/, planet profiles in profiles/)."""
    return Path(os.environ.get("PLANETSIM_CACHE", Path.home() / ".cache" / "planetsim"))
