"""Snapshots in the field's format: swiftsimio loads a real run's snapshot with the right
units, positions lie in [0, BoxSize) and read back to the original coordinates, a file
written by WoMa starts a run with its units converted, bad files stop with one line, and
timesteps.txt logs every step as SWIFT's timesteps file does."""

from __future__ import annotations

import csv
import math

import h5py
import numpy as np
import pytest

from sim.cli import main
from sim.runner import run
from sim.scene import SceneError, load_scene, read_toml, validate
from sim.simulation import Simulation
from sim.snapshot import read_particles, read_snapshot, write_snapshot
from sim.units import Units

IMPACT = "scenes/impact.toml"
SMALL_IMPACT = {"initial_conditions.particles": 400, "run.backend": "reference"}
UNIT_KEYS = {
    "Unit mass in cgs (U_M)",
    "Unit length in cgs (U_L)",
    "Unit time in cgs (U_t)",
    "Unit current in cgs (U_I)",
    "Unit temperature in cgs (U_T)",
}
ARRAYS = ("position", "velocity", "mass", "density", "internal_energy", "smoothing_length", "pressure", "potential",
          "material_id", "body_id")  # fmt: skip


@pytest.fixture(scope="module")
def impact_run(tmp_path_factory):
    """A tiny impact run through sim.runner, and its particles at the end (code units)."""
    out = tmp_path_factory.mktemp("snapshot")
    simulation = Simulation(load_scene(IMPACT, SMALL_IMPACT))
    summary = run(simulation, out, steps=2, progress=False)
    return out, summary.snapshots[-1], simulation.particles(*ARRAYS), simulation.units, simulation.time


# -- the file as SWIFT lays it out -------------------------------------------------------
def test_header_and_units_are_swift_arrays(impact_run):
    _, path, expected, units, time = impact_run
    with h5py.File(path) as f:
        assert set(f["Units"].attrs) == UNIT_KEYS
        for key in UNIT_KEYS:
            assert f["Units"].attrs[key].shape == (1,), key
        assert f["Units"].attrs["Unit length in cgs (U_L)"][0] == pytest.approx(6.371e8, rel=1e-12)
        header = f["Header"].attrs
        for key in ("Time", "Dimension", "NumPart_ThisFile", "NumPart_Total", "NumPart_Total_HighWord", "MassTable",
                    "NumFilesPerSnapshot", "Flag_Entropy_ICs", "BoxSize"):  # fmt: skip
            assert np.asarray(header[key]).ndim == 1, key
        assert header["Time"][0] == time and header["Dimension"][0] == 3
        assert header["NumPart_ThisFile"][0] == header["NumPart_Total"][0] == 400
        assert header["NumPart_Total_HighWord"][0] == 0 and not np.any(header["MassTable"])
        assert header["Flag_Entropy_ICs"][0] == 0 and header["NumFilesPerSnapshot"][0] == 1
        assert f["RuntimePars"].attrs["PeriodicBoundariesOn"][0] == 0
        particles = f["PartType0"]
        for name in ("Coordinates", "Velocities", "Masses", "SmoothingLengths", "InternalEnergies", "ParticleIDs",
                     "MaterialIDs", "Densities", "BodyIDs"):  # fmt: skip
            assert name in particles, name
            for key in ("U_M exponent", "U_L exponent", "U_t exponent", "U_I exponent", "U_T exponent",
                        "a-scale exponent"):  # fmt: skip
                assert particles[name].attrs[key].shape == (1,), (name, key)
        # the GADGET names SWIFT reads initial conditions by, as links to the same data
        for alias, name in (("SmoothingLength", "SmoothingLengths"), ("InternalEnergy", "InternalEnergies"),
                            ("Density", "Densities")):  # fmt: skip
            assert particles[alias].id == particles[name].id
        assert particles["Coordinates"].dtype == np.float64
        assert np.array_equal(particles["ParticleIDs"][()], np.arange(400))
        assert np.array_equal(particles["MaterialIDs"][()], expected["material_id"])
        assert set(particles["MaterialIDs"][()]) == {0}  # the scene's ideal gas, SWIFT's id 0
        assert np.array_equal(particles["BodyIDs"][()], expected["body_id"])
        assert set(particles["BodyIDs"][()]) == {0, 1}


