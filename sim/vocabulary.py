"""The words every scene is written in, and the registry of initial-condition types.

This is the bottom of sim/: it imports nothing of the simulator, so that every other module
(the problems and equations of state, the scene, the snapshot, the simulation) may import it.
It holds what a schema is made of (:class:`Key`, the markers ``REQUIRED`` and ``AUTO``, the
checks of a value), the one error a scene raises (:class:`SceneError`), how a value is shown
in that error's message (:func:`show_value`), and the registry that each problem (one
``initial_conditions.type``, sim/problems) is entered in.  sim/problems/__init__.py registers
them, in the order of the error messages and the keys table; sim/__init__.py imports that
package first, so the registry is full before any scene is read.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass
from types import MappingProxyType
from typing import Any

REQUIRED = object()
AUTO = "auto"


class SceneError(ValueError):
    """A scene that cannot be run; the message is one line naming the key and value."""


@dataclass(frozen=True)
class Key:
    kind: str  # bool | int | float | str | vectors | numbers | material | table | tables
    default: Any
    help: str
    check: Callable[[Any], str | None] | None = None
    choices: tuple[str, ...] = ()
    auto: bool = False  # accepts the string "auto"
    schema: dict | None = None  # the keys of a table (kind table) or of each table of an array (tables)


def positive(value):
    return None if value > 0 else "must be > 0"


def non_negative(value):
    return None if value >= 0 else "must be >= 0"


def power_of_two_or_zero(value):
    return None if value == 0 or (value >= 2 and value & (value - 1) == 0) else "must be 0 or a power of two >= 2"


def unit_interval_open(value):
    return None if 0 <= value < 1 else "must be in [0, 1)"


def at_least(limit):
    def check(value):
        return None if value >= limit else f"must be >= {limit}"

    return check


def show_value(value: Any) -> str:
    """A value as a message shows it: TOML's true/false, strings quoted, one line, at most 60 characters."""
    text = repr(value) if isinstance(value, str) else str(value).replace("True", "true").replace("False", "false")
    text = text.replace("\n", "\\n").replace("\r", "\\r")
    return text if len(text) <= 60 else text[:57] + "..."


# -- the registry of initial-condition types ------------------------------------------------
_PROBLEMS: dict[str, Any] = {}


def register_problem(problem):
    """Enter a problem (sim.problems.problem.Problem) under its name; the registry keeps the
    order of registration.  Registering another problem under a taken name is an error."""
    known = _PROBLEMS.get(problem.name)
    if known is not None and known is not problem:
        raise ValueError(f"initial_conditions.type {problem.name!r} is registered twice")
    _PROBLEMS[problem.name] = problem
    return problem


def problem_types() -> Mapping[str, Any]:
    """{initial_conditions.type: its problem}, read-only, in the order of registration."""
    return MappingProxyType(_PROBLEMS)
