"""Rerun recordings of planetsim runs (viewer/ is the only package that talks to Rerun).

A recording holds particle snapshots and conserved-quantity time series, on two timelines:
``step`` (integer step number) and ``time`` (simulated time as a duration in seconds). Each
snapshot is logged twice: all particles in 3-D, and the particles of two slabs through the
centre of mass (``section/xy``, ``section/xz``) in the slab's plane, the cross-sections
impact papers show. Colours are log density (a fixed scale with a colour bar and its ticks in
physical units) or material: each particle's SWIFT/WoMa material id is its class id, named
and coloured by an AnnotationContext (``viewer.layout`` has the views and their colours).

Rerun serialises and writes on its own background threads, so a ``log_*`` call costs only
the conversion of the arrays; rows are batched into large chunks (few seconds of latency
when streaming live, long batches for a file), so a recording is written compacted.
``ClassRecording`` writes particles coloured by any classification (``planetsim analyse``:
remnant, disk, ejecta) on the same timelines.
"""

from __future__ import annotations

import socket
import uuid
from collections.abc import Mapping
from datetime import timedelta
from pathlib import Path
from types import TracebackType
from urllib.parse import urlsplit

import numpy as np
import rerun as rr

from viewer.colormap import (
    INVALID_DENSITY_CLASS,
    INVALID_RGB,
    N_COLORS,
    density_class_rgb,
    density_class_value,
    density_classes,
    material_rgb,
    viridis_rgb,
)
from viewer.layout import (
    CENTRE,
    CLASS_KEY,
    CLASS_LEGEND,
    COLORBAR,
    DENSITY_CLASS,
    MATERIAL_KEY,
    MATERIAL_LEGEND,
    OTHER_SERIES_RGB,
    OTHER_STATS,
    PARTICLES,
    SCALE_TEXT,
    SECTION,
    SECTION_PLANES,
    STAT_SERIES,
    Frame,
    centre_of_mass,
    class_blueprint,
    clear_corners,
    log_ticks,
    run_blueprint,
    tick_label,
)

MAX_CLASS_ID = 65535  # Rerun's ClassId is a uint16
MAX_MATERIAL_ID = INVALID_DENSITY_CLASS - 1  # the class ids above are densities'

RADIUS_PER_SPACING = 0.3
"""Point radius, without smoothing lengths, as a fraction of the estimated mean spacing."""

POINT_RADIUS_H = 0.25
"""3-D point radius in smoothing lengths: small beside the spacing (h ~ 1.2 spacings), so
the points of the low-density outside stay apart and the inside shows between them."""

POINT_RADIUS_CAP = 2.0
"""No 3-D point is larger than this many times the frame's median point: the few large,
diffuse particles of an arm or of ejecta (h up to 20 times the planet's) would cover it."""

RANGE_STEP_DEX = 0.05
"""The colour range widens in steps of at least this (log10 density), so that a live run's
legend is not re-sent at every frame for a change too small to see."""

REFRAME_FACTOR = 1.25
"""A live run's framing is widened when the bound mass reaches this many times its radius."""

SECTION_RADIUS_H = 0.5
"""Cross-section point radius in smoothing lengths: the discs of a slab about touch."""

SECTION_THICKNESS_H = 3.0
"""Full thickness of a cross-section's slab, in median smoothing lengths."""

FALLBACK_RADIUS_UI_POINTS = 2.0
"""Screen-size radius used when the first frame has no spatial extent (e.g. one particle)."""

# Chunk batching: a file is written in few large chunks (what `rerun rrd optimize` would
# make): rows wait until 32 MiB have gathered (or the recording closes), whatever the time, so
# the small time series share the particles' few flushes; at most that much is held in memory.
# A live stream flushes every second so a viewer is at most that far behind.
FILE_BATCHING = rr.ChunkBatcherConfig(flush_tick=timedelta(days=1), flush_num_bytes=32 << 20, flush_num_rows=1 << 24)
LIVE_BATCHING = rr.ChunkBatcherConfig(flush_tick=timedelta(seconds=1), flush_num_bytes=4 << 20, flush_num_rows=1 << 20)


# How long a flush may wait for the sinks. Rerun 0.41's file sink can wait forever once its
# writer thread has died (a full disk); past this the flush raises instead of hanging the run.
FLUSH_TIMEOUT_S = 60.0
DISCONNECT_WAIT_S = 10.0


