"""Interactive runs: a simulation stepped in a background thread that a notebook (or any
program) pauses, steps, resumes and changes between steps, watched live in Rerun.

    from sim.interactive import LiveRun, notebook_viewer

    run = LiveRun("scenes/toy_star.toml", {"initial_conditions.particles": 500}, paused=True)
    notebook_viewer(run)                  # the embedded Rerun viewer, fed live by the run
    run.on_step(lambda info: print(info.step, info.diagnostics["E_tot"]))
    run.set("hydro.viscosity_alpha", 0.5) # queued: applied before the next step
    run.step(3)                           # three steps while paused
    run.resume(); run.wait()              # on to run.t_end

What can change between steps (``set``): the keys of
``sim.runtime_parameters.RUNTIME_PARAMETERS``: the artificial viscosity alpha and beta, the
opening angle theta, the external damping, the time-step controls (cfl,
acceleration_factor, dt_max) and where the run stops (run.t_end, run.max_steps).  Every
backend takes these as plain arguments of its kernels on every call, so a new value needs
no recompilation.  Everything else is refused with one line naming the key and why it is
fixed: the kernel, the Balsara switch and the multipole order are compiled into the
backends' kernels; the resolution, the particle count, the impact speed and every other
initial condition build the particles; precision and backend own the arrays.  For those,
build a new LiveRun (the notebooks re-run on change).

A change is queued and applied by the run's own thread between two steps, in the order
the changes were made: one made while paused, or before the viewer has loaded, or while a
step is being computed, is applied before the next step and never lost.  ``set`` checks
the key and value at once (SceneError in the caller's thread).

Callbacks (``on_step``) run in the run's thread after every step (not the initial state),
with a StepInfo; while they run the simulation is between steps, so they may read
``info.simulation.particles(...)``.  Read ``run.simulation`` from elsewhere only while the
run is paused or ended.  An exception in a step or a callback ends the run; ``wait()``
raises it.

Sliders: ``slider_panel(function, controls)`` re-runs ``function(**values)`` when a
control (an ipywidgets slider or dropdown, from the [notebook] extra) is moved, its prints
and plots shown under the controls; the notebooks re-run their lessons this way.

Notebook viewer offline: ``notebook_viewer`` (and ``use_local_viewer_assets``) set
``RERUN_NOTEBOOK_ASSET=serve-local`` before ``rerun.notebook`` is imported, so the widget
loads its JavaScript from a server on 127.0.0.1 in this process instead of the internet.
"""

from __future__ import annotations

import os
import threading
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .eos.materials import material_name
from .runner import log_frame
from .runtime_parameters import RUNTIME_PARAMETERS
from .scene import Scene, apply_overrides, load_scene, validate
from .simulation import Simulation, StepReport

NOTEBOOK_ASSET_VARIABLE = "RERUN_NOTEBOOK_ASSET"
LOCAL_ASSETS = "serve-local"

__all__ = ["RUNTIME_PARAMETERS", "LiveRun", "StepInfo", "notebook_viewer", "slider_panel", "use_local_viewer_assets"]


@dataclass(frozen=True)
class StepInfo:
    """What a step callback receives: the step's report, the conservation diagnostics after
    it, and the simulation (between steps while the callback runs)."""

    report: StepReport
    diagnostics: dict[str, float]
    simulation: Simulation

    @property
    def step(self) -> int:
        return self.report.step

    @property
    def time(self) -> float:
        return self.report.time


def build_scene(scene: Scene | str | Path, overrides: dict | list[str] | None = None) -> Scene:
    """A scene file's path or a loaded Scene, with overrides ({'hydro.eta': 1.3}) applied."""
    if isinstance(scene, Scene):
        return validate(apply_overrides(scene.to_dict(), overrides), scene.source) if overrides else scene
    return load_scene(scene, overrides)


