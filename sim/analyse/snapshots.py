"""The files: a snapshot's code units (its SWIFT Units group), the snapshots of a run
folder or a directory, and :func:`analyse_snapshot_file`, which reads one and analyses it.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .classify import Analysis, analyse

M_EARTH_KG = 5.9722e24
MAX_DIRECT_POTENTIAL = 200_000  # particles; above it the command line asks for snapshots with Potentials
SNAPSHOT_NAME = re.compile(r"^snapshot_(\d+)\.hdf5$")


# -- files ---------------------------------------------------------------------------------


@dataclass(frozen=True)
class SnapshotUnits:
    """The code units of a snapshot (from its SWIFT Units group)."""

    length_m: float
    mass_kg: float
    time_s: float

    @property
    def G(self) -> float:
        from ..units import Units

        return Units(self.length_m, self.mass_kg, self.time_s).gravitational_constant

    @property
    def mass_is_earth(self) -> bool:
        return abs(self.mass_kg / M_EARTH_KG - 1.0) < 1e-3


def read_units(path: str | Path) -> SnapshotUnits:
    """The code units of a snapshot; SceneError when it has none."""
    import h5py

    from ..vocabulary import SceneError

    try:
        with h5py.File(path, "r") as f:
            attrs = dict(f["Units"].attrs) if "Units" in f else {}
    except (OSError, ValueError) as error:
        raise SceneError(f"snapshot '{path}': cannot open as HDF5 ({error})") from None
    keys = ("Unit length in cgs (U_L)", "Unit mass in cgs (U_M)", "Unit time in cgs (U_t)")
    try:
        length_cm, mass_g, time_s = (float(np.ravel(attrs[k])[0]) for k in keys)
    except (KeyError, IndexError, TypeError, ValueError):
        raise SceneError(f"snapshot '{path}': no Units group with {', '.join(keys)}: cannot work out G") from None
    if not all(math.isfinite(u) and u > 0 for u in (length_cm, mass_g, time_s)):
        raise SceneError(f"snapshot '{path}': Units must be finite and > 0")
    return SnapshotUnits(length_cm / 100.0, mass_g / 1000.0, time_s)


def check_snapshot(path: str | Path) -> None:
    """Open a snapshot and look for its particles and units without reading them (SceneError
    otherwise): a run's snapshots are checked before the first is analysed."""
    import h5py

    from ..vocabulary import SceneError

    read_units(path)
    with h5py.File(path, "r") as f:
        if "PartType0" not in f:
            raise SceneError(f"snapshot '{path}': no PartType0 group")


def snapshot_files(directory: str | Path) -> list[tuple[int, Path]]:
    """(step, path) of every snapshot_NNNN.hdf5 in the directory, by step."""
    found = []
    for path in Path(directory).iterdir():
        match = SNAPSHOT_NAME.match(path.name)
        if match and path.is_file():
            found.append((int(match.group(1)), path))
    return sorted(found)


def analyse_snapshot_file(path: str | Path, **options) -> tuple[Analysis, SnapshotUnits, dict]:
    """Read and analyse one snapshot: (analysis, units, the arrays read); SceneError if it
    does not read (or has no Potentials and more than MAX_DIRECT_POTENTIAL particles)."""
    from ..snapshot import read_snapshot
    from ..vocabulary import SceneError

    data = read_snapshot(path)
    units = read_units(path)
    if data.get("potential") is None and len(data["mass"]) > MAX_DIRECT_POTENTIAL:
        raise SceneError(
            f"snapshot '{path}': no Potentials and {len(data['mass'])} particles, more than the direct sum's "
            f"{MAX_DIRECT_POTENTIAL} (about {len(data['mass']) ** 2 * 5e-9 / 60:.0f} minutes); run with gravity on"
        )
    return analyse(data, units.G, **options), units, data


def select_snapshots(directory: str | Path, snapshot: str | None = None, every: bool = False) -> list[tuple[int, Path]]:
    """The snapshots to analyse: ``snapshot`` (a path, or a name in the directory), every
    snapshot_NNNN.hdf5 of the directory (of a run folder: those its manifest names), or the
    last one; SceneError when there is none."""
    from ..vocabulary import SceneError

    directory = Path(directory)
    if not directory.is_dir():
        raise SceneError(f"{directory}: no such directory")
    if snapshot is not None:
        path = Path(snapshot)
        if not path.is_file() and (directory / snapshot).is_file():
            path = directory / snapshot
        if not path.is_file():
            raise SceneError(f"--snapshot {snapshot}: no such file")
        match = SNAPSHOT_NAME.match(path.name)
        return [(int(match.group(1)) if match else -1, path)]
    from ..rundir import MANIFEST, RunFolder

    if (directory / MANIFEST).exists():  # a run folder: only the snapshots its run wrote
        files = RunFolder.open(directory, "analyse").snapshots()
        if not files:
            raise SceneError(f"{directory}: its run has written no snapshot yet")
    else:  # a folder of snapshots from elsewhere (SWIFT's, say)
        files = snapshot_files(directory)
        if not files:
            raise SceneError(f"{directory}: no snapshot_NNNN.hdf5 in it")
    return files if every else files[-1:]
