"""Faults while a run runs, tried for real: signals sent to a running ``planetsim`` process,
a full disk (a small tmpfs), a read-only folder, a folder removed under the run, damaged
checkpoints, resume targets already passed, an unexpected exception, a closed pipe.  Each
ends in one line and a documented exit code, keeps what was written whole, and an
interrupted run resumes to the uninterrupted run's numbers bit for bit."""

from __future__ import annotations

import csv
import errno
import json
import os
import signal
import subprocess
import sys
import time
from contextlib import contextmanager
from pathlib import Path

import h5py
import pytest

from sim.cli import main
from sim.rundir import MANIFEST
from viewer import recording_is_complete

from .outputs import assert_same_run

ROOT = Path(__file__).parents[1]
IMPACT = "scenes/impact.toml"
SMALL = ["--set", "initial_conditions.particles=500", "--quiet"]
STEPS = 60  # the uninterrupted run's length; each is interrupted well before it
LONG = 100_000  # steps of a run that is only ever stopped by a signal
# the processes' own environment: the test session's TI_LOG_LEVEL makes Taichi print a line
ENV = {name: value for name, value in os.environ.items() if name != "TI_LOG_LEVEL"}


def command(*arguments: str) -> list[str]:
    return [sys.executable, "-m", "sim", *arguments]


def start(*arguments: str) -> subprocess.Popen:
    return subprocess.Popen(
        command(*arguments), cwd=ROOT, env=ENV, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True
    )


def steps_written(out: Path) -> int:
    """The last step in the run's statistics (the temporary file while it runs)."""
    for path in (out / ".statistics.csv.partial", out / "statistics.csv"):
        try:
            rows = [row for row in csv.reader(open(path)) if row and row[0].isdigit()]
        except OSError:
            continue
        return int(rows[-1][0]) if rows else -1
    return -1


def wait_for_step(process: subprocess.Popen, out: Path, step: int, timeout: float = 240.0) -> None:
    deadline = time.time() + timeout
    while steps_written(out) < step:
        assert process.poll() is None, f"the run ended early: {process.stderr.read()}"
        assert time.time() < deadline, "the run did not reach its step in time"
        time.sleep(0.02)


def finish(process: subprocess.Popen, timeout: float = 240.0) -> tuple[int, list[str]]:
    _, stderr = process.communicate(timeout=timeout)
    lines = stderr.strip().splitlines()
    assert not any("Traceback" in line for line in lines), stderr
    return process.returncode, lines


def no_half_written_files(out: Path) -> None:
    """Every file under a final name reads whole: snapshots and checkpoints as HDF5, the
    manifest as JSON; temporaries only under .NAME.partial."""
    for path in out.iterdir():
        if path.suffix == ".hdf5":
            with h5py.File(path) as f:
                assert len(f.keys()) > 0
        elif path.name == MANIFEST:
            json.loads(path.read_text())


@pytest.fixture(scope="module")
def uninterrupted(tmp_path_factory):
    out = tmp_path_factory.mktemp("faults") / "uninterrupted"
    assert main(["run", IMPACT, "--out", str(out), "--steps", str(STEPS), "--snapshot-every", "20", *SMALL]) == 0
    return out


@pytest.mark.parametrize("signum, code", [(signal.SIGINT, 130), (signal.SIGTERM, 143)])
def test_a_signal_stops_the_run_with_a_checkpoint_and_resume_is_bit_for_bit(uninterrupted, tmp_path, signum, code):
    out = tmp_path / "run"
    process = start("run", IMPACT, "--out", str(out), "--steps", str(STEPS), "--snapshot-every", "20", *SMALL)
    wait_for_step(process, out, 3)
    process.send_signal(signum)
    returncode, lines = finish(process)
    assert returncode == code, lines
    assert len(lines) == 1 and lines[0].startswith("planetsim: interrupted at step "), lines
    assert lines[0].endswith(f"continue with: planetsim resume {out}")
    step = int(lines[0].split("step ")[1].split(",")[0])
    assert 3 <= step < STEPS
    written = json.loads((out / MANIFEST).read_text())
    assert written["status"] == "interrupted" and written["step"] == step
    assert (out / "checkpoint.hdf5").exists() and (out / "statistics.csv").exists()  # flushed and published
    assert recording_is_complete(out / "recording.rrd")
    no_half_written_files(out)
    resumed = subprocess.run(command("resume", str(out), "--quiet"), cwd=ROOT, env=ENV, capture_output=True, text=True)
    assert resumed.returncode == 0, resumed.stderr
    assert_same_run(out, uninterrupted, STEPS)


