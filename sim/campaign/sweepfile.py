"""Sweep files (TOML): a base scene, the keys every run shares, the axes or points, and
how long each run goes.  Validated whole before anything runs: every point's scene is
checked as ``planetsim run`` would check it, and a bad key or value is one line
(SceneError) naming the file, the point and the key.

::

    [sweep]
    scene = "../rocky_impact.toml"      # the base scene, relative to this file
    name = "head_on"
    combine = "product"                 # the axes' product, or "zip": their k-th values together

    [set]                               # every run (a scene file's keys)
    initial_conditions.impact_angle_deg = 0.0

    [axes]                              # a list, or a range {from, to, count} or {from, to, step}
    initial_conditions.speed = { from = 1.0, to = 3.0, count = 5 }

    [stop]                              # t_end, or "until the largest remnant settles"
    t_end = 21.0

Instead of ``[axes]``, ``[[points]]`` tables give the points one by one.  Keys are written
as in a scene file (dotted, or as nested tables) or quoted whole (``"hydro.eta" = [...]``).
A key given on the command line (``--set KEY=VALUE``) applies to every run and wins over the
file's, except over a swept key, which it may not name.
"""

from __future__ import annotations

import hashlib
import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ..scene import _validate_section, apply_overrides, parse_override, read_toml, validate
from ..vocabulary import Key, SceneError, show_value

SETTINGS = {
    "scene": Key("str", "", "the base scene file, relative to the sweep file"),
    "name": Key("str", "", "name of the campaign (default: the sweep file's name)"),
    "description": Key("str", "", "free text"),
    "combine": Key(
        "str",
        "product",
        "how the axes combine: product (every combination) or zip (k-th with k-th)",
        choices=("product", "zip"),
    ),
    "threads": Key(
        "int",
        1,
        "kernel threads per run (run.threads); the cluster runs cores / (threads x ranks) runs at once",
        lambda v: None if v >= 1 else "must be >= 1",
    ),
    "ranks": Key(
        "int", 1, "MPI ranks per run (mpiexec -n); 1: one process", lambda v: None if v >= 1 else "must be >= 1"
    ),
    "recording": Key("bool", False, "write each run's recording.rrd (about 5 kB per particle and frame)"),
    "checkpoint_every": Key(
        "str",
        "10m",
        "each run's --checkpoint-every (N steps or N wall minutes, Nm): what a lost worker's run resumes from",
    ),
}
STOP = {
    "t_end": Key(
        "float",
        math.nan,
        "simulated time at which each run stops; with largest_remnant_change, the "
        "latest [time] (default: the scene's run.t_end)",
    ),
    "largest_remnant_change": Key(
        "float", math.nan, "stop once the largest remnant's mass changes by less than this fraction over `over` [1]"
    ),
    "over": Key("float", math.nan, "the simulated time over which the change is measured [time]"),
    "after": Key("float", math.nan, "the first time the largest remnant is measured (default: `over`) [time]"),
}
SECTIONS = ("sweep", "set", "axes", "points", "stop")
RANGE_KEYS = {"from", "to", "count", "step", "scale"}


@dataclass(frozen=True)
class Stop:
    """How long each run goes: to ``t_end``, or, with ``change``, until the largest
    remnant's mass changes by less than ``change`` (relative) between analyses ``over``
    apart, the first at ``after``, and at the latest to ``t_end``."""

    t_end: float
    change: float | None = None
    over: float | None = None
    after: float | None = None

    @property
    def converging(self) -> bool:
        return self.change is not None

    def check_times(self) -> list[float]:
        """The simulated times of the analyses a converging run makes, the last at t_end."""
        if not self.converging:
            return [self.t_end]
        times, t = [], self.after
        while t < self.t_end * (1.0 - 1e-12):
            times.append(t)
            t = self.after + len(times) * self.over
        return [*times, self.t_end]


@dataclass
class Point:
    """One run of the sweep: the swept keys' values, and its validated scene."""

    values: dict[str, Any]
    scene: Any = None  # sim.scene.Scene
    name: str = ""  # pNNN, given by the sweep folder

    @property
    def identity(self) -> str:
        return canonical(self.values)

    def describe(self) -> str:
        return ", ".join(f"{key.rsplit('.', 1)[-1]} = {show_value(value)}" for key, value in self.values.items())


@dataclass
class Sweep:
    path: Path
    name: str
    description: str
    scene_path: Path
    common: dict[str, Any]  # key -> value for every run: [set], the stop's t_end, --set
    axes: list[str]  # the swept keys, in order
    points: list[Point]
    stop: Stop
    settings: dict[str, Any]
    base_raw: dict = field(default_factory=dict)

    @property
    def identity(self) -> dict:
        """What makes two invocations the same campaign (their points may differ: a
        sweep can grow).  The scene by its validated content, not its path."""
        return {
            "scene_sha256": hashlib.sha256(canonical(self.base_raw).encode()).hexdigest(),
            "common": json.loads(canonical(self.common)),
            "axes": self.axes,
            "stop": json.loads(canonical(self.stop.__dict__)),
            "runs_with": {k: self.settings[k] for k in ("ranks", "recording")},
        }

    def overrides(self, point: Point) -> dict[str, Any]:
        """Every key the point's run changes in the base scene, as ``--set`` would."""
        return {**self.common, **point.values}


