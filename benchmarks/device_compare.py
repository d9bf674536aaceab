"""One step of the impact scene on the CPU and on another device, from the same scene and
seed, compared quantity by quantity (sim/crosscheck.py's relative differences).

    python benchmarks/device_compare.py --device cuda            # 1e5 particles, f32

Both runs use the same kernels, key box, Morton order and tree, so they differ by the
rounding of float operations done in another order (f32: about 1e-6).  Exits 1 when a
difference passes the crosscheck tolerance of the precision.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import sim  # noqa: E402
from sim.crosscheck import QUANTITIES, TOLERANCE, relative_differences  # noqa: E402


def one_step(n: int, device: str, precision: str) -> dict:
    scene = sim.load_scene(ROOT / "scenes/impact.toml", [
        f"initial_conditions.particles={n}", f"run.device={device}", f"run.precision={precision}",
    ])  # fmt: skip
    simulation = sim.Simulation(scene)
    simulation.step()
    return simulation.particles("position", *(name for name, _, _ in QUANTITIES))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--n", type=int, default=100_000)
    parser.add_argument("--device", default="cuda")
    parser.add_argument("--precision", default="f32", choices=["f32", "f64"])
    args = parser.parse_args()
    cpu = one_step(args.n, "cpu", args.precision)
    other = one_step(args.n, args.device, args.precision)
    tolerance = TOLERANCE[args.precision]
    print(f"N = {args.n}, {args.precision}, one step: {args.device} against cpu (tolerance {tolerance:g})")
    print("| quantity | max relative | RMS relative |")
    print("|---|---|---|")
    worst = 0.0
    for name in ("position", *(name for name, _, _ in QUANTITIES)):
        largest, rms = relative_differences(other[name], cpu[name])
        worst = max(worst, largest)
        print(f"| {name} | {largest:.3g} | {rms:.3g} |")
    sys.exit(0 if worst <= tolerance else 1)


if __name__ == "__main__":
    main()
