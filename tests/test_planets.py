"""Layered planets: the hydrostatic profiles (checked against their own equations and against
SWIFT's DemoImpact bodies), the particles placed on them, the impact orbit (against woma's),
and the scene's errors."""

from __future__ import annotations

import math

import numpy as np
import pytest

import sim
from sim.eos import IdealGas, for_material
from sim.initial_conditions import impact_orbit
from sim.planets import LayerSpec, layer_specs, place_particles, solve_profile
from sim.scene import SceneError, read_toml, validate
from sim.units import G_SI

M_EARTH = 5.9724e24
R_EARTH = 6.371e6


@pytest.fixture(scope="module")
def rocky_earth():
    """An Earth mass of Tillotson iron (30%) under granite, isothermal at 300 K."""
    layers = [LayerSpec(100, 0.3 * M_EARTH, "isothermal"), LayerSpec(101, 0.7 * M_EARTH, "isothermal")]
    return solve_profile(layers, 1e5, 300.0)


@pytest.fixture(scope="module")
def adiabatic_earth():
    layers = [LayerSpec(100, 0.3 * M_EARTH, "adiabatic"), LayerSpec(101, 0.7 * M_EARTH, "adiabatic")]
    return solve_profile(layers, 1e5, 300.0)


def test_a_profile_solves_its_own_equations(adiabatic_earth):
    """dP/dr = -G m rho / r^2 and dm/dr = 4 pi r^2 rho between the profile's points (within
    each layer), the layer masses as given, P and T continuous at the boundary, the density
    jumping there, and u along each layer on the adiabat du = P / rho^2 drho."""
    p = adiabatic_earth
    r, m, rho, P, u = p.radius, p.enclosed_mass, p.density, p.pressure, p.internal_energy
    same = (p.material_id[1:] == p.material_id[:-1]) & (r[:-1] > 0.05 * p.R)  # the check's own error ~ (dr/r)^2
    mid_r, mid_rho = 0.5 * (r[1:] + r[:-1]), 0.5 * (rho[1:] + rho[:-1])
    dP = np.diff(P) / np.diff(r)
    expected = -G_SI * 0.5 * (m[1:] + m[:-1]) * mid_rho / mid_r**2
    assert np.max(np.abs(dP[same] / expected[same] - 1)) < 2e-3
    dm = np.diff(m) / np.diff(r)
    assert np.max(np.abs(dm[same] / (4 * math.pi * mid_r[same] ** 2 * mid_rho[same]) - 1)) < 2e-3
    assert p.M == pytest.approx(M_EARTH, rel=1e-12)
    core = p.material_id == 100
    assert m[core].max() == pytest.approx(0.3 * M_EARTH, rel=1e-6)
    boundary = np.flatnonzero(np.diff(p.material_id))[0]  # the last core row and the first mantle row
    step = r[boundary + 1] - r[boundary]  # the last mantle step lands on the boundary
    assert abs(P[boundary] - P[boundary + 1]) <= 1.01 * abs(dP[boundary + 1]) * step
    assert p.temperature[boundary + 1] == pytest.approx(p.temperature[boundary], rel=1e-3)
    assert rho[boundary] > 1.5 * rho[boundary + 1]  # iron under granite
    for material_id in (100, 101):  # u along the adiabat, integrated afresh in the test (RK4 between rows)
        eos = for_material(material_id, IdealGas(5 / 3))
        rows = np.flatnonzero(p.material_id == material_id)[::-1]  # from the layer's outer boundary inwards
        x, expected = np.log(rho[rows]), [u[rows[0]]]
        for a, b in zip(x[:-1], x[1:]):
            energy, h = expected[-1], (b - a) / 4
            for k in range(4):
                y = a + k * h

                def f(ln_rho, e):
                    return eos.pressure_sound_speed(np.exp(ln_rho), e)[0][0] / np.exp(ln_rho)

                k1 = f(y, energy)
                k2 = f(y + h / 2, energy + h / 2 * k1)
                k3 = f(y + h / 2, energy + h / 2 * k2)
                energy += h / 6 * (k1 + 2 * k2 + 2 * k3 + f(y + h, energy + h * k3))
            expected.append(energy)
        assert np.max(np.abs(u[rows] / np.array(expected) - 1)) < 1e-4


