"""What a viewer opens on: the default layouts (Rerun blueprints) of planetsim's recordings,
the framing of the particles, the colours of the plotted series and the colour bar's ticks.

A run's layout puts a cross-section beside the 3-D view, as impact papers show a collision:
the particles of a slab through the centre of mass, in the orbital plane (xy) or across it
(xz), coloured by log density or by material. The 3-D camera looks at the centre of mass from
a distance that frames the bound material of the first frame and follows the centre as it
moves. The time panel opens on simulated time played at a speed that shows the whole run in
about a minute.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import rerun as rr
import rerun.blueprint as rrb
from rerun.blueprint.encodings import ComponentSourceKind, VisualizerComponentMapping

PARTICLES = "particles"
DENSITY_CLASS = "density_class"  # each point's density class, a component beside its class ids
CENTRE = "particles/centre_of_mass"  # one point per frame: what the 3-D camera follows
SECTION = "section"  # SECTION/xy and SECTION/xz: the particles of a slab, in the slab's plane
SECTION_PLANES = {"xy": (0, 1, 2), "xz": (0, 2, 1)}  # plane -> (right axis, up axis, normal axis)
COLORBAR = "legend/density_colorbar"
SCALE_TEXT = "legend/density_scale"
MATERIAL_LEGEND = "legend/materials"
MATERIAL_KEY = "legend/material_key"
CLASS_LEGEND = "legend/classes"
CLASS_KEY = "legend/class_key"

PLAYBACK_SECONDS = 60.0
"""Wall-clock seconds in which the viewer's default play speed shows the whole run."""

BOUND_MASS_FRACTION = 0.995
"""The framing holds this fraction of the mass nearest the centre of mass: the bodies, and
after an impact the arm and the disk, but not the few escapers (the rocky impact ejects
0.3% of its mass)."""

LEGEND_ROW_HEIGHT = 0.08
"""The height of one series' row in a plot's legend, as a fraction of the plot's height."""

# Statistics key -> (entity path, series name shown in the plot legend, colour). The colours
# differ within each plot (x/y/z red/green/blue as the axes of the 3-D view) and read on the
# viewer's dark and light themes alike: each has a contrast ratio of at least 3 against both
# black and white (WCAG relative luminance 0.1 to 0.3).
STAT_SERIES: dict[str, tuple[str, str, tuple[int, int, int]]] = {
    "E_kin": ("stats/energy/kinetic", "kinetic E_kin", (230, 85, 13)),
    "E_int": ("stats/energy/internal", "internal E_int", (190, 130, 0)),
    "E_pot": ("stats/energy/potential", "potential E_pot", (60, 120, 230)),
    "E_tot": ("stats/energy/total", "total E_tot", (204, 121, 167)),
    "p_x": ("stats/momentum/x", "p_x", (230, 60, 60)),
    "p_y": ("stats/momentum/y", "p_y", (40, 150, 40)),
    "p_z": ("stats/momentum/z", "p_z", (70, 130, 240)),
    "L_x": ("stats/angular_momentum/x", "L_x", (230, 60, 60)),
    "L_y": ("stats/angular_momentum/y", "L_y", (40, 150, 40)),
    "L_z": ("stats/angular_momentum/z", "L_z", (70, 130, 240)),
    "dt": ("stats/dt", "time step dt", (128, 128, 128)),
}
OTHER_STATS = "stats/other"
# colours of the other series, in the order they first appear (Okabe-Ito's darker ones, then
# others of the same contrast)
OTHER_SERIES_RGB = [
    (213, 94, 0),
    (0, 114, 178),
    (0, 158, 115),
    (204, 121, 167),
    (190, 130, 0),
    (160, 80, 200),
    (150, 110, 60),
    (128, 128, 128),
]


