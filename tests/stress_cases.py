"""The stress cases (scenes/stress/ and impact variants), shared by the tests and the
table in the closing note: each runs to its end and reports what it must keep bounded."""

from __future__ import annotations

import math

import sim

IMPACT = "scenes/impact.toml"
CASES = {
    "stiff_eos": ("scenes/stress/stiff_eos.toml", {}),
    "gamma3": ("scenes/stress/gamma3.toml", {}),
    "mach_1000": ("scenes/stress/mach_1000.toml", {}),
    "sedov_1e8_contrast": ("scenes/verify/sedov.toml", {"initial_conditions.resolution": 16}),
    "impact_10_vesc": (
        IMPACT,
        {
            "initial_conditions.particles": 3000,
            "initial_conditions.speed": 10.0,
            "initial_conditions.impact_parameter": 0.0,
            "run.t_end": 0.5,
            "timestep.cfl": 0.1,
        },
    ),
    "impact_grazing_b09": (
        IMPACT,
        {"initial_conditions.particles": 3000, "initial_conditions.impact_parameter": 0.9, "run.t_end": 3.0},
    ),
    "impact_mass_ratio_100": (
        IMPACT,
        {
            "initial_conditions.particles": 5000,
            "initial_conditions.impactor_mass": 0.01,
            "initial_conditions.impactor_radius": 0.25,
            "run.t_end": 2.0,
        },
    ),
    "escaper_1e6_radii": ("scenes/stress/escaper.toml", {}),
    "coincident_particles": ("scenes/stress/coincident.toml", {}),
    "single_particle": ("scenes/stress/single.toml", {}),
    "two_particles": ("scenes/verify/kepler.toml", {"run.t_end": 6.28}),
    "planar": ("scenes/stress/planar.toml", {}),
}


# smaller versions for the test suite (the full ones are the table of the closing note)
TEST_SIZE = {
    "stiff_eos": {"initial_conditions.spacing": 0.05, "initial_conditions.width": 0.6},
    "gamma3": {"initial_conditions.spacing": 0.05, "initial_conditions.width": 0.6},
    "mach_1000": {"initial_conditions.spacing": 0.05, "initial_conditions.width": 0.6},
    "impact_10_vesc": {"initial_conditions.particles": 1500},
    "impact_grazing_b09": {"initial_conditions.particles": 1500},
}


def run_case(name: str, backend: str = "taichi", small: bool = False, overrides: dict | None = None) -> dict:
    path, case_overrides = CASES[name]
    overrides = {**case_overrides, **(TEST_SIZE.get(name, {}) if small else {}), **(overrides or {})}
    scene = sim.load_scene(path, {"run.backend": backend, **overrides})
    simulation = sim.Simulation(scene)
    start = simulation.diagnostics()
    worst_energy, smallest_dt, worst = 0.0, math.inf, {"candidates_per_neighbour": 0.0, "interactions": 0.0}
    while simulation.time < scene.run.t_end * (1 - 1e-12):
        report = simulation.step(min(simulation.dt, scene.run.t_end - simulation.time))
        smallest_dt = min(smallest_dt, report.dt) if simulation.time < scene.run.t_end * (1 - 1e-12) else smallest_dt
        now = simulation.diagnostics()
        worst_energy = max(worst_energy, abs(now["E_tot"] - start["E_tot"]) / abs(start["E_tot"]))
        stats = simulation.stage_stats
        worst["candidates_per_neighbour"] = max(
            worst["candidates_per_neighbour"], stats.get("density", {}).get("candidates_per_neighbour", 0.0)
        )
        worst["interactions"] = max(worst["interactions"], stats.get("gravity", {}).get("interactions_mean", 0.0))
    return {
        "particles": simulation.n, "steps": simulation.step_count, "energy": worst_energy, "dt_min": smallest_dt,
        **worst, "simulation": simulation,
    }  # fmt: skip


if __name__ == "__main__":
    import sys

    small = "--small" in sys.argv
    print(
        "| case | particles | steps | max abs(dE/E) | smallest dt | max candidates per neighbour | max gravity interactions per particle |"
    )
    print("|---|---|---|---|---|---|---|")
    for case in CASES:
        r = run_case(case, small=small)
        print(
            f"| {case} | {r['particles']} | {r['steps']} | {r['energy']:.2e} | {r['dt_min']:.2e} | {r['candidates_per_neighbour']:.1f} | {r['interactions']:.0f} |",
            flush=True,
        )