def _annotation_context(classes: Mapping[int, tuple[str, tuple[int, int, int]]]) -> rr.AnnotationContext:
    """class id -> (label, rgb) as a Rerun AnnotationContext."""
    return rr.AnnotationContext(
        [
            rr.ClassDescription(info=rr.AnnotationInfo(id=int(i), label=label, color=rgb))
            for i, (label, rgb) in classes.items()
        ]
    )


def _log_key(stream: rr.RecordingStream, entity: str, classes: Mapping[int, tuple[str, tuple[int, int, int]]]) -> None:
    """A colour key: one labelled dot per class, coloured by its class, in a column down the
    unit square (static)."""
    stream.log(entity, _annotation_context(classes), static=True)
    labels = [f"{label} ({i})" for i, (label, _) in classes.items()]
    positions = [(0.05, (k + 0.5) / len(classes)) for k in range(len(classes))]
    key = rr.Points2D(positions, class_ids=list(classes), labels=labels, show_labels=True, radii=-6.0)  # UI points
    stream.log(entity, key, static=True)


def _density_class_batch(classes: np.ndarray) -> rr.DescribedComponentBatch:
    """Each point's density class, a component beside the archetype's fields (its class ids
    are the materials'); the density views read their class ids from it."""
    descriptor = rr.ComponentDescriptor(DENSITY_CLASS, component_type="rerun.components.ClassId")
    return rr.components.ClassIdBatch(classes).described(descriptor)


def _swatch(rgb: tuple[int, int, int]) -> str:
    return "#{:02x}{:02x}{:02x}".format(*rgb)


def check_serve_port(port: int) -> int:
    """``port`` if 127.0.0.1:port is free, or a free port if ``port`` is 0; else ValueError.

    Rerun's server sink neither picks a port for 0 (its URI then says ":0") nor raises when
    the port is taken (it only logs an error from its thread), so both are checked here,
    before anything is written.
    """
    if not 0 <= port <= 65535:
        raise ValueError(f"--serve {port}: not a port number (1 to 65535)")
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)  # as servers do
        try:
            s.bind(("127.0.0.1", port))
        except OSError as exc:
            raise ValueError(f"--serve {port}: cannot serve on 127.0.0.1:{port}: {exc.strerror}") from None
        return s.getsockname()[1]


def check_connect_url(url: str, timeout_s: float = 3.0) -> str:
    """``url`` if it is a Rerun gRPC address (``rerun+http://HOST:PORT/proxy``) on which
    something listens; else ValueError. Rerun accepts any string and, with nothing listening,
    fails only when the run ends, so both are checked before the run starts."""
    parts = urlsplit(url)
    if parts.scheme not in ("rerun", "rerun+http", "rerun+https") or not parts.hostname:
        raise ValueError(f"--connect {url}: not a Rerun address such as rerun+http://127.0.0.1:9876/proxy")
    try:
        port = parts.port or (443 if parts.scheme == "rerun+https" else 9876)
    except ValueError:
        raise ValueError(f"--connect {url}: the port is not a number from 0 to 65535") from None
    try:
        socket.create_connection((parts.hostname, port), timeout=timeout_s).close()
    except OSError as exc:
        reason = exc.strerror or type(exc).__name__
        raise ValueError(
            f"--connect {url}: nothing answers at {parts.hostname}:{port} ({reason}); start a viewer there first"
            " (`rerun`, or `rerun --serve-web`)"
        ) from None
    return url


def _log10_range(density: np.ndarray) -> tuple[float, float] | None:
    """1st..99th percentile of log10(density) over finite positive values; None if there are none.

    A degenerate range (all densities equal) is widened to +-0.5 dex so the scale stays usable.
    """
    d = np.asarray(density, dtype=np.float64)
    d = d[np.isfinite(d) & (d > 0)]
    if d.size == 0:
        return None
    lo, hi = np.percentile(np.log10(d), [1.0, 99.0])
    if not hi > lo:
        lo, hi = lo - 0.5, hi + 0.5
    return float(lo), float(hi)


