"""The same scene and seed give the same numbers: bit for bit, run to run and for any
number of threads (every kernel is a gather; the only atomics are exact min/max and
integer counts)."""

from __future__ import annotations

import numpy as np
import pytest

import sim
from kernels import available_backends, create_backend


def run(backend: str, threads: int, steps: int = 15) -> dict[str, np.ndarray]:
    scene = sim.load_scene(
        "scenes/impact.toml", {"initial_conditions.particles": 2000, "run.backend": backend, "run.threads": threads}
    )
    simulation = sim.Simulation(scene)
    for _ in range(steps):
        simulation.step()
    return simulation.particles("position", "velocity", "internal_energy", "density", "smoothing_length", "potential")


def test_bitwise_reproducible_across_runs_and_threads(backend):
    first = run(backend, threads=2)
    again = run(backend, threads=2)
    one_thread = run(backend, threads=1)
    for name in first:
        assert np.array_equal(first[name], again[name]), name
        assert np.array_equal(first[name], one_thread[name]), name


@pytest.mark.skipif("taichi" not in available_backends(), reason="Taichi not installed")
def test_backend_from_before_a_reinitialisation_refuses_to_run():
    """Switching precision re-initialises Taichi; older backends release their arrays."""
    old = create_backend("taichi", 10, precision="f64")
    create_backend("taichi", 10, precision="f32")
    with pytest.raises(RuntimeError, match="re-initialised"):
        old.get_arrays("position")


@pytest.mark.skipif("taichi" not in available_backends(), reason="Taichi not installed")
def test_a_resized_backend_computes_what_a_new_one_does():
    """Backend.resize (the MPI domains resize their local backends every step) keeps the
    buffers that only grow (pair and neighbour lists, grid table, tree nodes); after it,
    growing and shrinking, every stage gives what a new backend of that size gives, bit
    for bit."""
    from kernels.arrays import PERSISTENT_ARRAYS

    scene = sim.load_scene("scenes/impact.toml", {"initial_conditions.particles": 2000, "run.precision": "f64"})
    simulation = sim.Simulation(scene)
    simulation.step()
    state = simulation.backend.get_arrays(*PERSISTENT_ARRAYS)

    def evaluate(backend, n: int) -> dict[str, np.ndarray]:
        backend.set_arrays(**{name: values[:n] for name, values in state.items()})
        backend.sort()
        backend.build_grid(simulation.hydro)
        backend.density(simulation.hydro)
        backend.equation_of_state()
        backend.sph_forces(simulation.hydro)
        backend.build_tree(simulation.gravity)
        backend.gravity(simulation.gravity)
        return backend.get_arrays("id", "density", "acceleration_hydro", "internal_energy_rate", "acceleration_gravity")

    def new(n: int):
        backend = create_backend("taichi", n, precision="f64")
        backend.set_materials(simulation.materials)
        return backend

    reused = new(800)
    evaluate(reused, 800)
    for n in (2000, 1200):  # grown past every buffer, then shrunk inside them
        reused.resize(n)
        resized, fresh = evaluate(reused, n), evaluate(new(n), n)
        for name in fresh:
            assert np.array_equal(resized[name], fresh[name]), (n, name)
