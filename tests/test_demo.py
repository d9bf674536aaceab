"""The README's demo, run as a newcomer runs it (its own command, an empty settling cache):
it makes the figures the README states, and its recording, in the native viewer, shows both
bodies apart at the start and, at the end, the impactor's arm in the frame with the contrast
of the whole run's colour scale (not one flat colour).

The viewer needs a Vulkan adapter (Mesa's software rasteriser without a GPU); where there is
none the screenshot tests skip with the reason, except under CI, where they fail."""

from __future__ import annotations

import os

import numpy as np
import pytest

from viewer.inspect import read_recording
from viewer.screenshots import ViewerUnavailable, screenshots

from .test_readme import figures

SECTION_VIEW = "Cross-section xy: density"
SPACE_VIEW = "3-D: density"


@pytest.fixture(scope="module")
def demo(tmp_path_factory):
    out = tmp_path_factory.mktemp("demo") / "rocky"
    return out, figures.run_demo(out)


def test_the_demo_makes_what_the_readme_says(demo):
    """The steps, the end time and the recording's size that the README and
    docs/getting-started.md state (docs/figures.py writes them from a run)."""
    _, made = demo
    for page in figures.PAGES:
        stated = figures.stated(page)
        assert stated["steps"] == made.steps, (page, stated, made)
        assert stated["t_end"] == pytest.approx(made.t_end, rel=1e-6), (page, stated, made)
        assert abs(stated["recording_mib"] - made.recording_mib) <= 1.0, (page, stated, made)


@pytest.fixture(scope="module")
def shots(demo):
    out, _ = demo
    recording = out / "recording.rrd"
    last = max(read_recording(recording).steps["particles"])
    try:
        paths = screenshots(recording, [0, last], out / "shots", views=[SECTION_VIEW, SPACE_VIEW])
    except ViewerUnavailable as why:
        if os.environ.get("CI"):
            raise
        pytest.skip(f"no viewer here: {why}")
    from PIL import Image

    return last, {key: np.asarray(Image.open(path).convert("RGB"), dtype=np.int16) for key, path in paths.items()}


def _points(image: np.ndarray) -> np.ndarray:
    """The pixels of coloured points: neither the dark background nor the grey grid."""
    spread = image.max(axis=2) - image.min(axis=2)
    return (image.max(axis=2) > 60) & (spread > 40)


def _runs(mask: np.ndarray) -> list[tuple[int, int]]:
    """The runs of columns holding points, wider than 3% of the image."""
    columns = np.append(mask.sum(axis=0) > 0, False)
    runs, start = [], None
    for x, inked in enumerate(columns):
        if inked and start is None:
            start = x
        elif not inked and start is not None:
            runs.append((start, x))
            start = None
    return [r for r in runs if r[1] - r[0] > 0.03 * mask.shape[1]]


def test_the_start_shows_both_bodies_apart(shots):
    _, images = shots
    section = images[SECTION_VIEW, 0]
    bodies = _runs(_points(section))
    assert len(bodies) == 2, bodies
    assert bodies[1][0] - bodies[0][1] > 0.02 * section.shape[1]


def test_the_end_shows_the_arm_in_frame_and_in_colour(shots):
    """At the last step: the points of the cross-section and of the 3-D view span many
    colours, from dark (the arm's low densities) to bright (the cores), and none touch the
    views' left and right edges (the framing holds the arm)."""
    last, images = shots
    for view in (SECTION_VIEW, SPACE_VIEW):
        image = images[view, last]
        points = _points(image)
        assert points.mean() > 0.002, view
        colours = image[points]
        luminance = colours @ np.array([0.2126, 0.7152, 0.0722])
        low, high = np.percentile(luminance, [5, 95])
        assert high - low > 60, (view, low, high)  # not one flat colour
        assert len(np.unique(colours // 16, axis=0)) > 40, view
        border = max(2, image.shape[1] // 100)
        edge = points[:, :border].sum() + points[:, -border:].sum()
        assert edge <= 0.002 * points.sum(), (view, edge, points.sum())
