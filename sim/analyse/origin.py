"""The body each particle came from (target 0, impactor 1, ...): the snapshot's BodyIDs,
or contiguous particle-ID ranges given on the command line (``--body-ranges``) for
snapshots without them (SWIFT's own); unknown when there is neither.
"""

from __future__ import annotations

import numpy as np


def parse_body_ranges(text: str) -> list[tuple[int, int]]:
    """'0:50000,50000:60000' -> [(0, 50000), (50000, 60000)]: the particle IDs of body 0, 1,
    ... as half-open ranges; SceneError (one line) unless they are ordered and apart."""
    from ..vocabulary import SceneError

    ranges = []
    for part in text.split(","):
        try:
            start, stop = (int(v) for v in part.split(":"))
        except ValueError:
            raise SceneError(
                f"--body-ranges {text}: {part!r} is not START:STOP (particle IDs, STOP excluded)"
            ) from None
        if not 0 <= start < stop or (ranges and start < ranges[-1][1]):
            raise SceneError(
                f"--body-ranges {text}: {part} must start at or after the range before it and end after it"
            )
        ranges.append((start, stop))
    return ranges


def body_of_origin(data: dict, body_ranges: list[tuple[int, int]] | None = None):
    """(each particle's body, where that comes from): from contiguous particle-ID ranges
    when given (body k holds the IDs of the k-th range), else the snapshot's BodyIDs;
    (None, "") when neither is there: the body of origin is unknown (SWIFT's own
    snapshots carry no BodyIDs)."""
    from ..vocabulary import SceneError

    if body_ranges:
        ids = np.asarray(data.get("id", np.arange(len(data["mass"]))))
        body = np.full(len(ids), -1, np.int32)
        for k, (start, stop) in enumerate(body_ranges):
            body[(ids >= start) & (ids < stop)] = k
        outside = ids[body < 0]
        if len(outside):
            raise SceneError(
                f"--body-ranges: {len(outside)} particles have IDs in no range (IDs {outside.min()} to {outside.max()})"
            )
        return body, "the particle-ID ranges " + ", ".join(f"{a}:{b}" for a, b in body_ranges)
    if data.get("body_id") is not None and data.get("has_body_ids", True):
        return np.asarray(data["body_id"]), "the snapshot's BodyIDs"
    return None, ""
