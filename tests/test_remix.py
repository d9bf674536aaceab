"""REMIX (hydro.scheme = "remix", kernels/remix.py): on the reference backend the
reproducing kernel's identities, exact conservation by the pair terms, the evolved
density's resume, the interface at rest and the refusals; the Taichi and Warp backends
against the reference, to rounding, and their resume."""

from __future__ import annotations

import numpy as np
import pytest

import sim
from kernels.reference import remix
from sim.crosscheck import crosscheck, relative_differences
from sim.problems import interface
from sim.scene import SceneError

from .conftest import FAST_BACKENDS

INTERFACE = "scenes/verify/interface.toml"


def remix_scene(**overrides):
    values = {"run.backend": "reference", "hydro.scheme": "remix", "initial_conditions.resolution": 6}
    return sim.load_scene(INTERFACE, {**values, **overrides})


def shaken(simulation, seed: int, scale: float):
    """Positions moved by up to scale spacings and random velocities (drawn in id order, so
    that every backend gets the same), then the forces again."""
    rng = np.random.default_rng(seed)
    b = simulation.backend
    arrays = b.get_arrays("position", "id")
    x, ids = arrays["position"], arrays["id"]
    spacing = interface.slabs(simulation.scene).spacing_left
    v = rng.normal(scale=0.1, size=x.shape)[ids]
    moved = x + rng.uniform(-scale, scale, x.shape)[ids] * spacing
    b.set_arrays(position=moved, velocity=v, velocity_predicted=v)
    simulation._evaluate_forces()
    return b


def test_reproducing_kernel_and_its_gradient_are_exact_at_fixed_h():
    """With every h equal (no grad-h terms), on a shaken lattice: sum_j V_j W~_ij = 1,
    sum_j V_j x_ij W~_ij = 0, and the gradient reproduces a constant and a linear field
    exactly, to rounding.  G is the gradient in the field point (the paper's and SWIFT's
    reading), so particle i's own term W~_ii = A_i W(0) contributes V_i W(0) (grad A_i + A_i
    B_i) to sum_j V_j G_ij = 0, and nothing to sum_j V_j (x_j - x_i) G_ij = identity."""
    scene = remix_scene(**{"hydro.adaptive": False, "hydro.smoothing_length": 0.2})
    simulation = sim.Simulation(scene)
    b = shaken(simulation, 1, 0.05)
    state, k = b._state(), b._remix
    assert np.all(k.vacuum == 1.0)  # no free surface: the reproducing kernel alone
    volume = state["mass"] / state["density"]
    h = state["smoothing_length"]
    kernel, gamma = simulation.hydro.kernel, simulation.hydro.kernel.gamma
    worst = {"zeroth": 0.0, "first": 0.0, "gradient": 0.0, "linear": 0.0}
    for rows, dx, r in b._pairs():
        near = (r > 0) & (r < gamma * h[rows, None])
        w_i = kernel.w(r / (gamma * h[rows, None])) / (gamma * h[rows, None]) ** 3
        w_j = kernel.w(r / (gamma * h[None, :])) / (gamma * h[None, :]) ** 3
        w_bar = np.where(near, 0.5 * (w_i + w_j), 0.0)
        w_bar[np.arange(len(w_bar)), np.arange(rows.start, rows.stop)] = w_i[0, rows.start]  # the self term
        reproducing = k.A[rows, None] * (1.0 + np.einsum("ib,ijb->ij", k.B[rows], dx)) * w_bar
        zeroth = reproducing @ volume
        first = np.einsum("ij,j,ijk->ik", reproducing, volume, dx)
        pair, g_i, _, _ = remix.reproducing_gradients(kernel, gamma, h, k, rows, dx, r)
        g_i = np.where(pair[..., None], g_i, 0.0)
        own = volume[rows, None] * w_i[0, rows.start] * (k.grad_A[rows] + k.A[rows, None] * k.B[rows])
        gradient = np.einsum("ija,j->ia", g_i, volume) + own
        linear = np.einsum("ijb,ija,j->iba", -dx, g_i, volume)
        worst["zeroth"] = max(worst["zeroth"], np.abs(zeroth - 1.0).max())
        worst["first"] = max(worst["first"], np.abs(first).max() / h.max())
        worst["gradient"] = max(worst["gradient"], np.abs(gradient).max() * h.max())
        worst["linear"] = max(worst["linear"], np.abs(linear - np.eye(3)).max())
    assert max(worst.values()) < 1e-10, worst


