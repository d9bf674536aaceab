"""sim.interactive.LiveRun and Simulation.set_parameter: pause, step, resume, parameter
changes between steps (queued, never lost), refused keys, per-step callbacks, stop.

Tiny scenes (a 300-particle toy star, a coarse shock tube) keep each test to seconds."""

from __future__ import annotations

import itertools
import os
import subprocess
import sys
import threading
from pathlib import Path

import numpy as np
import pytest

import sim
from sim.interactive import LiveRun
from sim.runtime_parameters import RUNTIME_PARAMETERS
from sim.scene import SceneError

TOY_STAR = ("scenes/toy_star.toml", {"initial_conditions.particles": 300, "run.t_end": 100.0})
ROOT = Path(__file__).resolve().parents[1]
SOD = ("scenes/verify/sod.toml", {"initial_conditions.spacing": 0.05, "initial_conditions.width": 0.3})


def live(scene=TOY_STAR, **kwargs) -> LiveRun:
    path, overrides = scene
    return LiveRun(path, overrides, serve=kwargs.pop("serve", False), **kwargs)


def test_pause_step_resume_counts():
    run = live(paused=True)
    try:
        assert run.running and run.paused
        run.pause()  # already paused: returns once the thread waits
        assert run.step_count == 0, "a run started paused takes no step"
        report = run.step(3)
        assert run.step_count == 3 and report.step == 3
        run.step()
        assert run.step_count == 4
        run.resume()
        run.pause()
        resumed_to = run.step_count
        assert resumed_to >= 4
        for _ in range(3):  # paused: nothing moves
            threading.Event().wait(0.05)
            assert run.step_count == resumed_to
    finally:
        run.close()
    assert not run.running


def test_step_needs_a_paused_run():
    run = live(paused=True)
    try:
        run.resume()
        with pytest.raises(RuntimeError, match="pause"):
            run.step()
    finally:
        run.close()


def test_runs_to_t_end_and_resumes_when_t_end_is_raised():
    path, overrides = TOY_STAR
    run = LiveRun(path, {**overrides, "run.t_end": 0.05}, serve=False)
    try:
        assert run.wait(timeout=120)
        assert run.simulation.time == pytest.approx(0.05, rel=1e-12), "the last step lands on t_end"
        steps = run.step_count
        run.set("run.t_end", 0.1)
        run.resume()
        assert run.wait(timeout=120)
        assert run.simulation.time == pytest.approx(0.1, rel=1e-12) and run.step_count > steps
    finally:
        run.close()


def _stepped(scene, changes, steps):
    """A Simulation stepped `steps` times with set_parameter(changes) before the first step."""
    path, overrides = scene
    simulation = sim.Simulation(sim.load_scene(path, overrides))
    for key, value in changes:
        simulation.set_parameter(key, value)
    for _ in range(steps):
        simulation.step()
    return simulation.particles("position", "velocity", "internal_energy")


def test_a_live_run_is_the_plain_simulation_bit_for_bit():
    """Stepping in a thread, streaming every frame to the live server, changes nothing."""
    run = live(paused=True, serve=True)
    try:
        run.step(5)
        live_state = run.simulation.particles("position", "velocity", "internal_energy")
    finally:
        run.close()
    plain = _stepped(TOY_STAR, [], 5)
    for name, values in live_state.items():
        np.testing.assert_array_equal(values, plain[name], err_msg=name)


def test_remix_runs_live_as_it_runs_plain_and_keeps_its_own_viscosity():
    """REMIX (the iron/granite interface on the Taichi backend) stepped in the thread and
    streamed to the live server gives the plain simulation's numbers, bit for bit; its
    viscosity is its own, so a change of hydro.viscosity_alpha is one line, and the run
    goes on."""
    scene = ("scenes/verify/interface.toml", {"hydro.scheme": "remix", "initial_conditions.resolution": 6})
    run = live(scene, paused=True, serve=True)
    try:
        run.step(2)
        with pytest.raises(SceneError) as caught:
            run.set("hydro.viscosity_alpha", 0.5)
        assert 'hydro.viscosity_alpha = 0.5: not used by hydro.scheme = "remix"' in str(caught.value)
        assert "\n" not in str(caught.value)
        run.step(2)
        live_state = run.simulation.particles("position", "velocity", "internal_energy")
    finally:
        run.close()
    plain = _stepped(scene, [], 4)
    for name, values in live_state.items():
        np.testing.assert_array_equal(values, plain[name], err_msg=name)


