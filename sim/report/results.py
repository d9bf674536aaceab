"""``report/results.json``: what the report's tables show, as records other programs read.

One record per problem, setting (the hydro scheme, for the convergence study) and
resolution: the metric's name and value, the particle count and the wall time in seconds,
with the section it comes from and what else its table shows.  A value that was not
measured (NaN) is null.
"""

from __future__ import annotations

import json
import math

from ..files import write_text
from ..problems.problem import Ladder
from .convergence import Point
from .tables import Row

SWEEPS = {
    "gravity": ("Plummer sphere", "RMS relative force error"),
    "sph": ("static n = 1 polytrope", "L1 density error (r < 0.8 R)"),
    "integration": ("Evrard collapse", "max |dE/E|"),
}
"""The problem and the metric of each error-against-time sweep's rows."""


def _number(value):
    """A JSON number: NaN and infinities become null, numpy scalars plain floats."""
    if isinstance(value, bool) or value is None or isinstance(value, str):
        return value
    if isinstance(value, int):
        return value
    value = float(value)
    return value if math.isfinite(value) else None


def _record(section, problem, scheme, metric, value, particles, seconds, extra) -> dict:
    return {
        "section": section,
        "problem": problem,
        "scheme": scheme,
        "metric": metric,
        "value": _number(value),
        "particles": None if particles is None else int(particles),
        "wall_time_s": _number(seconds),
        "extra": {key: _number(item) for key, item in extra.items()},
    }


def records(
    sweeps: dict[str, tuple[list[Row], int]],
    precision: list[Row],
    verification: list[Row],
    points: list[Point],
    ladders: dict[str, Ladder],
) -> list[dict]:
    """The records of the report's rows: sweeps maps a sweep's name (SWEEPS) to its rows and
    particle count; points are the convergence study's, whose metric (and second figure)
    each problem's ladder names."""
    out = []
    for section, (rows, particles) in sweeps.items():
        problem, metric = SWEEPS[section]
        out += [_record(section, problem, r.setting, metric, r.error, particles, r.seconds, r.extra) for r in rows]
    for r in precision:  # "f32: Sod L1 density": the precision, then the problem and its measure
        scheme, _, problem = r.setting.partition(": ")
        out.append(_record("precision", problem, scheme, problem, r.error, None, r.seconds, r.extra))
    for r in verification:
        extra = {key: item for key, item in r.extra.items() if key not in ("measure", "particles", "scheme")}
        particles, scheme = r.extra["particles"], r.extra.get("scheme", "")
        out.append(_record("verification", r.setting, scheme, r.extra["measure"], r.error, particles, r.seconds, extra))
    for p in points:
        ladder = ladders[p.problem]
        extra = {"max_abs_energy_error": p.energy}
        if ladder.secondary:
            extra[ladder.secondary[0]] = p.secondary
        out.append(_record("convergence", p.problem, p.scheme, ladder.measure, p.error, p.particles, p.seconds, extra))
    return out


def write(path, entries: list[dict]) -> None:
    """Write the records as one JSON document (atomically: no half-written file)."""
    write_text(path, json.dumps({"records": entries}, indent=1, allow_nan=False) + "\n")
