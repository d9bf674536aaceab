"""Tree gravity against direct summation on a Plummer sphere (the issue's acceptance test).

Bound: RMS relative force error <= 2e-3 at theta = 0.7 with quadrupoles on 2e4 particles
(measured 9.0e-4 with this realisation, walk groups of up to 64 particles and subgroups of
32; 1.8e-3 with a walk per particle), and the error falls as theta falls.
"""

from __future__ import annotations

import dataclasses
import itertools

import numpy as np
import pytest

from kernels import create_backend
from kernels.params import SOFTENING_SUPPORT
from sim.params import gravity_params
from sim.problems.plummer import plummer_positions

from .conftest import relative_difference

N = 20_000
SOFTENING = 1e-3


@pytest.fixture(scope="module")
def plummer():
    rng = np.random.default_rng(7)
    position = plummer_positions(N, 1.0, 20.0, rng)
    mass = np.full(N, 1.0 / N)
    reference = create_backend("reference", N, precision="f64")
    reference.set_arrays(position=position, mass=mass, id=np.arange(N))
    reference.gravity(gravity_params(method="direct", softening=SOFTENING))
    exact = reference.get_arrays("acceleration_gravity", "potential")
    return position, mass, exact


def tree_errors(
    backend_name, plummer, thetas, quadrupole, precision="f64", group_size=64, subgroup_size=None, offset_guard=True
):
    position, mass, exact = plummer
    b = create_backend(backend_name, N, precision=precision)
    b.set_arrays(position=position, mass=mass, id=np.arange(N))
    b.sort()
    out = {}
    for theta in thetas:
        params = gravity_params(
            theta=theta, softening=SOFTENING, quadrupole=quadrupole, group_size=group_size, offset_guard=offset_guard
        )
        if subgroup_size is not None:
            params = dataclasses.replace(params, subgroup_size=subgroup_size)
        b.build_tree(params)
        interactions = b.gravity(params)["interactions_mean"]
        out[theta] = (float(np.sqrt(np.mean(relative_errors(b, exact) ** 2))), interactions)
    return out


def relative_errors(b, exact) -> np.ndarray:
    """Each particle's |a - a_exact| / |a_exact| of the backend's last gravity, in id order."""
    got = b.get_arrays("id", "acceleration_gravity")
    acc = np.empty_like(got["acceleration_gravity"])
    acc[got["id"]] = got["acceleration_gravity"]
    exact = exact["acceleration_gravity"]
    return np.linalg.norm(acc - exact, axis=1) / np.linalg.norm(exact, axis=1)


def test_tree_error_at_theta_07_with_quadrupoles(backend, plummer):
    rms, interactions = tree_errors(backend, plummer, [0.7], quadrupole=True)[0.7]
    assert rms <= 2e-3, f"RMS force error {rms:.3e} at theta = 0.7"
    assert interactions < N / 10, "the tree should need far fewer interactions than direct summation"


def test_tree_error_decreases_with_theta(backend, plummer):
    thetas = [1.0, 0.7, 0.5, 0.3]
    for quadrupole in (False, True):
        errors = tree_errors(backend, plummer, thetas, quadrupole)
        rms = [errors[t][0] for t in thetas]
        cost = [errors[t][1] for t in thetas]
        assert all(a > b for a, b in zip(rms, rms[1:])), f"quadrupole={quadrupole}: {rms}"
        assert all(a < b for a, b in zip(cost, cost[1:])), f"quadrupole={quadrupole}: {cost}"


def test_the_papers_criterion_does_fewer_interactions_within_the_bound(backend, plummer):
    """gravity.offset_guard = false tests the paper's s/d < theta, which accepts every node
    that s/(d - delta) < theta accepts and more: fewer interactions at a larger error, still
    within the bound at theta 0.7 (measured: 1013 interactions per particle at RMS 1.18e-3,
    against 1354 at 9.0e-4; both backends alike)."""
    guarded = tree_errors(backend, plummer, [0.7], quadrupole=True)[0.7]
    plain = tree_errors(backend, plummer, [0.7], quadrupole=True, offset_guard=False)[0.7]
    assert plain[1] < guarded[1], (plain, guarded)
    assert guarded[0] < plain[0] <= 2e-3, (plain, guarded)


def test_quadrupole_beats_monopole(backend, plummer):
    mono = tree_errors(backend, plummer, [0.5], quadrupole=False)[0.5][0]
    quad = tree_errors(backend, plummer, [0.5], quadrupole=True)[0.5][0]
    assert quad < 0.5 * mono


