"""planetsim analyse: bound remnants, disk and ejecta found in constructed cases whose answer
is known, and the command end to end on a tiny run (CSV, plot, Rerun recording, bad input)."""

from __future__ import annotations

import csv
import math
import shutil
import subprocess
import sys

import numpy as np
import pytest

from sim.analyse import (
    DISK,
    EJECTA,
    LARGEST,
    ROCHE_FLUID,
    SECOND,
    analyse,
    direct_potential,
    mean_density_radius,
)
from sim.cli import main
from viewer import read_recording

IMPACT = "scenes/impact.toml"


def uniform_sphere(rng, n: int, mass: float, radius: float):
    """n equal particles uniform in a ball, centre of mass exactly at the origin; density M/V."""
    direction = rng.normal(size=(n, 3))
    direction /= np.linalg.norm(direction, axis=1)[:, None]
    x = direction * radius * rng.random(n)[:, None] ** (1.0 / 3.0)
    x -= x.mean(axis=0)
    return x, np.full(n, mass / n), np.full(n, mass / (4.0 / 3.0 * math.pi * radius**3))


def plummer(rng, n: int, mass: float, a: float, cutoff: float):
    """A Plummer sphere cut at ``cutoff`` (positions only) with its analytic density."""
    r = []
    while len(r) < n:
        s = a / np.sqrt(rng.random(2 * n) ** (-2.0 / 3.0) - 1.0)
        r.extend(s[s < cutoff])
    r = np.array(r[:n])
    direction = rng.normal(size=(n, 3))
    direction /= np.linalg.norm(direction, axis=1)[:, None]
    x = direction * r[:, None]
    rho = 3.0 * mass / (4.0 * math.pi * a**3) * (1.0 + r**2 / a**2) ** -2.5
    return x, np.full(n, mass / n), rho


def snapshot(position, velocity, mass, density, G, with_potential=True, **extra):
    data = dict(position=position, velocity=velocity, mass=mass, density=density, time=0.0, **extra)
    if with_potential:
        data["potential"] = direct_potential(position, mass, G)
    return data


def test_direct_potential_matches_pairs():
    x = np.array([[0.0, 0.0, 0.0], [3.0, 0.0, 0.0], [0.0, 4.0, 0.0]])
    m = np.array([1.0, 2.0, 3.0])
    phi = direct_potential(x, m, G=2.0)
    assert phi == pytest.approx([-2.0 * (2 / 3 + 3 / 4), -2.0 * (1 / 3 + 3 / 5), -2.0 * (1 / 4 + 2 / 5)], rel=1e-14)
    soft = direct_potential(x, m, G=1.0, softening=1.0)
    assert soft[0] == pytest.approx(-(2 / math.sqrt(10) + 3 / math.sqrt(17)), rel=1e-14)


def test_two_separating_clumps_are_two_remnants():
    """Two Plummer spheres 30 scale radii apart, separating at 0.5: faster than their mutual
    escape speed there (0.31) but slower than the escape speed of either (1.07 and 1.41 from
    their centres), each cold inside (a 2% velocity jitter).  Each must come out as one
    remnant, exactly its own particles, the heavier first; nothing orbits, nothing escapes."""
    rng = np.random.default_rng(7)
    G = 1.0
    xa, ma, rho_a = plummer(rng, 1500, 1.0, 1.0, 4.0)
    xb, mb, rho_b = plummer(rng, 600, 0.4, 0.7, 2.8)
    v_rel = 0.5
    assert math.sqrt(2 * G * 1.4 / 30.0) < v_rel < math.sqrt(2 * G * 0.4 / 0.7)
    xb = xb + [30.0, 0.0, 0.0]
    va = np.tile([-v_rel * 0.4 / 1.4, 0.0, 0.0], (1500, 1)) + 0.02 * rng.normal(size=(1500, 3))
    vb = np.tile([v_rel * 1.0 / 1.4, 0.0, 0.0], (600, 1)) + 0.02 * math.sqrt(0.4 / 0.7) * rng.normal(size=(600, 3))
    order = rng.permutation(2100)  # interleave the clumps in the arrays
    x, v = np.vstack([xa, xb])[order], np.vstack([va, vb])[order]
    m, rho = np.concatenate([ma, mb])[order], np.concatenate([rho_a, rho_b])[order]
    in_a = order < 1500
    for with_potential in (True, False):
        result = analyse(snapshot(x, v, m, rho, G, with_potential), G)
        assert np.array_equal(result.largest.bound, in_a)
        assert np.array_equal(result.second.bound, ~in_a)
        assert result.largest.mass == pytest.approx(ma.sum(), rel=1e-12)
        assert result.second.mass == pytest.approx(mb.sum(), rel=1e-12)
        assert result.largest.orbiting_mass == 0.0 and result.second.orbiting_mass == 0.0
        assert result.ejecta_mass == 0.0
        assert np.array_equal(result.labels, np.where(in_a, LARGEST, SECOND))
        assert result.largest.converged and result.second.converged
    assert "direct sum" in result.potential_from