def _spacing(positions: np.ndarray) -> float:
    """The mean interparticle spacing, estimated as (largest extent) / N^(1/3), in position
    units; NaN when the points have no finite extent (a single point, or NaN positions)."""
    extent = np.nanmax(positions, axis=0) - np.nanmin(positions, axis=0)
    spacing = float(np.max(extent)) / len(positions) ** (1.0 / 3.0)
    return spacing if np.isfinite(spacing) and spacing > 0 else float("nan")


def _colorbar_image(height: int = 16) -> np.ndarray:
    """The colour table as a (height, 256, 3) uint8 image: low density left, high right."""
    return np.broadcast_to(viridis_rgb(N_COLORS)[None, :, :], (height, N_COLORS, 3)).copy()


def _sinks(path, serve_port, connect_url) -> list:
    sinks: list[rr.FileSink | rr.GrpcServerSink | rr.GrpcSink] = []
    if path is not None:
        if not path.parent.is_dir():
            raise FileNotFoundError(f"directory for the recording does not exist: {path.parent}")
        if path.is_dir():
            raise IsADirectoryError(f"recording path is a directory: {path}")
        sinks.append(rr.FileSink(path))
    if serve_port is not None:
        sinks.append(
            rr.GrpcServerSink(bind_ip="127.0.0.1", port=check_serve_port(serve_port), server_memory_limit="1GiB")
        )
    if connect_url is not None:
        sinks.append(rr.GrpcSink(connect_url))
    return sinks


class _Stream:
    """What both recordings share: one explicit RecordingStream (not the global one, so
    several recordings can coexist), its timelines, named series and the slab geometry."""

    def __init__(self, application_id: str, sinks: list, recording_name: str, time_unit_s: float) -> None:
        live = any(not isinstance(sink, rr.FileSink) for sink in sinks)
        self._stream = rr.RecordingStream(
            application_id, recording_id=uuid.uuid4(), batcher_config=LIVE_BATCHING if live else FILE_BATCHING
        )
        self._stream.set_sinks(*sinks)
        self._stream.send_recording_name(recording_name)
        self.time_unit_s = float(time_unit_s)
        self._named_series: dict[str, int] = {}  # entity -> its index among the other series
        self._closed = False

    def _check_open(self) -> None:
        if self._closed:
            raise RuntimeError("the recording is closed")

    def _set_time(self, step: int, time: float) -> None:
        self._stream.set_time("step", sequence=int(step))
        self._stream.set_time("time", duration=float(time) * self.time_unit_s)

    def _name_series(self, entity: str, name: str, rgb: tuple[int, int, int] | None = None) -> None:
        """Name a series and give it a colour of its own, once (static)."""
        if entity in self._named_series:
            return
        if rgb is None:
            rgb = OTHER_SERIES_RGB[
                sum(1 for e in self._named_series if e.startswith(OTHER_STATS)) % len(OTHER_SERIES_RGB)
            ]
        self._named_series[entity] = len(self._named_series)
        self._stream.log(entity, rr.SeriesLines(names=name, colors=[rgb]), static=True)

    def _log_sections(
        self,
        positions: np.ndarray,
        centre: np.ndarray,
        h: np.ndarray | None,
        spacing: float,
        *,
        class_ids: np.ndarray | None = None,
        density_class: np.ndarray | None = None,
    ) -> None:
        """The particles of a slab through ``centre`` for each plane of SECTION_PLANES, as
        2-D points relative to the centre (up is up: the viewer's 2-D y axis points down),
        with their class ids and density classes cut to the slab."""
        if h is not None:
            median = float(np.nanmedian(h))
            half = 0.5 * SECTION_THICKNESS_H * median
            radii = SECTION_RADIUS_H * np.minimum(h, POINT_RADIUS_CAP * median).astype(np.float32)
        else:
            half = 0.5 * SECTION_THICKNESS_H * spacing
            radii = np.full(len(positions), 0.5 * spacing, np.float32)
        if not np.isfinite(half):
            return
        for plane, (right, up, normal) in SECTION_PLANES.items():
            inside = np.abs(positions[:, normal] - centre[normal]) < half
            # drawn far to near, so the particles nearest the plane lie on top
            order = np.flatnonzero(inside)[np.argsort(-np.abs(positions[inside, normal] - centre[normal]))]
            xy = np.stack([positions[order, right] - centre[right], centre[up] - positions[order, up]], axis=1)
            points = rr.Points2D(xy, radii=radii[order], class_ids=None if class_ids is None else class_ids[order])
            extra = [] if density_class is None else [_density_class_batch(density_class[order])]
            self._stream.log(f"{SECTION}/{plane}", points, extra)

    def _log_centre(self, centre: np.ndarray) -> None:
        self._stream.log(CENTRE, rr.Points3D([centre], radii=-3.0, colors=[(255, 255, 255)]))

    def close(self) -> None:
        """Flush, finish the file and stop any server. Calling it again does nothing.

        The sinks are closed even if the flush fails (e.g. ``connect_url`` unreachable: Rerun
        raises RuntimeError after ~6 s), so the file is still complete; the error is re-raised.
        """
        if self._closed:
            return
        self._closed = True
        try:
            self._finish()
            self._stream.flush(timeout_sec=FLUSH_TIMEOUT_S)
        except BaseException:
            self._disconnect_within(DISCONNECT_WAIT_S)
            raise
        self._stream.disconnect()

    def abandon(self) -> None:
        """Stop writing without a last flush (after a storage fault: the file is left as
        far as it got, and a resume repairs it)."""
        if not self._closed:
            self._closed = True
            self._disconnect_within(DISCONNECT_WAIT_S)

    def _disconnect_within(self, seconds: float) -> None:
        """Disconnect the sinks, waiting at most ``seconds``: after a failed flush Rerun's
        file sink may never return (its writer thread died on a full disk), and then neither
        may its exit handler, which is dropped so that the process can end."""
        import threading

        worker = threading.Thread(target=self._stream.disconnect, daemon=True)
        worker.start()
        worker.join(seconds)
        if worker.is_alive():
            rr.unregister_shutdown()

    def _finish(self) -> None:
        """What a recording writes last (its layout, if no frame sent it)."""

    def __enter__(self):
        return self

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        self.close()


