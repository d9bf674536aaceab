"""Kick-drift-kick leapfrog, external forces and the time-step criterion."""

import taichi as ti

from .blocks import BLOCK, block_count, block_end
from .types import Ints, Reals, Vectors

Particles = ti.types.argpack(
    position=Vectors,
    velocity=Vectors,
    velocity_predicted=Vectors,
    acceleration_hydro=Vectors,
    acceleration_gravity=Vectors,
    acceleration_external=Vectors,
    internal_energy=Reals,
    internal_energy_predicted=Reals,
    internal_energy_rate=Reals,
    mass=Reals,
    smoothing_length=Reals,
    velocity_divergence=Reals,
    signal_speed=Reals,
    potential=Reals,
    density=Reals,
    density_rate=Reals,
    density_evolved=Reals,
)
"""The particle arrays the integrator and the summary read and write (density_evolved: an
evolved density at the half kick, between kick_drift and kick; any real array when the
density is not evolved)."""


@ti.func
def limited_change(u, change):
    """A change of u that takes at most half of it (SWIFT's planetary and minimal schemes
    do the same): a cold, compressed particle that expands keeps u > 0 instead of
    overshooting below zero in one step (kernels/host_steps.py, LIMITED_ENERGY_LOSS)."""
    return ti.max(change, -0.5 * u)  # LIMITED_ENERGY_LOSS


@ti.func
def evolved_density(rho, change):
    """rho + change, taking at most half of rho (as SWIFT's REMIX kick)."""
    return ti.max(rho + change, 0.5 * rho)


@ti.func
def density_floor_of(particles: ti.template(), i, density_floor):
    """Particle i's own term of its kernel sum, m W(0, h) (kernels/interface.py, Backend.kick)."""
    h = particles.smoothing_length[i]
    return density_floor * particles.mass[i] / (h * h * h)


@ti.func
def kick_density(particles: ti.template(), i, rho, duration, density_floor):
    """The evolved density rho kicked by density_rate over duration, kept above the floor
    (where it holds the density, the rate is zeroed, as SWIFT's REMIX does)."""
    kicked = evolved_density(rho, duration * particles.density_rate[i])
    floor = density_floor_of(particles, i, density_floor)
    if kicked < floor:
        kicked = floor
        particles.density_rate[i] = 0.0
    return kicked


@ti.kernel
def kick_drift(
    evolve_u: ti.template(),
    predict_h: ti.template(),
    evolve_rho: ti.template(),
    particles: Particles,
    periodic_box: ti.math.vec3,
    dt: float,
    density_floor: float,
):
    """v(t+dt/2) = v + a dt/2, x(t+dt) = x + v(t+dt/2) dt (wrapped into a periodic box),
    and the predictions at t+dt (v + a dt, u + du/dt dt, and with evolve_rho rho + d rho/dt
    dt, the half-kicked rho kept in density_evolved, each above its floor: kick_density)
    used by the force evaluation."""
    for i in particles.position:
        a = particles.acceleration_hydro[i] + particles.acceleration_gravity[i] + particles.acceleration_external[i]
        v_half = particles.velocity[i] + 0.5 * dt * a
        particles.velocity[i] = v_half
        x = particles.position[i] + dt * v_half
        for d in ti.static(range(3)):
            if periodic_box[d] > 0.0:
                x[d] -= periodic_box[d] * ti.floor(x[d] / periodic_box[d])
        particles.position[i] = x
        particles.velocity_predicted[i] = v_half + 0.5 * dt * a
        if ti.static(evolve_u):
            change = 0.5 * dt * particles.internal_energy_rate[i]
            u = particles.internal_energy[i]
            u_half = u + limited_change(u, change)
            particles.internal_energy[i] = u_half
            particles.internal_energy_predicted[i] = u_half + limited_change(u_half, change)
        rho_half = 0.0
        if ti.static(evolve_rho):  # kicked with the h of the kick, predicted above the floor of the predicted h
            rho_half = kick_density(particles, i, particles.density[i], 0.5 * dt, density_floor)
            particles.density_evolved[i] = rho_half
        if ti.static(predict_h):  # h ~ rho^(-1/3): dh/dt = h div(v) / 3; only a first guess
            particles.smoothing_length[i] *= ti.exp(particles.velocity_divergence[i] * dt / 3.0)
        if ti.static(evolve_rho):
            predicted = evolved_density(rho_half, 0.5 * dt * particles.density_rate[i])
            particles.density[i] = ti.max(predicted, density_floor_of(particles, i, density_floor))


