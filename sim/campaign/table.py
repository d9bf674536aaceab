"""The results table of a sweep: one row per run, its inputs (every swept key, the bodies,
the impact's geometry and energy) and its outputs (what ``planetsim analyse`` finds in the
last snapshot, and how the run went).  ``DIR/results.parquet`` (pyarrow) and
``DIR/results.csv`` hold the same rows; COLUMNS says what each column means and in which
unit, and is stored in the Parquet file's metadata.

Masses are in the scene's code mass, lengths in its code length, times in its code time
(the ``mass_unit_kg``, ``length_unit_m`` and ``time_unit_s`` columns convert them); speeds
and energies are in SI.
"""

from __future__ import annotations

import csv
import json
import math
from pathlib import Path

from . import scaling

COLUMNS = {
    "point": "the point's name (its run folder: runs/<point>)",
    "status": "complete, failed or interrupted",
    "error": "the failed run's one-line error",
    # inputs (the swept keys come after status, under their own names)
    "particles": "particle count",
    "target_mass": "target's mass [code mass]",
    "impactor_mass": "impactor's mass [code mass]",
    "target_radius": "target's radius [code length]",
    "impactor_radius": "impactor's radius [code length]",
    "total_mass": "M_tot, both bodies [code mass]",
    "gamma": "M_p / M_t, the smaller body's mass over the larger's [1]",
    "escape_speed": "mutual escape speed at contact, sqrt(2 G M_tot / (R_t + R_i)) [m/s]",
    "impact_speed": "V_i, relative speed at contact [m/s]",
    "speed_over_escape": "V_i / v_esc [1]",
    "impact_parameter": "b = sin(impact angle) at contact [1]",
    "impact_angle_deg": "impact angle at contact [deg]",
    "q_r": "Q_R = mu V_i^2 / (2 M_tot), specific impact energy [J/kg]",
    "q_rd_star": "LS12's Q'*_RD for this mass ratio and angle, hydrodynamic planets (c* = 5, mu_bar = 1/3) [J/kg]",
    "q_r_over_q_rd_star": "Q_R / Q'*_RD [1]",
    # outputs
    "time": "simulated time of the analysed snapshot [code time]",
    "steps": "steps taken",
    "converged": "the largest remnant changed by less than the sweep's stop.largest_remnant_change (stop by time: empty)",
    "largest_mass": "M_lr, largest remnant (bound, inside its radius) [code mass]",
    "largest_fraction": "M_lr / M_tot [1]",
    "largest_bound_mass": "bound to the largest remnant, with its disk [code mass]",
    "second_mass": "second largest remnant [code mass]",
    "second_fraction": "M_slr / M_tot [1]",
    "disk_mass": "bound to the largest remnant, orbiting outside its radius [code mass]",
    "disk_above_roche_mass": "the disk's mass with equivalent circular orbits beyond the Roche radius [code mass]",
    "ejecta_mass": "bound to neither remnant [code mass]",
    "largest_spin_period_h": "largest remnant's spin period [h]",
    "largest_iron_fraction": "iron (core materials) fraction of the largest remnant's mass [1]",
    "disk_iron_fraction": "iron fraction of the disk's mass [1]",
    "largest_impactor_fraction": "fraction of the largest remnant's mass that started in the impactor [1]",
    "largest_mantle_impactor_fraction": "fraction of the largest remnant's mantle (all but its core materials) that started in the impactor [1]",
    "disk_impactor_fraction": "fraction of the disk's mass that started in the impactor [1]",
    "max_energy_error": "max over the steps of |E_tot(t) - E_tot(0)| / |E_tot(0)| [1]",
    "run_wall_s": "wall time of the run's steps, all sessions [s]",
    "task_wall_s": "wall time of the point's last task: start-up, run or resume, analysis [s]",
    "mass_unit_kg": "code mass [kg]",
    "length_unit_m": "code length [m]",
    "time_unit_s": "code time [s]",
}
INPUTS = (
    "particles",
    "target_mass",
    "impactor_mass",
    "target_radius",
    "impactor_radius",
    "total_mass",
    "gamma",
    "escape_speed",
    "impact_speed",
    "speed_over_escape",
    "impact_parameter",
    "impact_angle_deg",
    "q_r",
    "q_rd_star",
    "q_r_over_q_rd_star",
)


