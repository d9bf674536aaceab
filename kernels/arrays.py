"""The particle arrays every backend holds: their names, shapes and meaning, and the groups of them
that stages read, write and carry from step to step.

Particle arrays (name: shape, meaning):

    position (n,3), velocity (n,3)        x, v at the last synchronised time
    velocity_predicted (n,3)              v predicted to the force-evaluation time
    internal_energy, internal_energy_predicted (n,)   u per unit mass
    mass, smoothing_length (n,)           m, h
    id (n,) int                           permanent particle id
    material_id (n,) int                  material, in SWIFT/WoMa numbering (sim/eos/materials.py)
    body_id (n,) int                      the body a particle started in (0 target, 1 impactor, ...)
    density, pressure, sound_speed (n,)   rho, P, c (pressure and sound_speed are written
                                          by equation_of_state() after density())
    grad_h_term (n,)                      Omega = 1 + h/(3 rho) d rho/dh (1 where h is fixed)
    velocity_divergence, velocity_curl (n,)   div v and |curl v| (for the Balsara switch)
    acceleration_hydro, acceleration_gravity, acceleration_external (n,3)
    internal_energy_rate (n,)             du/dt
    density_rate (n,)                     d rho/dt of an evolved density (hydro.scheme = "remix"; zero otherwise)
    signal_speed (n,)                     max_j v_sig,ij
    potential (n,)                        gravitational potential per unit mass (self-gravity's, or the
                                          external slab gravity's: kernels/params.py ExternalParams)
    neighbour_count (n,) int              neighbours inside the support radius
    active (n,) int                       1 for the particles whose individual time step ends now
                                          (sim/timebins.py sets it after each sort); read only by
                                          the stages a backend runs for the active particles alone

The state of the switches (hydro.viscosity_switch, hydro.conduction; zero when off):

    alpha_viscosity (n,)                  the particle's viscosity alpha (Cullen & Dehnen 2010, as in SPHENIX)
    velocity_divergence_previous (n,)     div v at the previous force evaluation, for d(div v)/dt
    alpha_conduction (n,)                 the particle's conduction alpha (Price 2008, switched as in SPHENIX)
    internal_energy_laplacian (n,)        del^2 u from the previous force pass
    alpha_viscosity_neighbour_max (n,)    the largest alpha_viscosity over the neighbours in that pass
"""

VECTOR_ARRAYS = (
    "position",
    "velocity",
    "velocity_predicted",
    "acceleration_hydro",
    "acceleration_gravity",
    "acceleration_external",
)
SCALAR_ARRAYS = (
    "internal_energy",
    "internal_energy_predicted",
    "mass",
    "smoothing_length",
    "density",
    "pressure",
    "sound_speed",
    "grad_h_term",
    "velocity_divergence",
    "velocity_curl",
    "internal_energy_rate",
    "density_rate",
    "signal_speed",
    "potential",
    "alpha_viscosity",
    "velocity_divergence_previous",
    "alpha_conduction",
    "internal_energy_laplacian",
    "alpha_viscosity_neighbour_max",
)
INTEGER_ARRAYS = ("id", "material_id", "body_id", "neighbour_count", "active")
ALL_ARRAYS = VECTOR_ARRAYS + SCALAR_ARRAYS + INTEGER_ARRAYS

ACTIVE_STAGE_OUTPUTS = {
    "density": (
        "smoothing_length",
        "density",
        "grad_h_term",
        "velocity_divergence",
        "velocity_curl",
        "neighbour_count",
    ),
    "sph_forces": ("acceleration_hydro", "internal_energy_rate", "signal_speed"),
    "gravity": ("acceleration_gravity", "potential"),
    "external": ("acceleration_external", "potential"),  # the slab gravity's potential (none else writes it then)
}
"""What each stage writes per particle, which a particle that is not active keeps from its
last evaluation (its density and smoothing length as drifted since: sim/timebins.py)."""

SWITCH_ARRAYS = (
    "alpha_viscosity",
    "velocity_divergence_previous",
    "alpha_conduction",
    "internal_energy_laplacian",
    "alpha_viscosity_neighbour_max",
)
"""The state of the viscosity and conduction switches (update_switches), carried from one
force evaluation to the next."""

# The arrays that carry state from one step to the next, which sort() reorders: the
# particles' state, the switches' and the stage outputs (with individual time steps a
# particle that is not active keeps them across sub-steps, and so across sorts).  Pressure
# and sound speed are recomputed for every particle at every evaluation.
PERSISTENT_ARRAYS = (
    "position",
    "velocity",
    "velocity_predicted",
    "internal_energy",
    "internal_energy_predicted",
    "mass",
    "smoothing_length",
    "id",
    "material_id",
    "body_id",
    *SWITCH_ARRAYS,
    *dict.fromkeys(  # each once: a sort must reorder an array once
        name for outputs in ACTIVE_STAGE_OUTPUTS.values() for name in outputs if name != "smoothing_length"
    ),
)


KICK_ARRAYS = (
    "velocity",
    "velocity_predicted",
    "internal_energy",
    "internal_energy_predicted",
    "internal_energy_rate",
    "acceleration_hydro",
    "acceleration_gravity",
    "acceleration_external",
)
DRIFT_ARRAYS = KICK_ARRAYS + ("position", "smoothing_length", "density", "velocity_divergence")
"""What Backend.kick_particles and drift_particles read."""

TIMESTEP_ARRAYS = (
    "acceleration_hydro",
    "acceleration_gravity",
    "acceleration_external",
    "smoothing_length",
    "signal_speed",
)
"""What the time-step criterion reads (kernels.host_steps.particle_timesteps)."""
