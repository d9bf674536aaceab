"""Checkpoints: the complete state of a run, in the backend's particle order, written
atomically (temporary file, then rename), so `planetsim resume DIR` continues bit for bit
and a crash never leaves a broken checkpoint."""

from __future__ import annotations

import json
import os
from pathlib import Path

import h5py
import numpy as np

from kernels.keys import KeyBox

from .scene import SceneError

CHECKPOINT = "checkpoint.hdf5"


def write_checkpoint(path: Path, state: dict, run_info: dict) -> Path:
    """state: Simulation.checkpoint_state(); run_info: the runner's own bookkeeping."""
    path = Path(path)
    temporary = path.with_name(f".{path.name}.partial")
    try:
        with h5py.File(temporary, "w") as f:
            arrays = f.create_group("arrays")
            for name, values in state["arrays"].items():
                arrays.create_dataset(name, data=values)
            meta = {
                key: state[key]
                for key in ("n", "time", "step", "dt", "initial_energy", "floor_counts", "params", "scene")
            }
            box = state["key_box"]
            meta["key_box"] = None if box is None else {"origin": list(box.origin), "size": box.size}
            meta["periodic_box"] = None if state["periodic_box"] is None else list(state["periodic_box"])
            meta["run"] = run_info
            f.attrs["state"] = json.dumps(meta)
        os.replace(temporary, path)
    finally:
        if temporary.exists():
            temporary.unlink()
    return path


def read_checkpoint(path: Path) -> dict:
    path = Path(path)
    try:
        with h5py.File(path, "r") as f:
            meta = json.loads(f.attrs["state"])
            meta["arrays"] = {name: dataset[()] for name, dataset in f["arrays"].items()}
    except (OSError, KeyError, ValueError) as error:
        raise SceneError(f"checkpoint '{path}': cannot be read ({error})") from None
    box = meta["key_box"]
    meta["key_box"] = None if box is None else KeyBox(tuple(box["origin"]), box["size"])
    meta["periodic_box"] = None if meta["periodic_box"] is None else tuple(meta["periodic_box"])
    if any(len(values) != meta["n"] for values in meta["arrays"].values()):
        raise SceneError(f"checkpoint '{path}': arrays do not all hold {meta['n']} particles")
    meta["arrays"] = {name: np.asarray(values) for name, values in meta["arrays"].items()}
    ids = meta["arrays"].get("id")
    if ids is None or not np.array_equal(np.sort(ids), np.arange(meta["n"])):
        raise SceneError(f"checkpoint '{path}': arrays/id is not a permutation of 0 .. {meta['n'] - 1}")
    return meta
