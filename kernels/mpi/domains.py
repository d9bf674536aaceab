"""Domains along the Morton curve, and what each domain needs from the others: the plan of
the domain decomposition (numpy, on the host, from the particles' sorted Morton keys).

* **Top cells.**  The octree cells at a level ``top_level`` (a Morton key's top 3 x level
  bits) that hold particles, weighted by their cost (particles, or the last step's
  interaction counts), are cut into P contiguous pieces of equal cost (``cut_domains``).
  A domain is a set of top cells, i.e. of leaves of one global top tree, so a particle's
  tree and its forces do not depend on where the cuts fall (GADGET-4's scheme).
* **SPH halo** (``halo_cells``).  A domain imports every cell of the others (at a finer
  ``cell_level``) lying within reach of one of its own cells: closer than the larger of
  the two cells' largest supports, the reach of the pair criterion r < max(H_i, H_j).  The
  selection is by cell, not by a domain's bounding box, which for a Morton segment of
  clumpy matter can cover the other domains.
* **Locally essential tree** (``imported_tree``).  From each other domain, the nodes of its
  part of the tree that the opening criterion accepts for every point of this domain
  (s / (d - delta) < theta, with d the distance from the node's centre of mass to the
  nearest of this domain's top cells), and the particles of the leaves it opens.  The top
  cells' multipoles are replicated on every rank.

``plan`` puts the three together and counts what each rank would hold and receive;
``benchmarks/mpi_scaling.py plan`` prints those counts for the impact scene at any rank
count, without MPI.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..keys import BITS_PER_AXIS, KeyBox, choose_key_box, lattice_coordinates, morton_keys
from .replicated import share_bounds

ORDINARY_REACH = 4
"""A cell whose reach is k <= ORDINARY_REACH cell sides is paired with the cells within k
cells of it along each axis; a cell of wider reach (escaping gas, whose h is large) is
tested against every cell."""


@dataclass(frozen=True)
class Cells:
    """The occupied octree cells at one level, in Morton order: each cell's key prefix,
    its first particle and count in the sorted particles, and its lattice coordinates."""

    level: int
    prefix: np.ndarray
    first: np.ndarray
    count: np.ndarray
    coordinates: np.ndarray  # (cells, 3) int64, in cells of this level

    @classmethod
    def of(cls, keys: np.ndarray, lattice: np.ndarray, level: int) -> Cells:
        """The cells at level of particles with sorted keys and lattice coordinates."""
        prefix, first, count = np.unique(
            keys >> np.uint64(3 * (BITS_PER_AXIS - level)), return_index=True, return_counts=True
        )
        coordinates = (lattice[first] >> np.uint64(BITS_PER_AXIS - level)).astype(np.int64)
        return cls(level, prefix, first, count, coordinates)

    def reduce(self, values: np.ndarray, operation=np.maximum) -> np.ndarray:
        """operation over each cell's particles of a per-particle array (sorted order)."""
        return operation.reduceat(values, self.first)

    def parent(self, level: int) -> np.ndarray:
        """Each cell's ancestor prefix at a coarser level."""
        return self.prefix >> np.uint64(3 * (self.level - level))


def cut_domains(cost: np.ndarray, ranks: int) -> np.ndarray:
    """The domain (0 .. ranks-1) of each top cell (Morton order), in contiguous pieces of
    nearly equal cost."""
    bounds = share_bounds(cost, ranks)
    return np.searchsorted(bounds, np.arange(len(cost)), side="right") - 1


def box_distance(a: np.ndarray, b: np.ndarray, side: float) -> np.ndarray:
    """Distances between cubes of one side with integer lower corners a and b (broadcast),
    in units of length."""
    gap = np.maximum(np.abs(a - b) - 1, 0).astype(np.float64)
    return side * np.sqrt((gap * gap).sum(axis=-1))


