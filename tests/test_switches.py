"""The viscosity and conduction switches (kernels/switches.py and each backend's pair
terms): every backend's switched pair terms against brute force, the plain scheme
recovered when every alpha is the plain one, conduction conserving energy and carrying heat
down the gradient, and the switches acting where they should in Sod's shock tube."""

from __future__ import annotations

import numpy as np
import pytest

import sim
from kernels import create_backend
from sim.params import hydro_params
from sim.scene import SceneError, load_scene

from .conftest import relative_difference
from .test_sph import COMPARED, evaluate, star_and_halo

SWITCHED = (*COMPARED, "internal_energy_laplacian", "alpha_viscosity_neighbour_max")


def forces(backend_name, hydro, state, alphas=None):
    """The SPH pass outputs (in id order) of state with the given switch arrays."""
    names = ("internal_energy_predicted", *SWITCHED)
    return evaluate(backend_name, "f64", hydro, state, names, **(alphas or {}))[0]


@pytest.fixture(scope="module")
def state():
    return star_and_halo(1500, seed=11)


@pytest.fixture(scope="module")
def alphas(state):
    """Switch arrays that differ from particle to particle."""
    rng = np.random.default_rng(3)
    n = len(state[2])
    return {"alpha_viscosity": rng.uniform(0.1, 2.0, n), "alpha_conduction": rng.uniform(0.0, 1.0, n)}


SWITCHED_HYDRO = hydro_params(h_tolerance=1e-10, h_max=5.0, viscosity_switch=True, conduction=True)


@pytest.fixture(scope="module")
def brute_force(state, alphas):
    return forces("reference", SWITCHED_HYDRO, state, alphas)


def test_switched_pair_terms_match_brute_force(backend, state, alphas, brute_force):
    fast = forces(backend, SWITCHED_HYDRO, state, alphas)
    for name in SWITCHED:
        difference = relative_difference(fast[name], brute_force[name])
        assert difference < 1e-10, f"{name}: {difference:.2e}"
    assert np.all(fast["alpha_viscosity_neighbour_max"] >= alphas["alpha_viscosity"])


def test_switch_at_the_plain_alpha_is_the_plain_scheme(backend, state):
    """alpha_ij / viscosity_alpha = 1 exactly when every alpha is viscosity_alpha: the same
    bits as the scheme without the switch."""
    plain = hydro_params(h_max=5.0)
    switched = hydro_params(h_max=5.0, viscosity_switch=True)
    n = len(state[2])
    a = forces(backend, plain, state)
    b = forces(backend, switched, state, {"alpha_viscosity": np.full(n, plain.viscosity_alpha)})
    for name in COMPARED:
        assert np.array_equal(a[name], b[name]), name


def test_conduction_conserves_energy_and_carries_heat_down_the_gradient(backend, state, alphas):
    """The conduction terms (with and without, the rest alike) sum to zero over m du/dt to
    rounding, and lower sum m u^2: heat flows from hot to cold."""
    without = forces(backend, hydro_params(h_tolerance=1e-10, h_max=5.0), state, alphas)
    with_conduction = forces(backend, hydro_params(h_tolerance=1e-10, h_max=5.0, conduction=True), state, alphas)
    m, u = without["mass"], without["internal_energy_predicted"]
    conduction = with_conduction["internal_energy_rate"] - without["internal_energy_rate"]
    scale = np.sum(np.abs(m * conduction))
    assert scale > 0.0
    assert abs(np.sum(m * conduction)) < 1e-12 * scale
    assert np.sum(m * u * conduction) < 0.0


def strong_shock_tube(backend: str, t_end: float):
    """Sod's tube with a left pressure of 10 (a pressure ratio of 100), both switches on,
    1620 particles on unjittered lattices, so that the undisturbed states are quiet (on
    jittered ones the viscosity switch answers the particle noise too, up to alpha 1.4)."""
    scene = load_scene(
        "scenes/verify/sod.toml",
        {"run.backend": backend, "initial_conditions.spacing": 0.025, "initial_conditions.width": 0.15,
         "initial_conditions.jitter": 0.0, "initial_conditions.left_pressure": 10.0, "run.t_end": t_end,
         "hydro.viscosity_switch": True, "hydro.conduction": True},
    )  # fmt: skip
    simulation = sim.Simulation(scene)
    while simulation.time < t_end * (1 - 1e-12):
        simulation.step(min(simulation.dt, t_end - simulation.time))
    return simulation


