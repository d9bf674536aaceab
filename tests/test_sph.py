"""Grid SPH against brute-force SPH: every quantity of the density and force passes agrees
to rounding (f64: 1e-10 of the largest value; f32: 1e-4, the f32 rounding amplified by
the smoothing-length solve), for the three kernels, on bodies whose h varies ten-fold.
The SPH forces conserve momentum and energy pair by pair, to rounding."""

from __future__ import annotations

import numpy as np
import pytest

from kernels import create_backend
from kernels.smoothing_kernels import KERNEL_NAMES
from sim.eos import IdealGas
from sim.initial_conditions import PolytropeProfile, polytrope_body
from sim.params import hydro_params

from .conftest import relative_difference

COMPARED = (
    "density", "smoothing_length", "grad_h_term", "velocity_divergence", "velocity_curl",
    "acceleration_hydro", "internal_energy_rate", "signal_speed",
)  # fmt: skip
BOUND = {"f64": 1e-10, "f32": 1e-4}


def star_and_halo(n: int, seed: int):
    """A polytrope (h grows 3x towards the surface) inside a sparse Gaussian halo: h varies
    about ten-fold from the core to the halo."""
    rng = np.random.default_rng(seed)
    n_halo = n // 5
    profile = PolytropeProfile(1.0, 1.0, 1.0, 1.0)
    body, mass, *_ = polytrope_body(n - n_halo, profile, IdealGas(2.0), 1.2, "lattice", rng)
    halo = rng.normal(size=(n_halo, 3)) * 1.5
    position = np.concatenate([body, halo])
    mass = np.concatenate([mass, np.full(n_halo, mass[0] * 0.5)])
    velocity = 0.3 * rng.normal(size=(n, 3)) + np.cross([0.0, 0.0, 0.5], position)  # noise plus rotation
    u = 1.0 + 0.5 * rng.uniform(size=n)
    return position, velocity, mass, u, np.full(n, 0.1)


def density_pass(backend_name, precision, hydro, state, **arrays):
    """A backend holding state (and the given arrays), after its density pass, and its stats."""
    position, velocity, mass, u, h = state
    n = len(mass)
    b = create_backend(backend_name, n, precision=precision)
    b.set_arrays(position=position, velocity=velocity, velocity_predicted=velocity, mass=mass,
                 internal_energy=u, internal_energy_predicted=u, smoothing_length=h, id=np.arange(n), **arrays)  # fmt: skip
    b.sort()
    b.build_grid(hydro)
    return b, b.density(hydro)


def in_id_order(b, *names: str) -> dict[str, np.ndarray]:
    """The backend's named arrays, in id order."""
    out = b.get_arrays("id", *names)
    order = np.argsort(out.pop("id"))
    return {k: v[order] for k, v in out.items()}


def evaluate(backend_name, precision, hydro, state, names=COMPARED, **arrays):
    """The named outputs (with mass and velocity_predicted, in id order) of the density and
    force passes on state (and the given arrays), an ideal gas of gamma 5/3; and the density
    stats."""
    b, stats = density_pass(backend_name, precision, hydro, state, **arrays)
    current = b.get_arrays("density", "internal_energy_predicted")
    pressure, sound_speed = IdealGas(5.0 / 3.0).pressure_sound_speed(
        current["density"], current["internal_energy_predicted"]
    )
    b.set_arrays(pressure=pressure, sound_speed=sound_speed)
    b.sph_forces(hydro)
    return in_id_order(b, "mass", "velocity_predicted", *names), stats


@pytest.fixture(scope="module")
def state():
    return star_and_halo(2000, seed=5)


@pytest.fixture(scope="module")
def reference(state):
    """evaluate("reference", precision, hydro, state), computed once for all the backends
    compared with it (the reference is deterministic: the same arrays every time)."""
    results = {}

    def exact(precision, hydro):
        if (precision, hydro) not in results:
            results[precision, hydro] = evaluate("reference", precision, hydro, state)
        return results[precision, hydro]

    return exact


