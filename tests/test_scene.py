"""Scene loading and validation."""

from __future__ import annotations

from pathlib import Path

import pytest

from sim.params import gravity_params
from sim.scene import SceneError, apply_overrides, load_scene, parse_override, validate

ROOT = Path(__file__).resolve().parents[1]


def test_shipped_scenes_validate():
    for path in (ROOT / "scenes").glob("*.toml"):
        load_scene(path)


def test_overrides_are_read_as_toml_values():
    assert parse_override("hydro.eta=1.3") == ("hydro.eta", 1.3)
    assert parse_override("run.backend=reference") == ("run.backend", "reference")
    assert parse_override("gravity.quadrupole=false") == ("gravity.quadrupole", False)
    scene = load_scene(ROOT / "scenes/impact.toml", ["initial_conditions.particles=1e6"])
    assert scene.initial_conditions.particles == 1_000_000


def test_defaults_are_filled_and_types_kept():
    scene = validate({"initial_conditions": {"type": "plummer"}})
    assert scene.gravity.theta == "auto" and scene.hydro.kernel == "wendland_c2"
    assert gravity_params(scene.gravity).theta == 0.7
    assert gravity_params(scene.gravity, method="fmm").theta == 0.5
    assert scene.initial_conditions.particles == 10000


@pytest.mark.parametrize(
    "raw, message",
    [
        (
            {"initial_conditions": {"type": "plummer"}, "gravity": {"thetta": 1}},
            "gravity.thetta: unknown key (did you mean 'theta'?)",
        ),
        (
            {"initial_conditions": {"type": "plummer", "particles": True}},
            "initial_conditions.particles = true: must be a number",
        ),
        (
            {"initial_conditions": {"type": "plummer"}, "hydro": {"h_min": 2.0, "h_max": 1.0}},
            "hydro.h_max = 1.0: must be > hydro.h_min = 2.0",
        ),
        ({"initial_conditions": {"type": "tornado"}}, "initial_conditions.type = 'tornado': must be one of"),
        ({}, "initial_conditions.type: required key is missing"),
        (
            {"initial_conditions": {"type": "particles", "positions": [[0, 0, 0]], "masses": [1.0, 2.0]}},
            "initial_conditions.masses: has 2 entries, positions has 1",
        ),
        (
            {"initial_conditions": {"type": "particles", "positions": [[0, 0]], "masses": [1.0]}},
            "must be an array of [x, y, z] triples",
        ),
        (
            {"initial_conditions": {"type": "impact"}, "external": {"linear_force": "auto"}},
            'external.linear_force = "auto": only defined',
        ),
        ({"initial_conditions": {"type": "plummer"}, "hydro": 3}, "hydro = 3: must be a table"),
        (
            {"initial_conditions": {"type": "plummer"}, "external": {"slab_gravity": 1.5}},
            "external.slab_gravity = 1.5: not with gravity.enabled = true",
        ),
        (
            {"initial_conditions": {"type": "plummer"}, "external": {"slab_gravity": -1.0}},
            "external.slab_gravity = -1.0: must be >= 0",
        ),
    ],
)
def test_errors_name_key_and_value(raw, message):
    with pytest.raises(SceneError) as error:
        validate(raw)
    assert message in str(error.value)
    assert "\n" not in str(error.value)


def test_override_of_a_non_table_is_an_error():
    with pytest.raises(SceneError):
        apply_overrides({"hydro": 1}, ["hydro.eta=1"])
