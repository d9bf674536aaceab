"""Stiff and extreme cases (tests/stress_cases.py, at test size): each runs to its end with
no step failing its checks, conserves energy to a stated bound, keeps its time step above
a stated floor, and its neighbour search and tree walk do not blow up (candidates per
neighbour, interactions per particle).  Each bound is the figure measured with Taichi at
this size, widened as stated; the table in the closing note has the full-size runs."""

from __future__ import annotations

import numpy as np
import pytest

from .stress_cases import run_case

# case: (energy bound, dt floor); measured |dE/E| in the comment
BOUNDS = {
    "stiff_eos": (1e-3, 1e-4),  # 1.2e-4, sound 100x the flow
    "gamma3": (2e-3, 1e-3),  # 4.7e-4
    "mach_1000": (1e-3, 1e-3),  # 2.1e-4
    "sedov_1e8_contrast": (5e-3, 1e-4),  # 1.2e-3
    "impact_10_vesc": (1e-3, 1e-4),  # 2.3e-4 at cfl 0.1 (3.2e-2 at cfl 0.2: strong shocks want the smaller CFL)
    "impact_grazing_b09": (2e-3, 1e-3),  # 7.0e-4
    "impact_mass_ratio_100": (1e-3, 1e-3),  # 4.9e-5
    "escaper_1e6_radii": (1e-3, 1e-3),  # 1.5e-5
    "coincident_particles": (0.05, 1e-3),  # 1.1e-2: eight strongly bound particles
    "single_particle": (1e-12, 1e-3),  # 0
    "two_particles": (1e-3, 1e-3),  # 2.7e-4 (within the orbit)
    "planar": (0.1, 1e-3),  # 2.1e-2: twelve particles on a sheet
}


@pytest.mark.parametrize("case", list(BOUNDS))
def test_stress_case(backend, case):
    energy_bound, dt_floor = BOUNDS[case]
    result = run_case(case, backend, small=True)
    assert result["energy"] <= energy_bound
    assert result["dt_min"] >= dt_floor
    assert result["candidates_per_neighbour"] < 12.0
    # walk groups of up to 128 particles: at most 1185 measured (the 1:100 impact)
    assert result["interactions"] < 1300.0


def test_strong_shock_jump_conditions(primary_backend):
    """Streams at +-1 into each other, Mach 800, at full size (spacing 0.025; at 0.05 the
        shocked layer is only four particles thick): behind the two shocks, which stand 0.1
        either side of x = 1 at t = 0.3, the gas is at rest with u = v^2 / 2 = 0.5 and density
        (gamma + 1)/(gamma - 1) = 4.  Measured with Taichi: 4.12, 0.486 and a residual mean
        speed of 0.08 (post-shock ringing, 8% of the inflow speed).  On Taichi alone: the case's
    stability runs on every backend above, and tests/test_crosscheck.py holds Warp to Taichi on
    this scene."""
    simulation = run_case("mach_1000", primary_backend)["simulation"]
    p = simulation.particles("position", "density", "internal_energy", "velocity")
    shocked = np.abs(p["position"][:, 0] - 1.0) < 0.05
    assert np.mean(p["density"][shocked]) == pytest.approx(4.0, rel=0.05)
    assert np.mean(p["internal_energy"][shocked]) == pytest.approx(0.5, rel=0.05)
    assert np.abs(p["velocity"][shocked, 0]).mean() < 0.1


def test_escaper_does_not_degrade_the_star(backend):
    """The same star with and without a particle at 1e6 radii: the tree and the neighbour
    search cost the same (within 2%)."""
    with_escaper = run_case("escaper_1e6_radii", backend)
    import sim

    scene = sim.load_scene(
        "scenes/stress/escaper.toml", {"run.backend": backend, "initial_conditions.escaper_distance": 0.0}
    )
    alone = sim.Simulation(scene)
    for _ in range(with_escaper["steps"]):
        alone.step()
    assert with_escaper["interactions"] <= 1.02 * alone.stage_stats["gravity"]["interactions_mean"]
    p = with_escaper["simulation"].particles("position")["position"]
    assert p[-1, 0] > 1e6, "the escaper keeps flying"
    assert with_escaper["simulation"].backend.key_box.size < 100.0, "the key box stays on the star"


def test_single_particle_sits_at_h_max(backend):
    simulation = run_case("single_particle", backend)["simulation"]
    assert simulation.particles("smoothing_length")["smoothing_length"][0] == pytest.approx(1.0)
    assert simulation.stage_stats["density"]["h_at_max"] == 1


