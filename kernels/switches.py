"""The viscosity and conduction switches: each particle's alpha_viscosity and
alpha_conduction, advanced once per force evaluation, between the equation of state and
the force pass (SPHENIX, Borrow et al. 2022, as SWIFT's hydro_prepare_force does it).

Viscosity (Cullen & Dehnen 2010): ahead of a shock the flow converges ever faster, so
    S = H^2 max(0, -d(div v)/dt)  where div v < 0,  alpha_loc = alpha_max S / (c^2 + S)
(alpha_max: hydro.viscosity_alpha_max);
alpha jumps to alpha_loc when that is larger, and otherwise decays towards it on the time
H / (viscosity_decay c), integrated implicitly so that any step length is stable; it is kept
at or above viscosity_alpha_min.  d(div v)/dt is the change of div v since the previous
force evaluation over the time between them (dt; zero at the first).

Conduction (Price 2008) acts between particles of one material only, as in REMIX: across an
interface two materials at one pressure differ in u, and conducting heat between them would
break their pressure equilibrium.  alpha_conduction grows at conduction_beta H del^2 u / sqrt(u) and
decays towards conduction_alpha_min at the rate v_sig / H, inside [conduction_alpha_min,
conduction_alpha_max].  With the viscosity switch it is also capped at conduction_alpha_max
(1 - max_j alpha_viscosity_j / viscosity_alpha_max), so that conduction stays off in shocks,
where viscosity already heats (SPHENIX).  del^2 u, v_sig and the neighbours' largest alpha
come from the previous force pass, which computes them with the pair terms, so the switch
needs no neighbour pass of its own (SWIFT takes them from the gradient loop of the same step;
here they lag by one step).

The update is elementwise.  It is defined here, on the host in float64, which the reference
and Warp backends use as it is (Backend.update_switches); Taichi runs the same formulas in a
kernel of its own (kernels/taichi/forces.py), which the tests hold to this definition.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from .params import HydroParams

INPUT_ARRAYS = (
    "smoothing_length",
    "sound_speed",
    "signal_speed",
    "velocity_divergence",
    "internal_energy_predicted",
)


def initial_switches(hydro: HydroParams, n: int) -> dict[str, np.ndarray]:
    """The switch arrays at the start of a run: viscosity at the plain scheme's alpha (inside
    the switch's range), as SWIFT starts it, so that a shock in the initial conditions is
    caught before the switch has a d(div v)/dt to see; conduction at its floor."""
    zeros = np.zeros(n)
    alpha = min(max(hydro.viscosity_alpha, hydro.viscosity_alpha_min), hydro.viscosity_alpha_max)
    return {
        "alpha_viscosity": np.full(n, alpha if hydro.viscosity_switch else 0.0),
        "velocity_divergence_previous": zeros,
        "alpha_conduction": np.full(n, hydro.conduction_alpha_min if hydro.conduction else 0.0),
        "internal_energy_laplacian": zeros,
        "alpha_viscosity_neighbour_max": zeros,
    }


def advance_switches(arrays: dict[str, np.ndarray], hydro: HydroParams, dt: float) -> dict[str, np.ndarray]:
    """The switch arrays after a force evaluation a time dt after the previous one, from the
    backend's arrays (INPUT_ARRAYS and the switch arrays)."""
    a = {name: np.asarray(value, dtype=np.float64) for name, value in arrays.items()}
    support = hydro.kernel.gamma * a["smoothing_length"]
    out = {}
    with np.errstate(divide="ignore", invalid="ignore"):
        if hydro.viscosity_switch:
            div = a["velocity_divergence"]
            div_dt = (div - a["velocity_divergence_previous"]) / dt if dt > 0 else np.zeros_like(div)
            source = np.where(div < 0.0, support**2 * np.maximum(0.0, -div_dt), 0.0)
            sound2 = a["sound_speed"] ** 2
            alpha_loc = np.where(source > 0.0, hydro.viscosity_alpha_max * source / (sound2 + source), 0.0)
            ratio = dt * hydro.viscosity_decay * a["sound_speed"] / support
            alpha = a["alpha_viscosity"]
            decayed = (alpha + alpha_loc * ratio) / (1.0 + ratio)
            alpha = np.where(alpha_loc > alpha, alpha_loc, decayed)
            out["alpha_viscosity"] = np.maximum(alpha, hydro.viscosity_alpha_min)
            out["velocity_divergence_previous"] = div
        if hydro.conduction:
            u = a["internal_energy_predicted"]
            growth = np.where(
                u > 0.0, hydro.conduction_beta * support * a["internal_energy_laplacian"] / np.sqrt(u), 0.0
            )
            decay = (a["alpha_conduction"] - hydro.conduction_alpha_min) * a["signal_speed"] / support
            alpha = a["alpha_conduction"] + (growth - decay) * dt
            alpha = np.clip(alpha, hydro.conduction_alpha_min, hydro.conduction_alpha_max)
            if hydro.viscosity_switch:
                viscous = 1.0 - a["alpha_viscosity_neighbour_max"] / hydro.viscosity_alpha_max
                alpha = np.minimum(alpha, hydro.conduction_alpha_max * np.maximum(viscous, 0.0))
            out["alpha_conduction"] = alpha
    return out