def test_a_second_interrupt_stops_at_once_in_one_line(tmp_path):
    out = tmp_path / "run"
    process = start("run", IMPACT, "--out", str(out), "--steps", str(LONG), "--checkpoint-every", "2", *SMALL)
    wait_for_step(process, out, 4)
    process.send_signal(signal.SIGINT)
    process.send_signal(signal.SIGINT)
    returncode, lines = finish(process)
    assert returncode == 130
    assert 1 <= len(lines) <= 2 and all(line.startswith("planetsim: ") for line in lines), lines
    no_half_written_files(out)
    # the last complete checkpoint resumes
    resumed = subprocess.run(
        command("resume", str(out), "--steps", "8", "--quiet"), cwd=ROOT, env=ENV, capture_output=True, text=True
    )
    assert resumed.returncode == 0, resumed.stderr


def test_an_interrupt_during_set_up_writes_nothing(tmp_path):
    out = tmp_path / "never"
    arguments = [
        "run",
        IMPACT,
        "--out",
        str(out),
        "--steps",
        "5",
        "--set",
        "initial_conditions.particles=20000",
        "--quiet",
    ]
    process = subprocess.Popen(
        command(*arguments), cwd=ROOT, env=ENV, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True
    )
    assert "Starting on arch" in process.stdout.readline()  # Taichi starts: the set-up is under way
    process.send_signal(signal.SIGINT)
    returncode, lines = finish(process)
    assert returncode == 130 and lines == ["planetsim: error: interrupted by SIGINT during set-up; nothing written"]
    assert not out.exists()


def test_a_folder_being_written_is_not_taken_by_another_command(tmp_path):
    out = tmp_path / "busy"
    process = start("run", IMPACT, "--out", str(out), "--steps", str(LONG), *SMALL)
    try:
        wait_for_step(process, out, 1)
        for arguments in (["run", IMPACT, "--out", str(out), "--overwrite", *SMALL], ["resume", str(out), "--quiet"]):
            taken = subprocess.run(command(*arguments), cwd=ROOT, env=ENV, capture_output=True, text=True)
            assert taken.returncode == 2, taken.stderr
            assert taken.stderr.count("\n") == 1 and "a run is writing this folder now" in taken.stderr
    finally:
        process.send_signal(signal.SIGTERM)
    assert finish(process)[0] == 143


# -- storage faults ----------------------------------------------------------------------
@contextmanager
def small_filesystem(path: Path, size: str):
    """A tmpfs of ``size`` mounted at ``path`` (the tests run as root under CI); None where
    this machine does not allow mounting."""
    path.mkdir()
    mounted = subprocess.run(["mount", "-t", "tmpfs", "-o", f"size={size}", "tmpfs", str(path)], capture_output=True)
    if mounted.returncode != 0:
        yield None
        return
    try:
        yield path
    finally:
        subprocess.run(["umount", "-l", str(path)], capture_output=True)


def remount(path: Path, options: str) -> None:
    subprocess.run(["mount", "-o", f"remount,{options}", str(path)], check=True, capture_output=True)