@dataclass(frozen=True)
class Frame:
    """Where the particles are: the centre of mass and the radius around it that holds
    BOUND_MASS_FRACTION of the mass, in position units."""

    centre: np.ndarray
    radius: float

    @classmethod
    def of(cls, positions: np.ndarray, mass: np.ndarray | None = None) -> Frame | None:
        """The frame of the finite positions (None if there are none); equal masses unless given."""
        centre = centre_of_mass(positions, mass)
        if centre is None:
            return None
        finite = np.all(np.isfinite(positions), axis=1)
        x = np.asarray(positions, dtype=np.float64)[finite]
        m = np.ones(len(x)) if mass is None else np.asarray(mass, dtype=np.float64)[finite]
        r = np.linalg.norm(x - centre, axis=1)
        order = np.argsort(r)
        enclosed = np.cumsum(m[order]) / m.sum()
        radius = float(r[order][min(np.searchsorted(enclosed, BOUND_MASS_FRACTION), len(r) - 1)])
        if not radius > 0:  # one particle, or all at one place
            radius = 1.0
        return cls(centre, radius)


def centre_of_mass(positions: np.ndarray, mass: np.ndarray | None = None) -> np.ndarray | None:
    """The centre of mass of the particles with finite positions (None if there are none)."""
    positions = np.asarray(positions, dtype=np.float64)
    finite = np.all(np.isfinite(positions), axis=1)
    if not finite.any():
        return None
    m = np.ones(int(finite.sum())) if mass is None else np.asarray(mass, dtype=np.float64)[finite]
    return m @ positions[finite] / m.sum()


CAMERA_DISTANCE_RADII = 3.3
"""The 3-D camera's distance from the centre of mass, in frame radii: a sphere of the frame's
radius fits a view as narrow as the default layout's (about 3:4) with the viewer's field of view."""


def eye_controls(frame: Frame) -> rrb.EyeControls3D:
    """A camera looking at the centre of mass from above the orbital plane (xy), far enough
    that a sphere of the frame's radius fits the view.  It stays put: the bodies are set up in
    their centre-of-mass frame, which does not move.  (Tracking the centre entity instead
    would follow a drifting one, but the web viewer then moves the camera close to it.)"""
    direction = np.array([0.0, -0.8, 0.6])
    return rrb.EyeControls3D(
        position=frame.centre + CAMERA_DISTANCE_RADII * frame.radius * direction,
        look_target=frame.centre,
        eye_up=[0.0, 0.0, 1.0],
    )


def section_bounds(frame: Frame) -> rrb.VisualBounds2D:
    """The cross-section views' extent: the frame's radius around the centre (sections are
    logged relative to the centre of mass)."""
    r = 1.2 * frame.radius
    return rrb.VisualBounds2D(x_range=[-r, r], y_range=[-r, r])


def annotation_colored(view, origin: str, name: str, **options):
    """A spatial view (``view``: rrb.Spatial3DView or rrb.Spatial2DView) of the points at
    ``origin`` whose colours come from the annotation context (the class of each point),
    whatever colours were logged with them."""
    archetype = rr.Points3D if view is rrb.Spatial3DView else rr.Points2D
    colors_from_classes = VisualizerComponentMapping(
        target=f"{archetype.__name__}:colors", source_kind=ComponentSourceKind.AnnotationContext
    )
    return view(
        origin=origin,
        name=name,
        overrides={f"/{origin}": archetype.from_fields().visualizer(mappings=[colors_from_classes])},
        **options,
    )


def density_colored(view, origin: str, name: str, **options):
    """A spatial view of the points at ``origin`` coloured by density: each point's class is
    its density class (the recording's DENSITY_CLASS component, not its material), whose
    colour the annotation context gives, in the range of the whole recording."""
    archetype = rr.Points3D if view is rrb.Spatial3DView else rr.Points2D
    name_of = archetype.__name__
    mappings = [
        VisualizerComponentMapping(
            target=f"{name_of}:class_ids",
            source_kind=ComponentSourceKind.SourceComponent,
            source_component=DENSITY_CLASS,
        ),
        VisualizerComponentMapping(target=f"{name_of}:colors", source_kind=ComponentSourceKind.AnnotationContext),
    ]
    return view(
        origin=origin,
        name=name,
        overrides={f"/{origin}": archetype.from_fields().visualizer(mappings=mappings)},
        **options,
    )


