"""How much memory a run will take, estimated from its scene before anything is built, and
how much this machine can give; ``check`` refuses a scene that would not fit.

``estimate(scene)`` adds up the peak resident set of one process: a fixed base (the
interpreter with numpy, Taichi, Rerun and h5py imported, the Taichi runtime started and the
transient of compiling its kernels on a first run) and, for each particle, the bytes of the
stages the scene runs: the particle state (the backend's arrays, the copies a failed step
is rolled back to, the initial conditions the run keeps, the sort's and the snapshot's host
arrays), the hydrodynamics (neighbour grid, density and force work arrays, partner
pairs), the Taichi backend's neighbour list (while it fits), gravity (tree, fast multipole
or direct sum), individual time steps, the settling of built planets, and the recording.
The particle count comes from the scene's own keys, or from an HDF5 file's header: nothing
is allocated in proportion to it, so an estimate takes milliseconds at any count.

The coefficients are fitted to the peak RSS of real runs (``benchmarks/memory_estimate.py``
measures them; its table is in benchmarks/RESULTS.md) and rounded up, so that the estimate
is an upper bound that is not wasteful: within about 1.5 times the measured peak from 1e5
particles on, where the base no longer dominates.  They were measured on the CPU; for
``run.device = "cuda"`` the same sum is an upper bound on the host's share.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .scene import Scene
from .vocabulary import SceneError

GB = 1e9  # the unit of the figures in messages [bytes]

# -- the model's coefficients, fitted to measured peaks (benchmarks/RESULTS.md) and rounded up --
BASE_BYTES = 260e6
"""One process with nothing to simulate [bytes]: the interpreter, numpy, Taichi, Rerun and
h5py imported and the Taichi runtime started."""
COMPILE_BYTES = 80e6
"""The transient of compiling the kernels that are not in Taichi's offline cache yet (a new
machine, precision or stage) [bytes].  Counted always: kernels compile at their first call,
when the particle arrays are already there, so it lands on top of them."""
INDIVIDUAL_COMPILE_BYTES = 90e6
"""Individual time steps compile many more kernels (drift, limiter, active-only passes) [bytes]."""
MPI_BYTES = 30e6
"""mpi4py and MPICH in each rank [bytes]."""


@dataclass(frozen=True)
class PerParticle:
    """Bytes per particle of one stage: a part that does not depend on the precision, and
    a number of floating-point words (4 bytes each at f32, 8 at f64)."""

    fixed_bytes: float
    real_words: float = 0.0

    def bytes_at(self, real_bytes: int) -> float:
        return self.fixed_bytes + self.real_words * real_bytes


STATE = PerParticle(180.0, 100.0)
"""Every run: the backend's particle arrays and the copies a failed step is rolled back to,
the initial conditions the run keeps (float64), the sort's keys and the output's host arrays."""
HYDRO = PerParticle(190.0)
"""The neighbour grid, the density and force passes' work arrays and their partner pairs."""
GRAVITY = {"tree": PerParticle(150.0, 3.0), "fmm": PerParticle(880.0), "direct": PerParticle(0.0)}
INDIVIDUAL = PerParticle(40.0, 1.0)
"""Individual time steps: the bins, the active flags, the limiter's and the drift's inputs."""
SETTLING = PerParticle(380.0, 85.0)
"""Per particle of the largest built body of a planets scene with settle_crossings > 0: its
settling run alone is a whole simulation, part of whose memory stays with the process."""
RECORDING = PerParticle(130.0)
RECORDING_BYTES = 40e6  # the recording's batch of rows (32 MiB, viewer/recording.py) and Rerun's own
INTERFACE_DENSITY = PerParticle(4.0, 1.0)  # its corrected densities and flags

# The Taichi backend's neighbour list (kernels/taichi/__init__.py, NEIGHBOUR_LIST_CAPACITY and
# NEIGHBOUR_LIST_BYTES; a test checks these against it): int32 slots for each particle, kept
# while the list fits and the box is open.  Not imported from there: that imports Taichi.
NEIGHBOUR_LIST_CAPACITY = 64
NEIGHBOUR_LIST_BYTES = 1 << 30