def test_direct_sum_matches_reference_to_rounding(backend, plummer):
    position, mass, exact = plummer
    b = create_backend(backend, N, precision="f64")
    b.set_arrays(position=position, mass=mass, id=np.arange(N))
    b.gravity(gravity_params(method="direct", softening=SOFTENING))
    got = b.get_arrays("acceleration_gravity", "potential")
    assert relative_difference(got["acceleration_gravity"], exact["acceleration_gravity"]) < 1e-12
    assert relative_difference(got["potential"], exact["potential"]) < 1e-12


def test_f32_tree_is_as_accurate(backend, plummer):
    rms, _ = tree_errors(backend, plummer, [0.7], quadrupole=True, precision="f32")[0.7]
    assert rms <= 2e-3


def test_larger_walk_groups_are_more_accurate(backend, plummer):
    """The criterion is applied at the group's nearest point, so a larger group opens more
    nodes: the error falls and the interactions rise with group_size (measured at theta 0.7:
    1.07e-3, 9.7e-4, 8.2e-4, 7.4e-4 for 16, 32, 64, 128, each group evaluated whole)."""
    sizes = [16, 32, 64, 128]
    results = [tree_errors(backend, plummer, [0.7], True, group_size=g, subgroup_size=g)[0.7] for g in sizes]
    rms, cost = [r[0] for r in results], [r[1] for r in results]
    assert all(a > b for a, b in zip(rms, rms[1:])), rms
    assert all(a < b for a, b in zip(cost, cost[1:])), cost


def test_subgroups_refine_the_near_field(backend, plummer):
    """A walk group of 128 evaluated by subgroups of 32, each re-testing the group's opened
    leaves against its own box, lies between the two walks: fewer interactions than the
    group evaluated whole and more than walk groups of 32, and an error between theirs
    (measured at theta 0.7: 1650, 1416, 1297 interactions; 7.4e-4, 8.7e-4, 9.7e-4)."""
    whole, refined, small = (
        tree_errors(backend, plummer, [0.7], True, group_size=g, subgroup_size=s)[0.7]
        for g, s in ((128, 128), (128, 32), (32, 32))
    )
    assert whole[1] > refined[1] > small[1], (whole, refined, small)
    assert whole[0] < refined[0] < small[0], (whole, refined, small)


def test_walk_groups_partition_the_particles(plummer):
    """Every particle is in exactly one group, whatever the group size."""
    from kernels.groups import group_nodes

    position, mass, _ = plummer
    b = create_backend("taichi", N, precision="f64")
    b.set_arrays(position=position, mass=mass, id=np.arange(N))
    b.sort()
    for group_size in (1, 16, 64, 1000, 10 * N):
        b.build_tree(gravity_params(group_size=group_size))
        tree = b._tree
        m = tree.node_count
        start, count, parent_count, child_count = (
            a.to_numpy()[:m] for a in (tree.start, tree.count, tree.parent_count, tree.child_count)
        )
        groups = group_nodes(start, count, parent_count, child_count, group_size)
        covered = np.concatenate([np.arange(start[g], start[g] + count[g]) for g in groups])
        assert np.array_equal(covered, np.arange(N)), group_size
        assert np.all((count[groups] <= group_size) | (child_count[groups] == 0))


def test_tree_grows_past_its_first_allocation(backend, plummer):
    """Node arrays start at N/2 + 64 and grow while the tree is built: leaves of one
    particle need about 1.5 N nodes, and the forces stay as accurate."""
    position, mass, exact = plummer
    b = create_backend(backend, N, precision="f64")
    b.set_arrays(position=position, mass=mass, id=np.arange(N))
    b.sort()
    params = gravity_params(theta=0.7, softening=SOFTENING, quadrupole=True, leaf_size=1)
    nodes = b.build_tree(params)["tree_nodes"]
    b.gravity(params)
    got = b.get_arrays("id", "acceleration_gravity")
    acc = np.empty_like(got["acceleration_gravity"])
    acc[got["id"]] = got["acceleration_gravity"]
    err = np.linalg.norm(acc - exact["acceleration_gravity"], axis=1) / np.linalg.norm(
        exact["acceleration_gravity"], axis=1
    )
    assert nodes > N // 2 + 64
    assert np.sqrt(np.mean(err**2)) <= 2e-3


