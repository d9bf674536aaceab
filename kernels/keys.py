"""Morton (Z-order) keys: the one spatial index behind the neighbour grid and the octree.

Positions are mapped to a lattice of 2^21 cells per axis over a cubic *key box*, and the
three 21-bit lattice coordinates are interleaved into a 63-bit key.  A key's top 3d bits
name its octree cell at depth d; dropping the low 3k bits names its grid cell of side
2^k lattice cells.  Sorting particles by key therefore makes every octree node and every
grid cell, at every size, one contiguous range of the particle arrays.

The key box is chosen here, identically for every backend: its side is a power of two and
its origin a multiple of side/8, so (x - origin) * 2^21 / side is computed exactly in
float64 and every backend gets bit-identical keys from the same positions.  The box is
kept from step to step while the particles stay inside and still fill at least 1/8 of it,
so the sort order, and the tree, change only where particles move.

Escaping matter must not coarsen the lattice of the bound bodies: when the particles span
more than OUTLIER_FACTOR times the extent of the bulk (the 0.1..99.9 percentiles of a
sample of positions), the box covers the bulk only, and the few particles outside it are
clamped onto its faces (their keys are approximate, which costs the search and the tree a
little work for them, never correctness).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

BITS_PER_AXIS = 21
LATTICE_SIZE = 1 << BITS_PER_AXIS  # cells per axis


@dataclass(frozen=True)
class KeyBox:
    origin: tuple[float, float, float]
    size: float  # side of the cube, code length units

    @property
    def scale(self) -> float:
        """Lattice cells per unit length (a power of two)."""
        return LATTICE_SIZE / self.size

    def contains(self, lo: np.ndarray, hi: np.ndarray) -> bool:
        o = np.asarray(self.origin)
        return bool(np.all(lo >= o) and np.all(hi < o + self.size))


OUTLIER_FACTOR = 16.0
SAMPLE_SIZE = 4096


def bulk_bounds(sample: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The 0.1 .. 99.9 percentile box of a sample of positions."""
    return np.percentile(sample, 0.1, axis=0), np.percentile(sample, 99.9, axis=0)


def needs_sample(lo: np.ndarray, hi: np.ndarray, previous: KeyBox | None) -> bool:
    """Whether choose_key_box needs a position sample: only when the particles do not fit
    the previous box as they are."""
    return previous is None or not (previous.contains(lo, hi) and float(np.max(hi - lo)) * 8.0 >= previous.size)


def choose_key_box(
    lo: np.ndarray, hi: np.ndarray, previous: KeyBox | None = None, sample: np.ndarray | None = None
) -> KeyBox:
    """The key box for particles with bounding box [lo, hi]; keeps ``previous`` if it fits.
    With ``sample`` (positions of a fixed subset), far outliers are left outside the box."""
    lo = np.asarray(lo, dtype=np.float64)
    hi = np.asarray(hi, dtype=np.float64)
    if not (np.all(np.isfinite(lo)) and np.all(np.isfinite(hi))):
        raise ValueError(f"non-finite particle positions (bounding box {lo} .. {hi})")
    if sample is not None and len(sample) > 0:
        bulk_lo, bulk_hi = bulk_bounds(np.asarray(sample, dtype=np.float64))
        bulk = float(np.max(bulk_hi - bulk_lo))
        if bulk > 0 and float(np.max(hi - lo)) > OUTLIER_FACTOR * bulk:
            lo, hi = bulk_lo - 0.5 * bulk, bulk_hi + 0.5 * bulk
    extent = float(np.max(hi - lo))
    if previous is not None and previous.contains(lo, hi) and extent * 8.0 >= previous.size:
        return previous
    if extent == 0.0:  # one particle, or all at one point
        extent = max(float(np.max(np.abs(lo))), 1.0) * 2.0**-20
    size = 2.0 ** math.ceil(math.log2(extent * 1.25))
    while True:
        step = size / 8.0
        origin = np.floor((lo - 0.1 * extent) / step) * step
        if np.all(hi < origin + size):
            return KeyBox(tuple(float(v) for v in origin), size)
        size *= 2.0


def periodic_key_box(lo, hi, periodic_box: np.ndarray, previous: KeyBox | None, sample=None) -> KeyBox:
    """The key box for particles in [lo, hi]; along periodic axes it covers the whole box
    [0, L), so it never changes."""
    periodic = periodic_box > 0
    if periodic.any():
        lo = np.where(periodic, np.minimum(lo, 0.0), lo)
        hi = np.where(periodic, np.maximum(hi, periodic_box), hi)
        sample = None  # a periodic box has no escapers
    return choose_key_box(lo, hi, previous, sample)


def lattice_coordinates(positions: np.ndarray, box: KeyBox) -> np.ndarray:
    """Integer lattice coordinates (n, 3), clamped into the key box."""
    q = np.floor((np.asarray(positions, dtype=np.float64) - np.asarray(box.origin)) * box.scale)
    return np.clip(q, 0, LATTICE_SIZE - 1).astype(np.uint64)


def spread_bits(v: np.ndarray) -> np.ndarray:
    """Insert two zero bits between each of the low 21 bits of v (uint64)."""
    v = v.astype(np.uint64) & np.uint64(0x1FFFFF)
    v = (v | (v << np.uint64(32))) & np.uint64(0x1F00000000FFFF)
    v = (v | (v << np.uint64(16))) & np.uint64(0x1F0000FF0000FF)
    v = (v | (v << np.uint64(8))) & np.uint64(0x100F00F00F00F00F)
    v = (v | (v << np.uint64(4))) & np.uint64(0x10C30C30C30C30C3)
    v = (v | (v << np.uint64(2))) & np.uint64(0x1249249249249249)
    return v


def morton_keys(positions: np.ndarray, box: KeyBox) -> np.ndarray:
    """63-bit Morton keys (uint64) of positions in the key box: x in bit 0, y 1, z 2."""
    q = lattice_coordinates(positions, box)
    return spread_bits(q[:, 0]) | (spread_bits(q[:, 1]) << np.uint64(1)) | (spread_bits(q[:, 2]) << np.uint64(2))
