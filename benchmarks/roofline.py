"""How close the tree gravity runs to this machine's arithmetic rate: the tree against its own
kinds of term summed directly (every target against every source, contiguous, no walk), in
one process, Taichi on the CPU threads.

    python benchmarks/roofline.py                # impact initial conditions, 1e6 particles, f32
    python benchmarks/roofline.py --n 300000 --direct 10000

The direct sums use the tree's own loops (kernels/taichi/gravity.py): ``particle_sum``, the
spline-softened particle pair, and ``multipole_sum``, the Newtonian quadrupole multipole, for
--direct targets against --direct sources.  For the tree (Morton sort, build and gravity, best
of --repeats), with its walk groups and with groups of one leaf: the time, the terms per
particle, and the time those terms take at the faster of the two direct rates, as if walking
and list-making were free.  That is a lower bound on any tree walk with these terms on this
machine.
"""

import argparse
import dataclasses

import numpy as np
import taichi as ti
from common import commit, impact_initial_conditions, log, machine, print_table

from kernels import create_backend
from kernels.groups import MULTIPOLE_COMPONENTS
from kernels.params import SOFTENING_SUPPORT, GravityParams
from kernels.taichi import gravity as gravity_kernels
from kernels.taichi import runtime
from kernels.taichi.types import Ints, Reals, Vectors
from sim.params import gravity_params
from sim.report.runs import timed


@ti.kernel
def direct_multipoles(
    targets: Vectors,
    x: Reals, y: Reals, z: Reals, m: Reals,
    qxx: Reals, qxy: Reals, qxz: Reals, qyy: Reals, qyz: Reals, qzz: Reals, trace: Reals,
    out: Vectors,
):  # fmt: skip
    """Every target against every multipole of the list: Newtonian, with quadrupoles."""
    multipoles = ti.static((x, y, z, m, qxx, qxy, qxz, qyy, qyz, qzz, trace))
    for i in targets:
        total = gravity_kernels.multipole_sum(False, True, targets[i], 0, x.shape[0], multipoles, 0.0)
        out[i] = ti.math.vec3(total[0], total[1], total[2])


@ti.kernel
def direct_pairs(targets: Vectors, x: Reals, y: Reals, z: Reals, m: Reals, index: Ints, out: Vectors,
                 softening_support: float):  # fmt: skip
    """Every target against every source particle: the spline-softened pair."""
    for i in targets:
        total = gravity_kernels.particle_sum(-1, targets[i], 0, x.shape[0], x, y, z, m, index, softening_support)
        out[i] = ti.math.vec3(total[0], total[1], total[2])


def device_array(values: np.ndarray):
    """A Taichi copy of a numpy array: i32 for integers, else f32 (vec3 for an (n, 3) array)."""
    dtype = ti.i32 if values.dtype.kind == "i" else ti.f32
    array = ti.ndarray(dtype, values.shape[0]) if values.ndim == 1 else ti.Vector.ndarray(3, dtype, values.shape[0])
    array.from_numpy(np.ascontiguousarray(values, dtype=np.int32 if dtype == ti.i32 else np.float32))
    return array


def rate(kernel, sources: list[np.ndarray], targets: np.ndarray, repeats: int, *extra) -> float:
    """Terms per second of kernel(targets, *sources, out, *extra): every target against every source."""
    arrays = [device_array(column) for column in sources]
    target_array = device_array(targets)
    out = ti.Vector.ndarray(3, ti.f32, len(targets))

    def run():
        kernel(target_array, *arrays, out, *extra)
        ti.sync()

    run()  # compile
    _, seconds = timed(run, repeats)
    return len(targets) * len(sources[0]) / seconds


