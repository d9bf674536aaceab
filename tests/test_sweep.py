"""Impact campaigns (sim/campaign): sweep files validated before anything runs, a 2 x 2
sweep on a LocalCluster of 2 workers into one table, a second invocation that runs
nothing, a worker killed mid-run whose point resumes elsewhere, failed runs recorded,
the convergence stop, and the LS12 law and fit against its own formulas and a synthetic
table."""

from __future__ import annotations

import json
import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from sim.campaign import scaling
from sim.campaign.sweepfile import axis_values, load_sweep
from sim.scene import SceneError

ROOT = Path(__file__).parents[1]
SCENE = ROOT / "scenes" / "rocky_impact.toml"
SMALL = 2000  # particles: the bodies settle in seconds, a run to t = 3 takes a few more
ENV = {name: value for name, value in os.environ.items() if name != "TI_LOG_LEVEL"}


def sweep_file(tmp_path: Path, body: str, name: str = "sweep.toml") -> Path:
    path = tmp_path / name
    path.write_text(f'[sweep]\nscene = "{SCENE}"\n' + body)
    return path


def planetsim(*arguments, timeout=600, **kwargs) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "sim", *map(str, arguments)],
        check=False,
        capture_output=True,
        text=True,
        cwd=ROOT,
        env=ENV,
        timeout=timeout,
        **kwargs,
    )


TWO_BY_TWO = f"""
[set]
initial_conditions.particles = {SMALL}

[axes]
initial_conditions.speed = {{ from = 1.0, to = 2.0, count = 2 }}
initial_conditions.impact_angle_deg = [30.0, 45.0]

[stop]
t_end = 3.0
"""


# --- the sweep file ---------------------------------------------------------------------


def test_axes_from_lists_and_ranges():
    assert axis_values("a", {"from": 1.0, "to": 3.0, "count": 5}) == [1.0, 1.5, 2.0, 2.5, 3.0]
    assert axis_values("a", {"from": 0, "to": 60, "step": 15}) == [0, 15, 30, 45, 60]
    assert axis_values("a", {"from": 1e4, "to": 8e4, "count": 4, "scale": "log"}) == [1e4, 2e4, 4e4, 8e4]
    assert axis_values("a", {"from": 1e4, "to": 8e4, "step": 2, "scale": "log"}) == [1e4, 2e4, 4e4, 8e4]
    assert axis_values("a", [3, 1]) == [3, 1]


def test_points_are_the_product_or_the_zip(tmp_path):
    sweep = load_sweep(sweep_file(tmp_path, TWO_BY_TWO))
    assert [p.values for p in sweep.points] == [
        {"initial_conditions.speed": s, "initial_conditions.impact_angle_deg": a}
        for s in (1.0, 2.0)
        for a in (30.0, 45.0)
    ]
    assert sweep.points[3].scene.initial_conditions.speed == 2.0
    assert sweep.points[3].scene.initial_conditions.particles == SMALL
    assert sweep.points[3].scene.run.t_end == 3.0
    three = load_sweep(
        sweep_file(tmp_path, TWO_BY_TWO.replace("[axes]", '[axes]\n"run.record_every" = [1, 2]'), "3.toml")
    )
    assert len(three.points) == 8 and three.axes[0] == "run.record_every"
    zipped = load_sweep(sweep_file(tmp_path, 'combine = "zip"\n' + TWO_BY_TWO, "z.toml"))
    assert [tuple(p.values.values()) for p in zipped.points] == [(1.0, 30.0), (2.0, 45.0)]
    explicit = load_sweep(
        sweep_file(
            tmp_path,
            """
[[points]]
initial_conditions.speed = 1.5
[[points]]
initial_conditions.speed = 2.5
initial_conditions.impactor.mass = 0.2
""",
            "p.toml",
        )
    )
    assert [p.scene.initial_conditions.impactor["mass"] for p in explicit.points] == [0.1, 0.2]
    # --set applies to every run and wins over the file, also over the stop's t_end
    shrunk = load_sweep(sweep_file(tmp_path, TWO_BY_TWO), ["initial_conditions.particles=1000", "run.t_end=2"])
    assert {(p.scene.initial_conditions.particles, p.scene.run.t_end) for p in shrunk.points} == {(1000, 2.0)}


