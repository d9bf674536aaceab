"""Grid binning on the Morton curve: keys, sort, reorder, and the multi-level cell tables.

Particles are sorted by their 63-bit Morton key (see :mod:`kernels.keys`).  A grid cell of
side 2^k lattice units is then one contiguous range of particles, for every k, so one sort
serves grids of every resolution.  The neighbour search keeps a hash table of occupied
cells (cell key -> particle range) for a few levels k, and each particle scans the level
whose cells match its own search radius: a dense core with small h and a thin atmosphere
with h ten times larger are both searched with about the same candidates per neighbour.

Hash tables are built serially in key order, so their content is deterministic.
"""

import numpy as np
import taichi as ti

from ..keys import LATTICE_SIZE, KeyBox
from ..layout import CELL_SIDE_FACTOR, LEVELS_METADATA_SIZE, grid_levels, table_layout
from .blocks import BLOCK, block_count, block_end
from .types import Doubles, Ints, Keys, Ranges, Reals, Vectors, packed

EMPTY = 0xFFFFFFFFFFFFFFFF  # never a cell key: keys use 63 bits
HASH_MULTIPLIER = 0x9E3779B97F4A7C15  # 2^64 / golden ratio (Fibonacci hashing)

# The SPH passes scan the candidates of the grid cells and copy the index of each true
# neighbour, without a branch, into a local buffer of this many; the buffer's pair terms are
# then summed in a loop of their own.  That loop has no branch, atomic or max reduction
# (an atomic or a max stops LLVM 15, Taichi 1.7's compiler, from vectorising it: checked in
# the generated IR), so it runs 8 neighbours at a time (f32) and only over true neighbours,
# where a loop over all candidates does the terms' work for every candidate (about 8 of 9
# are outside the support).
NEIGHBOUR_BATCH = 64

# centre and reach: the search sphere in lattice units (f64), for skipping cells outside it
SearchBox = ti.types.struct(
    level=ti.i32, lo=ti.math.ivec3, n=ti.math.ivec3, centre=ti.types.vector(3, ti.f64), reach=ti.f64
)


@ti.func
def spread_bits(v):
    """Two zero bits between each of the low 21 bits of v."""
    b = ti.cast(v, ti.u64) & ti.u64(0x1FFFFF)
    b = (b | (b << ti.u64(32))) & ti.u64(0x1F00000000FFFF)
    b = (b | (b << ti.u64(16))) & ti.u64(0x1F0000FF0000FF)
    b = (b | (b << ti.u64(8))) & ti.u64(0x100F00F00F00F00F)
    b = (b | (b << ti.u64(4))) & ti.u64(0x10C30C30C30C30C3)
    b = (b | (b << ti.u64(2))) & ti.u64(0x1249249249249249)
    return b


@ti.func
def compact_bits(b):
    """Inverse of spread_bits: every third bit of b, packed."""
    b = b & ti.u64(0x1249249249249249)
    b = (b ^ (b >> ti.u64(2))) & ti.u64(0x10C30C30C30C30C3)
    b = (b ^ (b >> ti.u64(4))) & ti.u64(0x100F00F00F00F00F)
    b = (b ^ (b >> ti.u64(8))) & ti.u64(0x1F0000FF0000FF)
    b = (b ^ (b >> ti.u64(16))) & ti.u64(0x1F00000000FFFF)
    b = (b ^ (b >> ti.u64(32))) & ti.u64(0x1FFFFF)
    return ti.cast(b, ti.i32)


@ti.func
def unmorton(key):
    """Lattice coordinates of a key."""
    return ti.math.ivec3(compact_bits(key), compact_bits(key >> ti.u64(1)), compact_bits(key >> ti.u64(2)))


@ti.func
def morton(c):
    return spread_bits(c.x) | (spread_bits(c.y) << ti.u64(1)) | (spread_bits(c.z) << ti.u64(2))


@ti.func
def lattice(x, grid_meta: ti.template()):
    """Lattice coordinates of x, clamped into the key box; computed in f64 so that every
    backend agrees bit for bit (grid_meta = origin x, y, z, scale)."""
    origin = ti.Vector([grid_meta[0], grid_meta[1], grid_meta[2]], dt=ti.f64)
    q = ti.floor((ti.cast(x, ti.f64) - origin) * grid_meta[3])
    q = ti.math.clamp(q, 0.0, ti.f64(LATTICE_SIZE - 1.0))
    return ti.cast(q, ti.i32)


@ti.kernel
def bounding_box(position: Vectors, out: Doubles):
    """out[6 b : 6 b + 6] = lower and upper corner of block b of the particles (blocks.py)."""
    n = position.shape[0]
    for block in range(block_count(n)):
        lower = ti.Vector([ti.math.inf] * 3, dt=ti.f64)
        upper = -lower
        for i in range(block * BLOCK, block_end(block, n)):
            x = ti.cast(position[i], ti.f64)
            lower = ti.min(lower, x)
            upper = ti.max(upper, x)
        for d in ti.static(range(3)):
            out[6 * block + d] = lower[d]
            out[6 * block + 3 + d] = upper[d]


