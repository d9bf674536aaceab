"""What the collision made: the bound remnants of a snapshot, the disk orbiting the largest
one and the ejecta, with their masses, compositions and spins (``planetsim analyse DIR``).

The core is plain functions of numpy arrays in code units (positions, velocities, masses,
densities, potentials, G); only :func:`analyse_snapshot_file` and the run functions at the
end touch files.

Definitions, and where they come from
-------------------------------------
*Bound remnant* (Marcus et al. 2009; Carter et al. 2018, whose procedure is the one in
Carter's BoundMass C code and its Python port ``planetboundmass`` by J. Dou): start from the
particle at the lowest gravitational potential, with its mass, position and velocity as the
remnant's; a particle is bound to the remnant when its kinetic energy relative to the
remnant's centre of mass is less than the potential energy of a point of the remnant's mass
at that centre, ``1/2 |v - v_c|^2 < G M / |x - x_c|``; the remnant's mass, centre and
velocity are recomputed from the bound particles and the test repeated (every particle is
tested again, so one can leave) until the set stops changing.  The second remnant is grown
the same way from the lowest potential among the particles not bound to the largest.  A
seed that binds fewer than ``min_particles`` particles is a fast particle passing through
a potential well, not a remnant; it is set aside and the next lowest potential tried, as
Carter's code does.  The point-mass test needs the remnant's internal velocities to be
small against the escape speed from a few particle spacings, true of fluid (SPH) bodies,
whose motion is ordered, and not of a collisionless cluster with a virial velocity
dispersion, where growth from one particle stalls.

*Remnant, disk and ejecta* (Canup 2004, following Canup & Asphaug 2001): the bound
material splits into the planet and what orbits it by the radius of the equivalent circular
orbit, ``r_eq = L_z^2 / (G M)``, with ``L_z`` the particle's specific angular momentum about
the remnant's centre along the spin axis of the bound material and ``M`` the remnant's mass:
a bound particle with ``r_eq < R`` (the remnant's radius) belongs to the remnant (it falls
back onto it, however far out it is now), one with ``r_eq > R`` orbits it (the disk).
Remnant and ``R`` are iterated, from the half-mass radius of the bound material, until the
remnant stops changing.

Canup's planet radius comes from the planet's mass and an assumed mean density.  planetsim's
bodies have no fixed density (gaseous polytropes, hot remnants), so ``R`` here is the radius
of a sphere of the remnant's mass at its mass-weighted mean SPH density,
``R = (3 M / (4 pi <rho>))^(1/3)`` with ``<rho> = sum m_i rho_i / M``.  It is exact for a
uniform body, 0.85 of the radius of an n = 1 polytrope and about 0.93 of an Earth-like
planet (a third of the mass in a core at 12 g/cm^3, the rest at 4.4): a centrally condensed
body is denser where most of its mass is.  And a hot, tenuous envelope, which holds little
mass but most of the volume, hardly moves it: at the end of the impact demo (3000
particles, t = 12) the outer 10% of the remnant's particles fill 94% of its SPH volume, and
the radius of that volume, ``(3 / (4 pi) sum m_i / rho_i)^(1/3)``, is 4.6, against 1.2 from
the mean density and a half-mass radius of 0.97.  ``planet_density``
(``--planet-density``) is Canup's choice instead: ``R`` from the mass and that density.
Where the snapshot has no positive densities (gravity-only runs), ``R`` is the radius about
the centre of mass that holds 95% of the remnant's mass.

The Roche radius is the fluid one, ``a_R = 2.456 R (rho_remnant / rho_satellite)^(1/3)``
with ``rho_remnant = 3 M / (4 pi R^3)``: 2.456 R for a satellite as dense as the remnant
(the default), Canup's 2.9 Earth radii for lunar against Earth's density
(``--satellite-density``).  The disk's mass above it is that of the particles with
``r_eq > a_R``.

*Ejecta* is what is bound to neither remnant.  The second remnant's orbiting material is
reported, and coloured, with it.  A bound satellite or binary companion of the largest
remnant is orbiting material, that is disk, by these definitions, as by Canup's.  The
procedures were taken from code (Carter's BoundMass and its port) and the papers as later
work describes them; the papers' own text was not at hand here.

*Spin*: the angular momentum ``L = sum m (x - x_c) x (v - v_c)`` of the remnant's particles
about its centre of mass, the moment of inertia ``I`` about the axis of ``L`` through it,
and the period ``2 pi I / |L|`` (a rigid body's; for a remnant still rotating
differentially, a mean).

*Potential*: the snapshot's Potentials when gravity was on; otherwise a direct sum over all
pairs in float32, softened by half the median smoothing length (``direct_potential``: 49 s
per 1e10 pairs on 2 quiet cores, so about 50 s at 1e5 particles; the command line refuses
above ``MAX_DIRECT_POTENTIAL`` = 2e5 particles, about 3.5 minutes).  It only chooses the
seeds.

The modules, from the bottom up: ``remnant`` (the potential, bound remnants, the remnant and
its disk, spin), ``origin`` (the body each particle came from), ``classify`` (a whole
snapshot: classes, masses by material and body, mixing fractions; :func:`analyse`),
``snapshots`` (units and files; :func:`analyse_snapshot_file`), ``report`` (the tables,
analysis.csv and analysis.png) and ``run`` (every snapshot of a run, with the recording).
Every name is re-exported here: ``from sim.analyse import ...`` needs no module name.
"""