def nearest_periodic_gap(
    a_lo: np.ndarray,
    a_side: float,
    b_lo: np.ndarray,
    b_side: float,
    period: np.ndarray,
    b_reach: np.ndarray | None = None,
    chunk: int = 1 << 22,
) -> np.ndarray:
    """For each cube a (lower corners a_lo, side a_side), the least over the cubes b of the
    distance between the two, less b_reach (0 without it), each pair taken between its
    nearest periodic images (period: the box's side per axis, 0 along open axes; the cubes
    are smaller than half of it)."""
    best = np.full(len(a_lo), np.inf)
    if len(b_lo) == 0:
        return best
    reach = np.zeros(len(b_lo)) if b_reach is None else b_reach
    b_centre = b_lo + 0.5 * b_side
    wrap = period > 0
    rows = max(1, chunk // len(b_lo))
    for first in range(0, len(a_lo), rows):
        d = (a_lo[first : first + rows, None, :] + 0.5 * a_side) - b_centre[None]
        d[..., wrap] -= period[wrap] * np.round(d[..., wrap] / period[wrap])
        gap = np.maximum(np.abs(d) - 0.5 * (a_side + b_side), 0.0)
        best[first : first + rows] = (np.sqrt((gap * gap).sum(axis=-1)) - reach[None]).min(axis=1)
    return best


def close_cell_pairs(
    a: np.ndarray,
    reach_a: np.ndarray,
    b: np.ndarray,
    reach_b: np.ndarray,
    side: float,
    level: int,
    symmetric: bool = True,
) -> tuple[np.ndarray, np.ndarray]:
    """The pairs (i, j) of cells a[i], b[j] (integer lattice coordinates at level, cells of
    this side) closer than the larger of their reaches (symmetric: the pair criterion r <
    max(H_i, H_j)) or than reach_a[i] alone (a gather over a's supports).  A pair may be
    listed twice."""
    i, j = cells_within_reach(a, reach_a, b, side, level)
    if symmetric:
        j_back, i_back = cells_within_reach(b, reach_b, a, side, level)
        i, j = np.concatenate([i, i_back]), np.concatenate([j, j_back])
    return i, j


def cells_within_reach(
    a: np.ndarray, reach_a: np.ndarray, b: np.ndarray, side: float, level: int
) -> tuple[np.ndarray, np.ndarray]:
    """The pairs (i, j) of cells a[i], b[j] closer than reach_a[i]: each cell of a is
    paired with the cells of b within its reach's number of cells along each axis (up to
    ORDINARY_REACH; a cell of wider reach is tested against every cell of b)."""
    found_i, found_j = [np.zeros(0, np.int64)], [np.zeros(0, np.int64)]
    if len(a) == 0 or len(b) == 0:
        return found_i[0], found_j[0]
    span = 1 << level
    flat = (b[:, 0] * span + b[:, 1]) * span + b[:, 2]
    order = np.argsort(flat)
    sorted_flat = flat[order]
    cells_reached = np.ceil(reach_a / side).astype(np.int64)
    for k in range(1, ORDINARY_REACH + 1):
        group = np.flatnonzero(np.maximum(cells_reached, 1) == k)
        steps = np.arange(-k, k + 1)
        offsets = np.stack(np.meshgrid(steps, steps, steps, indexing="ij"), axis=-1).reshape(-1, 3)
        rows = max(1, (1 << 21) // len(offsets))  # cells of the group at a time, all their offsets at once
        for chunk in range(0, len(group), rows):
            cells = group[chunk : chunk + rows]
            other = (a[cells][:, None, :] + offsets[None, :, :]).reshape(-1, 3)
            owner = np.repeat(cells, len(offsets))
            valid = np.all((other >= 0) & (other < span), axis=1)
            key = (other[:, 0] * span + other[:, 1]) * span + other[:, 2]
            where = np.minimum(np.searchsorted(sorted_flat, key), len(order) - 1)
            hit = np.flatnonzero(valid & (sorted_flat[where] == key))
            i, j = owner[hit], order[where[hit]]
            close = box_distance(a[i], b[j], side) < reach_a[i]
            found_i.append(i[close])
            found_j.append(j[close])
    for i in np.flatnonzero(cells_reached > ORDINARY_REACH):  # wide cells (escaping gas, whose h is large)
        j = np.flatnonzero(box_distance(a[i], b, side) < reach_a[i])
        found_i.append(np.full(len(j), i))
        found_j.append(j)
    return np.concatenate(found_i).astype(np.int64), np.concatenate(found_j).astype(np.int64)


def halo_cells(cells: Cells, reach: np.ndarray, domain: np.ndarray, side: float, ranks: int) -> list[np.ndarray]:
    """For each domain, the boolean mask of the cells of other domains it imports: closer to
    one of its cells than the larger reach of the two (module docstring)."""
    imported = np.zeros((ranks, len(cells.prefix)), dtype=bool)
    i, j = close_cell_pairs(cells.coordinates, reach, cells.coordinates, reach, side, cells.level)
    keep = domain[i] != domain[j]
    imported[domain[i[keep]], j[keep]] = True
    return list(imported)


@dataclass(frozen=True)
class TreeLevels:
    """The global octree from the top level down, by Morton prefixes: per level, the cells'
    prefixes, particle counts, masses and centres of mass; a cell of at most leaf_size
    particles is a leaf (not split further)."""

    top_level: int
    leaf_size: int
    levels: list[tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]]  # prefix, count, mass, com

    @classmethod
    def build(cls, keys: np.ndarray, position: np.ndarray, mass: np.ndarray, top_level: int, leaf_size: int):
        levels = []
        alive = np.ones(len(keys), dtype=bool)  # particles in cells that are not leaves yet
        weighted = position * mass[:, None]
        for level in range(top_level, BITS_PER_AXIS + 1):
            index = np.flatnonzero(alive)
            if index.size == 0:
                break
            prefix, first, inverse, count = np.unique(
                keys[index] >> np.uint64(3 * (BITS_PER_AXIS - level)),
                return_index=True,
                return_inverse=True,
                return_counts=True,
            )
            cell_mass = np.bincount(inverse, weights=mass[index])
            com = np.stack([np.bincount(inverse, weights=weighted[index, k]) for k in range(3)], axis=1)
            levels.append((prefix, count, cell_mass, com / cell_mass[:, None]))
            alive[index] = count[inverse] > leaf_size
        return cls(top_level, leaf_size, levels)


@dataclass(frozen=True)
class ImportedTree:
    """What one domain imports from the others' parts of the tree, per level below the
    top: the accepted nodes (their multipoles) and the opened leaves (their particles), as
    (level, prefixes, particle counts); accepted top cells are listed too, at the top
    level, though every rank holds them already."""

    accepted: list[tuple[int, np.ndarray, np.ndarray]]
    opened: list[tuple[int, np.ndarray, np.ndarray]]
    top_level: int

    @property
    def nodes(self) -> int:
        return sum(len(p) for level, p, _ in self.accepted if level > self.top_level)

    @property
    def particles(self) -> int:
        return int(sum(c.sum() for _, _, c in self.opened))


def imported_tree(
    tree: TreeLevels,
    box: KeyBox,
    top_domain: np.ndarray,
    top_coords: np.ndarray,
    d: int,
    theta: float,
    offset_guard: bool = True,
) -> ImportedTree:
    """What domain d imports from the others' parts of the tree (module docstring): from
    their top cells down, a node is accepted when s < theta (d_min - delta) for d_min the
    distance from its centre of mass to the nearest of d's top cells (so for every point
    of d), else opened: its children are tested, or a leaf's particles imported.
    top_domain: the domain of each top cell; top_coords: their lattice coordinates."""
    top_side = box.size / (1 << tree.top_level)
    mine = top_coords[top_domain == d].astype(np.float64) * top_side + np.asarray(box.origin)
    accepted, opened = [], []
    frontier = None  # prefixes of the other domains' cells opened at the level above
    for step, (prefix, count, _, com) in enumerate(tree.levels):
        level = tree.top_level + step
        side = box.size / (1 << level)
        if step == 0:
            candidates = np.flatnonzero(top_domain != d)
        else:
            candidates = np.flatnonzero(np.isin(prefix >> np.uint64(3), frontier))
        if candidates.size == 0:
            break
        centre = (unprefix(prefix[candidates], level).astype(np.float64) + 0.5) * side + np.asarray(box.origin)
        delta = np.linalg.norm(com[candidates] - centre, axis=1) if offset_guard else 0.0
        nearest = nearest_box_distance(com[candidates], mine, top_side)
        accept = (nearest - delta > 0) & (side < theta * (nearest - delta))
        leaf = (count[candidates] <= tree.leaf_size) | (step + 1 == len(tree.levels))
        accepted.append((level, prefix[candidates][accept], count[candidates][accept]))
        opened.append((level, prefix[candidates][~accept & leaf], count[candidates][~accept & leaf]))
        frontier = prefix[candidates][~accept & ~leaf]
    return ImportedTree(accepted, opened, tree.top_level)


def unprefix(prefix: np.ndarray, level: int) -> np.ndarray:
    """Lattice coordinates (cells of this level) of Morton prefixes."""
    coords = np.zeros((len(prefix), 3), dtype=np.int64)
    value = prefix.astype(np.uint64)
    for bit in range(level):
        for axis in range(3):
            coords[:, axis] |= ((value >> np.uint64(3 * bit + axis)) & np.uint64(1)).astype(np.int64) << bit
    return coords


def nearest_box_distance(points: np.ndarray, corners: np.ndarray, side: float, chunk: int = 1 << 22) -> np.ndarray:
    """For each point, the distance to the nearest of the cubes with lower corners corners."""
    best = np.full(len(points), np.inf)
    rows = max(1, chunk // max(len(corners), 1))
    for first in range(0, len(points), rows):
        p = points[first : first + rows, None, :]
        gap = np.maximum(np.maximum(corners[None] - p, p - (corners[None] + side)), 0.0)
        best[first : first + rows] = np.sqrt((gap * gap).sum(axis=-1)).min(axis=1)
    return best


def morton_sorted(position: np.ndarray):
    """The key box of positions (as the backends choose it), the order that sorts them by
    Morton key, and the sorted keys and lattice coordinates."""
    box = choose_key_box(position.min(axis=0), position.max(axis=0), sample=position[:: max(1, len(position) // 4096)])
    keys = morton_keys(position, box)
    order = np.argsort(keys, kind="stable")
    return box, order, keys[order], lattice_coordinates(position[order], box)


def top_level_for(keys: np.ndarray, ranks: int, cells_per_rank: int = 32) -> int:
    """The coarsest level with at least cells_per_rank occupied cells per rank."""
    for level in range(1, BITS_PER_AXIS):
        if len(np.unique(keys >> np.uint64(3 * (BITS_PER_AXIS - level)))) >= cells_per_rank * ranks:
            return level
    return BITS_PER_AXIS


@dataclass(frozen=True)
class DomainPlan:
    """What each rank would hold and import (per domain arrays, length ranks)."""

    ranks: int
    particles: np.ndarray  # its own
    cost: np.ndarray  # its share of the cost
    halo_particles: np.ndarray  # imported for the SPH passes
    halo_cells: np.ndarray
    tree_nodes: np.ndarray  # imported multipoles (besides the replicated top cells)
    tree_particles: np.ndarray  # imported particles of opened leaves
    top_cells: int  # replicated on every rank


def plan(
    position: np.ndarray,
    mass: np.ndarray,
    support: np.ndarray,
    ranks: int,
    *,
    theta: float = 0.7,
    leaf_size: int = 16,
    cost: np.ndarray | None = None,
    top_level: int | None = None,
    cell_level: int | None = None,
) -> DomainPlan:
    """The domain decomposition of these particles over ranks (module docstring).  support:
    each particle's H; cost: its weight (default 1).  top_level: default the coarsest with
    at least 32 occupied cells per rank; cell_level: default the one whose cells are at
    least half the median support (finer cells import fewer particles they do not need)."""
    position = np.asarray(position, dtype=np.float64)
    box, order, keys, lattice = morton_sorted(position)
    position, mass, support = position[order], mass[order], support[order]
    cost = np.ones(len(keys)) if cost is None else np.asarray(cost, dtype=np.float64)[order]
    if top_level is None:
        top_level = top_level_for(keys, ranks)
    if cell_level is None:
        cell_level = max(top_level, int(np.floor(np.log2(2.0 * box.size / max(float(np.median(support)), 1e-300)))))
    top = Cells.of(keys, lattice, top_level)
    top_cost = np.add.reduceat(cost, top.first)
    top_domain = cut_domains(top_cost, ranks)
    particle_domain = np.repeat(top_domain, top.count)

    cells = Cells.of(keys, lattice, cell_level)
    cell_domain = particle_domain[cells.first]
    reach = cells.reduce(support)
    imported = halo_cells(cells, reach, cell_domain, box.size / (1 << cell_level), ranks)

    tree = TreeLevels.build(keys, position, mass, top_level, leaf_size)
    let = [imported_tree(tree, box, top_domain, top.coordinates, d, theta) for d in range(ranks)]
    return DomainPlan(
        ranks=ranks,
        particles=np.bincount(particle_domain, minlength=ranks),
        cost=np.bincount(top_domain, weights=top_cost, minlength=ranks),
        halo_particles=np.array([int(cells.count[m].sum()) for m in imported]),
        halo_cells=np.array([int(m.sum()) for m in imported]),
        tree_nodes=np.array([imported.nodes for imported in let]),
        tree_particles=np.array([imported.particles for imported in let]),
        top_cells=len(top.prefix),
    )
