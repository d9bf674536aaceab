"""Planetsim's tree gravity and fast multipole method against pytreegrav on the same
positions, all checked against a float64 direct sum on a random subset of particles.

    python benchmarks/gravity_vs_pytreegrav.py                  # impact initial conditions, 1e5 particles
    python benchmarks/gravity_vs_pytreegrav.py --n 1000000
    python benchmarks/gravity_vs_pytreegrav.py --ic plummer --softening 1e-3
    python benchmarks/gravity_vs_pytreegrav.py --n 1000000 --theta 0.7 0.8 --precision f32
    python benchmarks/gravity_vs_pytreegrav.py --fmm-theta 0.4 0.5 --criteria s/(d-delta)

Both codes use the GADGET-2 spline softening, Newtonian beyond 2.8 epsilon (pytreegrav's
softening argument is that support radius, so it gets 2.8 epsilon), quadrupoles, and each
--theta (default 0.7).  planetsim runs with its default criterion, s/(d - delta) < theta with
delta the centre of mass's offset from the cell centre (pytreegrav's too), and with the
paper's s/d < theta (gravity.offset_guard = false); its fast multipole method (gravity.method
= fmm) with each --fmm-theta, cell pairs used when (r_A + r_B)/d < theta.  Printed: time of one evaluation once
compiled (best of --repeats; planetsim's includes the Morton sort and the tree build, as
pytreegrav's includes its tree build), the first call (planetsim: kernels compiled or
loaded from Taichi's cache; pytreegrav: numba's JIT, on a small problem first), and the RMS
and largest relative force error on the subset, and the momentum error |sum m a| / sum m |a|
over all particles (zero for exactly mutual forces).  Softening: the simulator's default for the
impact scene (the mean initial h), or --softening.
"""

from __future__ import annotations

import argparse
import importlib.util
import sys
import time

import numpy as np
from common import ROOT, commit, impact_initial_conditions, log, machine, print_table

sys.path.insert(0, str(ROOT))

from kernels import create_backend  # noqa: E402
from kernels.params import SOFTENING_SUPPORT  # noqa: E402
from kernels.reference import softened_kernel  # noqa: E402
from sim.params import gravity_params  # noqa: E402
from sim.problems.plummer import plummer_positions  # noqa: E402
from sim.report.runs import timed  # noqa: E402


def particles(args):
    """Positions, masses, G and softening epsilon."""
    if args.ic == "impact":
        ic, G, softening = impact_initial_conditions(args.n)
        return ic.position, ic.mass, G, args.softening or softening
    position = plummer_positions(args.n, 1.0, 20.0, np.random.default_rng(7))
    return position, np.full(args.n, 1.0 / args.n), 1.0, args.softening or 1e-3