@pytest.mark.parametrize(
    "body, message",
    [
        (
            "[axes]\ninitial_conditions.sped = [1.0, 2.0]\n",
            "initial_conditions.sped: unknown key (did you mean 'speed'?)",
        ),
        ("[axes]\ninitial_conditions.speed = [1.0, -2.0]\n", "initial_conditions.speed = -2.0: must be > 0"),
        ("[axes]\ninitial_conditions.speed = []\n", "must hold at least one value"),
        ("[axes]\ninitial_conditions.speed = { from = 1, to = 2 }\n", "give count or step, not neither"),
        ("[axes]\ninitial_conditions.speed = 2.0\n", "must be a list or a range"),
        ("[axis]\ninitial_conditions.speed = [1.0]\n", "axis: unknown section (did you mean 'axes'?)"),
        ("", "no [axes] and no [[points]]"),
        ("[axes]\na.b = [1]\n[[points]]\nc.d = 1\n", "give [axes] or [[points]], not both"),
        ("[axes]\ninitial_conditions.speed = [1.0, 1.0]\n", "is given more than once"),
        ("[axes]\ninitial_conditions.speed = [1.0]\n[stop]\nlargest_remnant_change = 0.01\n", "stop.over: required"),
        ("[axes]\ninitial_conditions.speed = [1.0]\n[stop]\nt_end = -1.0\n", "stop.t_end = -1.0: must be > 0"),
        (
            'combine = "zip"\n[axes]\ninitial_conditions.speed = [1.0]\nhydro.eta = [1.2, 1.3]\n',
            "needs axes of one length",
        ),
    ],
)
def test_a_bad_sweep_file_is_one_line(tmp_path, body, message):
    with pytest.raises(SceneError) as caught:
        load_sweep(sweep_file(tmp_path, body))
    assert message in str(caught.value) and "\n" not in str(caught.value)


def test_a_bad_sweep_is_refused_before_anything_runs(tmp_path):
    path = sweep_file(tmp_path, "[axes]\ninitial_conditions.speed = [1.0, 0.0]\n")
    result = planetsim("sweep", path, "--out", tmp_path / "out")
    assert result.returncode == 2
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and "point 2 of 2 (speed = 0.0): initial_conditions.speed = 0.0: must be > 0" in lines[0]
    assert not (tmp_path / "out").exists()
    swept = planetsim(
        "sweep", sweep_file(tmp_path, TWO_BY_TWO), "--out", tmp_path / "out", "--set", "initial_conditions.speed=3"
    )
    assert swept.returncode == 2 and "a swept key cannot be set for every run" in swept.stderr
    assert not (tmp_path / "out").exists()


# --- the law ------------------------------------------------------------------------------


def test_ls12_law_against_its_formulas():
    m, r = 6e24, 6.4e6
    rho1, G = 1000.0, scaling.G_SI
    r_c1 = (3 * 2 * m / (4 * math.pi * rho1)) ** (1 / 3)
    # equal masses head on: no mass-ratio or angle factor
    q = scaling.disruption_energy(m, m, r, r, 0.0, 5.0, 1 / 3)
    assert q == pytest.approx(5.0 * 0.8 * math.pi * rho1 * G * r_c1**2, rel=1e-12)
    # the mass-ratio factor ((1 + g)^2 / (4 g))^(2 / (3 mu) - 1), and none from the angle while the projectile hits whole
    g = 0.1
    q_small = scaling.disruption_energy(g * m, m, 0.5 * r, r, 0.0, 5.0, 0.36)
    r_c1 = (3 * (1 + g) * m / (4 * math.pi * rho1)) ** (1 / 3)
    expected = 5.0 * 0.8 * math.pi * rho1 * G * r_c1**2 * ((1 + g) ** 2 / (4 * g)) ** (2 / 1.08 - 1)
    assert q_small == pytest.approx(expected, rel=1e-12)
    assert float(scaling.interacting_fraction(0.5 * r, r, 0.2)) == 1.0  # l = 1.2 r >= 2 R_p
    alpha = float(scaling.interacting_fraction(0.5 * r, r, 0.6))  # l = 0.6 r: a cap of the projectile
    assert alpha == pytest.approx((3 * 0.5 * r * (0.6 * r) ** 2 - (0.6 * r) ** 3) / (4 * (0.5 * r) ** 3), rel=1e-12)
    assert scaling.disruption_energy(g * m, m, 0.5 * r, r, 0.6, 5.0, 0.36) > q_small  # a glancing blow disrupts less
    assert float(scaling.largest_remnant_fraction(1.0)) == 0.5
    assert float(scaling.largest_remnant_fraction(1.8 - 1e-12)) == pytest.approx(0.1)
    assert float(scaling.largest_remnant_fraction(1.8)) == pytest.approx(0.1)  # the branches meet
    assert float(scaling.largest_remnant_fraction(3.6)) == pytest.approx(0.1 * 2**-1.5)
    assert scaling.specific_impact_energy(1.0, 3.0, 2.0) == pytest.approx(0.75 * 4 / 8)


