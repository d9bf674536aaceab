"""Taichi runtime setup: one live configuration (device, precision, threads) per process.

Taichi types every float literal in a kernel with ``default_fp``, so the precision is a
property of the runtime, not of an array: an f64 run must not see its constants rounded to
f32.  Switching configuration re-initialises Taichi.  Before that, every backend made so
far releases its arrays (Taichi frees an ndarray through whichever program is current when
the Python object dies, so one outliving a reset would be freed through the wrong one);
those backends then refuse to run (see ``check_generation``).
"""

from __future__ import annotations

import gc
import os
import time
import weakref
from pathlib import Path

import taichi as ti
from taichi.lang import impl

_config: tuple[str, str, int] | None = None
_generation = 0
_owners: weakref.WeakSet = weakref.WeakSet()  # objects with a release() method


def register(owner) -> None:
    """Have ``owner.release()`` called before the next re-initialisation."""
    _owners.add(owner)


ARCHS = {"cpu": "cpu", "cuda": "cuda"}

# Taichi holds its offline cache's lock file for the moment of reading or writing the cache's
# index (a fraction of a second) and waits only a fraction of a second for it.  A process
# killed while holding it (SIGKILL, a lost node) leaves the file behind, and every later run
# then compiles without the cache and prints Taichi's "Lock ... failed" warnings on stderr,
# around our one-line error messages.  A lock older than this is such a leftover.
STALE_LOCK_SECONDS = 120.0


def offline_cache_path() -> Path:
    """The folder of Taichi's offline cache (TI_OFFLINE_CACHE_FILE_PATH, or Taichi's default)."""
    return Path(os.environ.get("TI_OFFLINE_CACHE_FILE_PATH") or impl.default_cfg().offline_cache_file_path)


def remove_stale_cache_lock(folder: Path, max_age_s: float = STALE_LOCK_SECONDS) -> bool:
    """Remove the cache's lock file when it is older than max_age_s (see STALE_LOCK_SECONDS);
    returns whether one was removed.  A lock another process holds now is younger, and kept."""
    lock = folder / "ticache.lock"
    try:
        if time.time() - lock.stat().st_mtime <= max_age_s:
            return False
        lock.unlink()
    except OSError:  # no lock, or another process removed it first
        return False
    return True


def available_devices() -> list[str]:
    devices = ["cpu"]
    ti.set_logging_level(ti.ERROR)  # the probe warns when libcuda is missing
    try:
        if ti.lang.misc.is_arch_supported(ti.cuda):
            devices.append("cuda")
    except Exception:  # noqa: BLE001 - probing must never break a CPU run
        pass
    finally:
        ti.set_logging_level(ti.WARN)
    return devices


def init(device: str, precision: str, threads: int) -> int:
    """Make Taichi run with this configuration; returns the runtime generation."""
    global _config, _generation
    if device not in ARCHS:
        raise ValueError(f"unknown device {device!r} for the taichi backend; available: {', '.join(ARCHS)}")
    config = (device, precision, threads)
    if config == _config:
        return _generation
    if device == "cuda" and "cuda" not in available_devices():
        raise RuntimeError("device 'cuda' is not available to the taichi backend on this machine; available: cpu")
    if _config is not None:
        for owner in list(_owners):
            owner.release()
        _owners.clear()
        gc.collect()  # arrays held in reference cycles die now, under the old program
        ti.reset()
    options = dict(
        arch=getattr(ti, ARCHS[device]),
        default_fp=ti.f32 if precision == "f32" else ti.f64,
        default_ip=ti.i32,
        offline_cache=True,
    )  # the log level is TI_LOG_LEVEL's (kernels/taichi/__init__.py: warn unless the user sets it)
    if device == "cpu":
        options["cpu_max_num_threads"] = _thread_count(threads)
    remove_stale_cache_lock(offline_cache_path())
    ti.init(**options)
    _config = config
    _generation += 1
    return _generation


def cpu_threads() -> int | None:
    """The CPU threads kernels run on (ti.global_thread_idx() lies in [0, this)), or None
    when the runtime is on a GPU."""
    device, _, threads = _config
    return _thread_count(threads) if device == "cpu" else None


def _thread_count(threads: int) -> int:
    """threads, or all cores for 0."""
    return threads if threads > 0 else (os.cpu_count() or 1)


def check_generation(generation: int) -> None:
    if generation != _generation:
        raise RuntimeError(
            "this taichi backend's arrays were released when Taichi was re-initialised for "
            f"another precision or device (now {_config}); create a new simulation"
        )