def direct_rates(position, mass, count: int, softening: float, repeats: int, rng) -> tuple[float, float]:
    """Softened pairs and quadrupole multipoles per second: count targets against count
    sources, both at the positions of distinct particles; the multipoles get random
    traceless quadrupoles of a tenth of m r^2 (r = 0.01)."""
    chosen = rng.choice(len(mass), 2 * count, replace=False)
    sources, targets = chosen[:count], chosen[count:]
    x, y, z, m = position[sources, 0], position[sources, 1], position[sources, 2], mass[sources]
    pairs = rate(direct_pairs, [x, y, z, m, sources.astype(np.int32)], position[targets], repeats,
                 SOFTENING_SUPPORT * softening)  # fmt: skip
    q = rng.normal(scale=1e-5, size=(count, 6)) * m[:, None]
    q[:, 5] = -q[:, 0] - q[:, 3]  # traceless: qzz = -(qxx + qyy)
    columns = [x, y, z, m, *q.T, np.abs(q[:, 0]) + np.abs(q[:, 3])]
    assert len(columns) == MULTIPOLE_COMPONENTS
    return pairs, rate(direct_multipoles, columns, position[targets], repeats)


def tree(position, mass, params: GravityParams, repeats: int) -> tuple[float, float]:
    """Seconds (sort, build and gravity, best of repeats) and terms per particle."""
    n = len(mass)
    b = create_backend("taichi", n, precision="f32")
    b.set_arrays(position=position, mass=mass, id=np.arange(n))

    def evaluate():
        b.sort()
        b.build_tree(params)
        stats = b.gravity(params)
        ti.sync()
        return stats

    evaluate()  # compile, and the scratch lists sized
    stats, seconds = timed(evaluate, repeats)
    return seconds, stats["interactions_mean"]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--n", type=int, default=1_000_000, help="particles of the tree runs")
    parser.add_argument("--direct", type=int, default=20_000, help="sources (and targets) of the direct sums")
    parser.add_argument("--theta", type=float, default=0.7)
    parser.add_argument("--repeats", type=int, default=3, help="timed calls (best is shown)")
    args = parser.parse_args()
    if args.direct > args.n // 2:
        raise SystemExit(f"--direct {args.direct}: at most half of --n ({args.n // 2})")

    runtime.init("cpu", "f32", 0)  # before the first ndarray: all cores, f32 literals
    ic, G, softening = impact_initial_conditions(args.n)
    position, mass = ic.position, ic.mass
    rng = np.random.default_rng(3)
    pairs, multipoles = direct_rates(position, mass, args.direct, softening, args.repeats, rng)
    log(f"direct sums: {pairs:.3g} softened pairs, {multipoles:.3g} quadrupole multipoles per second")
    fastest = max(pairs, multipoles)
    print_table(
        ["direct sum", "terms per second"],
        [["softened particle pairs", pairs], ["Newtonian quadrupole multipoles", multipoles]],
        f"Direct sums with the tree's loops, {args.direct} targets x {args.direct} sources, taichi f32, "
        f"best of {args.repeats}; {machine()}, commit {commit()}",
    )  # fmt: skip
    base = gravity_params(constant=G, theta=args.theta, softening=softening, quadrupole=True)
    leaf_groups = dataclasses.replace(base, group_size=base.leaf_size, subgroup_size=base.leaf_size)
    rows = []
    for name, params in ((f"groups of {base.group_size}, subgroups of {base.subgroup_size}", base),
                         (f"groups of one leaf ({base.leaf_size})", leaf_groups)):  # fmt: skip
        seconds, terms = tree(position, mass, params, args.repeats)
        floor = args.n * terms / fastest
        log(f"tree, {name}: {seconds:.3f} s, {terms:.0f} terms per particle")
        rows.append([name, seconds, terms, floor, seconds / floor])
    print_table(
        ["tree walk", "time [s]", "terms per particle", "the terms at the faster direct rate [s]", "time / that"],
        rows,
        f"Tree gravity (sort, build, walk, sums), impact initial conditions, N = {args.n}, theta = {args.theta}, "
        f"quadrupoles, softening {softening:.4g} (support {SOFTENING_SUPPORT * softening:.4g}), taichi f32, best of "
        f"{args.repeats}; {machine()}, commit {commit()}",
    )  # fmt: skip


if __name__ == "__main__":
    main()
