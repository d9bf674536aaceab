"""Host-side layout of the neighbour grid's cell tables, shared by every backend so that
all of them build the same levels and the same hash tables from the same keys."""

from __future__ import annotations

import numpy as np

from .keys import BITS_PER_AXIS, KeyBox

MAX_LEVEL = BITS_PER_AXIS

# A search of radius r uses the finest level whose cell side is at least
# CELL_SIDE_FACTOR * r / cells_per_support: with one cell per support, cells of 0.8 to 1.6
# radii.  Smaller cells hold fewer candidates that are not neighbours, at the cost of more
# cells per search; 0.8 was the fastest side by side (benchmarks/RESULTS.md, "Design
# choices measured").
CELL_SIDE_FACTOR = 0.8
LEVELS_METADATA_SIZE = 3 + 2 * (MAX_LEVEL + 1)


def level_for(radius: float, box: KeyBox, cells_per_support: int) -> int:
    """Finest level whose cell side (2^k lattice units) is at least
    CELL_SIDE_FACTOR * radius / cells_per_support."""
    target = CELL_SIDE_FACTOR * radius * box.scale / cells_per_support
    level = 0
    while level < MAX_LEVEL and float(1 << level) < target:
        level += 1
    return level


def grid_levels(box: KeyBox, support_lo: float, support_hi: float, cells_per_support: int) -> tuple[int, int]:
    """The levels built for searches of radius support_lo/2 .. 2 support_hi."""
    level_lo = level_for(support_lo / 2.0, box, cells_per_support)
    return level_lo, max(level_for(support_hi * 2.0, box, cells_per_support), level_lo)


def table_layout(cells: np.ndarray, level_lo: int, level_hi: int, cells_per_support: int):
    """Hash-table sizes (2^bits >= 2 x occupied cells, at least 16), their offsets in one
    table array, its total size, and the metadata array the kernels read:
    [level_lo, level_hi, cells_per_support, offset_0, bits_0, offset_1, bits_1, ...]."""
    bits = np.maximum(4, np.ceil(np.log2(2.0 * np.asarray(cells))).astype(np.int64))
    sizes = 1 << bits
    offsets = np.concatenate([[0], np.cumsum(sizes)[:-1]])
    n_levels = level_hi - level_lo + 1
    meta = np.zeros(LEVELS_METADATA_SIZE, dtype=np.int32)
    meta[:3] = (level_lo, level_hi, cells_per_support)
    meta[3 : 3 + 2 * n_levels : 2] = offsets
    meta[4 : 4 + 2 * n_levels : 2] = bits
    return bits, offsets, int(sizes.sum()), meta
