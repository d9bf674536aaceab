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

BOUND_MASS_FRACTION = 0.99
"""The framing holds this fraction of the mass nearest the centre of mass (escapers left out)."""

# Statistics key -> (entity path, series name shown in the plot legend, colour). The colours
# differ within each plot: x/y/z red/green/blue as the axes of the 3-D view.
STAT_SERIES: dict[str, tuple[str, str, tuple[int, int, int]]] = {
    "E_kin": ("stats/energy/kinetic", "kinetic E_kin", (230, 85, 13)),
    "E_int": ("stats/energy/internal", "internal E_int", (240, 200, 40)),
    "E_pot": ("stats/energy/potential", "potential E_pot", (60, 120, 230)),
    "E_tot": ("stats/energy/total", "total E_tot", (235, 235, 235)),
    "p_x": ("stats/momentum/x", "p_x", (230, 60, 60)),
    "p_y": ("stats/momentum/y", "p_y", (70, 190, 70)),
    "p_z": ("stats/momentum/z", "p_z", (70, 130, 240)),
    "L_x": ("stats/angular_momentum/x", "L_x", (230, 60, 60)),
    "L_y": ("stats/angular_momentum/y", "L_y", (70, 190, 70)),
    "L_z": ("stats/angular_momentum/z", "L_z", (70, 130, 240)),
    "dt": ("stats/dt", "time step dt", (200, 200, 200)),
}
OTHER_STATS = "stats/other"
# colours of the other series, in the order they first appear (Okabe-Ito, then greys)
OTHER_SERIES_RGB = [
    (230, 159, 0),
    (86, 180, 233),
    (0, 158, 115),
    (240, 228, 66),
    (0, 114, 178),
    (213, 94, 0),
    (204, 121, 167),
    (170, 170, 170),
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


def eye_controls(frame: Frame) -> rrb.EyeControls3D:
    """A camera looking at the centre of mass from above the orbital plane (xy), far enough
    that a sphere of the frame's radius fits the view, following the centre."""
    direction = np.array([0.0, -0.8, 0.6])
    return rrb.EyeControls3D(
        position=frame.centre + 2.6 * frame.radius * direction,
        look_target=frame.centre,
        eye_up=[0.0, 0.0, 1.0],
        tracking_entity=CENTRE,
    )


def section_bounds(frame: Frame) -> rrb.VisualBounds2D:
    """The cross-section views' extent: the frame's radius around the centre (sections are
    logged relative to the centre of mass)."""
    r = 1.1 * frame.radius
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


def run_blueprint(frame: Frame | None, duration_s: float | None, density_unit: str) -> rrb.Blueprint:
    """The run recording's layout: the cross-sections (tabs: plane xy or xz, coloured by
    density or material) beside the 3-D view (the same two colourings); a right column with
    the colour bar, the material key, the conservation plots and the legends' text."""
    bounds = {} if frame is None else {"visual_bounds": section_bounds(frame)}
    eye = {} if frame is None else {"eye_controls": eye_controls(frame)}
    sections = []
    for plane in SECTION_PLANES:
        origin = f"{SECTION}/{plane}"
        sections.append(rrb.Spatial2DView(origin=origin, name=f"Cross-section {plane}: density", **bounds))
        sections.append(annotation_colored(rrb.Spatial2DView, origin, f"Cross-section {plane}: material", **bounds))
    three_d = [
        rrb.Spatial3DView(origin=PARTICLES, name="3-D: density", **eye),
        annotation_colored(rrb.Spatial3DView, PARTICLES, "3-D: material", **eye),
    ]
    plots = rrb.Tabs(
        rrb.TimeSeriesView(origin="stats/energy", name="Energy"),
        rrb.TimeSeriesView(origin="stats/momentum", name="Momentum"),
        rrb.TimeSeriesView(origin="stats/angular_momentum", name="Angular momentum"),
        rrb.TimeSeriesView(origin="stats/dt", name="Time step"),
        rrb.TimeSeriesView(origin=OTHER_STATS, name="Other"),
    )
    legends = rrb.Tabs(
        rrb.TextDocumentView(origin=SCALE_TEXT, name="Density scale"),
        rrb.TextDocumentView(origin=MATERIAL_LEGEND, name="Materials"),
    )
    right = rrb.Vertical(
        rrb.Spatial2DView(origin=COLORBAR, name=f"log density [{density_unit}]"),
        key_view(MATERIAL_KEY, "Material colours"),
        plots,
        legends,
        row_shares=[1, 2, 4, 3],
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
    """A tick's value in at most three significant digits: 0.05, 300, 2e+04."""
    if 1e-2 <= abs(value) < 1e5:
        return f"{value:.3g}"
    return f"{value:.2g}"
