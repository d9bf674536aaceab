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
    from viewer.colormap import material_rgb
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
    assert summary.classes[PARTICLES] == {100: "Til_iron", 400: "ANEOS_forsterite", 401: "ANEOS_iron"}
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
