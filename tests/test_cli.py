"""The command line end to end: the run directory reads back (Rerun recording, HDF5
snapshot, statistics.csv), and bad input gives one line, exit code 2 and no output."""

from __future__ import annotations

import csv
import shutil
import socket
import subprocess
import sys
from pathlib import Path

import h5py
import numpy as np
import pytest

from sim.cli import main
from sim.diagnostics import STATISTICS_COLUMNS
from viewer import read_recording
from viewer.colormap import DENSITY_CLASS_OFFSET

IMPACT = "scenes/impact.toml"
TINY = ["--set", "initial_conditions.particles=400", "--quiet"]


def read_statistics(path: Path) -> list[dict[str, float]]:
    with open(path) as f:
        reader = csv.reader(f)
        assert tuple(next(reader)) == STATISTICS_COLUMNS
        return [dict(zip(STATISTICS_COLUMNS, map(float, row))) for row in reader]


@pytest.fixture(scope="module")
def impact_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("run") / "impact"
    assert main(["run", IMPACT, "--out", str(out), "--steps", "6", "--every", "2", *TINY]) == 0
    return out


def test_recording_has_expected_frames(impact_run):
    summary = read_recording(impact_run / "recording.rrd")
    assert summary.steps["particles"] == [0, 2, 4, 6]
    assert all(summary.point_counts[step] == 400 for step in (0, 2, 4, 6))
    assert summary.steps["stats/energy/total"] == list(range(7))
    assert summary.has_legend
    materials = {i: label for i, label in summary.classes["particles"].items() if i < DENSITY_CLASS_OFFSET - 1}
    assert materials == {0: "idg_def"}  # the material view: both planets are the scene's gas
    assert len(summary.classes["particles"]) > 10  # and the density classes, which colour the density view
    assert summary.static_class_ids["particles"] == [0] * 400
    rows = read_statistics(impact_run / "statistics.csv")
    assert summary.series["stats/energy/total"][6] == pytest.approx(rows[6]["E_tot"], rel=1e-12)
    rerun = Path(sys.executable).parent / "rerun"
    if rerun.exists():
        assert (
            subprocess.run(
                [str(rerun), "rrd", "verify", str(impact_run / "recording.rrd")], capture_output=True
            ).returncode
            == 0
        )


def test_snapshot_reads_back(impact_run):
    rows = read_statistics(impact_run / "statistics.csv")
    assert [r["step"] for r in rows] == list(range(7)) and all(r["wall_s"] >= 0 for r in rows)
    with h5py.File(impact_run / "snapshot_0006.hdf5") as f:
        assert f["Header"].attrs["Time"][0] == pytest.approx(rows[-1]["time"], rel=1e-12)
        assert f["Header"].attrs["NumPart_Total"][0] == 400
        assert f["Units"].attrs["Unit length in cgs (U_L)"][0] == pytest.approx(6.371e8)
        p = f["PartType0"]
        for name in (
            "Coordinates",
            "Velocities",
            "Masses",
            "Densities",
            "InternalEnergies",
            "SmoothingLengths",
            "Pressures",
            "ParticleIDs",
            "MaterialIDs",
            "BodyIDs",
        ):
            assert name in p, name
        assert p["Coordinates"].shape == (400, 3)
        assert np.array_equal(p["ParticleIDs"][()], np.arange(400))
        assert np.all(p["SmoothingLengths"][()] > 0) and np.all(p["Densities"][()] > 0)
        assert set(np.unique(p["MaterialIDs"][()])) == {0}  # SWIFT's ideal gas: the scene's eos
        assert set(np.unique(p["BodyIDs"][()])) == {0, 1}  # target and impactor
        assert np.sum(p["Masses"][()]) == pytest.approx(1.5, rel=1e-6)
    assert not list(impact_run.glob(".*partial"))


def test_steps_zero_writes_initial_state(tmp_path):
    out = tmp_path / "ic"
    assert main(["run", IMPACT, "--out", str(out), "--steps", "0", *TINY]) == 0
    assert sorted(p.name for p in out.iterdir()) == [
        "recording.rrd", "run.json", "snapshot_0000.hdf5", "statistics.csv", "timesteps.txt"
    ]  # fmt: skip
    assert len(read_statistics(out / "statistics.csv")) == 1
    with h5py.File(out / "snapshot_0000.hdf5") as f:
        assert f["Header"].attrs["Time"][0] == 0.0


PARTICLES_SCENE = """
[initial_conditions]
type = "particles"
positions = [[0.0, 0.0, 0.0], [{x}, 0.0, 0.0]]
masses = [1.0, 1.0]
[hydro]
enabled = false
[gravity]
softening = 0.01
"""

