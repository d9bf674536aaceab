"""Individual (block) time steps (sim/timebins.py): the bins, the limiter's neighbour pass,
the answers against global steps, the limiter acting on a blast, conservation, resume bit
for bit, and the two fast backends agreeing to rounding.

Bounds: on the Sedov blast (12^3 particles, t = 0.05) the density profile's L1 with
individual steps is within 2% of the global steps' and its peak at the same radius to 1%
of r_s (measured at 16^3: L1 0.4791 against 0.4784, peak -0.0959 r_s both, with 3.6x fewer
particle updates); without the limiter the blast runs into sleeping particles and the energy
is off by 30% (measured 0.30 at 16^3, against 1e-5 with it)."""

from __future__ import annotations

import h5py
import numpy as np
import pytest

import sim
from kernels.interface import Backend
from sim.cli import main
from sim.crosscheck import crosscheck
from sim.problems.sedov import blast_profile
from sim.scene import SceneError
from sim.timebins import TICKS, aligned_lengths, big_step_span, power_of_two_floor

from .conftest import FAST_BACKENDS


def test_power_of_two_floor_is_exact_at_the_edges():
    x = np.array([1, 2, 3, 4, 7, 8, 9, 2**24 - 1, 2**24, 2**24 + 1, 1.999999, 2.000001, 1e12])
    expected = np.array([1, 2, 2, 4, 4, 8, 8, 2**23, 2**24, 2**24, 1, 2, 2**39])
    assert np.array_equal(power_of_two_floor(x), expected)


def test_lengths_are_aligned_capped_and_within_the_criterion():
    wanted = np.array([10.0, 1e9, 3.0, 64.0, 64.0])
    lengths = aligned_lengths(wanted, now=96, previous=np.array([8, 8, 8, 8, 64]))
    # 96 = 32 * 3: at most 32; at most twice the previous; a power of two within the wanted
    assert lengths.tolist() == [8, 16, 2, 16, 32]
    assert np.all(96 % lengths == 0)
    assert aligned_lengths(np.array([1e30]), now=0, previous=None).tolist() == [TICKS]


def test_big_step_span():
    own = np.array([1.0, 3.0, np.inf, 0.5])
    assert big_step_span(own, dt_max=np.inf, bins=8) == 2.0  # the shortest times 4: within the longest
    assert big_step_span(own, dt_max=np.inf, bins=2) == 1.0  # at most 2^(bins-1) times the shortest
    assert big_step_span(np.array([0.5, 2.0]), dt_max=np.inf, bins=8) == 2.0  # exactly 4x: the whole span
    assert big_step_span(own, dt_max=0.7, bins=8) == 0.7
    assert big_step_span(np.array([np.inf]), dt_max=2.0, bins=8) == 2.0


@pytest.mark.parametrize("backend", FAST_BACKENDS)
def test_neighbour_min_matches_the_pairwise_definition(backend):
    """The backend's neighbour pass gives the least value inside each support, as the host
    definition (Backend.neighbour_min, every pair compared) does."""
    scene = sim.load_scene("scenes/impact.toml", {"initial_conditions.particles": 1500, "run.backend": backend})
    simulation = sim.Simulation(scene)
    b = simulation.backend
    values = np.random.default_rng(3).integers(1, 1 << 20, size=b.n).astype(np.int32)
    got = b.neighbour_min(values, simulation.kernel_gamma)
    expected = Backend.neighbour_min(b, values, simulation.kernel_gamma)
    assert np.array_equal(got, expected)
    assert np.all(got <= values) and np.any(got < values)
    middle = int(np.median(values))  # the particles at most this are not searched
    partial = b.neighbour_min(values, simulation.kernel_gamma, middle)
    assert np.array_equal(partial, Backend.neighbour_min(b, values, simulation.kernel_gamma, middle))
    assert np.array_equal(partial, np.where(values <= middle, values, got))