def impact_inputs(scene, bodies: dict | None) -> dict:
    """The inputs derived from the point's scene and its prepared bodies ({role: {mass,
    radius, particles}} in code units; None where the scene has no two bodies)."""
    from ..units import Units

    units = Units.from_scene(scene.units)
    row = {name: math.nan for name in INPUTS}
    row.update(mass_unit_kg=units.mass_kg, length_unit_m=units.length_m, time_unit_s=units.time_s)
    if not bodies or "impactor" not in bodies:
        if bodies:
            row["particles"] = sum(b["particles"] for b in bodies.values())
        return row
    ic = scene.initial_conditions
    target, impactor = bodies["target"], bodies["impactor"]
    m_t, m_i = target["mass"] * units.mass_kg, impactor["mass"] * units.mass_kg
    r_t, r_i = target["radius"] * units.length_m, impactor["radius"] * units.length_m
    v_esc = math.sqrt(2.0 * scaling.G_SI * (m_t + m_i) / (r_t + r_i))
    speed = ic.speed * v_esc if ic.speed_m_s == "auto" else ic.speed_m_s
    b = math.sin(math.radians(ic.impact_angle_deg)) if ic.impact_parameter == "auto" else ic.impact_parameter
    (m_p, r_p), (m_big, r_big) = sorted([(m_i, r_i), (m_t, r_t)])
    q_r = scaling.specific_impact_energy(m_p, m_big, speed)
    law = scaling.HYDRODYNAMIC
    q_star = float(scaling.disruption_energy(m_p, m_big, r_p, r_big, b, law.c_star, law.mu_bar))
    row.update(
        particles=target["particles"] + impactor["particles"],
        target_mass=target["mass"],
        impactor_mass=impactor["mass"],
        target_radius=target["radius"],
        impactor_radius=impactor["radius"],
        total_mass=target["mass"] + impactor["mass"],
        gamma=m_p / m_big,
        escape_speed=v_esc,
        impact_speed=speed,
        speed_over_escape=speed / v_esc,
        impact_parameter=b,
        impact_angle_deg=math.degrees(math.asin(b)),
        q_r=q_r,
        q_rd_star=q_star,
        q_r_over_q_rd_star=q_r / q_star,
    )
    return row


def outcome(analysis, units) -> dict:
    """The outputs of ``planetsim analyse``'s analysis of the last snapshot."""
    from ..analyse import DISK, LARGEST

    largest, second = analysis.largest, analysis.second
    total = analysis.total_mass
    return {
        "time": analysis.time,
        "largest_mass": largest.mass if largest else 0.0,
        "largest_fraction": (largest.mass if largest else 0.0) / total,
        "largest_bound_mass": largest.bound_mass if largest else 0.0,
        "second_mass": second.mass if second else 0.0,
        "second_fraction": (second.mass if second else 0.0) / total,
        "disk_mass": largest.orbiting_mass if largest else 0.0,
        "disk_above_roche_mass": largest.orbiting_above_roche if largest else 0.0,
        "ejecta_mass": analysis.ejecta_mass,
        "largest_spin_period_h": largest.period * units.time_s / 3600.0 if largest else math.nan,
        "largest_iron_fraction": analysis.iron_fraction(LARGEST),
        "disk_iron_fraction": analysis.iron_fraction(DISK),
        "largest_impactor_fraction": analysis.impactor_fraction(LARGEST),
        "largest_mantle_impactor_fraction": analysis.impactor_fraction(LARGEST, mantle=True),
        "disk_impactor_fraction": analysis.impactor_fraction(DISK),
    }


def run_statistics(statistics_csv: Path) -> dict:
    """Steps, the steps' wall time and the largest relative energy error of a run's
    statistics.csv (every session's rows)."""
    steps, wall, e0, worst = 0, 0.0, None, 0.0
    try:
        with open(statistics_csv, newline="") as f:
            for record in csv.DictReader(f):
                steps = int(record["step"])
                wall += float(record["wall_s"])
                energy = float(record["E_tot"])
                if e0 is None:
                    e0 = energy
                elif e0 != 0:
                    worst = max(worst, abs(energy - e0) / abs(e0))
    except (OSError, KeyError, ValueError):
        return {"steps": steps or math.nan, "run_wall_s": wall or math.nan, "max_energy_error": math.nan}
    return {"steps": steps, "run_wall_s": wall, "max_energy_error": worst}


def ordered_columns(rows: list[dict]) -> list[str]:
    """point, status, error, the swept keys (as they first appear), then COLUMNS' order."""
    swept = [c for row in rows for c in row if c not in COLUMNS]
    swept = list(dict.fromkeys(swept))
    head = ["point", "status", "error"]
    return head + swept + [c for c in COLUMNS if c not in head]


def frame(rows: list[dict]):
    """The rows as a pandas DataFrame in the table's column order."""
    import pandas as pd

    columns = ordered_columns(rows)
    table = pd.DataFrame([{c: row.get(c) for c in columns} for row in rows], columns=columns)
    for column in columns:
        if column not in ("point", "status", "error", "converged") and table[column].dtype == object:
            converted = pd.to_numeric(table[column], errors="coerce")
            if converted.notna().sum() == table[column].notna().sum():
                table[column] = converted
    table["converged"] = table["converged"].astype("boolean")
    table["error"] = table["error"].fillna("").astype(str)
    return table


def write_table(rows: list[dict], directory: Path) -> list[Path]:
    """DIR/results.parquet and DIR/results.csv from the rows (each written whole under a
    temporary name, then renamed)."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    from ..files import atomic_path

    table = frame(sorted(rows, key=lambda r: r["point"]))
    arrow = pa.Table.from_pandas(table, preserve_index=False)
    described = {c: COLUMNS.get(c, "a swept scene key") for c in table.columns}
    arrow = arrow.replace_schema_metadata(
        {**(arrow.schema.metadata or {}), b"planetsim": json.dumps(described).encode()}
    )
    parquet, csv_path = directory / "results.parquet", directory / "results.csv"
    with atomic_path(parquet) as temporary:
        pq.write_table(arrow, temporary)
    with atomic_path(csv_path) as temporary:
        table.to_csv(temporary, index=False, float_format="%.10g")
    return [parquet, csv_path]


def read_table(directory: Path):
    import pandas as pd

    return pd.read_parquet(Path(directory) / "results.parquet")
