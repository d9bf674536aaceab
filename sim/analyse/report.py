"""What ``planetsim analyse`` prints and writes of an analysis: the table of one snapshot,
the numbers against time of a run, its rows of analysis.csv and the plot analysis.png.
"""

from __future__ import annotations

import csv
import math
from pathlib import Path

import numpy as np

from .classify import CLASS_NAMES, DISK, EJECTA, LARGEST, SECOND, Analysis
from .snapshots import M_EARTH_KG, SnapshotUnits

# -- reporting -----------------------------------------------------------------------------


def _mass(value: float, units: SnapshotUnits) -> str:
    text = f"{value:.6g}"
    if not units.mass_is_earth:
        text += f" ({value * units.mass_kg / M_EARTH_KG:.4g} M_earth)"
    return text


def _period(value: float, units: SnapshotUnits) -> str:
    if not math.isfinite(value):
        return "no spin"
    return f"{value:.5g} [code time] = {value * units.time_s / 3600.0:.4g} h"


def format_table(analysis: Analysis, units: SnapshotUnits, name: str = "") -> str:
    """The short table ``planetsim analyse`` prints."""
    mass_unit = "M_earth" if units.mass_is_earth else f"code mass = {units.mass_kg:.4g} kg"
    lines = [
        f"{name}: t = {analysis.time:.6g} [code time] = {analysis.time * units.time_s:.6g} s, {analysis.n} particles, "
        f"total mass {_mass(analysis.total_mass, units)}",
        f"masses in [{mass_unit}], lengths in [code length = {units.length_m:.4g} m]; G = {analysis.G:.6g} in code "
        f"units; seeds from {analysis.potential_from}",
        "",
    ]
    rows = []
    for title, remnant in (("largest remnant", analysis.largest), ("second remnant", analysis.second)):
        if remnant is None:
            rows.append((title, "none found"))
            continue
        rows += [
            (title, f"{_mass(remnant.mass, units)}  ({remnant.particles} particles)"),
            ("  bound, with what orbits it", _mass(remnant.bound_mass, units)),
            ("  radius R", f"{remnant.radius:.5g} (from {remnant.radius_from})"),
            ("  spin angular momentum |L|", f"{np.linalg.norm(remnant.spin):.5g} [code mass length^2 / time]"),
            ("  spin period", _period(remnant.period, units)),
        ]
        if not remnant.converged:
            rows.append(
                ("  WARNING", f"not converged: the bound set ({remnant.iterations} iterations) or the disk split")
            )
        if remnant is analysis.largest:
            rows += [
                ("disk (bound, r_eq > R)", _mass(remnant.orbiting_mass, units)),
                (f"  above the Roche radius {remnant.roche_radius:.4g}", _mass(remnant.orbiting_above_roche, units)),
            ]
    rows.append(("ejecta (bound to neither)", _mass(analysis.ejecta_mass, units)))
    width = max(len(r[0]) for r in rows)
    lines += [f"{label:<{width}}  {value}" for label, value in rows]
    materials = sorted({name for masses in analysis.composition.values() for name in masses})
    heads = [CLASS_NAMES[c] for c in CLASS_NAMES]
    lines += ["", "composition (mass by material):"]
    first = max([len("material")] + [len(m) for m in materials])
    lines.append(f"  {'material':<{first}}  " + "  ".join(f"{h:>15}" for h in heads))
    for material in materials:
        cells = [f"{analysis.composition[c].get(material, 0.0):>15.6g}" for c in CLASS_NAMES]
        lines.append(f"  {material:<{first}}  " + "  ".join(cells))
    if not analysis.origin_from:
        unknown = (
            "by body of origin: unknown (the snapshot has no BodyIDs; give the bodies' particle IDs with "
            "--body-ranges START:STOP,START:STOP)"
        )
        lines += ["", unknown]
    elif analysis.origin:
        lines += ["", f"by body of origin (mass; from {analysis.origin_from}):"]
        for body in sorted({b for masses in analysis.origin.values() for b in masses}):
            cells = [f"{analysis.origin[c].get(body, 0.0):>15.6g}" for c in CLASS_NAMES]
            lines.append(f"  {_body_name(body):<{first}}  " + "  ".join(cells))
    mixing = [("iron in the disk", analysis.iron_fraction(DISK))]
    if analysis.origin_from:
        mixing[:0] = [
            ("impactor in the largest remnant's mantle", analysis.impactor_fraction(LARGEST, mantle=True)),
            ("impactor in the disk", analysis.impactor_fraction(DISK)),
        ]
    lines += ["", "mixing (fractions of mass; nan: none of it):"]
    lines += [f"  {name:<40}  {value:.4g}" for name, value in mixing]
    return "\n".join(lines)


def _body_name(body: int) -> str:
    return {0: "target", 1: "impactor"}.get(body, f"body {body}")


PREFIX = {LARGEST: "lr", DISK: "disk", SECOND: "slr", EJECTA: "ejecta"}


