"""Kick-drift-kick leapfrog, external forces and the time-step criterion."""

import taichi as ti

from .blocks import BLOCK, block_count, block_end
from .types import Reals, Vectors


@ti.kernel
def kick_drift(
    evolve_u: ti.template(),
    predict_h: ti.template(),
    position: Vectors,
    velocity: Vectors,
    velocity_predicted: Vectors,
    acceleration_hydro: Vectors,
    acceleration_gravity: Vectors,
    acceleration_external: Vectors,
    internal_energy: Reals,
    internal_energy_predicted: Reals,
    internal_energy_rate: Reals,
    smoothing_length: Reals,
    velocity_divergence: Reals,
    periodic_box: ti.math.vec3,
    dt: float,
):
    """v(t+dt/2) = v + a dt/2, x(t+dt) = x + v(t+dt/2) dt (wrapped into a periodic box),
    and the predictions at t+dt (v + a dt, u + du/dt dt) used by the force evaluation."""
    for i in position:
        a = acceleration_hydro[i] + acceleration_gravity[i] + acceleration_external[i]
        v_half = velocity[i] + 0.5 * dt * a
        velocity[i] = v_half
        x = position[i] + dt * v_half
        for d in ti.static(range(3)):
            if periodic_box[d] > 0.0:
                x[d] -= periodic_box[d] * ti.floor(x[d] / periodic_box[d])
        position[i] = x
        velocity_predicted[i] = v_half + 0.5 * dt * a
        if ti.static(evolve_u):
            u_half = internal_energy[i] + 0.5 * dt * internal_energy_rate[i]
            internal_energy[i] = u_half
            internal_energy_predicted[i] = u_half + 0.5 * dt * internal_energy_rate[i]
        if ti.static(predict_h):  # h ~ rho^(-1/3): dh/dt = h div(v) / 3; only a first guess
            smoothing_length[i] *= ti.exp(velocity_divergence[i] * dt / 3.0)


@ti.kernel
def kick(
    evolve_u: ti.template(),
    velocity: Vectors,
    velocity_predicted: Vectors,
    acceleration_hydro: Vectors,
    acceleration_gravity: Vectors,
    acceleration_external: Vectors,
    internal_energy: Reals,
    internal_energy_predicted: Reals,
    internal_energy_rate: Reals,
    dt: float,
):
    for i in velocity:
        a = acceleration_hydro[i] + acceleration_gravity[i] + acceleration_external[i]
        velocity[i] += 0.5 * dt * a
        velocity_predicted[i] = velocity[i]
        if ti.static(evolve_u):
            internal_energy[i] += 0.5 * dt * internal_energy_rate[i]
            internal_energy_predicted[i] = internal_energy[i]


@ti.kernel
def external_forces(
    position: Vectors,
    velocity_predicted: Vectors,
    acceleration: Vectors,
    linear_force: float,
    damping: float,
):
    for i in position:
        acceleration[i] = -linear_force * position[i] - damping * velocity_predicted[i]


@ti.kernel
def max_timestep(
    hydro: ti.template(),
    smoothing_length: Reals,
    signal_speed: Reals,
    acceleration_hydro: Vectors,
    acceleration_gravity: Vectors,
    acceleration_external: Vectors,
    cfl: float,
    gamma: float,
    acceleration_factor: float,
    softening: float,
    result: Reals,
):
    """result[b] = min over block b of the particles (blocks.py) of the CFL step
    2 cfl H / v_sig and of acceleration_factor sqrt(length / |a|), length = min(h, softening)
    (h alone without gravity, softening alone without hydro)."""
    n = smoothing_length.shape[0]
    for block in range(block_count(n)):
        dt = ti.math.inf
        for i in range(block * BLOCK, block_end(block, n)):
            a = (acceleration_hydro[i] + acceleration_gravity[i] + acceleration_external[i]).norm()
            length = softening
            if ti.static(hydro):
                # A clamped h (at h_min or h_max) no longer follows the spacing; the
                # softening still bounds the scale on which gravity changes.
                length = smoothing_length[i] if softening <= 0.0 else ti.min(smoothing_length[i], softening)
                if signal_speed[i] > 0.0:
                    dt = ti.min(dt, 2.0 * cfl * gamma * smoothing_length[i] / signal_speed[i])
            if a > 0.0 and length > 0.0:
                dt = ti.min(dt, acceleration_factor * ti.sqrt(length / a))
        result[block] = dt
