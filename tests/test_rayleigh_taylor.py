"""The slab gravity (external.slab_gravity) and the Rayleigh-Taylor problem built on it
(sim/problems/rayleigh_taylor.py): the field and its potential in every backend, its energy,
the hydrostatic start and the linear growth rate."""

from __future__ import annotations

import numpy as np
import pytest

import sim
from kernels import available_backends, create_backend
from kernels.params import ExternalParams
from sim import eos, initial_conditions
from sim.crosscheck import crosscheck
from sim.problems import rayleigh_taylor
from sim.scene import SceneError

SCENE = "scenes/verify/rayleigh_taylor.toml"
SMALL = {"initial_conditions.resolution": 8, "run.threads": 1}

# heights about a plane at y = 1 in a box periodic in y with side 4: the nearest image of the
# plane is at 1, or at 5 for y = 3.5 (offset -1.5), and y = 3 is the far kink (offset +-2)
HEIGHTS = np.array([0.2, 0.9, 1.0, 1.25, 2.9, 3.5, 3.95])
OFFSETS = np.array([-0.8, -0.1, 0.0, 0.25, 1.9, -1.5, -1.05])


@pytest.mark.parametrize("name", available_backends())
def test_slab_force_and_potential_in_every_backend(name):
    g = 2.5
    n = len(HEIGHTS)
    backend = create_backend(name, n, precision="f64", threads=1, periodic_box=(1.0, 4.0, 1.0))
    position = np.stack([np.linspace(0.1, 0.9, n), HEIGHTS, np.full(n, 0.5)], axis=1)
    velocity = np.tile([0.3, -0.2, 0.1], (n, 1))
    backend.set_arrays(position=position, velocity=velocity, velocity_predicted=velocity)
    backend.external(ExternalParams(linear_force=0.0, damping=0.5, slab_gravity=g, slab_plane=1.0))
    out = backend.get_arrays("acceleration_external", "potential")
    expected = -0.5 * velocity
    expected[:, 1] -= g * np.sign(OFFSETS)  # no pull on the plane itself
    np.testing.assert_allclose(out["acceleration_external"], expected, rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(out["potential"], g * np.abs(OFFSETS), rtol=1e-12, atol=1e-14)


def test_slab_gravity_refused_with_self_gravity():
    with pytest.raises(SceneError) as error:
        sim.load_scene(SCENE, {"gravity.enabled": True})
    message = str(error.value)
    assert "external.slab_gravity" in message and "gravity.enabled" in message and "\n" not in message


def test_problem_needs_its_gravity():
    with pytest.raises(SceneError, match="external.slab_gravity = 0: the rayleigh_taylor problem needs"):
        sim.load_scene(SCENE, {"external.slab_gravity": 0.0})


def test_geometry_equal_masses_and_pressure():
    scene = sim.load_scene(SCENE, {"initial_conditions.resolution": 16})
    s = rayleigh_taylor.setup(scene)
    ic = initial_conditions.build(scene, eos.create(scene.eos), 1.0)
    assert ic.n == s.lattices.particles
    assert np.all(ic.mass == ic.mass[0])
    assert np.all((ic.position[:, 1] >= 0) & (ic.position[:, 1] < 4.0))
    heights = s.heights(ic.position)
    light = np.abs(heights) < 1.0
    assert light.sum() == np.prod(s.lattices.light_counts)
    # the rows facing across an interface are the mean of the two row spacings apart
    rows = np.unique(np.round(np.abs(heights), 9))
    gap = rows[rows > 1.0].min() - rows[rows < 1.0].max()
    assert gap == pytest.approx(0.5 * (s.lattices.light_spacing + s.lattices.heavy_row_spacing), rel=1e-6)
    pressure = (scene.eos.gamma - 1.0) * np.where(light, s.density_light, s.density_heavy) * ic.internal_energy
    np.testing.assert_allclose(pressure, s.pressure_at(heights), rtol=1e-12)
    assert 0.25 < s.atwood < 0.4 and s.growth_rate == pytest.approx(np.sqrt(s.atwood * 2 * np.pi), rel=1e-4)


def unseeded(scheme: str, steps: int) -> tuple[float, float, float, float]:
    """(max |v| / (g t), |dE/E|, the mode's M / the default seed's W) after steps steps of the
    box without its seed (W = 1e-12)."""
    overrides = {**SMALL, "initial_conditions.amplitude": 1e-12, "hydro.scheme": scheme}
    simulation = sim.Simulation(sim.load_scene(SCENE, overrides), log=lambda line: None)
    s = rayleigh_taylor.setup(simulation.scene)
    energy = simulation.diagnostics()["E_tot"]
    for _ in range(steps):
        simulation.step()
    p = simulation.particles("position", "velocity", "mass")
    speed = np.linalg.norm(p["velocity"], axis=1).max() / (s.gravity * simulation.time)
    mode = rayleigh_taylor.mode_amplitude(s, p["position"], p["velocity"], p["mass"])
    default_seed = rayleigh_taylor.SCHEMA["amplitude"].default
    return float(speed), abs(simulation.diagnostics()["E_tot"] - energy) / abs(energy), abs(mode) / default_seed


def test_hydrostatic_start_and_energy_with_the_slab_potential():
    """Without its seed the box starts at rest and stays near it: the bulk balances rho g to
    the lattice's rounding (a few 1e-3 g on the finer lattice's slightly flattened cells),
    and only the interfaces' start (each scheme's treatment of the density jump) and the
    field's kinks stir it, in motions along y that do not reach the seeded mode.  Measured
    after 20 steps at resolution 8 (t = 0.14): max |v| 0.21 g t with REMIX, 0.64 g t with the
    standard scheme; |dE/E| 9e-10 and 5e-7 with the slab's potential in E_tot; the mode's
    amplitude at rounding level."""
    remix, remix_energy, remix_mode = unseeded("remix", 20)
    standard, standard_energy, standard_mode = unseeded("standard", 20)
    assert remix < 0.35 and standard < 0.9
    assert remix < 0.6 * standard  # REMIX's interface is the nearer to balance
    assert remix_energy < 1e-6 and standard_energy < 1e-5
    assert remix_mode < 1e-6 and standard_mode < 1e-6


def test_energy_counts_the_slab_potential():
    simulation = sim.Simulation(sim.load_scene(SCENE, SMALL), log=lambda line: None)
    p = simulation.particles("position", "mass")
    s = rayleigh_taylor.setup(simulation.scene)
    expected = float(np.sum(p["mass"] * s.gravity * np.abs(s.heights(p["position"]))))
    assert simulation.diagnostics()["E_pot"] == pytest.approx(expected, rel=1e-12)


@pytest.mark.skipif(len(available_backends()) < 2, reason="needs a second backend")
def test_backends_agree_on_the_slab_scene():
    scene = sim.load_scene(SCENE, SMALL)
    names = [name for name in ("taichi", "warp", "reference") if name in available_backends()]
    initial, final = crosscheck(scene, names, 3)
    assert {"potential", "external acceleration"} <= {d.quantity for d in initial}
    for d in initial:
        assert d.max_relative <= 1e-10, d
    for d in final:
        assert d.max_relative <= 1e-8, d


def test_remix_growth_rate_near_linear_theory():
    """REMIX at resolution 12 to sigma t = 2.5 (5088 particles): measured rate 1.096 sigma
    with k x displacement at most 0.21 (1.057 at resolution 16; the standard scheme's
    interface holds the mode back and turns it over before sigma t = 2)."""
    overrides = {"initial_conditions.resolution": 12, "hydro.scheme": "remix", "run.threads": 1}
    scene = sim.load_scene(SCENE, overrides)
    s = rayleigh_taylor.setup(scene)
    simulation = sim.Simulation(scene, log=lambda line: None)
    series = rayleigh_taylor.AmplitudeSeries(s)
    series(simulation)
    t_end = rayleigh_taylor.END / s.growth_rate
    while simulation.time < t_end * (1 - 1e-9):
        simulation.step(min(simulation.dt, t_end - simulation.time))
        series(simulation)
    result = rayleigh_taylor.growth(s, series.times, series.amplitudes, series.displacements)
    assert abs(result.deviation) < 0.2, result.rate
    assert result.largest_slope < 0.3  # still linear


def test_fitted_rate_recovers_a_sinh_and_refuses_a_turning_curve():
    t = np.linspace(0.5, 2.5, 21)
    wobble = 1.0 + 0.02 * np.sin(15.0 * t)  # the acoustic ringing's size on the displacement
    assert rayleigh_taylor.fitted_rate(t, 3.0 * np.sinh(1.1 * t) * wobble) == pytest.approx(1.1, abs=0.01)
    assert rayleigh_taylor.fitted_rate(t, np.sin(t)) == 0.0
