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


SUMMARY_BLOCK = 4096  # particles summed in order by one thread: one row of the summary


@functools.cache
def summary_kernel(real):
    vec = wp.types.vector(3, real)

    @wp.kernel(module="unique")
    def summarise(
        position: wp.array(dtype=vec), velocity: wp.array(dtype=vec), mass: wp.array(dtype=real),
        internal_energy: wp.array(dtype=real), potential: wp.array(dtype=real), density: wp.array(dtype=real),
        smoothing_length: wp.array(dtype=real), h_lo: wp.float64, h_hi: wp.float64, sums: wp.array2d(dtype=wp.float64),
        counts: wp.array2d(dtype=int),
    ):  # fmt: skip
        """Row b: the StateSummary terms (kernels/interface.py) of particles
        [b SUMMARY_BLOCK, (b + 1) SUMMARY_BLOCK), summed in float64 in particle order."""
        block = wp.tid()
        momentum = wp.vec3d()
        moments = wp.mat33d()
        kinetic = wp.float64(0.0)
        internal = wp.float64(0.0)
        potential_sum = wp.float64(0.0)
        radius2 = wp.float64(0.0)
        non_finite = int(0)
        bad_density = int(0)
        h_outside = int(0)
        negative_u = int(0)
        for i in range(block * SUMMARY_BLOCK, wp.min((block + 1) * SUMMARY_BLOCK, mass.shape[0])):
            x = wp.vec3d(wp.float64(position[i][0]), wp.float64(position[i][1]), wp.float64(position[i][2]))
            v = wp.vec3d(wp.float64(velocity[i][0]), wp.float64(velocity[i][1]), wp.float64(velocity[i][2]))
            m = wp.float64(mass[i])
            u = wp.float64(internal_energy[i])
            phi = wp.float64(potential[i])
            rho = wp.float64(density[i])
            h = wp.float64(smoothing_length[i])
            momentum = momentum + m * v
            moments = moments + wp.outer(x, m * v)
            kinetic = kinetic + m * wp.dot(v, v)
            internal = internal + m * u
            potential_sum = potential_sum + m * phi
            radius2 = radius2 + m * wp.dot(x, x)
            if not (wp.isfinite(x) and wp.isfinite(v) and wp.isfinite(u) and wp.isfinite(phi)):
                non_finite = non_finite + 1
            if not (wp.isfinite(rho) and rho > wp.float64(0.0)):
                bad_density = bad_density + 1
            if not (h >= h_lo and h <= h_hi):
                h_outside = h_outside + 1
            if u < wp.float64(0.0):
                negative_u = negative_u + 1
        for k in range(3):
            sums[block, k] = momentum[k]
            for j in range(3):
                sums[block, 3 + 3 * k + j] = moments[k, j]
        sums[block, 12] = kinetic
        sums[block, 13] = internal
        sums[block, 14] = potential_sum
        sums[block, 15] = radius2
        counts[block, 0] = non_finite
        counts[block, 1] = bad_density
        counts[block, 2] = h_outside
        counts[block, 3] = negative_u

    return summarise
