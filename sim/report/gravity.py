"""The gravity sweep: tree gravity and the fast multipole method against direct summation
for each opening angle and multipole setting, with pytreegrav beside it where it is
installed."""

from __future__ import annotations

import numpy as np

from kernels import backend_class, create_backend
from kernels.params import SOFTENING_SUPPORT

from ..params import gravity_params
from ..problems.plummer import plummer_positions
from .runs import timed
from .tables import Row


def gravity_sweep(
    n: int, backend: str, precision: str, log, thetas=(1.0, 0.7, 0.5, 0.3), compare_pytreegrav: bool = True
) -> list[Row]:
    """Tree gravity (and the fmm, on a backend that has it) on a Plummer sphere of n
    particles against direct summation, for each opening angle in thetas and multipole
    setting: the RMS relative force error and the
    best of three wall times (extra: the 99th percentile and largest error, interactions a
    particle, and the direct sum's time); with compare_pytreegrav, pytreegrav's too."""
    rng = np.random.default_rng(7)
    position = plummer_positions(n, 1.0, 20.0, rng)
    mass = np.full(n, 1.0 / n)
    softening = 1e-3
    b = create_backend(backend, n, precision=precision)
    b.set_arrays(position=position, mass=mass, id=np.arange(n))
    b.sort()
    ids = b.get_arrays("id")["id"]
    direct = gravity_params(method="direct", softening=softening)
    b.gravity(direct)  # compile outside the timing
    _, direct_seconds = timed(lambda: b.gravity(direct))
    exact = np.empty((n, 3))
    exact[ids] = b.get_arrays("acceleration_gravity")["acceleration_gravity"]
    norm = np.linalg.norm(exact, axis=1)
    rows = []

    def errors(acc):
        e = np.linalg.norm(acc - exact, axis=1) / norm
        return float(np.sqrt(np.mean(e * e))), float(np.percentile(e, 99)), float(e.max())

    # the offset guard's cost: the paper's s/d < theta with quadrupoles, beside the default;
    # and the fast multipole method (its theta bounds (r_A + r_B)/d) where the backend has it
    settings = [("tree", False, True), ("tree", True, True), ("tree", True, False)]
    if "fmm" in backend_class(backend).gravity_methods:
        settings.append(("fmm", True, True))
    for method, quadrupole, offset_guard in settings:
        for theta in thetas:
            params = gravity_params(
                theta=theta, softening=softening, quadrupole=quadrupole, offset_guard=offset_guard, method=method
            )

            def evaluate():
                b.build_tree(params)
                return b.gravity(params)

            evaluate()  # compile outside the timing
            stats, seconds = timed(evaluate, repeats=3)
            acc = np.empty((n, 3))
            acc[ids] = b.get_arrays("acceleration_gravity")["acceleration_gravity"]
            rms, p99, worst = errors(acc)
            criterion = " fmm" if method == "fmm" else "" if offset_guard else " s/d"
            name = f"planetsim{criterion} theta={theta} {'quadrupole' if quadrupole else 'monopole'}"
            rows.append(
                Row(
                    "gravity",
                    name,
                    rms,
                    seconds,
                    {
                        "p99": p99,
                        "max": worst,
                        "interactions": stats["interactions_mean"],
                        "direct_seconds": direct_seconds,
                    },
                )
            )
            log(f"gravity: {name}: RMS {rms:.2e} in {seconds:.3f} s")
    if not compare_pytreegrav:
        return rows
    try:
        import pytreegrav
    except ImportError:
        log("gravity: pytreegrav not installed; its rows are left out (pip install pytreegrav)")
        return rows
    support = np.full(n, SOFTENING_SUPPORT * softening)  # pytreegrav's softening is the spline support
    for quadrupole in (False, True):
        for theta in thetas:

            def evaluate():
                return pytreegrav.Accel(position, mass, support, theta=theta, quadrupole=quadrupole, parallel=True)

            evaluate()  # numba compiles on the first call
            acc, seconds = timed(evaluate, repeats=2)
            rms, p99, worst = errors(acc)
            name = f"pytreegrav theta={theta} {'quadrupole' if quadrupole else 'monopole'}"
            rows.append(Row("gravity", name, rms, seconds, {"p99": p99, "max": worst, "interactions": float("nan")}))
            log(f"gravity: {name}: RMS {rms:.2e} in {seconds:.3f} s")
    return rows