class LiveRun:
    """A Simulation stepped by a thread of its own, with pause / step / set / resume and
    per-step callbacks, streaming to a live Rerun server (see the module docstring).

    scene: a path or a Scene; overrides: {'section.key': value}.  serve: host a Rerun gRPC
    server on 127.0.0.1 (``server_uri``) and log every step to it (particles every
    ``record_every``-th step).  paused: start paused (nothing is stepped until step() or
    resume()); otherwise the thread starts stepping at once.  log: a function of one line
    for the simulation's log.  The Simulation is built in the caller's thread, so a bad
    scene raises there."""

    def __init__(
        self,
        scene: Scene | str | Path,
        overrides: dict | list[str] | None = None,
        *,
        serve: bool = True,
        record_every: int = 1,
        paused: bool = False,
        log: Callable[[str], None] | None = None,
    ):
        if record_every < 1:
            raise ValueError(f"record_every = {record_every}: must be >= 1")
        self.scene = build_scene(scene, overrides)
        self.simulation = Simulation(self.scene, log=log)
        self.record_every = record_every
        self.recording = None
        if serve:
            from viewer import Recording

            units = self.simulation.units
            self.recording = Recording(
                None,
                serve_port=0,
                recording_name=self.scene.scene.name,
                time_unit_s=units.time_s,
                duration=self.scene.run.t_end,
                density_label="density [kg/m^3]",
                density_scale=units.density_si,
            )
            self._log_initial_state()
        self.last_report: StepReport | None = None
        self.error: BaseException | None = None
        self._callbacks: list[Callable[[StepInfo], None]] = []
        self._changes: list[tuple[str, object]] = []
        self._condition = threading.Condition()
        self._paused = paused
        self._pending_steps = 0
        self._stopping = False
        self._idle = False  # the thread is waiting between steps
        self._closed = False
        self._thread: threading.Thread | None = None
        self._start_thread()

    # -- the public controls -------------------------------------------------------------
    @property
    def server_uri(self) -> str | None:
        """The URI of the run's Rerun server (for ``rerun URI`` or the notebook viewer)."""
        return None if self.recording is None else self.recording.server_uri

    @property
    def running(self) -> bool:
        """The run's thread is alive (stepping, paused or between steps)."""
        return self._thread is not None and self._thread.is_alive()

    @property
    def paused(self) -> bool:
        return self._paused

    @property
    def step_count(self) -> int:
        return self.simulation.step_count

    def pause(self, wait: bool = True) -> None:
        """Stop stepping after the step under way; with wait, return once it is done."""
        with self._condition:
            self._paused = True
            self._condition.notify_all()
            if wait:
                self._condition.wait_for(lambda: self._idle or not self.running)

    def resume(self) -> None:
        """Go on stepping (to run.t_end); restarts a run that had ended, e.g. after
        run.t_end was raised."""
        self._check_open()
        with self._condition:
            self._paused = False
            self._condition.notify_all()
        if not self.running and self.error is None:
            self._start_thread()

    def step(self, n: int = 1, wait: bool = True) -> StepReport | None:
        """Take n steps while paused (each of the adaptive dt, ignoring run.t_end); with wait,
        return the last step's report once they are done."""
        self._check_open()
        if n < 1:
            raise ValueError(f"step(n = {n}): n must be >= 1")
        if not self._paused:
            raise RuntimeError("step() steps a paused run: call pause() first")
        if not self.running:
            self._start_thread()
        with self._condition:
            self._pending_steps += n
            self._condition.notify_all()
            if wait:
                self._condition.wait_for(lambda: (self._pending_steps == 0 and self._idle) or not self.running)
        self._raise_error()
        return self.last_report

    def set(self, key: str, value) -> None:
        """Queue a change of one parameter ('hydro.viscosity_alpha', 0.5), applied between
        steps in the order given.  The key and value are checked now: SceneError for a key
        that cannot change during a run, an unknown key or a bad value."""
        self._check_open()
        with self._condition:
            value = self.simulation.check_parameter(key, value)
            self._changes.append((key, value))
            self._condition.notify_all()
        if not self.running:  # nothing steps: apply it now
            with self._condition:
                self._apply_changes()

    def on_step(self, callback: Callable[[StepInfo], None]) -> Callable[[StepInfo], None]:
        """Call callback(StepInfo) after every step, in the run's thread (usable as a decorator)."""
        with self._condition:
            self._callbacks.append(callback)
        return callback

    def wait(self, timeout: float | None = None) -> bool:
        """Block until the thread ends (run.t_end or run.max_steps reached, or stop());
        True if it has ended.  A paused run does not end: wait() on it waits for resume()
        or stop() from another thread (or the timeout).  Raises the error that ended it."""
        thread = self._thread
        if thread is not None:
            thread.join(timeout)
        self._raise_error()
        return not self.running

    def stop(self) -> None:
        """End the thread after the step under way.  The Rerun server keeps serving what
        was logged until close()."""
        with self._condition:
            self._stopping = True
            self._condition.notify_all()
        if self._thread is not None and self._thread is not threading.current_thread():
            self._thread.join()
        with self._condition:
            self._stopping = False

    def close(self) -> None:
        """stop() and close the recording (the server stops).  Calling it again does nothing."""
        if self._closed:
            return
        self.stop()
        self._closed = True
        if self.recording is not None:
            self.recording.close()

    def __enter__(self) -> LiveRun:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    # -- the run's thread ----------------------------------------------------------------
    def _start_thread(self) -> None:
        self._thread = threading.Thread(target=self._work, name=f"LiveRun {self.scene.scene.name}", daemon=True)
        self._idle = False
        self._thread.start()

    def _at_end(self) -> bool:
        run = self.simulation.scene.run
        return self.simulation.time >= run.t_end * (1.0 - 1e-12) or self.simulation.step_count >= run.max_steps

    def _work(self) -> None:
        try:
            while True:
                with self._condition:
                    while True:
                        self._apply_changes()
                        if self._stopping:
                            return
                        if self._pending_steps > 0:
                            self._pending_steps -= 1
                            explicit = True
                            break
                        if not self._paused:
                            if self._at_end():
                                return
                            explicit = False
                            break
                        self._idle = True
                        self._condition.notify_all()
                        self._condition.wait()
                    self._idle = False
                    callbacks = list(self._callbacks)
                self._advance(explicit, callbacks)
                with self._condition:
                    self._condition.notify_all()
        except BaseException as error:  # noqa: BLE001 - kept for wait() to raise in the caller's thread
            self.error = error
            self.simulation.log(f"the live run stopped: {type(error).__name__}: {error}")
        finally:
            with self._condition:
                self._idle = False
                self._pending_steps = 0
                self._condition.notify_all()

    def _apply_changes(self) -> None:
        """Apply the queued changes (the condition's lock is held, between steps)."""
        changes, self._changes = self._changes, []
        for key, value in changes:
            self.simulation.set_parameter(key, value)

    def _advance(self, explicit: bool, callbacks) -> None:
        simulation = self.simulation
        dt = simulation.dt
        if not explicit:  # land the last step on t_end
            dt = min(dt, simulation.scene.run.t_end - simulation.time)
        report = simulation.step(dt)
        self.last_report = report
        diagnostics = simulation.diagnostics()
        if self.recording is not None:
            self.recording.log_statistics(report.step, report.time, {**diagnostics, "dt": report.dt})
            if report.step % self.record_every == 0 or self._at_end():
                log_frame(self.recording, simulation, report.step)
        info = StepInfo(report, diagnostics, simulation)
        for callback in callbacks:
            callback(info)

    def _log_initial_state(self) -> None:
        simulation = self.simulation
        ids = simulation.particles("material_id")["material_id"]
        self.recording.log_materials(ids, {int(i): material_name(i) for i in np.unique(ids)})
        self.recording.log_statistics(simulation.step_count, simulation.time, {**simulation.diagnostics(), "dt": 0.0})
        log_frame(self.recording, simulation, simulation.step_count)

    def _check_open(self) -> None:
        if self._closed:
            raise RuntimeError("the live run is closed")

    def _raise_error(self) -> None:
        if self.error is not None:
            raise self.error