@ti.kernel
def kick(
    evolve_u: ti.template(),
    evolve_rho: ti.template(),
    particles: Particles,
    dt: float,
    density_floor: float,
):
    """The closing half kick (with evolve_rho, of the evolved density kept by kick_drift)."""
    for i in particles.velocity:
        a = particles.acceleration_hydro[i] + particles.acceleration_gravity[i] + particles.acceleration_external[i]
        particles.velocity[i] += 0.5 * dt * a
        particles.velocity_predicted[i] = particles.velocity[i]
        if ti.static(evolve_u):
            u = particles.internal_energy[i]
            particles.internal_energy[i] = u + limited_change(u, 0.5 * dt * particles.internal_energy_rate[i])
            particles.internal_energy_predicted[i] = particles.internal_energy[i]
        if ti.static(evolve_rho):
            particles.density[i] = kick_density(particles, i, particles.density_evolved[i], 0.5 * dt, density_floor)


@ti.kernel
def kick_particles(
    evolve_u: ti.template(),
    closing: ti.template(),
    particles: Particles,
    kicked: Ints,
    duration: Reals,
):
    """Individual time steps' kicks (Backend.kick_particles)."""
    for i in particles.velocity:
        if kicked[i] != 0:
            a = particles.acceleration_hydro[i] + particles.acceleration_gravity[i] + particles.acceleration_external[i]
            particles.velocity[i] += duration[i] * a
            if ti.static(closing):
                particles.velocity_predicted[i] = particles.velocity[i]
            if ti.static(evolve_u):
                change = duration[i] * particles.internal_energy_rate[i]
                u = particles.internal_energy[i]
                if duration[i] > 0.0:  # a negative duration takes back part of a kick, as it was
                    change = limited_change(u, change)
                particles.internal_energy[i] = u + change
                if ti.static(closing):
                    particles.internal_energy_predicted[i] = particles.internal_energy[i]


@ti.kernel
def drift_particles(
    evolve_u: ti.template(),
    hydro: ti.template(),
    predict_h: ti.template(),
    particles: Particles,
    periodic_box: ti.math.vec3,
    dt: float,
    offset: Reals,
):
    """Individual time steps' drift and prediction of every particle (Backend.drift_particles)."""
    for i in particles.position:
        x = particles.position[i] + dt * particles.velocity[i]
        for d in ti.static(range(3)):
            if periodic_box[d] > 0.0:
                x[d] -= periodic_box[d] * ti.floor(x[d] / periodic_box[d])
        particles.position[i] = x
        a = particles.acceleration_hydro[i] + particles.acceleration_gravity[i] + particles.acceleration_external[i]
        particles.velocity_predicted[i] = particles.velocity[i] + offset[i] * a
        if ti.static(evolve_u):
            u = particles.internal_energy[i]
            particles.internal_energy_predicted[i] = u + limited_change(
                u, offset[i] * particles.internal_energy_rate[i]
            )
        if ti.static(hydro):
            divergence = particles.velocity_divergence[i]
            if ti.static(predict_h):
                particles.smoothing_length[i] *= ti.exp(divergence * dt / 3.0)
            particles.density[i] *= ti.exp(-divergence * dt)


@ti.kernel
def external_forces(
    position: Vectors,
    velocity_predicted: Vectors,
    acceleration: Vectors,
    potential: Reals,
    linear_force: float,
    damping: float,
    slab_gravity: float,
    slab_plane: float,
    period_y: float,
):
    """The external acceleration (kernels/params.py ExternalParams); with slab gravity also
    its potential per unit mass, written to potential (kernels/host_steps.py slab_field)."""
    for i in position:
        a = -linear_force * position[i] - damping * velocity_predicted[i]
        if slab_gravity != 0.0:
            offset = position[i][1] - slab_plane
            if period_y > 0.0:  # the nearest image of the plane
                offset -= period_y * ti.floor(offset / period_y + 0.5)
            a[1] -= slab_gravity * ti.math.sign(offset)
            potential[i] = slab_gravity * ti.abs(offset)
        acceleration[i] = a


