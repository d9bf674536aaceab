"""Partner lists: the pairs (j, i) whose larger support, i's, holds j while j's does not
(r_ij >= H_j), so that j, which will not find i in its own search, gets i from its list.
A pass appends such pairs while it searches i's neighbours (append_partners); the host
then sorts them into one list per particle, in increasing partner index (exclusive_scan,
list_partners), so that the partner sums run in a fixed order.  The force pass builds them
(kernels/taichi/forces.py), and so does REMIX's gradient pass, whose moments take every
neighbour within either support (kernels/taichi/remix.py).
"""

import taichi as ti

from .types import Ints, PairList


@ti.kernel
def exclusive_scan(counts: Ints, offsets: Ints, total: Ints):
    """offsets[i] = counts[0] + ... + counts[i-1] and total[0] = the sum (serial)."""
    running = 0
    ti.loop_config(serialize=True)
    for i in range(counts.shape[0]):
        offsets[i] = running
        running += counts[i]
    total[0] = running


@ti.kernel
def list_partners(
    partner_pairs: PairList,
    pair_total: Ints,
    incoming_count: Ints,
    incoming_offset: Ints,
    incoming_fill: Ints,
    incoming: Ints,
):
    """Sort the pairs (j, i) that a pass appended, in whatever order its threads
    reached them, into one list per j of its partners i, in increasing i: the partner sums
    then run in a fixed order (incoming_fill must be zero on entry)."""
    for p in range(pair_total[0]):
        pair = partner_pairs[p]
        slot = ti.atomic_add(incoming_fill[pair[0]], 1)
        incoming[incoming_offset[pair[0]] + slot] = pair[1]
    for j in incoming_count:  # insertion sort of j's short list
        start = incoming_offset[j]
        for a in range(start + 1, start + incoming_count[j]):
            value = incoming[a]
            b = a - 1
            while b >= start and incoming[b] > value:
                incoming[b + 1] = incoming[b]
                b -= 1
            incoming[b + 1] = value


@ti.func
def append_partners(i, partners: ti.template(), n_partners, p: ti.template()):
    """Append (j, i) for the first n_partners entries j of partners (while partner_pairs has
    room: pair_total counts them all) and count each in incoming_count[j]."""
    capacity = p.arrays.partner_pairs.shape[0]
    if n_partners > 0:
        first = ti.atomic_add(p.arrays.pair_total[0], n_partners)
        for k in range(n_partners):
            j = partners[k]
            ti.atomic_add(p.arrays.incoming_count[j], 1)
            if first + k < capacity:
                p.arrays.partner_pairs[first + k] = ti.math.ivec2(j, i)