def test_nodes_inside_the_softening_are_softened_multipoles(backend, plummer):
    """With the softening support (2.8 x 0.5 = 1.4) at the Plummer radius, most nodes the
    walk accepts lie within it of the group: they are used as softened multipoles, not
    opened, so the walk costs what it costs with little softening (measured 1354
    interactions per particle at both softenings; 6864 when such nodes were opened), and
    the error against the direct sum with the same softening stays within the bound
    (measured RMS 6.1e-4 with quadrupoles, 1.0e-3 with monopoles)."""
    position, mass, _ = plummer
    softening = 0.5
    b = create_backend(backend, N, precision="f64")
    b.set_arrays(position=position, mass=mass, id=np.arange(N))
    b.sort()
    b.gravity(gravity_params(method="direct", softening=softening))
    exact = b.get_arrays("acceleration_gravity")["acceleration_gravity"]
    little = tree_errors(backend, plummer, [0.7], quadrupole=True)[0.7][1]
    for quadrupole in (True, False):
        params = gravity_params(theta=0.7, softening=softening, quadrupole=quadrupole, group_size=64)
        b.build_tree(params)
        interactions = b.gravity(params)["interactions_mean"]
        acc = b.get_arrays("acceleration_gravity")["acceleration_gravity"]
        err = np.linalg.norm(acc - exact, axis=1) / np.linalg.norm(exact, axis=1)
        rms = float(np.sqrt(np.mean(err**2)))
        assert interactions < 1.1 * little, (quadrupole, interactions, little)
        assert rms <= (1.2e-3 if quadrupole else 2e-3), (quadrupole, rms)


@pytest.mark.parametrize("distance", [0.3, 0.75, 1.5])
def test_multipole_error_falls_with_the_node_size_at_the_order_of_the_expansion(backend, distance):
    """One particle sees a node of 8 particles at distance (in units of the softening
    support: the spline's inner piece, its outer piece, and Newtonian); halving the node's
    size divides the force error by 8 with quadrupoles (the first term left out is third
    order) and by 4 with monopoles.  Inside the support that needs the softened
    derivatives and the trace term (measured ratios with quadrupoles: 8.2, 7.8, 8.1; with
    the trace left out: 4.0, 4.0, 8.1)."""
    softening = 1.0 / SOFTENING_SUPPORT
    pattern = np.random.default_rng(3).uniform(-0.5, 0.5, (8, 3))
    pattern -= pattern.mean(axis=0)
    centre = distance * np.ones(3) / np.sqrt(3)
    for quadrupole, order in ((True, 8.0), (False, 4.0)):
        errors = []
        for size in (0.1, 0.05):
            position = np.vstack([np.zeros(3), centre + size * distance * pattern])
            got = {}
            for method in ("tree", "direct"):
                b = create_backend(backend, 9, precision="f64")
                b.set_arrays(position=position, mass=np.full(9, 1.0 / 9), id=np.arange(9))
                b.sort()
                params = gravity_params(method=method, theta=10.0, softening=softening, quadrupole=quadrupole,
                                       leaf_size=8, group_size=8)  # fmt: skip
                b.build_tree(params)
                stats = b.gravity(params)
                arrays = b.get_arrays("id", "acceleration_gravity")
                got[method] = arrays["acceleration_gravity"][arrays["id"] == 0][0]
                if method == "tree":  # the lone particle sees one node; the node's particles see it and each other
                    assert stats["interactions_mean"] == pytest.approx((1 + 8 * 8) / 9), (size, stats.values)
            errors.append(np.linalg.norm(got["tree"] - got["direct"]) / np.linalg.norm(got["direct"]))
        ratio = errors[0] / errors[1]
        assert 0.8 * order < ratio < 1.25 * order, (quadrupole, errors, ratio)


def test_the_walks_scratch_lists_grow_to_what_a_group_needs(plummer, monkeypatch):
    """The Taichi walk evaluates each group's lists in scratch lists of a fixed capacity,
    one set per CPU thread; a group that does not fit makes them grow and the walk run
    again.  Starting from lists far too small, the forces are the same, bit for bit, and
    so they are with one set per group, in launches of a few groups (the GPU's way, here
    with scratch for 7 groups at a time)."""
    import kernels.taichi.runtime
    import kernels.taichi.tree

    position, mass, _ = plummer
    params = gravity_params(theta=0.7, softening=SOFTENING, quadrupole=True, group_size=64)
    tiny = {"multipoles": 8, "leaves": 2, "particles": 16}
    results = []
    for capacity, per_group in ((None, False), (tiny, False), (None, True)):
        b = create_backend("taichi", N, precision="f64")
        b.set_arrays(position=position, mass=mass, id=np.arange(N))
        b.sort()
        b.build_tree(params)
        if capacity is not None:
            b._tree.scratch_capacity = dict(capacity)
        if per_group:
            monkeypatch.setattr(kernels.taichi.runtime, "cpu_threads", lambda: None)
            monkeypatch.setattr(kernels.taichi.tree, "SCRATCH_BYTES", 7 * b._tree.scratch_slot_bytes())
        b.gravity(params)
        if per_group:  # several launches (fewer slots if the lists grew)
            assert 1 < b._tree.scratch_slots() <= 7 < b._tree.n_groups
        results.append(b.get_arrays("acceleration_gravity", "potential"))
        if capacity is not None:
            grown = b._tree.scratch_capacity
            assert all(grown[key] > capacity[key] for key in capacity), grown
        monkeypatch.undo()
    for result in results[1:]:
        for name in ("acceleration_gravity", "potential"):
            assert np.array_equal(results[0][name], result[name]), name