# -- the notebook viewer -------------------------------------------------------------------
def use_local_viewer_assets() -> None:
    """Have the notebook viewer load its code from this machine (a server on 127.0.0.1 in
    this process) rather than the internet.  rerun.notebook reads the setting when it is
    imported, so this must run first; it raises if rerun.notebook was already imported
    with another setting."""
    import sys

    if "rerun_notebook" in sys.modules and os.environ.get(NOTEBOOK_ASSET_VARIABLE) != LOCAL_ASSETS:
        raise RuntimeError(
            f"rerun.notebook was imported before {NOTEBOOK_ASSET_VARIABLE} = {LOCAL_ASSETS} was set: "
            "restart the kernel and call use_local_viewer_assets() (or notebook_viewer) first"
        )
    os.environ[NOTEBOOK_ASSET_VARIABLE] = LOCAL_ASSETS


def notebook_viewer(source: LiveRun | str, *, width: int | str = "auto", height: int = 480):
    """The embedded Rerun viewer (rerun.notebook.Viewer, from the [notebook] extra) opened
    on a LiveRun's server (or a server URI), with its code served locally (offline)."""
    use_local_viewer_assets()
    import rerun.notebook

    uri = source.server_uri if isinstance(source, LiveRun) else source
    if uri is None:
        raise ValueError("the live run has no server: build it with serve=True")
    return rerun.notebook.Viewer(url=uri, width=width, height=height)


# -- sliders -------------------------------------------------------------------------------
def slider_panel(function: Callable[..., object], controls: dict, rows: list[list[str]] | None = None):
    """The controls (ipywidgets widgets by keyword name, from the [notebook] extra) laid out
    in ``rows`` of names (one row by default) above an output area; moving one calls
    ``function(**{name: control.value})`` and shows what it prints and plots there, the
    previous call's output cleared.  Nothing runs until a control moves (headless, nothing
    does), so a notebook calls its function once itself for the default setting."""
    import ipywidgets as widgets

    rows = rows if rows is not None else [list(controls)]
    placed = [name for row in rows for name in row]
    if sorted(placed) != sorted(controls):
        raise ValueError(f"rows {rows} must name each control once: {sorted(controls)}")
    output = widgets.Output()

    def rerun(_change) -> None:
        with output:
            output.clear_output(wait=True)
            function(**{name: control.value for name, control in controls.items()})

    for control in controls.values():
        control.observe(rerun, names="value")
    return widgets.VBox([widgets.HBox([controls[name] for name in row]) for row in rows] + [output])
