"""Small, fast versions of the verification problems (scenes/verify/), each against its
analytic or exact answer.  Every bound is the figure measured with the Taichi backend at
this size, widened by the stated margin; the full-size runs belong to the report.  The
runs against an answer take ``primary_backend`` (Taichi alone): tests/test_crosscheck.py
holds Warp to Taichi, stage by stage and to rounding, on their scenes.  What a backend's own
kernels could break, energy conservation (Evrard's collapse here, tests/test_conservation.py),
runs on every backend."""

from __future__ import annotations

import math

import numpy as np
import pytest

import sim
from sim.problems import gresho, interface, kelvin_helmholtz, noh, plummer, polytrope, sedov, shock_tube, square


def run(scene_file: str, backend: str, overrides: dict):
    scene = sim.load_scene(scene_file, {"run.backend": backend, **overrides})
    simulation = sim.Simulation(scene)
    start = simulation.diagnostics()
    worst = 0.0
    while simulation.time < scene.run.t_end * (1 - 1e-12):
        simulation.step(min(simulation.dt, scene.run.t_end - simulation.time))
        now = simulation.diagnostics()
        worst = max(worst, abs(now["E_tot"] - start["E_tot"]) / abs(start["E_tot"]))
    return simulation, start, simulation.diagnostics(), worst


def sod_l1(backend, spacing, width):
    simulation, *_ = run(
        "scenes/verify/sod.toml", backend, {"initial_conditions.spacing": spacing, "initial_conditions.width": width}
    )
    return shock_tube.density_error(simulation)[3]


def test_sod_shock_tube_converges_to_the_exact_riemann_solution(primary_backend):
    """L1 density error in 0.5 < x < 1.5 at t = 0.2: measured 0.0261 (spacing 0.025) and
    0.0169 (spacing 0.0125); asserted <= 0.03 and falling with resolution."""
    coarse = sod_l1(primary_backend, 0.025, 0.3)
    fine = sod_l1(primary_backend, 0.0125, 0.15)
    assert coarse <= 0.03
    assert fine < 0.8 * coarse


@pytest.mark.parametrize(("gamma", "alpha"), [(5.0 / 3.0, 0.49365), (1.4, 0.851072)])
def test_sedov_similarity_solution(gamma, alpha):
    """The integrated similarity solution against Kamm & Timmes (2007): their energy
    constant alpha (E = alpha rho0 r_s^5 / t^2 in 3-D, so xi0 = alpha^(-1/5)), to 1e-4; and
    the mass the shock has swept is all inside it, int_0^1 g xi^2 dxi = 1/3, to 1e-4."""
    solution = sedov.similarity_solution(gamma)
    assert solution.xi0 == pytest.approx(alpha ** (-0.2), rel=1e-4)
    xi, g = solution.xi[::-1], solution.g[::-1]
    mass = np.sum(0.5 * (g[1:] * xi[1:] ** 2 + g[:-1] * xi[:-1] ** 2) * np.diff(xi))
    assert mass == pytest.approx(1.0 / 3.0, rel=1e-4)
    assert solution.g[0] == pytest.approx((gamma + 1.0) / (gamma - 1.0))
    assert np.all(np.diff(solution.g) < 0)  # the density falls from the shock inwards


def test_sedov_refined_peak():
    """The peak between shells: a parabola sampled at shell centres gives its vertex back
    (to rounding), wherever it lies in the shell; a maximum at the edge stays at its shell."""
    centres = np.linspace(0.005, 0.495, 50)
    for vertex in (0.3, 0.3012, 0.3049):
        profile = 4.0 - (centres - vertex) ** 2
        assert sedov.refined_peak(centres, profile) == pytest.approx(vertex, abs=1e-12)
    assert sedov.refined_peak(centres, centres) == centres[-1]