def _per_particle(values, n: int, name: str) -> np.ndarray | None:
    if values is None:
        return None
    values = np.asarray(values)
    if values.shape != (n,):
        raise ValueError(f"{name} must have shape ({n},), got {values.shape}")
    return values


def _smoothing_lengths(values, n: int) -> np.ndarray | None:
    """Smoothing lengths to size points by, or None where they cannot (none given, or a
    non-positive median: a run without hydrodynamics)."""
    h = _per_particle(values, n, "smoothing_length")
    if h is None or not n or not np.nanmedian(h) > 0:
        return None
    return h


def _positions(positions) -> np.ndarray:
    positions = np.asarray(positions, dtype=np.float32)
    if positions.ndim != 2 or positions.shape[1] != 3:
        raise ValueError(f"positions must have shape (N, 3), got {positions.shape}")
    return positions


class Recording(_Stream):
    """A Rerun recording of one simulation run, written to a file and/or streamed live.

    Parameters
    ----------
    path:
        ``.rrd`` file to write (overwritten), or None. Its directory must exist.
    serve_port:
        Host a gRPC server on 127.0.0.1:serve_port inside this process, which viewers open with
        ``rerun <server_uri>``; 0 picks a free port. The server buffers up to 1 GiB (oldest data
        dropped first) and stops at ``close()``.
    connect_url:
        Also stream to a running viewer or server, e.g. ``rerun+http://127.0.0.1:9876/proxy``.
    recording_name:
        Name shown for this recording in the viewer.
    time_unit_s:
        Seconds per code time unit: ``time`` arguments are multiplied by it for the ``time``
        timeline (a duration in ns, so up to ~292 years).
    duration:
        The run's length in code time, if known: the viewer then plays simulated time at a
        speed that shows the whole run in about a minute (else it opens on ``step``).
    density_label:
        Quantity and units of the density shown (the density passed to ``log_particles``
        times ``density_scale``), e.g. "density [kg/m^3]".
    density_scale:
        Factor from the density passed to ``log_particles`` to the one shown.
    density_range:
        (low, high) shown density at the two ends of the colour scale, fixed. Default: the
        run's, from the 1st to the 99th percentile of every frame: widened as frames come
        (a live viewer recolours), and for a file the whole run's once it is closed. The
        colours of all frames are on one scale, so they compare between frames.
    point_radius:
        3-D point radius in position units. Default: POINT_RADIUS_H smoothing lengths where
        ``log_particles`` is given them (at most POINT_RADIUS_CAP times the frame's median),
        else 0.3 x the mean spacing of the first frame.
    framing:
        "run" (default): the views frame the bound mass (BOUND_MASS_FRACTION of it, around
        the centre of mass) of every frame: widened as a live run spreads, and the whole
        run's extent once a file is closed; "first": fixed on the first frame.

    At least one of ``path``, ``serve_port``, ``connect_url`` is required.
    """

    def __init__(
        self,
        path: str | Path | None,
        *,
        serve_port: int | None = None,
        connect_url: str | None = None,
        recording_name: str = "planetsim",
        time_unit_s: float = 1.0,
        duration: float | None = None,
        density_label: str = "density [code units]",
        density_scale: float = 1.0,
        density_range: tuple[float, float] | None = None,
        point_radius: float | None = None,
        framing: str = "run",
    ) -> None:
        if framing not in ("run", "first"):
            raise ValueError(f"framing must be 'run' or 'first', got {framing!r}")
        if path is None and serve_port is None and connect_url is None:
            raise ValueError("Recording needs at least one of path, serve_port, connect_url")
        if density_range is not None and not 0 < density_range[0] < density_range[1]:
            raise ValueError(f"density_range must satisfy 0 < low < high, got {density_range}")
        if not (np.isfinite(density_scale) and density_scale > 0):
            raise ValueError(f"density_scale must be finite and > 0, got {density_scale}")
        path = None if path is None else Path(path)
        sinks = _sinks(path, serve_port, connect_url)
        self.server_uri: str | None = next((s.uri for s in sinks if isinstance(s, rr.GrpcServerSink)), None)
        super().__init__("planetsim", sinks, recording_name, time_unit_s)
        self.path = path
        self.density_label = density_label
        self.density_scale = float(density_scale)
        self.duration_s = None if duration is None else float(duration) * self.time_unit_s
        self._point_radius = point_radius
        self._framing = framing
        self._spacing = float("nan")
        self._log10_range: tuple[float, float] | None = None
        self._range_fixed = density_range is not None
        self._material_ids: np.ndarray | None = None
        self._material_classes: dict[int, tuple[str, tuple[int, int, int]]] = {}
        self._density_classes = np.zeros(MAX_CLASS_ID + 1, dtype=bool)  # the classes of any frame so far
        self._first_step: int | None = None
        self._last_step: int | None = None
        self._frame: Frame | None = None  # the framing of the layout last sent
        self._extent: Frame | None = None  # the bound mass of every frame so far
        self._series: dict[str, list[tuple[int, float]]] = {}  # entity -> (step, value), for the legends
        self._layout_sent = False
        if density_range is not None:
            lo, hi = np.log10(density_range)
            self._set_scale((float(lo), float(hi)), "given by the caller")

    # -- logging -------------------------------------------------------------------------

    def log_particles(
        self,
        step: int,
        time: float,
        positions: np.ndarray,
        density: np.ndarray,
        *,
        smoothing_length: np.ndarray | None = None,
        mass: np.ndarray | None = None,
    ) -> None:
        """Log one snapshot: (N, 3) positions (any float type, sent as float32), (N,)
        density and optionally (N,) smoothing lengths (the points' radii, the slabs'
        thickness) and masses (the centre of mass; equal masses if not given)."""
        self._check_open()
        positions = _positions(positions)
        n = len(positions)
        density = _per_particle(density, n, "density") * self.density_scale
        h = _smoothing_lengths(smoothing_length, n)
        mass = _per_particle(mass, n, "mass")
        self._first_step = step if self._first_step is None else self._first_step
        self._last_step = step
        classes = density_classes(density)
        present = np.bincount(classes, minlength=MAX_CLASS_ID + 1).astype(bool)
        context_stale = bool((present & ~self._density_classes).any())
        self._density_classes |= present
        frame_range = None if self._range_fixed else _log10_range(density)
        if frame_range is not None and self._widen_range(frame_range):
            context_stale = True
        if context_stale:
            self._log_context()
        if n and not np.isfinite(self._spacing):
            self._spacing = _spacing(positions)
        self._track_extent(Frame.of(positions, mass))
        centre = centre_of_mass(positions, mass)

        if self._point_radius is not None:
            radii = self._point_radius
        elif h is not None:
            capped = np.minimum(h, POINT_RADIUS_CAP * np.nanmedian(h)) if n else h
            radii = POINT_RADIUS_H * capped.astype(np.float32)
        elif np.isfinite(self._spacing):
            radii = RADIUS_PER_SPACING * self._spacing
        else:
            radii = -FALLBACK_RADIUS_UI_POINTS  # Rerun's convention for screen-size radii
        self._set_time(step, time)
        self._stream.log(PARTICLES, rr.Points3D(positions, radii=radii), [_density_class_batch(classes)])
        if centre is not None:
            self._log_centre(centre)
            ids = self._material_ids if self._material_ids is not None and len(self._material_ids) == n else None
            self._log_sections(positions, centre, h, self._spacing, class_ids=ids, density_class=classes)

    def log_materials(self, material_ids: np.ndarray, names: Mapping[int, str]) -> None:
        """Give every particle its material, for the material views: the ids (SWIFT/WoMa
        numbering, in the order of the positions passed to ``log_particles``) become the
        points' class ids, logged once and static for the 3-D view (2 bytes a particle, not
        per step: a particle's material does not change) and with each cross-section, and an
        AnnotationContext names each material (``names``: id -> name) and gives it its colour
        (``viewer.colormap.material_rgb``). A legend (``legend/materials``) lists them with
        their particle counts, and a key (``legend/material_key``) shows each one's colour."""
        self._check_open()
        ids = np.asarray(material_ids)
        if ids.ndim != 1 or (ids.size and (ids.min() < 0 or ids.max() > MAX_MATERIAL_ID)):
            raise ValueError(f"material ids must be a 1-D array of integers in 0..{MAX_MATERIAL_ID}")
        self._material_ids = ids.astype(np.uint16)
        present, counts = np.unique(ids, return_counts=True)
        classes = {int(i): (names.get(int(i), f"material {int(i)}"), material_rgb(int(i))) for i in present}
        self._material_classes = classes
        self._log_context()
        self._stream.log(PARTICLES, rr.Points3D.from_fields(class_ids=self._material_ids), static=True)
        _log_key(self._stream, MATERIAL_KEY, classes)
        rows = [
            f"| {_swatch(rgb)} | {i} | {label} | {count} |" for (i, (label, rgb)), count in zip(classes.items(), counts)
        ]
        text = (
            "## Particle colour: material\n\n"
            "In the *material* tabs each particle has its material's colour "
            "(SWIFT/WoMa material ids; hover a point to see its class).\n\n"
            "| colour | id | material | particles |\n|---|---|---|---|\n" + "\n".join(rows)
        )
        self._stream.log(MATERIAL_LEGEND, rr.TextDocument(text, media_type=rr.MediaType.MARKDOWN), static=True)

    def log_statistics(self, step: int, time: float, values: dict[str, float]) -> None:
        """Log scalar diagnostics (energies, momenta, dt, ... in code units) as time series.

        Known keys go to the paths in ``STAT_SERIES``; any other key to ``stats/other/<key>``.
        """
        self._check_open()
        self._set_time(step, time)
        for key, value in values.items():
            entity, name, rgb = STAT_SERIES.get(key, (f"{OTHER_STATS}/{key}", key, None))
            self._name_series(entity, name, rgb)
            self._stream.log(entity, rr.Scalars(float(value)))
            self._series.setdefault(entity, []).append((int(step), float(value)))

    def flush(self) -> None:
        """Block until everything logged so far is written to the sinks (the file on disk);
        RuntimeError after FLUSH_TIMEOUT_S."""
        self._check_open()
        self._stream.flush(timeout_sec=FLUSH_TIMEOUT_S)

    # -- internals -----------------------------------------------------------------------

    def _send_layout(self, frame: Frame | None, final: bool = False) -> None:
        """The default layout, framed on ``frame``; the last one sent is the one a viewer
        opens (final: the legends of the plots in their corners clear of the curves)."""
        self._layout_sent = True
        self._frame = frame
        legends = clear_corners(self._series) if final else None
        blueprint = run_blueprint(frame, self.duration_s, self._density_unit, legends=legends)
        self._stream.send_blueprint(blueprint, make_active=True, make_default=True)

    @property
    def _density_unit(self) -> str:
        return self.density_label.partition("[")[2].rstrip("]") or self.density_label

    def _track_extent(self, frame: Frame | None) -> None:
        """The bound mass of every frame so far; the layout sent again when a live run has
        spread past REFRAME_FACTOR of its framing."""
        if frame is None:
            return
        if self._extent is None:
            self._extent = frame
        elif frame.radius > self._extent.radius:
            self._extent = Frame(self._extent.centre, frame.radius)
        if not self._layout_sent:
            self._send_layout(frame)
        elif self._framing == "run" and self._extent.radius > REFRAME_FACTOR * self._frame.radius:
            self._send_layout(self._extent)

    def _widen_range(self, frame_range: tuple[float, float]) -> bool:
        """Take a frame's 1st..99th percentile into the colour range (in steps of at least
        RANGE_STEP_DEX); whether the range changed."""
        if self._log10_range is None:
            self._set_scale(frame_range, "")
            return True
        lo, hi = self._log10_range
        new_lo = frame_range[0] if frame_range[0] < lo - RANGE_STEP_DEX else lo
        new_hi = frame_range[1] if frame_range[1] > hi + RANGE_STEP_DEX else hi
        if (new_lo, new_hi) == (lo, hi):
            return False
        self._set_scale((new_lo, new_hi), "")
        return True

    def _log_context(self) -> None:
        """The classes of the particles and the sections: the materials, and the density
        classes of every frame so far in the colours of the current range (static: the last
        one holds for the whole recording)."""
        classes = dict(self._material_classes)
        density = np.flatnonzero(self._density_classes)
        if len(density) and self._log10_range is not None:
            rgb = density_class_rgb(density, self._log10_range)
            for k, colour in zip(density.tolist(), map(tuple, rgb.tolist())):
                label = (
                    "invalid density"
                    if k == INVALID_DENSITY_CLASS
                    else f"{density_class_value(k):.3g} {self._density_unit}"
                )
                classes[k] = (label, colour)
        for entity in (PARTICLES, SECTION):
            self._stream.log(entity, _annotation_context(classes), static=True)

    def _finish(self) -> None:
        if self._first_step is not None and not self._range_fixed and self._log10_range is not None:
            self._set_scale(self._log10_range, "")  # the legend names the steps it covers
        framing = self._extent if self._framing == "run" and self._extent is not None else self._frame
        self._send_layout(framing, final=True)

    def _range_source(self) -> str:
        steps = "" if self._first_step is None else f" of steps {self._first_step} to {self._last_step}"
        return f"1st..99th percentile of every frame{steps}"

    def _set_scale(self, log10_range: tuple[float, float], source: str) -> None:
        """Fix the colour scale and log the legend and the colour bar with its ticks (static:
        they hold for the whole recording)."""
        self._log10_range = log10_range
        lo, hi = log10_range
        grey = "#{:02x}{:02x}{:02x}".format(*INVALID_RGB)
        text = (
            f"## Particle colour: {self.density_label}\n\n"
            f"Colour is **log10** of {self.density_label} (viridis colour map, "
            "dark purple = low, yellow = high).\n\n"
            "| end of scale | log10 | density |\n"
            "|---|---|---|\n"
            f"| low (dark purple, left of the colour bar) | {lo:.3f} | {10**lo:.4g} |\n"
            f"| high (yellow, right of the colour bar) | {hi:.3f} | {10**hi:.4g} |\n\n"
            "Densities outside the range get the end colours; "
            f"grey ({grey}) marks NaN or negative density.\n\n"
            f"The range holds for every frame of the recording ({source or self._range_source()})."
        )
        self._stream.log(SCALE_TEXT, rr.TextDocument(text, media_type=rr.MediaType.MARKDOWN), static=True)
        self._stream.log(COLORBAR, rr.Image(_colorbar_image()), static=True)
        ticks = log_ticks(lo, hi)
        x = [(np.log10(t) - lo) / (hi - lo) * N_COLORS for t in ticks]
        marks = [[(xi, 16.0), (xi, 22.0)] for xi in x]
        self._stream.log(f"{COLORBAR}/ticks", rr.LineStrips2D(marks, radii=0.6, colors=[(230, 230, 230)]), static=True)
        labels = rr.Points2D(
            [(xi, 27.0) for xi in x], labels=[tick_label(t) for t in ticks], show_labels=True, radii=0.01
        )
        self._stream.log(f"{COLORBAR}/tick_labels", labels, static=True)