def test_switches_act_at_the_shock_and_the_contact_only(backend):
    """At t = 0.1: alpha_viscosity rises towards viscosity_alpha_max (2) at the shock front
    (measured 1.66) and decays from its start (1) in the undisturbed left state (0.73);
    alpha_conduction grows behind the shock, at the contact (0.17: capped there by the
    viscosity the shock left, 1 - alpha_viscosity / 2), and stays near its floor
    (0) in the left state (2e-3 at most, where the rarefactions near it)."""
    simulation = strong_shock_tube(backend, 0.1)
    p = simulation.particles("position", "velocity", "alpha_viscosity", "alpha_conduction")
    x, v = p["position"][:, 0], p["velocity"][:, 0]
    front = x[(v > 0.3 * v.max()) & (x > 1.0)].max()
    shock = np.abs(x - front) < 0.05
    quiet = (x > 0.42) & (x < 0.58)  # between the two rarefactions (heads at 1 - 3.7 t and, from x = 0, 3.7 t)
    assert p["alpha_viscosity"][shock].max() > 1.4
    assert p["alpha_viscosity"][quiet].max() < 0.8
    assert p["alpha_conduction"][(x > 1.0) & (x < front)].max() > 0.1
    assert p["alpha_conduction"][quiet].max() < 0.01


@pytest.mark.parametrize(
    ("changes", "named"),
    [
        ({"hydro.viscosity_switch": True, "hydro.viscosity_alpha": 0.0}, "hydro.viscosity_alpha = 0.0"),
        ({"hydro.viscosity_switch": True, "hydro.viscosity_alpha_min": 3.0}, "hydro.viscosity_alpha_min = 3.0"),
        ({"hydro.conduction": True, "hydro.conduction_alpha_min": 2.0}, "hydro.conduction_alpha_min = 2.0"),
        ({"hydro.viscosity_decay": -1.0}, "hydro.viscosity_decay = -1.0"),
    ],
)
def test_switch_settings_are_checked(changes, named):
    with pytest.raises(SceneError, match=named.replace(".", r"\.")):
        load_scene("scenes/verify/sod.toml", changes)


@pytest.mark.parametrize("dt", [0.0, 1e-3])
def test_backend_switch_update_is_the_host_definition(backend, dt):
    """Each backend's update_switches against kernels/switches.py's advance_switches (the
    default, on the host) on random arrays, both switches on; f64, to 1e-12."""
    from kernels.arrays import SWITCH_ARRAYS
    from kernels.switches import INPUT_ARRAYS, advance_switches

    rng = np.random.default_rng(5)
    n = 500
    arrays = {
        "smoothing_length": rng.uniform(0.05, 0.2, n), "sound_speed": rng.uniform(0.5, 2.0, n),
        "signal_speed": rng.uniform(1.0, 5.0, n), "velocity_divergence": rng.normal(0.0, 10.0, n),
        "internal_energy_predicted": rng.uniform(-0.1, 2.0, n), "alpha_viscosity": rng.uniform(0.0, 2.0, n),
        "velocity_divergence_previous": rng.normal(0.0, 10.0, n), "alpha_conduction": rng.uniform(0.0, 1.0, n),
        "internal_energy_laplacian": rng.normal(0.0, 50.0, n), "alpha_viscosity_neighbour_max": rng.uniform(0.0, 2.0, n),
    }  # fmt: skip
    hydro = hydro_params(viscosity_switch=True, conduction=True)
    b = create_backend(backend, n, precision="f64")
    b.set_arrays(position=rng.uniform(size=(n, 3)), id=np.arange(n), **arrays)
    b.update_switches(hydro, dt)
    device = b.get_arrays(*SWITCH_ARRAYS)
    host = advance_switches({name: arrays[name] for name in (*INPUT_ARRAYS, *SWITCH_ARRAYS)}, hydro, dt)
    for name, value in host.items():
        assert np.allclose(device[name], value, rtol=1e-12, atol=1e-14), name
