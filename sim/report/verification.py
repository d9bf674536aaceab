"""The verification problems: each problem's report piece (sim/problems) run in turn, its
rows in one table and its figures beside it."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ..problems import VERIFICATIONS
from ..scene import load_scene
from .plots import figure
from .runs import SCENES, run_scene
from .tables import Row


@dataclass
class VerificationRun:
    """What a problem's report piece is given: the report's size, a way to run a scene with
    the report's backend and precision, and the rows and figures it adds to (the protocol
    sim.problems.problem.ReportContext)."""

    quick: bool
    backend: str
    precision: str
    plots: Path  # the figures' folder
    plt: Any  # matplotlib.pyplot
    recordings: Path  # each named run's recording goes here
    log: Callable[[str], None]
    rows: list[Row] = field(default_factory=list)
    figures: list[str] = field(default_factory=list)  # names of the plots drawn, in order

    def scene(self, scene: str, overrides: dict):
        """scenes/<scene> read and validated with these overrides (sim.scene.Scene)."""
        return load_scene(SCENES / scene, overrides)

    def run(self, scene: str, overrides: dict, name: str, observe=None):
        """Run scenes/<scene> to its end with these overrides, recorded as <name>.rrd:
        (simulation, wall seconds, max |dE/E|, the energy series [(t, E_tot)]).
        observe(simulation) is called at the start and after every step."""
        common = {"run.backend": self.backend, "run.precision": self.precision}
        return run_scene(SCENES / scene, {**common, **overrides}, name, self.recordings, observe)

    def row(
        self, setting: str, error: float, seconds: float, simulation, measure: str, particles=None, scheme=""
    ) -> None:
        """Add a row of the verification table; particles: the run's count unless given;
        scheme: the hydro scheme the row compares (its name in results.json)."""
        extra = {"particles": simulation.n if particles is None else particles, "steps": simulation.step_count}
        self.rows.append(Row("verify", setting, error, seconds, {**extra, "measure": measure, "scheme": scheme}))

    def figure(self, name: str, draw, xlabel: str, ylabel: str, log_y: bool = False) -> None:
        """Draw plots/<name>.png with draw(ax)."""
        figure(self.plt, self.plots / f"{name}.png", draw, xlabel, ylabel, log_y)
        self.figures.append(name)

    def density_figure(
        self, name: str, x, density, label: str, exact_x, exact, exact_label: str, xlabel: str, log_y=False
    ):
        """Draw plots/<name>.png: the particles' density at x (dots) and the exact density at
        exact_x (a black line)."""
        self.figure(
            name,
            lambda ax: (
                ax.plot(x, density, ".", ms=1, label=label),
                ax.plot(exact_x, exact, "k-", label=exact_label),
            ),
            xlabel,
            "density [mass/length^3]",
            log_y,
        )


def verification_problems(run: VerificationRun) -> VerificationRun:
    """Every verification problem's rows and figures, in the registry's order."""
    for report in VERIFICATIONS:
        report(run)
    return run


def verification_table(rows: list[Row]) -> str:
    """The verification rows as a markdown table (a '|' in a measure escaped)."""
    lines = ["| problem | error | measure | particles | steps | wall time [s] |", "|---|---|---|---|---|---|"]
    for r in rows:
        measure = r.extra["measure"].replace("|", "\\|")
        lines.append(
            f"| {r.setting} | {r.error:.3e} | {measure} | {r.extra['particles']} | {r.extra['steps']} | {r.seconds:.1f} |"
        )
    return "\n".join(lines)