@pytest.mark.parametrize("G", [1.0, 0.01])
def test_clump_with_escapers_and_fallers(G):
    """A cold uniform sphere; 50 particles flying out radially at 1.5 times the escape speed
    (of all the mass, from where they are) and 30 at half of it.  The escapers are the
    ejecta, exactly; the slow ones are bound with no angular momentum, so their equivalent
    circular orbit is inside the sphere: they belong to the remnant.  Velocities scale with
    sqrt(G), so a G taken wrongly binds the escapers or frees the fallers."""
    rng = np.random.default_rng(3)
    xs, ms, rho_s = uniform_sphere(rng, 2000, 1.0, 1.0)
    total = 1.0 + 80 * 1e-4

    def radial(count, factor):
        direction = rng.normal(size=(count, 3))
        direction /= np.linalg.norm(direction, axis=1)[:, None]
        r = rng.uniform(1.5, 3.0, count)
        speed = factor * np.sqrt(2.0 * G * total / r)
        return direction * r[:, None], direction * speed[:, None]

    x_esc, v_esc = radial(50, 1.5)
    x_fall, v_fall = radial(30, 0.5)
    x = np.vstack([xs, x_esc, x_fall])
    v = np.vstack([np.zeros((2000, 3)), v_esc, v_fall])
    m = np.concatenate([ms, np.full(80, 1e-4)])
    rho = np.concatenate([rho_s, np.full(80, 1e-3)])
    result = analyse(snapshot(x, v, m, rho, G), G)
    escaper = np.zeros(2080, bool)
    escaper[2000:2050] = True
    assert np.array_equal(result.labels == EJECTA, escaper)
    assert result.ejecta_mass == pytest.approx(50 * 1e-4, rel=1e-12)
    assert result.largest.mass == pytest.approx(ms.sum() + 30 * 1e-4, rel=1e-12)
    assert result.largest.orbiting_mass == 0.0
    assert result.second is None  # the escapers bind nothing to each other
    assert result.G == G


def test_disk_around_a_spinning_body():
    """A uniform sphere (R = 1, M = 1) rotating rigidly at 0.3 of the breakup rate, with 120
    light particles on circular Keplerian orbits in its equatorial plane: 60 between 1.3 and
    2.2 (inside the fluid Roche radius 2.456 R), 60 between 2.8 and 4.5.  The remnant must be
    the sphere exactly (R from its mean density: 1), the disk the 120, the part above the Roche
    radius the outer 60; the spin period 2 pi / 0.3."""
    rng = np.random.default_rng(11)
    G, omega = 1.0, 0.3
    xs, ms, rho_s = uniform_sphere(rng, 1500, 0.5, 1.0)
    # mirrored in z, so the products of inertia xz and yz vanish and L is exactly along the spin
    xs, ms, rho_s = np.vstack([xs, xs * [1.0, 1.0, -1.0]]), np.concatenate([ms, ms]), np.concatenate([rho_s, rho_s]) * 2
    vs = np.cross([0.0, 0.0, omega], xs)
    r = np.concatenate([rng.uniform(1.3, 2.2, 60), rng.uniform(2.8, 4.5, 60)])
    phase = rng.uniform(0.0, 2.0 * math.pi, 120)
    xd = np.stack([r * np.cos(phase), r * np.sin(phase), 0.01 * rng.normal(size=120)], axis=1)
    speed = np.sqrt(G * ms.sum() / r)
    vd = np.stack([-speed * np.sin(phase), speed * np.cos(phase), np.zeros(120)], axis=1)
    x, v = np.vstack([xs, xd]), np.vstack([vs, vd])
    md = np.full(120, 1e-5)
    m, rho = np.concatenate([ms, md]), np.concatenate([rho_s, np.full(120, 1e-4)])
    result = analyse(snapshot(x, v, m, rho, G), G)
    largest = result.largest
    in_disk = np.arange(3120) >= 3000
    assert largest.radius == pytest.approx(1.0, rel=1e-12)
    assert largest.radius_from == "mean density"
    assert np.array_equal(result.labels == DISK, in_disk)
    assert largest.mass == pytest.approx(ms.sum(), rel=1e-12)
    assert largest.orbiting_mass == pytest.approx(md.sum(), rel=1e-12)
    assert largest.roche_radius == pytest.approx(ROCHE_FLUID, rel=1e-12)
    assert largest.orbiting_above_roche == pytest.approx(60 * 1e-5, rel=1e-12)
    assert largest.period == pytest.approx(2.0 * math.pi / omega, rel=1e-9)
    assert largest.spin / np.linalg.norm(largest.spin) == pytest.approx([0.0, 0.0, 1.0], abs=1e-12)
    assert result.ejecta_mass == 0.0 and result.second is None
    # A satellite 8 times denser than the body has a Roche radius half as large: all the disk is above it.
    dense = analyse(snapshot(x, v, m, rho, G), G, satellite_density=8.0 * rho_s[0])
    assert dense.largest.roche_radius == pytest.approx(ROCHE_FLUID / 2.0, rel=1e-12)
    assert dense.largest.orbiting_above_roche == pytest.approx(md.sum(), rel=1e-12)
    # Without densities (a gravity-only run) R is where 95% of the body's mass is: still inside 1.3.
    fallback = analyse(snapshot(x, v, m, None, G), G)
    assert fallback.largest.radius_from == "95% of the mass"
    assert 0.95 < fallback.largest.radius < 1.0
    assert np.array_equal(fallback.labels == DISK, in_disk)


