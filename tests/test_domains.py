"""The plan of the domain decomposition (kernels/mpi/domains.py), against brute force: the
domains are contiguous and balanced, every particle a domain's SPH passes need lies in a
cell it imports, and its imported tree covers every other particle exactly once with nodes
that the opening criterion accepts for every particle of the domain."""

from __future__ import annotations

import numpy as np
import pytest

from kernels.mpi import domains as D

RANKS = 4


@pytest.fixture(scope="module")
def particles():
    """Two clumps of unequal size and a sparse envelope whose supports are wide."""
    rng = np.random.default_rng(3)
    position = np.concatenate([
        rng.normal(0.0, 0.3, (1500, 3)), rng.normal([1.5, 0.2, 0.0], 0.15, (700, 3)), rng.uniform(-2, 3, (200, 3)),
    ])  # fmt: skip
    support = np.concatenate([np.full(1500, 0.12), np.full(700, 0.07), rng.uniform(0.3, 1.5, 200)])
    mass = rng.uniform(0.5, 1.5, len(position))
    box, order, keys, lattice = D.morton_sorted(position)
    top = D.Cells.of(keys, lattice, D.top_level_for(keys, RANKS))
    top_domain = D.cut_domains(top.count.astype(float), RANKS)
    domain = np.repeat(top_domain, top.count)
    return dict(position=position[order], support=support[order], mass=mass[order], keys=keys, lattice=lattice,
                box=box, top=top, top_domain=top_domain, domain=domain)  # fmt: skip


def test_domains_are_contiguous_and_balanced(particles):
    domain = particles["domain"]
    assert np.all(np.diff(domain) >= 0) and set(domain) == set(range(RANKS))  # pieces of the Morton order
    counts = np.bincount(domain)
    assert counts.max() < 1.25 * len(domain) / RANKS


def test_the_halo_holds_every_particle_the_sph_passes_need(particles):
    p = particles
    level = D.top_level_for(p["keys"], RANKS) + 2
    cells = D.Cells.of(p["keys"], p["lattice"], level)
    side = p["box"].size / (1 << level)
    imported = D.halo_cells(cells, cells.reduce(p["support"]), p["domain"][cells.first], side, RANKS)
    cell_of = np.repeat(np.arange(len(cells.prefix)), cells.count)
    x, h, domain = p["position"], p["support"], p["domain"]
    distance = np.linalg.norm(x[:, None] - x[None], axis=-1)
    needed_pairs = distance < np.maximum(h[:, None], h[None])
    for d in range(RANKS):
        needed = needed_pairs[domain == d].any(axis=0) & (domain != d)
        assert needed.any()
        assert imported[d][cell_of[needed]].all(), d
        assert not imported[d][cell_of[domain == d]].any()  # nothing of its own


def test_the_imported_tree_covers_the_others_once_with_accepted_nodes(particles):
    p = particles
    theta = 0.7
    tree = D.TreeLevels.build(p["keys"], p["position"], p["mass"], p["top"].level, leaf_size=8)
    for d in range(RANKS):
        imported = D.imported_tree(tree, p["box"], p["top_domain"], p["top"].coordinates, d, theta)
        cover = np.zeros(len(p["keys"]), dtype=int)
        for level, prefixes, _ in imported.accepted + imported.opened:
            shift = np.uint64(3 * (D.BITS_PER_AXIS - level))
            cover += np.isin(p["keys"] >> shift, prefixes)
        others = p["domain"] != d
        assert np.all(cover[others] == 1) and np.all(cover[~others] == 0), d
        mine = p["position"][p["domain"] == d]
        for level, prefixes, _ in imported.accepted:
            side = p["box"].size / (1 << level)
            shift = np.uint64(3 * (D.BITS_PER_AXIS - level))
            for prefix in prefixes:
                inside = (p["keys"] >> shift) == prefix
                com = np.average(p["position"][inside], axis=0, weights=p["mass"][inside])
                centre = (D.unprefix(np.array([prefix]), level)[0] + 0.5) * side + np.asarray(p["box"].origin)
                delta = np.linalg.norm(com - centre)
                nearest = np.linalg.norm(mine - com, axis=1).min()
                assert side < theta * (nearest - delta)
        assert imported.particles > 0 and imported.nodes > 0


def test_plan_counts(particles):
    p = particles
    plan = D.plan(p["position"], p["mass"], p["support"], RANKS)
    assert plan.particles.sum() == len(p["position"])
    assert np.all(plan.halo_particles > 0) and np.all(plan.halo_particles < len(p["position"]))
    assert plan.top_cells >= 32 * RANKS
