"""``planetsim sweep-report DIR``: the field's plots of a sweep's table and the LS12 fit.

Writes ``DIR/report/``: index.md (the fit, the table's main columns, the figures),
fit.json, and the PNGs that the table supports:

- largest_remnant.png: M_lr / M_tot against Q_R / Q'*_RD, with LS12's universal law and the
  band of its c* (5 +- 2 for hydrodynamic planets) and of the fitted c*;
- largest_vs_speed.png: M_lr / M_tot against V_i / v_esc, one line per angle;
- disk_vs_angle.png: the disk's mass against the impact angle, one line per speed;
- convergence.png: each output against the particle count, where the count is swept.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

from .. import files
from . import scaling
from .table import read_table

PARTICLES_KEY = "initial_conditions.particles"


def _pair(done) -> tuple[np.ndarray, ...]:
    """The projectile's (smaller body's) and the target's masses [kg] and radii [m] of each row."""
    masses = np.stack([done["target_mass"], done["impactor_mass"]]) * done["mass_unit_kg"].to_numpy()
    radii = np.stack([done["target_radius"], done["impactor_radius"]]) * done["length_unit_m"].to_numpy()
    smaller = np.argmin(masses, axis=0)
    columns = np.arange(len(done))
    return masses[smaller, columns], masses[1 - smaller, columns], radii[smaller, columns], radii[1 - smaller, columns]


def fit_table(table) -> scaling.Fit:
    """The LS12 fit to a table's complete rows (ValueError when too few are in the
    disruption regime)."""
    done = table[table["status"] == "complete"]
    return scaling.fit_law(done["largest_fraction"], *_pair(done), done["impact_parameter"], done["q_r"])


def energy_ratio(done, law: scaling.Law) -> np.ndarray:
    """Q_R / Q'*_RD of each row for this law's c* and mu_bar."""
    m_p, m_t, r_p, r_t = _pair(done)
    q_star = scaling.disruption_energy(m_p, m_t, r_p, r_t, done["impact_parameter"].to_numpy(), law.c_star, law.mu_bar)
    return done["q_r"].to_numpy() / q_star


def _groups(table, key: str):
    if key not in table or table[key].nunique() < 1:
        return [("", table)]
    return [(value, part) for value, part in table.groupby(key, sort=True)]


