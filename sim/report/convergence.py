"""Convergence of the verification problems: each problem's error at several resolutions
(its Ladder, a factor 2 in spacing apart), for each hydro scheme, against particle count and
against run time, with the fitted slope of log error against log N.  The rows join the
report's Pareto front, which then spans scheme x resolution."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from ..problems.problem import Ladder
from .runs import SCENES, run_scene
from .tables import Row

SCHEMES: dict[str, dict[str, Any]] = {
    "plain": {},
    "switch": {"hydro.viscosity_switch": True},
    "switch + conduction": {"hydro.viscosity_switch": True, "hydro.conduction": True},
    "remix": {"hydro.scheme": "remix"},
}
"""The hydro schemes compared: the scene keys each sets (the plain scheme: the defaults)."""

INTERFACE_SCHEME = (
    "switch + conduction + interface density",
    {**SCHEMES["switch + conduction"], "hydro.interface_density": True},
)
"""Added for the problems with more than one material."""


@dataclass(frozen=True)
class Point:
    problem: str
    scheme: str
    particles: int
    seconds: float
    error: float
    energy: float
    secondary: float = float("nan")  # the ladder's second figure, if it has one


def slope(points: list[Point]) -> float:
    """The least-squares slope of log error against log particle count."""
    if len(points) < 2:
        return float("nan")
    n = np.log([p.particles for p in points])
    e = np.log([max(p.error, 1e-300) for p in points])
    return float(np.polyfit(n, e, 1)[0])


def order(points: list[Point]) -> float:
    """The order of convergence in the spacing, d log e / d log dx, for points a factor 2
    in spacing apart (a ladder's levels): where the box shrinks with the spacing (Sod's
    tube keeps the same number of particles across), this, not the slope against N, is
    the rate."""
    if len(points) < 2:
        return float("nan")
    e = np.log([max(p.error, 1e-300) for p in points])
    return float(np.polyfit(-np.log(2.0) * np.arange(len(points)), e, 1)[0])


def convergence_study(ladders: dict[str, Ladder], quick: bool, backend: str, log) -> list[Point]:
    """Every problem's ladder under every scheme; each scheme's kernels compiled by a run of
    one step first, so that the wall times are those of the runs alone."""
    points = []
    for problem, ladder in ladders.items():
        schemes = dict(SCHEMES)
        if ladder.materials > 1:
            schemes[INTERFACE_SCHEME[0]] = INTERFACE_SCHEME[1]
        for scheme, keys in schemes.items():
            levels = ladder.quick_levels if quick else ladder.levels
            common = {"run.backend": backend, "run.precision": "f64", **keys}
            run_scene(SCENES / ladder.scene, {**common, **levels[0], "run.t_end": 1e-9})  # compiles the kernels
            for overrides in levels:
                settings = {**common, **overrides}
                simulation, seconds, energy, _ = run_scene(SCENES / ladder.scene, settings)
                secondary = ladder.secondary[1](simulation) if ladder.secondary else float("nan")
                point = Point(problem, scheme, simulation.n, seconds, ladder.error(simulation), energy, secondary)
                points.append(point)
                log(
                    f"convergence: {problem}, {scheme}, {point.particles} particles: error {point.error:.4g} "
                    f"in {seconds:.1f} s"
                )
    return points


def rows(points: list[Point]) -> list[Row]:
    """The points as report rows (one group per problem, for its Pareto front)."""
    return [
        Row(
            f"convergence {p.problem}",
            f"{p.scheme}, N = {p.particles}",
            p.error,
            p.seconds,
            {"energy": f"{p.energy:.1e}"},
        )
        for p in points
    ]


def slope_table(points: list[Point], ladders: dict[str, Ladder]) -> str:
    """Per problem and scheme: the error at each resolution and the fitted slope."""
    lines = [
        "| problem | measure | scheme | particles | error | wall [s] | max \\|dE/E\\| | slope d log e / d log N | order in dx | also |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for problem, ladder in ladders.items():
        for scheme in dict.fromkeys(p.scheme for p in points if p.problem == problem):
            mine = [p for p in points if p.problem == problem and p.scheme == scheme]
            also = (
                f"{ladder.secondary[0]}: {' / '.join(f'{p.secondary:.3g}' for p in mine)}" if ladder.secondary else ""
            )
            also, measure = also.replace("|", "\\|"), ladder.measure.replace("|", "\\|")  # a | ends a cell
            lines.append(
                f"| {problem} | {measure} | {scheme} | {' / '.join(str(p.particles) for p in mine)} | "
                f"{' / '.join(f'{p.error:.4g}' for p in mine)} | {' / '.join(f'{p.seconds:.1f}' for p in mine)} | "
                f"{max(p.energy for p in mine):.1e} | {slope(mine):.2f} | {order(mine):.2f} | {also} |"
            )
    return "\n".join(lines)


def convergence_figures(plt, points: list[Point], plots, ladders: dict[str, Ladder]) -> list[str]:
    """plots/convergence_<problem>.png: error against particles and against wall time, one
    line per scheme; the names of the figures drawn."""
    names = []
    for problem, ladder in ladders.items():
        fig, (by_n, by_time) = plt.subplots(1, 2, figsize=(10, 4))
        for scheme in dict.fromkeys(p.scheme for p in points if p.problem == problem):
            mine = [p for p in points if p.problem == problem and p.scheme == scheme]
            label = f"{scheme} (slope {slope(mine):.2f}, order {order(mine):.2f})"
            by_n.loglog([p.particles for p in mine], [p.error for p in mine], "o-", label=label)
            by_time.loglog([p.seconds for p in mine], [p.error for p in mine], "o-", label=scheme)
        by_n.set_xlabel("particles")
        by_time.set_xlabel("wall time [s]")
        for ax in (by_n, by_time):
            ax.set_ylabel(ladder.measure)
            ax.grid(True, which="both", alpha=0.3)
        by_n.legend(fontsize=7)
        fig.suptitle(f"{problem}: error against resolution and run time")
        fig.tight_layout()
        name = f"convergence_{problem}"
        fig.savefig(plots / f"{name}.png", dpi=110)
        plt.close(fig)
        names.append(name)
    return names