def test_positions_in_the_box_with_the_centre_of_mass_at_its_centre(impact_run):
    _, path, expected, *_ = impact_run
    with h5py.File(path) as f:
        box = f["Header"].attrs["BoxSize"]
        shift = f["Header"].attrs["Shift"]
        x = f["PartType0/Coordinates"][()]
        m = f["PartType0/Masses"][()].astype(np.float64)
    assert box[0] == box[1] == box[2] > 0
    assert np.all(x >= 0) and np.all(x < box)
    assert np.average(x, axis=0, weights=m) == pytest.approx(0.5 * box, abs=1e-12 * box[0])
    # the bodies fill the cube: no particle is closer to a face than the margin
    extent = np.max(np.abs(expected["position"] - np.average(expected["position"], axis=0, weights=m)))
    assert 2 * extent < box[0] < 4 * extent
    assert np.any(np.abs(shift) > 0.1 * box[0])  # the run's frame is centred on 0: the shift is real
    assert np.allclose(x, expected["position"] + shift, rtol=0, atol=4e-16 * box[0])


def test_snapshot_box_gives_the_cube_room_and_keeps_the_centre_of_mass_at_its_centre(tmp_path):
    """run.snapshot_box: the cube SWIFT would run in (it deletes particles that leave it);
    never smaller than the particles' extent; with --snapshot-every the initial state too."""
    out = tmp_path / "run"
    assert main(["run", IMPACT, "--out", str(out), "--steps", "2", "--snapshot-every", "2", "--no-progress",
                 *(f"--set={k}={v}" for k, v in {**SMALL_IMPACT, "run.snapshot_box": 100.0}.items())]) == 0  # fmt: skip
    for step in (0, 2):
        with h5py.File(out / f"snapshot_{step:04d}.hdf5") as f:
            box = f["Header"].attrs["BoxSize"]
            x, m = f["PartType0/Coordinates"][()], f["PartType0/Masses"][()].astype(np.float64)
            assert (f["Header"].attrs["Time"][0] == 0.0) == (step == 0)
        assert np.array_equal(box, [100.0, 100.0, 100.0]), step
        assert np.average(x, axis=0, weights=m) == pytest.approx(0.5 * box, abs=1e-12 * box[0])
        assert np.all(x > 0.4 * box) and np.all(x < 0.6 * box)  # the bodies (about 10 across) in the middle
    scene = load_scene(IMPACT, SMALL_IMPACT)
    initial = read_snapshot(out / "snapshot_0000.hdf5", Units.from_scene(scene.units))
    start = Simulation(scene).particles("position")["position"]
    assert np.allclose(initial["position"], start, rtol=0, atol=1e-12)  # the state before the first step
    # a box smaller than the particles' extent is widened to hold them
    tight = write_snapshot(tmp_path / "tight.hdf5", {**initial, "id": np.arange(len(start))}, time=0.0,
                           units=Units.from_scene(scene.units), open_box=1e-3)  # fmt: skip
    with h5py.File(tight) as f:
        assert 2 * np.max(np.abs(start)) < f["Header"].attrs["BoxSize"][0] < 40
        assert np.all(f["PartType0/Coordinates"][()] > 0)


def test_snapshot_box_of_a_periodic_problem_is_refused():
    with pytest.raises(SceneError, match=r"run.snapshot_box = 2.0: .*periodic box"):
        load_scene("scenes/verify/sedov.toml", {"run.snapshot_box": 2.0})


def test_round_trip_gives_the_original_coordinates(impact_run):
    _, path, expected, units, time = impact_run
    data = read_snapshot(path, units)
    with h5py.File(path) as f:
        box = f["Header"].attrs["BoxSize"][0]
    assert np.max(np.abs(data["position"] - expected["position"])) <= 4 * np.finfo(np.float64).eps * box
    for name in ("velocity", "mass", "internal_energy", "smoothing_length", "density"):
        assert np.array_equal(data[name], expected[name].astype(np.float64)), name
    assert np.array_equal(data["material_id"], expected["material_id"])
    assert np.array_equal(data["body_id"], expected["body_id"])
    assert data["time"] == time and data["periodic_box"] is None
    # and as initial conditions of a new run
    raw = read_toml(IMPACT)
    raw["run"]["backend"] = "reference"
    raw["initial_conditions"] = {"type": "snapshot", "file": str(path)}
    scene = validate(raw)
    restarted = Simulation(scene).particles("position", "body_id", "material_id")
    assert np.allclose(restarted["position"], expected["position"], rtol=0, atol=1e-6 * box)  # f32 run
    assert np.array_equal(restarted["body_id"], expected["body_id"])
    assert np.array_equal(restarted["material_id"], expected["material_id"])