def test_sedov_blast_radius(primary_backend):
    """Peak of the radial density profile at t = 0.05, 8000 particles: measured 0.33 against
    r_s = 0.347 (5% inside, the shock is two smoothing lengths wide); asserted within 10%.
    Energy: measured |dE/E| 1.2e-3, asserted 5e-3."""
    simulation, _, _, energy = run("scenes/verify/sedov.toml", primary_backend, {"initial_conditions.resolution": 20})
    assert sedov.blast_profile(simulation, 25).error < 0.10
    assert energy < 5e-3


def test_noh_implosion(primary_backend):
    """17 000 particles at t = 0.4: mean density 19.6 in the shocked shell 0.1 < r < 0.15
    against 64, falling to 8.7 at the centre (wall heating).  At this resolution SPH
    compresses the gas three times too little, so the shock runs ahead (shock_front: 0.2125,
    1.59 r_s = 0.133).  Asserted: 15 < shell < 64, the front at 1 to 1.8 r_s, centre below
    the shell, the infall ahead of the shock (0.3 < r < 0.5) within 10% of rho0 (1 + t/r)^2,
    |dE/E| < 1e-3 (measured 6e-5)."""
    simulation, _, _, energy = run(
        "scenes/verify/noh.toml", primary_backend, {"initial_conditions.spacing": 0.0625, "run.t_end": 0.4}
    )
    shell = noh.shell_density(simulation, 0.1, 0.15)
    centre = noh.central_density(simulation, 0.05)
    ratio = noh.infall_ratio(simulation, 0.3, 0.5)  # ahead of the shock and inside the sphere's edge (0.6)
    front = noh.shock_front(simulation) / noh.shock_radius(simulation)
    assert 1.0 < front < 1.8  # ahead of r_s, as the low compression requires, but not lost in the infall
    assert 15.0 < shell < 64.0
    assert centre < shell
    assert ratio == pytest.approx(1.0, abs=0.1)
    assert energy < 1e-3


def test_square_stays_near_pressure_equilibrium(primary_backend):
    """Square test, 11 096 particles (resolution 20: a cube of 16^3 at density 4.096 in a
    unit box of 20^3 - 10^3 at density 1, P0 = 2.5) to t = 0.5, one sound crossing of the
    cube.  Measured: std(P/P0) 0.141 at t = 0 and 0.131 at t = 0.5; within two spacings of
    the faces r.m.s. 0.18 and max 0.43 (0.57 at t = 0); max v/c 0.21; 12.9% of the cube's
    particles outside it and 62.5% of its corners emptied (the spurious surface tension of
    density-energy SPH: the cube rounds); |dE/E| 2e-5.  Asserted: std 0.2, face max 0.8,
    v/c 0.5 (a static problem), escaped 0.3 and corner loss 0.95 (the cube not torn up),
    |dE/E| 1e-4 and momentum to rounding."""
    simulation, _, end, energy = run(
        "scenes/verify/square.toml", primary_backend, {"initial_conditions.resolution": 20, "run.t_end": 0.5}
    )
    m = square.measures(simulation)
    assert m.pressure_scatter < 0.2
    assert m.face_max < 0.8
    assert m.max_speed < 0.5
    assert m.escaped < 0.3 and m.corner_loss < 0.95
    assert energy < 1e-4
    assert max(abs(end[k]) for k in ("p_x", "p_y", "p_z")) < 1e-10