def test_mean_density_radius_weights_by_mass():
    # mass 1 at density 3/(4 pi), mass 3 at 3 times that: <rho> = (1 + 9) / 4 of it, M = 4
    rho0 = 3.0 / (4.0 * math.pi)
    radius = mean_density_radius(np.array([1.0, 3.0]), np.array([rho0, 3.0 * rho0]))
    assert radius == pytest.approx((4.0 / 2.5) ** (1 / 3), rel=1e-14)
    assert mean_density_radius(np.ones(2), np.array([1.0, 0.0])) is None


def test_composition_and_origin_add_up():
    """Masses per material and per body of origin, class by class, add up to the class masses."""
    rng = np.random.default_rng(5)
    x, m, rho = uniform_sphere(rng, 800, 1.0, 1.0)
    material = np.where(np.linalg.norm(x, axis=1) < 0.55, 401, 400)  # an iron core in forsterite
    body = (rng.random(800) < 0.3).astype(np.int32)
    result = analyse(snapshot(x, np.zeros_like(x), m, rho, 1.0, material_id=material, body_id=body), 1.0)
    composition = result.composition[LARGEST]
    assert composition["ANEOS_iron"] == pytest.approx(m[material == 401].sum(), rel=1e-12)
    assert composition["ANEOS_forsterite"] == pytest.approx(m[material == 400].sum(), rel=1e-12)
    assert result.origin[LARGEST][1] == pytest.approx(m[body == 1].sum(), rel=1e-12)
    assert sum(composition.values()) == pytest.approx(result.largest.mass, rel=1e-12)


def test_mixing_fractions_count_each_body_and_material():
    """The impactor's share of the remnant's mantle counts only the non-core materials from
    body 1; the iron fraction the core materials; a class with no mass, or unknown bodies of
    origin, give NaN rather than a number."""
    rng = np.random.default_rng(6)
    x, m, rho = uniform_sphere(rng, 800, 1.0, 1.0)
    material = np.where(np.linalg.norm(x, axis=1) < 0.55, 401, 400)  # an iron core in forsterite
    body = (rng.random(800) < 0.3).astype(np.int32)
    body[material == 401] = 0  # the core is the target's alone
    result = analyse(snapshot(x, np.zeros_like(x), m, rho, 1.0, material_id=material, body_id=body), 1.0)
    mantle = material == 400
    assert result.impactor_fraction(LARGEST, mantle=True) == pytest.approx(
        m[mantle & (body == 1)].sum() / m[mantle].sum(), rel=1e-12
    )
    assert result.impactor_fraction(LARGEST) == pytest.approx(m[body == 1].sum() / m.sum(), rel=1e-12)
    assert result.impactor_fraction(LARGEST, mantle=True) > result.impactor_fraction(LARGEST)  # the core dilutes it
    assert result.iron_fraction(LARGEST) == pytest.approx(m[material == 401].sum() / m.sum(), rel=1e-12)
    assert result.mixing[LARGEST][1].get("ANEOS_iron", 0.0) == 0.0 and result.mixing[LARGEST][0]["ANEOS_iron"] > 0
    assert np.isnan(result.iron_fraction(DISK)) and np.isnan(result.impactor_fraction(DISK))  # nothing orbits
    unknown = analyse(snapshot(x, np.zeros_like(x), m, rho, 1.0, material_id=material), 1.0)
    assert np.isnan(unknown.impactor_fraction(LARGEST, mantle=True))
    assert unknown.iron_fraction(LARGEST) == pytest.approx(result.iron_fraction(LARGEST), rel=1e-12)


