"""HDF5 snapshots in SWIFT's format, which swiftsimio loads and SWIFT and WoMa read as
initial conditions; written atomically (temporary file, then rename), so a crash never
leaves a half-written snapshot.

Layout (as SWIFT writes it; every attribute an array, as SWIFT stores them):

- ``Header``: Time, Dimension, BoxSize, NumPart_ThisFile, NumPart_Total,
  NumPart_Total_HighWord, MassTable, NumFilesPerSnapshot, Flag_Entropy_ICs (0: the file
  holds internal energies), Shift (the vector added to planetsim's positions, as SWIFT's
  Header/Shift), Code ("planetsim") and Scene (the validated scene as JSON).
- ``Units``: SWIFT's five cgs attributes, each a length-1 array.
- ``RuntimePars``: PeriodicBoundariesOn (1 for box problems).
- ``PartType0``: Coordinates, Velocities, Masses, Densities, InternalEnergies,
  SmoothingLengths (SWIFT's h: support = gamma_K h), Pressures, Potentials, ParticleIDs,
  MaterialIDs (SWIFT/WoMa material ids) and BodyIDs (the body a particle started in), in
  id order; each dataset carries SWIFT's unit attributes (``U_M exponent`` ... ``U_T
  exponent``, ``a-scale exponent``, the conversion factor to cgs, a description).
  SmoothingLength, InternalEnergy and Density are hard links to the same data under the
  GADGET names SWIFT reads from initial conditions (as WoMa writes them).

Positions: SWIFT and WoMa expect them in [0, BoxSize).  A periodic problem's positions are
already there and BoxSize is its periodic box.  An open run is written in a cube that
holds every particle with a margin, shifted so that the centre of mass is at the cube's
centre; Header/Shift states the shift, and reading subtracts it (to rounding: one unit in
the last place of BoxSize).

Reading (``read_snapshot``, ``read_particles``) takes planetsim's snapshots and SWIFT or
WoMa initial-conditions files: the file's Units group (cgs) converted to the caller's code
units; positions less Header/Shift, or, in a box-shifted open file with no Shift (WoMa
shifts by BoxSize/2 and says nothing), put in the centre-of-mass frame.  Anything
malformed is one SceneError line naming the file, the dataset and the problem.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import h5py
import numpy as np

from .files import atomic_path
from .units import Units
from .vocabulary import SceneError


@dataclass(frozen=True)
class Field:
    array: str  # particle array (kernels.arrays)
    columns: int
    exponents: tuple[int, int, int]  # powers of the mass, length and time units
    description: str


FIELDS: dict[str, Field] = {  # dataset name in PartType0: what it holds
    "Coordinates": Field("position", 3, (0, 1, 0), "Co-moving position of the particles"),
    "Velocities": Field("velocity", 3, (0, 1, -1), "Peculiar velocities of the particles"),
    "Masses": Field("mass", 1, (1, 0, 0), "Masses of the particles"),
    "Densities": Field("density", 1, (1, -3, 0), "Co-moving mass densities of the particles"),
    "InternalEnergies": Field("internal_energy", 1, (0, 2, -2), "Co-moving specific internal energies of the particles"),
    "SmoothingLengths": Field("smoothing_length", 1, (0, 1, 0), "Co-moving smoothing lengths (h; support = gamma_K h)"),
    "Pressures": Field("pressure", 1, (1, -1, -2), "Co-moving pressures of the particles"),
    "Potentials": Field("potential", 1, (0, 2, -2), "Gravitational potentials of the particles"),
    "ParticleIDs": Field("id", 1, (0, 0, 0), "Unique IDs of the particles"),
    "MaterialIDs": Field("material_id", 1, (0, 0, 0), "Material IDs (SWIFT/WoMa numbering: type * 100 + unit)"),
    "BodyIDs": Field("body_id", 1, (0, 0, 0), "The body each particle started in (0 target, 1 impactor, ...)"),
}  # fmt: skip
# GADGET-2 names that SWIFT reads from initial conditions (WoMa writes both spellings)
GADGET_ALIASES = {"SmoothingLengths": "SmoothingLength", "InternalEnergies": "InternalEnergy", "Densities": "Density"}
REQUIRED_ON_READ = ("Coordinates", "Velocities", "Masses", "InternalEnergies", "SmoothingLengths")
INTEGER_FIELDS = ("ParticleIDs", "MaterialIDs", "BodyIDs")
UNIT_ATTRIBUTES = {  # Units attribute: which base unit (swiftsimio wants exactly these five)
    "Unit mass in cgs (U_M)": "M",
    "Unit length in cgs (U_L)": "L",
    "Unit time in cgs (U_t)": "t",
    "Unit current in cgs (U_I)": "I",
    "Unit temperature in cgs (U_T)": "T",
}
MASS, LENGTH, TIME = "Unit mass in cgs (U_M)", "Unit length in cgs (U_L)", "Unit time in cgs (U_t)"
EXPONENT_ATTRIBUTES = ("U_M exponent", "U_L exponent", "U_t exponent", "U_I exponent", "U_T exponent")
PARTICLE_TYPES = 6  # GADGET's and WoMa's count of per-type Header entries; SWIFT reads up to its own count
BOX_MARGIN = 0.1  # an open run's cube: the particles' largest offset from the centre of mass, plus 10%


def snapshot_path(directory: Path, step: int) -> Path:
    return Path(directory) / f"snapshot_{step:04d}.hdf5"


def box_and_shift(
    position: np.ndarray, mass: np.ndarray, smoothing_length: np.ndarray | None = None, least_side: float = 0.0
):
    """An open run's cube side L and the shift that puts the centre of mass at its centre:
    every particle lies in (0, L) after adding the shift (the margin: 10% of the largest
    offset from the centre of mass, plus the largest h).  L is at least least_side."""
    position = np.asarray(position, dtype=np.float64)
    if len(position) == 0:
        return 1.0, np.full(3, 0.5)
    mass = np.asarray(mass, dtype=np.float64)
    with np.errstate(over="ignore", invalid="ignore"):
        total = float(mass.sum())
        # masses that cannot weigh (none positive: a damaged state being written) give the mean
        centre = position.T @ mass / total if total > 0 and math.isfinite(total) else position.mean(axis=0)
        if not np.all(np.isfinite(centre)):
            centre = np.zeros(position.shape[1])
        half = float(np.max(np.abs(position - centre))) * (1.0 + BOX_MARGIN)
        if smoothing_length is not None and len(smoothing_length):
            half += max(float(np.max(smoothing_length)), 0.0)
    if not half > 0 or not math.isfinite(half):
        half = 0.5
    side = max(2.0 * half, float(least_side))
    return side, 0.5 * side - centre


def _unit_attributes(exponents: tuple[int, int, int], cgs: dict[str, float]) -> dict:
    m, l, t = exponents
    factor = cgs[MASS] ** m * cgs[LENGTH] ** l * cgs[TIME] ** t
    expression = " ".join(f"{symbol}^{power}" for symbol, power in (("U_M", m), ("U_L", l), ("U_t", t)) if power)
    return {
        "U_M exponent": np.array([m], np.float32),
        "U_L exponent": np.array([l], np.float32),
        "U_t exponent": np.array([t], np.float32),
        "U_I exponent": np.array([0.0], np.float32),
        "U_T exponent": np.array([0.0], np.float32),
        "a-scale exponent": np.array([0.0], np.float32),
        "h-scale exponent": np.array([0.0], np.float32),
        "Conversion factor to CGS (not including cosmological corrections)": np.array([factor]),
        "Conversion factor to physical CGS (including cosmological corrections)": np.array([factor]),
        "Expression for physical CGS units": expression or "[ - ]",
        "Value stored as physical": np.array([0], np.int32),
        "Property can be converted to comoving": np.array([1], np.int32),
    }


def write_snapshot(
    path: Path,
    arrays: dict[str, np.ndarray],
    *,
    time: float,
    units: Units,
    scene_text: str = "",
    periodic_box: tuple[float, float, float] | None = None,
    open_box: float = 0.0,
) -> Path:
    """Write one snapshot (arrays in id order, names as in kernels.arrays, in the code
    units ``units``).  periodic_box: the box [0, L) of a periodic problem; None: open, in
    a cube of side at least open_box (box_and_shift)."""
    path = Path(path)
    n = len(arrays["mass"])
    position = np.asarray(arrays["position"], dtype=np.float64)
    if periodic_box is not None:
        box, shift = np.asarray(periodic_box, dtype=np.float64), np.zeros(3)
    else:
        side, shift = box_and_shift(position, arrays["mass"], arrays.get("smoothing_length"), open_box)
        box = np.full(3, side)
    cgs = units.cgs()
    counts = np.zeros(PARTICLE_TYPES, dtype=np.uint64)
    counts[0] = n
    with atomic_path(path) as temporary, h5py.File(temporary, "w") as f:
        header = f.create_group("Header")
        header.attrs["Time"] = np.array([float(time)])
        header.attrs["Dimension"] = np.array([3], np.int32)
        header.attrs["BoxSize"] = box
        header.attrs["Shift"] = shift
        header.attrs["NumPart_ThisFile"] = counts.astype(np.int64)
        header.attrs["NumPart_Total"] = (counts & 0xFFFFFFFF).astype(np.uint32)
        header.attrs["NumPart_Total_HighWord"] = (counts >> 32).astype(np.uint32)
        header.attrs["MassTable"] = np.zeros(PARTICLE_TYPES)
        header.attrs["NumFilesPerSnapshot"] = np.array([1], np.int32)
        header.attrs["Flag_Entropy_ICs"] = np.zeros(PARTICLE_TYPES, np.uint32)
        header.attrs["Code"] = "planetsim"
        header.attrs["Scene"] = scene_text
        group = f.create_group("Units")
        for key in UNIT_ATTRIBUTES:
            group.attrs[key] = np.array([float(cgs[key])])
        periodic = np.array([int(periodic_box is not None)], np.int32)
        f.create_group("RuntimePars").attrs["PeriodicBoundariesOn"] = periodic  # read by SWIFT and WoMa
        particles = f.create_group("PartType0")
        for name, field in FIELDS.items():
            if field.array not in arrays:
                continue
            data = np.asarray(arrays[field.array])
            if field.array == "position":
                data = position + shift
            elif field.array == "id":
                data = data.astype(np.uint64)
            elif name in INTEGER_FIELDS:
                data = data.astype(np.int32)
            dataset = particles.create_dataset(name, data=data)
            for key, value in _unit_attributes(field.exponents, cgs).items():
                dataset.attrs[key] = value
            dataset.attrs["Description"] = field.description
            if name in GADGET_ALIASES:
                particles[GADGET_ALIASES[name]] = dataset  # a hard link: no second copy
    return path


# -- reading ---------------------------------------------------------------------------
def _attribute(source: str, group, name: str, default=None):
    if name not in group.attrs:
        return default
    try:
        return np.asarray(group.attrs[name])
    except (OSError, TypeError, ValueError) as error:
        raise SceneError(f"{source}: {group.name.lstrip('/')}/{name} cannot be read ({error})") from None


def _real(dtype) -> bool:
    return np.issubdtype(dtype, np.number) and not np.issubdtype(dtype, np.complexfloating)


def _file_units(source: str, f) -> dict[str, float]:
    """The Units group's cgs values, by base-unit letter (M, L, t; I and T when present)."""
    if "Units" not in f or not isinstance(f["Units"], h5py.Group):
        raise SceneError(f"{source}: no Units group (SWIFT's cgs unit attributes)")
    group = f["Units"]
    found = {}
    for key, letter in UNIT_ATTRIBUTES.items():
        value = _attribute(source, group, key)
        if value is None:
            if letter in "MLt":
                raise SceneError(f"{source}: Units/{key} is missing")
            continue
        number = None
        if value.size == 1 and _real(value.dtype):
            number = float(value.reshape(-1)[0])
        if number is None or not math.isfinite(number) or number <= 0:
            shown = value.tolist() if value.size < 4 else f"array of shape {value.shape}"
            raise SceneError(f"{source}: Units/{key} = {shown!r}: must be one positive finite number (cgs)")
        found[letter] = number
    return found