def test_a_full_disk_is_one_line_and_the_run_resumes_bit_for_bit(uninterrupted, tmp_path, monkeypatch, capsys):
    with small_filesystem(tmp_path / "disk", "700k") as disk:
        arguments = ["--steps", str(STEPS), "--snapshot-every", "20", "--checkpoint-every", "5", *SMALL]
        if disk is not None:
            out = disk / "run"
            done = subprocess.run(
                command("run", IMPACT, "--out", str(out), *arguments), cwd=ROOT, env=ENV, capture_output=True, text=True
            )
            returncode, lines = done.returncode, done.stderr.strip().splitlines()
        else:  # no mounting here: the writer itself meets ENOSPC after some steps
            assert os.environ.get("CI", "") != "true" or os.geteuid() != 0, "CI runs as root and mounts a tmpfs"
            out = tmp_path / "run"
            from sim import checkpoint
            from sim.files import StorageError

            real, calls = checkpoint.write_checkpoint, []

            def filling(*args, **kwargs):
                calls.append(1)
                if len(calls) > 2:
                    raise StorageError(out / "checkpoint.hdf5", OSError(errno.ENOSPC, os.strerror(errno.ENOSPC)))
                return real(*args, **kwargs)

            monkeypatch.setattr("sim.runner.write_checkpoint", filling)
            returncode = main(["run", IMPACT, "--out", str(out), *arguments])
            lines = capsys.readouterr().err.strip().splitlines()
            monkeypatch.undo()
        assert returncode == 1 and len(lines) == 1, lines
        assert "No space left on device" in lines[0] or "is the disk full?" in lines[0]  # hdf5's, or Rerun's
        assert str(out) in lines[0] and "resume" in lines[0]
        assert "Traceback" not in lines[0]
        written = json.loads((out / MANIFEST).read_text())
        assert written["status"] == "failed"
        no_half_written_files(out)
        if disk is not None:
            remount(disk, "size=64m")  # room again
        resumed = subprocess.run(
            command("resume", str(out), "--quiet"), cwd=ROOT, env=ENV, capture_output=True, text=True
        )
        assert resumed.returncode == 0, resumed.stderr
        assert_same_run(out, uninterrupted, STEPS)
        rerun = Path(sys.executable).parent / "rerun"
        for recording in out.glob("recording*.rrd"):  # the cut recording was repaired
            assert subprocess.run([str(rerun), "rrd", "verify", str(recording)], capture_output=True).returncode == 0


def test_a_read_only_folder_is_one_line_before_any_set_up(tmp_path, monkeypatch, capsys):
    with small_filesystem(tmp_path / "disk", "1m") as disk:
        arguments = ["run", IMPACT, "--steps", "2", *SMALL]
        started = time.perf_counter()
        if disk is not None:
            remount(disk, "ro")
            done = subprocess.run(command(*arguments, "--out", str(disk / "run")), cwd=ROOT, env=ENV,
                                  capture_output=True, text=True)  # fmt: skip
            returncode, lines = done.returncode, done.stderr.strip().splitlines()
        else:  # no mounting here: the folder's writes fail as a read-only file system's do
            assert os.environ.get("CI", "") != "true", "CI runs as root and mounts a tmpfs"
            disk = tmp_path / "disk"

            def read_only(path, *args, **kwargs):
                raise OSError(errno.EROFS, os.strerror(errno.EROFS), str(path))

            monkeypatch.setattr("sim.files.open", read_only, raising=False)
            returncode = main([*arguments, "--out", str(disk / "run")])
            lines = capsys.readouterr().err.strip().splitlines()
        assert returncode == 2 and len(lines) == 1, lines
        assert str(disk) in lines[0] and "Read-only file system [EROFS]" in lines[0]
        assert time.perf_counter() - started < 15, "refused only after the set-up"
        assert not (disk / "run").exists()


def test_a_folder_removed_under_the_run_is_one_line(tmp_path):
    out = tmp_path / "removed"
    process = start("run", IMPACT, "--out", str(out), "--steps", str(LONG), "--snapshot-every", "5", *SMALL)
    wait_for_step(process, out, 2)
    for path in out.iterdir():
        path.unlink()
    out.rmdir()
    returncode, lines = finish(process)
    assert returncode == 1 and len(lines) == 1, lines
    assert str(out) in lines[0] and "No such file or directory" in lines[0]


# -- resume edge cases ---------------------------------------------------------------------
@pytest.fixture(scope="module")
def checkpointed(tmp_path_factory):
    out = tmp_path_factory.mktemp("checkpointed") / "run"
    assert main(["run", IMPACT, "--out", str(out), "--steps", "10", "--checkpoint-every", "4", *SMALL]) == 0
    return out


@pytest.mark.parametrize(
    "target", [["--steps", "8"], ["--steps", "3"], ["--t-end", "1e-6"], ["--steps", "8", "--quiet"], []]
)
def test_a_resume_target_already_passed_is_one_line(checkpointed, capsys, target):
    before = sorted(p.name for p in checkpointed.iterdir())
    capsys.readouterr()
    assert main(["resume", str(checkpointed), *target]) == 2
    error = capsys.readouterr().err.strip().splitlines()
    assert len(error) == 1 and "step 8" in error[0] and ("already" in error[0] or "complete" in error[0]), error
    assert sorted(p.name for p in checkpointed.iterdir()) == before  # no new recording_N.rrd


