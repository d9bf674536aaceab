"""The fast multipole method (gravity.method = fmm, kernels/taichi/fmm.py) against direct
summation: its error falls as theta^(p + 1) for its expansion order p, its forces are
mutual (momentum to rounding, where the tree walk's are not), it evaluates only the active
particles when asked, and a simulation with it conserves momentum to rounding."""

from __future__ import annotations

import numpy as np
import pytest

import sim
from kernels import create_backend
from sim.params import gravity_params
from sim.problems.plummer import plummer_positions
from sim.scene import SceneError

from .test_conservation import worst_errors

N = 6000
SOFTENING = 1e-3


@pytest.fixture(scope="module")
def two_clusters():
    """Two Plummer spheres of unequal mass (a clustered, asymmetric distribution), and
    their direct-sum accelerations and potentials (float64, the same softening)."""
    rng = np.random.default_rng(3)
    position = np.concatenate([plummer_positions(N // 2, 1.0, 20.0, rng), plummer_positions(N // 2, 0.5, 20.0, rng)])
    position[N // 2 :] += [3.0, 1.0, 0.0]
    mass = np.concatenate([np.full(N // 2, 1.0), np.full(N // 2, 0.4)]) / N
    b = create_backend("taichi", N, precision="f64")
    b.set_arrays(position=position, mass=mass, id=np.arange(N))
    b.sort()
    b.gravity(gravity_params(method="direct", softening=SOFTENING))
    exact = b.get_arrays("acceleration_gravity", "potential")
    return b, exact


def evaluate(b, **changes):
    params = gravity_params(softening=SOFTENING, **changes)
    b.build_tree(params)
    stats = b.gravity(params)
    return b.get_arrays("acceleration_gravity", "potential", "mass"), stats


def rms_error(acc, exact):
    e = np.linalg.norm(acc - exact, axis=1) / np.linalg.norm(exact, axis=1)
    return float(np.sqrt(np.mean(e * e)))


def momentum_error(got):
    force = got["mass"][:, None] * got["acceleration_gravity"]
    return float(np.linalg.norm(force.sum(axis=0)) / np.linalg.norm(force, axis=1).sum())


@pytest.mark.parametrize("quadrupole, order", [(True, 3), (False, 2)])
def test_error_falls_at_the_order_of_the_expansion(two_clusters, quadrupole, order):
    """Halving theta divides the error by about 2^(p + 1): measured 17.0 for p = 3 (RMS
    3.8e-3 at theta 0.4) and 8.3 for p = 2 (1.5e-2).  A missing or wrong term of the
    expansion would leave a lower order."""
    b, exact = two_clusters
    errors = {}
    for theta in (0.4, 0.2):
        got, _ = evaluate(b, method="fmm", theta=theta, quadrupole=quadrupole)
        errors[theta] = rms_error(got["acceleration_gravity"], exact["acceleration_gravity"])
    assert errors[0.4] < (1e-2 if quadrupole else 3e-2), errors
    assert errors[0.4] / errors[0.2] > 0.6 * 2 ** (order + 1), errors


def test_potential_matches_the_direct_sum(two_clusters):
    """Largest error 8.7e-4 of the largest |potential| at theta 0.4."""
    b, exact = two_clusters
    got, _ = evaluate(b, method="fmm", theta=0.4)
    potential = exact["potential"]
    assert np.abs(got["potential"] - potential).max() < 1e-3 * np.abs(potential).max()


def test_forces_are_mutual_where_the_trees_are_not(two_clusters):
    """Sum m a is zero to rounding with the fmm (measured 6e-16 of sum m |a| in f64); the
    tree walk's forces leave a residual of its force error (measured 1.5e-5)."""
    b, _ = two_clusters
    got, _ = evaluate(b, method="fmm", theta=0.5)
    tree, _ = evaluate(b, method="tree", theta=0.7)
    assert momentum_error(got) < 1e-13
    assert momentum_error(tree) > 1e-7  # the tree's is its force error, not rounding


def test_active_only_changes_only_the_active_particles(two_clusters):
    """With active_only the active particles get what a full evaluation gives them, bit for
    bit, and the others keep their values."""
    b, _ = two_clusters
    full, _ = evaluate(b, method="fmm", theta=0.5)
    params = gravity_params(softening=SOFTENING, method="fmm", theta=0.5)
    active = (np.arange(N) % 3 == 0).astype(np.int32)
    b.set_arrays(
        active=active, acceleration_gravity=np.zeros((N, 3)), potential=np.full(N, 7.0),
    )  # fmt: skip
    b.build_tree(params)
    b.gravity(params, active_only=True)
    got = b.get_arrays("acceleration_gravity", "potential")
    on = active != 0
    assert np.array_equal(got["acceleration_gravity"][on], full["acceleration_gravity"][on])
    assert np.array_equal(got["potential"][on], full["potential"][on])
    assert not got["acceleration_gravity"][~on].any() and (got["potential"][~on] == 7.0).all()


def test_the_lists_grow_past_their_first_capacities(two_clusters):
    """A walk whose stack and pair lists start too short runs again with longer ones and
    gives the same forces."""
    from kernels.taichi import fmm

    b, _ = two_clusters
    before, _ = evaluate(b, method="fmm", theta=0.5)
    b._fmm = fmm.FastMultipole(b._ti_real)
    b._fmm._capacity.update(stack=4, far=10, near=10)
    b._fmm._near_capacity = 8
    after, _ = evaluate(b, method="fmm", theta=0.5)
    assert np.array_equal(after["acceleration_gravity"], before["acceleration_gravity"])
    assert b._fmm._near_capacity > 8


def test_the_gpu_path_gives_the_cpu_paths_forces(two_clusters, monkeypatch):
    """Without CPU threads (on a GPU) each leaf of a launch has its own scratch lists,
    launches of as many leaves as SCRATCH_BYTES holds: run here on the CPU, with launches
    of a few leaves, it gives the same forces bit for bit."""
    from kernels.taichi import fmm, runtime

    b, _ = two_clusters
    before, _ = evaluate(b, method="fmm", theta=0.5)
    monkeypatch.setattr(runtime, "cpu_threads", lambda: None)
    monkeypatch.setattr(fmm, "SCRATCH_BYTES", 20 * fmm.NEAR_CAPACITY * 7)
    after, _ = evaluate(b, method="fmm", theta=0.5)
    assert np.array_equal(after["acceleration_gravity"], before["acceleration_gravity"])
    assert np.array_equal(after["potential"], before["potential"])


def test_f32_forces_are_mutual_to_its_rounding(two_clusters):
    """(Last of the tests on two_clusters: a backend of another precision re-initialises
    Taichi, which releases the fixture's arrays.)"""
    arrays = two_clusters[0].get_arrays("position", "mass", "id")
    f32 = create_backend("taichi", N, precision="f32")
    f32.set_arrays(**arrays)
    f32.sort()
    got, _ = evaluate(f32, method="fmm", theta=0.5)
    assert momentum_error(got) < 1e-6


def test_an_impact_with_the_fmm_conserves_momentum_to_rounding():
    """Through contact (t = 0.87), f64: momentum to rounding (measured 4.0e-15; tree
    gravity: to its force error, 2.8e-4), energy within the bound of
    tests/test_conservation.py (measured 3.0e-4).  (With
    individual steps a particle is kicked by its partners at its own times, not theirs, so
    momentum would hold only to the steps' error, as in any code with block steps.)"""
    energy, momentum = worst_errors({"gravity.method": "fmm", "run.precision": "f64"})
    assert momentum < 1e-12
    assert energy < 1e-3


def test_a_backend_without_the_fmm_refuses_it_by_name():
    scene = sim.load_scene("scenes/impact.toml", {"initial_conditions.particles": 300, "gravity.method": "fmm",
                                                  "run.backend": "reference"})  # fmt: skip
    with pytest.raises(SceneError, match="gravity.method = 'fmm': the reference backend has direct, tree"):
        sim.Simulation(scene)
