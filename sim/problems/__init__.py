"""The kinds of initial conditions, one module each, and the registry that maps the name
given as ``initial_conditions.type`` to its problem.

A problem's module holds it whole: the keys of its ``initial_conditions`` section, its
builder and, for the verification problems, the exact or analytic answer and the
measurement against it that the report and the tests both call.  Importing this package
enters every problem in the registry of sim/vocabulary.py, in the order of PROBLEMS below
(sim/__init__.py imports it first); ``sim/scene.py`` takes the per-type schemas from that
registry and ``sim/initial_conditions.py`` dispatches the building through it, neither
importing this package, and the report's verification section runs each problem's report
piece.  A new problem is one new module, listed below.
"""

from __future__ import annotations

from ..vocabulary import REQUIRED, Key, register_problem
from . import (
    evrard,
    gresho,
    impact,
    interface,
    kelvin_helmholtz,
    kelvin_helmholtz_planetary,
    kepler,
    noh,
    particles,
    planets,
    plummer,
    polytrope,
    rayleigh_taylor,
    sedov,
    shock_tube,
    snapshot,
    square,
    toy_star,
)
from .problem import Problem

# in this order in the error messages and the keys table
PROBLEMS: dict[str, Problem] = {
    problem.name: problem
    for problem in (
        impact.PROBLEM,
        polytrope.PROBLEM,
        toy_star.PROBLEM,
        plummer.PROBLEM,
        shock_tube.PROBLEM,
        sedov.PROBLEM,
        noh.PROBLEM,
        square.PROBLEM,
        interface.PROBLEM,
        gresho.PROBLEM,
        kelvin_helmholtz.PROBLEM,
        kelvin_helmholtz_planetary.PROBLEM,
        rayleigh_taylor.PROBLEM,
        evrard.PROBLEM,
        particles.PROBLEM,
        snapshot.PROBLEM,
        planets.PROBLEM,
    )
}
for _problem in PROBLEMS.values():
    register_problem(_problem)
INITIAL_CONDITIONS = {name: problem.schema for name, problem in PROBLEMS.items()}  # the keys of each type
TYPE_KEY = Key("str", REQUIRED, "kind of initial conditions", choices=tuple(PROBLEMS))

# the report's verification problems, in the order of its table: each adds its rows and figures
VERIFICATIONS = (
    shock_tube.report,
    sedov.report,
    noh.report,
    square.report,
    interface.report,
    gresho.report,
    kelvin_helmholtz.report,
    kelvin_helmholtz_planetary.report,
    rayleigh_taylor.report,
    polytrope.report,
    toy_star.report,
    plummer.report,
    kepler.report,
    evrard.report,
)

# the convergence study's problems (sim/report/convergence.py), in the order of its table
CONVERGENCE = {
    "Sod": shock_tube.LADDER,
    "Sedov-Taylor": sedov.LADDER,
    "Noh": noh.LADDER,
    "square": square.LADDER,
    "interface": interface.LADDER,
    "Gresho": gresho.LADDER,
    "Kelvin-Helmholtz": kelvin_helmholtz.LADDER,
}

__all__ = ["CONVERGENCE", "INITIAL_CONDITIONS", "PROBLEMS", "TYPE_KEY", "VERIFICATIONS", "Problem"]
