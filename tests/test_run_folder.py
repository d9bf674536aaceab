"""A run folder holds one run, whole: its manifest names what it wrote, a second run into it
is refused (or replaces exactly the first run's files with --overwrite), and readers take
only the files the manifest names."""

from __future__ import annotations

import json
import shutil

import pytest

from sim.cli import main
from sim.rundir import MANIFEST, RunFolder

IMPACT = "scenes/impact.toml"
TINY = ["--set", "initial_conditions.particles=400", "--quiet"]


def manifest(out):
    return json.loads((out / MANIFEST).read_text())


def one_error_line(capsys) -> str:
    error = capsys.readouterr().err.strip().splitlines()
    assert len(error) == 1, error
    assert "Traceback" not in error[0]
    return error[0]


def files_and_bytes(folder) -> dict[str, bytes]:
    return {p.name: p.read_bytes() for p in folder.iterdir() if p.is_file()}


@pytest.fixture
def earlier_run(tmp_path):
    """A finished run with snapshots and checkpoints, and a file of the user's beside it."""
    out = tmp_path / "run"
    assert main(["run", IMPACT, "--out", str(out), "--steps", "6", "--snapshot-every", "2",
                 "--checkpoint-every", "2", *TINY]) == 0  # fmt: skip
    (out / "notes.txt").write_text("the user's own file")
    return out


def test_manifest_names_every_file_the_run_wrote(earlier_run):
    written = manifest(earlier_run)
    assert written["status"] == "complete" and written["step"] == 6
    assert written["scene"]["source"] == IMPACT and len(written["scene"]["sha256"]) == 64
    assert written["command"][:2] == ["planetsim", "run"]
    on_disk = {p.name for p in earlier_run.iterdir()} - {MANIFEST, "notes.txt"}
    assert on_disk == set(written["files"])  # nothing unnamed, nothing named that is not there
    assert {"snapshot_0000.hdf5", "snapshot_0002.hdf5", "snapshot_0004.hdf5", "snapshot_0006.hdf5", "checkpoint.hdf5",
            "checkpoint_previous.hdf5", "recording.rrd", "statistics.csv", "timesteps.txt"} == on_disk  # fmt: skip
    assert not any(p.name.endswith(".partial") for p in earlier_run.iterdir())


def test_a_second_run_into_the_folder_is_refused_and_changes_nothing(earlier_run, capsys):
    before = files_and_bytes(earlier_run)
    capsys.readouterr()
    assert main(["run", IMPACT, "--out", str(earlier_run), "--steps", "3", *TINY]) == 2
    line = one_error_line(capsys)
    assert "holds another run" in line and "--overwrite" in line and f"planetsim resume {earlier_run}" in line
    assert files_and_bytes(earlier_run) == before


def test_overwrite_removes_the_earlier_runs_files_and_nothing_else(earlier_run, capsys):
    assert main(["run", IMPACT, "--out", str(earlier_run), "--steps", "3", "--overwrite", *TINY]) == 0
    names = {p.name for p in earlier_run.iterdir()}
    assert "notes.txt" in names and (earlier_run / "notes.txt").read_text() == "the user's own file"
    assert not names & {
        "snapshot_0000.hdf5",
        "snapshot_0002.hdf5",
        "snapshot_0004.hdf5",
        "snapshot_0006.hdf5",
        "checkpoint.hdf5",
    }
    assert manifest(earlier_run)["step"] == 3
    # analyse and resume see the new run only: its snapshot, and no checkpoint of the old one
    capsys.readouterr()
    assert main(["analyse", str(earlier_run), "--quiet"]) == 0
    assert capsys.readouterr().out.startswith("snapshot_0003.hdf5")
    assert main(["resume", str(earlier_run), "--steps", "8", "--quiet"]) == 2
    assert "no checkpoint.hdf5" in one_error_line(capsys)


def test_a_bad_scene_with_overwrite_leaves_the_earlier_run_whole(earlier_run, capsys):
    before = files_and_bytes(earlier_run)
    arguments = ["run", IMPACT, "--out", str(earlier_run), "--overwrite", "--set", "hydro.eta=-1", *TINY]
    assert main(arguments) == 2
    assert "hydro.eta" in one_error_line(capsys)
    assert files_and_bytes(earlier_run) == before


def test_readers_take_only_the_files_the_manifest_names(earlier_run, capsys):
    # a snapshot of another run copied in by hand is not part of this run
    shutil.copy(earlier_run / "snapshot_0002.hdf5", earlier_run / "snapshot_9999.hdf5")
    capsys.readouterr()
    assert main(["analyse", str(earlier_run), "--quiet"]) == 0
    assert capsys.readouterr().out.startswith("snapshot_0006.hdf5")
    assert [step for step, _ in RunFolder.open(earlier_run).snapshots()] == [0, 2, 4, 6]
    # and an overwrite leaves it where it is: the run did not write it
    assert main(["run", IMPACT, "--out", str(earlier_run), "--steps", "1", "--overwrite", *TINY]) == 0
    assert (earlier_run / "snapshot_9999.hdf5").exists()


def test_outputs_without_a_manifest_are_neither_mixed_with_nor_removed(tmp_path, capsys):
    out = tmp_path / "old"
    out.mkdir()
    (out / "statistics.csv").write_text("step,time\n0,0.0\n")
    (out / "snapshot_0200.hdf5").write_bytes(b"an older run's")
    for extra in ([], ["--overwrite"]):
        assert main(["run", IMPACT, "--out", str(out), "--steps", "1", *extra, *TINY]) == 2
        line = one_error_line(capsys)
        assert "no run.json" in line and "snapshot_0200.hdf5" in line
    assert sorted(p.name for p in out.iterdir()) == ["snapshot_0200.hdf5", "statistics.csv"]
    assert main(["resume", str(out), "--quiet"]) == 2
    assert "not a planetsim run folder" in one_error_line(capsys)


def test_a_folder_of_other_files_takes_a_run_beside_them(tmp_path):
    out = tmp_path / "mixed"
    out.mkdir()
    (out / "README").write_text("mine")
    assert main(["run", IMPACT, "--out", str(out), "--steps", "1", *TINY]) == 0
    assert (out / "README").read_text() == "mine" and manifest(out)["status"] == "complete"


def test_the_refusal_offers_resume_only_where_a_checkpoint_is(tmp_path, capsys):
    out = tmp_path / "run"
    assert main(["run", IMPACT, "--out", str(out), "--steps", "2", *TINY]) == 0
    capsys.readouterr()
    assert main(["run", IMPACT, "--out", str(out), "--steps", "2", *TINY]) == 2
    line = one_error_line(capsys)
    assert "choose another --out" in line and "--overwrite" in line and "planetsim resume" not in line