def test_an_isothermal_profile_keeps_its_temperature(rocky_earth):
    assert np.max(np.abs(rocky_earth.temperature / 300.0 - 1)) < 1e-3
    assert rocky_earth.R / R_EARTH == pytest.approx(0.9725, abs=0.002)  # woma 1.5 (power = 0): 0.9725


def test_the_demo_impact_bodies_have_swifts_radii():
    """SWIFT's DemoImpact (examples/Planetary/DemoImpactInitCond, made with woma) places its
    0.887 and 0.133 Earth-mass bodies (30% ANEOS Fe85Si15, 70% ANEOS forsterite, adiabatic
    from 1 bar and 2000 K) at R = 1.000 and 0.566 Earth radii."""
    for mass, radius in ((0.887, 1.000), (0.133, 0.566)):
        layers = [LayerSpec(402, 0.3 * mass * M_EARTH, "adiabatic"), LayerSpec(400, 0.7 * mass * M_EARTH, "adiabatic")]
        profile = solve_profile(layers, 1e5, 2000.0)
        assert profile.R / R_EARTH == pytest.approx(radius, abs=0.002)


@pytest.mark.parametrize("placement", ["lattice", "seagen"])
def test_particles_follow_the_profile(rocky_earth, placement):
    """The particles' enclosed mass follows the profile's, each layer holds its share of the
    particles, and each particle carries the density and u of its own layer at its radius."""
    placed = place_particles(rocky_earth, 20000, placement, np.random.default_rng(3))
    n = len(placed["mass"])
    assert placed["mass"].sum() == pytest.approx(rocky_earth.M, rel=1e-3)
    assert abs(n - 20000) <= (0 if placement == "lattice" else 0.1 * 20000)  # SEAGen's shells give about N (21473 here)
    r = np.linalg.norm(placed["position"], axis=1)
    if placement == "lattice":  # SEAGen's shells are massive (about 20 here): its enclosed mass steps
        for fraction in (0.3, 0.6, 0.9):
            radius = fraction * rocky_earth.R
            expected = np.interp(radius, rocky_earth.radius, rocky_earth.enclosed_mass)
            assert placed["mass"][r < radius].sum() == pytest.approx(expected, abs=0.01 * rocky_earth.M)
    for material_id in (100, 101):
        rows, s = rocky_earth.material_id == material_id, placed["material_id"] == material_id
        expected = np.interp(r[s], rocky_earth.radius[rows], rocky_earth.density[rows])
        assert np.max(np.abs(placed["density"][s] / expected - 1)) < 0.02
    core = placed["material_id"] == 100
    assert placed["mass"][core].sum() == pytest.approx(0.3 * rocky_earth.M, abs=0.003 * rocky_earth.M)
    assert placed["density"][core].min() > placed["density"][~core].max()
    assert r[core].max() <= rocky_earth.layer_radii[0] * 1.01


def test_the_impact_orbit_matches_woma():
    """Position and velocity a given time before contact, against woma's
    impact_pos_vel_b_v_c_t (Kegerreis et al. 2020, appendix A): the same distance, speed and
    angle between them."""
    from woma.misc.utils import impact_pos_vel_b_v_c_t

    m_t, m_i, r_t, r_i = 0.887 * M_EARTH, 0.133 * M_EARTH, R_EARTH, 0.566 * R_EARTH
    for b, t in ((math.sin(math.radians(45)), 3600.0), (0.1, 1800.0), (0.9, 7200.0)):
        x, v, time_to_contact, v_esc = impact_orbit(m_t, r_t, m_i, r_i, 1.0, b, None, G_SI, t)
        assert time_to_contact == pytest.approx(t, rel=1e-9)
        x_w, v_w = impact_pos_vel_b_v_c_t(b, 1.0, t, r_t, r_i, m_t, m_i, units_v_c="v_esc")
        assert np.linalg.norm(x) == pytest.approx(np.linalg.norm(x_w), rel=1e-4)
        assert np.linalg.norm(v) == pytest.approx(np.linalg.norm(v_w), rel=1e-4)
        angle = np.dot(x, v) / np.linalg.norm(x) / np.linalg.norm(v)
        assert angle == pytest.approx(np.dot(x_w, v_w) / np.linalg.norm(x_w) / np.linalg.norm(v_w), abs=1e-4)


def rocky_scene(**changes):
    raw = read_toml("scenes/rocky_impact.toml")
    for path, value in changes.items():  # a dotted path into the scene; None removes the key
        target = raw
        keys = path.split(".")
        for key in keys[:-1]:
            target = target[key]
        if value is None:
            del target[keys[-1]]
        else:
            target[keys[-1]] = value
    return raw