def synthetic_table(c_star, mu_bar, geometries, noise, rng):
    rows = []
    for gamma, b in geometries:
        m_t, r_t = 6e24, 6.4e6
        m_p, r_p = gamma * m_t, gamma ** (1 / 3) * r_t
        q_star = float(scaling.disruption_energy(m_p, m_t, r_p, r_t, b, c_star, mu_bar))
        for x in np.linspace(0.3, 1.6, 7):
            y = float(scaling.largest_remnant_fraction(x)) + rng.normal(0, noise)
            rows.append((y, m_p, m_t, r_p, r_t, b, x * q_star))
    return [np.array(c) for c in zip(*rows)]


def test_the_fit_recovers_c_star_and_mu_bar_from_a_synthetic_table():
    rng = np.random.default_rng(7)
    fit = scaling.fit_law(*synthetic_table(3.7, 1 / 3, [(1.0, 0.0)], 0.01, rng))
    assert not fit.fitted_mu_bar and fit.rows == 7
    assert abs(fit.law.c_star - 3.7) < 3 * fit.law.c_star_error and fit.law.c_star_error < 0.1
    geometries = [(1.0, 0.0), (0.3, 0.0), (0.1, 0.0), (0.3, 0.5)]
    fit = scaling.fit_law(*synthetic_table(2.2, 0.40, geometries, 0.01, rng))
    assert fit.fitted_mu_bar
    assert abs(fit.law.c_star - 2.2) < 3 * fit.law.c_star_error and fit.law.c_star_error < 0.2
    assert abs(fit.law.mu_bar - 0.40) < 3 * fit.law.mu_bar_error and fit.law.mu_bar_error < 0.02
    assert fit.rms_residual < 0.02
    exact = scaling.fit_law(*synthetic_table(6.0, 0.36, geometries, 0.0, rng))
    assert exact.law.c_star == pytest.approx(6.0, rel=1e-6) and exact.law.mu_bar == pytest.approx(0.36, rel=1e-6)
    with pytest.raises(ValueError, match="the fit needs at least"):
        scaling.fit_law([0.99, 0.98], [1.0, 1.0], [1.0, 1.0], [1.0, 1.0], [1.0, 1.0], [0.0, 0.0], [1.0, 2.0])


# --- sweeps on a LocalCluster ----------------------------------------------------------------

# two points whose runs last long enough (t = 6, about 170 steps) to be stopped mid-run
TWO_SPEEDS_TO_6 = TWO_BY_TWO.replace("initial_conditions.impact_angle_deg = [30.0, 45.0]\n", "").replace(
    "t_end = 3.0", "t_end = 6.0"
)


@pytest.fixture(scope="module")
def local_client():
    """A LocalCluster of 2 workers, shared by the tests that drive run_sweep in-process."""
    from distributed import Client, LocalCluster

    with (
        LocalCluster(
            n_workers=2, threads_per_worker=1, processes=True, memory_limit=0, dashboard_address=None
        ) as cluster,
        Client(cluster) as client,
    ):
        yield client


def run_on(client, path: Path, out: Path, **options) -> dict:
    from sim.campaign.engine import run_sweep

    return run_sweep(load_sweep(path), out, command=["test"], client=client, progress=False, **options)