# -- the command end to end -----------------------------------------------------------------


@pytest.fixture(scope="module")
def tiny_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("analyse") / "run"
    code = main(["run", IMPACT, "--out", str(out), "--set", "initial_conditions.particles=600", "--steps", "3",
                 "--snapshot-every", "1", "--no-recording", "--quiet"])  # fmt: skip
    assert code == 0
    return out


def analyse_cli(*arguments):
    command = [sys.executable, "-m", "sim", "analyse", *map(str, arguments)]
    return subprocess.run(command, capture_output=True, text=True)


def test_command_prints_the_last_snapshot(tiny_run):
    result = analyse_cli(tiny_run)
    assert result.returncode == 0, result.stderr
    assert result.stdout.startswith("snapshot_0003.hdf5: t = ")
    for expected in ("largest remnant", "second remnant", "disk (bound, r_eq > R)", "ejecta", "idg_def", "M_earth"):
        assert expected in result.stdout
    assert not list(tiny_run.glob("analysis*"))  # one snapshot: printed, nothing written


def test_command_all_writes_csv_plot_and_recording(tiny_run, tmp_path):
    run = tmp_path / "run"
    shutil.copytree(tiny_run, run)
    result = analyse_cli(run, "--all")
    assert result.returncode == 0, result.stderr
    with open(run / "analysis.csv") as f:
        rows = list(csv.DictReader(f))
    assert [int(r["step"]) for r in rows] == [0, 1, 2, 3]  # --snapshot-every writes the initial state too
    for row in rows:
        total = float(row["total_mass [code mass]"])
        assert total == pytest.approx(1.5, rel=1e-6)
        parts = [float(row[f"{c} [code mass]"]) for c in ("lr_mass", "disk_mass", "slr_bound_mass", "ejecta_mass")]
        assert sum(parts) == pytest.approx(total, rel=1e-12)  # the classes partition the particles
        # Three steps in, the planets have not touched: the target and the impactor as built.
        assert float(row["lr_mass [code mass]"]) == pytest.approx(1.0, rel=1e-6)
        assert float(row["slr_mass [code mass]"]) == pytest.approx(0.5, rel=1e-6)
        assert int(row["lr_particles"]) == 400 and int(row["slr_particles"]) == 200
        time_unit = math.sqrt(6.371e6**3 / (6.67430e-11 * 5.972e24))  # the scene's units, G = 1
        assert float(row["time [s]"]) == pytest.approx(float(row["time [code time]"]) * time_unit, rel=1e-12)
    assert float(rows[-1]["lr_mass idg_def [code mass]"]) == pytest.approx(1.0, rel=1e-6)
    try:
        import matplotlib  # noqa: F401

        assert (run / "analysis.png").stat().st_size > 1000
    except ImportError:
        assert not (run / "analysis.png").exists()
    summary = read_recording(run / "analysis.rrd")
    assert summary.classes["particles"] == {1: "largest remnant", 2: "disk", 3: "second remnant", 4: "ejecta"}
    assert sorted(summary.class_counts) == [0, 1, 2, 3]
    assert all(counts == {LARGEST: 400, SECOND: 200} for counts in summary.class_counts.values())
    assert summary.series["analysis/largest/largest_remnant"][3] == pytest.approx(1.0, rel=1e-6)
    assert summary.series["analysis/others/second_remnant"][3] == pytest.approx(0.5, rel=1e-6)
    assert not list(run.glob(".*partial"))


def test_command_all_without_matplotlib_still_writes_csv(tiny_run, tmp_path, monkeypatch, capsys):
    run = tmp_path / "run"
    shutil.copytree(tiny_run, run)
    (run / "analysis.png").write_bytes(b"an old plot")
    monkeypatch.setitem(sys.modules, "matplotlib", None)  # import matplotlib raises ImportError
    assert main(["analyse", str(run), "--all", "--quiet"]) == 0
    error = capsys.readouterr().err.strip().splitlines()
    assert len(error) == 1 and "matplotlib is not installed" in error[0]
    assert (run / "analysis.csv").exists() and (run / "analysis.rrd").exists()
    assert not (run / "analysis.png").exists()