# Other backends.  Warp on the CPU, as a whole (state, grid, tree and its walk groups'
# interaction lists; measured with hydro and the tree, at f32).  The reference backend
# holds numpy arrays like the state above, and its brute-force passes pair arrays of
# REFERENCE_CHUNK_ELEMENTS (kernels/reference: CHUNK_ELEMENTS), or of one row of n pairs
# when n is larger: O(n) memory but O(n^2) time, so it is for a few thousand particles.
WARP_BYTES = 140e6  # warp's runtime and module compiles, on top of BASE_BYTES
WARP = PerParticle(1200.0, 100.0)
REFERENCE_CHUNK_ELEMENTS = 1_000_000
REFERENCE_PAIR_WORDS = 4  # float64 pair arrays of one chunk alive at once

# MPI, run.decomposition = domains, kept simple: a rank's own particles are at most
# DOMAIN_IMBALANCE times its share n / P, plus a halo of HALO_LAYERS particle layers on each
# face of a cube holding that share; each of them costs DOMAIN_FACTOR times what a particle
# costs in one process (the halo exchanges' buffers, the locally essential tree, the local
# backends grown for the largest count they held); and every rank keeps the initial
# conditions of all n particles, rank 0 the output's gathered arrays (GLOBAL_COPIES).
DOMAIN_IMBALANCE = 1.5
HALO_LAYERS = 3
DOMAIN_FACTOR = 2.0
GLOBAL_COPIES = PerParticle(170.0, 24.0)


@dataclass(frozen=True)
class MemoryEstimate:
    """A run's peak resident memory in one process (under MPI: the busiest rank)."""

    particles: int
    peak_bytes: int
    breakdown: dict[str, int] = field(default_factory=dict)  # part -> bytes, summing to peak_bytes
    ranks: int = 1
    count_key: str = "initial_conditions.particles"  # the scene key that sets the particle count
    count_value: str = ""  # that key's value as the scene gives it

    def describe(self) -> str:
        """One line: the total, then its parts, largest first."""
        where = f" per rank of {self.ranks}" if self.ranks > 1 else ""
        parts = ", ".join(
            f"{name} {value / GB:.3g}"
            for name, value in sorted(self.breakdown.items(), key=lambda item: -item[1])
            if value > 0
        )
        return f"memory: about {self.peak_bytes / GB:.3g} GB{where} for {self.particles} particles ({parts} GB)"


# -- particle counts, per initial-conditions type, from the scene's keys alone ---------------
def _axis_count(lower: float, upper: float, spacing: float) -> int:
    """len(np.arange(lower + spacing / 2, upper, spacing)), the points of one axis of
    sim.initial_conditions.cubic_lattice, without making them."""
    start = lower + 0.5 * spacing
    return max(0, math.ceil((upper - start) / spacing))


def _lattice_count(lower, upper, spacing: float) -> int:
    return math.prod(_axis_count(lo, hi, spacing) for lo, hi in zip(lower, upper))


EXACT_SPHERE_AXIS = 1000  # the Noh sphere is counted point by point up to this many per axis


def _sphere_count(radius: float, spacing: float) -> int:
    """The points of a cubic lattice over [-radius, radius)^3 inside the sphere (sim/
    problems/noh.py): counted row by row while the axis is short, O(axis^2) time and
    O(axis) memory; beyond that the sphere's volume in lattice cells."""
    axis_count = _axis_count(-radius, radius, spacing)
    if axis_count > EXACT_SPHERE_AXIS:
        return round(4.0 / 3.0 * math.pi * (radius / spacing) ** 3)
    axis = np.arange(-radius + 0.5 * spacing, radius, spacing)
    z_squared = np.sort(axis * axis)
    total = 0
    for x in axis:
        room = radius * radius - x * x - axis * axis  # for z^2, at each y
        total += int(np.searchsorted(z_squared, room, side="left").sum())
    return total