def test_a_queued_change_is_applied_before_the_next_step_and_shows_in_the_result():
    run = live(SOD, paused=True)
    try:
        run.set("hydro.viscosity_alpha", 0.2)  # queued while paused ...
        run.set("hydro.viscosity_alpha", 0.4)  # ... in order: the last one holds
        run.set("hydro.viscosity_beta", 0.8)
        run.step(4)
        assert run.simulation.hydro.viscosity_alpha == 0.4 and run.simulation.hydro.viscosity_beta == 0.8
        assert run.simulation.scene.hydro.viscosity_alpha == 0.4, "the scene records the change"
        live_state = run.simulation.particles("position", "velocity", "internal_energy")
    finally:
        run.close()
    changed = _stepped(SOD, [("hydro.viscosity_alpha", 0.4), ("hydro.viscosity_beta", 0.8)], 4)
    unchanged = _stepped(SOD, [], 4)
    for name, values in live_state.items():
        np.testing.assert_array_equal(values, changed[name], err_msg=name)  # gather-only kernels: bit for bit
    assert not np.array_equal(live_state["internal_energy"], unchanged["internal_energy"]), (
        "the viscosity must change the heating in the shock"
    )


def test_a_change_made_during_a_step_applies_from_the_next_step():
    run = live(SOD, paused=True)
    seen = []

    @run.on_step
    def record(info):
        seen.append((info.step, info.simulation.hydro.viscosity_alpha))
        if info.step == 2:
            run.set("hydro.viscosity_alpha", 0.25)  # from the run's own thread, between steps

    try:
        run.step(4)
    finally:
        run.close()
    assert seen == [(1, 1.0), (2, 1.0), (3, 0.25), (4, 0.25)]


def test_keys_that_cannot_change_are_refused_with_one_line_naming_them():
    run = live(paused=True)
    try:
        for key, value, words in [
            ("hydro.kernel", "cubic_spline", "compiled"),
            ("initial_conditions.particles", 1000, "initial conditions"),
            ("run.precision", "f32", "precision"),
            ("gravity.quadrupole", False, "compiled"),
        ]:
            with pytest.raises(SceneError) as caught:
                run.set(key, value)
            message = str(caught.value)
            assert message.startswith(f"{key}: cannot change during a run") and words in message
            assert "\n" not in message and "hydro.viscosity_alpha" in message  # names what can change
        with pytest.raises(SceneError, match="did you mean 'viscosity_alpha'"):
            run.set("hydro.viscosity_alfa", 0.5)
        with pytest.raises(SceneError, match=r"hydro.viscosity_alpha = -1.0: must be >= 0"):
            run.set("hydro.viscosity_alpha", -1.0)
        with pytest.raises(SceneError, match="must be a number"):
            run.set("timestep.cfl", "fast")
        run.step()
        assert run.simulation.hydro.viscosity_alpha == 1.0, "a refused change leaves the run as it was"
    finally:
        run.close()


def test_every_runtime_parameter_is_a_scene_key_and_accepted():
    run = live(paused=True)
    try:
        for key in RUNTIME_PARAMETERS:
            section, name = key.split(".")
            run.set(key, getattr(getattr(run.scene, section), name))  # the value it has: accepted
        run.step()
    finally:
        run.close()


def test_callbacks_are_called_once_per_step_in_order():
    run = live(paused=True)
    first, second = [], []
    run.on_step(lambda info: first.append(info.step))
    run.on_step(lambda info: second.append((info.step, info.time, info.diagnostics["E_tot"])))
    try:
        run.step(5)
        run.resume()
        run.pause()
        total = run.step_count
    finally:
        run.close()
    assert first == list(range(1, total + 1))
    assert [s for s, _, _ in second] == first
    times = [t for _, t, _ in second]
    assert all(b > a for a, b in itertools.pairwise(times)), "simulated time increases step by step"
    assert all(np.isfinite(e) for _, _, e in second)


def test_stop_ends_the_thread():
    run = live()
    try:
        assert run.running and not run.paused
        run.stop()
        assert not run.running
        steps = run.step_count
        assert run.wait(timeout=1)
        threading.Event().wait(0.1)
        assert run.step_count == steps, "a stopped run takes no more steps"
    finally:
        run.close()
    with pytest.raises(RuntimeError, match="closed"):
        run.resume()


def test_an_error_in_a_callback_ends_the_run_and_wait_raises_it():
    run = live()

    def broken(info):
        if info.step == 2:
            raise ValueError("broken callback")

    run.on_step(broken)
    try:
        with pytest.raises(ValueError, match="broken callback"):
            run.wait(timeout=120)
        assert not run.running and run.step_count == 2
    finally:
        run.close()


def test_the_live_server_is_on_localhost():
    run = live(paused=True, serve=True)
    try:
        assert run.server_uri.startswith("rerun+http://127.0.0.1:")
        assert not run.server_uri.split(":")[-1].startswith("0/"), "a real port, not 0"
        run.step(2)
    finally:
        run.close()


def test_set_parameter_recomputes_the_time_step():
    path, overrides = SOD
    simulation = sim.Simulation(sim.load_scene(path, overrides))
    before = simulation.dt
    simulation.set_parameter("timestep.dt_max", 0.25 * before)
    assert simulation.dt == 0.25 * before
    simulation.set_parameter("timestep.dt_max", float("inf"))
    assert simulation.dt == before
    simulation.set_parameter("timestep.cfl", 0.5 * simulation.scene.timestep.cfl)
    assert simulation.dt < before