# -- swiftsimio --------------------------------------------------------------------------
def test_swiftsimio_loads_every_field_with_its_units(impact_run):
    import swiftsimio
    import unyt

    _, path, expected, units, time = impact_run
    data = swiftsimio.load(str(path))
    d = unyt.dimensions
    with h5py.File(path) as f:
        shift = f["Header"].attrs["Shift"]
        box = f["Header"].attrs["BoxSize"]
    cm, g, s = units.length_m * 100.0, units.mass_kg * 1000.0, units.time_s
    fields = {  # swiftsimio's name: (the run's values, their dimension, the factor to cgs)
        "coordinates": (expected["position"] + shift, d.length, cm),
        "velocities": (expected["velocity"], d.velocity, cm / s),
        "masses": (expected["mass"], d.mass, g),
        "densities": (expected["density"], d.density, g / cm**3),
        "internal_energies": (expected["internal_energy"], d.length**2 / d.time**2, cm**2 / s**2),
        "smoothing_lengths": (expected["smoothing_length"], d.length, cm),
        "pressures": (expected["pressure"], d.pressure, g / cm / s**2),
        "potentials": (expected["potential"], d.length**2 / d.time**2, cm**2 / s**2),
        "particle_ids": (np.arange(400), d.dimensionless, 1.0),
        "material_ids": (expected["material_id"], d.dimensionless, 1.0),
        "body_ids": (expected["body_id"], d.dimensionless, 1.0),
    }
    assert set(fields) <= set(data.metadata.gas_properties.field_names)
    for name, (values, dimension, to_cgs) in fields.items():
        field = getattr(data.gas, name)
        assert field is not None, name
        assert field.units.dimensions == dimension, (name, field.units)
        assert np.array_equal(field.value, np.asarray(values).astype(field.dtype)), name
        # swiftsimio rounds the file's units to 5 significant figures
        cgs = field.in_cgs().value if dimension != d.dimensionless else field.value
        assert np.allclose(cgs, values * to_cgs, rtol=2e-5, atol=0), name
    assert data.metadata.n_gas == 400
    assert float(data.metadata.time.to("s").value) == pytest.approx(time * units.time_s, rel=2e-5)
    assert np.allclose(data.metadata.boxsize.to("cm").value, box * cm, rtol=2e-5)
    assert data.metadata.header["Code"] == "planetsim" and "Scene" in data.metadata.header


def test_swiftsimio_projection_holds_the_bodies_in_the_middle(impact_run):
    from swiftsimio import load
    from swiftsimio.visualisation.projection import project_gas

    _, path, expected, units, _ = impact_run
    data = load(str(path))
    image = project_gas(data, resolution=64, project="masses", parallel=False, periodic=False)
    side = data.metadata.boxsize[0]
    total = (image.sum() * (side / 64) ** 2).to("g").value
    assert total == pytest.approx(expected["mass"].sum() * units.mass_kg * 1000.0, rel=1e-3)
    rows, columns = np.nonzero(image.value > 0.01 * image.value.max())
    assert rows.min() > 0 and columns.min() > 0 and rows.max() < 63 and columns.max() < 63  # nothing at the edges


# -- periodic problems -------------------------------------------------------------------
def test_periodic_snapshot_uses_the_periodic_box(tmp_path):
    out = tmp_path
    simulation = Simulation(load_scene("scenes/verify/sedov.toml", {"initial_conditions.resolution": 8,
                                                                    "run.backend": "reference"}))  # fmt: skip
    path = run(simulation, out, steps=1, progress=False).snapshots[-1]
    position = simulation.particles("position")["position"]
    with h5py.File(path) as f:
        assert np.array_equal(f["Header"].attrs["BoxSize"], [1.0, 1.0, 1.0])
        assert not np.any(f["Header"].attrs["Shift"])
        assert f["RuntimePars"].attrs["PeriodicBoundariesOn"][0] == 1
        x = f["PartType0/Coordinates"][()]
    assert np.all(x >= 0) and np.all(x < 1.0) and np.array_equal(x, position)
    data = read_snapshot(path, simulation.units)
    assert data["periodic_box"] == (1.0, 1.0, 1.0) and np.array_equal(data["position"], position)
    import swiftsimio

    assert np.array_equal(swiftsimio.load(str(path)).gas.coordinates.value, position)


