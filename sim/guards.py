"""Checks after every step: a state that is not finite or not physical is caught before it
is written anywhere.  The backend counts the failing particles on its device
(``Backend.summarise``); only when a count is not zero are the arrays read back, to name the
check and the particles.  The step is then rolled back and retried with a smaller time step;
a failure that persists stops the run with one line naming the step, the check, and the
first particles that failed it."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from kernels.summary import StateSummary, finite_range

GUARDED_ARRAYS = ("id", "position", "velocity", "internal_energy", "density", "smoothing_length", "potential")
SHOWN = 3  # particles named in a failure message
H_SLACK = 1e-6  # relative: an h solved to h_min or h_max in working precision is inside


class SimulationError(RuntimeError):
    """A run that cannot go on (non-finite state, collapsed time step)."""


def smoothing_length_range(hydro) -> tuple[float, float]:
    """The accepted smoothing lengths [lo, hi] (any finite h without hydro)."""
    if hydro is None:
        return finite_range(-np.inf, np.inf)
    return finite_range(hydro.h_min * (1 - H_SLACK), hydro.h_max * (1 + H_SLACK))


def failing_particles(summary: StateSummary, *, hydro, evolves_internal_energy: bool) -> int:
    """How many particles the backend's summary counts against the checks of check_state
    (0: the state passes, and no array has to be read)."""
    counts = summary.counts
    total = counts["non_finite"]
    if hydro is not None:
        total += counts["bad_density"] + counts["smoothing_length_outside"]
        if evolves_internal_energy:
            total += counts["negative_internal_energy"]
    return total


@dataclass(frozen=True)
class Failure:
    check: str
    count: int
    ids: list[int]
    positions: list[list[float]]
    values: list

    def message(self, step: int) -> str:
        if not self.ids:  # a failure of the step itself, not of particles
            return f"step {step}: {self.check}"
        shown = "; ".join(
            f"id {i} at {[float(f'{c:.6g}') for c in x]} ({v})"
            for i, x, v in zip(self.ids, self.positions, self.values)
        )
        return f"step {step}: {self.check} for {self.count} particles: {shown}"


def _failure(check: str, bad: np.ndarray, arrays, values) -> Failure | None:
    if bad.ndim == 2:
        bad = bad.any(axis=1)
    if not bad.any():
        return None
    first = np.flatnonzero(bad)[:SHOWN]
    return Failure(
        check,
        int(bad.sum()),
        [int(arrays["id"][k]) for k in first],
        [arrays["position"][k].tolist() for k in first],
        [values[k].tolist() if hasattr(values[k], "tolist") else values[k] for k in first],
    )


def check_state(arrays: dict[str, np.ndarray], *, hydro, evolves_internal_energy: bool) -> Failure | None:
    """The first failed check of a state, or None.  hydro: the HydroParams, or None."""
    for name in ("position", "velocity", "internal_energy", "potential"):
        failure = _failure(f"non-finite {name.replace('_', ' ')}", ~np.isfinite(arrays[name]), arrays, arrays[name])
        if failure:
            return failure
    if hydro is not None:
        rho, h = arrays["density"], arrays["smoothing_length"]
        h_lo, h_hi = smoothing_length_range(hydro)
        h64 = h.astype(np.float64)  # compared in float64, as by the backends' summaries
        checks = [
            ("non-finite or non-positive density", ~(np.isfinite(rho) & (rho > 0)), rho),
            ("smoothing length outside [h_min, h_max]", ~((h64 >= h_lo) & (h64 <= h_hi)), h),
        ]
        if evolves_internal_energy:
            checks.append(("negative internal energy", arrays["internal_energy"] < 0, arrays["internal_energy"]))
        for check, bad, values in checks:
            failure = _failure(check, bad, arrays, values)
            if failure:
                return failure
    return None