def _conversion(file_units: dict[str, float], units: Units | None, exponents) -> float:
    """Factor from the file's units to the code units of ``units`` (1 when None)."""
    if units is None:
        return 1.0
    code = units.cgs()
    factor = 1.0
    for letter, key, power in zip("MLt", (MASS, LENGTH, TIME), exponents):
        if power:
            factor *= (file_units[letter] / code[key]) ** power
    return factor


def _check_exponents(source: str, dataset, name: str, expected) -> None:
    """A dataset that states its unit exponents must state the ones its name implies."""
    stated = []
    for key in EXPONENT_ATTRIBUTES:
        value = _attribute(source, dataset, key)
        if value is None:
            return  # WoMa states none: the name says what it is
        if value.size != 1 or not np.issubdtype(value.dtype, np.number) or not np.isfinite(value).all():
            raise SceneError(f"{source}: PartType0/{name} attribute '{key}' = {value.tolist()!r}: must be one number")
        stated.append(float(value.reshape(-1)[0]))
    wanted = [*map(float, expected), 0.0, 0.0]
    if stated != wanted:

        def show(powers) -> str:
            return " ".join(f"{key.split()[0]}^{p:g}" for key, p in zip(EXPONENT_ATTRIBUTES, powers) if p) or "none"

        raise SceneError(f"{source}: PartType0/{name} has units {show(stated)}, expected {show(wanted)}")