def test_the_rocky_impact_builds_on_its_orbit():
    """Both bodies, their materials and bodies of origin, the centre-of-mass frame, and the
    relative speed and separation of the orbit that reaches contact at time_to_contact."""
    scene = validate(rocky_scene(**{
        "initial_conditions.particles": 3000, "initial_conditions.settle_crossings": 0.0, "run.backend": "reference",
        "run.precision": "f64",
    }))  # fmt: skip
    simulation = sim.Simulation(scene)
    p = simulation.particles("position", "velocity", "mass", "material_id", "body_id")
    assert set(np.unique(p["material_id"])) == {100, 101}
    assert set(np.unique(p["body_id"])) == {0, 1}
    total = p["mass"].sum()
    assert np.allclose(p["mass"] @ p["position"] / total, 0, atol=1e-12)
    assert np.allclose(p["mass"] @ p["velocity"] / total, 0, atol=1e-12)
    impactor = p["body_id"] == 1
    assert p["mass"][impactor].sum() == pytest.approx(0.1, rel=1e-12)
    relative = [
        p["mass"][impactor] @ p[name][impactor] / p["mass"][impactor].sum()
        - p["mass"][~impactor] @ p[name][~impactor] / p["mass"][~impactor].sum()
        for name in ("position", "velocity")
    ]
    x, v, t, _ = impact_orbit(1.0, 0.98121, 0.1, 0.51989, 1.0, math.sin(math.radians(45)), None, 1.0, 4.47)
    assert np.linalg.norm(relative[0]) == pytest.approx(np.linalg.norm(x), rel=1e-3)
    assert np.linalg.norm(relative[1]) == pytest.approx(np.linalg.norm(v), rel=1e-3)


@pytest.mark.parametrize(
    "changes, message",
    [
        ({"initial_conditions.target.layers": [{"material": "Til_irn", "mass_fraction": 1.0}]},
         r"initial_conditions\.target\.layers\[0\]\.material = 'Til_irn': unknown material \(did you mean 'Til_iron'\?\)"),
        ({"initial_conditions.target.layers": [{"material": 1001, "mass_fraction": 1.0}]},
         r"layers\[0\]\.material = 1001: unknown material"),
        ({"initial_conditions.target.layers": [{"material": "Til_iron", "mass_fraction": 0.3},
                                               {"material": "Til_granite", "mass_fraction": 0.6}]},
         r"initial_conditions\.target\.layers = .*: the layers' mass fractions sum to 0\.9, not 1"),
        ({"initial_conditions.target.file": "body.hdf5"}, r"initial_conditions\.target\.file = 'body\.hdf5': give either a file or mass and layers"),
        ({"initial_conditions.target.mass": None}, r"initial_conditions\.target\.mass: required key is missing"),
        ({"initial_conditions.target.layers": [{"material": "Til_iron", "mass_fraction": 1.0, "colour": 3}]},
         r"'initial_conditions\.target\.layers\[0\]\.colour': unknown key; known: material, mass_fraction, temperature"),
    ],
)  # fmt: skip
def test_bad_bodies_are_one_line(changes, message):
    with pytest.raises(SceneError, match=message):
        validate(rocky_scene(**changes))


@pytest.mark.parametrize(
    "changes, message",
    [
        (
            {"initial_conditions.target.surface_pressure_Pa": 1e15},
            r"Til_granite: no density gives P = 1e\+15 Pa at T = 300 K",
        ),
        (
            {"initial_conditions.target.mass": 3000.0},
            r"a body of 1\.792e\+28 kg needs densities beyond the range of its materials",
        ),
    ],
)
def test_a_profile_that_cannot_be_solved_is_one_line(changes, message):
    scene = validate(rocky_scene(**changes, **{"run.backend": "reference"}))
    with pytest.raises(SceneError, match=message):
        sim.Simulation(scene)


def test_a_bad_body_stops_the_command_line_with_nothing_written(tmp_path, capsys):
    from sim.cli import main

    text = open("scenes/rocky_impact.toml").read().replace('material = "Til_granite"', 'material = "Til_granit"', 1)
    scene = tmp_path / "bad.toml"
    scene.write_text(text)
    out = tmp_path / "out"
    assert main(["run", str(scene), "--out", str(out)]) == 2
    error = capsys.readouterr().err.strip().splitlines()
    assert error == [
        "planetsim: error: initial_conditions.target.layers[1].material = 'Til_granit': unknown material (did you mean 'Til_granite'?)"
    ]
    assert not out.exists()