def csv_row(step: int, analysis: Analysis, units: SnapshotUnits) -> dict[str, float]:
    """One row of analysis.csv: column name (with its units) -> value."""
    nan = math.nan
    row = {
        "step": step,
        "time [code time]": analysis.time,
        "time [s]": analysis.time * units.time_s,
        "particles": analysis.n,
        "total_mass [code mass]": analysis.total_mass,
    }
    for prefix, remnant in (("lr", analysis.largest), ("slr", analysis.second)):
        row[f"{prefix}_mass [code mass]"] = remnant.mass if remnant else 0.0
        row[f"{prefix}_bound_mass [code mass]"] = remnant.bound_mass if remnant else 0.0
        row[f"{prefix}_particles"] = remnant.particles if remnant else 0
        row[f"{prefix}_radius [code length]"] = remnant.radius if remnant else nan
        spin_L = float(np.linalg.norm(remnant.spin)) if remnant else nan
        row[f"{prefix}_spin_L [code mass code length^2 / code time]"] = spin_L
        row[f"{prefix}_spin_period [code time]"] = remnant.period if remnant else nan
        row[f"{prefix}_spin_period [h]"] = remnant.period * units.time_s / 3600.0 if remnant else nan
        if prefix == "lr":
            row["disk_mass [code mass]"] = remnant.orbiting_mass if remnant else 0.0
            row["disk_mass_above_roche [code mass]"] = remnant.orbiting_above_roche if remnant else 0.0
            row["roche_radius [code length]"] = remnant.roche_radius if remnant else nan
    row["ejecta_mass [code mass]"] = analysis.ejecta_mass
    for label, masses in analysis.composition.items():
        for material, value in masses.items():
            row[f"{PREFIX[label]}_mass {material} [code mass]"] = value
    for label, masses in analysis.origin.items():
        for body, value in masses.items():
            row[f"{PREFIX[label]}_mass from {_body_name(body)} [code mass]"] = value
    row["lr_mantle_impactor_fraction"] = analysis.impactor_fraction(LARGEST, mantle=True)
    row["disk_impactor_fraction"] = analysis.impactor_fraction(DISK)
    row["disk_iron_fraction"] = analysis.iron_fraction(DISK)
    return row


def write_csv(rows: list[dict], path: Path) -> None:
    """Write rows (csv_row dicts) with the union of their columns, in first-seen order; a
    column a row lacks (a material absent from that snapshot) is 0."""
    columns: list[str] = []
    for row in rows:
        columns += [c for c in row if c not in columns]
    with open(path, "w", newline="") as f:
        writer = csv.writer(f)
        writer.writerow(columns)
        for row in rows:
            writer.writerow([_cell(row.get(c, 0.0)) for c in columns])


def _cell(value) -> str:
    """Integers as integers, floats to full precision (repr round-trips)."""
    if isinstance(value, (int, np.integer)) and not isinstance(value, bool):
        return str(int(value))
    return repr(float(value))


def plot(rows: list[dict], path: Path, title: str = "") -> bool:
    """analysis.png: the masses and the spin period against time; False without matplotlib."""
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        return False
    t = [r["time [code time]"] for r in rows]
    figure, (masses, period) = plt.subplots(2, 1, figsize=(8, 7), sharex=True)
    for column, label in (
        ("lr_mass [code mass]", "largest remnant"),
        ("disk_mass [code mass]", "disk (r_eq > R)"),
        ("disk_mass_above_roche [code mass]", "disk above the Roche radius"),
        ("slr_mass [code mass]", "second remnant"),
        ("ejecta_mass [code mass]", "ejecta (unbound)"),
    ):
        masses.plot(t, [r[column] for r in rows], marker="o", ms=3, label=label)
    masses.set_ylabel("mass [code mass]")
    masses.set_yscale("symlog", linthresh=1e-4 * max(r["total_mass [code mass]"] for r in rows))
    masses.legend(fontsize=8, loc="center right")
    masses.grid(alpha=0.3)
    masses.set_title(title or "What the collision made")
    period.plot(t, [r["lr_spin_period [code time]"] for r in rows], marker="o", ms=3, label="largest remnant")
    period.plot(t, [r["slr_spin_period [code time]"] for r in rows], marker="o", ms=3, label="second remnant")
    period.set_ylabel("spin period [code time]")
    period.set_xlabel("time [code time]")
    period.legend(fontsize=8)
    period.grid(alpha=0.3)
    figure.tight_layout()
    figure.savefig(path, dpi=110, format="png")
    plt.close(figure)
    return True


def time_table(rows: list[dict], last: int = 12) -> str:
    """The numbers against time, to see whether they have converged (the last rows)."""
    columns = [
        ("step", "step", "d"),
        ("time [code time]", "t", ".5g"),
        ("lr_mass [code mass]", "largest", ".6g"),
        ("disk_mass [code mass]", "disk", ".5g"),
        ("disk_mass_above_roche [code mass]", "disk>Roche", ".5g"),
        ("slr_mass [code mass]", "second", ".5g"),
        ("ejecta_mass [code mass]", "ejecta", ".5g"),
        ("lr_spin_period [code time]", "P_largest", ".5g"),
    ]
    shown = rows[-last:]
    lines = ["  ".join(f"{head:>11}" for _, head, _ in columns)]
    for row in shown:
        lines.append("  ".join(f"{row[key]:>11{fmt}}" for key, _, fmt in columns))
    more = f" (the last {last} of {len(rows)})" if len(rows) > last else ""
    return f"masses [code mass] and spin period [code time] against time{more}:\n" + "\n".join(lines)