# -- a file written by WoMa --------------------------------------------------------------
@pytest.fixture(scope="module")
def woma_file(tmp_path_factory):
    """A small two-material ball in SI, written by woma in Earth mass / Earth radius / s units
    and shifted into a 20 Earth-radius box, as WoMa's users write SWIFT initial conditions."""
    from woma.misc.io import save_particle_data
    from woma.misc.utils import Conversions

    rng = np.random.default_rng(3)
    n = 300
    R_earth, M_earth = 6.371e6, 5.9724e24
    direction = rng.normal(size=(n, 3))
    radius = R_earth * rng.uniform(0, 1, n) ** (1 / 3)
    si = {
        "pos": direction / np.linalg.norm(direction, axis=1)[:, None] * radius[:, None] + [1e5, -2e5, 3e5],
        "vel": rng.normal(scale=300.0, size=(n, 3)),
        "m": np.full(n, M_earth / n) * rng.uniform(0.9, 1.1, n),
        "h": rng.uniform(0.8, 1.2, n) * 1.5e6,
        "rho": rng.uniform(3e3, 1e4, n),
        "P": rng.uniform(1e9, 1e11, n),
        "u": rng.uniform(1e6, 5e6, n),
        "mat_id": np.where(radius < 0.5 * R_earth, 401, 400).astype(np.int32),
    }
    path = tmp_path_factory.mktemp("woma") / "woma_ic.hdf5"
    with h5py.File(path, "w") as f:
        save_particle_data(f, si["pos"], si["vel"], si["m"], si["h"], si["rho"], si["P"], si["u"], si["mat_id"],
                           boxsize=20 * R_earth, file_to_SI=Conversions(M_earth, R_earth, 1.0), verbosity=0)  # fmt: skip
    return path, si


def test_woma_file_read_with_unit_conversion(woma_file):
    path, si = woma_file
    units = Units(length_m=1e3, mass_kg=1e20, time_s=100.0)  # km, 1e20 kg, 100 s: nothing like the file's
    data = read_particles(path, units)
    centre_si = np.average(si["pos"], axis=0, weights=si["m"])
    # WoMa shifts by boxsize / 2 and says so nowhere: positions come back in the centre-of-mass frame
    assert "centre-of-mass frame" in data["frame"]
    assert np.allclose(data["position"], (si["pos"] - centre_si) / 1e3, rtol=0, atol=1e-6 * 6.371e3)
    rel = 2e-7  # WoMa stores everything but the positions in float32
    assert np.allclose(data["velocity"], si["vel"] / (1e3 / 100.0), rtol=rel, atol=rel * 300 / 10)
    assert np.allclose(data["mass"], si["m"] / 1e20, rtol=rel, atol=0)
    assert np.allclose(data["smoothing_length"], si["h"] / 1e3, rtol=rel, atol=0)
    assert np.allclose(data["internal_energy"], si["u"] / (1e3 / 100.0) ** 2, rtol=rel, atol=0)
    assert np.allclose(data["density"], si["rho"] / (1e20 / 1e9), rtol=rel, atol=0)
    assert np.allclose(data["pressure"], si["P"] / (1e20 / 1e3 / 100.0**2), rtol=rel, atol=0)
    assert np.array_equal(data["material_id"], si["mat_id"])
    assert np.array_equal(data["body_id"], np.zeros(len(si["m"]), np.int32))
    centred = read_particles(path, units, centre=True)
    weights = centred["mass"] / centred["mass"].sum()
    assert np.allclose(weights @ centred["velocity"], 0.0, atol=1e-12) and np.allclose(
        weights @ centred["position"], 0.0, atol=1e-9
    )


