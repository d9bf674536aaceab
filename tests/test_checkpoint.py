"""Checkpoints survive a kill: a run killed with SIGKILL mid-step and resumed ends bit for
bit where an uninterrupted run ends, and its recording still opens.  A checkpoint damaged
anywhere is refused with one line, never read as other numbers, and the one before it is
kept as checkpoint_previous.hdf5."""

from __future__ import annotations

import csv
import json
import os
import re
import resource
import signal
import subprocess
import sys
import time
import warnings
from contextlib import contextmanager
from pathlib import Path

import h5py
import numpy as np
import pytest

from sim.checkpoint import (
    CHECKPOINT,
    METADATA,
    METADATA_CHECKSUM,
    PREVIOUS_CHECKPOINT,
    peek_checkpoint,
    read_checkpoint,
    usable_checkpoints,
    write_checkpoint,
)
from sim.cli import main
from sim.files import StorageError
from sim.scene import SceneError, load_scene
from sim.simulation import Simulation
from viewer import read_recording, recording_is_complete

from .outputs import statistics_without_wall_time

# with both switches on, so that their state (kernels/switches.py) is part of what resumes
RUN = ["scenes/impact.toml", "--steps", "40", "--set", "initial_conditions.particles=500",
       "--set", "hydro.viscosity_switch=true", "--set", "hydro.conduction=true", "--quiet"]  # fmt: skip


@pytest.fixture(scope="module")
def killed_and_resumed(tmp_path_factory):
    root = tmp_path_factory.mktemp("checkpoint")
    killed = root / "killed"
    process = subprocess.Popen(
        [sys.executable, "-m", "sim", "run", RUN[0], "--out", str(killed), *RUN[1:], "--checkpoint-every", "5"]
    )
    deadline = time.time() + 300
    step = -1
    while step < 10 and time.time() < deadline and process.poll() is None:
        time.sleep(0.02)
        try:
            step = read_checkpoint(killed / "checkpoint.hdf5")["step"]
        except Exception:  # noqa: BLE001 - not written yet
            continue
    assert step >= 10, "the run should have written a checkpoint at step 10"
    process.send_signal(signal.SIGKILL)
    process.wait()
    # a killed run's streamed outputs are still under their temporary names, nothing is
    # under a final name that is not whole
    assert not (killed / "recording.rrd").exists() and (killed / ".recording.rrd.partial").exists()
    assert not (killed / "statistics.csv").exists() and (killed / ".statistics.csv.partial").exists()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # a killed recording has no footer: Rerun warns and scans it
        cut = read_recording(killed / ".recording.rrd.partial")
    assert main(["resume", str(killed), "--quiet"]) == 0
    reference = root / "reference"
    assert main(["run", RUN[0], "--out", str(reference), *RUN[1:]]) == 0
    return killed, reference, step, cut


def test_resumed_run_is_bit_for_bit(killed_and_resumed):
    killed, reference, *_ = killed_and_resumed
    with h5py.File(killed / "snapshot_0040.hdf5") as a, h5py.File(reference / "snapshot_0040.hdf5") as b:
        assert a["Header"].attrs["Time"] == b["Header"].attrs["Time"]
        for name in b["PartType0"]:
            assert np.array_equal(a["PartType0"][name][()], b["PartType0"][name][()]), name
    assert statistics_without_wall_time(killed / "statistics.csv") == statistics_without_wall_time(
        reference / "statistics.csv"
    )


def test_killed_recording_is_repaired_and_resume_writes_a_new_one(killed_and_resumed):
    killed, _, step, cut = killed_and_resumed
    # every step up to the checkpoint (when the recording was flushed) is in the cut file
    assert set(range(step + 1)) <= set(cut.steps["stats/energy/total"])
    # the resume rewrote it whole, up to its last complete message: a footer, the same steps
    assert not (killed / ".recording.rrd.partial").exists() and recording_is_complete(killed / "recording.rrd")
    repaired = read_recording(killed / "recording.rrd")
    assert repaired.steps["stats/energy/total"] == cut.steps["stats/energy/total"]
    assert repaired.steps["particles"] == cut.steps["particles"]
    resumed = read_recording(killed / "recording_1.rrd")
    assert max(resumed.steps["stats/energy/total"]) == 40


