"""``planetsim analyse --all``: every snapshot of a run analysed, into DIR/analysis.csv,
analysis.png and analysis.rrd (each particle coloured by its class, the masses and the spin
against time in a Rerun recording).
"""

from __future__ import annotations

import math
from pathlib import Path

from .classify import CLASS_DESCRIPTIONS, CLASS_NAMES, DISK, EJECTA, LARGEST, SECOND, Analysis
from .report import csv_row, plot, write_csv
from .snapshots import SnapshotUnits, analyse_snapshot_file, check_snapshot

CLASS_RGB = {  # Okabe-Ito: distinguishable with the common colour-vision deficiencies
    LARGEST: (0, 114, 178),  # blue
    DISK: (230, 159, 0),  # orange
    SECOND: (0, 158, 115),  # bluish green
    EJECTA: (213, 94, 0),  # vermillion
}


# -- the command: one snapshot, or every snapshot of a run ---------------------------------

OUTPUTS = ("analysis.csv", "analysis.png", "analysis.rrd")


def series_values(analysis: Analysis, units: SnapshotUnits) -> dict[str, float]:
    """The quantities of the analysis recording's plots (code units)."""
    largest, second = analysis.largest, analysis.second
    period = largest.period if largest and math.isfinite(largest.period) else math.nan
    return {
        "analysis/largest/largest remnant": largest.mass if largest else 0.0,
        "analysis/largest/bound to it": largest.bound_mass if largest else 0.0,
        "analysis/others/disk": largest.orbiting_mass if largest else 0.0,
        "analysis/others/disk above Roche": largest.orbiting_above_roche if largest else 0.0,
        "analysis/others/second remnant": second.mass if second else 0.0,
        "analysis/others/ejecta": analysis.ejecta_mass,
        "analysis/spin_period/largest remnant": period,
    }


RECORDING_PLOTS = {
    "analysis/largest": "Largest remnant [code mass]",
    "analysis/others": "Disk, second remnant, ejecta [code mass]",
    "analysis/spin_period": "Spin period [code time]",
}


def analyse_run(
    directory: str | Path,
    files: list[tuple[int, Path]],
    *,
    log=lambda line: None,
    **options,
) -> tuple[list[dict], Analysis, SnapshotUnits, bool]:
    """Analyse every snapshot of ``files`` and write DIR/analysis.csv, analysis.png (when
    matplotlib is installed) and analysis.rrd, each through a temporary file renamed at the
    end, so a snapshot that does not read leaves nothing written.  Returns the CSV rows, the
    last analysis, its units and whether the plot was written."""
    from viewer import ClassRecording, recording_is_complete

    from ..files import StorageError, partial_path, publish

    directory = Path(directory)
    temporary = {name: partial_path(directory / name) for name in OUTPUTS}
    classes = {label: (CLASS_NAMES[label], CLASS_RGB[label]) for label in CLASS_NAMES}
    legend = "\n".join(f"- {CLASS_DESCRIPTIONS[label]}" for label in CLASS_NAMES) + (
        "\n\nr_eq = L_z^2 / (G M): the radius of the circular orbit with the particle's angular momentum "
        "(Canup 2004). Definitions: sim/analyse/__init__.py."
    )
    for _, path in files:  # a broken file stops the command before any work or progress line
        check_snapshot(path)
    recording = None
    rows: list[dict] = []
    try:
        for k, (step, path) in enumerate(files):
            analysis, units, data = analyse_snapshot_file(path, **options)
            if recording is None:
                recording = ClassRecording(
                    temporary["analysis.rrd"],
                    classes,
                    recording_name=f"{directory.name} analysis",
                    time_unit_s=units.time_s,
                    title="What each particle belongs to",
                    legend=legend,
                    plots=RECORDING_PLOTS,
                )
            rows.append(csv_row(step, analysis, units))
            recording.log_frame(step, analysis.time, data["position"], analysis.labels)
            recording.log_scalars(step, analysis.time, series_values(analysis, units))
            log(f"analysed {path.name} ({k + 1}/{len(files)}): t = {analysis.time:.6g}")
        recording.close()
        if not recording_is_complete(temporary["analysis.rrd"]):  # Rerun logs a failed write, raises nothing
            raise StorageError(directory / "analysis.rrd", "the recording could not be written to its end")
        try:
            write_csv(rows, temporary["analysis.csv"])
            plotted = plot(rows, temporary["analysis.png"], title=f"{directory.name}: what the collision made")
        except OSError as error:
            raise StorageError(directory, error) from None
        for name in OUTPUTS:
            if temporary[name].exists():
                publish(temporary[name], directory / name)
        if not plotted:
            (directory / "analysis.png").unlink(missing_ok=True)  # an older plot would not match the CSV
    finally:
        if recording is not None:
            recording.close()
        for path in temporary.values():
            path.unlink(missing_ok=True)
    return rows, analysis, units, plotted