@dataclass(frozen=True)
class LegendPlace:
    """Where a plot's legend goes: its corner and, where every corner holds curves, the
    value range of the plot's axis, stretched upwards so that the top right is empty."""

    corner: rrb.components.Corner2D
    axis_range: tuple[float, float] | None = None


def clear_corners(series: dict[str, list[tuple[int, float]]]) -> dict[str, LegendPlace]:
    """For each plot of the run layout (the parent of its series' entities), a place for its
    legend clear of its curves: the corner (a quarter of the plot wide, as high as the
    legend's rows) with no sample of the curves, on the plot's own ranges; if every corner
    holds some, the top right of an axis stretched up by the legend's height."""
    plots: dict[str, dict[str, list[tuple[int, float]]]] = {}
    for entity, samples in series.items():
        plot = entity.rsplit("/", 1)[0] if entity.count("/") > 1 else entity
        plots.setdefault(plot, {})[entity] = samples
    places = {}
    for plot, members in plots.items():
        data = np.array([s for samples in members.values() for s in samples if np.isfinite(s[1])], dtype=np.float64)
        if len(data) < 2:
            continue
        height = min(0.9, LEGEND_ROW_HEIGHT * (len(members) + 0.5))
        low, span = data.min(axis=0), np.ptp(data, axis=0)
        x, y = ((data - low) / np.where(span > 0, span, 1.0)).T
        boxes = {
            rrb.components.Corner2D.RightTop: (x > 0.75) & (y > 1 - height),
            rrb.components.Corner2D.LeftTop: (x < 0.25) & (y > 1 - height),
            rrb.components.Corner2D.RightBottom: (x > 0.75) & (y < height),
            rrb.components.Corner2D.LeftBottom: (x < 0.25) & (y < height),
        }
        free = [corner for corner, inside in boxes.items() if not inside.any()]
        if free:
            places[plot] = LegendPlace(free[0])
        else:
            y_low, y_span = low[1], span[1] if span[1] > 0 else 1.0
            top = y_low + y_span / (1 - height)
            places[plot] = LegendPlace(rrb.components.Corner2D.RightTop, (float(y_low), float(top)))
    return places


def key_view(origin: str, name: str) -> rrb.Spatial2DView:
    """The view of a colour key: the unit square it is drawn in."""
    return rrb.Spatial2DView(
        origin=origin, name=name, visual_bounds=rrb.VisualBounds2D(x_range=[0.0, 1.0], y_range=[0.0, 1.0])
    )


def time_panel(duration_s: float | None) -> rrb.TimePanel:
    """Simulated time played so that ``duration_s`` seconds of it take PLAYBACK_SECONDS;
    the step timeline when the run's duration is not known."""
    if duration_s is not None and duration_s > 0 and math.isfinite(duration_s):
        return rrb.TimePanel(state="collapsed", timeline="time", playback_speed=duration_s / PLAYBACK_SECONDS)
    return rrb.TimePanel(state="collapsed", timeline="step")