def canonical(value: Any) -> str:
    return json.dumps(value, sort_keys=True, default=str)


def flatten(table: dict, prefix: str = "", ranges: bool = False) -> dict[str, Any]:
    """Nested TOML tables -> {"section.key": value}; a range table (with ``ranges``) and
    any other value are leaves."""
    out = {}
    for name, value in table.items():
        path = f"{prefix}{name}"
        if isinstance(value, dict) and not (ranges and _is_range(value)):
            out.update(flatten(value, f"{path}.", ranges))
        else:
            out[path] = value
    return out


def _is_range(value: dict) -> bool:
    return {"from", "to"} <= set(value) and set(value) <= RANGE_KEYS


def axis_values(where: str, value: Any) -> list:
    """An axis' values from a list or a range table."""
    if isinstance(value, list):
        if not value:
            raise SceneError(f"{where} = []: must hold at least one value")
        return value
    if not isinstance(value, dict) or not _is_range(value):
        raise SceneError(
            f"{where} = {show_value(value)}: must be a list or a range {{from, to, count}} or {{from, to, step}}"
        )
    numbers = {k: value[k] for k in ("from", "to", "count", "step") if k in value}
    for name, number in numbers.items():
        if isinstance(number, bool) or not isinstance(number, (int, float)) or not math.isfinite(number):
            raise SceneError(f"{where}.{name} = {show_value(number)}: must be a finite number")
    start, stop = float(value["from"]), float(value["to"])
    scale = value.get("scale", "linear")
    if scale not in ("linear", "log"):
        raise SceneError(f"{where}.scale = {show_value(scale)}: must be linear or log")
    if ("count" in value) == ("step" in value):
        raise SceneError(f"{where}: give count or step, not {'both' if 'count' in value else 'neither'}")
    if scale == "log" and (start <= 0 or stop <= 0):
        raise SceneError(f"{where}: a log range needs from > 0 and to > 0")
    if "count" in value:
        count = value["count"]
        if not isinstance(count, int) or count < 1:
            raise SceneError(f"{where}.count = {show_value(count)}: must be an integer >= 1")
        fractions = [k / (count - 1) if count > 1 else 0.0 for k in range(count)]
    else:
        step = float(value["step"])  # with scale = "log", a factor
        if scale == "log" and step <= 1:
            raise SceneError(f"{where}.step = {show_value(value['step'])}: a log range's step is a factor, > 1")
        span = math.log(stop / start) if scale == "log" else stop - start
        step = math.log(step) if scale == "log" else step
        if step <= 0 or span < 0:
            raise SceneError(f"{where}.step = {show_value(value['step'])}: must be > 0, with to >= from")
        count = math.floor(span / step * (1 + 1e-12)) + 1
        fractions = [k * step / span if span > 0 else 0.0 for k in range(count)]
    if scale == "log":
        values = [start * (stop / start) ** f for f in fractions]
    else:
        values = [start + f * (stop - start) for f in fractions]
    values = [float(f"{v:.12g}") for v in values]  # 1.5, not 1.5000000000000002
    integral = all(isinstance(value[k], int) for k in ("from", "to") if k in value)
    if integral and "step" in value and isinstance(value["step"], int) and scale == "linear":
        return [round(v) for v in values]
    return values


def _points(path: Path, raw: dict, combine: str) -> tuple[list[str], list[dict]]:
    axes_raw, points_raw = raw.get("axes"), raw.get("points")
    if axes_raw is not None and points_raw is not None:
        raise SceneError(f"{path}: give [axes] or [[points]], not both")
    if axes_raw is None and points_raw is None:
        raise SceneError(f"{path}: no [axes] and no [[points]]: nothing to sweep")
    if points_raw is not None:
        if not isinstance(points_raw, list) or not all(isinstance(p, dict) and p for p in points_raw):
            raise SceneError(f"{path}: points must be an array of non-empty tables ([[points]])")
        points = [flatten(p) for p in points_raw]
        keys = list(dict.fromkeys(k for p in points for k in p))
        return keys, points
    if not isinstance(axes_raw, dict) or not axes_raw:
        raise SceneError(f"{path}: [axes] must be a table of key = values")
    axes = {key: axis_values(f"axes.{key}", value) for key, value in flatten(axes_raw, ranges=True).items()}
    keys = list(axes)
    if combine == "zip":
        lengths = {key: len(values) for key, values in axes.items()}
        if len(set(lengths.values())) > 1:
            shown = ", ".join(f"{k} {n}" for k, n in lengths.items())
            raise SceneError(f'{path}: combine = "zip" needs axes of one length; they have {shown}')
        return keys, [dict(zip(keys, row)) for row in zip(*axes.values())]
    points = [{}]
    for key in keys:
        points = [{**p, key: v} for p in points for v in axes[key]]
    return keys, points


