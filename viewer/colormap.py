"""Density -> colour mapping for particle points.

Rerun's Points3D has no scalar colour map, so colours are computed here. Each point gets one
packed 0xRRGGBBAA uint32 (Rerun's native ``Color`` layout) looked up in a 256-entry table:
that costs a few ms per 1e6 points, whereas passing (N, 3) uint8 arrays is ~20x slower.
"""

from __future__ import annotations

import numpy as np

# Degree-6 polynomial fit of matplotlib's viridis (Matt Zucker, shadertoy.com/view/WlfXRN):
# rgb(t) = sum_k C[k] * t**k for t in [0, 1]. Within 5/255 per channel of the reference
# table at the entries checked (0, 64, 128, 191, 255); viridis is perceptually uniform and
# readable by colour-blind viewers. Generating it avoids a matplotlib dependency.
_VIRIDIS_POLY = np.array(
    [
        [0.2777273272234177, 0.005407344544966578, 0.3340998053353061],
        [0.1050930431085774, 1.404613529898575, 1.384590162594685],
        [-0.3308618287255563, 0.214847559468213, 0.09509516302823659],
        [-4.634230498983486, -5.799100973351585, -19.33244095627987],
        [6.228269936347081, 14.17993336680509, 56.69055260068105],
        [4.776384997670288, -13.74514537774601, -65.35303263337234],
        [-5.435455855934631, 4.645852612178535, 26.3124352495832],
    ]
)

N_COLORS = 256
"""Number of colour bins spanning the log10 density range."""

INVALID_RGB = (128, 128, 128)
"""Grey used for density that has no logarithm (NaN or negative): viridis has no greys."""


def viridis_rgb(n: int = N_COLORS) -> np.ndarray:
    """The viridis table sampled at ``n`` evenly spaced points, as (n, 3) uint8 sRGB."""
    t = np.linspace(0.0, 1.0, n)[:, None]
    rgb = np.zeros((n, 3))
    for coeff in _VIRIDIS_POLY[::-1]:  # Horner's scheme
        rgb = rgb * t + coeff
    return np.clip(np.rint(rgb * 255.0), 0, 255).astype(np.uint8)


def _pack_rgba(rgb: np.ndarray) -> np.ndarray:
    """(n, 3) uint8 -> (n,) uint32 0xRRGGBBAA with opaque alpha."""
    r, g, b = (rgb[:, i].astype(np.uint32) for i in range(3))
    return (r << 24) | (g << 16) | (b << 8) | np.uint32(0xFF)


# Entries 0..255 are viridis, entry 256 is the colour for invalid density.
_LUT = _pack_rgba(np.vstack([viridis_rgb(), np.array([INVALID_RGB], dtype=np.uint8)]))


def density_colors(density: np.ndarray, log10_range: tuple[float, float]) -> np.ndarray:
    """Map density to packed RGBA colours (uint32 0xRRGGBBAA, one per point).

    ``log10_range = (lo, hi)`` are log10 of the densities at the two ends of the scale, in
    the same units as ``density``. The range is split into 256 equal bins in log10: log10(d) = lo
    maps to the first viridis colour (dark purple), hi to the last (yellow). Values outside
    the range are clipped to the ends, so zero density (log10 = -inf) gets the low colour and
    +inf the high one. NaN and negative density get grey ``INVALID_RGB``.
    """
    lo, hi = float(log10_range[0]), float(log10_range[1])
    if not hi > lo:
        raise ValueError(f"log10_range must have hi > lo, got {log10_range}")
    with np.errstate(divide="ignore", invalid="ignore"):
        x = np.log10(np.asarray(density, dtype=np.float32))
    x -= np.float32(lo)
    x *= np.float32(N_COLORS / (hi - lo))
    np.clip(x, 0, N_COLORS - 1, out=x)  # keeps NaN
    x[np.isnan(x)] = N_COLORS  # the invalid-colour entry
    return _LUT[x.astype(np.intp)]