def test_a_settled_earth_keeps_its_profile(tmp_path, monkeypatch):
    """Tillotson iron + granite, 2e4 particles, settled alone for 4 sound-crossing times (u
    fixed, damped): the SPH density stays within 2% of the profile more than two kernel
    supports from the surface and the core-mantle boundary, and v_rms ends below 1% of
    v_esc.  A second build takes the settled state from the cache."""
    monkeypatch.setenv("PLANETSIM_CACHE", str(tmp_path))
    changes = {
        "initial_conditions.impactor": None, "initial_conditions.particles": 20000,
        "initial_conditions.settle_crossings": 4.0, "run.precision": "f64",
    }  # fmt: skip
    scene = validate(rocky_scene(**changes))
    lines = []
    simulation = sim.Simulation(scene, log=lines.append)
    settled = [line for line in lines if "settled" in line]
    assert len(settled) == 1 and "cached in" in settled[0]
    v_rms = float(settled[0].split("v_rms = ")[1].split(" v_esc")[0])
    assert v_rms < 0.01
    units = simulation.units
    profile = solve_profile(layer_specs(scene.initial_conditions.target, units), 1e5, 300.0)
    p = simulation.particles("position", "density", "material_id", "smoothing_length")
    r = np.linalg.norm(p["position"], axis=1) * units.length_m
    support = p["smoothing_length"] * units.length_m * 1.936492  # Wendland C2: H = gamma h
    away = (r < profile.R - 2 * support) & (np.abs(r - profile.layer_radii[0]) > 2 * support)
    assert away.sum() > 500
    expected = np.empty(len(r))
    for material_id in (100, 101):
        rows, s = profile.material_id == material_id, p["material_id"] == material_id
        expected[s] = np.interp(r[s], profile.radius[rows], profile.density[rows])
    error = p["density"] * units.density_si / expected - 1
    assert np.max(np.abs(error[away])) < 0.02
    again = []
    sim.Simulation(scene, log=again.append)
    assert any("settled state from the cache" in line for line in again)


def single_body(**changes):
    return rocky_scene(**{
        "initial_conditions.impactor": None, "initial_conditions.settle_crossings": 0.0, "run.backend": "reference",
        "run.precision": "f64", "initial_conditions.particles": 1500, **changes,
    })  # fmt: skip


def test_a_spinning_body_turns_as_a_solid_body():
    period = 5.0
    simulation = sim.Simulation(validate(single_body(**{"initial_conditions.target.spin_period": period})))
    p = simulation.particles("position", "velocity")
    omega = 2 * math.pi / period
    expected = omega * np.stack([-p["position"][:, 1], p["position"][:, 0], np.zeros(len(p["position"]))], axis=1)
    assert np.max(np.abs(p["velocity"] - expected)) < 1e-12
    assert np.abs(p["velocity"]).max() > 0.1


def test_a_body_from_a_file_keeps_its_particles(tmp_path):
    """A built body written as a snapshot (SWIFT's format) becomes the impactor of another
    scene: its particles, materials and masses as written, moved onto the orbit."""
    from sim.runner import run

    simulation = sim.Simulation(validate(single_body(**{"initial_conditions.target.mass": 0.1})))
    (tmp_path / "body").mkdir()
    written = run(simulation, tmp_path / "body", steps=0, progress=False).snapshots[-1]
    body = simulation.particles("position", "mass", "material_id", "internal_energy")
    scene = validate(rocky_scene(**{
        "initial_conditions.impactor": {"file": str(written)}, "initial_conditions.settle_crossings": 0.0,
        "initial_conditions.particles": 1500, "run.backend": "reference", "run.precision": "f64",
    }))  # fmt: skip
    both = sim.Simulation(scene).particles("position", "mass", "material_id", "internal_energy", "body_id")
    impactor = both["body_id"] == 1
    assert impactor.sum() == len(body["mass"])
    assert np.array_equal(both["material_id"][impactor], body["material_id"])
    assert np.allclose(both["mass"][impactor], body["mass"], rtol=1e-12)
    assert np.allclose(both["internal_energy"][impactor], body["internal_energy"], rtol=1e-12)
    shape = both["position"][impactor] - both["position"][impactor].mean(axis=0)
    assert np.allclose(shape, body["position"] - body["position"].mean(axis=0), atol=1e-10)