def _sedov(overrides: dict) -> tuple:
    scene = sim.load_scene("scenes/verify/sedov.toml", {"initial_conditions.resolution": 12, **overrides})
    simulation = sim.Simulation(scene)
    e0 = simulation.diagnostics()["E_tot"]
    updates = woken = 0
    while simulation.time < scene.run.t_end:
        report = simulation.step(min(simulation.dt, scene.run.t_end - simulation.time))
        updates += report.updates
        woken += getattr(simulation._last_big_step, "woken", 0)
    energy_error = abs(simulation.diagnostics()["E_tot"] - e0) / abs(e0)
    return blast_profile(simulation, 20), updates / simulation.n, woken, energy_error


@pytest.fixture(scope="module")
def sedov_runs():
    return {
        "global": _sedov({}),
        "individual": _sedov({"timestep.individual": True}),
        "no limiter": _sedov({"timestep.individual": True, "timestep.limiter": 0}),
    }


def test_sedov_with_individual_steps_matches_global_steps(sedov_runs):
    (glob, glob_updates, _, _), (ind, ind_updates, woken, energy) = sedov_runs["global"], sedov_runs["individual"]
    assert ind.profile_l1 == pytest.approx(glob.profile_l1, rel=0.02)
    assert abs(ind.peak - glob.peak) < 0.01 * glob.shock_radius
    assert ind_updates < 0.5 * glob_updates  # the cold gas sleeps until the blast reaches it
    assert energy < 1e-3
    assert woken > 0


def test_the_limiter_wakes_the_gas_ahead_of_the_blast(sedov_runs):
    """Without the limiter the cold particles sleep through the shock's arrival: the blast
    is wrong (energy not conserved, the peak behind); with it, right."""
    _, _, _, with_limiter = sedov_runs["individual"]
    profile, _, woken, without = sedov_runs["no limiter"]
    assert woken == 0
    assert without > 0.05 and without > 100 * with_limiter
    assert abs(profile.peak - sedov_runs["global"][0].peak) > 0.05 * profile.shock_radius


def test_impact_conserves_with_individual_steps():
    scene = sim.load_scene(
        "scenes/impact.toml",
        {"initial_conditions.particles": 3000, "timestep.individual": True, "run.precision": "f64"},
    )
    simulation = sim.Simulation(scene)
    start = simulation.diagnostics()
    p = simulation.particles("position", "velocity", "mass")
    momentum_scale = float(np.sum(p["mass"] * np.linalg.norm(p["velocity"], axis=1)))
    substeps = updates = 0
    for _ in range(3):
        report = simulation.step()
        substeps += report.substeps
        updates += report.updates
    end = simulation.diagnostics()
    assert abs(end["E_tot"] - start["E_tot"]) / abs(start["E_tot"]) < 1e-3
    dp = np.linalg.norm([end[k] - start[k] for k in ("p_x", "p_y", "p_z")])
    assert dp < 1e-3 * momentum_scale
    assert substeps > 3 and updates < substeps * simulation.n  # some particles slept


@pytest.mark.parametrize("gravity", [[], ["--set", "gravity.tolerance=1e-4"]], ids=["theta", "adaptive"])
def test_individual_steps_resume_bit_for_bit(tmp_path, gravity):
    """Also with the adaptive opening criterion, whose scale (each group's least |a| at the
    previous evaluation) a resumed run takes from the checkpoint's accelerations."""
    run = ["scenes/impact.toml", "--set", "initial_conditions.particles=600", "--set", "timestep.individual=true"]
    run += [*gravity, "--quiet"]
    cut, whole = tmp_path / "cut", tmp_path / "whole"
    assert main(["run", run[0], "--out", str(cut), "--steps", "3", *run[1:], "--checkpoint-every", "3"]) == 0
    assert main(["resume", str(cut), "--quiet", "--steps", "5"]) == 0
    assert main(["run", run[0], "--out", str(whole), "--steps", "5", *run[1:]]) == 0
    with h5py.File(cut / "snapshot_0005.hdf5") as a, h5py.File(whole / "snapshot_0005.hdf5") as b:
        assert a["Header"].attrs["Time"] == b["Header"].attrs["Time"]
        for name in b["PartType0"]:
            assert np.array_equal(a["PartType0"][name][()], b["PartType0"][name][()]), name


