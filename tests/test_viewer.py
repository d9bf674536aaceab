"""Tests of the Rerun viewer module: write a small recording, read it back, check colours and serving."""

from __future__ import annotations

import socket
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from rerun.chunk import RrdReader

from viewer import Recording, density_colors, read_recording
from viewer.colormap import INVALID_RGB
from viewer.recording import SCALE_TEXT, STAT_SERIES

PARTICLE_STEPS = [0, 2, 4, 6, 8]
STAT_STEPS = list(range(9))
N_POINTS = 1000


def _rgba(rgb: tuple[int, int, int]) -> int:
    return (rgb[0] << 24) | (rgb[1] << 16) | (rgb[2] << 8) | 0xFF


def _unpack(color: int) -> np.ndarray:
    return np.array([(color >> 24) & 0xFF, (color >> 16) & 0xFF, (color >> 8) & 0xFF])


def _stats(step: int) -> dict[str, float]:
    """Distinct values per key and step, plus one key the viewer does not know."""
    values = {key: 100.0 * i + step + 0.25 for i, key in enumerate(STAT_SERIES)}
    values["n_neighbours"] = 50.0 - step
    return values


@pytest.fixture(scope="module")
def recording_path(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("viewer") / "run.rrd"
    rng = np.random.default_rng(1)
    with Recording(path, recording_name="test run", time_unit_s=60.0) as rec:
        for step in STAT_STEPS:
            if step in PARTICLE_STEPS:
                positions = rng.normal(size=(N_POINTS, 3))
                density = 10.0 ** rng.normal(0.0, 1.0, N_POINTS)
                rec.log_particles(step, 0.5 * step, positions, density)
            rec.log_statistics(step, 0.5 * step, _stats(step))
    return path


def test_recording_has_expected_steps_counts_and_values(recording_path: Path) -> None:
    summary = read_recording(recording_path)
    assert summary.steps["particles"] == PARTICLE_STEPS
    assert summary.point_counts == {step: N_POINTS for step in PARTICLE_STEPS}
    for i, (key, (entity, _name, _rgb)) in enumerate(STAT_SERIES.items()):
        assert summary.steps[entity] == STAT_STEPS, key
        assert summary.series[entity] == {s: 100.0 * i + s + 0.25 for s in STAT_STEPS}, key
    assert summary.series["stats/other/n_neighbours"] == {s: 50.0 - s for s in STAT_STEPS}
    assert summary.has_legend


def test_recording_passes_rrd_verify(recording_path: Path) -> None:
    cli = Path(sys.executable).parent / "rerun"
    if not cli.exists():
        pytest.skip(f"rerun CLI not found at {cli}")
    result = subprocess.run(
        [str(cli), "rrd", "verify", str(recording_path)], capture_output=True, text=True, timeout=60
    )
    assert result.returncode == 0, result.stdout + result.stderr


def test_legend_states_quantity_scale_and_range(tmp_path: Path) -> None:
    path = tmp_path / "legend.rrd"
    with Recording(path, density_label="rho [g/cm^3]", density_range=(0.01, 20.0)) as rec:
        rec.log_particles(0, 0.0, np.zeros((3, 3)), np.array([0.01, 1.0, 20.0]))
    texts = [
        chunk.to_record_batch().column("TextDocument:text").to_pylist()[0][0]
        for chunk in RrdReader(path).stream()
        if chunk.entity_path.lstrip("/") == SCALE_TEXT
    ]
    assert len(texts) == 1
    for expected in ("rho [g/cm^3]", "log10", "0.01", "20"):
        assert expected in texts[0]
    assert read_recording(path).has_legend


def test_density_colors_ends_clipping_and_invalid() -> None:
    lo, hi = -1.0, 2.0  # densities 0.1 .. 100
    colors = density_colors(np.array([0.1, 100.0, 1e-5, 1e9, 0.0, np.inf, np.nan, -3.0]), (lo, hi))
    assert colors.dtype == np.uint32
    low, high = colors[0], colors[1]
    # Viridis ends (matplotlib: #440154 dark purple, #fde725 yellow), within the fit's error.
    assert np.abs(_unpack(low) - [0x44, 0x01, 0x54]).max() <= 5
    assert np.abs(_unpack(high) - [0xFD, 0xE7, 0x25]).max() <= 5
    # Out of range is clipped to the ends: below/zero -> low colour, above/inf -> high colour.
    assert list(colors[2:6]) == [low, high, low, high]
    # NaN and negative density have no log10: grey, a colour viridis does not contain.
    assert list(colors[6:]) == [_rgba(INVALID_RGB)] * 2
    assert (colors & 0xFF == 0xFF).all()  # opaque


def test_density_colors_are_monotonic_in_luminance() -> None:
    rgb = np.array([_unpack(c) for c in density_colors(np.logspace(0, 1, 256), (0.0, 1.0))])
    luminance = rgb @ [0.2126, 0.7152, 0.0722]
    assert (np.diff(luminance) >= -1.0).all()  # viridis brightens from low to high


def test_missing_directory_raises(tmp_path: Path) -> None:
    with pytest.raises(FileNotFoundError, match="does not exist"):
        Recording(tmp_path / "missing" / "run.rrd")


def test_serving_gives_uri_and_listens() -> None:
    with Recording(None, serve_port=0) as server:
        uri = server.server_uri
        assert uri is not None and uri.startswith("rerun+http://127.0.0.1:") and uri.endswith("/proxy")
        port = int(uri.removeprefix("rerun+http://127.0.0.1:").removesuffix("/proxy"))
        assert port > 0
        with pytest.raises(ValueError, match=r"--serve \d+: cannot serve on 127.0.0.1"):
            Recording(None, serve_port=port)
        # A second recording in the same process streams into the first one's server.
        with Recording(None, connect_url=uri) as client:
            client.log_statistics(0, 0.0, {"E_tot": 1.0})
        with socket.create_connection(("127.0.0.1", port), timeout=5):
            pass


def test_materials_read_back_with_names_and_class_ids(tmp_path: Path) -> None:
    """The material view's data: each point's material id as its class id (logged once,
    static), and an AnnotationContext naming each material present with its colour."""
    from viewer.colormap import DENSITY_CLASS_OFFSET, material_rgb
    from viewer.recording import MATERIAL_LEGEND, PARTICLES

    path = tmp_path / "materials.rrd"
    ids = np.array([401] * 30 + [400] * 60 + [100] * 10)
    names = {100: "Til_iron", 400: "ANEOS_forsterite", 401: "ANEOS_iron", 402: "ANEOS_Fe85Si15"}
    rng = np.random.default_rng(2)
    with Recording(path) as rec:
        rec.log_materials(ids, names)
        for step in (0, 1):
            rec.log_particles(step, 0.1 * step, rng.normal(size=(100, 3)), np.ones(100))
    summary = read_recording(path)
    materials = {i: label for i, label in summary.classes[PARTICLES].items() if i < DENSITY_CLASS_OFFSET - 1}
    assert materials == {100: "Til_iron", 400: "ANEOS_forsterite", 401: "ANEOS_iron"}
    assert summary.static_class_ids[PARTICLES] == ids.tolist()
    assert summary.point_counts == {0: 100, 1: 100}
    legend = [
        chunk.to_record_batch().column("TextDocument:text").to_pylist()[0][0]
        for chunk in RrdReader(path).stream()
        if chunk.entity_path.lstrip("/") == MATERIAL_LEGEND
    ]
    assert len(legend) == 1
    for name, count in (("Til_iron", 10), ("ANEOS_forsterite", 60), ("ANEOS_iron", 30)):
        assert f"| {name} | {count} |" in legend[0]
    assert "ANEOS_Fe85Si15" not in legend[0]  # only the materials present
    colors = [material_rgb(i) for i in (100, 400, 401)]
    assert len(set(colors)) == 3  # distinct colours
    with Recording(tmp_path / "bad.rrd") as bad, pytest.raises(ValueError, match="material ids"):
        bad.log_materials(np.array([70000]), {})


def _chunks(path: Path) -> dict[str, list]:
    """Record batches of a recording by entity path."""
    batches: dict[str, list] = {}
    for chunk in RrdReader(path).stream():
        batches.setdefault(chunk.entity_path.lstrip("/"), []).append(chunk.to_record_batch())
    return batches


@pytest.fixture(scope="module")
def two_bodies(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, np.ndarray, np.ndarray, np.ndarray]:
    """A recording of two separated blobs (masses 2:1) with smoothing lengths, 20 frames."""
    rng = np.random.default_rng(3)
    positions = np.vstack([rng.normal(size=(600, 3)) * 0.3 + [-2.0, 0.0, 0.1], rng.normal(size=(300, 3)) * 0.2])
    positions[600:] += [2.0, 0.0, -0.1]
    mass = np.concatenate([np.full(600, 1.0), np.full(300, 1.0)])
    h = rng.uniform(0.05, 0.15, len(positions))
    path = tmp_path_factory.mktemp("sections") / "two.rrd"
    with Recording(path, duration=10.0, time_unit_s=100.0, density_range=(0.01, 20.0)) as rec:
        for step in range(20):
            rec.log_particles(step, 0.5 * step, positions, np.ones(len(positions)), smoothing_length=h, mass=mass)
            rec.log_statistics(step, 0.5 * step, _stats(step))
    return path, positions, mass, h


def test_cross_sections_hold_the_slab_through_the_centre_of_mass(two_bodies) -> None:
    """Each section holds exactly the particles within 1.5 median h of the plane through the
    centre of mass, placed relative to the centre with up drawn up; both bodies appear."""
    from viewer.layout import CENTRE, SECTION, SECTION_PLANES

    path, positions, mass, h = two_bodies
    batches = _chunks(path)
    centre = mass @ positions / mass.sum()
    logged_centre = np.array(batches[CENTRE][0].column("Points3D:positions").to_pylist()[0][0])
    np.testing.assert_allclose(logged_centre, centre, rtol=1e-6, atol=1e-6)
    half = 1.5 * np.median(h)
    for plane, (right, up, normal) in SECTION_PLANES.items():
        (batch,) = batches[f"{SECTION}/{plane}"]
        assert batch.num_rows == 20
        xy = np.array(batch.column("Points2D:positions").to_pylist()[0])
        inside = np.abs(positions[:, normal] - centre[normal]) < half
        assert len(xy) == inside.sum() > 0
        expected = np.stack([positions[inside, right] - centre[right], centre[up] - positions[inside, up]], axis=1)
        order = np.lexsort(expected.T)
        np.testing.assert_allclose(xy[np.lexsort(xy.T)], expected[order], atol=1e-5)
        assert (xy[:, 0] < -1.0).sum() > 10 and (xy[:, 0] > 1.0).sum() > 10  # both bodies, either side
        radii = np.array(batch.column("Points2D:radii").to_pylist()[0])
        assert np.all((radii >= 0.5 * 0.05 - 1e-7) & (radii <= 0.5 * 0.15 + 1e-7))  # half a smoothing length


def test_colour_bar_ticks_are_labelled_in_physical_units(tmp_path: Path) -> None:
    from viewer.layout import COLORBAR, log_ticks

    assert log_ticks(np.log10(0.05), np.log10(2.0)) == pytest.approx([0.05, 0.1, 0.2, 0.5, 1, 2])
    # 1-2-5 would crowd 11 ticks into the bar: 1-3 instead
    assert log_ticks(np.log10(0.01), np.log10(20.0)) == pytest.approx([0.01, 0.03, 0.1, 0.3, 1, 3, 10])
    assert log_ticks(3.0, 3.5) == pytest.approx([1000, 2000])
    path = tmp_path / "ticks.rrd"
    with Recording(path, density_label="rho [kg/m^3]", density_range=(300.0, 14000.0)) as rec:
        rec.log_particles(0, 0.0, np.zeros((3, 3)), np.array([300.0, 1000.0, 14000.0]))
    labels = _chunks(path)[f"{COLORBAR}/tick_labels"][0].column("Points2D:labels").to_pylist()[0]
    assert labels == ["500", "1000", "2000", "5000", "1e+04"]


def test_series_in_one_plot_have_distinct_colours(recording_path: Path) -> None:
    batches = _chunks(recording_path)
    colours_by_plot: dict[str, list[int]] = {}
    for key, (entity, name, _rgb) in STAT_SERIES.items():
        style = [b for b in batches[entity] if "SeriesLines:colors" in b.schema.names]
        assert len(style) == 1, key
        assert style[0].column("SeriesLines:names").to_pylist()[0] == [name]
        colours_by_plot.setdefault(entity.rsplit("/", 1)[0], []).append(
            style[0].column("SeriesLines:colors").to_pylist()[0][0]
        )
    for plot, colours in colours_by_plot.items():
        assert len(set(colours)) == len(colours), plot


def test_recording_is_written_in_few_chunks(two_bodies) -> None:
    """Rows are batched: each entity's 20 frames arrive in one chunk (the default batcher
    would write one chunk per row, which `rerun rrd stats` flags)."""
    path = two_bodies[0]
    batches = _chunks(path)
    assert sum(len(b) for b in batches.values()) <= 2 * len(batches)
    frames = [b for b in batches["particles"] if "step" in b.schema.names]
    assert len(frames) == 1 and frames[0].num_rows == 20


def test_timeline_plays_a_run_in_about_a_minute() -> None:
    from viewer.layout import PLAYBACK_SECONDS, time_panel

    panel = time_panel(3600.0)  # an hour of simulated time
    assert (panel.timeline, panel.playback_speed) == ("time", 3600.0 / PLAYBACK_SECONDS)
    assert 30 <= PLAYBACK_SECONDS <= 120
    for unknown in (None, float("nan"), 0.0):
        assert time_panel(unknown).timeline == "step"


def test_a_step_outside_the_recording_is_one_line(recording_path: Path, tmp_path: Path, capsys) -> None:
    """viewer.screenshots refuses a step beyond the recording's last (or before its first)
    before it starts a viewer (native or web), in one line naming the step and the recording's range; a
    step between two particle frames is one of the recording's (the viewer shows the
    earlier frame)."""
    from viewer.screenshots import main, unrecorded_steps

    last = max(STAT_STEPS)
    assert unrecorded_steps(recording_path, [0, last - 1, last]) is None
    assert main([str(recording_path), "--steps", "0", str(last + 4), "--out", str(tmp_path / "shots")]) == 2
    error = capsys.readouterr().err.strip().splitlines()
    assert len(error) == 1 and f"--steps {last + 4}: not in" in error[0] and f"from 0 to {last}" in error[0]
    assert not (tmp_path / "shots").exists()
    assert main([str(recording_path), "--web", "--steps", str(last + 4), "--out", str(tmp_path / "shots")]) == 2
    error = capsys.readouterr().err.strip().splitlines()
    assert len(error) == 1 and f"--steps {last + 4}: not in" in error[0]
    assert main([str(recording_path), "--web", "--view", "3-D: density", "--out", str(tmp_path / "shots")]) == 2
    error = capsys.readouterr().err.strip().splitlines()
    assert len(error) == 1 and "--view '3-D: density' with --web" in error[0]
    assert not (tmp_path / "shots").exists()


def _contrast(rgb: tuple[int, int, int], background: float) -> float:
    """WCAG contrast ratio of a colour against a background of relative luminance 0 or 1."""
    linear = [c / 12.92 if c <= 0.04045 else ((c + 0.055) / 1.055) ** 2.4 for c in np.asarray(rgb) / 255]
    luminance = 0.2126 * linear[0] + 0.7152 * linear[1] + 0.0722 * linear[2]
    light, dark = max(luminance, background), min(luminance, background)
    return (light + 0.05) / (dark + 0.05)


def test_series_colours_read_on_dark_and_light_themes() -> None:
    from viewer.layout import OTHER_SERIES_RGB

    for rgb in [rgb for _, _, rgb in STAT_SERIES.values()] + OTHER_SERIES_RGB:
        assert _contrast(rgb, 0.0) >= 3 and _contrast(rgb, 1.0) >= 3, rgb


def _last_context(path: Path, entity: str) -> dict[int, tuple[int, int, int]]:
    """class id -> rgb of the last static AnnotationContext logged on ``entity``."""
    last = None
    for chunk in RrdReader(path).stream():
        if chunk.entity_path.lstrip("/") == entity and chunk.is_static:
            batch = chunk.to_record_batch()
            if "AnnotationContext:context" in batch.schema.names:
                last = batch.column("AnnotationContext:context").to_pylist()[-1]
    colours = {}
    for entry in (entry for context in last for entry in context):
        packed = entry["class_description"]["info"]["color"]
        colours[entry["class_id"]] = ((packed >> 24) & 255, (packed >> 16) & 255, (packed >> 8) & 255)
    return colours


def test_the_colour_range_covers_every_frame(tmp_path: Path) -> None:
    """A run whose densities fall by three decades after its first frame (an impact's arm and
    disk): the colour scale a file ends with spans the whole run (the first frame's top, the
    last frame's bottom), so the last frame keeps its contrast. Points are coloured by their
    density class through the annotation context, which the viewer applies to every frame."""
    from viewer.colormap import density_class_rgb, density_classes
    from viewer.recording import PARTICLES, SECTION

    path = tmp_path / "spread.rrd"
    rng = np.random.default_rng(4)
    frames = [10.0 ** rng.uniform(3.0, 4.0, 500), 10.0 ** rng.uniform(0.0, 4.0, 500)]
    with Recording(path) as rec:
        for step, density in enumerate(frames):
            rec.log_particles(step, float(step), rng.normal(size=(500, 3)), density)
    colours = _last_context(path, PARTICLES)
    assert colours == _last_context(path, SECTION)
    last = density_classes(frames[1])
    distinct = {colours[int(k)] for k in last}
    assert len(distinct) > 100  # not one flat colour: the low densities are inside the scale
    expected = density_class_rgb(last, (np.log10(np.percentile(frames[1], 1)), np.log10(np.percentile(frames[0], 99))))
    assert all(colours[int(k)] == tuple(rgb) for k, rgb in zip(last, expected.tolist()))
    scale = [
        chunk.to_record_batch().column("TextDocument:text").to_pylist()[-1][0]
        for chunk in RrdReader(path).stream()
        if chunk.entity_path.lstrip("/") == SCALE_TEXT
    ]
    assert "every frame of steps 0 to 1" in scale[-1]


def test_the_framing_holds_the_whole_run_and_the_large_points_are_capped(tmp_path: Path) -> None:
    """Frames that spread to four times the first's radius: the layout a file ends with frames
    the largest (the 3-D camera as far again, the sections' bounds as wide); framing
    "first" keeps the first frame's. No 3-D point is larger than POINT_RADIUS_CAP times
    the frame's median."""
    from viewer.layout import Frame
    from viewer.recording import POINT_RADIUS_CAP, POINT_RADIUS_H

    rng = np.random.default_rng(5)
    positions = [rng.normal(size=(400, 3)), 4.0 * rng.normal(size=(400, 3))]
    h = np.full(400, 0.1)
    h[:10] = 5.0  # ten large, diffuse particles
    sent = {}
    for framing in ("run", "first"):
        with Recording(tmp_path / f"{framing}.rrd", framing=framing) as rec:
            for step, x in enumerate(positions):
                rec.log_particles(step, float(step), x, np.ones(400), smoothing_length=h)
            sent[framing] = rec._frame
    assert sent["run"].radius == pytest.approx(Frame.of(positions[1]).radius, rel=1e-6)  # sent as float32
    assert sent["first"].radius == pytest.approx(Frame.of(positions[0]).radius, rel=1e-6)
    radii = [
        chunk.to_record_batch().column("Points3D:radii").to_pylist()[-1]
        for chunk in RrdReader(tmp_path / "run.rrd").stream()
        if chunk.entity_path.lstrip("/") == "particles" and "Points3D:radii" in chunk.to_record_batch().schema.names
    ]
    assert max(radii[-1]) == pytest.approx(POINT_RADIUS_H * POINT_RADIUS_CAP * 0.1, rel=1e-6)
    with pytest.raises(ValueError, match="framing"):
        Recording(tmp_path / "bad.rrd", framing="follow")


def test_legends_go_where_the_curves_leave_room() -> None:
    """A plot whose curves fill its top and its bottom left: the legend goes bottom right.
    One whose curves run along its top and its bottom (an impact's energies): every corner
    is taken, so the axis is stretched up by the legend's rows and the legend put top right,
    above every curve."""
    from rerun.blueprint.components import Corner2D

    from viewer.layout import LEGEND_ROW_HEIGHT, LegendPlace, clear_corners

    steps = range(100)
    series = {
        "stats/energy/total": [(s, 1.0) for s in steps],  # along the top
        "stats/energy/kinetic": [(s, 0.0) for s in steps if s < 50],  # bottom, left half
    }
    assert clear_corners(series) == {"stats/energy": LegendPlace(Corner2D.RightBottom)}
    series["stats/energy/kinetic"] = [(s, 0.0) for s in steps]  # the whole bottom
    place = clear_corners(series)["stats/energy"]
    assert place.corner == Corner2D.RightTop
    low, top = place.axis_range
    assert low == 0.0 and (top - 1.0) / (top - low) >= LEGEND_ROW_HEIGHT * 2  # room for two rows above 1.0