from .classify import (
    CLASS_DESCRIPTIONS,
    CLASS_NAMES,
    DISK,
    EJECTA,
    LARGEST,
    SECOND,
    Analysis,
    analyse,
    classify,
    mass_by,
)
from .origin import body_of_origin, parse_body_ranges
from .remnant import (
    DISK_FALLBACK_FRACTION,
    ROCHE_FLUID,
    Remnant,
    bound_to_seed,
    centre_of_mass,
    direct_potential,
    equivalent_circular_orbit,
    find_remnant,
    mass_radius,
    mean_density_radius,
    sphere_radius,
    spin,
    split_orbiting,
)
from .report import PREFIX, csv_row, format_table, plot, time_table, write_csv
from .run import CLASS_RGB, OUTPUTS, RECORDING_PLOTS, analyse_run, series_values
from .snapshots import (
    M_EARTH_KG,
    MAX_DIRECT_POTENTIAL,
    SNAPSHOT_NAME,
    SnapshotUnits,
    analyse_snapshot_file,
    check_snapshot,
    read_units,
    select_snapshots,
    snapshot_files,
)

__all__ = [
    "CLASS_DESCRIPTIONS",
    "CLASS_NAMES",
    "CLASS_RGB",
    "DISK",
    "DISK_FALLBACK_FRACTION",
    "EJECTA",
    "LARGEST",
    "M_EARTH_KG",
    "MAX_DIRECT_POTENTIAL",
    "OUTPUTS",
    "PREFIX",
    "RECORDING_PLOTS",
    "ROCHE_FLUID",
    "SECOND",
    "SNAPSHOT_NAME",
    "Analysis",
    "Remnant",
    "SnapshotUnits",
    "analyse",
    "analyse_run",
    "analyse_snapshot_file",
    "body_of_origin",
    "bound_to_seed",
    "centre_of_mass",
    "check_snapshot",
    "classify",
    "csv_row",
    "direct_potential",
    "equivalent_circular_orbit",
    "find_remnant",
    "format_table",
    "mass_by",
    "mass_radius",
    "mean_density_radius",
    "parse_body_ranges",
    "plot",
    "read_units",
    "select_snapshots",
    "series_values",
    "snapshot_files",
    "sphere_radius",
    "spin",
    "split_orbiting",
    "time_table",
    "write_csv",
]
