"""Kick-drift-kick leapfrog, external forces and the time step in Warp."""

import functools

import warp as wp


@functools.cache
def kick_drift_kernel(real, evolve_u: bool, predict_h: bool):
    vec = wp.types.vector(3, real)

    @wp.kernel(module="unique")
    def kick_drift(
        position: wp.array(dtype=vec), velocity: wp.array(dtype=vec), velocity_predicted: wp.array(dtype=vec),
        acceleration_hydro: wp.array(dtype=vec), acceleration_gravity: wp.array(dtype=vec),
        acceleration_external: wp.array(dtype=vec), internal_energy: wp.array(dtype=real),
        internal_energy_predicted: wp.array(dtype=real), internal_energy_rate: wp.array(dtype=real),
        smoothing_length: wp.array(dtype=real), velocity_divergence: wp.array(dtype=real), periodic_box: vec, dt: real,
    ):  # fmt: skip
        i = wp.tid()
        a = acceleration_hydro[i] + acceleration_gravity[i] + acceleration_external[i]
        v_half = velocity[i] + real(0.5) * dt * a
        velocity[i] = v_half
        x = position[i] + dt * v_half
        for d in range(3):
            if periodic_box[d] > real(0.0):
                x[d] = x[d] - periodic_box[d] * wp.floor(x[d] / periodic_box[d])
        position[i] = x
        velocity_predicted[i] = v_half + real(0.5) * dt * a
        if wp.static(evolve_u):
            u_half = internal_energy[i] + real(0.5) * dt * internal_energy_rate[i]
            internal_energy[i] = u_half
            internal_energy_predicted[i] = u_half + real(0.5) * dt * internal_energy_rate[i]
        if wp.static(predict_h):
            smoothing_length[i] = smoothing_length[i] * wp.exp(velocity_divergence[i] * dt / real(3.0))

    return kick_drift


@functools.cache
def kick_kernel(real, evolve_u: bool):
    vec = wp.types.vector(3, real)

    @wp.kernel(module="unique")
    def kick(
        velocity: wp.array(dtype=vec), velocity_predicted: wp.array(dtype=vec), acceleration_hydro: wp.array(dtype=vec),
        acceleration_gravity: wp.array(dtype=vec), acceleration_external: wp.array(dtype=vec),
        internal_energy: wp.array(dtype=real), internal_energy_predicted: wp.array(dtype=real),
        internal_energy_rate: wp.array(dtype=real), dt: real,
    ):  # fmt: skip
        i = wp.tid()
        a = acceleration_hydro[i] + acceleration_gravity[i] + acceleration_external[i]
        velocity[i] = velocity[i] + real(0.5) * dt * a
        velocity_predicted[i] = velocity[i]
        if wp.static(evolve_u):
            internal_energy[i] = internal_energy[i] + real(0.5) * dt * internal_energy_rate[i]
            internal_energy_predicted[i] = internal_energy[i]

    return kick


@functools.cache
def external_kernel(real):
    vec = wp.types.vector(3, real)

    @wp.kernel(module="unique")
    def external_forces(
        position: wp.array(dtype=vec),
        velocity_predicted: wp.array(dtype=vec),
        acceleration: wp.array(dtype=vec),
        linear_force: real,
        damping: real,
    ):
        i = wp.tid()
        acceleration[i] = -linear_force * position[i] - damping * velocity_predicted[i]

    return external_forces


@functools.cache
def timestep_kernel(real, hydro: bool):
    vec = wp.types.vector(3, real)

    @wp.kernel(module="unique")
    def max_timestep(
        smoothing_length: wp.array(dtype=real), signal_speed: wp.array(dtype=real), acceleration_hydro: wp.array(dtype=vec),
        acceleration_gravity: wp.array(dtype=vec), acceleration_external: wp.array(dtype=vec), cfl: real, gamma: real,
        acceleration_factor: real, softening: real, result: wp.array(dtype=real),
    ):  # fmt: skip
        i = wp.tid()
        a = wp.length(acceleration_hydro[i] + acceleration_gravity[i] + acceleration_external[i])
        length = softening
        if wp.static(hydro):
            length = smoothing_length[i]
            if softening > real(0.0):
                length = wp.min(length, softening)
            if signal_speed[i] > real(0.0):
                wp.atomic_min(result, 0, real(2.0) * cfl * gamma * smoothing_length[i] / signal_speed[i])
        if a > real(0.0) and length > real(0.0):
            wp.atomic_min(result, 0, acceleration_factor * wp.sqrt(length / a))

    return max_timestep