BAD_INPUTS = [
    (["--set", "hydro.etta=1.2"], "hydro.etta", "did you mean 'eta'"),
    (["--set", "gravity.theta=abc"], "gravity.theta", "'abc'"),
    (["--set", "initial_conditions.particles=0"], "initial_conditions.particles = 0", "> 0"),
    (["--set", "initial_conditions.particles=-5"], "initial_conditions.particles = -5", "> 0"),
    (["--set", "initial_conditions.particles=2.5"], "initial_conditions.particles = 2.5", "integer"),
    (["--set", "initial_conditions.target_mass=-1"], "initial_conditions.target_mass = -1", "> 0"),
    (["--set", "gravity.theta=0"], "gravity.theta = 0", "> 0"),
    (["--set", "gravity.theta=-0.5"], "gravity.theta = -0.5", "> 0"),
    (["--set", "timestep.cfl=0"], "timestep.cfl = 0", "> 0"),
    (["--set", "timestep.cfl=nan"], "timestep.cfl = nan", "finite"),
    (["--set", "run.backend=cobol"], "run.backend = 'cobol'", "one of"),
    (["--set", "nosuchsection.key=1"], "nosuchsection", "unknown"),
    (["--steps", "-1"], "--steps = -1", ">= 0"),
]


@pytest.mark.parametrize("arguments, key, detail", BAD_INPUTS, ids=[b[1] for b in BAD_INPUTS])
def test_bad_input_is_one_line_exit_2_nothing_written(tmp_path, capsys, arguments, key, detail):
    out = tmp_path / "out"
    code = main(["run", IMPACT, "--out", str(out), *arguments, "--quiet"])
    error = capsys.readouterr().err.strip().splitlines()
    assert code == 2
    assert len(error) == 1 and key in error[0] and detail in error[0], error
    assert not out.exists()


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


LIVE_MISTAKES = {
    "out under a file": (lambda tmp, port: ["--out", str(tmp / "file" / "run")], "--out", "is a file"),
    "out is a file": (lambda tmp, port: ["--out", str(tmp / "file")], "--out", "not a directory"),
    "connect not a url": (lambda tmp, port: ["--connect", "notaurl"], "--connect notaurl", "rerun+http://"),
    "connect nothing listening": (
        lambda tmp, port: ["--connect", f"rerun+http://127.0.0.1:{_free_port()}/proxy"],
        "--connect",
        "nothing",
    ),
    "serve port in use": (lambda tmp, port: ["--serve", str(port)], "--serve", "in use"),
}


@pytest.mark.parametrize("mistake", LIVE_MISTAKES)
def test_output_and_live_mistakes_are_one_line_before_anything_is_written(tmp_path, capsys, mistake):
    """--out where a file stands, --connect to no viewer, --serve on a taken port: one line
    and exit 2 before the run starts, and no output folder."""
    arguments, key, detail = LIVE_MISTAKES[mistake]
    (tmp_path / "file").write_text("not a folder")
    with socket.socket() as listener:
        listener.bind(("127.0.0.1", 0))
        listener.listen()
        argv = arguments(tmp_path, listener.getsockname()[1])
        if "--out" not in argv:
            argv += ["--out", str(tmp_path / "out")]
        code = main(["run", IMPACT, *argv, *TINY])
    error = capsys.readouterr().err.strip().splitlines()
    assert code == 2
    assert len(error) == 1 and key in error[0] and detail in error[0], error
    assert sorted(p.name for p in tmp_path.iterdir()) == ["file"]
    assert (tmp_path / "file").read_text() == "not a folder"


@pytest.mark.parametrize("x, key", [("nan", "initial_conditions.positions"), ("inf", "initial_conditions.positions")])
def test_non_finite_positions_are_rejected(tmp_path, capsys, x, key):
    scene = tmp_path / "two.toml"
    scene.write_text(PARTICLES_SCENE.format(x=x))
    code = main(["run", str(scene), "--out", str(tmp_path / "out"), "--quiet"])
    error = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(error) == 1 and key in error[0] and "non-finite" in error[0]
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize("text, detail", [("[hydro\nkernel=1", "invalid TOML"), (None, "cannot read")])
def test_unreadable_scene(tmp_path, capsys, text, detail):
    scene = tmp_path / "broken.toml"
    if text is not None:
        scene.write_text(text)
    code = main(["run", str(scene), "--out", str(tmp_path / "out"), "--quiet"])
    error = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(error) == 1 and detail in error[0]
    assert not (tmp_path / "out").exists()


def test_python_dash_m_entry_point(tmp_path):
    """The module entry point, as a newcomer runs it (a separate process)."""
    out = tmp_path / "m"
    bad = subprocess.run(
        [sys.executable, "-m", "sim", "run", IMPACT, "--out", str(out), "--set", "gravity.theta=-1"],
        capture_output=True,
        text=True,
    )
    assert bad.returncode == 2 and bad.stderr.strip().count("\n") == 0 and not out.exists()
    scene = tmp_path / "two.toml"
    scene.write_text(PARTICLES_SCENE.format(x="1.0") + '[run]\nbackend = "reference"\nt_end = 0.5\n')
    good = subprocess.run(
        [sys.executable, "-m", "sim", "run", str(scene), "--out", str(out), "--quiet"], capture_output=True, text=True
    )
    assert good.returncode == 0, good.stderr
    assert (out / "recording.rrd").exists() and list(out.glob("snapshot_*.hdf5"))
    shutil.rmtree(out)