def test_a_damaged_checkpoint_names_the_previous_one(checkpointed, tmp_path, capsys):
    out = tmp_path / "run"
    import shutil

    shutil.copytree(checkpointed, out)
    path = out / "checkpoint.hdf5"
    data = bytearray(path.read_bytes())
    middle = len(data) // 2
    data[middle : middle + 64] = bytes(64)
    path.write_bytes(bytes(data))
    capsys.readouterr()
    assert main(["resume", str(out), "--steps", "12", "--quiet"]) == 2
    error = capsys.readouterr().err.strip().splitlines()
    assert len(error) == 1 and "damaged" in error[0], error
    assert "checkpoint_previous.hdf5 (step 4" in error[0] and "--checkpoint checkpoint_previous.hdf5" in error[0]
    assert main(["resume", str(out), "--steps", "12", "--quiet", "--checkpoint", "checkpoint_previous.hdf5"]) == 0
    assert json.loads((out / MANIFEST).read_text())["step"] == 12


# -- no traceback reaches the user ------------------------------------------------------------
def test_an_unexpected_error_is_one_line_with_its_traceback_in_error_log(tmp_path, capsys, monkeypatch):
    def broken(self, dt):
        raise ZeroDivisionError("a bug")

    monkeypatch.setattr("sim.simulation.Simulation.step", broken)
    out = tmp_path / "run"
    assert main(["run", IMPACT, "--out", str(out), "--steps", "3", *SMALL]) == 1
    error = capsys.readouterr().err.strip().splitlines()
    assert len(error) == 1 and "internal error: ZeroDivisionError: a bug" in error[0], error
    assert str(out / "error.log") in error[0]
    log = (out / "error.log").read_text()
    assert "Traceback" in log and "ZeroDivisionError" in log and "planetsim run" in log
    written = json.loads((out / MANIFEST).read_text())
    assert "error.log" in written["files"] and written["status"] == "failed"
    with pytest.raises(ZeroDivisionError):
        main(["run", IMPACT, "--out", str(tmp_path / "debug"), "--steps", "3", "--debug", *SMALL])


def test_a_closed_pipe_ends_quietly():
    for _ in range(5):
        keys = subprocess.Popen(command("keys"), cwd=ROOT, env=ENV, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
        keys.stdout.readline()
        keys.stdout.close()
        stderr = keys.stderr.read()
        assert keys.wait(timeout=60) in (0, 141) and stderr == b"", stderr


def test_a_lock_left_by_a_killed_run_does_not_break_the_next(tmp_path):
    """A run killed while Taichi held its offline cache's lock leaves the lock file; the next
    run removes it (it is older than any lock held now) and prints nothing of it."""
    from kernels.taichi.runtime import remove_stale_cache_lock

    cache = tmp_path / "cache"
    cache.mkdir()
    lock = cache / "ticache.lock"
    lock.touch()
    assert not remove_stale_cache_lock(cache) and lock.exists()  # a lock held now is kept
    old = time.time() - 3600
    os.utime(lock, (old, old))
    environment = {**ENV, "TI_OFFLINE_CACHE_FILE_PATH": str(cache)}
    run = subprocess.run(
        command("run", "scenes/verify/sod.toml", "--out", str(tmp_path / "run"), "--set", "run.max_steps=2", "--quiet"),
        cwd=ROOT,
        env=environment,
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert run.returncode == 0 and "lock" not in run.stderr.lower(), run.stderr
    assert not lock.exists()


@pytest.mark.parametrize(
    "arguments, detail",
    [
        (["report", "--backend", "nope"], "--backend nope"),
        (["run", IMPACT, "--out", "never", "--serve", "70000"], "--serve 70000"),
        (
            ["run", IMPACT, "--out", "never", "--set", "initial_conditions.particles=2e9"],
            "initial_conditions.particles",
        ),
        (
            ["run", IMPACT, "--out", "never", "--set", "initial_conditions.particles=1e12"],
            "initial_conditions.particles",
        ),
    ],
)
def test_more_mistakes_are_one_line(tmp_path, capsys, arguments, detail):
    started = time.perf_counter()
    arguments = [str(tmp_path / a) if a == "never" else a for a in arguments]
    assert main(arguments) == 2
    error = capsys.readouterr().err.strip().splitlines()
    assert len(error) == 1 and detail in error[0], error
    assert time.perf_counter() - started < 10
    assert not (tmp_path / "never").exists()