# Colours of the material view, by SWIFT/WoMa material id (sim/eos/materials.py): iron greys,
# rock browns and oranges, water and ice blues, gases pale. Ids not listed get a colour of
# the Okabe-Ito palette (distinguishable with the common colour-vision deficiencies).
MATERIAL_RGB: dict[int, tuple[int, int, int]] = {
    0: (86, 180, 233),  # ideal gas: sky blue
    1: (160, 200, 240),
    2: (190, 170, 230),
    100: (110, 110, 125),  # Tillotson iron: grey
    101: (204, 121, 167),  # Tillotson granite: reddish purple
    102: (0, 90, 200),  # Tillotson water: blue
    103: (120, 80, 50),  # Tillotson basalt: brown
    104: (170, 225, 250),  # Tillotson ice: pale blue
    200: (240, 228, 66),  # HM80 H-He: yellow
    201: (120, 210, 220),
    202: (170, 110, 60),
    300: (90, 90, 105),
    301: (140, 95, 60),
    302: (30, 110, 230),
    303: (60, 130, 240),
    304: (80, 150, 250),
    305: (250, 240, 150),
    306: (250, 220, 180),
    307: (245, 235, 120),
    400: (230, 159, 0),  # ANEOS forsterite: orange
    401: (130, 130, 145),  # ANEOS iron: grey
    402: (70, 70, 85),  # ANEOS Fe85Si15: dark grey
    800: (240, 200, 50),  # planetsim's polytrope: gold
}
_OKABE_ITO = [
    (0, 114, 178), (213, 94, 0), (0, 158, 115), (204, 121, 167), (230, 159, 0), (86, 180, 233), (240, 228, 66)
]  # fmt: skip


def material_rgb(material_id: int) -> tuple[int, int, int]:
    """The colour of a material in the material view (any id gets one, always the same)."""
    return MATERIAL_RGB.get(int(material_id), _OKABE_ITO[int(material_id) % len(_OKABE_ITO)])


# Density classes: a particle's log10 density as a class id, which the views colour through
# the annotation context. The colour scale then lives in that one static context: it is
# re-logged when the run's range widens, and the viewer recolours every frame, the ones
# already written included (a file's last context is the one shown).
DENSITY_CLASS_OFFSET = 1000
"""The first density class; the ids below are materials' (SWIFT/WoMa ids are below 1000)."""
INVALID_DENSITY_CLASS = DENSITY_CLASS_OFFSET - 1
"""The class of NaN and negative densities (grey)."""
DENSITY_CLASS_DEX = 0.01
"""The width of a density class in log10 density."""
DENSITY_CLASS_ORIGIN = -300.0
"""log10 of the density of class DENSITY_CLASS_OFFSET; the last class, 65535, is at +345."""
LAST_DENSITY_CLASS = 65535


def density_classes(density: np.ndarray) -> np.ndarray:
    """The class of each density (uint16): log10 density in steps of DENSITY_CLASS_DEX,
    zero in the first class and +inf in the last, NaN and negative densities invalid."""
    with np.errstate(divide="ignore", invalid="ignore"):
        x = (np.log10(np.asarray(density, dtype=np.float64)) - DENSITY_CLASS_ORIGIN) / DENSITY_CLASS_DEX
    invalid = np.isnan(x)
    x = np.clip(np.rint(np.where(invalid, 0.0, x)), 0, LAST_DENSITY_CLASS - DENSITY_CLASS_OFFSET)
    classes = (x + DENSITY_CLASS_OFFSET).astype(np.uint16)
    classes[invalid] = INVALID_DENSITY_CLASS
    return classes


def density_class_rgb(classes: np.ndarray, log10_range: tuple[float, float]) -> np.ndarray:
    """(n, 3) uint8: the colour of each density class (its density's, density_colors)."""
    classes = np.asarray(classes, dtype=np.int64)
    log10 = DENSITY_CLASS_ORIGIN + (classes - DENSITY_CLASS_OFFSET) * DENSITY_CLASS_DEX
    with np.errstate(over="ignore"):
        packed = density_colors(np.where(classes == INVALID_DENSITY_CLASS, np.nan, 10.0**log10), log10_range)
    return np.stack([(packed >> shift) & 0xFF for shift in (24, 16, 8)], axis=1).astype(np.uint8)


def density_class_value(density_class: int) -> float:
    """The density at the centre of a (valid) class."""
    return 10.0 ** (DENSITY_CLASS_ORIGIN + (int(density_class) - DENSITY_CLASS_OFFSET) * DENSITY_CLASS_DEX)