def test_interface_between_materials_in_pressure_equilibrium(primary_backend):
    """Tillotson iron (10 particles across) against granite (7 across, 2675 kg/m^3) at
    10 GPa, 2686 particles, to t = 1 (1.3 sound crossings of the granite slab).  Measured:
    within two h of the interfaces P/P0 - 1 r.m.s. 0.61 at t = 0 (iron's first plane at the
    pressure floor, granite's at 2.3 P0) and 0.28 at t = 1, max 0.56; bulk r.m.s. 0.04; max
    v/c 0.043; the facing planes moved 0.23 granite spacings apart (a gap opens); no particle
    crosses; the 10-90% density layer 0.80 spacings thick (1.53 at t = 0); |dE/E| 4.6e-5.
    Asserted: r.m.s. 0.45 (the particles must relax the start's 0.61), max 0.9, bulk 0.1,
    v/c 0.2, the gap within half a spacing, under 1% crossed (by under a spacing), width 2,
    |dE/E| 1e-4 and momentum to rounding."""
    simulation, _, end, energy = run(
        "scenes/verify/interface.toml", primary_backend, {"initial_conditions.resolution": 10, "run.t_end": 1.0}
    )
    m = interface.measures(simulation)
    assert m.rms < 0.45 and m.max < 0.9
    assert m.bulk_rms < 0.1
    assert m.mach < 0.2
    assert abs(m.gap) < 0.5
    assert m.crossed_fraction < 0.01 and m.crossed < 1.0
    assert m.width < 2.0
    assert energy < 1e-4
    assert max(abs(end[k]) for k in ("p_x", "p_y", "p_z")) < 1e-10


def test_evrard_collapse_conserves_energy(backend):
    """2000 particles through the collapse and bounce to t = 1.5: |dE/E| measured 2e-4
    (5000 particles to t = 2: 1.1e-4); asserted 5e-3."""
    simulation, start, end, energy = run(
        "scenes/verify/evrard.toml", backend, {"initial_conditions.particles": 2000, "run.t_end": 1.5}
    )
    assert end["E_int"] > 2.0 * start["E_int"], "the collapse must have heated the gas"
    assert energy < 5e-3


def test_polytrope_holds_hydrostatic_equilibrium(primary_backend):
    """n = 1 polytrope, 2000 particles, t = 3 (three sound-crossing times): L1 density error
    inside 0.8 R measured 0.07 and r.m.s. speed 0.03 c_centre; asserted 0.1 and 0.06."""
    simulation, *_ = run(
        "scenes/verify/polytrope.toml", primary_backend, {"initial_conditions.particles": 2000, "run.t_end": 3.0}
    )
    assert polytrope.density_error(simulation) < 0.1
    assert polytrope.rms_speed(simulation) < 0.06


def test_plummer_sphere_stays_virialised(primary_backend):
    """2000 particles, gravity only, to t = 3: virial ratio 2 E_kin/|E_pot| stays within 0.05
    of its start (measured 0.994 -> 0.989 at 5000 particles, t = 5), |dE/E| < 1e-3."""
    simulation, start, end, energy = run(
        "scenes/verify/plummer.toml", primary_backend, {"initial_conditions.particles": 2000, "run.t_end": 3.0}
    )
    assert "grid" not in simulation.stages and "tree" in simulation.stages
    ratio = [plummer.virial_ratio(d) for d in (start, end)]
    assert abs(ratio[1] - ratio[0]) < 0.05 and abs(ratio[0] - 1.0) < 0.05
    assert energy < 1e-3


def test_kepler_orbit_drift_per_orbit(primary_backend):
    """Two bodies, e = 0.5, 628 steps per orbit (dt_max = 0.01), four orbits.  Leapfrog keeps
    a shadow energy: the error oscillates within an orbit (measured at most 2.7e-4, at
    pericentre) but its orbit average drifts by 1e-11 per orbit.  Asserted: 5e-4, 1e-9
    per orbit, and angular momentum to rounding (1e-12; measured 4e-15)."""
    period = 2.0 * math.pi / math.sqrt(1.001)  # a = 1, G (M + m) = 1.001
    scene = sim.load_scene("scenes/verify/kepler.toml", {"run.backend": primary_backend})
    simulation = sim.Simulation(scene)
    start = simulation.diagnostics()
    energy, time, spin = [], [], []
    while simulation.time < 4 * period:
        simulation.step()
        d = simulation.diagnostics()
        energy.append(d["E_tot"])
        time.append(simulation.time)
        spin.append(d["L_z"])
    energy, time = np.array(energy), np.array(time)
    averages = [energy[(time >= k * period) & (time < (k + 1) * period)].mean() for k in range(4)]
    scale = abs(start["E_tot"])
    assert np.max(np.abs(energy - start["E_tot"])) / scale < 5e-4
    assert abs(averages[-1] - averages[0]) / scale / 3 < 1e-9
    assert abs(spin[-1] - start["L_z"]) < 1e-12 * abs(start["L_z"])


