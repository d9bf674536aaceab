"""Checkpoints: the complete state of a run, in the backend's particle order, so that
`planetsim resume DIR` continues bit for bit.

Never silently damaged.  HDF5 keeps no checksum of raw data, so a flipped byte in a dataset
would resume with wrong numbers: the metadata (JSON, attribute ``state``) holds the sha256
of every array's bytes with its dtype and shape, and attribute ``state_sha256`` the sha256
of the JSON itself.  Reading verifies both; any fault (truncation, bytes overwritten, a
dataset or attribute gone) is one SceneError line ``checkpoint 'PATH' is damaged: ...``.
A checkpoint written before the checksums existed carries neither and reads as before,
unverified, so that runs started then can still resume.

Never lost.  The file is built in memory, written to a temporary name, flushed and renamed
(sim.files), so a kill or a full disk never leaves a half-written checkpoint under its
name; and the checkpoint it replaces stays as ``checkpoint_previous.hdf5``, for when the
newest one is damaged later on the disk.
"""

from __future__ import annotations

import hashlib
import io
import json
import os
from contextlib import contextmanager
from pathlib import Path

import h5py
import numpy as np

from kernels.keys import KeyBox

from .files import atomic_path, discard, partial_path
from .vocabulary import SceneError

CHECKPOINT = "checkpoint.hdf5"
PREVIOUS_CHECKPOINT = "checkpoint_previous.hdf5"

METADATA = "state"  # the attribute holding the JSON metadata
METADATA_CHECKSUM = "state_sha256"  # the attribute holding the sha256 of that JSON text

# what h5py, numpy and json raise on a damaged file: a header that misleads HDF5 can end in
# any of them; SceneError (a ValueError) is passed on as it is
DAMAGE_ERRORS = (OSError, KeyError, ValueError, TypeError, RuntimeError, AttributeError, IndexError, OverflowError)

# the HDF5 file format of HDF5 1.10: its superblock, object headers and B-trees carry
# checksums, so that a damaged header is refused by HDF5 rather than followed
HDF5_FORMAT = ("v110", "v110")


# -- writing ------------------------------------------------------------------------------
def write_checkpoint(path: Path, state: dict, run_info: dict) -> Path:
    """state: Simulation.checkpoint_state(); run_info: the runner's own bookkeeping.

    The checkpoint at ``path`` becomes PREVIOUS_CHECKPOINT beside it once the new one is
    completely written; a failed write (a full disk) removes the temporary file, leaves both
    existing checkpoints as they were and raises files.StorageError naming ``path``."""
    path = Path(path)
    image = _hdf5_image(state, run_info)
    with atomic_path(path) as temporary:
        with open(temporary, "wb") as f:
            f.write(image)
        _keep_as_previous(path)
    return path


def _hdf5_image(state: dict, run_info: dict) -> memoryview:
    """The checkpoint file's bytes, built in memory.  HDF5 then never writes to the disk: on
    a full disk it fails mid-flush with a RuntimeError from close() and prints tracebacks
    from its objects' destructors, where a plain write of the bytes raises one OSError."""
    meta = {key: state[key] for key in ("n", "time", "step", "dt", "initial_energy", "floor_counts", "params", "scene")}
    box = state["key_box"]
    meta["key_box"] = None if box is None else {"origin": list(box.origin), "size": box.size}
    meta["periodic_box"] = None if state["periodic_box"] is None else list(state["periodic_box"])
    meta["run"] = run_info
    meta["digests"] = {name: _digest(values) for name, values in state["arrays"].items()}
    text = json.dumps(meta)
    image = io.BytesIO()
    with h5py.File(image, "w", libver=HDF5_FORMAT) as f:
        arrays = f.create_group("arrays")
        for name, values in state["arrays"].items():
            arrays.create_dataset(name, data=values)
        f.attrs[METADATA] = text
        f.attrs[METADATA_CHECKSUM] = _sha256(text.encode())
    return image.getbuffer()


def _keep_as_previous(path: Path) -> None:
    """Make the checkpoint about to be replaced PREVIOUS_CHECKPOINT: by a hard link, so that
    ``path`` never goes missing (a kill between two renames would leave none under the name
    that resume reads); where the file system has no hard links, by a rename."""
    if not path.exists():
        return
    previous = path.with_name(PREVIOUS_CHECKPOINT)
    link = partial_path(previous)
    discard(link)  # left by a run killed here
    try:
        os.link(path, link)
    except OSError:  # FAT, some network file systems
        os.replace(path, previous)
        return
    os.replace(link, previous)


def _digest(values: np.ndarray) -> dict:
    """What an array must be on reading: the sha256 of its bytes, and its dtype and shape
    (the same bytes read as another dtype or shape would be other numbers)."""
    values = np.ascontiguousarray(values)
    return {"sha256": _sha256(values.data), "dtype": values.dtype.str, "shape": list(values.shape)}


def _sha256(data) -> str:
    return hashlib.sha256(data).hexdigest()


# -- reading ------------------------------------------------------------------------------
def read_checkpoint(path: Path) -> dict:
    """The state that Simulation(scene, checkpoint=...) continues from, every array
    verified; SceneError with one line if the file is missing, damaged or inconsistent."""
    path = Path(path)
    with _open(path) as f:
        meta = _metadata(f, path)
        digests = meta.pop("digests", None)
        meta["arrays"] = _arrays(f, path, digests)
    if any(values.shape[:1] != (meta["n"],) for values in meta["arrays"].values()):
        raise SceneError(f"checkpoint '{path}': arrays do not all hold {meta['n']} particles")
    ids = meta["arrays"].get("id")
    if ids is None or not np.array_equal(np.sort(ids), np.arange(meta["n"])):
        raise SceneError(f"checkpoint '{path}': arrays/id is not a permutation of 0 .. {meta['n'] - 1}")
    return meta