def read_snapshot(path: str | Path, units: Units | None = None) -> dict:
    """Read a planetsim snapshot or a SWIFT/WoMa initial-conditions file into particle
    arrays (id order) in the code units of ``units`` (None: the file's own units, no
    conversion).  Returns position, velocity, mass, internal_energy, smoothing_length,
    body_id (zeros when the file has none: has_body_ids says which), material_id (when the file has them), the
    other datasets it finds, time, periodic_box (None for open files) and frame (a line
    for the run log saying how the positions were placed).  SceneError for anything
    malformed."""
    path = Path(path)
    source = f"snapshot '{path}'"
    try:
        f = h5py.File(path, "r")
    except (OSError, ValueError) as error:
        raise SceneError(f"{source}: cannot open as HDF5 ({str(error).splitlines()[0]})") from None
    try:
        with f:
            return _read(source, f, units)
    except (OSError, KeyError, RuntimeError) as error:  # a damaged file found while reading
        raise SceneError(f"{source}: cannot be read ({str(error).splitlines()[0]})") from None


def read_particles(path: str | Path, units: Units, *, centre: bool = False) -> dict:
    """The particles of a SWIFT/WoMa/planetsim file in the code units of ``units``, for a
    builder that uses the file as one body: with centre = True, positions and velocities
    are in the body's centre-of-mass frame."""
    data = read_snapshot(path, units)
    if centre:
        weights = data["mass"] / data["mass"].sum()
        data["position"] = data["position"] - weights @ data["position"]
        data["velocity"] = data["velocity"] - weights @ data["velocity"]
    return data