def run_blueprint(
    frame: Frame | None,
    duration_s: float | None,
    density_unit: str,
    legends: dict[str, LegendPlace] | None = None,
) -> rrb.Blueprint:
    """The run recording's layout: the cross-sections (tabs: plane xy or xz, coloured by
    density or material) beside the 3-D view (the same two colourings), framed on ``frame``;
    a right column with the colour bar, the material key, the conservation plots (each
    legend where ``legends`` puts it, by the plot's entity) and the legends' text."""
    places = legends or {}

    def plot(origin: str, name: str) -> rrb.TimeSeriesView:
        place = places.get(origin)
        if place is None:
            return rrb.TimeSeriesView(origin=origin, name=name)
        axis = None if place.axis_range is None else rrb.ScalarAxis(range=place.axis_range)
        return rrb.TimeSeriesView(origin=origin, name=name, plot_legend=rrb.PlotLegend(place.corner), axis_y=axis)

    bounds = {} if frame is None else {"visual_bounds": section_bounds(frame)}
    eye = {} if frame is None else {"eye_controls": eye_controls(frame)}
    sections = []
    for plane in SECTION_PLANES:
        origin = f"{SECTION}/{plane}"
        sections.append(density_colored(rrb.Spatial2DView, origin, f"Cross-section {plane}: density", **bounds))
        sections.append(annotation_colored(rrb.Spatial2DView, origin, f"Cross-section {plane}: material", **bounds))
    three_d = [
        density_colored(rrb.Spatial3DView, PARTICLES, "3-D: density", **eye),
        annotation_colored(rrb.Spatial3DView, PARTICLES, "3-D: material", **eye),
    ]
    plots = rrb.Tabs(
        plot("stats/energy", "Energy"),
        plot("stats/momentum", "Momentum"),
        plot("stats/angular_momentum", "Angular momentum"),
        plot("stats/dt", "Time step"),
        plot(OTHER_STATS, "Other"),
    )
    legends = rrb.Tabs(
        rrb.TextDocumentView(origin=SCALE_TEXT, name="Density scale"),
        rrb.TextDocumentView(origin=MATERIAL_LEGEND, name="Materials"),
    )
    right = rrb.Vertical(
        rrb.Spatial2DView(
            origin=COLORBAR,
            name=f"log density [{density_unit}]",
            visual_bounds=rrb.VisualBounds2D(x_range=[-12.0, 268.0], y_range=[-2.0, 34.0]),
        ),
        key_view(MATERIAL_KEY, "Material colours"),
        plots,
        legends,
        row_shares=[1.5, 1.5, 4, 3],
    )
    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Tabs(*sections, active_tab=0),
            rrb.Tabs(*three_d, active_tab=0),
            right,
            column_shares=[4, 4, 3],
        ),
        # Side panels folded away; the compact time panel keeps play/scrub and timeline choice.
        rrb.BlueprintPanel(state="collapsed"),
        rrb.SelectionPanel(state="collapsed"),
        time_panel(duration_s),
    )


def class_blueprint(title: str, plots: dict[str, str], duration_s: float | None = None) -> rrb.Blueprint:
    """Layout of a ClassRecording: the classified points in a cross-section (xy) and in 3-D;
    the key, the legend and one plot per entry of ``plots`` (entity -> view name)."""
    return rrb.Blueprint(
        rrb.Horizontal(
            annotation_colored(rrb.Spatial2DView, f"{SECTION}/xy", f"{title}: cross-section xy"),
            annotation_colored(rrb.Spatial3DView, PARTICLES, title),
            rrb.Vertical(
                key_view(CLASS_KEY, "Colours"),
                rrb.TextDocumentView(origin=CLASS_LEGEND, name="Legend"),
                *(rrb.TimeSeriesView(origin=origin, name=name) for origin, name in plots.items()),
                row_shares=[2, 2] + [2] * len(plots),
            ),
            column_shares=[3, 3, 2],
        ),
        rrb.BlueprintPanel(state="collapsed"),
        rrb.SelectionPanel(state="collapsed"),
        time_panel(duration_s),
    )


def log_ticks(lo: float, hi: float, most: int = 7) -> list[float]:
    """Round values (1, 2, 5 x 10^k; fewer where they crowd) between 10^lo and 10^hi, for the
    ticks of a logarithmic colour bar: at least the two ends when nothing round lies between."""
    decades = range(math.floor(lo) - 1, math.ceil(hi) + 1)
    for mantissas, decade_step in (((1, 2, 5), 1), ((1, 3), 1), ((1,), 1), ((1,), 2), ((1,), 5), ((1,), 10)):
        ticks = [m * 10.0**k for k in decades if k % decade_step == 0 for m in mantissas]
        ticks = [t for t in ticks if lo <= math.log10(t) <= hi]
        if len(ticks) <= most:
            break
    if len(ticks) < 2:
        ticks = sorted(set(ticks) | {10.0**lo, 10.0**hi})
    return ticks


def tick_label(value: float) -> str:
    """A tick's value as written by hand: 0.05, 300, 5000, 2e+04."""
    if 1e-2 <= abs(value) < 1e4:
        return f"{value:.4g}"
    return f"{value:.2g}"
