"""Reductions over particles without atomics on one shared value.

Each block of BLOCK consecutive particles is reduced serially by one thread into a slot of
its own, and the host reduces the few slots (245 at 1e6 particles).  Both threads
updating one value with float atomics (a compare-and-swap loop on one cache line) took
0.1 s per reduction at 1e6 particles; blocks also make the result independent of how the
threads are scheduled.
"""

import taichi as ti

BLOCK = 4096


@ti.pyfunc
def block_count(n):
    """Blocks of n particles (n >= 1); callable from kernels and from Python."""
    return (n + BLOCK - 1) // BLOCK


@ti.func
def block_end(block, n):
    return ti.min((block + 1) * BLOCK, n)
