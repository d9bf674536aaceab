"""The interface density (kernels/interface_density.py): every backend against brute force,
the plain summation kept bit for bit inside one material, and the pressure error it removes
at an iron/granite interface in pressure equilibrium."""

from __future__ import annotations

import numpy as np
import pytest

import sim
from sim.params import hydro_params
from sim.problems import interface

from .conftest import relative_difference
from .test_sph import density_pass, in_id_order, star_and_halo


def densities(backend_name, hydro, state, material_id):
    b, stats = density_pass(backend_name, "f64", hydro, state, material_id=material_id)
    return in_id_order(b, "density", "smoothing_length"), stats


@pytest.fixture(scope="module")
def state():
    return star_and_halo(1500, seed=7)


@pytest.fixture(scope="module")
def layered(state):
    """Two materials: the inner third of the star by radius, and the rest (with the halo)."""
    r = np.linalg.norm(state[0], axis=1)
    return np.where(r < 0.33, 401, 400)


HYDRO = hydro_params(h_tolerance=1e-10, h_max=5.0, interface_density=True)


def test_interface_density_matches_brute_force(backend, state, layered):
    fast, stats = densities(backend, HYDRO, state, layered)
    exact, exact_stats = densities("reference", HYDRO, state, layered)
    assert stats["interface_particles"] == exact_stats["interface_particles"] > 0
    assert relative_difference(fast["density"], exact["density"]) < 1e-10


def test_inside_one_material_the_density_is_the_summation(backend, state):
    one = np.full(len(state[2]), 400)
    plain, _ = densities(backend, hydro_params(h_tolerance=1e-10, h_max=5.0), state, one)
    treated, stats = densities(backend, HYDRO, state, one)
    assert stats["interface_particles"] == 0
    assert np.array_equal(plain["density"], treated["density"])


def test_interface_density_removes_most_of_the_pressure_error_at_an_interface(backend):
    """Iron beside granite at 10 GPa (scenes/verify/interface.toml, 2686 particles), at
    t = 0: the r.m.s. of P/P0 - 1 within two smoothing lengths of the interfaces, measured
    0.61 with the summation density and 0.35 with the interface density (four iterations);
    asserted below 0.45 against above 0.55."""

    def error(flag: bool) -> float:
        scene = sim.load_scene(
            "scenes/verify/interface.toml",
            {"run.backend": backend, "hydro.interface_density": flag, "run.t_end": 1e-9},
        )
        return interface.measures(sim.Simulation(scene)).rms

    assert error(False) > 0.55
    assert error(True) < 0.45


def test_a_run_of_one_material_leaves_the_interface_density_out():
    """A scene of one material asks for the interface density: the run leaves it out (no
    density stage statistic of it), says so in its log, and gives the plain run's numbers."""
    overrides = {"initial_conditions.resolution": 8, "run.backend": "taichi", "run.t_end": 0.002}
    lines = []
    treated = sim.Simulation(
        sim.load_scene("scenes/verify/sedov.toml", {**overrides, "hydro.interface_density": True}), lines.append
    )
    plain = sim.Simulation(sim.load_scene("scenes/verify/sedov.toml", overrides))
    for run in (treated, plain):
        run.step()
    assert treated.hydro.interface_density is False
    assert any("interface_density: one material" in line for line in lines)
    assert "interface_particles" not in treated.stage_stats["density"]
    assert np.array_equal(treated.particles("density")["density"], plain.particles("density")["density"])