def rows(out: Path) -> list[dict]:
    import pandas as pd

    table = pd.read_parquet(out / "results.parquet")
    return table.to_dict("records")


def sessions(run_folder: Path) -> list[tuple[str, str]]:
    manifest = json.loads((run_folder / "run.json").read_text())
    return [(s["command"][1], s["status"]) for s in manifest["sessions"]]


def test_a_two_by_two_sweep_on_two_workers_and_a_second_invocation(tmp_path):
    import pandas as pd
    import pyarrow.parquet as pq

    from sim.campaign.table import COLUMNS

    path, out = sweep_file(tmp_path, TWO_BY_TWO), tmp_path / "campaign"
    first = planetsim("sweep", path, "--out", out, "--workers", "2", "--quiet")
    assert first.returncode == 0, first.stderr
    assert "Dask: 2 worker(s), 2 run(s) at a time" in first.stderr
    table = pd.read_parquet(out / "results.parquet")
    assert list(table["point"]) == ["p000", "p001", "p002", "p003"]
    assert set(table["status"]) == {"complete"}
    assert list(table.columns[:5]) == [
        "point",
        "status",
        "error",
        "initial_conditions.speed",
        "initial_conditions.impact_angle_deg",
    ]
    assert set(COLUMNS) <= set(table.columns)
    assert pq.read_schema(out / "results.parquet").field("largest_fraction").type == "double"
    assert pd.read_csv(out / "results.csv").shape == table.shape
    for row in table.to_dict("records"):
        folder = out / "runs" / row["point"]
        assert sessions(folder) == [("run", "complete")]
        assert row["time"] == pytest.approx(3.0) and row["steps"] > 0 and row["particles"] == SMALL
        assert row["total_mass"] == pytest.approx(1.1) and row["gamma"] == pytest.approx(0.1)
        assert row["speed_over_escape"] == pytest.approx(row["initial_conditions.speed"])
        assert row["impact_parameter"] == pytest.approx(
            math.sin(math.radians(row["initial_conditions.impact_angle_deg"]))
        )
        # Q_R from the table's own masses and speeds, in SI
        m_p, m_t = (row[k] * row["mass_unit_kg"] for k in ("impactor_mass", "target_mass"))
        assert row["q_r"] == pytest.approx(m_p * m_t / (m_p + m_t) * row["impact_speed"] ** 2 / (2 * (m_p + m_t)))
        assert 0.8 < row["largest_fraction"] <= 1.0 and 0.0 < row["max_energy_error"] < 1e-2
        assert row["largest_iron_fraction"] == pytest.approx(0.3, abs=0.02)
    # one preparation of the bodies for the four points (the orbit does not change them)
    assert len(list((out / "bodies").glob("*.json"))) == 1
    assert (out / "report" / "index.md").exists() and (out / "report" / "largest_vs_speed.png").exists()

    second = planetsim("sweep", path, "--out", out, "--workers", "2", "--quiet")
    assert second.returncode == 0, second.stderr
    assert "4 done before, 0 to run" in second.stderr and "Dask:" not in second.stderr
    for point in ("p000", "p001", "p002", "p003"):
        assert sessions(out / "runs" / point) == [("run", "complete")]  # nothing ran again
    # the sweep may grow: a new speed is one new point; another campaign is refused
    grown = load_sweep(path)
    assert len(grown.points) == 4
    other = planetsim("sweep", path, "--out", out, "--set", "initial_conditions.particles=1000")
    assert other.returncode == 2
    assert "holds another sweep: its runs have initial_conditions.particles = 2000, not 1000" in other.stderr


def processes_running(words: list[str], argument: str) -> list[int]:
    """The pids whose command line holds ``words`` in a row and ``argument``."""
    found = []
    for entry in Path("/proc").iterdir():
        try:
            arguments = (entry / "cmdline").read_bytes().decode(errors="replace").split("\0")
        except (OSError, ValueError):
            continue
        joined = " ".join(arguments)
        if " ".join(words) in joined and argument in arguments:
            found.append(int(entry.name))
    return found


