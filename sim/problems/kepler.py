"""The Kepler orbit (scenes/verify/kepler.toml): two bodies of the ``particles`` type, mass
ratio 1000, eccentricity 0.5, under direct-sum gravity; the test is energy conservation
over ten orbits.  No initial-conditions type of its own."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from .problem import ReportContext


def report(run: ReportContext) -> None:
    """The largest energy error within ten orbits, and its course."""
    simulation, seconds, energy, series = run.run("verify/kepler.toml", {}, "kepler")
    run.row("Kepler orbit, 10 orbits", energy, seconds, simulation, "max |dE/E| within the orbits", particles=2)
    t, e = np.array(series).T
    run.figure(
        "kepler",
        lambda ax: ax.plot(t, np.abs(e / e[0] - 1.0) + 1e-17, label="|E/E0 - 1|"),
        "time [time]",
        "relative energy error",
        log_y=True,
    )