@pytest.mark.parametrize("kernel", KERNEL_NAMES)
@pytest.mark.parametrize("precision", ["f64", "f32"])  # outermost: one Taichi re-initialisation
def test_grid_sph_matches_brute_force(backend, kernel, precision, state, reference):
    # the truncated Gaussian jumps at its cutoff, so a root there is reached by bisection
    hydro = hydro_params(
        kernel=kernel, h_tolerance=1e-12 if precision == "f64" else 1e-5, h_max=5.0, h_max_iterations=80
    )
    fast, stats = evaluate(backend, precision, hydro, state)
    exact, _ = reference(precision, hydro)
    h = exact["smoothing_length"]
    assert h.max() / h.min() > 10.0, "the test body must have h varying ten-fold"
    assert stats["h_not_converged"] == 0 and stats["h_at_max"] == 0
    for name in COMPARED:
        difference = relative_difference(fast[name], exact[name])
        assert difference < BOUND[precision], f"{name}: {difference:.2e}"


def test_fixed_smoothing_length_seed_mode(backend, state, reference):
    hydro = hydro_params(kernel="gaussian", adaptive=False, gaussian_cutoff=3.0)
    fast, _ = evaluate(backend, "f64", hydro, state)
    exact, _ = reference("f64", hydro)
    assert np.all(fast["smoothing_length"] == 0.1)
    assert np.all(fast["grad_h_term"] == 1.0)
    for name in COMPARED:
        assert relative_difference(fast[name], exact[name]) < BOUND["f64"], name


def test_forces_conserve_momentum_and_energy(backend, state):
    hydro = hydro_params(h_tolerance=1e-10, h_max=5.0)
    out, _ = evaluate(backend, "f64", hydro, state)
    m = out["mass"][:, None]
    force = m * out["acceleration_hydro"]
    assert np.linalg.norm(force.sum(axis=0)) < 1e-12 * np.abs(force).sum()
    # dE/dt = sum m (v . a + du/dt) vanishes pair by pair for the symmetric form
    power = np.sum(m * out["velocity_predicted"] * out["acceleration_hydro"], axis=1)
    heating = out["mass"] * out["internal_energy_rate"]
    assert abs(power.sum() + heating.sum()) < 1e-12 * (np.abs(power).sum() + np.abs(heating).sum())


def test_candidates_per_neighbour_stays_bounded_where_h_varies(backend, state):
    """The multi-level grid lets each particle search cells matched to its own h."""
    _, stats = evaluate(backend, "f64", hydro_params(h_max=5.0), state)
    assert stats["candidates_per_neighbour"] < 15.0


@pytest.mark.parametrize("precision", ["f64", "f32"])
def test_force_pass_from_the_density_neighbour_list_is_bit_identical(precision, state):
    """The Taichi density pass lists each particle's neighbours, in the order of its search,
    and the force pass takes them from there instead of searching again: the same pairs in
    the same order, so the same bits as a force pass that searches (forced by setting the
    positions again, which drops the list)."""
    position, velocity, mass, u, h = state
    n = len(mass)
    hydro = hydro_params()
    b = create_backend("taichi", n, precision=precision)
    b.set_arrays(position=position, velocity=velocity, velocity_predicted=velocity, mass=mass,
                 internal_energy=u, internal_energy_predicted=u, smoothing_length=h, id=np.arange(n))  # fmt: skip
    b.sort()
    b.build_grid(hydro)
    b.density(hydro)
    arrays = b.get_arrays("density", "internal_energy_predicted", "position", "neighbour_count")
    pressure, sound_speed = IdealGas(5.0 / 3.0).pressure_sound_speed(
        arrays["density"], arrays["internal_energy_predicted"]
    )
    b.set_arrays(pressure=pressure, sound_speed=sound_speed)
    outputs = ("acceleration_hydro", "internal_energy_rate", "signal_speed")
    listed = b.sph_forces(hydro)["candidates_mean"]
    from_list = b.get_arrays(*outputs)
    b.set_arrays(position=arrays["position"])
    searched = b.sph_forces(hydro)["candidates_mean"]
    from_search = b.get_arrays(*outputs)
    assert listed < 0.5 * searched, (listed, searched)  # the list was used: no candidates beyond the neighbours
    assert np.count_nonzero(arrays["neighbour_count"] > 64) > 0  # some particles fall back to the search
    for name in outputs:
        assert np.array_equal(from_list[name], from_search[name]), name
