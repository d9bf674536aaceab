"""Kernel compile time: the impact scene started with an empty kernel cache (cold) and again
with the cache that run filled (warm), each in a fresh process, per backend.

    python benchmarks/compile_time.py                      # 1e4 particles, taichi and warp
    python benchmarks/compile_time.py --backends taichi --n 30000

The cache is a new temporary folder (TI_OFFLINE_CACHE_FILE_PATH for Taichi, WARP_CACHE_PATH
for Warp), so ~/.cache is neither used nor touched.  Printed per run: set-up (initial
conditions, backend, kernels compiled or loaded, forces at t = 0), the first step, the
time from process start to the end of the first step (interpreter and imports included),
a later step, and cold minus warm: the time spent compiling.
"""

from __future__ import annotations

import argparse
import tempfile

from common import add_run_options, commit, log, machine, print_table, step_json

COLUMNS = ["setup_s", "first_step_s", "time_to_first_step_s", "step_s"]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--n", type=int, default=10_000)
    parser.add_argument("--backends", default="taichi,warp")
    parser.add_argument("--threads", type=int, default=0, help="0: all cores")
    add_run_options(parser, steps=1)
    args = parser.parse_args()
    rows = []
    for backend in args.backends.split(","):
        with tempfile.TemporaryDirectory(prefix="planetsim-cache-") as cache:
            env = {"TI_OFFLINE_CACHE_FILE_PATH": f"{cache}/taichi", "WARP_CACHE_PATH": f"{cache}/warp"}
            try:
                runs = [
                    step_json(
                        args.n,
                        steps=args.steps,
                        threads=args.threads,
                        precision=args.precision,
                        backend=backend,
                        overrides=args.set,
                        env=env,
                    )  # fmt: skip
                    for _ in ("cold", "warm")
                ]
            except RuntimeError as error:
                log(f"{backend}: left out ({str(error).splitlines()[-1]})")
                continue
        cold, warm = ([r[c] for c in COLUMNS] for r in runs)
        rows += [[backend, "cold", *cold], [backend, "warm", *warm]]
        rows.append([backend, "cold - warm", *(c - w for c, w in zip(cold, warm))])
    print_table(
        ["backend", "kernel cache", "setup [s]", "first step [s]", "process start to end of first step [s]",
         "later step [s]"],
        rows,
        f"Compile time: impact scene, N = {args.n}, {args.precision}, empty cache then the same cache again; "
        f"{machine()}, commit {commit()}",
    )  # fmt: skip


if __name__ == "__main__":
    main()
