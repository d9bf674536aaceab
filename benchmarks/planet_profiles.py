"""Layered planets: planetsim's hydrostatic profiles against woma's solver, and a settled
Earth's SPH densities against its profile, plotted.

    python benchmarks/planet_profiles.py                 # 2e4 particles, 4 crossings
    python benchmarks/planet_profiles.py --n 100000 --crossings 4 --plot benchmarks/results/settled_earth.png

1. An isothermal 300 K Earth of Tillotson iron (30%) and granite: planetsim against woma
   1.5's L2 solver (T-rho "power=0", 10^4 shells), radius, core radius, central density
   and pressure, and the time each takes.
2. SWIFT's DemoImpact target and impactor (ANEOS Fe85Si15 + forsterite, adiabatic from
   1 bar, 2000 K) from planetsim's solver, against the radii of SWIFT's example.
3. The rocky impact's target built and settled alone (sim/settle.py, a fresh cache): SPH
   density against the profile more than two kernel supports from the surface and the
   core-mantle boundary, v_rms / v_esc, and a plot of density against radius.
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from common import commit, machine, pyplot_or_none  # noqa: E402

import sim  # noqa: E402
from sim.planets import LayerSpec, layer_specs, solve_profile  # noqa: E402
from sim.units import Units  # noqa: E402

M_E, R_E = 5.9724e24, 6.371e6


def against_woma() -> None:
    layers = [LayerSpec(100, 0.3 * M_E, "isothermal"), LayerSpec(101, 0.7 * M_E, "isothermal")]
    start = time.perf_counter()
    ours = solve_profile(layers, 1e5, 300.0)
    ours_s = time.perf_counter() - start
    print("| solver | R [R_E] | core radius [m] | central density [kg/m^3] | central pressure [Pa] | seconds |")
    print("|---|---|---|---|---|---|")
    print(
        f"| planetsim | {ours.R / R_E:.5f} | {ours.layer_radii[0]:.5e} | {ours.density[0]:.1f} | {ours.pressure[0]:.4e} | {ours_s:.1f} |"
    )
    try:
        import woma
    except ImportError:
        print('| woma | (not installed: pip install -e ".[planets]") | | | | |')
        return
    woma.load_eos_tables(["Til_iron", "Til_granite"])
    start = time.perf_counter()
    planet = woma.Planet(
        name="earth", A1_mat_layer=["Til_iron", "Til_granite"], A1_T_rho_type=["power=0", "power=0"], M=M_E,
        A1_M_layer=[0.3 * M_E, 0.7 * M_E], P_s=1e5, T_s=300.0, num_prof=10000,
    )  # fmt: skip
    planet.gen_prof_L2_find_R_R1_given_M1_M2(R_min=0.995 * ours.R, R_max=1.005 * ours.R, verbosity=0)
    woma_s = time.perf_counter() - start
    print(
        f"| woma 1.5 | {planet.R / R_E:.5f} | {planet.A1_R_layer[0]:.5e} | {planet.rho_0:.1f} | {planet.P_0:.4e} | {woma_s:.1f} |"
    )
    print(
        "\n(woma's bracket is given as +-0.5% around planetsim's radius: it fails with wider ones here; its tolerance is 1e-3)"
    )


def demo_impact_radii() -> None:
    print("\n| DemoImpact body | planetsim R [R_E] | SWIFT's example R [R_E] | seconds |")
    print("|---|---|---|---|")
    for name, mass, theirs in (("target", 0.887, 1.000), ("impactor", 0.133, 0.566)):
        layers = [LayerSpec(402, 0.3 * mass * M_E, "adiabatic"), LayerSpec(400, 0.7 * mass * M_E, "adiabatic")]
        start = time.perf_counter()
        try:
            profile = solve_profile(layers, 1e5, 2000.0)
        except sim.SceneError as error:
            print(f"| {name} | ({error}) | {theirs} | |")
            continue
        print(f"| {name}, {mass} M_E | {profile.R / R_E:.4f} | {theirs:.3f} | {time.perf_counter() - start:.1f} |")


def settled_earth(n: int, crossings: float, plot: Path | None) -> None:
    raw = sim.scene.read_toml(ROOT / "scenes/rocky_impact.toml")
    del raw["initial_conditions"]["impactor"]
    raw["initial_conditions"].update(particles=n, settle_crossings=crossings)
    raw["run"]["precision"] = "f64"
    scene = sim.scene.validate(raw)
    lines = []
    with tempfile.TemporaryDirectory() as cache:
        os.environ["PLANETSIM_CACHE"] = cache
        start = time.perf_counter()
        simulation = sim.Simulation(scene, log=lines.append)
        built_s = time.perf_counter() - start
    units = Units.from_scene(scene.units)
    target = scene.initial_conditions.target
    profile = solve_profile(layer_specs(target, units), target["surface_pressure_Pa"], target["surface_temperature_K"])
    p = simulation.particles("position", "density", "material_id", "smoothing_length")
    r = np.linalg.norm(p["position"], axis=1) * units.length_m
    support = p["smoothing_length"] * units.length_m * 1.936492
    away = (r < profile.R - 2 * support) & (np.abs(r - profile.layer_radii[0]) > 2 * support)
    expected = np.empty(len(r))
    for material_id in (100, 101):
        rows, s = profile.material_id == material_id, p["material_id"] == material_id
        expected[s] = np.interp(r[s], profile.radius[rows], profile.density[rows])
    rho = p["density"] * units.density_si
    error = rho / expected - 1
    settled = next((line for line in lines if "settled" in line), "not settled")
    print(
        f"\nSettled Earth, {simulation.n} particles, {crossings:g} crossings, f64: built in {built_s:.0f} s; {settled}"
    )
    print(f"particles more than two kernel supports from the surface and the core-mantle boundary: {away.sum()}")
    print(f"SPH density against the profile there: mean {error[away].mean():+.4f}, RMS {np.sqrt(np.mean(error[away] ** 2)):.4f}, "
          f"largest {np.abs(error[away]).max():.4f}")  # fmt: skip
    if plot is None:
        return
    plt = pyplot_or_none()
    if plt is None:
        return
    figure, axes = plt.subplots(figsize=(7, 4.5))
    for material_id, colour, label in ((100, "tab:red", "Til_iron"), (101, "tab:blue", "Til_granite")):
        s = p["material_id"] == material_id
        axes.scatter(r[s] / R_E, rho[s], s=2, c=colour, alpha=0.4, label=f"particles, {label}")
    axes.plot(profile.radius / R_E, profile.density, "k-", lw=1.2, label="profile")
    axes.set_xlabel("radius [R_E]")
    axes.set_ylabel("density [kg/m^3]")
    axes.set_title(f"Settled Tillotson Earth: {simulation.n} particles, {crossings:g} crossing times")
    axes.legend(markerscale=4)
    figure.tight_layout()
    plot.parent.mkdir(parents=True, exist_ok=True)
    figure.savefig(plot, dpi=120)
    print(f"plot: {plot}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--n", type=int, default=20000, help="particles of the settled Earth")
    parser.add_argument("--crossings", type=float, default=4.0, help="sound-crossing times of settling")
    parser.add_argument("--plot", type=Path, help="write the density-against-radius plot here (PNG)")
    args = parser.parse_args()
    against_woma()
    demo_impact_radii()
    settled_earth(args.n, args.crossings, args.plot)
    print(f"\n{machine()}, commit {commit()}")


if __name__ == "__main__":
    main()