def _snapshot_count(path: str) -> int:
    """The particles of an HDF5 snapshot or initial-conditions file: the length of
    PartType0/Masses, or Header/NumPart_Total (with its high word); nothing is read but
    the shape and the header."""
    import h5py

    source = f"snapshot '{path}'"
    try:
        with h5py.File(path, "r") as f:
            group = f.get("PartType0")
            if isinstance(group, h5py.Group) and isinstance(group.get("Masses"), h5py.Dataset):
                return int(group["Masses"].shape[0])
            header = f.get("Header")
            if isinstance(header, h5py.Group) and "NumPart_Total" in header.attrs:
                low = np.asarray(header.attrs["NumPart_Total"], dtype=np.uint64).reshape(-1)
                high = np.asarray(header.attrs.get("NumPart_Total_HighWord", [0]), dtype=np.uint64).reshape(-1)
                return int(low[0]) + (int(high[0]) << 32)
    except (OSError, ValueError) as error:
        raise SceneError(f"{source}: cannot open as HDF5 ({str(error).splitlines()[0]})") from None
    raise SceneError(f"{source}: no PartType0/Masses dataset and no Header/NumPart_Total")


def _planets_count(scene: Scene) -> tuple[int, int]:
    """The particles of a planets scene and those of its largest built (settled) body."""
    ic = scene.initial_conditions
    bodies = [body for body in (ic.target, ic.impactor) if body is not None]
    built_mass = sum(body["mass"] for body in bodies if not body["file"])
    total = largest_built = 0
    for body in bodies:
        if body["file"]:
            total += _snapshot_count(body["file"])
        else:
            n = max(1, round(ic.particles * body["mass"] / built_mass))  # as sim/problems/planets.py splits
            total += n
            largest_built = max(largest_built, n)
    return total, largest_built


def _shock_tube_count(ic) -> int:
    spacing_right = ic.spacing * (ic.left_density / ic.right_density) ** (1.0 / 3.0)
    left = _lattice_count((0, 0, 0), (ic.half_length, ic.width, ic.width), ic.spacing)
    right = _lattice_count((ic.half_length, 0, 0), (2 * ic.half_length, ic.width, ic.width), spacing_right)
    return left + right


def _square_count(ic) -> int:
    from .problems.square import geometry

    g = geometry(ic)
    centre = 0.5 * ic.box_size
    low, high = centre - 0.5 * ic.cube_size, centre + 0.5 * ic.cube_size
    per_axis = _axis_count(0, ic.box_size, g.spacing)
    start = 0.5 * g.spacing  # the outer lattice's points inside [low, high] on one axis are cut out
    inside = max(0, math.floor((high - start) / g.spacing) - math.ceil((low - start) / g.spacing) + 1)
    return _lattice_count((low,) * 3, (high,) * 3, g.inner_spacing) + per_axis**3 - inside**3


def _interface_count(scene: Scene) -> int:
    from .problems.interface import slabs

    s = slabs(scene)
    width = s.box[1]
    left = _lattice_count((0, 0, 0), (s.slab_length, width, width), s.spacing_left)
    return left + _lattice_count((s.slab_length, 0, 0), (s.box[0], width, width), s.spacing_right)


EXACT_KH_RESOLUTION = 4096  # the Kelvin-Helmholtz layers are planned one by one up to this


def _kelvin_helmholtz_count(ic) -> int:
    """Twice the particles of the lower half's layers (sim/problems/kelvin_helmholtz.py);
    beyond EXACT_KH_RESOLUTION the box's mass over the nominal particle mass, which the
    layers approach from above as the resolution grows (0.05% at 1024)."""
    from .problems import kelvin_helmholtz

    depth = ic.layers / ic.resolution
    if ic.resolution <= EXACT_KH_RESOLUTION:
        _, counts, _ = kelvin_helmholtz.layer_plan(ic, depth)
        return 2 * sum(nx * nz for nx, nz in counts)
    half_column = float(kelvin_helmholtz.column_mass(0.5, ic))
    return math.ceil(1.001 * 2.0 * half_column * depth * ic.resolution**3 / ic.outer_density)


def _gresho_count(ic) -> int:
    spacing = 1.0 / ic.resolution
    return _lattice_count((0, 0, 0), (1.0, 1.0, ic.layers * spacing), spacing)