def test_woma_file_as_initial_conditions(woma_file, tmp_path, capsys):
    path, si = woma_file
    scene = tmp_path / "woma.toml"
    scene.write_text(
        '[units]\nlength_m = 6.371e6\nmass_kg = 5.972e24\n[run]\nbackend = "reference"\n'
        f'[initial_conditions]\ntype = "snapshot"\nfile = "{path}"\n[eos]\ntype = "ideal_gas"\n'
    )
    out = tmp_path / "out"
    assert main(["run", str(scene), "--out", str(out), "--steps", "0"]) == 0
    assert "centre-of-mass frame" in capsys.readouterr().err  # the run log says how the file was placed
    data = read_snapshot(out / "snapshot_0000.hdf5", Units(6.371e6, 5.972e24, 1.0))
    centre_si = np.average(si["pos"], axis=0, weights=si["m"])
    assert np.allclose(data["position"], (si["pos"] - centre_si) / 6.371e6, rtol=0, atol=1e-9)
    assert np.allclose(data["mass"], si["m"] / 5.972e24, rtol=2e-7)
    assert np.array_equal(data["material_id"], si["mat_id"])
    scene_units = load_scene(scene).units
    time_s = math.sqrt(scene_units.length_m**3 / (6.67430e-11 * scene_units.mass_kg))
    assert np.allclose(read_snapshot(out / "snapshot_0000.hdf5")["internal_energy"],
                       si["u"] * time_s**2 / 6.371e6**2, rtol=2e-7)  # fmt: skip


# -- bad input ---------------------------------------------------------------------------
def make_snapshot(path, n=30):
    rng = np.random.default_rng(0)
    arrays = {
        "position": rng.normal(size=(n, 3)), "velocity": rng.normal(size=(n, 3)), "mass": np.full(n, 1.0 / n),
        "internal_energy": np.ones(n), "smoothing_length": np.full(n, 0.5), "density": np.ones(n),
        "id": np.arange(n), "material_id": np.zeros(n, np.int32), "body_id": np.zeros(n, np.int32),
    }  # fmt: skip
    return write_snapshot(path, arrays, time=0.0, units=Units(1.0, 1.0, 1.0))


def _set(path, name, change):
    with h5py.File(path, "r+") as f:
        data = f[name][()]
        f[name][...] = change(data)


def _units(path, key, value):
    with h5py.File(path, "r+") as f:
        if value is None:
            del f["Units"].attrs[key]
        else:
            f["Units"].attrs[key] = value


def _truncate(path):
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 3])


def _delete(path, *names):
    with h5py.File(path, "r+") as f:
        for name in names:
            del f[name]


def _nan_row(data):
    data[7] = math.nan
    return data


def _exponent(path):
    with h5py.File(path, "r+") as f:
        f["PartType0/Velocities"].attrs["U_t exponent"] = np.array([-2.0], np.float32)


BAD_FILES = [
    ("damaged", _truncate, "", "cannot"),
    ("not hdf5", lambda p: p.write_text("planetsim"), "", "cannot open as HDF5"),
    ("missing dataset", lambda p: _delete(p, "PartType0/InternalEnergies", "PartType0/InternalEnergy"),
     "PartType0/InternalEnergies", "missing"),
    ("missing group", lambda p: _delete(p, "PartType0"), "PartType0", "no PartType0 group"),
    ("nan", lambda p: _set(p, "PartType0/Velocities", _nan_row), "PartType0/Velocities", "non-finite values (1 of 30 particles, the first at row 7)"),
    ("inf", lambda p: _set(p, "PartType0/Coordinates", lambda x: x * np.inf), "PartType0/Coordinates", "non-finite"),
    ("zero mass", lambda p: _set(p, "PartType0/Masses", lambda m: m * 0), "PartType0/Masses", "must all be > 0"),
    ("negative h", lambda p: _set(p, "PartType0/SmoothingLengths", lambda h: -h), "PartType0/SmoothingLengths", "must all be > 0"),
    ("units text", lambda p: _units(p, "Unit length in cgs (U_L)", "one metre"), "Units/Unit length in cgs (U_L)", "positive finite number"),
    ("units negative", lambda p: _units(p, "Unit mass in cgs (U_M)", np.array([-1.0])), "Units/Unit mass in cgs (U_M)", "positive finite number"),
    ("units nan", lambda p: _units(p, "Unit time in cgs (U_t)", np.array([np.nan])), "Units/Unit time in cgs (U_t)", "positive finite number"),
    ("units missing", lambda p: _units(p, "Unit time in cgs (U_t)", None), "Units/Unit time in cgs (U_t)", "missing"),
    ("no units", lambda p: _delete(p, "Units"), "Units", "no Units group"),
    ("wrong exponent", _exponent, "PartType0/Velocities", "has units U_L^1 U_t^-2, expected U_L^1 U_t^-1"),
]  # fmt: skip