def test_reproducing_kernel_is_exact_over_either_support_with_adaptive_h():
    """With h adapting to a two-material lattice (h jumps at the interfaces), W~ reproduces a
    constant and a linear field exactly over the pairs the force pass takes, those within
    either support: the moments take the j whose support alone reaches i, as SWIFT's
    gradient loop does (i's own support alone, as planetsim first took, leaves
    sum_j V_j W~_ij - 1 at 1e-3 here, and a spurious force of order P/(rho h) wherever h
    jumps)."""
    simulation = sim.Simulation(remix_scene())
    b = shaken(simulation, 6, 0.1)
    state, k = b._state(), b._remix
    volume, h = state["mass"] / state["density"], state["smoothing_length"]
    assert h.max() / h.min() > 1.15 and k.at_h_max.mean() < 0.5  # the supports differ across the interfaces
    kernel, gamma = simulation.hydro.kernel, simulation.hydro.kernel.gamma
    w_self = kernel.w(np.zeros(1))[0] / (gamma * h) ** 3
    worst = 0.0
    for rows, dx, r in b._pairs():
        either = (r > 0) & ((r < gamma * h[rows, None]) | (r < gamma * h[None, :]))
        w_i = kernel.w(r / (gamma * h[rows, None])) / (gamma * h[rows, None]) ** 3
        w_j = kernel.w(r / (gamma * h[None, :])) / (gamma * h[None, :]) ** 3
        w_bar = np.where(either, 0.5 * (w_i + w_j), 0.0)
        reproducing = k.A[rows, None] * (1.0 + np.einsum("ib,ijb->ij", k.B[rows], dx)) * w_bar
        zeroth = reproducing @ volume + k.A[rows] * volume[rows] * w_self[rows]
        first = np.einsum("ij,j,ijk->ik", reproducing, volume, dx)
        kept = ~k.at_h_max[rows]  # at h_max a particle takes the standard kernel (A = 1, B = 0)
        worst = max(worst, np.abs(zeroth - 1.0)[kept].max(), np.abs(first[kept]).max() / h.max())
    assert worst < 1e-10, worst


@pytest.mark.parametrize("name", ["reference", *FAST_BACKENDS])
def test_the_evolved_density_stops_at_its_floor(name):
    """A kick that would take the evolved density below a particle's own term of its kernel
    sum, m W(0, h), leaves it there and zeroes its rate (SWIFT's REMIX floor); the others take
    the change, at most half of rho per kick.  Through a step's two kicks, at rest: rho 10,
    10, 10, 1 with rates -1, 4, -30, -0.5 and the floor at 3."""
    from kernels import create_backend

    n = 4
    b = create_backend(name, n, precision="f64")
    zeros = np.zeros((n, 3))
    b.set_arrays(position=zeros, velocity=zeros, velocity_predicted=zeros, mass=np.full(n, 2.0))
    b.set_arrays(smoothing_length=np.ones(n), density=np.array([10.0, 10.0, 10.0, 1.0]))
    b.set_arrays(density_rate=np.array([-1.0, 4.0, -30.0, -0.5]))
    floor = 1.5  # W(0) h^3 of some kernel: the floor is 1.5 m / h^3 = 3
    b.kick_drift(1.0, False, False, floor)  # to 9.5, 12, 5 and 3 (held) at the half kick
    predicted = b.get_arrays("density", "density_rate")
    np.testing.assert_allclose(predicted["density"], [9.0, 14.0, 3.0, 3.0], rtol=1e-15)
    np.testing.assert_array_equal(predicted["density_rate"], [-1.0, 4.0, -30.0, 0.0])
    b.kick(1.0, False, floor)
    kicked = b.get_arrays("density", "density_rate")
    np.testing.assert_allclose(kicked["density"], [9.0, 14.0, 3.0, 3.0], rtol=1e-15)
    np.testing.assert_array_equal(kicked["density_rate"], [-1.0, 4.0, 0.0, 0.0])


