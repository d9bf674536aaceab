"""Read back a planetsim ``.rrd`` recording, for tests and quick checks without a viewer."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pyarrow.compute as pc
from rerun.chunk import RrdReader

from viewer.layout import COLORBAR, PARTICLES, SCALE_TEXT

_POSITIONS = "Points3D:positions"
_CLASS_IDS = "Points3D:class_ids"
_CONTEXT = "AnnotationContext:context"
_SCALARS = "Scalars:scalars"


@dataclass
class RecordingSummary:
    """What a recording holds, keyed by entity path without the leading "/" (e.g. "particles").

    steps:         entity -> sorted ``step`` values of its temporal rows (one per logged row, so
                   a step logged twice appears twice). Static data is not counted here.
    point_counts:  step -> number of points in the ``particles`` frame logged at that step.
    series:        scalar entity (e.g. "stats/energy/total") -> {step: value}.
    static_entities: entities with static data, e.g. the legend and the series names.
    classes:       entity -> {class id: label} of its (static) AnnotationContext.
    static_class_ids: entity -> the class id of each point, where logged once, static (the
                   run's materials).
    class_counts:  step -> {class id: number of points} of the ``particles`` frame logged at
                   that step with class ids (the analysis recording).
    """

    steps: dict[str, list[int]] = field(default_factory=dict)
    point_counts: dict[int, int] = field(default_factory=dict)
    series: dict[str, dict[int, float]] = field(default_factory=dict)
    static_entities: set[str] = field(default_factory=set)
    classes: dict[str, dict[int, str]] = field(default_factory=dict)
    static_class_ids: dict[str, list[int]] = field(default_factory=dict)
    class_counts: dict[int, dict[int, int]] = field(default_factory=dict)

    @property
    def has_legend(self) -> bool:
        """True if both the density colour bar and its text description were logged."""
        return {COLORBAR, SCALE_TEXT} <= self.static_entities


def read_recording(path: str | Path) -> RecordingSummary:
    """Summarise the first recording store of an ``.rrd`` file (the blueprint is skipped).

    Rows without a ``step`` time and Rerun's internal entities ("__properties", ...) are ignored.
    A series may be split over any number of chunks; they are merged here.
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"no recording at {path}")
    summary = RecordingSummary()
    for chunk in RrdReader(path).stream():
        entity = chunk.entity_path.lstrip("/")
        if entity.startswith("__") or chunk.is_empty:
            continue
        if chunk.is_static:
            summary.static_entities.add(entity)
            batch = chunk.to_record_batch()
            if _CONTEXT in batch.schema.names:
                for row in batch.column(_CONTEXT).to_pylist():  # a row: a list of contexts, each a list of classes
                    for entry in (entry for context in row or [] for entry in context or []):
                        info = entry["class_description"]["info"]
                        summary.classes.setdefault(entity, {})[entry["class_id"]] = info["label"]
            if _CLASS_IDS in batch.schema.names:
                for ids in batch.column(_CLASS_IDS).to_pylist():
                    if ids is not None:
                        summary.static_class_ids[entity] = ids
            continue
        batch = chunk.to_record_batch()
        if "step" not in batch.schema.names:
            continue
        steps = batch.column("step").to_pylist()
        summary.steps.setdefault(entity, []).extend(s for s in steps if s is not None)
        if entity == PARTICLES and _POSITIONS in batch.schema.names:
            counts = pc.list_value_length(batch.column(_POSITIONS)).to_pylist()
            _collect(summary.point_counts, steps, counts)
        if entity == PARTICLES and _CLASS_IDS in batch.schema.names:
            for step, ids in zip(steps, batch.column(_CLASS_IDS).to_pylist()):
                if step is not None and ids is not None:
                    values, counts = np.unique(np.asarray(ids, dtype=np.int64), return_counts=True)
                    summary.class_counts[step] = dict(zip(values.tolist(), counts.tolist()))
        if _SCALARS in batch.schema.names:
            values = [v[0] if v else None for v in batch.column(_SCALARS).to_pylist()]
            _collect(summary.series.setdefault(entity, {}), steps, values)
    for steps in summary.steps.values():
        steps.sort()
    return summary


def _collect(into: dict, steps: list, values: list) -> None:
    """Add step -> value pairs, skipping rows where either is missing (null)."""
    for step, value in zip(steps, values):
        if step is not None and value is not None:
            into[step] = value


# What Rerun 0.41 writes last in a finished .rrd (its footer's magic, then a version): a
# file without it was cut short (a kill, a full disk), and `rerun rrd verify` rejects it.
FOOTER_MAGIC = b"RRF2FOOT"


def recording_is_complete(path: str | Path) -> bool:
    """Whether the recording file ends with Rerun's footer, as a closed recording does."""
    try:
        with open(path, "rb") as f:
            f.seek(0, 2)
            size = f.tell()
            f.seek(max(0, size - 64))
            return FOOTER_MAGIC in f.read()
    except OSError:
        return False


def repair_recording(source: str | Path, destination: str | Path) -> bool:
    """Write to ``destination`` a complete recording of every message that ``source``, a
    recording cut short, holds whole (``rerun rrd merge --continue-on-error``); False if
    Rerun could not."""
    import subprocess
    import sys

    command = [
        sys.executable,
        "-m",
        "rerun",
        "rrd",
        "merge",
        "--continue-on-error",
        str(source),
        "-o",
        str(destination),
    ]
    try:
        done = subprocess.run(command, capture_output=True, timeout=600)
    except (OSError, subprocess.TimeoutExpired):
        return False
    return done.returncode == 0 and recording_is_complete(destination)