def test_failed_step_stops_with_one_line_and_a_checkpoint(tmp_path, capsys):
    """A time step far too large (cfl 20) blows the rarefaction apart until a support
    reaches half the periodic box (h_max lets it); after the retries the run stops, names
    the step and the check, and leaves a checkpoint of the last good step."""
    out = tmp_path / "fail"
    code = main(["run", "scenes/verify/sod.toml", "--out", str(out), "--steps", "5", "--quiet",
                 "--set", "initial_conditions.spacing=0.05", "--set", "initial_conditions.width=0.6",
                 "--set", "timestep.cfl=20", "--set", "timestep.acceleration_factor=50", "--set", "guards.retries=1",
                 "--set", "hydro.h_max=2"])  # fmt: skip
    error = capsys.readouterr().err.strip().splitlines()
    assert code == 1 and len(error) == 1, error
    failed = re.search(r"step (\d+): support radius [\d.]+ reaches half of the periodic box", error[0])
    assert failed and "retries with smaller time steps failed" in error[0]
    assert read_checkpoint(out / "checkpoint.hdf5")["step"] == int(failed.group(1)) - 1
    # the checkpoint holds exactly the last good state: resumed, the same step fails the same way
    assert main(["resume", str(out), "--quiet"]) == 1
    assert capsys.readouterr().err.strip() == error[0]
    # what the run simulates is fixed by the checkpoint
    assert main(["resume", str(out), "--quiet", "--set", "hydro.eta=1.3"]) == 2
    assert "resume --set hydro.eta: only timestep.*" in capsys.readouterr().err


def test_resume_with_new_step_controls(tmp_path):
    """resume --set timestep.cfl=...: the run goes on from the checkpoint with the new
    CFL number (the impact scene's step is CFL-limited, so halving cfl halves dt)."""
    out = tmp_path / "run"
    assert main(["run", *RUN[:1], "--out", str(out), "--steps", "10", *RUN[3:], "--checkpoint-every", "10"]) == 0
    assert main(["resume", str(out), "--quiet", "--steps", "14", "--set", "timestep.cfl=0.1"]) == 0
    rows = list(csv.DictReader(open(out / "statistics.csv")))
    assert [int(r["step"]) for r in rows] == list(range(15))
    before, after = float(rows[10]["dt"]), float(rows[11]["dt"])
    assert after == pytest.approx(0.5 * before, rel=0.1)


def test_energy_watchdog(tmp_path, capsys):
    base = [
        "run",
        "scenes/impact.toml",
        "--steps",
        "6",
        "--quiet",
        "--set",
        "initial_conditions.particles=400",
        "--set",
        "guards.energy_tolerance=1e-12",
    ]
    assert main([*base, "--out", str(tmp_path / "stop")]) == 1
    assert "exceeds guards.energy_tolerance = 1e-12" in capsys.readouterr().err
    assert main([*base, "--out", str(tmp_path / "warn"), "--set", "guards.on_energy_error=warn"]) == 0


def test_checkpoint_with_ids_that_are_not_a_permutation_is_refused(tmp_path, capsys):
    """Particles are put in id order by their ids (Simulation.particles), which needs the
    ids to be 0 .. n-1 once each: a checkpoint with a repeated id stops resume with one
    line, before any step."""
    out = tmp_path / "run"
    assert main(["run", *RUN[:1], "--out", str(out), "--steps", "2", *RUN[3:], "--checkpoint-every", "2"]) == 0
    # rewritten with write_checkpoint: edited in place, its checksum would refuse it first
    state = read_checkpoint(out / CHECKPOINT)
    state["arrays"]["id"][1] = state["arrays"]["id"][0]
    write_checkpoint(out / CHECKPOINT, state, state["run"])
    capsys.readouterr()
    assert main(["resume", str(out), "--quiet", "--steps", "4"]) == 2
    error = capsys.readouterr().err.strip().splitlines()
    assert len(error) == 1 and "arrays/id is not a permutation of 0 .. 499" in error[0], error


# -- integrity and rotation, on a checkpoint written directly (no run needed) ----------------
@pytest.fixture(scope="module")
def state() -> dict:
    scene = load_scene("scenes/impact.toml", ["initial_conditions.particles=400"])
    return Simulation(scene).checkpoint_state()