def write_report(directory: Path, log=print) -> list[Path]:
    """Draw the figures and fit the law for the sweep in ``directory``; the files written."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import matplotlib.ticker

    directory = Path(directory)
    table = read_table(directory)
    out = directory / "report"
    out.mkdir(exist_ok=True)
    done = table[table["status"] == "complete"]
    written, figures = [], []
    try:
        fit = fit_table(table)
        fit_text = fit.describe()
        fit_record = fit.as_dict()
    except (ValueError, RuntimeError) as error:  # too few runs in the regime, or no convergence
        fit, fit_text, fit_record = None, f"no LS12 fit: {error}", {"error": str(error)}
    log(fit_text)
    written.append(files.write_text(out / "fit.json", json.dumps(fit_record, indent=1) + "\n"))

    def save(figure, name: str, caption: str) -> None:
        path = out / name
        with files.atomic_path(path) as temporary:
            figure.savefig(temporary, dpi=110, format="png")
        plt.close(figure)
        written.append(path)
        figures.append((name, caption))

    angle_key = "impact_angle_deg"
    if len(done) and np.isfinite(done["q_r"]).any():
        reference = fit.law if fit else scaling.HYDRODYNAMIC
        ratio = energy_ratio(done, reference)
        figure, axes = plt.subplots(figsize=(7, 5))
        x = np.linspace(0.0, max(2.5, float(np.nanmax(ratio)) * 1.1), 300)
        axes.plot(
            x, scaling.largest_remnant_fraction(x), "k-", label=f"LS12 universal law (c* = {reference.c_star:.3g})"
        )
        low, high = (
            scaling.HYDRODYNAMIC.c_star - scaling.HYDRODYNAMIC.c_star_error,
            scaling.HYDRODYNAMIC.c_star + scaling.HYDRODYNAMIC.c_star_error,
        )
        axes.fill_between(
            x,
            scaling.largest_remnant_fraction(x * reference.c_star / high),
            scaling.largest_remnant_fraction(x * reference.c_star / low),
            color="0.8",
            label="LS12 hydrodynamic planets: c* = 5 +- 2",
        )
        if fit and math.isfinite(fit.law.c_star_error) and fit.law.c_star_error > 0:
            c, dc = fit.law.c_star, fit.law.c_star_error
            axes.fill_between(
                x,
                scaling.largest_remnant_fraction(x * c / (c + dc)),
                scaling.largest_remnant_fraction(x * c / max(c - dc, 1e-6)),
                color="tab:blue",
                alpha=0.25,
                label=f"fit c* = {c:.3g} +- {dc:.2g}",
            )
        for value, part in _groups(done.assign(ratio=ratio), angle_key):
            axes.plot(part["ratio"], part["largest_fraction"], "o", label=f"{value:g} deg" if value != "" else "runs")
        axes.set_xlabel(f"Q_R / Q'*_RD (c* = {reference.c_star:.3g}, mu_bar = {reference.mu_bar:.3g})")
        axes.set_ylabel("M_lr / M_tot")
        axes.set_ylim(0, 1.05)
        axes.grid(alpha=0.3)
        axes.legend(fontsize=8, loc="lower left")
        axes.set_title("Largest remnant against the specific impact energy")
        figure.tight_layout()
        save(figure, "largest_remnant.png", "M_lr / M_tot against Q_R / Q'*_RD, with LS12's law and c* band")

    def lines_per_group(x: str, y: str, group: str, label, axis_labels, title: str, name: str, caption: str):
        figure, axes = plt.subplots(figsize=(7, 4.5))
        for value, part in _groups(done, group):
            part = part.sort_values(x)
            axes.plot(part[x], part[y], "o-", label=label(value) if value != "" else "runs")
        axes.set_xlabel(axis_labels[0])
        axes.set_ylabel(axis_labels[1])
        axes.grid(alpha=0.3)
        axes.legend(fontsize=8, title=title)
        figure.tight_layout()
        save(figure, name, caption)

    if len(done) and done["speed_over_escape"].nunique() > 1:
        lines_per_group(
            "speed_over_escape",
            "largest_fraction",
            angle_key,
            lambda v: f"{v:g} deg",
            ("V_i / v_esc", "M_lr / M_tot"),
            "impact angle",
            "largest_vs_speed.png",
            "M_lr / M_tot against the impact speed, per angle",
        )
    if len(done) and done[angle_key].nunique() > 1:
        lines_per_group(
            angle_key,
            "disk_mass",
            "speed_over_escape",
            lambda v: f"{v:.3g} v_esc",
            ("impact angle [deg]", "disk mass [code mass]"),
            "speed",
            "disk_vs_angle.png",
            "disk mass against the impact angle, per speed",
        )
    if PARTICLES_KEY in done and done[PARTICLES_KEY].nunique() > 1:
        outputs = [
            ("largest_fraction", "M_lr / M_tot"),
            ("disk_mass", "disk [code mass]"),
            ("largest_spin_period_h", "spin period [h]"),
            ("largest_impactor_fraction", "impactor in M_lr"),
        ]
        figure, grid = plt.subplots(2, 2, figsize=(9, 7), sharex=True)
        others = [
            c
            for c in table.columns
            if c.startswith(("initial_conditions.", "hydro.", "gravity.", "run."))
            and c != PARTICLES_KEY
            and done[c].nunique() > 1
        ]
        parts = done.groupby(others) if others else [("", done)]
        for (column, label), axes in zip(outputs, grid.flat):
            for value, part in parts:
                part = part.sort_values(PARTICLES_KEY)
                axes.plot(part[PARTICLES_KEY], part[column], "o-", label=str(value) if others else None)
            axes.set_xscale("log")
            counts = sorted(done[PARTICLES_KEY].unique())
            axes.set_xticks(counts, [f"{c:.3g}" for c in counts])
            axes.xaxis.set_minor_formatter(matplotlib.ticker.NullFormatter())
            axes.set_ylabel(label)
            axes.grid(alpha=0.3)
        for axes in grid[1]:
            axes.set_xlabel("particles")
        figure.tight_layout()
        save(figure, "convergence.png", "each output against the particle count")
    lines = [
        f"# Sweep report: {directory.name}",
        "",
        f"{len(table)} runs: {len(done)} complete, {int((table['status'] != 'complete').sum())} failed.",
        "",
        fit_text,
        "",
    ]
    for name, caption in figures:
        lines += [f"![{caption}]({name})", "", f"*{caption}*", ""]
    shown = [
        c
        for c in (
            "point",
            "status",
            *[c for c in table.columns if "." in c],
            "speed_over_escape",
            "impact_angle_deg",
            "q_r_over_q_rd_star",
            "largest_fraction",
            "disk_mass",
            "largest_spin_period_h",
            "max_energy_error",
        )
        if c in table
    ]
    lines += ["| " + " | ".join(shown) + " |", "|" + "---|" * len(shown)]
    for _, row in table.iterrows():
        lines.append("| " + " | ".join(_cell(row[c]) for c in shown) + " |")
    written.append(files.write_text(out / "index.md", "\n".join(lines) + "\n"))
    return written


def _cell(value) -> str:
    if isinstance(value, float):
        return "" if math.isnan(value) else f"{value:.4g}"
    return str(value)