def _shown(value) -> str:
    return repr(value) if isinstance(value, str) else str(value)


def particle_count(scene: Scene) -> tuple[int, str, str]:
    """The particles the scene's initial conditions will have, the key that sets that
    count and its value as written; from the keys alone (a file's header for snapshots).
    SceneError for a snapshot file that cannot be read."""
    ic = scene.initial_conditions
    kind = ic.type
    if kind in ("impact", "toy_star", "plummer", "evrard"):
        return ic.particles, "initial_conditions.particles", _shown(ic.particles)
    if kind == "polytrope":
        return (
            ic.particles + (1 if ic.escaper_distance > 0 else 0),
            "initial_conditions.particles",
            _shown(ic.particles),
        )
    if kind == "planets":
        return _planets_count(scene)[0], "initial_conditions.particles", _shown(ic.particles)
    if kind == "snapshot":
        return _snapshot_count(ic.file), "initial_conditions.file", _shown(ic.file)
    if kind == "particles":
        return len(ic.positions), "initial_conditions.positions", f"[{len(ic.positions)} positions]"
    if kind == "sedov":
        count = _lattice_count((0, 0, 0), (ic.box_size,) * 3, ic.box_size / ic.resolution)
        return count, "initial_conditions.resolution", _shown(ic.resolution)
    if kind == "noh":
        return _sphere_count(ic.radius, ic.spacing), "initial_conditions.spacing", _shown(ic.spacing)
    if kind == "shock_tube":
        return _shock_tube_count(ic), "initial_conditions.spacing", _shown(ic.spacing)
    if kind == "square":
        return _square_count(ic), "initial_conditions.resolution", _shown(ic.resolution)
    if kind == "interface":
        return _interface_count(scene), "initial_conditions.resolution", _shown(ic.resolution)
    if kind == "gresho":
        return _gresho_count(ic), "initial_conditions.resolution", _shown(ic.resolution)
    if kind == "kelvin_helmholtz":
        return _kelvin_helmholtz_count(ic), "initial_conditions.resolution", _shown(ic.resolution)
    if kind == "kelvin_helmholtz_planetary":
        from .problems import kelvin_helmholtz_planetary

        count = kelvin_helmholtz_planetary.lattices(ic).particles
        return count, "initial_conditions.resolution", _shown(ic.resolution)
    if kind == "rayleigh_taylor":
        from .problems import rayleigh_taylor

        return rayleigh_taylor.lattices(ic).particles, "initial_conditions.resolution", _shown(ic.resolution)
    raise NotImplementedError(f"sim.memory.particle_count has no rule for initial_conditions.type = {kind!r}")


# -- the estimate -----------------------------------------------------------------------------
def _periodic(scene: Scene) -> bool:
    """The initial conditions are a periodic box (the Taichi backend keeps no neighbour list
    there).  A snapshot may be one too; it is counted as open, the larger estimate."""
    from .problems import PROBLEMS

    return scene.initial_conditions.type != "snapshot" and PROBLEMS[scene.initial_conditions.type].periodic


def own_particles(n: int, ranks: int) -> int:
    """The particles a rank of a domain decomposition holds at most: DOMAIN_IMBALANCE times
    its share, and a halo of HALO_LAYERS layers on each face of a cube of that share."""
    if ranks <= 1:
        return n
    share = n / ranks
    return min(n, math.ceil(DOMAIN_IMBALANCE * share + 6 * HALO_LAYERS * share ** (2.0 / 3.0)))