class ClassRecording(_Stream):
    """A recording of particles coloured by class, e.g. what ``planetsim analyse`` found each
    belongs to, on the ``step`` and ``time`` timelines of a run's recording, in 3-D and in a
    cross-section through the centre of mass (the orbital plane, xy).

    ``classes``: class id -> (label, (r, g, b)), named and coloured by an AnnotationContext
    and shown in a key; ``legend``: markdown shown beside the points; ``plots``: entity ->
    name of a time-series view of the series ``log_scalars`` writes under that entity.  Only
    a file sink (``path``, overwritten).
    """

    def __init__(
        self,
        path: str | Path,
        classes: Mapping[int, tuple[str, tuple[int, int, int]]],
        *,
        recording_name: str = "planetsim analysis",
        time_unit_s: float = 1.0,
        title: str = "Particles by class",
        legend: str = "",
        plots: Mapping[str, str] | None = None,
        application_id: str = "planetsim_analysis",
    ) -> None:
        path = Path(path)
        # An application id of its own: a viewer keeps one blueprint per application, and
        # this layout is not the run recording's.
        super().__init__(application_id, _sinks(path, None, None), recording_name, time_unit_s)
        self.path = path
        self._spacing = float("nan")
        plots = {"series": "Against time"} if plots is None else plots
        self._stream.send_blueprint(class_blueprint(title, dict(plots)), make_active=True, make_default=True)
        for entity in (PARTICLES, SECTION):
            self._stream.log(entity, _annotation_context(classes), static=True)
        _log_key(self._stream, CLASS_KEY, classes)
        rows = "\n".join(f"| {_swatch(rgb)} | {i} | {label} |" for i, (label, rgb) in classes.items())
        text = f"## {title}\n\n| colour | class | meaning |\n|---|---|---|\n{rows}\n\n{legend}"
        self._stream.log(CLASS_LEGEND, rr.TextDocument(text, media_type=rr.MediaType.MARKDOWN), static=True)

    def log_frame(
        self,
        step: int,
        time: float,
        positions: np.ndarray,
        class_ids: np.ndarray,
        *,
        smoothing_length: np.ndarray | None = None,
        mass: np.ndarray | None = None,
    ) -> None:
        """(N, 3) positions (sent as float32) and the (N,) class of each (sent as uint16);
        optionally the smoothing lengths and masses, as for ``Recording.log_particles``."""
        self._check_open()
        positions = _positions(positions)
        n = len(positions)
        class_ids = _per_particle(class_ids, n, "class_ids").astype(np.uint16)
        h = _smoothing_lengths(smoothing_length, n)
        mass = _per_particle(mass, n, "mass")
        if n and not np.isfinite(self._spacing):
            self._spacing = _spacing(positions)
        self._set_time(step, time)
        if h is not None:
            radii = POINT_RADIUS_H * h.astype(np.float32)
        else:
            radii = RADIUS_PER_SPACING * self._spacing if np.isfinite(self._spacing) else -FALLBACK_RADIUS_UI_POINTS
        self._stream.log(PARTICLES, rr.Points3D(positions, class_ids=class_ids, radii=radii))
        centre = centre_of_mass(positions, mass)
        if centre is not None:
            self._log_centre(centre)
            self._log_sections(positions, centre, h, self._spacing, class_ids=class_ids)

    def log_scalars(self, step: int, time: float, values: Mapping[str, float]) -> None:
        """Time series, one per key: an entity path such as ``mass/disk`` (under one of the
        ``plots`` entities), named in its plot by its last part; spaces become '_' in the
        path and stay in the name."""
        self._check_open()
        self._set_time(step, time)
        for key, value in values.items():
            entity = key.replace(" ", "_")  # entity paths take no spaces
            index = self._named_series.get(entity, len(self._named_series))
            self._name_series(entity, key.split("/")[-1], OTHER_SERIES_RGB[index % len(OTHER_SERIES_RGB)])
            self._stream.log(entity, rr.Scalars(float(value)))
