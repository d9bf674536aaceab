"""HDF5 snapshots with SWIFT/WoMa dataset names, written atomically (temporary file, then
rename), so a crash never leaves a half-written snapshot.

Layout: ``Header`` (Time, NumPart_Total, NumPart_ThisFile, BoxSize, Dimension, Code, and
Scene: the validated scene as JSON),
``Units`` (SWIFT's cgs attributes) and ``PartType0`` with Coordinates, Velocities, Masses,
Densities, InternalEnergies, SmoothingLengths (SWIFT's h: support = gamma_K h), Pressures,
Potentials, ParticleIDs and MaterialIDs (the body a particle started in), in id order.
"""

from __future__ import annotations

import os
from pathlib import Path

import h5py
import numpy as np

from .scene import SceneError

DATASETS = {  # snapshot name: (particle array, columns)
    "Coordinates": ("position", 3),
    "Velocities": ("velocity", 3),
    "Masses": ("mass", 1),
    "Densities": ("density", 1),
    "InternalEnergies": ("internal_energy", 1),
    "SmoothingLengths": ("smoothing_length", 1),
    "Pressures": ("pressure", 1),
    "Potentials": ("potential", 1),
    "ParticleIDs": ("id", 1),
    "MaterialIDs": ("material_id", 1),
}
REQUIRED_ON_READ = ("Coordinates", "Velocities", "Masses", "InternalEnergies", "SmoothingLengths")


def snapshot_path(directory: Path, step: int) -> Path:
    return Path(directory) / f"snapshot_{step:04d}.hdf5"


def write_snapshot(
    path: Path, arrays: dict[str, np.ndarray], *, time: float, units_cgs: dict[str, float], scene_text: str = ""
) -> Path:
    """Write one snapshot (arrays in id order, names as in kernels.interface)."""
    path = Path(path)
    temporary = path.with_name(f".{path.name}.partial")
    n = len(arrays["mass"])
    position = arrays["position"]
    try:
        with h5py.File(temporary, "w") as f:
            header = f.create_group("Header")
            header.attrs["Time"] = float(time)
            counts = np.zeros(7, dtype=np.uint64)
            counts[0] = n
            header.attrs["NumPart_Total"] = counts
            header.attrs["NumPart_ThisFile"] = counts
            header.attrs["NumFilesPerSnapshot"] = 1
            header.attrs["BoxSize"] = np.ptp(position, axis=0).astype(np.float64) if n else np.zeros(3)
            header.attrs["Dimension"] = 3
            header.attrs["Code"] = "planetsim"
            header.attrs["Scene"] = scene_text
            units = f.create_group("Units")
            for key, value in units_cgs.items():
                units.attrs[key] = value
            particles = f.create_group("PartType0")
            for name, (array, _) in DATASETS.items():
                if array in arrays:
                    data = arrays[array]
                    if array == "id":
                        data = data.astype(np.uint64)
                    particles.create_dataset(name, data=data)
        os.replace(temporary, path)
    finally:
        if temporary.exists():
            temporary.unlink()
    return path


def read_snapshot(path: str | Path) -> dict:
    """Read a snapshot into particle arrays (id order); SceneError for anything malformed."""
    path = Path(path)
    try:
        f = h5py.File(path, "r")
    except (OSError, ValueError) as error:
        raise SceneError(f"snapshot '{path}': cannot open as HDF5 ({error})") from None
    with f:
        if "PartType0" not in f:
            raise SceneError(f"snapshot '{path}': no PartType0 group")
        group = f["PartType0"]
        missing = [name for name in REQUIRED_ON_READ if name not in group]
        if missing:
            raise SceneError(f"snapshot '{path}': missing dataset PartType0/{missing[0]}")
        n = group["Masses"].shape[0] if group["Masses"].ndim == 1 else -1
        if n <= 0:
            raise SceneError(f"snapshot '{path}': PartType0/Masses must be a non-empty 1-D array")
        out = {}
        for name, (array, columns) in DATASETS.items():
            if name not in group:
                continue
            data = group[name][()]
            expected = (n, 3) if columns == 3 else (n,)
            if data.shape != expected:
                raise SceneError(f"snapshot '{path}': PartType0/{name} has shape {data.shape}, expected {expected}")
            if not np.issubdtype(data.dtype, np.number):
                raise SceneError(f"snapshot '{path}': PartType0/{name} has non-numeric type {data.dtype}")
            if not np.all(np.isfinite(data)):
                raise SceneError(f"snapshot '{path}': PartType0/{name} contains non-finite values")
            out[array] = data
        time = float(f["Header"].attrs.get("Time", 0.0)) if "Header" in f else 0.0
    if np.any(out["mass"] <= 0):
        raise SceneError(f"snapshot '{path}': PartType0/Masses must all be > 0")
    if np.any(out["smoothing_length"] <= 0):
        raise SceneError(f"snapshot '{path}': PartType0/SmoothingLengths must all be > 0")
    order = np.argsort(out["id"], kind="stable") if "id" in out else np.arange(n)
    result = {name: data[order] for name, data in out.items()}
    result.setdefault("material_id", np.zeros(n, np.int32))
    result["material_id"] = result["material_id"].astype(np.int32)
    result["time"] = time
    return result
