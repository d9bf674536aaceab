"""The time-integration sweep: CFL and acceleration factors against the energy error of
an Evrard collapse."""

from __future__ import annotations

from .runs import SCENES, run_scene
from .tables import Row


def integration_sweep(n: int, backend: str, precision: str, log) -> list[Row]:
    rows = []
    for cfl in (0.05, 0.1, 0.2, 0.4):
        for factor in (0.1, 0.25, 0.5):
            overrides = {
                "initial_conditions.particles": n,
                "run.t_end": 1.5,
                "run.backend": backend,
                "run.precision": precision,
                "timestep.cfl": cfl,
                "timestep.acceleration_factor": factor,
            }
            simulation, seconds, energy, _ = run_scene(SCENES / "verify/evrard.toml", overrides)
            name = f"cfl={cfl} acceleration_factor={factor}"
            rows.append(Row("integration", name, energy, seconds, {"steps": simulation.step_count}))
            log(f"integration: {name}: |dE/E| {energy:.2e}, {simulation.step_count} steps in {seconds:.1f} s")
    return rows