def test_pair_terms_conserve_momentum_and_energy():
    """On a shaken two-material lattice with adaptive h and random velocities (viscosity,
    diffusion and the normalising term all acting): sum m a = 0 and sum m (v.a + du/dt) = 0
    to rounding, the pair terms being antisymmetric."""
    simulation = sim.Simulation(remix_scene())
    b = shaken(simulation, 2, 0.3)
    p = b.get_arrays("mass", "velocity_predicted", "acceleration_hydro", "internal_energy_rate", "density_rate")
    m, v, a, du = p["mass"], p["velocity_predicted"], p["acceleration_hydro"], p["internal_energy_rate"]
    assert np.abs(p["density_rate"]).max() > 0  # the density does evolve here
    momentum = np.abs((m[:, None] * a).sum(axis=0)).max() / np.abs(m[:, None] * a).sum()
    power = m * (np.einsum("ia,ia->i", v, a) + du)
    assert momentum < 1e-13 and abs(power.sum()) / np.abs(power).sum() < 1e-13


def test_interface_at_rest_keeps_its_pressure():
    """Iron against granite at 10 GPa (560 particles), to t = 0.2: the evolved density starts
    at each slab's own density, so the pressure near the interfaces starts at P0; the pair
    terms are not zero there, and the slabs ring (r.m.s. P/P0 - 1 within 2 h of the
    interfaces measured 0.0033 at t = 0.02, 0.085 at 0.2, 0.039 at 1).  The standard
    scheme's kernel sum smooths the step: 0.55 at t = 0.2 (0.46 at 1).  Asserted at t = 0.2:
    below 0.15 and below a quarter of the standard scheme's."""
    results = {}
    for scheme in ("remix", "standard"):
        scene = remix_scene(**{"hydro.scheme": scheme, "run.t_end": 0.2})
        simulation = sim.Simulation(scene)
        while simulation.time < scene.run.t_end * (1 - 1e-12):
            simulation.step(min(simulation.dt, scene.run.t_end - simulation.time))
        results[scheme] = interface.measures(simulation).rms
    assert results["remix"] < 0.15 and results["remix"] < 0.25 * results["standard"], results


def surface_radii(simulation, profile) -> np.ndarray:
    """The radii enclosing 99% and 99.9% of the body's mass, less the hydrostatic
    profile's, in units of its radius."""
    from sim.planets import radius_offsets

    p = simulation.particles("position", "mass")
    return radius_offsets(profile, p["position"] * simulation.units.length_m, p["mass"], [0.99, 0.999])


def test_a_settled_planet_keeps_its_surface_closer_to_its_profile(tmp_path, monkeypatch):
    """The vacuum boundary: the rocky impact's Earth alone (Tillotson iron and granite, 5000
    particles), settled under each scheme for 3 crossing times, then free for about 3 more.
    The standard scheme's kernel sum falls short at the surface, so its settled surface sits
    inside the profile: the radius enclosing 99% of the mass 0.032 R inside, and there it
    stays.  REMIX's evolved density has no such deficit: 0.013 R inside after settling,
    within 0.013 R throughout.  Asserted: REMIX's largest offset over the run, at 99% and at
    99.9% of the mass, below 0.6 of the standard scheme's.  (The same settled states in
    SWIFT's REMIX and planetary SPH give the same radii to 0.002 R: benchmarks/RESULTS.md.)"""
    from sim.planets import layer_specs, solve_profile
    from sim.scene import validate

    from .test_planets import rocky_scene

    monkeypatch.setenv("PLANETSIM_CACHE", str(tmp_path))
    worst = {}
    for scheme in ("standard", "remix"):
        changes = {
            "initial_conditions.impactor": None, "initial_conditions.particles": 5000,
            "initial_conditions.settle_crossings": 3.0, "run.precision": "f64", "hydro.scheme": scheme,
        }  # fmt: skip
        scene = validate(rocky_scene(**changes))
        simulation = sim.Simulation(scene)
        body = scene.initial_conditions.target
        profile = solve_profile(
            layer_specs(body, simulation.units), body["surface_pressure_Pa"], body["surface_temperature_K"]
        )
        offsets = [surface_radii(simulation, profile)]
        while simulation.time < 3.0:
            simulation.step()
            if simulation.step_count % 10 == 0:
                offsets.append(surface_radii(simulation, profile))
        worst[scheme] = np.abs(offsets).max(axis=0)
    assert np.all(worst["standard"] > 0.02), worst  # the deficit this guards against is there
    assert np.all(worst["remix"] < 0.6 * worst["standard"]), worst