def gresho_profile(backend, balsara: bool):
    simulation, _, _, energy = run(
        "scenes/verify/gresho.toml",
        backend,
        {"initial_conditions.resolution": 32, "run.t_end": 0.5, "hydro.balsara": balsara},
    )
    return gresho.velocity_profile(simulation), energy


def test_gresho_vortex_is_kept_better_with_the_balsara_switch(primary_backend):
    """32^2 x 6 lattice (6144 particles) to t = 0.5: the L1 error of the binned v_phi(r)
    (r < 0.5) measured 0.102 with the Balsara switch and 0.134 with constant viscosity
    (alpha = 1), whose ring loses more of its peak (largest bin mean at 0.1 < r < 0.3: 0.70
    against 0.54; exact 1).  Asserted: <= 0.13 with the switch, below 0.85 times the
    constant-viscosity error, the switch's peak above 0.6, |dE/E| < 1e-3 (measured 3e-5)."""
    switched, energy = gresho_profile(primary_backend, True)
    constant, _ = gresho_profile(primary_backend, False)
    ring = (switched.centre > 0.1) & (switched.centre < 0.3)
    assert switched.profile_error <= 0.13
    assert switched.profile_error < 0.85 * constant.profile_error
    assert np.nanmax(switched.mean[ring]) > 0.6
    assert energy < 1e-3


def kelvin_helmholtz_amplitude(backend, t_end: float, **initial_conditions):
    simulation, *_ = run(
        "scenes/verify/kelvin_helmholtz.toml",
        backend,
        {
            "initial_conditions.resolution": 32,
            "run.t_end": t_end,
            **{f"initial_conditions.{key}": value for key, value in initial_conditions.items()},
        },
    )
    return kelvin_helmholtz.mode_amplitude(simulation)


def test_kelvin_helmholtz_mode_grows(primary_backend):
    """McNally et al.'s set-up, 9226 particles (32 per unit length in the rho = 1 bands), to
    t = 1: the seeded mode's amplitude M (their eqs. 6-9) grows from 0.01 to 0.0385, against
    0.0475 in their Pencil Code 4096^2 reference (19% below it: SPH grows more slowly after
    t = 0.8).  Asserted: M(1) > 0.025 (grown 2.5-fold) and within 50% of the reference."""
    grown = kelvin_helmholtz_amplitude(primary_backend, 1.0)
    reference = float(kelvin_helmholtz.reference_amplitude(1.0))
    assert grown > 0.025
    assert abs(grown / reference - 1.0) < 0.5


def test_kelvin_helmholtz_mode_needs_the_seed_and_the_shear(primary_backend):
    """The same without the seed (amplitude 0), to t = 0.5: the layered lattice is uniform
    in x, so nothing excites the mode (M measured 2e-12).  And seeded without the shear
    (U1 = U2 = 0), to t = 1, where the exact M stays 0.01: measured 0.0145, after a rise to
    0.017 at t = 0.8 (the SPH density step's spurious surface tension makes the displaced
    interface oscillate), against 0.0385 with the shear.  Asserted: M < 1e-6 unseeded, and
    below 0.02 unsheared."""
    assert kelvin_helmholtz_amplitude(primary_backend, 0.5, amplitude=0.0) < 1e-6
    assert kelvin_helmholtz_amplitude(primary_backend, 1.0, outer_velocity=0.0, inner_velocity=0.0) < 0.02