def estimate(scene: Scene, ranks: int = 1, *, recording: bool = True) -> MemoryEstimate:
    """The peak resident memory of one process of the scene's run [bytes], from the scene
    alone (nothing is built: the particle count comes from its keys or a file's header).

    ``ranks``: MPI processes of the run.  With run.decomposition = replicated every rank
    holds every particle, as one process does.  With domains (auto) the figure is for
    rank 0, the busiest: its own particles (at most 1.5 times its share n / P, plus a halo
    of three particle layers on each face of its domain, each at twice the one-process
    cost for the exchanges' buffers), the initial conditions of all n, which every rank
    builds, and the outputs' arrays of all n, which rank 0 gathers.  That part is a simple
    upper bound, not a model of the cut: a clumpy scene's halo may be larger.
    ``recording``: the run writes or streams a Rerun recording (the default run does)."""
    n, count_key, count_value = particle_count(scene)
    run = scene.run
    real_bytes = 4 if run.precision == "f32" else 8
    decomposition = ("domains" if run.decomposition == "auto" else run.decomposition) if ranks > 1 else None
    own = own_particles(n, ranks) if decomposition == "domains" else n
    factor = DOMAIN_FACTOR if decomposition == "domains" else 1.0
    method = scene.gravity.method if scene.gravity.enabled else None
    individual = scene.timestep.individual

    parts: dict[str, float] = {"base": BASE_BYTES + COMPILE_BYTES}
    if individual:
        parts["base"] += INDIVIDUAL_COMPILE_BYTES
    if ranks > 1:
        parts["base"] += MPI_BYTES
    per_own = STATE.bytes_at(real_bytes)
    stages: dict[str, float] = {}  # bytes per own particle of each stage beyond the state
    if run.backend == "warp":
        parts["base"] += WARP_BYTES
        per_own = WARP.bytes_at(real_bytes)
    if scene.hydro.enabled and run.backend != "warp":
        stages["hydrodynamics"] = HYDRO.bytes_at(real_bytes)
        if scene.hydro.interface_density:
            stages["hydrodynamics"] += INTERFACE_DENSITY.bytes_at(real_bytes)
        list_bytes = own * NEIGHBOUR_LIST_CAPACITY * 4
        if run.backend == "taichi" and list_bytes <= NEIGHBOUR_LIST_BYTES and not _periodic(scene):
            stages["neighbour list"] = NEIGHBOUR_LIST_CAPACITY * 4
    if method is not None and run.backend != "warp":
        stages[f"gravity ({method})"] = GRAVITY[method].bytes_at(real_bytes)
    if individual:
        stages["individual time steps"] = INDIVIDUAL.bytes_at(real_bytes)

    parts["particle state"] = factor * per_own * own
    if own < n:  # the initial conditions every rank builds, the outputs rank 0 gathers
        parts["other ranks' particles"] = GLOBAL_COPIES.bytes_at(real_bytes) * (n - own)
    for name, per_particle in stages.items():
        parts[name] = factor * per_particle * own
    if run.backend == "reference":
        parts["pair arrays"] = REFERENCE_PAIR_WORDS * 8 * max(REFERENCE_CHUNK_ELEMENTS, n)
    if scene.initial_conditions.type == "planets" and scene.initial_conditions.settle_crossings > 0:
        largest_built = _planets_count(scene)[1]
        parts["settling"] = factor * SETTLING.bytes_at(real_bytes) * largest_built * own / max(n, 1)
    if recording:
        parts["recording"] = RECORDING_BYTES + RECORDING.bytes_at(real_bytes) * n  # rank 0 logs every particle
    breakdown = {name: math.ceil(value) for name, value in parts.items()}
    return MemoryEstimate(n, sum(breakdown.values()), breakdown, ranks, count_key, count_value)


# -- what this machine can give ---------------------------------------------------------------
UNLIMITED = 1 << 60  # cgroup v1 writes "no limit" as a number near 2^63


def _read_text(path: Path) -> str | None:
    try:
        return path.read_text()
    except OSError:
        return None


def _stat_value(text: str | None, *names: str) -> int:
    """The first of names found in a memory.stat ("name value" lines); 0 if none is."""
    values = dict(line.split()[:2] for line in (text or "").splitlines() if len(line.split()) >= 2)
    for name in names:
        if name in values and values[name].isdigit():
            return int(values[name])
    return 0


