"""The summary of the particles a step ends with: float64 sums for the conservation diagnostics and
the counts of particles failing the step checks, defined here on host arrays and reproduced by
every backend's device kernels."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

# summarise(): the arrays it reads, and the layout of the per-block rows the kernels write
SUMMARY_ARRAYS = ("position", "velocity", "mass", "internal_energy", "potential", "density", "smoothing_length")
SUMMARY_SUMS = 16  # m v (3), m x_a v_b (9, row-major), m |v|^2, m u, m phi, m |x|^2
SUMMARY_COUNTS = ("non_finite", "bad_density", "smoothing_length_outside", "negative_internal_energy")
SUMMARY_CHUNK = 1 << 15  # particles converted to float64 at a time on the host: they stay in the cache


@dataclass(frozen=True)
class StateSummary:
    """The simulator's view of the particles after a step, from one pass over them:
    float64 sums for the conservation diagnostics, and the number of particles that fail
    each step check (sim/guards.py), so that a step reads no particle array back unless a
    check fails.

    momentum = sum m v; moments[a, b] = sum m x_a v_b; twice_kinetic = sum m |v|^2;
    internal = sum m u; twice_potential = sum m phi; mass_radius2 = sum m |x|^2.
    counts: non_finite (x, v, u or phi not finite), bad_density (not finite and > 0),
    smoothing_length_outside (h outside [h_lo, h_hi], or not a number),
    negative_internal_energy (u < 0)."""

    momentum: np.ndarray
    moments: np.ndarray
    twice_kinetic: float
    internal: float
    twice_potential: float
    mass_radius2: float
    counts: dict[str, int]

    @classmethod
    def from_rows(cls, sums: np.ndarray, counts: np.ndarray) -> StateSummary:
        """From rows of partial sums (rows x SUMMARY_SUMS) and counts (rows x SUMMARY_COUNTS),
        added in row order, so that the result does not depend on thread scheduling."""
        total = np.asarray(sums, dtype=np.float64).sum(axis=0)
        count = np.asarray(counts, dtype=np.int64).sum(axis=0)
        return cls(
            total[0:3].copy(),
            total[3:12].reshape(3, 3).copy(),
            *(float(value) for value in total[12:16]),
            dict(zip(SUMMARY_COUNTS, (int(c) for c in count))),
        )


def finite_range(lo: float, hi: float) -> tuple[float, float]:
    """[lo, hi] with infinite ends replaced by the largest float64s, for kernels: compiled
    with fast-math flags, they may assume that no operand is infinite."""
    largest = float(np.finfo(np.float64).max)
    return max(lo, -largest), min(hi, largest)


def summarise_arrays(arrays: dict[str, np.ndarray], h_lo: float, h_hi: float) -> StateSummary:
    """StateSummary of host arrays (SUMMARY_ARRAYS): the definition that the device kernels
    of the backends reproduce.  BLAS products over chunks converted to float64."""
    h_lo, h_hi = finite_range(h_lo, h_hi)  # as the kernels see them: an infinite h is outside
    n = len(arrays["mass"])
    sums = np.zeros(((n + SUMMARY_CHUNK - 1) // SUMMARY_CHUNK, SUMMARY_SUMS))
    counts = np.zeros((len(sums), len(SUMMARY_COUNTS)), dtype=np.int64)
    with np.errstate(invalid="ignore", over="ignore"):  # a non-finite value is counted, not warned of
        for row, first in enumerate(range(0, n, SUMMARY_CHUNK)):
            chunk = {name: arrays[name][first : first + SUMMARY_CHUNK].astype(np.float64) for name in SUMMARY_ARRAYS}
            x, v, m, u, phi = (chunk[k] for k in ("position", "velocity", "mass", "internal_energy", "potential"))
            momentum = v * m[:, None]
            sums[row, 0:3] = m @ v
            sums[row, 3:12] = (x.T @ momentum).ravel()
            sums[row, 12:16] = np.vdot(momentum, v), m @ u, m @ phi, np.vdot(x * m[:, None], x)
            finite = np.isfinite(x).all(axis=1) & np.isfinite(v).all(axis=1) & np.isfinite(u) & np.isfinite(phi)
            rho, h = chunk["density"], chunk["smoothing_length"]
            counts[row] = (
                np.count_nonzero(~finite),
                np.count_nonzero(~(np.isfinite(rho) & (rho > 0))),
                np.count_nonzero(~((h >= h_lo) & (h <= h_hi))),
                np.count_nonzero(u < 0),
            )
    return StateSummary.from_rows(sums, counts)
