"""Kick-drift-kick leapfrog, external forces and the time step in Warp."""

import functools

import warp as wp


@functools.cache
def particles_struct(real):
    """The struct of the particle arrays the integrator and the summary read and write, for
    one precision, with the side of each periodic axis (0 if open)."""
    vec = wp.types.vector(3, real)
    reals, vectors = wp.array(dtype=real), wp.array(dtype=vec)

    @wp.struct
    class Particles:
        position: vectors
        velocity: vectors
        velocity_predicted: vectors
        acceleration_hydro: vectors
        acceleration_gravity: vectors
        acceleration_external: vectors
        internal_energy: reals
        internal_energy_predicted: reals
        internal_energy_rate: reals
        mass: reals
        smoothing_length: reals
        velocity_divergence: reals
        signal_speed: reals
        potential: reals
        density: reals
        density_rate: reals
        density_evolved: reals  # REMIX's density at the half kick (any real array otherwise)
        periodic_box: vec

    return Particles


@functools.cache
def density_functions(real):
    """evolved_density(rho, change): rho + change, taking at most half of rho (as SWIFT's
    REMIX kick); density_floor_of(p, i, floor) and kick_density(p, i, rho, duration,
    floor): kernels/taichi/integrate.py's."""
    Particles = particles_struct(real)

    @wp.func
    def evolved_density(rho: real, change: real):
        return wp.max(rho + change, real(0.5) * rho)

    @wp.func
    def density_floor_of(p: Particles, i: int, density_floor: real):
        h = p.smoothing_length[i]
        return density_floor * p.mass[i] / (h * h * h)

    @wp.func
    def kick_density(p: Particles, i: int, rho: real, duration: real, density_floor: real):
        kicked = evolved_density(rho, duration * p.density_rate[i])
        floor = density_floor_of(p, i, density_floor)
        if kicked < floor:
            kicked = floor
            p.density_rate[i] = real(0.0)
        return kicked

    return evolved_density, density_floor_of, kick_density


@functools.cache
def kick_drift_kernel(real, evolve_u: bool, predict_h: bool, evolve_rho: bool = False):
    """With evolve_rho, the evolved density too: its half kick kept in density_evolved,
    its prediction in density."""
    Particles = particles_struct(real)
    evolved_density, density_floor_of, kick_density = density_functions(real)

    @wp.kernel(module="unique")
    def kick_drift(p: Particles, dt: real, density_floor: real):
        i = wp.tid()
        a = p.acceleration_hydro[i] + p.acceleration_gravity[i] + p.acceleration_external[i]
        v_half = p.velocity[i] + real(0.5) * dt * a
        p.velocity[i] = v_half
        x = p.position[i] + dt * v_half
        for d in range(3):
            if p.periodic_box[d] > real(0.0):
                x[d] = x[d] - p.periodic_box[d] * wp.floor(x[d] / p.periodic_box[d])
        p.position[i] = x
        p.velocity_predicted[i] = v_half + real(0.5) * dt * a
        if wp.static(evolve_u):
            change = real(0.5) * dt * p.internal_energy_rate[i]
            u = p.internal_energy[i]
            u_half = u + wp.max(change, real(-0.5) * u)  # at most half of u lost (kernels/host_steps.py)
            p.internal_energy[i] = u_half
            p.internal_energy_predicted[i] = u_half + wp.max(change, real(-0.5) * u_half)
        rho_half = real(0.0)
        if wp.static(evolve_rho):  # kicked with the h of the kick, predicted above the floor of the predicted h
            rho_half = kick_density(p, i, p.density[i], real(0.5) * dt, density_floor)
            p.density_evolved[i] = rho_half
        if wp.static(predict_h):
            p.smoothing_length[i] = p.smoothing_length[i] * wp.exp(p.velocity_divergence[i] * dt / real(3.0))
        if wp.static(evolve_rho):
            predicted = evolved_density(rho_half, real(0.5) * dt * p.density_rate[i])
            p.density[i] = wp.max(predicted, density_floor_of(p, i, density_floor))

    return kick_drift


