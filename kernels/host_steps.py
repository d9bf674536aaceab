"""Host definitions that the backends' device kernels reproduce: each particle's own time step, the
limit on a kick's loss of internal energy, and the individual time steps' kick, drift and limiter
search (kernels.interface.Backend's defaults, in float64, for small runs and cross-checks)."""

from __future__ import annotations

import numpy as np

from .arrays import DRIFT_ARRAYS, KICK_ARRAYS

LIMITED_ENERGY_LOSS = 0.5  # a kick takes at most this fraction of a particle's u (every backend)


def limited_change(u, change):
    """A kick's change of u, limited to take at most half of it, as SWIFT's planetary and
    minimal schemes limit theirs: a cold, compressed particle that expands (du/dt =
    -(P / rho) div v with P > 0 down to u = 0 in the Tillotson and ANEOS forms) approaches
    u = 0 instead of overshooting below it in one step, which the guards would stop as a
    failed step.  The limit never acts where u changes by less than half in a kick, so
    runs that never meet it are unchanged, bit for bit; where it acts it adds back a little
    energy, which the energy error shows."""
    return np.maximum(change, -LIMITED_ENERGY_LOSS * u)


def slab_field(y, gravity: float, plane: float, period: float) -> tuple[np.ndarray, np.ndarray]:
    """The slab gravity's (acceleration a_y, potential per unit mass) at heights y: a pull of
    magnitude gravity towards the plane y = plane, a_y = -gravity sign(y - plane), potential
    gravity |y - plane|, both of the nearest image of the plane when the y axis is periodic
    with this period (0: open).  The definition that the device kernels reproduce."""
    offset = np.asarray(y, dtype=np.float64) - plane
    if period > 0:
        offset = offset - period * np.floor(offset / period + 0.5)
    return -gravity * np.sign(offset), gravity * np.abs(offset)


def particle_timesteps(
    arrays: dict[str, np.ndarray],
    *,
    cfl: float,
    acceleration_factor: float,
    hydro: bool,
    softening: float,
    kernel_gamma: float = 1.0,
) -> np.ndarray:
    """Each particle's own time step from host arrays (TIMESTEP_ARRAYS): the smaller of the
    CFL step 2 cfl H / v_sig (with hydro; H = kernel_gamma h) and acceleration_factor
    sqrt(length / |a|), length = min(h, softening) (h without gravity or with zero softening,
    softening without hydro); inf where neither applies.  Backend.max_timestep is its
    minimum, which the device kernels reproduce."""
    acceleration = arrays["acceleration_hydro"] + arrays["acceleration_gravity"] + arrays["acceleration_external"]
    magnitude = np.linalg.norm(acceleration.astype(np.float64), axis=1)
    h = arrays["smoothing_length"].astype(np.float64)
    length = h if hydro else np.full(len(h), softening)
    if hydro and softening > 0:
        length = np.minimum(length, softening)
    dt = np.full(len(h), np.inf)
    with np.errstate(divide="ignore", invalid="ignore"):
        if hydro:
            speed = arrays["signal_speed"].astype(np.float64)
            fast = speed > 0
            dt[fast] = 2.0 * cfl * kernel_gamma * h[fast] / speed[fast]
        usable = (magnitude > 0) & (length > 0)
        dt[usable] = np.minimum(dt[usable], acceleration_factor * np.sqrt(length[usable] / magnitude[usable]))
    return dt


def neighbour_min(backend, values: np.ndarray, kernel_gamma: float, only_above: int = -1) -> np.ndarray:
    """Backend.neighbour_min on the host: every pair compared, in chunks of rows."""
    arrays = backend.get_arrays("position", "smoothing_length")
    x = arrays["position"].astype(np.float64)
    support = kernel_gamma * arrays["smoothing_length"].astype(np.float64)
    values = np.asarray(values)
    least = np.empty_like(values)
    rows = max(1, (1 << 22) // backend.n)
    for first in range(0, backend.n, rows):
        dx = x[first : first + rows, None, :] - x[None, :, :]
        for d in np.flatnonzero(backend.periodic_box > 0):
            dx[..., d] -= backend.periodic_box[d] * np.round(dx[..., d] / backend.periodic_box[d])
        inside = np.einsum("ijk,ijk->ij", dx, dx) < support[first : first + rows, None] ** 2
        inside[np.arange(len(inside)), np.arange(first, first + len(inside))] = True
        least[first : first + rows] = np.where(inside, values[None, :], np.iinfo(values.dtype).max).min(axis=1)
    return np.where(values <= only_above, values, least)


def kick_particles(
    backend, kicked: np.ndarray, duration: np.ndarray, closing: bool, evolve_internal_energy: bool
) -> None:
    """Backend.kick_particles on the host, in float64."""
    a = backend.get_arrays(*KICK_ARRAYS)
    which = np.asarray(kicked) != 0
    duration = np.asarray(duration, dtype=np.float64)[which]
    acceleration = (a["acceleration_hydro"] + a["acceleration_gravity"] + a["acceleration_external"])[which]
    velocity = a["velocity"].astype(np.float64)
    velocity[which] += duration[:, None] * acceleration
    changed = {"velocity": velocity}
    if closing:
        predicted = a["velocity_predicted"].astype(np.float64)
        predicted[which] = velocity[which]
        changed["velocity_predicted"] = predicted
    if evolve_internal_energy:
        u = a["internal_energy"].astype(np.float64)
        change = duration * a["internal_energy_rate"][which]
        # a negative duration takes back part of a kick, as it was
        u[which] += np.where(duration > 0, limited_change(u[which], change), change)
        changed["internal_energy"] = u
        if closing:
            u_predicted = a["internal_energy_predicted"].astype(np.float64)
            u_predicted[which] = u[which]
            changed["internal_energy_predicted"] = u_predicted
    backend.set_arrays(**changed)


def drift_particles(
    backend, dt: float, offset: np.ndarray, evolve_internal_energy: bool, hydro: bool, predict_smoothing_length: bool
) -> None:
    """Backend.drift_particles on the host, in float64."""
    a = backend.get_arrays(*DRIFT_ARRAYS)
    offset = np.asarray(offset, dtype=np.float64)
    x = a["position"].astype(np.float64) + dt * a["velocity"].astype(np.float64)
    for d in np.flatnonzero(backend.periodic_box > 0):
        x[:, d] -= backend.periodic_box[d] * np.floor(x[:, d] / backend.periodic_box[d])
    acceleration = a["acceleration_hydro"] + a["acceleration_gravity"] + a["acceleration_external"]
    changed = {"position": x, "velocity_predicted": a["velocity"] + offset[:, None] * acceleration}
    if evolve_internal_energy:
        u = a["internal_energy"]
        changed["internal_energy_predicted"] = u + limited_change(u, offset * a["internal_energy_rate"])
    if hydro:
        divergence = a["velocity_divergence"].astype(np.float64)
        if predict_smoothing_length:
            changed["smoothing_length"] = a["smoothing_length"] * np.exp(divergence * dt / 3.0)
        changed["density"] = a["density"] * np.exp(-divergence * dt)
    backend.set_arrays(**changed)