@ti.kernel
def max_timestep(
    hydro: ti.template(),
    particles: Particles,
    cfl: float,
    gamma: float,
    acceleration_factor: float,
    softening: float,
    result: Reals,
):
    """result[b] = min over block b of the particles (blocks.py) of the CFL step
    2 cfl H / v_sig and of acceleration_factor sqrt(length / |a|), length = min(h, softening)
    (h alone without gravity, softening alone without hydro)."""
    n = particles.smoothing_length.shape[0]
    for block in range(block_count(n)):
        dt = ti.math.inf
        for i in range(block * BLOCK, block_end(block, n)):
            a = (
                particles.acceleration_hydro[i] + particles.acceleration_gravity[i] + particles.acceleration_external[i]
            ).norm()
            length = softening
            if ti.static(hydro):
                # A clamped h (at h_min or h_max) no longer follows the spacing; the
                # softening still bounds the scale on which gravity changes.
                length = (
                    particles.smoothing_length[i]
                    if softening <= 0.0
                    else ti.min(particles.smoothing_length[i], softening)
                )
                if particles.signal_speed[i] > 0.0:
                    dt = ti.min(dt, 2.0 * cfl * gamma * particles.smoothing_length[i] / particles.signal_speed[i])
            if a > 0.0 and length > 0.0:
                dt = ti.min(dt, acceleration_factor * ti.sqrt(length / a))
        result[block] = dt


EXPONENT_BITS = 0x7FF0000000000000  # all set: inf or nan (float64)


@ti.func
def is_finite(value):
    """By the bits of the value widened to float64: the compiler's fast-math flags let it
    assume that no operand is infinite, so a comparison with inf could be folded away."""
    return (ti.bit_cast(ti.cast(value, ti.f64), ti.u64) & ti.u64(EXPONENT_BITS)) != ti.u64(EXPONENT_BITS)


@ti.kernel
def summarise(
    particles: Particles,
    h_lo: ti.f64,
    h_hi: ti.f64,
    sums: ti.types.ndarray(dtype=ti.f64, ndim=2),
    counts: ti.types.ndarray(dtype=ti.i32, ndim=2),
):
    """Row b of sums and counts: the StateSummary terms (kernels/summary.py) of block b of
    the particles (blocks.py), summed in float64 in particle order."""
    n = particles.mass.shape[0]
    for block in range(block_count(n)):
        momentum = ti.Vector([0.0, 0.0, 0.0], dt=ti.f64)
        moments = ti.Matrix.zero(ti.f64, 3, 3)
        scalars = ti.Vector([0.0, 0.0, 0.0, 0.0], dt=ti.f64)  # m |v|^2, m u, m phi, m |x|^2
        failed = ti.Vector([0, 0, 0, 0], dt=ti.i32)  # in the order of SUMMARY_COUNTS
        for i in range(block * BLOCK, block_end(block, n)):
            x = ti.cast(particles.position[i], ti.f64)
            v = ti.cast(particles.velocity[i], ti.f64)
            m = ti.cast(particles.mass[i], ti.f64)
            u = ti.cast(particles.internal_energy[i], ti.f64)
            phi = ti.cast(particles.potential[i], ti.f64)
            rho = ti.cast(particles.density[i], ti.f64)
            h = ti.cast(particles.smoothing_length[i], ti.f64)
            momentum += m * v
            moments += x.outer_product(m * v)
            scalars += ti.Vector([m * v.dot(v), m * u, m * phi, m * x.dot(x)])
            finite = is_finite(u) and is_finite(phi)
            for d in ti.static(range(3)):
                finite = finite and is_finite(x[d]) and is_finite(v[d])
            failed += ti.Vector(
                [
                    ti.select(finite, 0, 1),
                    ti.select(is_finite(rho) and rho > 0.0, 0, 1),
                    ti.select(h >= h_lo and h <= h_hi, 0, 1),
                    ti.select(u < 0.0, 1, 0),
                ]
            )
        for k in ti.static(range(3)):
            sums[block, k] = momentum[k]
        for a in ti.static(range(3)):
            for b in ti.static(range(3)):
                sums[block, 3 + 3 * a + b] = moments[a, b]
        for k in ti.static(range(4)):
            sums[block, 12 + k] = scalars[k]
            counts[block, k] = failed[k]
