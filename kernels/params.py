"""The settings of the stages (HydroParams, GravityParams, ExternalParams): plain frozen
dataclasses, built from a scene by sim.params and passed to the stages of a backend
(kernels/interface.py) and to the switches (kernels/switches.py).
They are in a module of their own so that both may import them."""

from __future__ import annotations

from dataclasses import dataclass

from .smoothing_kernels import SmoothingKernel

SOFTENING_SUPPORT = 2.8  # spline support / Plummer-equivalent softening (GADGET-2)


@dataclass(frozen=True)
class HydroParams:
    """SPH settings.  Lengths in code units.  The fields are the scene's keys of the same
    name in its hydro section, whose schema (sim/scene.py) holds their defaults and limits;
    sim.params.hydro_params builds them from a scene section."""

    kernel: SmoothingKernel  # resolved from hydro.kernel and hydro.gaussian_cutoff
    eta: float  # target h = eta (m/rho)^(1/3)
    adaptive: bool  # False: h stays as given (seed mode)
    h_min: float
    h_max: float
    h_tolerance: float  # relative change of h at which the solve stops
    h_max_iterations: int
    viscosity_alpha: float
    viscosity_beta: float  # with viscosity_switch, a pair's beta is viscosity_beta alpha_ij / viscosity_alpha
    balsara: bool
    viscosity_switch: bool  # alpha per particle, raised ahead of shocks, decaying behind them
    viscosity_alpha_max: float  # the switched alpha's ceiling
    viscosity_alpha_min: float  # the switched alpha's floor
    viscosity_decay: float  # the switched alpha decays at viscosity_decay c / H
    conduction: bool  # artificial conduction of internal energy, with its own switch
    conduction_alpha_max: float
    conduction_alpha_min: float
    conduction_beta: float  # the conduction switch's growth rate, in H del^2 u / sqrt(u)
    cells_per_support: int  # neighbour-grid cells per support radius (1 or 2; hydro.grid_cells_per_support)
    interface_density: bool  # the density at a material interface from each particle's own material
    interface_iterations: int  # fixed-point iterations of the interface density
    scheme: str = "standard"  # "remix": evolved density, reproducing kernels (kernels/remix.py)


@dataclass(frozen=True)
class GravityParams:
    """Self-gravity settings (the scene's gravity section; defaults there).  softening is the
    Plummer-equivalent length epsilon; the spline-softened force is Newtonian beyond
    SOFTENING_SUPPORT epsilon (GADGET-2)."""

    constant: float  # G in code units
    theta: float  # opening angle: a node is used when s/(d - delta) < theta
    # delta: the centre of mass's offset from the cell centre; False: delta = 0, the paper's s/d < theta
    offset_guard: bool
    softening: float
    quadrupole: bool
    leaf_size: int  # nodes with at most this many particles are not split
    group_size: int  # particles that share one tree walk (the largest nodes with at most this many)
    subgroup_size: int  # particles that share one evaluation of the near field (see gravity.evaluate_lists)
    method: str  # tree | fmm | direct (Backend.gravity_methods: what a backend has)
    # > 0: the tree also opens a node whose estimated truncation error exceeds tolerance x the
    # least |a| of the walk group at the previous evaluation (Backend.adaptive_opening: who has it)
    tolerance: float = 0.0


@dataclass(frozen=True)
class ExternalParams:
    """Toy-star linear force a = -linear_force * x, damping a = -damping * v and slab gravity
    a_y = -slab_gravity sign(y - slab_plane), of potential slab_gravity |y - slab_plane| per
    unit mass about the nearest image of the plane on a periodic y axis (the scene's external
    section; defaults there).  With slab gravity the external stage writes that potential to
    the potential array, which holds self-gravity's otherwise (the two are not combined)."""

    linear_force: float  # lambda, 1/time^2
    damping: float  # nu, 1/time
    slab_gravity: float = 0.0  # g, length/time^2
    slab_plane: float = 0.0  # y of the plane, length