def test_a_worker_killed_mid_run_and_the_sweep_still_completes(tmp_path):
    body = TWO_SPEEDS_TO_6
    out = tmp_path / "campaign"
    process = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "sim",
            "sweep",
            str(sweep_file(tmp_path, body)),
            "--out",
            str(out),
            "--workers",
            "2",
            "--quiet",
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        cwd=ROOT,
        env=ENV,
    )
    statistics = out / "runs" / "p000" / ".statistics.csv.partial"
    killed = None
    deadline = time.monotonic() + 300
    while killed is None and time.monotonic() < deadline and process.poll() is None:
        time.sleep(0.2)
        if statistics.exists() and len(statistics.read_text().splitlines()) > 30:
            run = next(iter(processes_running(["sim", "run"], str(out / "runs" / "p000"))), None)
            if run is not None:
                worker = int(Path(f"/proc/{run}/stat").read_text().split(")")[1].split()[1])
                os.kill(worker, signal.SIGKILL)  # the Dask worker, with the point's run its child
                killed = worker
    assert killed is not None, "the run of p000 was not seen running"
    _, stderr = process.communicate(timeout=600)
    assert process.returncode == 0, stderr
    table = rows(out)
    assert [r["status"] for r in table] == ["complete", "complete"]
    # the lost worker's run stopped at the end of its step with a checkpoint, and the task,
    # given to a worker again, resumed it to the end
    assert sessions(out / "runs" / "p000") == [("run", "interrupted"), ("resume", "complete")]
    assert table[0]["time"] == pytest.approx(6.0)


def test_failed_runs_are_rows_and_convergence_stops_a_run(tmp_path, local_client):
    failing = sweep_file(
        tmp_path,
        f"""
[set]
initial_conditions.particles = {SMALL}
[axes]
guards.energy_tolerance = [1.0, 1e-12]  # the second stops at its first step
[stop]
t_end = 1.0
""",
        "failing.toml",
    )
    converging = sweep_file(
        tmp_path,
        f"""
[set]
initial_conditions.particles = {SMALL}
[axes]
initial_conditions.speed = [1.0]
[stop]
t_end = 4.0
largest_remnant_change = 0.01
over = 1.0
after = 1.0
""",
        "converging.toml",
    )
    lines = []
    summary = run_on(local_client, failing, tmp_path / "f", log=lines.append)
    assert summary == {"complete": 1, "failed": 1, "interrupted": 0, "skipped": 0}
    failed = [r for r in rows(tmp_path / "f") if r["status"] == "failed"]
    assert len(failed) == 1 and failed[0]["guards.energy_tolerance"] == 1e-12
    assert "exceeds guards.energy_tolerance = 1e-12" in failed[0]["error"]
    assert any("p001" in line and "failed:" in line for line in lines)
    again = run_on(local_client, failing, tmp_path / "f", log=lines.append)
    assert again["skipped"] == 2  # failed points are not run again unless asked
    retried = run_on(local_client, failing, tmp_path / "f", log=lines.append, retry_failed=True)
    assert retried == {"complete": 0, "failed": 1, "interrupted": 0, "skipped": 1}
    assert sessions(tmp_path / "f" / "runs" / "p001") == [("run", "failed")]  # run again from the start

    run_on(local_client, converging, tmp_path / "c", log=lines.append)
    (row,) = rows(tmp_path / "c")
    # before contact (t = 4.47) the largest remnant does not change: settled at the first comparison
    assert row["status"] == "complete" and row["converged"] is True and row["time"] == pytest.approx(2.0)
    assert sessions(tmp_path / "c" / "runs" / "p000") == [("run", "complete"), ("resume", "complete")]