def peek_checkpoint(path: Path) -> dict:
    """The metadata alone (n, step, time, dt, run, scene, ...), verified against its
    checksum; no array is read, so this is cheap.  SceneError as read_checkpoint's."""
    path = Path(path)
    with _open(path) as f:
        meta = _metadata(f, path)
    meta.pop("digests", None)
    return meta


def usable_checkpoints(directory: Path) -> list[tuple[Path, dict | SceneError]]:
    """CHECKPOINT and PREVIOUS_CHECKPOINT in ``directory``, those that exist, newest first
    (CHECKPOINT is always the one written last): each with its metadata if it reads
    completely (as resume would read it: every array verified), or the SceneError saying why
    not."""
    found = []
    for name in (CHECKPOINT, PREVIOUS_CHECKPOINT):
        path = Path(directory) / name
        if path.exists():
            try:
                meta = read_checkpoint(path)
            except SceneError as error:
                found.append((path, error))
            else:
                del meta["arrays"]
                found.append((path, meta))
    return found


def _damaged(path: Path, what: str) -> SceneError:
    return SceneError(f"checkpoint '{path}' is damaged: {what}")


def _first_line(error: BaseException) -> str:
    """h5py's messages can run over several lines (HDF5's own, with the time and the file)."""
    text = str(error.args[0]) if isinstance(error, KeyError) and error.args else str(error)  # str() quotes a key
    lines = text.strip().splitlines()
    return lines[0] if lines else type(error).__name__


@contextmanager
def _reading(path: Path, what: str):
    """Any error a damaged file can raise in the block becomes ``damaged: WHAT (reason)``."""
    try:
        yield
    except SceneError:
        raise
    except DAMAGE_ERRORS as error:
        raise _damaged(path, f"{what} ({_first_line(error)})") from None


@contextmanager
def _open(path: Path):
    """The checkpoint open for reading.  A file that is not there or not readable is said
    so; one that HDF5 cannot open is damaged."""
    try:
        f = h5py.File(path, "r")
    except OSError as error:
        if error.errno:  # the operating system's reason: no such file, permission denied
            raise SceneError(f"checkpoint '{path}' cannot be read: {os.strerror(error.errno)}") from None
        raise _damaged(path, f"the file is truncated or not HDF5 ({_first_line(error)})") from None
    with _reading(path, "the file cannot be read"), f:  # e.g. closing a file with a broken header
        yield f


def _metadata(f: h5py.File, path: Path) -> dict:
    """The JSON metadata, checked against its checksum, with key_box and periodic_box as
    Simulation takes them."""
    with _reading(path, f"its metadata (attribute '{METADATA}') cannot be read"):
        if METADATA not in f.attrs:
            raise _damaged(path, f"its metadata (attribute '{METADATA}') is missing")
        text = f.attrs[METADATA]
        text = text.encode() if isinstance(text, str) else bytes(text)
        checksum = f.attrs.get(METADATA_CHECKSUM)
    if checksum is not None and checksum != _sha256(text):
        raise _damaged(path, "its metadata does not match its checksum")
    with _reading(path, "its metadata is not valid JSON"):
        meta = json.loads(text)
    if not isinstance(meta, dict):
        raise _damaged(path, "its metadata is not a JSON object")
    if "digests" in meta and checksum is None:  # a checkpoint with digests always has both
        raise _damaged(path, f"its metadata checksum (attribute '{METADATA_CHECKSUM}') is missing")
    with _reading(path, "its metadata lacks an entry"):
        box = meta["key_box"]
        meta["key_box"] = None if box is None else KeyBox(tuple(box["origin"]), box["size"])
        meta["periodic_box"] = None if meta["periodic_box"] is None else tuple(meta["periodic_box"])
    return meta


def _arrays(f: h5py.File, path: Path, digests: dict | None) -> dict[str, np.ndarray]:
    """Every dataset under /arrays, each checked against its digest (when the checkpoint
    has digests: one written before them is read unverified)."""
    with _reading(path, "its group 'arrays' cannot be read"):
        group = f["arrays"]
        names = list(group)
    if digests is not None:
        missing = sorted(set(digests) - set(names))
        unknown = sorted(set(names) - set(digests))
        if missing or unknown:
            what = f"arrays/{missing[0]} is missing" if missing else f"arrays/{unknown[0]} is not in its metadata"
            raise _damaged(path, what)
    arrays = {}
    for name in names:
        with _reading(path, f"arrays/{name} cannot be read"):
            dataset = group[name]
            if digests is not None:
                expected = digests[name]
                # before reading: a damaged shape could ask for terabytes
                if dataset.dtype.str != expected["dtype"] or list(dataset.shape) != expected["shape"]:
                    raise _damaged(
                        path,
                        f"arrays/{name} is {dataset.dtype.str} {list(dataset.shape)} where its metadata says"
                        f" {expected['dtype']} {expected['shape']}",
                    )
            values = np.ascontiguousarray(dataset[()])
        if digests is not None and _sha256(values.data) != digests[name]["sha256"]:
            raise _damaged(path, f"arrays/{name} does not match its checksum")
        arrays[name] = values
    return arrays
