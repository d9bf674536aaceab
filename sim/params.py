"""The backends' settings (kernels.interface HydroParams, GravityParams, ExternalParams)
from the scene: the schema (sim.scene.GENERAL) is the one home of their defaults and limits.

Each field takes the value of the scene key of its name in its section (FIELD_KEYS names
those that differ); HydroParams.kernel is the SmoothingKernel that hydro.kernel and
hydro.gaussian_cutoff name.  Without a section the schema's defaults are used, so

    hydro_params(kernel="cubic_spline", h_max=5.0)

is the default SPH settings with two keys changed, checked as a scene file's would be.
"""

from __future__ import annotations

import math
from dataclasses import asdict, fields
from types import SimpleNamespace
from typing import Any

from kernels.params import ExternalParams, GravityParams, HydroParams
from kernels.smoothing_kernels import get_kernel

from .scene import GENERAL, _validate_section
from .vocabulary import AUTO

FIELD_KEYS = {"cells_per_support": "grid_cells_per_support"}
"""The scene key of each field named otherwise."""

AUTO_WITHOUT_INITIAL_CONDITIONS = {
    "hydro.h_max": math.inf,  # no upper limit of h
    "gravity.softening": 0.0,  # no softening
    "gravity.constant": 1.0,  # G in the default units (units.time_s = "auto" makes G = 1)
}
"""What an "auto" key left in a section means here: "auto" depends on the initial
conditions, which sim.Simulation resolves and passes as a change; a caller without them
(a test, a benchmark) gets these."""


AUTO_THETA = {"tree": 0.7, "fmm": 0.5, "direct": 0.7}
"""gravity.theta = "auto" for each gravity.method (the direct sum has none)."""


def resolved_theta(theta, method: str) -> float:
    """gravity.theta as the backends take it: "auto" made the value for the method."""
    return AUTO_THETA[method] if theta == AUTO else theta


def hydro_params(section: SimpleNamespace | dict[str, Any] | None = None, /, **changes: Any) -> HydroParams:
    """HydroParams of a hydro section (scene.hydro; None: the defaults) with changes."""
    return _params(HydroParams, "hydro", section, changes)


def gravity_params(section: SimpleNamespace | dict[str, Any] | None = None, /, **changes: Any) -> GravityParams:
    """GravityParams of a gravity section (scene.gravity; None: the defaults) with changes."""
    return _params(GravityParams, "gravity", section, changes)


def external_params(section: SimpleNamespace | dict[str, Any] | None = None, /, **changes: Any) -> ExternalParams:
    """ExternalParams of an external section (scene.external; None: the defaults) with changes."""
    return _params(ExternalParams, "external", section, changes)


def _params(cls, name: str, section, changes: dict[str, Any]):
    """cls from the section's values with changes (scene keys), validated by the schema."""
    given = {} if section is None else dict(section if isinstance(section, dict) else vars(section))
    values = _validate_section(name, GENERAL[name], {**given, **changes})
    if cls is GravityParams:
        values["theta"] = resolved_theta(values["theta"], values["method"])
    out = {}
    for field in fields(cls):
        key = FIELD_KEYS.get(field.name, field.name)
        value = values[key]
        if value == AUTO:
            path = f"{name}.{key}"
            if path not in AUTO_WITHOUT_INITIAL_CONDITIONS:
                raise ValueError(f'{path} = "auto": depends on the initial conditions; give its value')
            value = AUTO_WITHOUT_INITIAL_CONDITIONS[path]
        out[field.name] = value
    if cls is HydroParams:
        out["kernel"] = get_kernel(values["kernel"], values["gaussian_cutoff"])
    return cls(**out)


def hydro_record(hydro: HydroParams, gaussian_cutoff: float) -> dict[str, Any]:
    """hydro as a checkpoint stores it (JSON): its fields, the kernel by its scene keys."""
    return {**asdict(hydro), "kernel": hydro.kernel.name, "gaussian_cutoff": gaussian_cutoff}


SECTIONS = {HydroParams: "hydro", GravityParams: "gravity", ExternalParams: "external"}


def from_record(cls, record: dict[str, Any], section: dict[str, Any]):
    """The cls of a checkpoint's record of it (its fields; HydroParams' kernel by its scene
    keys, as hydro_record writes it).  A field that the record lacks (a checkpoint older
    than the field) takes its value in section, the checkpoint's scene section."""
    record = dict(record)
    if cls is HydroParams:
        record["kernel"] = get_kernel(record.pop("kernel"), record.pop("gaussian_cutoff"))
    missing = [field.name for field in fields(cls) if field.name not in record]
    if missing:
        in_scene = _params(cls, SECTIONS[cls], section, {})
        record.update({name: getattr(in_scene, name) for name in missing})
    return cls(**record)