def test_ctrl_c_stops_the_sweep_and_the_same_command_continues_it(tmp_path):
    """SIGINT to the sweep's process group, as Ctrl-C at a terminal sends it: the runs
    checkpoint and stop, the sweep exits 130; the same command again resumes them."""
    body = TWO_SPEEDS_TO_6
    path, out = sweep_file(tmp_path, body), tmp_path / "campaign"
    arguments = [sys.executable, "-m", "sim", "sweep", str(path), "--out", str(out), "--workers", "2", "--quiet"]
    process = subprocess.Popen(
        arguments, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=ROOT, env=ENV, start_new_session=True
    )
    statistics = [out / "runs" / name / ".statistics.csv.partial" for name in ("p000", "p001")]
    deadline = time.monotonic() + 300
    while time.monotonic() < deadline and process.poll() is None:
        time.sleep(0.2)
        if all(s.exists() and len(s.read_text().splitlines()) > 20 for s in statistics):
            os.killpg(process.pid, signal.SIGINT)
            break
    _, stderr = process.communicate(timeout=300)
    assert process.returncode == 130, stderr
    assert "Continue with the same command" in stderr
    for name in ("p000", "p001"):
        assert sessions(out / "runs" / name) == [("run", "interrupted")]
        assert (out / "runs" / name / "checkpoint.hdf5").exists()
    again = planetsim("sweep", path, "--out", out, "--workers", "2", "--quiet")
    assert again.returncode == 0, again.stderr
    assert [r["status"] for r in rows(out)] == ["complete", "complete"]
    for name in ("p000", "p001"):
        assert sessions(out / "runs" / name) == [("run", "interrupted"), ("resume", "complete")]


def test_a_point_run_under_mpiexec(tmp_path, local_client):
    """ranks = 2: each point is ``mpiexec -n 2 planetsim run``, its row as any other's."""
    path = sweep_file(
        tmp_path,
        f"ranks = 2\n[set]\ninitial_conditions.particles = {SMALL}\n[axes]\ninitial_conditions.speed = [1.0]\n"
        "[stop]\nt_end = 1.0\n",
    )
    summary = run_on(local_client, path, tmp_path / "m", log=print)
    assert summary["complete"] == 1
    (row,) = rows(tmp_path / "m")
    assert row["status"] == "complete" and row["time"] == pytest.approx(1.0)
    log = (tmp_path / "m" / "logs" / "p000.log").read_text()
    assert "mpiexec -n 2 " in log and "MPI: 2 ranks" in log


def test_a_sweep_joins_a_running_scheduler(tmp_path):
    """--scheduler ADDRESS: the points run on that cluster's workers; nothing is started."""
    from distributed import LocalCluster

    path = sweep_file(
        tmp_path,
        f"[set]\ninitial_conditions.particles = {SMALL}\n[axes]\ninitial_conditions.speed = [1.0]\n[stop]\nt_end = 0.5\n",
    )
    with LocalCluster(
        n_workers=1, threads_per_worker=1, processes=True, memory_limit=0, dashboard_address=None
    ) as cluster:
        result = planetsim("sweep", path, "--out", tmp_path / "s", "--scheduler", cluster.scheduler_address, "--quiet")
        assert result.returncode == 0, result.stderr
        assert "Dask: 1 worker(s), 1 run(s) at a time" in result.stderr
        assert len(cluster.workers) == 1  # its own worker, still there
    assert [r["status"] for r in rows(tmp_path / "s")] == ["complete"]
    bad = planetsim("sweep", path, "--out", tmp_path / "t", "--scheduler", "tcp://127.0.0.1:9", timeout=120)
    assert bad.returncode == 2 and "--scheduler tcp://127.0.0.1:9: cannot connect" in bad.stderr
    assert len(bad.stderr.strip().splitlines()) == 1 and not (tmp_path / "t").exists()


def test_the_readme_slurm_cluster_books_the_cores_of_one_run():
    """The README's SLURMCluster: one Dask thread per job, the run's cores booked in Slurm."""
    from dask_jobqueue import SLURMCluster

    with SLURMCluster(cores=1, processes=1, job_cpu=8, memory="32GB", walltime="12:00:00") as cluster:
        script = cluster.job_script()
    assert "#SBATCH --cpus-per-task=8" in script and "--nthreads 1" in script


def test_without_the_cluster_extra_a_sweep_is_one_line(tmp_path, monkeypatch, capsys):
    from sim.cli import main

    monkeypatch.setitem(sys.modules, "distributed", None)  # as if Dask were not installed
    assert main(["sweep", str(sweep_file(tmp_path, TWO_BY_TWO)), "--out", str(tmp_path / "out")]) == 2
    error = capsys.readouterr().err.strip().splitlines()
    assert len(error) == 1 and 'install the [cluster] extra (pip install -e ".[cluster]")' in error[0]
    assert not (tmp_path / "out").exists()