@ti.kernel
def compute_keys(
    position: Vectors,
    keys: Keys,
    grid_meta: Doubles,
):
    for i in position:
        keys[i] = morton(lattice(position[i], grid_meta))


@ti.kernel
def split_coordinates(position: Vectors, coordinate_x: Reals, coordinate_y: Reals, coordinate_z: Reals):
    for i in position:
        coordinate_x[i] = position[i][0]
        coordinate_y[i] = position[i][1]
        coordinate_z[i] = position[i][2]


@ti.kernel
def gather(src: ti.types.ndarray(), dst: ti.types.ndarray(), order: Ints):
    for i in order:
        dst[i] = src[order[i]]


@ti.kernel
def count_cells(keys: Keys, counts: Ints, levels: ti.i32, level_lo: ti.i32):
    """counts[b levels + l] = cells of level level_lo + l that start in block b (keys
    sorted; blocks.py); their sum over blocks is the number of occupied cells."""
    n = keys.shape[0]
    for block in range(block_count(n)):
        for l in range(levels):
            shift = ti.u64(3 * (level_lo + l))
            starts = ti.select(block == 0, 1, 0)
            for i in range(ti.max(block * BLOCK, 1), block_end(block, n)):
                starts += ti.select((keys[i] >> shift) != (keys[i - 1] >> shift), 1, 0)
            counts[block * levels + l] = starts


@ti.kernel
def clear_table(table_key: Keys, size: ti.i32):
    for s in range(size):
        table_key[s] = ti.u64(EMPTY)


@ti.func
def hash_slot(cell_key, bits):
    return ti.cast((cell_key * ti.u64(HASH_MULTIPLIER)) >> ti.u64(64 - bits), ti.i32)


@ti.kernel
def insert_cells(
    keys: Keys,
    table_key: Keys,
    table_range: Ranges,
    level: ti.i32,
    offset: ti.i32,
    bits: ti.i32,
):
    """Insert every occupied cell of one level, in key order (serial: deterministic)."""
    mask = (1 << bits) - 1
    shift = ti.u64(3 * level)
    n = keys.shape[0]
    slot = -1
    ti.loop_config(serialize=True)
    for i in range(n):
        cell_key = keys[i] >> shift
        if i == 0 or cell_key != (keys[i - 1] >> shift):
            if slot >= 0:
                table_range[offset + slot][1] = i
            slot = hash_slot(cell_key, bits)
            while table_key[offset + slot] != ti.u64(EMPTY):
                slot = (slot + 1) & mask
            table_key[offset + slot] = cell_key
            table_range[offset + slot] = ti.math.ivec2(i, n)


@ti.func
def search_box(x, radius, grid_meta: ti.template(), levels: ti.template()) -> SearchBox:
    """The cells of the best built level that cover the cube [x - radius, x + radius].

    levels = [level_lo, level_hi, cells_per_support, offset_0, bits_0, offset_1, ...].
    The chosen level is the finest whose cell side is at least
    CELL_SIDE_FACTOR * radius / cells_per_support (see kernels.layout);
    the cube is widened by a relative 1e-6 so that a pair accepted by a distance test in
    working precision is never outside it.
    """
    level_lo = levels[0]
    level_hi = levels[1]
    target = ti.f64(CELL_SIDE_FACTOR) * ti.cast(radius, ti.f64) * grid_meta[3] / ti.cast(levels[2], ti.f64)
    level = level_lo
    while level < level_hi and ti.f64(1 << level) < target:
        level += 1
    pad = ti.cast(radius, ti.f64) * (1.0 + 1e-6)
    xd = ti.cast(x, ti.f64)
    lo = lattice(xd - pad, grid_meta) >> level
    hi = lattice(xd + pad, grid_meta) >> level
    origin = ti.Vector([grid_meta[0], grid_meta[1], grid_meta[2]], dt=ti.f64)
    return SearchBox(level=level, lo=lo, n=hi - lo + 1, centre=(xd - origin) * grid_meta[3], reach=pad * grid_meta[3])


@ti.func
def image_offsets(x, radius, periodic_box):
    """Per axis, the shift (+L or -L) that brings the far side of a periodic box within
    radius of x, or 0; periodic_box holds the side L of each periodic axis, 0 if open."""
    offsets = ti.math.vec3(0.0)
    for d in ti.static(range(3)):
        if periodic_box[d] > 0.0:
            if x[d] - radius < 0.0:
                offsets[d] = periodic_box[d]
            elif x[d] + radius >= periodic_box[d]:
                offsets[d] = -periodic_box[d]
    return offsets


@ti.func
def image_count(periodic_box):
    """Images to search: the particle itself, and with periodic axes up to 7 more."""
    return ti.select(periodic_box[0] > 0.0 or periodic_box[1] > 0.0 or periodic_box[2] > 0.0, 8, 1)


