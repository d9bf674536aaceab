"""Two independent implementations agree to rounding (issue: Warp cross-check).

Bounds: the force evaluation at t = 0 agrees to 1e-10 in f64 and 1e-5 in f32 (measured
3e-15 and 1.4e-6 on the impact scene); positions and velocities after 10 steps to 1e-8
(f64, measured 2.3e-15) and 1e-4 (f32, measured 1.6e-6).  In f32 the smoothing-length
tolerance is set to 1e-6, below which the solve's stopping point, not rounding, would set
the difference (the default 1e-4 gives up to 9e-5)."""

from __future__ import annotations

import pytest

import sim
from sim.cli import main
from sim.crosscheck import crosscheck

from .conftest import FAST_BACKENDS

pytestmark = pytest.mark.skipif(len(FAST_BACKENDS) < 2, reason="needs two fast backends (taichi and warp)")
IMPACT = {"initial_conditions.particles": 2000}
ROCKY = {"initial_conditions.particles": 2000}  # Tillotson iron and granite, settled by the first backend
SOD = {"initial_conditions.spacing": 0.025, "initial_conditions.width": 0.15}


@pytest.mark.parametrize(
    "scene_file, overrides, steps, bound, step_bound",
    [
        ("scenes/impact.toml", {**IMPACT, "run.precision": "f64"}, 10, 1e-10, 1e-8),
        ("scenes/impact.toml", {**IMPACT, "run.precision": "f32", "hydro.h_tolerance": 1e-6}, 10, 1e-5, 1e-4),
        ("scenes/toy_star.toml", {"initial_conditions.particles": 1000}, 20, 1e-10, 1e-8),
        ("scenes/rocky_impact.toml", {**ROCKY, "run.precision": "f64"}, 10, 1e-10, 1e-8),
        # the scenes of the verification runs, which run on the first backend alone
        # (tests/conftest.py, primary_backend): periodic boxes, shocks, a vortex, a shear
        # layer, two materials, self-gravity
        ("scenes/verify/sod.toml", SOD, 20, 1e-10, 1e-8),
        ("scenes/verify/noh.toml", {"initial_conditions.spacing": 0.125}, 20, 1e-10, 1e-8),
        ("scenes/verify/gresho.toml", {"initial_conditions.resolution": 16}, 20, 1e-10, 1e-8),
        ("scenes/verify/kelvin_helmholtz.toml", {"initial_conditions.resolution": 16}, 20, 1e-10, 1e-8),
        ("scenes/verify/sedov.toml", {"initial_conditions.resolution": 10}, 20, 1e-10, 1e-8),
        ("scenes/verify/square.toml", {"initial_conditions.resolution": 12}, 20, 1e-10, 1e-8),
        ("scenes/verify/interface.toml", {"initial_conditions.resolution": 6}, 20, 1e-10, 1e-8),
        ("scenes/verify/polytrope.toml", {"initial_conditions.particles": 1000}, 20, 1e-10, 1e-8),
        ("scenes/verify/plummer.toml", {"initial_conditions.particles": 1000}, 20, 1e-10, 1e-8),
        ("scenes/verify/kepler.toml", {}, 100, 1e-10, 1e-8),
        (
            "scenes/stress/mach_1000.toml",
            {"initial_conditions.spacing": 0.05, "initial_conditions.width": 0.6},
            20,
            1e-10,
            1e-8,
        ),
    ],
    ids=[
        "impact-f64",
        "impact-f32",
        "toy_star-f64",
        "rocky-f64",
        "sod-f64",
        "noh-f64",
        "gresho-f64",
        "kh-f64",
        "sedov-f64",
        "square-f64",
        "interface-f64",
        "polytrope-f64",
        "plummer-f64",
        "kepler-f64",
        "mach_1000-f64",
    ],
)
def test_backends_agree_stage_by_stage(scene_file, overrides, steps, bound, step_bound):
    scene = sim.load_scene(scene_file, overrides)
    initial, final = crosscheck(scene, FAST_BACKENDS[:2], steps)
    compared = {d.quantity for d in initial}
    if scene.hydro.enabled:
        assert compared >= {"density", "SPH acceleration", "du/dt"}
    if scene.gravity.enabled:
        assert "gravity acceleration" in compared
    for d in initial:
        assert d.max_relative <= bound, d
    for d in final:
        assert d.max_relative <= step_bound, d


def test_same_tree_in_both_backends():
    """Same Morton order, leaf size and opening test: the node count and the number of
    interactions per particle are identical, not just close."""
    stats = []
    for backend in FAST_BACKENDS[:2]:
        scene = sim.load_scene("scenes/impact.toml", {**IMPACT, "run.backend": backend, "run.precision": "f64"})
        simulation = sim.Simulation(scene)
        stats.append((simulation.stage_stats["tree"], simulation.stage_stats["gravity"]["interactions_mean"]))
    assert stats[0] == stats[1]


def test_crosscheck_command_exit_codes(capsys):
    arguments = ["crosscheck", "scenes/toy_star.toml", "--steps", "2", "--set", "initial_conditions.particles=300"]
    assert main(arguments) == 0
    out = capsys.readouterr().out
    assert "| density |" in out and "agree" in out
    assert main([*arguments, "--tolerance", "1e-300"]) == 1
    assert "DISAGREE" in capsys.readouterr().out
    assert main([*arguments, "--backends", "taichi"]) == 2
