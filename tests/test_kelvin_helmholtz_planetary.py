"""The planetary Kelvin-Helmholtz set-up (SWIFT's Earth-like example): its initial state
against its definition, its measure on known fields, and its refusals."""

from __future__ import annotations

import numpy as np
import pytest

import sim
from sim.eos import for_material
from sim.problems.interface import lattice_density_factor
from sim.problems.kelvin_helmholtz_planetary import WAVENUMBER, bands, growth, mode_amplitude
from sim.scene import SceneError
from sim.units import Units

SCENE = "scenes/verify/kelvin_helmholtz_planetary.toml"


@pytest.fixture(scope="module")
def state():
    scene = sim.load_scene(SCENE, {"run.backend": "reference", "initial_conditions.resolution": 16})
    b = bands(scene)
    return scene, b, sim.initial_conditions.build(scene, sim.eos.create(scene.eos), 0.0)


def test_bands_have_one_mass_their_densities_and_one_pressure(state):
    """Equal masses; the outer lattice at its density and the inner one at its nominal
    density; each band's u gives P0 at its lattice's SPH density (ANEOS tables); the rows
    facing across each interface are the mean of the two row spacings apart, and across
    the periodic boundary one outer spacing."""
    scene, b, ic = state
    ic_section = scene.initial_conditions
    units = Units.from_scene(scene.units)
    assert np.all(ic.mass == ic.mass[0])
    inner = ic.material_id == 402
    volume = b.box[0] * b.box[1] * b.box[2]
    g = b.lattices
    inner_volume = g.inner_rows * g.inner_row_spacing * b.box[0] * b.box[2]
    assert ic.mass[0] * inner.sum() / inner_volume * units.density_si == pytest.approx(10_000.0, rel=1e-12)
    outer_density = ic.mass[0] * (~inner).sum() / (volume - inner_volume) * units.density_si
    assert outer_density == pytest.approx(5000.0, rel=1e-12)
    factor = lattice_density_factor(scene.hydro)
    for material, rho in ((402, 10_000.0), (400, 5000.0)):
        u = ic.internal_energy[ic.material_id == material][0] * units.specific_energy_si
        pressure = for_material(material).pressure_sound_speed(np.array([factor * rho]), np.array([u]))[0][0]
        assert pressure == pytest.approx(ic_section.pressure_Pa, rel=1e-9)
    rows = np.unique(np.round(ic.position[:, 1], 12))
    gaps = np.diff(rows)
    mean = 0.5 * (g.outer_spacing + g.inner_row_spacing)
    assert np.isclose(gaps, mean, rtol=1e-9).sum() == 2  # the two interfaces
    assert rows[0] + b.box[1] - rows[-1] == pytest.approx(g.outer_spacing, rel=1e-9)
    lower, upper = g.interfaces
    y = ic.position[:, 1]
    assert np.array_equal(inner, (y > lower) & (y < upper))


def test_shear_and_seed(state):
    """v_x = +U inside and -U outside; v_y = A (2 U) sin(4 pi x); the measure of the initial
    field is the seed's amplitude A (2 U), every particle weighted by its volume."""
    scene, b, ic = state
    inner = ic.material_id == 402
    assert np.all(ic.velocity[inner, 0] == b.speed) and np.all(ic.velocity[~inner, 0] == -b.speed)
    seed = scene.initial_conditions.seed * 2.0 * b.speed
    assert np.allclose(ic.velocity[:, 1], seed * np.sin(WAVENUMBER * ic.position[:, 0]), rtol=0, atol=1e-15)
    volume = ic.mass / np.where(inner, b.density_inner, b.density_outer)
    assert mode_amplitude(b, ic.position, ic.velocity, volume) == pytest.approx(seed, rel=1e-12)
    cosine = ic.velocity.copy()
    cosine[:, 1] = seed * np.cos(WAVENUMBER * ic.position[:, 0] + 0.3)  # the phase does not matter
    assert mode_amplitude(b, ic.position, cosine, volume) == pytest.approx(seed, rel=1e-12)


def test_growth_rate_in_units_of_linear_theory(state):
    """A series growing at sigma fits a rate of 1; at half of it, 0.5; too few points in the
    window, NaN."""
    _, b, _ = state
    t = np.linspace(0.0, 0.8, 17) * 2.0 * np.pi / b.growth_rate
    assert growth(b, t, 0.02 * np.exp(b.growth_rate * t)).rate == pytest.approx(1.0, rel=1e-10)
    half = growth(b, t, 0.02 * np.exp(0.5 * b.growth_rate * t))
    assert half.rate == pytest.approx(0.5, rel=1e-10) and half.deviation == pytest.approx(0.5, rel=1e-10)
    assert half.amplitude[0] == 1.0
    assert np.isnan(growth(b, t[:3], np.ones(3)).rate)


def test_growth_takes_a_sample_a_step_late_as_its_time(state):
    """A run's samples come at the first step after each 0.05 tau_KH (0.701 for 0.7): they fit
    over the same samples as a snapshot series at the exact times (0.7 included)."""
    _, b, _ = state
    tau = 2.0 * np.pi / b.growth_rate
    t = np.linspace(0.0, 0.8, 17) * tau
    m = 0.02 * np.exp(b.growth_rate * t) * (1.0 + 0.3 * np.sin(7.0 * t / tau))  # not a pure exponential
    late = t + np.where(t > 0, 0.001 * tau, 0.0)
    assert growth(b, late, m).rate == pytest.approx(growth(b, t, m).rate, rel=1e-2)
    assert growth(b, t, m).rate != pytest.approx(growth(b, t[:-3], m[:-3]).rate, rel=1e-2)  # 0.7 matters here


@pytest.mark.parametrize(
    ("override", "message"),
    [
        ({"initial_conditions.material_outer": "ANEOS_Fe85Si15"}, "initial_conditions.material_outer"),
        ({"initial_conditions.density_inner_kg_m3": 4000.0}, "initial_conditions.density_inner_kg_m3 = 4000"),
        ({"initial_conditions.material_inner": "idg_def"}, "initial_conditions.material_inner"),
        ({"initial_conditions.layers": 2}, "initial_conditions.layers = 2"),
    ],
)
def test_bad_set_ups_are_one_line_naming_the_key(override, message):
    with pytest.raises(SceneError) as error:
        sim.load_scene(SCENE, override)
    assert message in str(error.value) and "\n" not in str(error.value)
