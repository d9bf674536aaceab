"""The time-step limiter's neighbour pass: each particle's least neighbour value (gather)."""

import collections

import taichi as ti

from .grid import GridTables
from .neighbours import Grid, search_grid
from .types import Ints, Reals, Vectors

LeastContext = collections.namedtuple("LeastContext", "values")


@ti.func
def least_batch(least, i, x_image, support, found: ti.template(), n_found, before, context: ti.template()):
    for k in range(n_found):
        least[0] = ti.min(least[0], context.values[found[k]])
    return least


@ti.kernel
def neighbour_min(
    position: Vectors,
    smoothing_length: Reals,
    values: Ints,
    least: Ints,
    tables: GridTables,
    periodic_box: ti.math.vec3,
    gamma: float,
    only_above: ti.i32,
):
    """least[i] = min of values[j] over the j within gamma h_i of particle i (i included);
    values[i] itself where that is at most only_above (no search)."""
    grid = ti.static(Grid(tables, periodic_box))
    context = ti.static(LeastContext(values))
    for i in position:
        if values[i] <= only_above:
            least[i] = values[i]
            continue
        start = ti.Vector([values[i]], dt=ti.i32)
        found, _, _ = search_grid(i, position[i], gamma * smoothing_length[i], grid, True, least_batch, start, context)
        least[i] = found[0]