def test_a_body_key_can_be_set_from_the_command_line():
    scene = sim.load_scene(
        "scenes/rocky_impact.toml", ["initial_conditions.impactor.mass=0.2", "initial_conditions.target.spin_period=10"]
    )
    assert scene.initial_conditions.impactor["mass"] == 0.2 and scene.initial_conditions.target["spin_period"] == 10.0
    assert read_toml("scenes/rocky_impact.toml")["initial_conditions"]["impactor"]["mass"] == 0.1
    with pytest.raises(
        SceneError, match=r"--set initial_conditions\.particles\.x: initial_conditions\.particles is not a table"
    ):
        sim.load_scene("scenes/rocky_impact.toml", ["initial_conditions.particles.x=1"])


def test_a_cached_profile_is_the_solved_one_to_the_bit(rocky_earth, tmp_path, monkeypatch):
    """cached_profile solves once and keeps the profile in the cache; the next call reads
    the same arrays back, a damaged file is solved again, and another input is another file."""
    from sim.planets import PROFILE_ARRAYS, cached_profile

    monkeypatch.setenv("PLANETSIM_CACHE", str(tmp_path))
    layers = [LayerSpec(100, 0.3 * M_EARTH, "isothermal"), LayerSpec(101, 0.7 * M_EARTH, "isothermal")]

    def same(profile):
        for name in PROFILE_ARRAYS:
            mine, solved = getattr(profile, name), getattr(rocky_earth, name)
            assert mine.dtype == solved.dtype and np.array_equal(mine, solved), name
        assert (profile.layer_radii, profile.layer_masses) == (rocky_earth.layer_radii, rocky_earth.layer_masses)

    same(cached_profile(layers, 1e5, 300.0))
    (stored,) = (tmp_path / "profiles").glob("*.npz")
    again = cached_profile(layers, 1e5, 300.0)
    same(again)
    assert again.info[-1] == f"profile from the cache {stored}"
    stored.write_bytes(b"not a profile")
    same(cached_profile(layers, 1e5, 300.0))
    assert "from the cache" in cached_profile(layers, 1e5, 300.0).info[-1]  # rewritten
    cached_profile(layers, 2e5, 300.0)
    assert len(list((tmp_path / "profiles").glob("*.npz"))) == 2


def test_settling_on_the_layer_paths(adiabatic_earth, tmp_path, monkeypatch):
    """settle_energy = "layer_path": the path's u is the profile's own at the profile's
    densities; a settled body's every particle has the u of its layer's path at its density
    (kept u: not so, the particles moved), in a cache file of its own; a body from a file
    has no layers, which the scene check says in one line."""
    p = adiabatic_earth
    assert np.array_equal(p.path_internal_energy(p.density, p.material_id), p.internal_energy)
    monkeypatch.setenv("PLANETSIM_CACHE", str(tmp_path))
    spread = {}
    for mode in ("kept", "layer_path"):  # under REMIX, whose run starts from the settled density itself
        changes = {
            "initial_conditions.impactor": None, "initial_conditions.particles": 1000,
            "initial_conditions.settle_crossings": 0.25, "initial_conditions.settle_energy": mode,
            "run.precision": "f64", "hydro.scheme": "remix",
        }  # fmt: skip
        simulation = sim.Simulation(validate(rocky_scene(**changes)), log=lambda line: None)
        units = simulation.units
        target = simulation.scene.initial_conditions.target
        profile = solve_profile(
            layer_specs(target, units), target["surface_pressure_Pa"], target["surface_temperature_K"]
        )
        s = simulation.initial_conditions
        on_path = profile.path_internal_energy(s.density * units.density_si, s.material_id) / units.specific_energy_si
        spread[mode] = float(np.max(np.abs(s.internal_energy / on_path - 1.0)))
    assert spread["layer_path"] < 1e-12 < 1e-3 < spread["kept"], spread
    assert len(list((tmp_path / "settled").glob("target_*.hdf5"))) == 2
    with pytest.raises(SceneError, match='settle_energy = "layer_path": initial_conditions.target comes from a file'):
        validate(rocky_scene(**{
            "initial_conditions.target": {"file": "body.hdf5"}, "initial_conditions.impactor": None,
            "initial_conditions.settle_energy": "layer_path",
        }))  # fmt: skip
