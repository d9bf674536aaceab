"""The recording as a person sees it: the native viewer (run headless) and the web viewer (in
headless Chromium, offline) render the default layout, and the cross-section at step 0 shows
the two bodies apart.

The native viewer needs a Vulkan adapter: on a machine without a GPU, Mesa's software
rasteriser (Debian's ``mesa-vulkan-drivers``); the web viewer needs Chromium (Debian's
``chromium``). .ci/run installs both. Where one is missing its tests are skipped with the
reason, except under CI, where they fail.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from sim.cli import main
from viewer.screenshots import ViewerUnavailable, screenshots, web_screenshots

SECTION_VIEW = "Cross-section xy: density"
LAST_STEP = 120


@pytest.fixture(scope="module")
def recording(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The impact scene's first LAST_STEP steps: the bodies approach, meet and merge."""
    run = tmp_path_factory.mktemp("shots") / "impact"
    assert main(["run", "scenes/impact.toml", "--out", str(run), "--steps", str(LAST_STEP), "--set", "initial_conditions.particles=2000", "--quiet"]) == 0  # fmt: skip
    return run / "recording.rrd"


def _image(path: Path) -> np.ndarray:
    from PIL import Image

    return np.asarray(Image.open(path).convert("RGB"), dtype=np.int16)


def _unavailable(why: ViewerUnavailable):
    if os.environ.get("CI"):
        raise why
    pytest.skip(f"no viewer here: {why}")


@pytest.fixture(scope="module")
def shots(recording: Path) -> dict[tuple[str, int], np.ndarray]:
    try:
        paths = screenshots(recording, [0], recording.parent.parent, views=[SECTION_VIEW])
    except ViewerUnavailable as why:
        _unavailable(why)
    return {key: _image(path) for key, path in paths.items()}


def _ink(image: np.ndarray) -> np.ndarray:
    """Pixels that are neither the dark background nor grey (text, grid): coloured points."""
    spread = image.max(axis=2) - image.min(axis=2)
    return (image.max(axis=2) > 60) & (spread > 40)


def test_window_is_not_blank(shots) -> None:
    window = shots["window", 0]
    assert window.shape[:2] == (900, 1600)
    assert window.std() > 10
    assert _ink(window).mean() > 0.005  # the particles, the colour bar


def _bodies_along_x(image: np.ndarray) -> list[tuple[int, int]]:
    """The runs of columns of ``image`` holding coloured points, wider than 3% of it."""
    columns = _ink(image).sum(axis=0) > 0
    runs, start = [], None
    for x, inked in enumerate(np.append(columns, False)):
        if inked and start is None:
            start = x
        elif not inked and start is not None:
            runs.append((start, x))
            start = None
    return [r for r in runs if r[1] - r[0] > 0.03 * len(columns)]


def test_cross_section_shows_two_bodies_apart(shots) -> None:
    """Along x, the coloured columns of the section form two runs (the bodies) separated by
    an empty gap, both inside the view."""
    section = shots[SECTION_VIEW, 0]
    bodies = _bodies_along_x(section)
    assert len(bodies) == 2, bodies
    (a0, a1), (b0, b1) = bodies
    assert b0 - a1 > 0.02 * section.shape[1]  # a gap between them
    assert a0 > 0 and b1 < section.shape[1]  # neither is cut by the view's edge


def test_web_viewer_shows_the_layout_and_the_bodies_at_each_step(recording: Path) -> None:
    """The web viewer, served by the rerun executable and opened in headless Chromium with no
    network beyond 127.0.0.1, with its time cursor moved to step 0 and then to the last: the
    page is not blank, the cross-section holds two bodies apart at step 0 and one merged
    body at the last (contact is at step 21, t = 0.87): the cursor moved to each. The
    section is the leftmost view; the band of rows through the bodies' centres, across the
    left 36% of the window, holds it whether or not the viewer has opened its side panel
    (the blueprint folds it away, but the page may be captured before that: measured both)."""
    try:
        paths = web_screenshots(recording, [0, LAST_STEP], recording.parent / "web")
    except ViewerUnavailable as why:
        _unavailable(why)
    bodies_at = {}
    for step, path in paths.items():
        window = _image(path)
        assert path.name == f"viewer_web_step{step}.png"
        assert window.shape[:2] == (900, 1600)
        assert window.std() > 10
        height, width = window.shape[:2]
        section = window[int(0.3 * height) : int(0.75 * height), : int(0.36 * width)]
        bodies_at[step] = _bodies_along_x(section)
    assert len(bodies_at[0]) == 2 and len(bodies_at[LAST_STEP]) == 1, bodies_at


def _processes_naming(*words: str) -> list[int]:
    """The processes whose command line holds every one of words."""
    found = []
    for entry in Path("/proc").iterdir():
        try:
            arguments = (entry / "cmdline").read_bytes().split(b"\0")
        except OSError:
            continue
        if entry.name.isdigit() and all(any(w.encode() in a for a in arguments) for w in words):
            found.append(int(entry.name))
    return found


def test_a_terminated_screenshot_command_stops_its_viewers(recording: Path, tmp_path: Path) -> None:
    """SIGTERM to ``python -m viewer.screenshots --web`` while its web-viewer server runs: the
    command ends with 143 and one line, and the server (in a session of its own) is gone."""
    command = [sys.executable, "-m", "viewer.screenshots", str(recording), "--web", "--out", str(tmp_path)]
    process = subprocess.Popen(command, cwd=Path(__file__).parents[1], stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 120
    while not _processes_naming("--serve-web", str(recording.resolve())):
        if process.poll() is not None:
            _unavailable(ViewerUnavailable(f"the command ended first: {process.stderr.read().strip()}"))
        assert time.monotonic() < deadline, "no web-viewer server started"
        time.sleep(0.1)
    process.send_signal(signal.SIGTERM)
    assert process.wait(timeout=60) == 128 + signal.SIGTERM
    assert process.stderr.read().strip().splitlines() == ["screenshots: terminated; the viewers are stopped"]
    assert _processes_naming("--serve-web", str(recording.resolve())) == []


def test_the_time_request_is_the_viewers_protobuf_message() -> None:
    """The bytes that move the web viewer's time cursor, against a hand-decoded reference:
    ViewerControlRequest.set_time_cursor (6) = {timeline (2) = {name (1) = "step"},
    time (3) = {time (1) = 300}, play_state (5) = PAUSED (1)}; 300 is the varint ac 02."""
    from viewer.screenshots import set_time_request

    expected = bytes.fromhex("32 0f 12 06 0a 04 73746570 1a 03 08 ac02 28 01".replace(" ", ""))
    assert set_time_request("step", 300) == expected
