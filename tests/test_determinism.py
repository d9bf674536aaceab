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