def test_h_min_clamps_the_shocked_gas(backend):
    """h_min at 0.9 of the smallest initial h: the gas behind the Mach 800 shocks (4x
    compressed, so h would shrink 1.6x) sits at h_min, is counted there, and energy holds as
    well as without the clamp (measured 2.1e-4 both ways, 2312 of 5760 particles at h_min).
    Where h is clamped Omega is 1, since h no longer follows the density."""
    import sim

    from .stress_cases import TEST_SIZE

    overrides = {"run.backend": backend, **TEST_SIZE["mach_1000"]}
    h_start = sim.Simulation(sim.load_scene("scenes/stress/mach_1000.toml", overrides)).particles("smoothing_length")
    h_min = 0.9 * float(h_start["smoothing_length"].min())
    result = run_case("mach_1000", backend, small=True, overrides={"hydro.h_min": h_min})
    h = result["simulation"].particles("smoothing_length")["smoothing_length"]
    at_min = int(np.sum(h <= h_min * (1 + 1e-6)))
    assert h.min() >= h_min * (1 - 1e-6)
    assert at_min > 1000
    assert result["simulation"].stage_stats["density"]["h_at_min"] == at_min
    assert result["energy"] <= BOUNDS["mach_1000"][0]


def test_floors_act_and_are_counted(backend):
    """The cold Mach 800 streams (u = 1.5e-6, rho about 1) with a density floor of 1.5 and
    an internal-energy floor of 1e-4: the pressure of every particle below the density floor
    is evaluated at the floor, every particle below the energy floor is raised to it after
    the step, and both are counted."""
    import sim

    from .stress_cases import TEST_SIZE

    overrides = {
        "run.backend": backend,
        **TEST_SIZE["mach_1000"],
        "hydro.density_floor": 1.5,
        "hydro.internal_energy_floor": 1e-4,
    }
    simulation = sim.Simulation(sim.load_scene("scenes/stress/mach_1000.toml", overrides))
    p = simulation.particles("density", "pressure", "internal_energy")
    low = p["density"] < 1.5
    assert low.any()
    gamma = 5.0 / 3.0
    assert np.allclose(p["pressure"][low], (gamma - 1) * 1.5 * p["internal_energy"][low], rtol=1e-12, atol=0)
    assert simulation.floor_counts["density"] == int(low.sum())
    simulation.step()
    u = simulation.particles("internal_energy")["internal_energy"]
    assert u.min() >= 1e-4
    assert simulation.floor_counts["internal_energy"] > 0


@pytest.mark.parametrize("backend_name", ["taichi", "warp", "reference"])
def test_a_kick_takes_at_most_half_of_u(backend_name):
    """A particle whose du/dt would take it below zero in a kick keeps half its u (as in
    SWIFT); one that gains or loses less is kicked as before, exactly."""
    import sim
    from kernels import available_backends

    if backend_name not in available_backends():
        pytest.skip(f"{backend_name} is not installed")
    scene = sim.load_scene("scenes/impact.toml", {"initial_conditions.particles": 400, "run.backend": backend_name,
                                                 "run.precision": "f64"})  # fmt: skip
    simulation = sim.Simulation(scene)
    backend, dt = simulation.backend, 0.01
    u = backend.get_arrays("internal_energy")["internal_energy"].astype(np.float64)
    falling = np.arange(len(u)) % 2 == 0
    rate = np.where(falling, -10.0 * u / dt, 0.1 * u / dt)  # half a kick: -5 u (capped at -u/2) or +0.05 u
    backend.set_arrays(internal_energy_rate=rate)
    backend.kick(dt, True)
    kicked = backend.get_arrays("internal_energy")["internal_energy"]
    np.testing.assert_array_equal(kicked[falling], u[falling] - 0.5 * u[falling])
    np.testing.assert_array_equal(kicked[~falling], u[~falling] + 0.5 * dt * rate[~falling])
    backend.set_arrays(internal_energy=u, internal_energy_rate=rate)
    backend.kick_drift(dt, True)
    after = backend.get_arrays("internal_energy", "internal_energy_predicted")
    np.testing.assert_array_equal(after["internal_energy"][falling], 0.5 * u[falling])
    np.testing.assert_array_equal(after["internal_energy_predicted"][falling], 0.25 * u[falling])


def test_unsettled_rocky_bodies_run_through_their_cold_surfaces():
    """Bodies placed on their profile without settling: surface particles, cold (300 K)
    and compressed, expand at once; before the kick's limit one of them went below u = 0
    at step 9 and the run stopped."""
    import sim

    scene = sim.load_scene("scenes/rocky_impact.toml", {"initial_conditions.particles": 2000,
                                                       "initial_conditions.settle_crossings": 0.0})  # fmt: skip
    simulation = sim.Simulation(scene)
    e0 = simulation.diagnostics()["E_tot"]
    for _ in range(40):
        simulation.step()
    u = simulation.particles("internal_energy")["internal_energy"]
    assert np.all(u > 0)
    assert abs(simulation.diagnostics()["E_tot"] / e0 - 1.0) < 1e-3