@functools.cache
def kick_kernel(real, evolve_u: bool, evolve_rho: bool = False):
    Particles = particles_struct(real)
    _, _, kick_density = density_functions(real)

    @wp.kernel(module="unique")
    def kick(p: Particles, dt: real, density_floor: real):
        i = wp.tid()
        a = p.acceleration_hydro[i] + p.acceleration_gravity[i] + p.acceleration_external[i]
        p.velocity[i] = p.velocity[i] + real(0.5) * dt * a
        p.velocity_predicted[i] = p.velocity[i]
        if wp.static(evolve_u):
            u = p.internal_energy[i]
            p.internal_energy[i] = u + wp.max(real(0.5) * dt * p.internal_energy_rate[i], real(-0.5) * u)
            p.internal_energy_predicted[i] = p.internal_energy[i]
        if wp.static(evolve_rho):
            p.density[i] = kick_density(p, i, p.density_evolved[i], real(0.5) * dt, density_floor)

    return kick


@functools.cache
def external_kernel(real):
    vec = wp.types.vector(3, real)

    @wp.kernel(module="unique")
    def external_forces(
        position: wp.array(dtype=vec),
        velocity_predicted: wp.array(dtype=vec),
        acceleration: wp.array(dtype=vec),
        potential: wp.array(dtype=real),
        linear_force: real,
        damping: real,
        slab_gravity: real,
        slab_plane: real,
        period_y: real,
    ):
        i = wp.tid()
        a = -linear_force * position[i] - damping * velocity_predicted[i]
        if slab_gravity != real(0.0):
            offset = position[i][1] - slab_plane
            if period_y > real(0.0):  # the nearest image of the plane
                offset = offset - period_y * wp.floor(offset / period_y + real(0.5))
            pull = real(0.0)  # the field's sign, 0 on the plane (wp.sign(0) is 1)
            if offset > real(0.0):
                pull = slab_gravity
            elif offset < real(0.0):
                pull = -slab_gravity
            a = a - vec(real(0.0), pull, real(0.0))
            potential[i] = slab_gravity * wp.abs(offset)
        acceleration[i] = a

    return external_forces


@functools.cache
def timestep_kernel(real, hydro: bool):
    Particles = particles_struct(real)

    @wp.kernel(module="unique")
    def max_timestep(
        p: Particles, cfl: real, gamma: real, acceleration_factor: real, softening: real, result: wp.array(dtype=real)
    ):
        i = wp.tid()
        a = wp.length(p.acceleration_hydro[i] + p.acceleration_gravity[i] + p.acceleration_external[i])
        length = softening
        if wp.static(hydro):
            length = p.smoothing_length[i]
            if softening > real(0.0):
                length = wp.min(length, softening)
            if p.signal_speed[i] > real(0.0):
                wp.atomic_min(result, 0, real(2.0) * cfl * gamma * p.smoothing_length[i] / p.signal_speed[i])
        if a > real(0.0) and length > real(0.0):
            wp.atomic_min(result, 0, acceleration_factor * wp.sqrt(length / a))

    return max_timestep


SUMMARY_BLOCK = 4096  # particles summed in order by one thread: one row of the summary


@functools.cache
def summary_kernel(real):
    Particles = particles_struct(real)

    @wp.kernel(module="unique")
    def summarise(
        p: Particles,
        h_lo: wp.float64,
        h_hi: wp.float64,
        sums: wp.array2d(dtype=wp.float64),
        counts: wp.array2d(dtype=int),
    ):
        """Row b: the StateSummary terms (kernels/summary.py) of particles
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
        for i in range(block * SUMMARY_BLOCK, wp.min((block + 1) * SUMMARY_BLOCK, p.mass.shape[0])):
            x = wp.vec3d(wp.float64(p.position[i][0]), wp.float64(p.position[i][1]), wp.float64(p.position[i][2]))
            v = wp.vec3d(wp.float64(p.velocity[i][0]), wp.float64(p.velocity[i][1]), wp.float64(p.velocity[i][2]))
            m = wp.float64(p.mass[i])
            u = wp.float64(p.internal_energy[i])
            phi = wp.float64(p.potential[i])
            rho = wp.float64(p.density[i])
            h = wp.float64(p.smoothing_length[i])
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
