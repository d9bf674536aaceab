"""Shared test set-up.  Every backend-agnostic test takes the ``backend`` fixture, so a new
backend in kernels.BACKENDS gets the whole suite by being importable."""

from __future__ import annotations

import os

import numpy as np
import pytest

from kernels import available_backends

FAST_BACKENDS = [name for name in available_backends() if name != "reference"]


@pytest.fixture(params=FAST_BACKENDS)
def backend(request) -> str:
    return request.param


@pytest.fixture(params=FAST_BACKENDS[:1])
def primary_backend(request) -> str:
    """The backend of the verification runs against an answer: the first fast one (Taichi).
    The others are held to it stage by stage, to rounding, on the same scenes
    (tests/test_crosscheck.py), so the same run on them would check the same numbers again."""
    return request.param


def relative_difference(a: np.ndarray, b: np.ndarray) -> float:
    """max |a - b| / max |b| (row norms for vectors): differences at rounding level are
    ~1e-15 in f64, ~1e-7 in f32."""
    a = np.asarray(a, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)
    if b.ndim == 2:
        return float(np.max(np.linalg.norm(a - b, axis=1)) / np.max(np.linalg.norm(b, axis=1)))
    return float(np.max(np.abs(a - b)) / np.max(np.abs(b)))


@pytest.fixture(scope="session", autouse=True)
def quiet_taichi():
    os.environ.setdefault("TI_LOG_LEVEL", "warn")


@pytest.fixture(scope="session", autouse=True)
def settling_cache(tmp_path_factory):
    """Settled bodies and planet profiles go to a cache of the test session's own, not the
    user's: one for all of its xdist workers (the files are published atomically), so that
    a body two test files build is settled once."""
    root = tmp_path_factory.getbasetemp()
    if os.environ.get("PYTEST_XDIST_WORKER"):
        root = root.parent  # the session's folder, above each worker's own
    cache = root / "planetsim-cache"
    cache.mkdir(exist_ok=True)
    os.environ["PLANETSIM_CACHE"] = str(cache)


def pytest_sessionfinish(session, exitstatus):
    """Under CI (CI=true) a skipped test fails the run: CI installs every extra and package
    the tests use (.ci/run), so a skip there means something is missing, not optional."""
    if os.environ.get("CI", "").lower() not in ("true", "1"):
        return
    reporter = session.config.pluginmanager.get_plugin("terminalreporter")
    skipped = reporter.stats.get("skipped", []) if reporter else []
    if skipped:
        for report in skipped:
            reason = report.longrepr[2] if isinstance(report.longrepr, tuple) else report.longrepr
            reporter.write_line(f"CI: skipped, which CI does not allow: {report.nodeid}: {reason}", red=True)
        session.exitstatus = pytest.ExitCode.TESTS_FAILED