def _stop(path: Path, raw: dict, scene_t_end: float) -> Stop:
    given = raw.get("stop", {})
    if not isinstance(given, dict):
        raise SceneError(f"{path}: stop must be a table ([stop])")
    values = _validate_section("stop", STOP, given)
    for name, value in values.items():
        if name in given and not value > 0:
            raise SceneError(f"stop.{name} = {show_value(value)}: must be > 0")
    t_end = values["t_end"] if "t_end" in given else scene_t_end
    change = values["largest_remnant_change"] if "largest_remnant_change" in given else None
    if change is None:
        for name in ("over", "after"):
            if name in given:
                raise SceneError(f"stop.{name}: only with stop.largest_remnant_change")
        return Stop(t_end)
    if not change < 1:
        raise SceneError(f"stop.largest_remnant_change = {show_value(change)}: must be in (0, 1)")
    if "over" not in given:
        raise SceneError("stop.over: required with stop.largest_remnant_change (the time over which it changes)")
    over = values["over"]
    after = values["after"] if "after" in given else over
    return Stop(t_end, change, over, after)  # after < t_end is checked once --set has had its say


def load_sweep(path: str | Path, overrides: list[str] | None = None) -> Sweep:
    """Read and validate a sweep file with the command line's ``--set`` overrides; every
    point's scene is validated (SceneError: one line)."""
    path = Path(path)
    raw = read_toml(path)
    for section in raw:
        if section not in SECTIONS:
            close = [s for s in SECTIONS if s.startswith(section[:2])]
            hint = f" (did you mean '{close[0]}'?)" if close else f"; known: {', '.join(SECTIONS)}"
            raise SceneError(f"{path}: {section}: unknown section{hint}")
    for section in ("sweep", "set"):
        if not isinstance(raw.get(section, {}), dict):
            raise SceneError(f"{path}: {section} must be a table ([{section}])")
    try:
        settings = _validate_section("sweep", SETTINGS, raw.get("sweep", {}))
    except SceneError as error:
        raise SceneError(f"{path}: {error}") from None
    if not settings["scene"]:
        raise SceneError(f"{path}: sweep.scene: required key is missing (the base scene file)")
    scene_path = (path.parent / settings["scene"]).resolve()
    base_raw = read_toml(scene_path)
    cli = dict(parse_override(text) for text in overrides or [])
    common = flatten(raw.get("set", {}))
    try:
        axes, values = _points(path, raw, settings["combine"])
        # the stop's t_end defaults to the scene's (after [set] and --set)
        scene_t_end = validate(apply_overrides(base_raw, {**common, **cli}), str(scene_path)).run.t_end
        stop = _stop(path, raw, scene_t_end)
    except SceneError as error:
        raise SceneError(error if str(error).startswith(str(path)) else f"{path}: {error}") from None
    common["run.t_end"] = stop.t_end
    common.update(cli)  # --set wins, also over the stop's t_end
    if "run.t_end" in cli:
        stop = Stop(float(cli["run.t_end"]), stop.change, stop.over, stop.after)
    for key in axes:
        if key in cli:
            raise SceneError(f"--set {key}: swept by {path}; a swept key cannot be set for every run")
    try:
        validate(apply_overrides(base_raw, common), str(scene_path))
    except SceneError as error:
        raise SceneError(f"{path}: {error}") from None
    points = []
    for k, point_values in enumerate(values):
        point = Point(point_values)
        try:
            point.scene = validate(apply_overrides(base_raw, {**common, **point_values}), str(scene_path))
        except SceneError as error:
            raise SceneError(f"{path}: point {k + 1} of {len(values)} ({point.describe()}): {error}") from None
        points.append(point)
    identities = [p.identity for p in points]
    if len(set(identities)) < len(identities):
        twice = next(p for p in points if identities.count(p.identity) > 1)
        raise SceneError(f"{path}: the point {twice.describe()} is given more than once")
    if stop.converging and stop.after >= stop.t_end:
        raise SceneError(f"{path}: stop.after = {stop.after:g}: must be before the end, t_end = {stop.t_end:g}")
    return Sweep(
        path=path.resolve(),
        name=settings["name"] or path.stem,
        description=settings["description"],
        scene_path=scene_path,
        common=common,
        axes=axes,
        points=points,
        stop=stop,
        settings=settings,
        base_raw=base_raw,
    )