def direct_sum(targets: np.ndarray, position, mass, G: float, softening: float) -> np.ndarray:
    """Spline-softened (GADGET-2) accelerations at position[targets], float64, every source."""
    x = np.asarray(position, dtype=np.float64)
    out = np.empty((len(targets), 3))
    chunk = max(1, 2_000_000 // len(mass))
    for start in range(0, len(targets), chunk):
        i = targets[start : start + chunk]
        d = x[None, :, :] - x[i, None, :]  # (targets, sources, 3)
        factor, _ = softened_kernel(np.sqrt(np.einsum("tsk,tsk->ts", d, d)), SOFTENING_SUPPORT * softening)
        out[start : start + len(i)] = G * np.einsum("ts,s,tsk->tk", factor, mass, d)  # zero for the particle itself
    return out


def errors(acc: np.ndarray, exact: np.ndarray) -> tuple[float, float]:
    e = np.linalg.norm(acc - exact, axis=1) / np.linalg.norm(exact, axis=1)
    return float(np.sqrt(np.mean(e * e))), float(e.max())


def planetsim(args, precision: str, theta: float, offset_guard: bool, position, mass, G, softening, method="tree"):
    n = len(mass)
    b = create_backend(args.backend, n, precision=precision, threads=args.threads)
    b.set_arrays(position=position, mass=mass, id=np.arange(n))
    params = gravity_params(
        constant=G, theta=theta, softening=softening, quadrupole=True, offset_guard=offset_guard, method=method
    )

    def evaluate():
        b.sort()
        b.build_tree(params)
        return b.gravity(params)

    _, first = timed(evaluate)
    stats, seconds = timed(evaluate, args.repeats)
    got = b.get_arrays("id", "acceleration_gravity")
    acc = np.empty((n, 3))
    acc[got["id"]] = got["acceleration_gravity"]
    return acc, seconds, first, stats["interactions_mean"]


def momentum_error(acc: np.ndarray, mass: np.ndarray) -> float:
    """|sum m a| / sum m |a|, in float64."""
    force = mass[:, None] * acc
    return float(np.linalg.norm(force.sum(axis=0)) / np.linalg.norm(force, axis=1).sum())


def pytreegrav_accel(args, theta: float, position, mass, G, softening):
    import numba
    import pytreegrav

    if args.threads:
        numba.set_num_threads(args.threads)
    support = np.full(len(mass), SOFTENING_SUPPORT * softening)

    def evaluate(k=None):
        s = slice(None, k)
        return pytreegrav.Accel(position[s], mass[s], support[s], G=G, theta=theta, quadrupole=True,
                                parallel=True, method="tree")  # fmt: skip

    _, jit = timed(lambda: evaluate(min(len(mass), 2000)))  # numba compiles on the first call
    acc, seconds = timed(evaluate, args.repeats)
    return acc, seconds, jit


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--n", type=int, default=100_000)
    parser.add_argument("--ic", default="impact", choices=["impact", "plummer"], help="positions")
    parser.add_argument("--softening", type=float, help="epsilon (default: impact: mean initial h; plummer: 1e-3)")
    parser.add_argument("--theta", type=float, nargs="+", default=[0.7], help="opening angles, each a set of rows")
    parser.add_argument("--fmm-theta", type=float, nargs="*", default=[0.4, 0.5], help="the fmm's opening angles")
    parser.add_argument("--criteria", nargs="+", default=["s/(d-delta)", "s/d"], choices=["s/(d-delta)", "s/d"],
                        help="the tree's opening criteria")  # fmt: skip
    parser.add_argument("--precision", nargs="+", default=["f32", "f64"], choices=["f32", "f64"])
    parser.add_argument("--sample", type=int, default=1000, help="particles checked against the direct sum")
    parser.add_argument("--repeats", type=int, default=3, help="timed evaluations (best is shown)")
    parser.add_argument("--backend", default="taichi")
    parser.add_argument("--threads", type=int, default=0, help="0: all cores (planetsim and numba)")
    args = parser.parse_args()

    position, mass, G, softening = particles(args)
    n = len(mass)
    subset = np.sort(np.random.default_rng(11).choice(n, min(args.sample, n), replace=False))
    start = time.perf_counter()
    exact = direct_sum(subset, position, mass, G, softening)
    log(f"direct sum on {len(subset)} particles: {time.perf_counter() - start:.1f} s")
    rows = []
    have_pytreegrav = importlib.util.find_spec("pytreegrav") is not None
    if not have_pytreegrav:
        log("pytreegrav is not installed (pip install pytreegrav): its rows are left out")

    def planetsim_rows(method, theta, offset_guard):
        criterion = "(r_A + r_B)/d" if method == "fmm" else "s/(d - delta)" if offset_guard else "s/d"
        for precision in args.precision:
            acc, seconds, first, terms = planetsim(
                args, precision, theta, offset_guard, position, mass, G, softening, method
            )
            errs = errors(acc[subset], exact)
            code = f"planetsim {args.backend} {method}"
            rows.append([code, theta, criterion, precision, seconds, first, *errs, momentum_error(acc, mass), terms])
            log(f"{code} theta {theta} {criterion} {precision}: {seconds:.3f} s")

    for theta in args.theta:
        for criterion in args.criteria:
            planetsim_rows("tree", theta, criterion == "s/(d-delta)")
        if have_pytreegrav:
            acc, seconds, jit = pytreegrav_accel(args, theta, position, mass, G, softening)
            errs = [*errors(acc[subset], exact), momentum_error(acc, mass)]
            rows.append(["pytreegrav", theta, "s/(d - delta)", "f64", seconds, jit, *errs, None])
            log(f"pytreegrav theta {theta}: {seconds:.3f} s (JIT {jit:.1f} s)")
    for theta in args.fmm_theta:
        planetsim_rows("fmm", theta, True)
    print_table(
        ["code", "theta", "node used when ... < theta", "precision", "time [s]", "first call [s]",
         "RMS relative error", "max relative error", "momentum error", "interactions per particle"],
        rows,
        f"Gravity, {args.ic} initial conditions, N = {n}, quadrupoles, softening "
        f"{softening:.4g} (spline support {SOFTENING_SUPPORT * softening:.4g}); errors against a float64 direct sum on "
        f"{len(subset)} random particles; {machine()}, commit {commit()}",
    )  # fmt: skip


if __name__ == "__main__":
    main()