def mem_available(proc_root: str | Path = "/proc") -> int | None:
    """MemAvailable of /proc/meminfo [bytes] (kernels before 3.14 lack it: MemFree +
    Buffers + Cached); None if there is no meminfo (not Linux)."""
    text = _read_text(Path(proc_root) / "meminfo")
    if text is None:
        return None
    fields = {}
    for line in text.splitlines():
        name, _, rest = line.partition(":")
        if rest.split() and rest.split()[0].isdigit():
            fields[name] = int(rest.split()[0]) * 1024  # kB
    if "MemAvailable" in fields:
        return fields["MemAvailable"]
    return sum(fields.get(name, 0) for name in ("MemFree", "Buffers", "Cached"))


def _physical_memory() -> int | None:
    try:
        return os.sysconf("SC_PHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
    except (ValueError, OSError, AttributeError):
        return None


def _cgroup_folders(mount: Path, path: str) -> list[Path]:
    """The folders of a cgroup and its ancestors under a mount, innermost first.  Inside a
    container the path /proc/self/cgroup names may lie above the mount's root (which is
    then the container's own cgroup): only the folders that exist are returned."""
    parts = [part for part in path.strip("/").split("/") if part and part != ".."]
    folders = [mount.joinpath(*parts[:depth]) for depth in range(len(parts), -1, -1)]
    return [folder for folder in folders if folder.is_dir()]


def cgroup_room(proc_root: str | Path = "/proc", sys_root: str | Path = "/sys") -> tuple[int, str] | None:
    """The memory this process's cgroups leave it [bytes] and the file that sets the
    tightest limit, or None without a limit.  For each of its cgroups and their ancestors:
    cgroup v2 memory.max minus memory.current, cgroup v1 memory.limit_in_bytes minus
    memory.usage_in_bytes; the page cache's inactive files (memory.stat) count as free,
    since the kernel drops them before it runs out."""
    text = _read_text(Path(proc_root) / "self" / "cgroup")
    if text is None:
        return None
    cgroup_root = Path(sys_root) / "fs" / "cgroup"
    rooms: list[tuple[int, str]] = []
    for line in text.splitlines():
        hierarchy, _, rest = line.partition(":")
        controllers, _, path = rest.partition(":")
        if hierarchy == "0" and controllers == "":  # cgroup v2: unified, or beside v1 (hybrid)
            mount = next(
                (m for m in (cgroup_root, cgroup_root / "unified") if (m / "cgroup.controllers").is_file()), None
            )
            for folder in _cgroup_folders(mount, path) if mount else []:
                limit = (_read_text(folder / "memory.max") or "").strip()
                usage = (_read_text(folder / "memory.current") or "").strip()
                if limit.isdigit() and usage.isdigit():
                    inactive = _stat_value(_read_text(folder / "memory.stat"), "inactive_file")
                    rooms.append((int(limit) - max(0, int(usage) - inactive), "cgroup v2 memory.max"))
        elif "memory" in controllers.split(","):  # cgroup v1
            for folder in _cgroup_folders(cgroup_root / "memory", path):
                limit = (_read_text(folder / "memory.limit_in_bytes") or "").strip()
                usage = (_read_text(folder / "memory.usage_in_bytes") or "").strip()
                if limit.isdigit() and usage.isdigit() and int(limit) < UNLIMITED:
                    stat = _read_text(folder / "memory.stat")
                    inactive = _stat_value(stat, "total_inactive_file", "inactive_file")
                    rooms.append((int(limit) - max(0, int(usage) - inactive), "cgroup v1 memory.limit_in_bytes"))
    return min(rooms) if rooms else None


def available_bytes(proc_root: str | Path = "/proc", sys_root: str | Path = "/sys") -> tuple[int, str]:
    """What this machine can give a run now [bytes], and which figure bound it:
    "MemAvailable" (/proc/meminfo), or the cgroup file whose limit is tighter (cgroup_room);
    without a meminfo (not Linux) the "physical memory", or "unknown" (0 bytes) if even that
    cannot be read.  The roots are parameters so that tests can point them at fake files."""
    available, source = mem_available(proc_root), "MemAvailable"
    if available is None:
        available, source = _physical_memory(), "physical memory"
    room = cgroup_room(proc_root, sys_root)
    if room is not None and (available is None or room[0] < available):
        available, source = room
    if available is None:
        return 0, "unknown"
    return max(0, available), source


def check(
    scene: Scene,
    ranks: int = 1,
    ranks_on_node: int = 1,
    *,
    recording: bool = True,
    proc_root: str | Path = "/proc",
    sys_root: str | Path = "/sys",
) -> MemoryEstimate:
    """The scene's estimate, if this node can hold ``ranks_on_node`` processes of it (each
    counted at the busiest rank's figure) or what it can hold is unknown; else SceneError,
    one line with both figures, the key that sets the particle count and what to do."""
    result = estimate(scene, ranks, recording=recording)
    needed = result.peak_bytes * ranks_on_node
    available, source = available_bytes(proc_root, sys_root)
    if needed <= available or source == "unknown":  # nothing to compare with: let the run try
        return result
    each = f" ({result.peak_bytes / GB:.3g} GB for each of its {ranks_on_node} ranks here)" if ranks_on_node > 1 else ""
    replicated = ranks > 1 and scene.run.decomposition == "replicated"
    spread = (
        'set run.decomposition = "domains" (replicated ranks each hold every particle)'
        if replicated
        else "spread the run over processes (mpiexec -n P planetsim run ...)"
    )
    raise SceneError(
        f"{result.count_key} = {result.count_value}: the run needs about {needed / GB:.3g} GB of memory{each} and "
        f"this machine has {available / GB:.3g} GB available ({source}); use fewer particles, {spread}, "
        "or add --force to run anyway"
    )


# -- measuring (benchmarks/memory_estimate.py, tests/test_memory.py) --------------------------
@dataclass(frozen=True)
class Measured:
    peak_bytes: int  # the process's peak resident set (ru_maxrss of the child)
    wall_s: float
    returncode: int
    output: str  # stdout and stderr, the last 4000 characters


def measure_run(
    scene_path: str | Path,
    overrides: list[str] = (),
    *,
    steps: int = 2,
    recording: bool = False,
    ranks: int = 1,
    out_dir: str | Path | None = None,
    env: dict[str, str] | None = None,
    cwd: str | Path | None = None,
) -> Measured:
    """Run ``planetsim run SCENE --steps N --quiet [--no-recording] --set ...`` in a child
    process (under ``mpiexec -n ranks`` from this interpreter's folder for ranks > 1) and
    return its peak resident set, read from the rusage of that child alone (os.wait4, in a
    small launcher process), so several measurements in one process do not mix; under
    mpiexec it is the largest rank's (the rusage of a process covers the descendants it
    waited for)."""
    import subprocess
    import sys
    import tempfile
    import time

    with tempfile.TemporaryDirectory(prefix="planetsim-memory-") as scratch:
        out = Path(out_dir) if out_dir is not None else Path(scratch) / "run"
        command = [sys.executable, "-m", "sim", "run", str(scene_path), "--out", str(out), "--steps", str(steps)]
        command += ["--quiet"] + ([] if recording else ["--no-recording"])
        for override in overrides:
            command += ["--set", override]
        if ranks > 1:
            command = [str(Path(sys.executable).parent / "mpiexec"), "-n", str(ranks), *command]
        # A child's peak resident set counts what it shared with its parent when forked, so
        # a large caller (a test worker) would inflate it: the run is forked from a small
        # launcher process instead, which reports the run's own peak.
        report = Path(scratch) / "peak"
        launcher = [sys.executable, "-c", _LAUNCHER, str(report), *command]
        started = time.perf_counter()
        child = subprocess.run(
            launcher,
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            cwd=cwd,
            env={**os.environ, **(env or {})},
            check=False,
        )
        output = child.stdout.decode(errors="replace")
        peak = int(report.read_text()) if report.exists() else 0
        return Measured(peak * 1024, time.perf_counter() - started, child.returncode, output[-4000:])


# run argv[2:], then write its peak resident set (ru_maxrss, KiB) to the file argv[1]
_LAUNCHER = (
    "import os, subprocess, sys; child = subprocess.Popen(sys.argv[2:]); _, status, usage = os.wait4(child.pid, 0); "
    "open(sys.argv[1], 'w').write(str(usage.ru_maxrss)); sys.exit(os.waitstatus_to_exitcode(status))"
)
