"""Reading run folders back in tests: a snapshot's arrays, the statistics without their wall
times, and the assertion that two runs wrote the same numbers."""

from __future__ import annotations

import csv
from pathlib import Path

import h5py
import numpy as np


def statistics_without_wall_time(path: Path) -> list[list[str]]:
    with open(path) as f:
        return [row[:-1] for row in csv.reader(f)]


def snapshot_arrays(path: Path) -> dict[str, np.ndarray]:
    with h5py.File(path) as f:
        arrays = {name: f["PartType0"][name][()] for name in f["PartType0"]}
        arrays["Time"] = np.array(f["Header"].attrs["Time"])
    return arrays


def assert_same_run(a: Path, b: Path, step: int) -> None:
    """The two run directories hold the same snapshot at step and the same statistics."""
    first, second = snapshot_arrays(a / f"snapshot_{step:04d}.hdf5"), snapshot_arrays(b / f"snapshot_{step:04d}.hdf5")
    assert first.keys() == second.keys()
    for name in first:
        assert np.array_equal(first[name], second[name]), name
    assert statistics_without_wall_time(a / "statistics.csv") == statistics_without_wall_time(b / "statistics.csv")
