"""Which vector instructions Taichi's kernels get on this CPU, and what the host could run.

    python benchmarks/vector_width.py
    python benchmarks/vector_width.py --pairs 768 --targets 20000

Taichi compiles its CPU kernels with its own LLVM (15 in Taichi 1.7), which tunes them for
the CPU it recognises by name.  A CPU newer than that LLVM is "generic": baseline x86-64,
SSE2 only, no AVX and no FMA, whatever the chip has.  This script measures what that costs
on one loop, the Newtonian gravity of a particle pair (the tree's far-field term), on one
thread:

1. Taichi: the widest float vector in the optimised LLVM IR of that loop, and its pair rate.
2. The same loop in C (if a C compiler is found), ``-O3 -ffast-math`` at ``-march=x86-64``
   (what a generic LLVM target gives) and at ``-march=native`` (what SWIFT's
   ``--with-gcc-arch=native`` gives): pair rates.

The ratio of the two C rates is what the instruction set alone is worth on this loop; it is
the handicap of every Taichi kernel against natively built code on such a CPU.
"""

import argparse
import os
import re
import shutil
import subprocess
import tempfile
from pathlib import Path

import numpy as np
import taichi as ti
from common import commit, log, machine, print_table

from sim.report.runs import timed

C_SOURCE = r"""
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <time.h>
static float x[NT], y[NT], z[NT], m[NT], out[NT][4];
int main(void) {
    for (int i = 0; i < NT; i++) {
        x[i] = (float)(i * 0.6180339887 - (long)(i * 0.6180339887));
        y[i] = (float)(i * 0.7548776662 - (long)(i * 0.7548776662));
        z[i] = (float)(i * 0.5698402910 - (long)(i * 0.5698402910));
        m[i] = 1.0f / NT;
    }
    double best = 1e30;
    for (int repeat = 0; repeat < REPEATS; repeat++) {
        struct timespec t0, t1;
        clock_gettime(CLOCK_MONOTONIC, &t0);
        for (int i = 0; i < NT; i++) {
            float ax = 0, ay = 0, az = 0, phi = 0;
            int begin = (int)(((long)i * 7919) % (NT - NP));
            for (int k = begin; k < begin + NP; k++) {
                float dx = x[k] - x[i], dy = y[k] - y[i], dz = z[k] - z[i];
                float inv = 1.0f / sqrtf(dx * dx + dy * dy + dz * dz + EPS2);
                float f = m[k] * inv * inv * inv;
                ax += f * dx; ay += f * dy; az += f * dz; phi -= m[k] * inv;
            }
            out[i][0] = ax; out[i][1] = ay; out[i][2] = az; out[i][3] = phi;
        }
        clock_gettime(CLOCK_MONOTONIC, &t1);
        double seconds = (t1.tv_sec - t0.tv_sec) + 1e-9 * (t1.tv_nsec - t0.tv_nsec);
        if (seconds < best) best = seconds;
    }
    printf("%.17g %.9g\n", best, out[NT / 2][0]);
    return 0;
}
"""


Column = ti.types.ndarray(dtype=ti.f32, ndim=1)


@ti.kernel
def newtonian(
    x: Column,
    y: Column,
    z: Column,
    m: Column,
    out: ti.types.ndarray(dtype=ti.f32, ndim=2),
    pairs: ti.i32,
    softening2: ti.f32,
):
    """Each target sums the Newtonian pull of the pairs sources that follow a pseudo-random start."""
    targets = x.shape[0]
    for i in range(targets):
        ax = 0.0
        ay = 0.0
        az = 0.0
        phi = 0.0
        begin = (i * 7919) % (targets - pairs)
        for k in range(begin, begin + pairs):
            dx = x[k] - x[i]
            dy = y[k] - y[i]
            dz = z[k] - z[i]
            inverse = 1.0 / ti.sqrt(dx * dx + dy * dy + dz * dz + softening2)
            f = m[k] * inverse * inverse * inverse
            ax += f * dx
            ay += f * dy
            az += f * dz
            phi -= m[k] * inverse
        out[i, 0] = ax
        out[i, 1] = ay
        out[i, 2] = az
        out[i, 3] = phi


def cpu_identity() -> str:
    """Vendor, family and model as /proc/cpuinfo gives them (the numbers LLVM names a CPU by)."""
    fields = {}
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            key, _, value = line.partition(":")
            fields.setdefault(key.strip(), value.strip())
    except OSError:
        return "unknown"
    return f"{fields.get('vendor_id', '?')} family {fields.get('cpu family', '?')} model {fields.get('model', '?')}"