def test_bad_input_is_one_line_exit_2_nothing_written(tiny_run, tmp_path):
    empty = tmp_path / "empty"
    empty.mkdir()
    broken = tmp_path / "broken"
    shutil.copytree(tiny_run, broken)
    (broken / "snapshot_0003.hdf5").write_bytes(b"not an HDF5 file")  # the run's last snapshot
    cases = [
        ((tmp_path / "missing",), "no such directory"),
        ((empty,), "no snapshot_NNNN.hdf5"),
        ((empty, "--all"), "no snapshot_NNNN.hdf5"),
        ((broken,), "snapshot_0003.hdf5"),  # the last snapshot does not read
        ((broken, "--all"), "snapshot_0003.hdf5"),  # two good ones first: still nothing written
        ((tiny_run, "--snapshot", "snapshot_0009.hdf5"), "no such file"),
        ((tiny_run, "--satellite-density", "-1"), "--satellite-density"),
    ]
    for arguments, detail in cases:
        result = analyse_cli(*arguments)
        lines = result.stderr.strip().splitlines()
        assert result.returncode == 2, (arguments, result.stderr)
        assert len(lines) == 1 and detail in lines[0], (arguments, lines)
        assert result.stdout == ""
    assert sorted(p.name for p in empty.iterdir()) == []
    assert not [p.name for p in broken.iterdir() if p.name.startswith(("analysis", ".analysis"))]


def test_snapshot_option_picks_one(tiny_run):
    result = analyse_cli(tiny_run, "--snapshot", tiny_run / "snapshot_0001.hdf5")
    assert result.returncode == 0, result.stderr
    assert result.stdout.startswith("snapshot_0001.hdf5: t = ")


def test_snapshot_without_potentials(tiny_run, tmp_path, monkeypatch, capsys):
    """No Potentials (gravity off, or another code's file): the seeds come from a direct sum,
    with the same answer; above the direct sum's limit: one line, exit code 2."""
    import h5py

    import sim.analyse.snapshots

    path = tmp_path / "snapshot_0003.hdf5"
    shutil.copy(tiny_run / "snapshot_0003.hdf5", path)
    with h5py.File(path, "r+") as f:
        del f["PartType0/Potentials"]
    assert main(["analyse", str(tmp_path)]) == 0
    without = capsys.readouterr().out
    assert "seeds from a direct sum" in without
    assert main(["analyse", str(tiny_run)]) == 0
    with_potentials = capsys.readouterr().out
    assert without.splitlines()[2:] == with_potentials.splitlines()[2:]  # all but the two header lines
    monkeypatch.setattr(sim.analyse.snapshots, "MAX_DIRECT_POTENTIAL", 100)  # where analyse_snapshot_file reads it
    assert main(["analyse", str(tmp_path)]) == 2
    error = capsys.readouterr().err.strip().splitlines()
    assert len(error) == 1 and "no Potentials and 600 particles" in error[0]


def test_snapshot_without_body_ids(tiny_run, tmp_path, capsys):
    """A file without BodyIDs (SWIFT's own snapshots): the body of origin is said to be
    unknown, not put all in the target; contiguous particle-ID ranges give it back."""
    import h5py

    path = tmp_path / "snapshot_0003.hdf5"
    shutil.copy(tiny_run / "snapshot_0003.hdf5", path)
    with h5py.File(path, "r+") as f:
        ids, bodies = f["PartType0/ParticleIDs"][()], f["PartType0/BodyIDs"][()]
        del f["PartType0/BodyIDs"]
    order = np.argsort(ids)
    first_impactor = int(ids[order][np.argmax(bodies[order] == 1)])
    assert np.all(bodies[order] == (ids[order] >= first_impactor))  # the impact scene numbers target first
    assert main(["analyse", str(tmp_path)]) == 0
    unknown = capsys.readouterr().out
    assert "by body of origin: unknown (the snapshot has no BodyIDs" in unknown and "  target " not in unknown
    assert main(["analyse", str(tiny_run)]) == 0
    with_ids = capsys.readouterr().out
    ranges = f"0:{first_impactor},{first_impactor}:{int(ids.max()) + 1}"
    assert main(["analyse", str(tmp_path), "--body-ranges", ranges]) == 0
    from_ranges = capsys.readouterr().out

    def table(text):
        return text.split("by body of origin")[1].splitlines()[1:]

    assert table(from_ranges) == table(with_ids) and "  impactor " in from_ranges
    assert main(["analyse", str(tmp_path), "--body-ranges", f"0:{first_impactor}"]) == 2
    error = capsys.readouterr().err.strip().splitlines()
    assert len(error) == 1 and "particles have IDs in no range" in error[0]
    assert main(["analyse", str(tmp_path), "--body-ranges", "5:2"]) == 2
    assert "must start at or after" in capsys.readouterr().err