# -- the adaptive opening criterion (gravity.tolerance, taichi) ---------------------------
def adaptive_errors(plummer, tolerance: float, theta: float = 0.7, precision: str = "f64"):
    """(RMS, largest) relative force error and interactions per particle of the taichi tree
    with the adaptive criterion at tolerance (0: theta alone), its scale taken from a first
    evaluation on the same positions."""
    position, mass, exact = plummer
    b = create_backend("taichi", N, precision=precision)
    b.set_arrays(position=position, mass=mass, id=np.arange(N))
    b.sort()
    params = gravity_params(theta=theta, softening=SOFTENING, tolerance=tolerance)
    for _ in range(2):  # the second walk takes its scale from the first's (adaptive) accelerations
        b.build_tree(params)
        interactions = b.gravity(params)["interactions_mean"]
    err = relative_errors(b, exact)
    return float(np.sqrt(np.mean(err**2))), float(err.max()), interactions


def test_adaptive_opening_bounds_every_particles_relative_error(plummer):
    """Each group opens what its own least |a| needs, so the largest relative error follows
    the tolerance (measured on this sphere: 2.5, 3.8 and 7.2 times it at 1e-3, 1e-4, 1e-5,
    RMS 0.25-1.5 times it), where theta alone leaves the low-|a| centre at 2.3e-2."""
    results = [adaptive_errors(plummer, tolerance) for tolerance in (1e-3, 1e-4, 1e-5)]
    for tolerance, (rms, largest, _) in zip((1e-3, 1e-4, 1e-5), results):
        assert largest <= 10 * tolerance and rms <= 2 * tolerance, (tolerance, rms, largest)
    assert all(a[2] < b[2] for a, b in itertools.pairwise(results)), results  # more interactions
    assert all(a[0] > b[0] for a, b in itertools.pairwise(results)), results


def test_adaptive_opening_is_more_accurate_than_theta_at_lower_cost(plummer):
    """At tolerance 1e-4 (theta 0.7 as the cap): fewer interactions than theta 0.3 alone and a
    smaller RMS and largest error (measured: 3316 against 5641; 6.4e-5 against 4.2e-5 RMS,
    3.8e-4 against 7.5e-4 largest; f32 alike)."""
    adaptive = adaptive_errors(plummer, 1e-4, precision="f32")
    geometric = adaptive_errors(plummer, 0.0, theta=0.3, precision="f32")
    assert adaptive[2] < 0.7 * geometric[2], (adaptive, geometric)
    assert adaptive[1] < geometric[1], (adaptive, geometric)
    assert adaptive[0] < 2 * geometric[0], (adaptive, geometric)


def test_adaptive_opening_first_walks_by_theta_alone(plummer):
    """The first evaluation has no previous |a|: it is walked by theta, and then adaptively
    with that walk's accelerations as the scale, bit for bit as when those are given."""
    position, mass, _ = plummer
    params = gravity_params(theta=0.7, softening=SOFTENING, tolerance=1e-4)
    geometric = dataclasses.replace(params, tolerance=0.0)

    def fresh():
        b = create_backend("taichi", N, precision="f64")
        b.set_arrays(position=position, mass=mass, id=np.arange(N))
        b.sort()
        b.build_tree(params)
        return b

    first = fresh()
    first.gravity(params)
    given = fresh()
    given.gravity(geometric)
    scale = given.get_arrays("acceleration_gravity")["acceleration_gravity"]
    given.set_arrays(acceleration_gravity=np.zeros_like(scale))  # as from a checkpoint: a known scale
    given.set_arrays(acceleration_gravity=scale)
    given.gravity(params)
    for name in ("acceleration_gravity", "potential"):
        assert np.array_equal(first.get_arrays(name)[name], given.get_arrays(name)[name]), name
    assert not np.array_equal(first.get_arrays("acceleration_gravity")["acceleration_gravity"], scale)


def test_adaptive_opening_is_refused_where_it_does_not_exist():
    from sim import Simulation, load_scene
    from sim.scene import SceneError

    with pytest.raises(SceneError, match=r"gravity.tolerance = 0.001: .*gravity.method = 'fmm'"):
        load_scene("scenes/impact.toml", {"gravity.tolerance": 1e-3, "gravity.method": "fmm"})
    scene = load_scene("scenes/impact.toml", {"gravity.tolerance": 1e-3, "run.backend": "reference",
                                              "initial_conditions.particles": 200})  # fmt: skip
    with pytest.raises(SceneError, match=r"gravity.tolerance = 0.001: the reference backend has no adaptive"):
        Simulation(scene)