def host_vector_bits() -> int:
    """The widest vectors the host's instruction set has (512, 256 or 128 bits)."""
    flags = set()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("flags"):
                flags = set(line.split(":", 1)[1].split())
                break
    except OSError:
        pass
    return 512 if "avx512f" in flags else 256 if "avx" in flags else 128


def taichi_pairs(targets: int, pairs: int, repeats: int, folder: Path) -> tuple[float, int]:
    """Taichi's rate (pairs per second, one thread) on the loop, and the widest float vector
    (lanes) in its optimised IR, which Taichi writes to the working folder."""
    ti.init(
        arch=ti.cpu,
        cpu_max_num_threads=1,
        default_fp=ti.f32,
        offline_cache=False,
        print_kernel_llvm_ir_optimized=True,
        log_level=ti.WARN,
    )
    index = np.arange(targets)
    columns = []
    for golden in (0.6180339887, 0.7548776662, 0.5698402910):
        columns.append((index * golden % 1.0).astype(np.float32))
    columns.append(np.full(targets, 1.0 / targets, np.float32))
    arrays = []
    for values in columns:
        array = ti.ndarray(ti.f32, targets)
        array.from_numpy(values)
        arrays.append(array)
    out = ti.ndarray(ti.f32, (targets, 4))

    def run():
        newtonian(*arrays, out, pairs, 1e-4)
        ti.sync()

    run()  # compile: writes the IR
    _, seconds = timed(run, repeats)
    lanes = [int(n) for path in folder.glob("*.ll") for n in re.findall(r"<(\d+) x float>", path.read_text())]
    ti.reset()
    return targets * pairs / seconds, max(lanes, default=1)


def c_pairs(compiler: str, march: str, targets: int, pairs: int, repeats: int, folder: Path) -> float | None:
    """The C loop's rate (pairs per second) built with -march=MARCH, or None if it does not build."""
    source = folder / "pairs.c"
    source.write_text(C_SOURCE)
    binary = folder / f"pairs_{march}"
    build = [
        compiler,
        "-O3",
        "-ffast-math",
        f"-march={march}",
        f"-DNT={targets}",
        f"-DNP={pairs}",
        f"-DREPEATS={repeats}",
        "-DEPS2=1e-4f",
        str(source),
        "-o",
        str(binary),
        "-lm",
    ]
    if subprocess.run(build, check=False, capture_output=True).returncode != 0:
        return None
    seconds = float(subprocess.run([str(binary)], capture_output=True, text=True, check=True).stdout.split()[0])
    return targets * pairs / seconds


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--targets", type=int, default=20_000, help="particles, each summing --pairs sources")
    parser.add_argument("--pairs", type=int, default=768, help="sources per target (contiguous)")
    parser.add_argument("--repeats", type=int, default=5, help="timed calls (best is shown)")
    args = parser.parse_args()
    if not 0 < args.pairs < args.targets:
        raise SystemExit(f"--pairs {args.pairs}: must be positive and below --targets {args.targets}")

    rows = []
    with tempfile.TemporaryDirectory() as name:
        folder = Path(name)
        here = Path.cwd()
        os.chdir(folder)  # Taichi writes the IR files to the working folder
        try:
            taichi_rate, lanes = taichi_pairs(args.targets, args.pairs, args.repeats, folder)
        finally:
            os.chdir(here)
        rows.append([f"Taichi {'.'.join(map(str, ti.__version__))}", f"{32 * lanes} bits", taichi_rate])
        log(f"taichi: {taichi_rate:.3g} pairs/s, widest vector {lanes} floats")
        compiler = shutil.which(os.environ.get("CC", "cc")) or shutil.which("gcc")
        if compiler is None:
            log("no C compiler found (set CC): the C rows are left out")
        for march in ("x86-64", "native"):
            c_rate = c_pairs(compiler, march, args.targets, args.pairs, args.repeats, folder) if compiler else None
            if c_rate is not None:
                rows.append([f"C, {Path(compiler).name} -O3 -ffast-math -march={march}", "", c_rate])
                log(f"C -march={march}: {c_rate:.3g} pairs/s")
    base = next((row[2] for row in rows if "x86-64" in row[0]), None)
    for row in rows:
        row.append(row[2] / base if base else float("nan"))
    print_table(
        ["code", "widest float vector", "pairs per second (1 thread)", "rate / C at -march=x86-64"],
        rows,
        f"Newtonian pair gravity, {args.targets} targets x {args.pairs} contiguous sources, f32, best of "
        f"{args.repeats}; {machine()} ({cpu_identity()}, {host_vector_bits()}-bit vectors), commit {commit()}",
    )


if __name__ == "__main__":
    main()