@pytest.mark.parametrize("backend_name", ["reference", *FAST_BACKENDS])
def test_resume_is_bit_for_bit(backend_name):
    """Two steps, a checkpoint, two more: the same evolved density, velocities and energies
    as four steps straight (on a fast backend the evolved density at the half kick is
    reordered by each step's sort)."""
    scene = remix_scene(**{"run.backend": backend_name})
    straight = sim.Simulation(scene)
    shaken(straight, 3, 0.2)
    resumed = sim.Simulation(scene)
    shaken(resumed, 3, 0.2)
    for _ in range(2):
        straight.step()
        resumed.step()
    again = sim.Simulation(scene, checkpoint=resumed.checkpoint_state())
    for _ in range(2):
        straight.step()
        again.step()
    names = ("density", "velocity", "internal_energy", "position", "density_rate")
    first, second = straight.particles(*names), again.particles(*names)
    for name in names:
        assert np.array_equal(first[name], second[name]), name


BOUNDS = {"f64": (1e-12, 1e-12), "f32": (2e-5, 1e-4)}


@pytest.mark.parametrize("precision", ["f64", "f32"])
def test_fast_backends_agree_with_the_reference(backend, precision):
    """A fast backend's passes against the reference's, on the shaken two-material lattice
    with random velocities (every term acting): h, the acceleration, du/dt, d rho/dt and
    the signal speed per particle, relative to their r.m.s. (measured at most 1.5e-14 in
    f64, 7.2e-6 in f32, where the reference computes REMIX in float64); then 5 steps from
    the lattice (velocities measured 8e-14 and 2.3e-5)."""
    overrides = {"run.precision": precision}
    if precision == "f32":  # below the solve's stopping point, which would set the difference
        overrides["hydro.h_tolerance"] = 1e-6
    evaluations = {}
    for name in ("reference", backend):
        simulation = sim.Simulation(remix_scene(**overrides, **{"run.backend": name}))
        shaken(simulation, 4, 0.3)
        names = ("smoothing_length", "acceleration_hydro", "internal_energy_rate", "density_rate", "signal_speed")
        evaluations[name] = simulation.particles(*names)
    force_bound, step_bound = BOUNDS[precision]
    for name, reference in evaluations["reference"].items():
        assert relative_differences(evaluations[backend][name], reference)[0] < force_bound, name
    initial, final = crosscheck(remix_scene(**overrides), ["reference", backend], 5)
    assert {d.quantity for d in initial} >= {"density", "SPH acceleration", "d rho/dt"}
    for difference in final:
        assert difference.max_relative < step_bound, difference


def test_backends_agree_across_a_periodic_planetary_interface():
    """SWIFT's Earth-like Kelvin-Helmholtz set-up at its coarsest (ANEOS iron alloy between
    forsterite, periodic in every axis, so Taichi searches the grid over the images instead
    of its neighbour list): every backend's force evaluation and 3 steps agree in f64
    (measured 1.1e-13 and 1.3e-15)."""
    scene = sim.load_scene(
        "scenes/verify/kelvin_helmholtz_planetary.toml",
        {"hydro.scheme": "remix", "initial_conditions.resolution": 8, "run.precision": "f64"},
    )
    initial, final = crosscheck(scene, [*FAST_BACKENDS, "reference"], 3)
    for difference in initial + final:
        assert difference.max_relative < 1e-11, difference


def test_a_backend_without_remix_is_one_line(monkeypatch):
    from kernels.taichi import TaichiBackend

    monkeypatch.setattr(TaichiBackend, "hydro_schemes", frozenset({"standard"}))
    with pytest.raises(SceneError) as error:
        sim.Simulation(remix_scene(**{"run.backend": "taichi"}))
    assert str(error.value) == "hydro.scheme = 'remix': the taichi backend has standard"


@pytest.mark.parametrize(
    ("override", "message"),
    [
        ({"hydro.viscosity_switch": True}, "hydro.viscosity_switch = true"),
        ({"hydro.interface_density": True}, "hydro.interface_density = true"),
        ({"timestep.individual": True}, "timestep.individual = true"),
        ({"hydro.viscosity_alpha": 2.0}, "hydro.viscosity_alpha = 2.0: not used"),
    ],
)
def test_what_remix_does_not_take_yet_is_one_line(override, message):
    with pytest.raises(SceneError) as error:
        remix_scene(**override)
    assert message in str(error.value) and "\n" not in str(error.value)