@ti.func
def image_shift(image, offsets):
    """Shift of the image-th image (bit d of image takes the axis-d offset) and whether that
    image exists (a selected offset must be non-zero)."""
    shift = ti.math.vec3(0.0)
    valid = True
    for d in ti.static(range(3)):
        if (image >> d) & 1:
            shift[d] = offsets[d]
            valid = valid and offsets[d] != 0.0
    return shift, valid


@ti.func
def minimum_image(dx, periodic_box):
    for d in ti.static(range(3)):
        if periodic_box[d] > 0.0:
            dx[d] -= periodic_box[d] * ti.round(dx[d] / periodic_box[d])
    return dx


@ti.func
def cell_particles(
    box: ti.template(), offset, table_key: ti.template(), table_range: ti.template(), levels: ti.template()
):
    """Particle index range [start, end) of the cell at ``offset`` (ivec3) from the search
    box's lower corner; empty, without a table lookup, for a cell wholly outside the search
    sphere (cells on the lattice's edge are always looked up: they hold the particles
    clamped into the key box).  Callers loop over the offsets in three nested loops, x
    innermost: a flat index split by division and modulo (as ti.ndrange does too) cost 7%
    of the density pass."""
    cell = box.lo + offset
    side = 1 << box.level
    lower = ti.cast(cell * side, ti.f64)
    gap = ti.max(lower - box.centre, 0.0, box.centre - (lower + ti.f64(side)))
    edge = any(cell == 0) or any((cell + 1) * side >= LATTICE_SIZE)
    found = ti.math.ivec2(0, 0)
    if edge or gap.dot(gap) <= box.reach * box.reach:
        found = _cell_range(box.level, cell, table_key, table_range, levels)
    return found


@ti.func
def _cell_range(level, cell, table_key: ti.template(), table_range: ti.template(), levels: ti.template()):
    cell_key = morton(cell)
    l = level - levels[0]
    offset = levels[3 + 2 * l]
    bits = levels[4 + 2 * l]
    mask = (1 << bits) - 1
    slot = hash_slot(cell_key, bits)
    found = ti.math.ivec2(0, 0)
    while table_key[offset + slot] != ti.u64(EMPTY):
        if table_key[offset + slot] == cell_key:
            found = table_range[offset + slot]
            break
        slot = (slot + 1) & mask
    return found


GridTables = ti.types.argpack(
    coordinate_x=Reals,
    coordinate_y=Reals,
    coordinate_z=Reals,
    table_key=Keys,
    table_range=Ranges,
    levels=Ints,
    meta=Doubles,
)
"""The neighbour grid as the SPH kernels take it: the particle coordinates one array per
axis (in sorted order), the hashed cell tables and their levels, and the grid's metadata
(origin x, y, z and scale of the key box)."""


class NeighbourGrid:
    """Host-side owner of the cell tables of one backend, and of a copy of the particle
    coordinates, one array per axis: the SPH scans load a candidate's x, y and z with one
    index, where the vec3 array takes three index computations."""

    def __init__(self):
        self.coordinates = None  # x, y, z arrays, in the particles' (sorted) order
        self.table_key = None
        self.table_range = None
        self.capacity = 0
        self.levels = ti.ndarray(ti.i32, LEVELS_METADATA_SIZE)
        self.grid_meta = ti.ndarray(ti.f64, 4)
        self.level_range = (0, 0)
        self.cells_per_level: list[int] = []

    def set_box(self, box: KeyBox) -> None:
        self.grid_meta.from_numpy(np.array([*box.origin, box.scale], dtype=np.float64))

    def build(self, keys, position, box: KeyBox, support_lo: float, support_hi: float, cells_per_support: int) -> None:
        n = keys.shape[0]
        if self.coordinates is None or self.coordinates[0].shape[0] != n:
            self.coordinates = tuple(ti.ndarray(position.dtype, n) for _ in range(3))
        split_coordinates(position, *self.coordinates)
        level_lo, level_hi = grid_levels(box, support_lo, support_hi, cells_per_support)
        levels = level_hi - level_lo + 1
        counts = ti.ndarray(ti.i32, block_count(n) * levels)
        count_cells(keys, counts, levels, level_lo)
        cells = counts.to_numpy().reshape(-1, levels).sum(axis=0)
        bits, offsets, total, meta = table_layout(cells, level_lo, level_hi, cells_per_support)
        if total > self.capacity:
            self.capacity = int(total * 1.25)
            self.table_key = ti.ndarray(ti.u64, self.capacity)
            self.table_range = ti.Vector.ndarray(2, ti.i32, self.capacity)
        clear_table(self.table_key, total)
        for l in range(len(cells)):
            insert_cells(keys, self.table_key, self.table_range, level_lo + l, int(offsets[l]), int(bits[l]))
        self.levels.from_numpy(meta)
        self.level_range = (level_lo, level_hi)
        self.cells_per_level = [int(c) for c in cells]

    def tables(self):
        """The GridTables argument pack of these tables."""
        x, y, z = self.coordinates
        return packed(
            GridTables,
            self,
            coordinate_x=x,
            coordinate_y=y,
            coordinate_z=z,
            table_key=self.table_key,
            table_range=self.table_range,
            levels=self.levels,
            meta=self.grid_meta,
        )