@pytest.mark.skipif(len(FAST_BACKENDS) < 2, reason="needs two fast backends (taichi and warp)")
def test_backends_agree_with_individual_steps():
    """The same bins and the same limiter in both: the positions after two big steps agree
    to rounding (f64), as the global steps' do (tests/test_crosscheck.py)."""
    scene = sim.load_scene(
        "scenes/impact.toml",
        {"initial_conditions.particles": 2000, "run.precision": "f64", "timestep.individual": True},
    )
    _, final = crosscheck(scene, FAST_BACKENDS[:2], 2)
    for difference in final:
        assert difference.max_relative <= 1e-8, difference


def test_switches_are_refused_with_individual_steps():
    with pytest.raises(SceneError, match="hydro.viscosity_switch"):
        sim.load_scene("scenes/impact.toml", {"timestep.individual": True, "hydro.viscosity_switch": True})
    with pytest.raises(SceneError, match="timestep.limiter"):
        sim.load_scene("scenes/impact.toml", {"timestep.limiter": 3})


def test_steps_log_the_updates(tmp_path):
    out = tmp_path / "run"
    arguments = ["run", "scenes/impact.toml", "--out", str(out), "--steps", "2", "--quiet"]
    assert main([*arguments, "--set", "initial_conditions.particles=800", "--set", "timestep.individual=true"]) == 0
    lines = [line.split() for line in (out / "timesteps.txt").read_text().splitlines() if not line.startswith("#")]
    updates = [int(fields[3]) for fields in lines]
    assert updates[0] == 800 and all(u > 800 for u in updates[1:])  # a big step holds several sub-steps


@pytest.mark.parametrize("method, chosen", [("tree", "scattered"), ("fmm", "scattered"), ("tree", "slab")])
def test_active_stages_leave_the_inactive_particles_as_they_were(method, chosen):
    """What Backend.active_stages promises, for taichi's density, SPH forces and gravity:
    with active_only the active particles get what a call for all gives them (to the h
    solve's rounding) and the others' outputs are untouched, bit for bit, so the
    simulator gives nothing back.  Active particles scattered, or one slab of them (an MPI
    domain's, or a shock front's): the force pass then skips the inactive particles whose
    support misses the active ones' box, and must keep those just outside it."""
    from kernels.arrays import ACTIVE_STAGE_OUTPUTS

    scene = sim.load_scene(
        "scenes/impact.toml",
        {"initial_conditions.particles": 3000, "run.precision": "f64", "gravity.method": method},
    )
    simulation = sim.Simulation(scene)
    b = simulation.backend
    assert {"density", "sph_forces", "gravity"} <= b.active_stages
    simulation.step()  # a state whose outputs differ from those of a fresh evaluation
    b.drift_particles(0.01, np.zeros(b.n), True, True, True)
    b.sort()
    b.build_grid(simulation.hydro)
    b.build_tree(simulation.gravity)
    if chosen == "slab":
        x = b.get_arrays("position")["position"][:, 0]
        active = x < np.quantile(x, 0.3)
    else:
        active = np.random.default_rng(2).random(b.n) < 0.3
    b.set_arrays(active=active.astype(np.int32))
    for stage, call, params in (
        ("density", b.density, simulation.hydro),
        ("sph_forces", b.sph_forces, simulation.hydro),
        ("gravity", b.gravity, simulation.gravity),
    ):
        names = ACTIVE_STAGE_OUTPUTS[stage]
        saved = b.save_state()
        call(params)
        full = b.get_arrays(*names)
        b.restore_state(saved)
        before = b.get_arrays(*names)
        call(params, active_only=True)
        after = b.get_arrays(*names)
        for name in names:
            assert np.array_equal(after[name][~active], before[name][~active]), (stage, name)
            assert np.allclose(after[name][active], full[name][active], rtol=1e-9, atol=0), (stage, name)