def later(state: dict, steps: int = 1) -> dict:
    """Another valid state: the particles in reverse order (the ids stay a permutation), the
    clock on, so that its every array's bytes differ from state's."""
    arrays = {name: values[::-1].copy() for name, values in state["arrays"].items()}
    return {**state, "arrays": arrays, "step": state["step"] + steps, "time": state["time"] + 0.5 * steps}


def assert_holds(path: Path, state: dict) -> None:
    """The checkpoint at path reads as state, bit for bit."""
    read = read_checkpoint(path)
    assert (read["step"], read["time"]) == (state["step"], state["time"])
    assert read["arrays"].keys() == state["arrays"].keys()
    for name, values in state["arrays"].items():
        assert read["arrays"][name].dtype == values.dtype and np.array_equal(read["arrays"][name], values), name


def damaged_line(path: Path) -> str | None:
    """read_checkpoint's one line for a damaged file, or None where the file reads."""
    try:
        read_checkpoint(path)
    except SceneError as error:
        line = str(error)
        assert "\n" not in line and line.startswith(f"checkpoint '{path}' is damaged: "), line
        return line
    return None


def test_damage_anywhere_is_refused_or_harmless(tmp_path, state):
    """Bytes overwritten at about a hundred places (the superblock, the metadata, the start,
    middle and end of every dataset's data, the end of the file) and truncations at several lengths: each read is
    refused with one line, or (where the bytes were padding) gives the arrays bit for bit.
    Every change inside a dataset's data is refused, naming the dataset."""
    good = write_checkpoint(tmp_path / CHECKPOINT, state, {"run": 1})
    original = good.read_bytes()
    with h5py.File(good, "r") as f:
        data_ranges = {
            name: (dataset.id.get_offset(), dataset.id.get_storage_size()) for name, dataset in f["arrays"].items()
        }
    metadata = original.find(b'"digests"')
    assert metadata > 0 and all(offset is not None for offset, _ in data_ranges.values())
    spread = [0, 8, 40, 100, metadata, metadata + 2000, len(original) - 4]
    spread += [len(original) * k // 10 for k in range(1, 10)]
    inside_data = {
        offset: name
        for name, (start, size) in data_ranges.items()
        for offset in (start, start + size // 2, start + size - 4)
    }
    damaged = tmp_path / "damaged.hdf5"
    for offset in [*spread, *inside_data]:
        changed = bytearray(original)
        changed[offset : offset + 4] = bytes(byte ^ 0x5A for byte in changed[offset : offset + 4])
        damaged.write_bytes(changed)
        line = damaged_line(damaged)
        if offset in inside_data:
            assert line and f"arrays/{inside_data[offset]} does not match its checksum" in line, (offset, line)
        elif line is None:
            assert_holds(damaged, state)
    for length in (0, 1, 8, 100, len(original) // 3, len(original) // 2, len(original) - 1):
        damaged.write_bytes(original[:length])
        line = damaged_line(damaged)
        assert line and "the file is truncated or not HDF5 (" in line, (length, line)


def test_each_kind_of_damage_is_named(tmp_path, state):
    """A dataset or an attribute gone, metadata that is not JSON or that changed (valid JSON
    with another time), an array of another dtype: one line each, saying what."""
    path = tmp_path / CHECKPOINT

    def damaged_by(change) -> str | None:
        write_checkpoint(path, state, {"run": 1})
        with h5py.File(path, "r+") as f:
            change(f)
        return damaged_line(path)

    def other_time(f):
        text = f.attrs[METADATA]
        assert '"time": 0.0' in text
        f.attrs[METADATA] = text.replace('"time": 0.0', '"time": 1.0')

    def other_dtype(f):
        values = f["arrays/mass"][()]
        del f["arrays/mass"]
        f["arrays/mass"] = values.astype(np.float64)

    assert "arrays/velocity is missing" in damaged_by(lambda f: f["arrays"].pop("velocity"))
    assert "arrays/extra is not in its metadata" in damaged_by(lambda f: f["arrays"].create_dataset("extra", data=[1]))
    assert f"its metadata (attribute '{METADATA}') is missing" in damaged_by(lambda f: f.attrs.pop(METADATA))
    assert f"its metadata checksum (attribute '{METADATA_CHECKSUM}') is missing" in damaged_by(
        lambda f: f.attrs.pop(METADATA_CHECKSUM)
    )
    assert "its metadata does not match its checksum" in damaged_by(other_time)
    assert "its metadata does not match its checksum" in damaged_by(lambda f: f.attrs.modify(METADATA, "{broken"))
    assert "arrays/mass is <f8 [400] where its metadata says <f4 [400]" in damaged_by(other_dtype)
    with pytest.raises(SceneError, match=r"^checkpoint '.*nowhere\.hdf5' cannot be read: No such file or directory$"):
        read_checkpoint(tmp_path / "nowhere.hdf5")


def test_checkpoint_without_checksums_still_reads(tmp_path, state):
    """A checkpoint written before the checksums (no digests, no metadata checksum) reads as
    before, unverified, so that runs started then can resume."""
    path = write_checkpoint(tmp_path / CHECKPOINT, state, {"run": 1})
    with h5py.File(path, "r+") as f:
        meta = json.loads(f.attrs[METADATA])
        del meta["digests"]
        f.attrs[METADATA] = json.dumps(meta)
        del f.attrs[METADATA_CHECKSUM]
    assert_holds(path, state)
    with h5py.File(path, "r+") as f:  # unverified, it is still refused when it does not parse
        f.attrs.modify(METADATA, "{broken")
    assert "is damaged: its metadata is not valid JSON (" in damaged_line(path)


def test_peek_reads_the_metadata_alone(tmp_path, state):
    path = write_checkpoint(tmp_path / CHECKPOINT, later(state, 3), {"run": 1})
    meta = peek_checkpoint(path)
    assert (meta["step"], meta["time"], meta["n"]) == (3, 1.5, 400)
    with h5py.File(path, "r+") as f:  # damage that only reading the arrays can see
        f["arrays/velocity"][0] = 1e9
    assert peek_checkpoint(path)["step"] == 3
    assert "arrays/velocity does not match its checksum" in damaged_line(path)
    with h5py.File(path, "r+") as f:
        f.attrs.modify(METADATA, "{broken")
    with pytest.raises(SceneError, match=r"is damaged: its metadata does not match its checksum$"):
        peek_checkpoint(path)


def test_the_replaced_checkpoint_is_kept_as_the_previous(tmp_path, state):
    path = tmp_path / CHECKPOINT
    write_checkpoint(path, state, {"run": 1})
    assert not (tmp_path / PREVIOUS_CHECKPOINT).exists()
    write_checkpoint(path, later(state), {"run": 1})
    assert_holds(path, later(state))
    assert_holds(tmp_path / PREVIOUS_CHECKPOINT, state)
    assert sorted(p.name for p in tmp_path.iterdir()) == [CHECKPOINT, PREVIOUS_CHECKPOINT]
    # the newest damaged: the previous is still there to resume from
    with h5py.File(path, "r+") as f:
        f["arrays/position"][5] = 0.0
    (newest, why), (previous, meta) = usable_checkpoints(tmp_path)
    assert (newest, previous) == (path, tmp_path / PREVIOUS_CHECKPOINT)
    assert isinstance(why, SceneError) and "arrays/position does not match its checksum" in str(why)
    assert meta["step"] == state["step"] and "arrays" not in meta


class Killed(BaseException):
    """Stands for SIGKILL: nothing after it runs, no except clause for Exception sees it."""


@pytest.mark.parametrize("kill_at", range(5))
def test_a_write_killed_at_any_point_leaves_a_complete_checkpoint(tmp_path, state, monkeypatch, kill_at):
    """A third write stopped at each of its file-system operations, in their order (the new
    file is already complete in its temporary name at the first): checkpoint.hdf5 is always
    there and complete, and the previous is never newer than it."""
    path = tmp_path / CHECKPOINT
    write_checkpoint(path, state, {"run": 1})
    write_checkpoint(path, later(state), {"run": 1})
    operations = []

    def stopping(operation):
        def stopped(*args, **kwargs):
            operations.append(operation.__name__)
            if len(operations) > kill_at:
                raise Killed
            return operation(*args, **kwargs)

        return stopped

    for name in ("link", "replace", "fsync"):
        monkeypatch.setattr(os, name, stopping(getattr(os, name)))
    with pytest.raises(Killed):
        write_checkpoint(path, later(state, 2), {"run": 1})
    monkeypatch.undo()
    # the old checkpoint linked as the previous, the new one flushed, renamed, the folder flushed
    assert operations == ["link", "replace", "fsync", "replace", "fsync"][: kill_at + 1]
    steps = read_checkpoint(path)["step"], read_checkpoint(tmp_path / PREVIOUS_CHECKPOINT)["step"]
    assert steps == [(1, 0), (1, 0), (1, 1), (1, 1), (2, 1)][kill_at]


@contextmanager
def disk_with_room(folder: Path, room: int):
    """folder, where writing fails for real past ``room`` bytes; yields the reason that the
    failure gives.  A tmpfs of that size mounted on it where mount is permitted (root);
    elsewhere a file-size limit (RLIMIT_FSIZE), under which a longer write fails."""
    folder.mkdir()
    mounted = subprocess.run(
        ["mount", "-t", "tmpfs", "-o", f"size={room}", "tmpfs", str(folder)], capture_output=True, check=False
    )
    if mounted.returncode == 0:
        try:
            yield "No space left on device [ENOSPC]"
        finally:
            subprocess.run(["umount", str(folder)], check=True)
        return
    limits = resource.getrlimit(resource.RLIMIT_FSIZE)
    handler = signal.signal(signal.SIGXFSZ, signal.SIG_IGN)  # the write fails instead of the process
    resource.setrlimit(resource.RLIMIT_FSIZE, (room, limits[1]))
    try:
        yield "File too large [EFBIG]"
    finally:
        resource.setrlimit(resource.RLIMIT_FSIZE, limits)
        signal.signal(signal.SIGXFSZ, handler)


def test_a_failed_write_leaves_both_checkpoints(tmp_path, state):
    """Two checkpoints of 50 particles fit in the room, the third, of 400, does not:
    StorageError, one line naming the checkpoint, no temporary file left, both checkpoints
    as they were."""
    small = {**state, "n": 50, "arrays": {name: values[:50] for name, values in state["arrays"].items()}}
    small["arrays"]["id"] = np.arange(50, dtype=state["arrays"]["id"].dtype)
    sizes = [write_checkpoint(tmp_path / "size.hdf5", s, {"run": 1}).stat().st_size for s in (small, state)]
    room = 80 * 1024
    pages = -(-sizes[0] // 4096) * 4096  # what a tmpfs gives a file
    assert 2 * pages + 4096 <= room < sizes[1], sizes
    folder = tmp_path / "small"
    with disk_with_room(folder, room) as reason:
        path = folder / CHECKPOINT
        write_checkpoint(path, small, {"run": 1})
        write_checkpoint(path, later(small), {"run": 1})
        with pytest.raises(StorageError) as failed:
            write_checkpoint(path, later(state, 2), {"run": 1})
        assert str(failed.value) == f"cannot write {path}: {reason}"
        assert sorted(p.name for p in folder.iterdir()) == [CHECKPOINT, PREVIOUS_CHECKPOINT]
        assert_holds(path, later(small))
        assert_holds(folder / PREVIOUS_CHECKPOINT, small)


def test_the_guards_name_a_negative_internal_energy(backend):
    """The device's summary counts a particle with u < 0, and the host's check names it,
    in every backend (a kick cannot take u below zero, so the state is set by hand)."""
    from sim.guards import GUARDED_ARRAYS, check_state, failing_particles, smoothing_length_range

    scene = load_scene("scenes/verify/sod.toml", {"initial_conditions.spacing": 0.05, "initial_conditions.width": 0.6,
                                                 "run.backend": backend})  # fmt: skip
    simulation = Simulation(scene)
    b = simulation.backend
    u = b.get_arrays("internal_energy")["internal_energy"].copy()
    u[7] = -1e-3
    b.set_arrays(internal_energy=u)
    summary = b.summarise(*smoothing_length_range(simulation.hydro))
    assert failing_particles(summary, hydro=simulation.hydro, evolves_internal_energy=True) == 1
    failure = check_state(b.get_arrays(*GUARDED_ARRAYS), hydro=simulation.hydro, evolves_internal_energy=True)
    assert failure.message(1).startswith("step 1: negative internal energy for 1 particles: id ")
