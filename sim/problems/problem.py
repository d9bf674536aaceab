"""What each kind of initial conditions declares to the scene validation and the builder."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Protocol

from ..vocabulary import Key


@dataclass(frozen=True)
class Problem:
    """One ``initial_conditions.type``: the keys of its section, its builder and its rules.

    ``build(scene, ic, eos, G, rng)`` returns the particles (sim.initial_conditions.
    InitialConditions) from the validated scene, its ``initial_conditions`` section ``ic``,
    the equation of state, the gravitational constant in code units and the scene's random
    generator.  ``check(values)`` gets the validated sections of the whole scene and raises
    SceneError for a rule between this problem's keys and the rest.  ``key_tables`` are the
    schemas of nested tables, listed in the keys table as (path, note, schema)."""

    name: str
    schema: dict[str, Key]
    build: Callable[..., Any]
    check: Callable[[dict[str, dict[str, Any]]], None] | None = None
    periodic: bool = False  # in a periodic box, where gravity is not supported
    key_tables: tuple[tuple[str, str, dict[str, Key]], ...] = ()


@dataclass(frozen=True)
class Ladder:
    """A verification problem's resolutions for the convergence study (sim/report/
    convergence.py): its scene (under scenes/), the overrides of each resolution, coarsest
    first and a factor 2 in spacing apart, for the full and the quick report, the error
    measure of a finished run and what it measures."""

    scene: str
    levels: tuple[dict[str, Any], ...]
    quick_levels: tuple[dict[str, Any], ...]
    error: Callable[[Any], float]
    measure: str
    materials: int = 1  # more than one: the interface density is compared too
    secondary: tuple[str, Callable[[Any], float]] | None = None
    """A second figure of each finished run, shown beside the error: (what it measures, its function)."""


class ReportContext(Protocol):
    """What a verification problem's report piece (its ``report(run)``) is given: the report's
    size, its log, a way to read and to run a scene under scenes/ with the report's settings,
    and the rows and figures it adds to.  sim.report.verification.VerificationRun is the one
    the report makes; declared here, where the problems are, so that they do not import the
    report, which runs them."""

    quick: bool
    log: Callable[[str], None]

    def scene(self, scene: str, overrides: dict) -> Any:
        """scenes/<scene> read and validated with these overrides (sim.scene.Scene)."""

    def run(self, scene: str, overrides: dict, name: str, observe=None) -> tuple:
        """(simulation, wall seconds, max |dE/E|, the energy series) of a run to its end."""

    def row(
        self, setting: str, error: float, seconds: float, simulation, measure: str, particles=None, scheme=""
    ) -> None:
        """Add a row of the verification table."""

    def figure(self, name: str, draw, xlabel: str, ylabel: str, log_y: bool = False) -> None:
        """Draw plots/<name>.png with draw(ax)."""

    def density_figure(
        self, name: str, x, density, label: str, exact_x, exact, exact_label: str, xlabel: str, log_y=False
    ) -> None:
        """Draw plots/<name>.png: the particles' density and the exact one."""
