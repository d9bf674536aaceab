"""Screenshots of a recording as a person sees it: in the native Rerun viewer run headless
(no window, no display), or in the web viewer in headless Chromium, both offline on 127.0.0.1.

    python -m viewer.screenshots out/rocky/recording.rrd --steps 0 300 1000 --out docs/
    python -m viewer.screenshots out/rocky/recording.rrd --web --steps 0 280 --out docs/

The native viewer (``rerun --headless``) renders offscreen with whatever Vulkan adapter it
finds; on a machine without a GPU that is Mesa's software rasteriser (Debian:
``mesa-vulkan-drivers``). The SDK's ViewerClient opens the recording in it, moves the time
cursor and saves PNGs. The web viewer is the one the rerun executable hosts itself
(``--serve-web``: its code comes from the executable, not the internet); Chromium renders it
with its software WebGL (SwiftShader); the page is captured once the viewer has loaded and
its frame has settled, at the recording's end (the page plays it) or, with steps, with the
time cursor moved to each (through the viewer-control handle of the page).
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from pathlib import Path

WINDOW_SIZE = "1600x900"
START_TIMEOUT_S = 60.0
NOTICES_S = 6.0


class ViewerUnavailable(RuntimeError):
    """No headless viewer could start here (no rerun executable, or no graphics adapter)."""


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def rerun_executable() -> str:
    """The rerun CLI beside this Python (a virtual environment's), else on PATH."""
    beside = Path(sys.executable).parent / "rerun"
    found = str(beside) if beside.exists() else shutil.which("rerun")
    if found is None:
        raise ViewerUnavailable("no rerun executable beside this Python or on PATH (pip install rerun-sdk)")
    return found


@contextmanager
def headless_viewer(window_size: str = WINDOW_SIZE) -> Iterator:
    """A headless native viewer bound to 127.0.0.1 on a free port, as a connected
    rerun.experimental.ViewerClient; the viewer is stopped on exit."""
    from rerun.experimental import ViewerClient

    port = _free_port()
    command = [rerun_executable(), "--headless", "--bind", "127.0.0.1", "--port", str(port)]
    command += ["--window-size", window_size, "--hide-welcome-screen"]
    with tempfile.TemporaryFile("w+") as log:
        process = subprocess.Popen(command, stdout=log, stderr=subprocess.STDOUT, start_new_session=True)
        try:
            _wait_listening(process, port, log)
            yield ViewerClient.connect(f"rerun+http://127.0.0.1:{port}/proxy")
        finally:
            _stop(process)


def screenshots(
    recording: Path, steps: Sequence[int], out_dir: Path, *, stem: str = "viewer", views: Sequence[str] = ()
) -> dict[tuple[str, int], Path]:
    """PNGs of ``recording`` at each step of ``steps``: the whole window
    (``{stem}_step{N}.png``, key ("window", N)) and each view named in ``views``
    (``{stem}_{view}_step{N}.png``, key (view name, N)); a view must be on screen (the
    front tab of its panel)."""
    out_dir.mkdir(parents=True, exist_ok=True)
    written = {}
    with headless_viewer() as client:
        client.open(str(Path(recording).resolve()))
        ids = _wait_for_views(client)
        time.sleep(NOTICES_S)  # the viewer's start-up notices cover the top right until they fade
        missing = [name for name in views if name not in ids]
        if missing:
            raise ValueError(f"no view named {missing[0]!r} in {recording} (views: {', '.join(sorted(ids))})")
        for step in steps:
            client.set_time(timeline="step", sequence=int(step), play_state="paused")
            time.sleep(0.5)  # let the viewer settle on the new time before it renders
            path = out_dir / f"{stem}_step{step}.png"
            client.save_screenshot(str(path))
            written["window", step] = path
            for name in views:
                path = out_dir / f"{stem}_{_slug(name)}_step{step}.png"
                try:
                    client.save_screenshot(str(path), view_id=ids[name])
                except ConnectionError:  # the viewer renders only the views on screen
                    raise ValueError(f"view {name!r} is not on screen (a tab behind another?)") from None
                written[name, step] = path
    return written


def _wait_for_views(client, timeout_s: float = 60.0) -> dict[str, str]:
    """The views once the recording has loaded and its blueprint is applied."""
    deadline = time.monotonic() + timeout_s
    while True:
        state = client.get_state()
        if state.views and not state.loading:
            return {view.name: view.view_id for view in state.views}
        if time.monotonic() > deadline:
            raise ViewerUnavailable(f"the recording did not load within {timeout_s:g} s")
        time.sleep(0.2)


def _slug(name: str) -> str:
    return "".join(c if c.isalnum() else "_" for c in name.lower()).strip("_")


CHROMIUM_NAMES = ("chromium", "chromium-browser", "google-chrome")
WEB_LOAD_TIMEOUT_S = 420.0
"""How long the web viewer may take to load, in real time. Its code is a large WebAssembly
bundle that Chromium compiles before the first frame: seconds on an idle machine, minutes
on two cores shared with a test run."""
WEB_POLL_S = 2.0
WEB_SETTLE_S = 20.0
"""Once loaded, the page is captured when two polls in a row show the same frame, or after
this long loaded if it keeps changing."""


def chromium_executable() -> str:
    for name in CHROMIUM_NAMES:
        found = shutil.which(name)
        if found:
            return found
    raise ViewerUnavailable(
        f"no Chromium on PATH (looked for {', '.join(CHROMIUM_NAMES)}; Debian: apt install chromium)"
    )


def still_loading(png: bytes) -> bool:
    """Whether a screenshot shows the web viewer's loading screen (or a blank page): two
    colours (its bar and its background) nearly everywhere; the viewer itself has panels,
    text and points."""
    import io

    import numpy as np
    from PIL import Image

    pixels = np.asarray(Image.open(io.BytesIO(png)).convert("RGB")).reshape(-1, 3)
    _, counts = np.unique(pixels, axis=0, return_counts=True)
    return np.sort(counts)[-2:].sum() > 0.97 * len(pixels)


_ON_FDS_3_AND_4 = """
import fcntl, os, sys
ends = [int(fd) for fd in sys.argv[1:3]]
high = [fcntl.fcntl(fd, fcntl.F_DUPFD, 10) for fd in ends]
for fd in ends:
    os.close(fd)
for target, fd in zip((3, 4), high):
    os.dup2(fd, target)
    os.close(fd)
os.execvp(sys.argv[3], sys.argv[3:])
"""


class _DevTools:
    """Chromium driven over its DevTools protocol on a pipe (``--remote-debugging-pipe``: it
    reads commands on its fd 3 and answers on its fd 4, each message JSON ended by a NUL), so
    the page can be watched in real time with nothing but the standard library."""

    def __init__(self, browser: str, arguments: list[str]) -> None:
        commands_read, self._commands = os.pipe()
        self._answers, answers_write = os.pipe()
        # A small Python puts the two pipe ends on fds 3 and 4 and execs Chromium (a shell's
        # redirections clash when a pipe end is already 3 or 4; preexec_fn is unsafe with threads).
        self.process = subprocess.Popen(
            [sys.executable, "-c", _ON_FDS_3_AND_4, str(commands_read), str(answers_write)]
            + [browser, "--remote-debugging-pipe", *arguments],
            pass_fds=(commands_read, answers_write),
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
            start_new_session=True,
        )
        os.close(commands_read)
        os.close(answers_write)
        self._next_id, self._buffer = 0, b""

    def call(self, method: str, params: dict | None = None, session: str | None = None, timeout_s: float = 60.0):
        """Send one command and return its result, skipping the events that arrive before it."""
        import json
        import select

        self._next_id += 1
        message = {"id": self._next_id, "method": method, "params": params or {}}
        if session:
            message["sessionId"] = session
        os.write(self._commands, json.dumps(message).encode() + b"\0")
        deadline = time.monotonic() + timeout_s
        while True:
            while b"\0" in self._buffer:
                raw, self._buffer = self._buffer.split(b"\0", 1)
                answer = json.loads(raw)
                if answer.get("id") == self._next_id:
                    if "error" in answer:
                        raise ViewerUnavailable(f"Chromium: {method}: {answer['error'].get('message')}")
                    return answer.get("result", {})
            left = deadline - time.monotonic()
            if left <= 0 or not select.select([self._answers], [], [], left)[0]:
                raise ViewerUnavailable(f"Chromium did not answer {method} within {timeout_s:g} s")
            chunk = os.read(self._answers, 1 << 20)
            if not chunk:
                raise ViewerUnavailable(f"Chromium exited ({self.process.poll()}) before answering {method}")
            self._buffer += chunk

    def close(self) -> None:
        for fd in (self._commands, self._answers):
            try:
                os.close(fd)
            except OSError:
                pass
        _stop(self.process)


def web_screenshots(
    recording: Path, steps: Sequence[int], out_dir: Path, *, stem: str = "viewer", window_size: str = WINDOW_SIZE
) -> dict[int | None, Path]:
    """PNGs of the web viewer showing ``recording``, from headless Chromium with no network
    beyond 127.0.0.1, each captured once its frame has settled: at each step of ``steps``
    (``{stem}_web_step{N}.png``, key N; the time cursor moved and the playback paused), or
    with no steps at the recording's end (``{stem}_web.png``, key None: the page plays it).
    Needs Pillow (to tell a loading screen from the viewer)."""
    out_dir.mkdir(parents=True, exist_ok=True)
    written = {}
    with _web_viewer_page(recording, window_size) as page:
        if not steps:
            written[None] = page.settled_screenshot(out_dir / f"{stem}_web.png")
        for step in steps:
            page.set_step(int(step))
            written[int(step)] = page.settled_screenshot(out_dir / f"{stem}_web_step{step}.png")
    return written


def _protobuf_varint(value: int) -> bytes:
    out = bytearray()
    while True:
        byte, value = value & 0x7F, value >> 7
        out.append(byte | (0x80 if value else 0))
        if not value:
            return bytes(out)


def _protobuf_message(field: int, payload: bytes) -> bytes:
    """One length-delimited field (wire type 2) of a protobuf message."""
    return _protobuf_varint(field << 3 | 2) + _protobuf_varint(len(payload)) + payload


def set_time_request(timeline: str, sequence: int) -> bytes:
    """A rerun.viewer_control.v1alpha1.ViewerControlRequest, encoded, that moves the time
    cursor to ``sequence`` on ``timeline`` and pauses: set_time_cursor (field 6), a
    SetTimeCursorRequest of timeline (2, a Timeline: name 1), time (3, a TimelineTime:
    time 1) and play_state (5, PAUSED = 1). The field numbers are those of the viewer the
    pinned rerun-sdk serves (its notebook bundle carries the same schema); the Python
    ViewerClient speaks to native viewers only, and the page takes these bytes directly."""
    time_field = _protobuf_varint(1 << 3) + _protobuf_varint(sequence)
    request = _protobuf_message(2, _protobuf_message(1, timeline.encode())) + _protobuf_message(3, time_field)
    request += _protobuf_varint(5 << 3) + _protobuf_varint(1)
    return _protobuf_message(6, request)


class _WebPage:
    """The web viewer's page in Chromium: captured when settled, its time cursor moved."""

    def __init__(self, chromium: _DevTools, session: str) -> None:
        self.chromium, self.session = chromium, session

    def screenshot(self) -> bytes:
        import base64

        reply = self.chromium.call("Page.captureScreenshot", {"format": "png"}, self.session)
        return base64.b64decode(reply["data"])

    def wait_until_loaded(self) -> None:
        started = time.monotonic()
        while still_loading(self.screenshot()):
            if time.monotonic() - started > WEB_LOAD_TIMEOUT_S:
                raise ViewerUnavailable(f"the web viewer was still loading after {WEB_LOAD_TIMEOUT_S:g} s")
            time.sleep(WEB_POLL_S)

    def settled_screenshot(self, path: Path) -> Path:
        """Writes the page to ``path`` once two polls in a row show the same frame (or
        after WEB_SETTLE_S if it keeps changing)."""
        started, previous = time.monotonic(), None
        while True:
            png = self.screenshot()
            if png == previous or time.monotonic() - started > WEB_SETTLE_S:
                path.write_bytes(png)
                return path
            previous = png
            time.sleep(WEB_POLL_S)

    def set_step(self, step: int) -> None:
        """Moves the viewer's time cursor to ``step`` on the step timeline and pauses, through
        the viewer-control handle the page's WebAssembly exposes. A page that shows the
        viewer may still be receiving the recording (it refuses: no timelines yet), so the
        request is repeated until WEB_LOAD_TIMEOUT_S; then ValueError with its last answer."""
        request = ",".join(map(str, set_time_request("step", step)))
        expression = f"window._handle.viewer_control(new Uint8Array([{request}])).then(r => Array.from(r))"
        # The reply is a SetTimeCursorResponse whose last field is time (4): a TimelineTime of
        # one varint, left out when it is 0 (proto3 writes no default values).
        tail = _protobuf_message(4, _protobuf_varint(1 << 3) + _protobuf_varint(step) if step else b"")
        started = time.monotonic()
        while True:
            reply = self.chromium.call(
                "Runtime.evaluate",
                {"expression": expression, "returnByValue": True, "awaitPromise": True},
                self.session,
            )
            if "exceptionDetails" in reply:
                detail = reply["exceptionDetails"].get("exception", {}).get("description", reply["exceptionDetails"])
                problem = f"the web viewer refused step {step}: {str(detail).splitlines()[0]}"
            else:
                answer = bytes(reply["result"]["value"])
                if answer.endswith(tail):
                    return
                problem = f"the web viewer did not move to step {step} (its answer: {answer.hex()})"
            if time.monotonic() - started > WEB_LOAD_TIMEOUT_S:
                raise ValueError(problem)
            time.sleep(WEB_POLL_S)


@contextmanager
def _web_viewer_page(recording: Path, window_size: str) -> Iterator[_WebPage]:
    """The rerun executable serving ``recording`` and its web viewer on 127.0.0.1, opened in
    headless Chromium (offline) and loaded; both stopped on exit."""
    from urllib.parse import quote

    browser = chromium_executable()
    web_port, grpc_port = _free_port(), _free_port()
    serve = [rerun_executable(), "--serve-web", "--bind", "127.0.0.1", "--web-viewer-port", str(web_port)]
    serve += ["--port", str(grpc_port), str(Path(recording).resolve())]
    url = f"http://127.0.0.1:{web_port}/?url=" + quote(f"rerun+http://127.0.0.1:{grpc_port}/proxy", safe="")
    width, height = (int(n) for n in window_size.split("x"))
    with tempfile.TemporaryFile("w+") as log, tempfile.TemporaryDirectory() as profile:
        server = subprocess.Popen(serve, stdout=log, stderr=subprocess.STDOUT, start_new_session=True)
        chromium = None
        try:
            _wait_listening(server, web_port, log)
            arguments = ["--headless=new", "--no-sandbox", "--no-first-run", f"--user-data-dir={profile}"]
            # Anything but 127.0.0.1 (never proxied) goes to a dead loopback port: offline.
            arguments += ["--use-angle=swiftshader", "--enable-unsafe-swiftshader", "--proxy-server=127.0.0.1:9"]
            arguments += ["--disable-background-networking", "--disable-component-update"]
            arguments += [f"--window-size={width},{height}"]
            chromium = _DevTools(browser, arguments)
            target = chromium.call("Target.createTarget", {"url": url})
            session = chromium.call("Target.attachToTarget", {"targetId": target["targetId"], "flatten": True})
            session = session["sessionId"]
            metrics = {"width": width, "height": height, "deviceScaleFactor": 1, "mobile": False}
            chromium.call("Emulation.setDeviceMetricsOverride", metrics, session)
            page = _WebPage(chromium, session)
            page.wait_until_loaded()
            yield page
        finally:
            if chromium is not None:
                chromium.close()
            _stop(server)


def _wait_listening(process: subprocess.Popen, port: int, log) -> None:
    """Until ``process`` listens on 127.0.0.1:port; ViewerUnavailable if it exits or times out."""
    deadline = time.monotonic() + START_TIMEOUT_S
    while True:
        if process.poll() is not None:
            log.seek(0)
            lines = [line for line in log.read().splitlines() if line.strip()]
            raise ViewerUnavailable(
                f"{Path(process.args[0]).name} {process.args[1]} exited ({process.returncode}): {lines[-1:] or ''}"
            )
        try:
            socket.create_connection(("127.0.0.1", port), timeout=1.0).close()
            return
        except OSError:
            if time.monotonic() > deadline:
                raise ViewerUnavailable(f"{process.args[1]} did not listen within {START_TIMEOUT_S:g} s") from None
            time.sleep(0.2)


def _stop(process: subprocess.Popen) -> None:
    """Stop ``process`` and its children: the ``rerun`` on PATH is a Python script that runs
    the real executable as a child, which outlives a terminated parent. Each viewer is
    started in a session of its own, so its process group is all of it."""
    for sig, wait_s in ((signal.SIGTERM, 10), (signal.SIGKILL, 5)):
        try:
            os.killpg(process.pid, sig)
        except ProcessLookupError:
            return
        try:
            process.wait(timeout=wait_s)
            return
        except subprocess.TimeoutExpired:
            continue


def run_recording(folder: Path) -> Path | None:
    """The recording of a run folder: the first one its manifest (run.json, written by
    sim.rundir) names that exists under its own name."""
    try:
        names = json.loads((folder / "run.json").read_text())["files"]
    except (OSError, ValueError, KeyError, TypeError):
        return None
    for name in ("recording.rrd", *sorted(n for n in names if n.endswith(".rrd"))):
        if name in names and (folder / name).is_file():
            return folder / name
    return None


def unrecorded_steps(recording: Path, steps: Sequence[int]) -> str | None:
    """None if every step lies within the recording's steps; else what is wrong, in words.
    Between two particle frames the viewer shows the earlier one, so any step from the
    first to the last is a step of the recording."""
    from viewer.inspect import read_recording

    recorded = [step for entity in read_recording(recording).steps.values() for step in entity]
    if not recorded:
        return f"{' '.join(map(str, steps))}: {recording} holds no steps"
    first, last = min(recorded), max(recorded)
    outside = [step for step in steps if not first <= step <= last]
    if outside:
        return f"{' '.join(map(str, outside))}: not in {recording}, whose steps run from {first} to {last}"
    return None


class Terminated(Exception):
    """SIGTERM arrived: raised in the main thread so that the viewers' ``finally`` stops them
    (Python's default action ends the process at once, and the viewers, each in a session of
    its own, would outlive it)."""


def _raise_terminated(signum, frame) -> None:
    raise Terminated


def main(argv: list[str] | None = None) -> int:
    if threading.current_thread() is not threading.main_thread():  # signals reach the main thread alone
        return _main(argv)
    previous = signal.signal(signal.SIGTERM, _raise_terminated)
    try:
        return _main(argv)
    except Terminated:
        print("screenshots: terminated; the viewers are stopped", file=sys.stderr)
        return 128 + signal.SIGTERM
    finally:
        signal.signal(signal.SIGTERM, previous)


def _main(argv: list[str] | None) -> int:
    parser = argparse.ArgumentParser(prog="python -m viewer.screenshots", description=__doc__.splitlines()[0])
    parser.add_argument("recording", type=Path, help=".rrd file, or a run folder (its run.json names the recording)")
    parser.add_argument(
        "--steps", type=int, nargs="+", help="steps to show (default 0; with --web, the recording's end)"
    )
    parser.add_argument("--out", type=Path, default=Path("."), help="folder for the PNGs")
    parser.add_argument("--stem", default="viewer", help="file name prefix (default viewer)")
    parser.add_argument("--view", action="append", default=[], help="also save this view alone (by name)")
    parser.add_argument("--web", action="store_true", help="the web viewer in headless Chromium")
    args = parser.parse_args(argv)
    if args.recording.is_dir():
        found = run_recording(args.recording)
        if found is None:
            print(f"screenshots: error: {args.recording}: no run.json naming a finished recording.rrd", file=sys.stderr)
            return 2
        args.recording = found
    if not args.recording.is_file():
        print(f"screenshots: error: {args.recording}: no such recording", file=sys.stderr)
        return 2
    if args.web and args.view:
        print(
            f"screenshots: error: --view {args.view[0]!r} with --web: views alone are the native viewer's",
            file=sys.stderr,
        )
        return 2
    unknown = None if args.steps is None else unrecorded_steps(args.recording, args.steps)
    if unknown:
        print(f"screenshots: error: --steps {unknown}", file=sys.stderr)
        return 2
    try:
        if args.web:
            for path in web_screenshots(args.recording, args.steps or [], args.out, stem=args.stem).values():
                print(path)
            return 0
        for path in screenshots(args.recording, args.steps or [0], args.out, stem=args.stem, views=args.view).values():
            print(path)
    except (ViewerUnavailable, ValueError) as error:
        print(f"screenshots: error: {error}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