def _read(source: str, f, units: Units | None) -> dict:
    if "PartType0" not in f or not isinstance(f["PartType0"], h5py.Group):
        raise SceneError(f"{source}: no PartType0 group")
    group = f["PartType0"]
    names = {}
    for name in FIELDS:
        alias = GADGET_ALIASES.get(name)
        if name in group:
            names[name] = name
        elif alias and alias in group:
            names[name] = alias
    missing = [name for name in REQUIRED_ON_READ if name not in names]
    if missing:
        raise SceneError(f"{source}: missing dataset PartType0/{missing[0]}")
    file_units = _file_units(source, f)
    masses = group[names["Masses"]]
    if not isinstance(masses, h5py.Dataset) or masses.ndim != 1 or masses.shape[0] == 0:
        raise SceneError(f"{source}: PartType0/Masses must be a non-empty 1-D array")
    n = masses.shape[0]
    out = {}
    for name, stored in names.items():
        field = FIELDS[name]
        dataset = group[stored]
        if not isinstance(dataset, h5py.Dataset):
            raise SceneError(f"{source}: PartType0/{stored} is not a dataset")
        expected = (n, 3) if field.columns == 3 else (n,)
        if dataset.shape != expected:
            raise SceneError(f"{source}: PartType0/{stored} has shape {dataset.shape}, expected {expected}")
        if not _real(dataset.dtype):
            raise SceneError(f"{source}: PartType0/{stored} has non-numeric type {dataset.dtype}")
        data = dataset[()]
        if name in INTEGER_FIELDS:
            if not np.issubdtype(data.dtype, np.integer):
                raise SceneError(f"{source}: PartType0/{stored} has type {data.dtype}, expected integers")
            out[field.array] = data
            continue
        _check_exponents(source, dataset, stored, field.exponents)
        data = np.asarray(data, dtype=np.float64)
        if not np.all(np.isfinite(data)):
            bad = np.flatnonzero(~np.isfinite(data.reshape(n, -1)).all(axis=1))
            raise SceneError(
                f"{source}: PartType0/{stored} contains non-finite values ({len(bad)} of {n} particles, the first at row {bad[0]})"
            )
        factor = _conversion(file_units, units, field.exponents)
        out[field.array] = data * factor if factor != 1.0 else data
    for name, array in (("Masses", "mass"), ("SmoothingLengths", "smoothing_length")):
        bad = np.flatnonzero(~(out[array] > 0))
        if len(bad):
            raise SceneError(
                f"{source}: PartType0/{names[name]} must all be > 0 ({len(bad)} of {n} are not; row {bad[0]} = {out[array][bad[0]]:g})"
            )
    header = f["Header"] if "Header" in f and isinstance(f["Header"], h5py.Group) else None
    time = _header_number(source, header, "Time", 0.0) * _conversion(file_units, units, (0, 0, 1))
    length = _conversion(file_units, units, (0, 1, 0))
    box = _header_vector(source, header, "BoxSize")
    shift = _header_vector(source, header, "Shift")
    periodic = False
    if "RuntimePars" in f and isinstance(f["RuntimePars"], h5py.Group):
        flag = _attribute(source, f["RuntimePars"], "PeriodicBoundariesOn")
        periodic = flag is not None and flag.size >= 1 and bool(np.asarray(flag).reshape(-1)[0])
    position = out["position"]
    periodic_box = None
    if periodic:
        if box is None or not np.all(box > 0):
            raise SceneError(f"{source}: Header/BoxSize must be three positive lengths in a periodic file")
        periodic_box = tuple(float(b) * length for b in box)
        wrapped = np.mod(position, periodic_box)
        out["position"] = np.where(wrapped >= periodic_box, 0.0, wrapped)  # x = -tiny wraps to L: put it at 0
        frame = f"periodic box {' x '.join(f'{b:g}' for b in periodic_box)}"
    elif shift is not None:
        out["position"] = position - shift * length
        frame = f"positions less Header/Shift ({', '.join(f'{s:.6g}' for s in shift * length)})"
    elif box is not None and np.all(box > 0) and np.all(position >= 0) and np.all(position <= box * length):
        weights = out["mass"] / out["mass"].sum()
        out["position"] = position - weights @ position
        frame = "box-shifted file without Header/Shift: positions put in the centre-of-mass frame"
    else:
        frame = "positions as stored"
    order = np.argsort(out["id"], kind="stable") if "id" in out else np.arange(n)
    result = {name: data[order] for name, data in out.items()}
    if "material_id" in result:
        result["material_id"] = result["material_id"].astype(np.int32)
    result["has_body_ids"] = "body_id" in result  # without them, every particle is put in body 0
    result["body_id"] = result["body_id"].astype(np.int32) if "body_id" in result else np.zeros(n, np.int32)
    result["time"] = time
    result["periodic_box"] = periodic_box
    result["frame"] = frame
    return result


def _header_number(source: str, header, name: str, default: float) -> float:
    value = None if header is None else _attribute(source, header, name)
    if value is None:
        return default
    if value.size != 1 or not np.issubdtype(value.dtype, np.number) or not np.isfinite(value).all():
        raise SceneError(f"{source}: Header/{name} = {value.tolist()!r}: must be one finite number")
    return float(value.reshape(-1)[0])


def _header_vector(source: str, header, name: str) -> np.ndarray | None:
    value = None if header is None else _attribute(source, header, name)
    if value is None:
        return None
    if not np.issubdtype(value.dtype, np.number) or value.size not in (1, 3) or not np.isfinite(value).all():
        raise SceneError(f"{source}: Header/{name} = {value.tolist()!r}: must be 3 finite numbers")
    return np.broadcast_to(np.asarray(value, dtype=np.float64).reshape(-1), (3,)).copy()