@pytest.mark.parametrize("kind, damage, dataset, problem", BAD_FILES, ids=[b[0] for b in BAD_FILES])
def test_bad_file_is_one_line_exit_2_nothing_written(tmp_path, capsys, kind, damage, dataset, problem):
    path = make_snapshot(tmp_path / "bad.hdf5")
    damage(path)
    with pytest.raises(SceneError):
        read_snapshot(path, Units(1.0, 1.0, 1.0))
    scene = tmp_path / "scene.toml"
    scene.write_text(f'[run]\nbackend = "reference"\n[initial_conditions]\ntype = "snapshot"\nfile = "{path}"\n')
    out = tmp_path / "out"
    code = main(["run", str(scene), "--out", str(out), "--steps", "1", "--quiet"])
    error = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(error) == 1, error
    assert str(path) in error[0] and dataset in error[0] and problem in error[0], error
    assert not out.exists()


def test_write_is_atomic(tmp_path, monkeypatch):
    """A write that fails half way keeps the old snapshot and leaves no temporary file."""
    path = tmp_path / "snapshot_0001.hdf5"
    make_snapshot(path)
    before = path.read_bytes()
    arrays = read_snapshot(path)
    arrays["id"] = np.arange(30)
    monkeypatch.setattr("sim.snapshot._unit_attributes", lambda *a: (_ for _ in ()).throw(RuntimeError("disk full")))
    with pytest.raises(RuntimeError, match="disk full"):
        write_snapshot(path, arrays, time=1.0, units=Units(1.0, 1.0, 1.0))
    assert path.read_bytes() == before and sorted(p.name for p in tmp_path.iterdir()) == [path.name]


# -- timesteps.txt -----------------------------------------------------------------------
def read_timesteps(path):
    lines = path.read_text().splitlines()
    header = [line for line in lines if line.startswith("#")]
    rows = [line.split() for line in lines if line.strip() and not line.startswith("#")]
    return header, [(int(r[0]), float(r[1]), float(r[2]), int(r[3]), float(r[4])) for r in rows]


def test_timesteps_log_matches_statistics(impact_run):
    out, *_ = impact_run
    header, rows = read_timesteps(out / "timesteps.txt")
    assert "Step" in header[-1] and "Time-step" in header[-1] and "Updates" in header[-1]
    assert "Wall-clock time" in header[-1] and "[ms]" in header[-1]
    assert any("805.4" in line and "s)" in line for line in header)  # the time unit in seconds
    statistics = list(csv.DictReader(open(out / "statistics.csv")))
    assert [r[0] for r in rows] == [int(s["step"]) for s in statistics] == [0, 1, 2]
    for row, stats in zip(rows, statistics):
        assert row[1] == float(stats["time"]) and row[2] == float(stats["dt"]) and row[3] == 400
        assert row[4] == pytest.approx(1e3 * float(stats["wall_s"]), abs=1e-3)
    assert rows[1][4] > 0


def test_timesteps_cut_back_on_resume(tmp_path):
    out = tmp_path / "run"
    base = ["--set", "initial_conditions.particles=300", "--quiet"]  # the reference backend cannot checkpoint
    assert main(["run", IMPACT, "--out", str(out), "--steps", "3", "--checkpoint-every", "2", *base]) == 0
    _, before = read_timesteps(out / "timesteps.txt")
    assert [r[0] for r in before] == [0, 1, 2, 3]
    assert main(["resume", str(out), "--steps", "5", "--quiet"]) == 0  # from the checkpoint of step 2
    header, after = read_timesteps(out / "timesteps.txt")
    assert [r[0] for r in after] == [0, 1, 2, 3, 4, 5]  # step 3 once: the first run's row was dropped
    assert len(header) == 3 and header[-1].split()[1] == "Step"  # the header once, not again on resume
    assert [r[1:3] for r in after[:4]] == [r[1:3] for r in before]  # resumed bit for bit