def test_damping_adds_the_external_stage_to_a_scene_without_one():
    """The shock tube starts at rest, so damping switched on before the first step gives the
    run that had it in its scene from the start, bit for bit."""
    path, overrides = SOD
    simulation = sim.Simulation(sim.load_scene(path, overrides))
    assert "external" not in simulation.stages
    simulation.set_parameter("external.damping", 2.0)
    assert "external" in simulation.stages and simulation.external.damping == 2.0
    damped_from_the_start = sim.Simulation(sim.load_scene(path, {**overrides, "external.damping": 2.0}))
    undamped = sim.Simulation(sim.load_scene(path, overrides))
    for run in (simulation, damped_from_the_start, undamped):
        for _ in range(3):
            run.step()
    velocity = simulation.particles("velocity")["velocity"]
    np.testing.assert_array_equal(velocity, damped_from_the_start.particles("velocity")["velocity"])
    assert not np.array_equal(velocity, undamped.particles("velocity")["velocity"])


OFFLINE_VIEWER_CHECK = r"""
import socket
import urllib.parse
import urllib.request
from pathlib import Path

from sim.interactive import notebook_viewer

viewer = notebook_viewer("rerun+http://127.0.0.1:9/proxy")  # no server needed to build the widget
import rerun_notebook

url = viewer._viewer._esm
host = urllib.parse.urlsplit(url).hostname
assert url.startswith("http://") and url.endswith("/widget.js"), url
assert socket.gethostbyname(host) == "127.0.0.1", (url, socket.gethostbyname(host))
direct = urllib.request.build_opener(urllib.request.ProxyHandler({}))  # never through a proxy
with direct.open(url, timeout=10) as reply:
    assert reply.status == 200 and reply.headers["Content-Type"] == "text/javascript", reply.headers
    code = reply.read()
    assert code and code == Path(rerun_notebook.WIDGET_PATH).read_bytes()
wasm = urllib.request.Request(url.replace("widget.js", "re_viewer_bg.wasm"), method="HEAD")
with direct.open(wasm, timeout=10) as reply:  # the viewer's code, fetched beside the widget
    assert reply.status == 200 and reply.headers["Content-Type"] == "application/wasm", reply.headers
print("offline viewer ok", url)
"""

LATE_SETTING_CHECK = r"""
import itertools
import os
os.environ.pop("RERUN_NOTEBOOK_ASSET", None)
import rerun_notebook  # reads the setting now: the widget would come from app.rerun.io
from sim.interactive import use_local_viewer_assets
try:
    use_local_viewer_assets()
except RuntimeError as error:
    print("refused:", error)
else:
    raise SystemExit("a setting made after rerun.notebook was imported must be refused")
"""


def _python(code: str) -> subprocess.CompletedProcess:
    environment = {k: v for k, v in os.environ.items() if k != "RERUN_NOTEBOOK_ASSET"}
    return subprocess.run(
        [sys.executable, "-c", code],
        check=False,
        capture_output=True,
        text=True,
        timeout=120,
        env=environment,
        cwd=ROOT,
    )


def test_the_notebook_viewer_serves_its_code_from_localhost():
    pytest.importorskip("rerun_notebook", reason="the [notebook] extra is not installed")
    result = _python(OFFLINE_VIEWER_CHECK)
    assert result.returncode == 0, result.stderr[-2000:]
    assert "offline viewer ok http://" in result.stdout


def test_the_local_viewer_setting_is_refused_after_rerun_notebook_was_imported():
    pytest.importorskip("rerun_notebook", reason="the [notebook] extra is not installed")
    result = _python(LATE_SETTING_CHECK)
    assert result.returncode == 0, result.stderr[-2000:]
    assert "refused: rerun.notebook was imported before RERUN_NOTEBOOK_ASSET = serve-local" in result.stdout


def test_a_slider_panel_reruns_its_function_with_every_controls_value():
    widgets = pytest.importorskip("ipywidgets", reason="the [notebook] extra is not installed")
    from sim.interactive import slider_panel

    calls = []
    controls = {
        "alpha": widgets.FloatSlider(value=1.0, min=0.0, max=3.0),
        "kernel": widgets.Dropdown(options=["wendland_c2", "cubic_spline"], value="wendland_c2"),
    }
    panel = slider_panel(lambda **values: calls.append(values), controls, rows=[["alpha"], ["kernel"]])
    assert calls == [], "nothing runs until a control moves"
    controls["alpha"].value = 0.5
    controls["kernel"].value = "cubic_spline"
    assert calls == [{"alpha": 0.5, "kernel": "wendland_c2"}, {"alpha": 0.5, "kernel": "cubic_spline"}]
    rows, output = panel.children[:-1], panel.children[-1]
    assert [list(row.children) for row in rows] == [[controls["alpha"]], [controls["kernel"]]]
    assert isinstance(output, widgets.Output)
    with pytest.raises(ValueError, match="must name each control once"):
        slider_panel(print, controls, rows=[["alpha"]])
