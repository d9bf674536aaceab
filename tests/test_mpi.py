"""Runs under MPI (``mpiexec -n 2`` and ``-n 4``, the [mpi] extra's MPICH, oversubscribed on
two cores): the replicated-data scheme (kernels/mpi/replicated.py) gives the one-process run
bit for bit, the domain decomposition (kernels/mpi/decomposed.py) gives it to rounding, a
checkpoint written under MPI resumes on another rank count, and a failure stops every rank
with one line."""

from __future__ import annotations

import ast
import shutil
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest

from kernels.mpi.decomposed import Rows, nonempty_bounds
from kernels.mpi.replicated import share_bounds
from sim.cli import main

from .outputs import assert_same_run, snapshot_arrays, statistics_without_wall_time

pytest.importorskip("mpi4py", reason='MPI needs the [mpi] extra: pip install -e ".[mpi]"')
MPIEXEC = shutil.which("mpiexec", path=str(Path(sys.executable).parent)) or shutil.which("mpiexec")
if MPIEXEC is None:
    pytest.skip('no mpiexec: pip install -e ".[mpi]" puts MPICH\'s in the environment', allow_module_level=True)

SCENE = "scenes/impact.toml"
SETTINGS = ["--set", "initial_conditions.particles=2000", "--set", "run.precision=f64", "--no-recording", "--quiet"]
LAUNCH_TIMEOUT = 300  # seconds: a hang fails the test instead of the CI job


def mpirun(ranks: int, *arguments: str, timeout: float = LAUNCH_TIMEOUT) -> subprocess.CompletedProcess:
    """``mpiexec -n ranks python -m sim ARGUMENTS`` from the repository root."""
    return subprocess.run(
        [MPIEXEC, "-n", str(ranks), sys.executable, "-m", "sim", *arguments],
        capture_output=True, text=True, timeout=timeout, cwd=Path(__file__).parents[1],
    )  # fmt: skip


def mpirun_script(path: Path, source: str, ranks: int = 2) -> subprocess.CompletedProcess:
    """``mpiexec -n ranks python SCRIPT`` of the script source (dedented), written at path."""
    path.write_text(textwrap.dedent(source))
    return subprocess.run(
        [MPIEXEC, "-n", str(ranks), sys.executable, str(path)],
        capture_output=True, text=True, timeout=LAUNCH_TIMEOUT, cwd=Path(__file__).parents[1],
    )  # fmt: skip


def watched_run(path: Path, method: str, record: str, arguments: list[str], prelude: str = "") -> list:
    """``planetsim ARGUMENTS`` under ``mpiexec -n 2`` with DomainDecomposition.method
    wrapped to record the expression record (of self) after each call; rank 0's records,
    once the run has exited 0.  prelude: one line run first (a setting changed)."""
    result = mpirun_script(
        path,
        f"""
        import sys
        from mpi4py import MPI
        from kernels.mpi import decomposed
        from sim.cli import main

        {prelude}
        records = []
        original = decomposed.DomainDecomposition.{method}

        def watched(self, *args, **kwargs):
            value = original(self, *args, **kwargs)
            records.append({record})
            return value

        decomposed.DomainDecomposition.{method} = watched
        code = main({arguments!r})
        if MPI.COMM_WORLD.Get_rank() == 0:
            print("records", records)
        sys.exit(code)
    """,
    )
    assert result.returncode == 0, result.stderr
    return ast.literal_eval(result.stdout.split("records", 1)[1].strip())


DOMAINS = ["--set", "run.decomposition=domains"]
FMM = ["--set", "gravity.method=fmm"]
REPLICATED = ["--set", "run.decomposition=replicated"]
LAYERED = "scenes/rocky_impact.toml"  # iron cores under granite mantles: interfaces from the start
INTERFACE = ["--set", "hydro.interface_density=true", "--set", "initial_conditions.settle_crossings=0"]
ROUNDING = 1e-12  # float64: the domains' sums of the conserved quantities add the ranks' partial sums


def assert_same_particles_and_statistics_to_rounding(a: Path, b: Path, step: int) -> None:
    """The two run directories hold the same snapshot at step, bit for bit, and statistics
    within ROUNDING of their scale: a column's largest value, or for the momenta (sums that
    cancel) sum m|v| and sum m|x||v|."""
    first, second = snapshot_arrays(a / f"snapshot_{step:04d}.hdf5"), snapshot_arrays(b / f"snapshot_{step:04d}.hdf5")
    assert first.keys() == second.keys()
    for name in first:
        assert np.array_equal(first[name], second[name]), name
    rows_a = statistics_without_wall_time(a / "statistics.csv")
    rows_b = statistics_without_wall_time(b / "statistics.csv")
    assert len(rows_a) == len(rows_b) and rows_a[0] == rows_b[0]
    values_a, values_b = np.array(rows_a[1:], dtype=float), np.array(rows_b[1:], dtype=float)
    scale = np.maximum(np.abs(values_a).max(axis=0), 1e-300)
    m, x, v = (first[name] for name in ("Masses", "Coordinates", "Velocities"))
    speed = np.linalg.norm(v, axis=1)
    for column, name in enumerate(rows_a[0]):
        if name.startswith("p_"):
            scale[column] = np.sum(m * speed)
        elif name.startswith("L_"):
            scale[column] = np.sum(m * np.linalg.norm(x, axis=1) * speed)
    assert np.all(np.abs(values_a - values_b) <= ROUNDING * scale), np.abs(values_a - values_b).max(axis=0) / scale


@pytest.fixture(scope="module")
def one_process(tmp_path_factory):
    """The reference runs in this process: 10 global steps (tree and fmm), 3 big
    individual steps (fmm and tree), 5 steps with the interface density."""
    root = tmp_path_factory.mktemp("one-process")
    assert main(["run", SCENE, "--out", str(root / "global"), "--steps", "10", *SETTINGS]) == 0
    assert main(["run", SCENE, "--out", str(root / "fmm"), "--steps", "10", *SETTINGS, *FMM]) == 0
    individual = ["--set", "timestep.individual=true", "--set", "gravity.method=fmm"]
    assert main(["run", SCENE, "--out", str(root / "individual"), "--steps", "3", *SETTINGS, *individual]) == 0
    tree = ["--set", "timestep.individual=true"]
    assert main(["run", SCENE, "--out", str(root / "individual-tree"), "--steps", "3", *SETTINGS, *tree]) == 0
    assert main(["run", LAYERED, "--out", str(root / "interface"), "--steps", "5", *SETTINGS, *INTERFACE]) == 0
    return root


@pytest.mark.parametrize("ranks", [2, 4])
def test_replicated_data_is_the_one_process_run_bit_for_bit(one_process, tmp_path, ranks):
    """Densities, forces and gravity shared out over the ranks; after 10 steps every
    particle's state and every conserved sum equal those of one process, bit for bit."""
    result = mpirun(ranks, "run", SCENE, "--out", str(tmp_path), "--steps", "10", *SETTINGS, *REPLICATED)
    assert result.returncode == 0, result.stderr
    assert_same_run(tmp_path, one_process / "global", 10)
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(p.name for p in (one_process / "global").iterdir())


@pytest.mark.parametrize("scheme, ranks, gravity", [("replicated", 2, "fmm"), ("domains", 2, "fmm"),
                                                    ("domains", 4, "tree")])  # fmt: skip
def test_individual_steps_under_mpi(one_process, tmp_path, scheme, ranks, gravity):
    """The active particles of each sub-step are shared out too (Backend.active_stages;
    the domains: the own active ones, their walk groups, and the time-step limiter over
    the halo): the run is one process's, bit for bit (the domains' conserved sums: to
    rounding)."""
    individual = ["--set", "timestep.individual=true", "--set", f"gravity.method={gravity}"]
    result = mpirun(ranks, "run", SCENE, "--out", str(tmp_path), "--steps", "3", *SETTINGS, *individual,
                    "--set", f"run.decomposition={scheme}")  # fmt: skip
    assert result.returncode == 0, result.stderr
    same = assert_same_run if scheme == "replicated" else assert_same_particles_and_statistics_to_rounding
    same(tmp_path, one_process / ("individual" if gravity == "fmm" else "individual-tree"), 3)


@pytest.mark.parametrize("scheme", ["replicated", "domains"])
def test_checkpoint_under_mpi_resumes_on_other_ranks(one_process, tmp_path, scheme):
    """A checkpoint written by 2 ranks (gathered on rank 0: one process's file), resumed by
    4, ends where one process ends: bit for bit, but for the domains' sums of the
    conserved quantities (to rounding)."""
    first = mpirun(2, "run", SCENE, "--out", str(tmp_path), "--steps", "5", "--checkpoint-every", "5", *SETTINGS,
                   "--set", f"run.decomposition={scheme}")  # fmt: skip
    assert first.returncode == 0, first.stderr
    resumed = mpirun(4, "resume", str(tmp_path), "--steps", "10", "--quiet")
    assert resumed.returncode == 0, resumed.stderr
    same = assert_same_run if scheme == "replicated" else assert_same_particles_and_statistics_to_rounding
    same(tmp_path, one_process / "global", 10)


def test_bad_input_under_mpi_is_one_line_and_writes_nothing(tmp_path):
    out = tmp_path / "out"
    result = mpirun(2, "run", SCENE, "--out", str(out), "--set", "hydro.eta=-1", "--quiet")
    assert result.returncode == 2
    errors = [line for line in result.stderr.splitlines() if "error" in line]
    assert len(errors) == 1 and "hydro.eta" in errors[0], result.stderr
    assert not out.exists()


def test_remix_under_mpi_is_one_line_and_writes_nothing(tmp_path):
    out = tmp_path / "out"
    result = mpirun(2, "run", SCENE, "--out", str(out), "--set", 'hydro.scheme="remix"', "--quiet")
    assert result.returncode == 2
    errors = [line for line in result.stderr.splitlines() if "error" in line]
    assert len(errors) == 1 and 'hydro.scheme = "remix": not yet under MPI (2 ranks' in errors[0], result.stderr
    assert not out.exists()


def test_a_signal_to_mpiexec_stops_every_rank_at_one_step_with_a_checkpoint(one_process, tmp_path):
    """SIGINT to mpiexec (forwarded to every rank): the ranks agree on the step, write one
    checkpoint together and exit 130; resumed in one process, the run ends as the
    uninterrupted one does."""
    from .test_faults import ENV, steps_written

    out = tmp_path / "run"
    process = subprocess.Popen(
        [MPIEXEC, "-n", "2", sys.executable, "-m", "sim", "run", SCENE, "--out", str(out), "--steps", "10", *SETTINGS, *DOMAINS],
        cwd=Path(__file__).parents[1], env=ENV, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
    )  # fmt: skip
    deadline = time.time() + LAUNCH_TIMEOUT
    while steps_written(out) < 1 and process.poll() is None and time.time() < deadline:
        time.sleep(0.02)
    process.send_signal(signal.SIGINT)
    _, stderr = process.communicate(timeout=LAUNCH_TIMEOUT)
    assert process.returncode == 130, stderr
    ours = [line for line in stderr.splitlines() if not line.startswith("[mpiexec@")]  # MPICH's own two lines
    assert len(ours) == 1 and ours[0].startswith("planetsim: interrupted at step "), stderr
    step = int(ours[0].split("step ")[1].split(",")[0])
    assert 1 <= step < 10, "the signal should have come before the run's end"
    assert main(["resume", str(out), "--quiet"]) == 0
    assert_same_particles_and_statistics_to_rounding(out, one_process / "global", 10)


def test_commands_of_one_process_are_refused_under_mpi():
    result = mpirun(2, "keys")
    assert result.returncode == 2
    assert [line for line in result.stderr.splitlines() if "error" in line] == [
        "planetsim: error: keys runs in one process; under mpiexec only run and resume do"
    ]


def test_a_rank_that_fails_stops_the_job_with_one_line(tmp_path):
    """Rank 1's gravity raises at its third call; the job ends (no rank waits for it
    forever), non-zero, with one line naming the rank and the reason."""
    result = mpirun_script(
        tmp_path / "fail_on_rank_1.py",
        f"""
        import sys
        from mpi4py import MPI
        from kernels.taichi import TaichiBackend
        from sim.cli import main

        if MPI.COMM_WORLD.Get_rank() == 1:
            calls = []
            original = TaichiBackend.gravity

            def failing(self, *args, **kwargs):
                calls.append(1)
                if len(calls) == 3:
                    raise MemoryError("out of memory (injected by the test)")
                return original(self, *args, **kwargs)

            TaichiBackend.gravity = failing
        sys.exit(main(["run", {SCENE!r}, "--out", {str(tmp_path / "out")!r}, "--steps", "10", *{SETTINGS!r}]))
    """,
    )
    assert result.returncode != 0
    lines = [line for line in result.stderr.splitlines() if line.startswith("planetsim: error")]
    assert lines == ["planetsim: error: rank 1 of 2 failed: MemoryError: out of memory (injected by the test)"]


@pytest.mark.parametrize("ranks, gravity", [(2, "tree"), (4, "tree"), (2, "fmm")])
def test_domain_decomposition_is_the_one_process_run(one_process, tmp_path, ranks, gravity):
    """Each rank owns a domain, imports its SPH halos and its locally essential tree (the
    fmm: gathered positions); after 10 steps every particle's state is one process's bit
    for bit (the same neighbours and tree nodes, summed in the same order), and the
    statistics, whose sums the ranks add, are to rounding."""
    method = FMM if gravity == "fmm" else []
    result = mpirun(ranks, "run", SCENE, "--out", str(tmp_path), "--steps", "10", *SETTINGS, *DOMAINS, *method)
    assert result.returncode == 0, result.stderr
    reference = one_process / ("fmm" if gravity == "fmm" else "global")
    assert_same_particles_and_statistics_to_rounding(tmp_path, reference, 10)


def test_interface_density_under_domains(one_process, tmp_path):
    """The interface density's iterations on each rank's own particles and halo, the halo's
    densities exchanged before each (layered planets: most of 2000 particles are at an
    interface): one process's run (particles bit for bit)."""
    result = mpirun(2, "run", LAYERED, "--out", str(tmp_path), "--steps", "5", *SETTINGS, *DOMAINS, *INTERFACE)
    assert result.returncode == 0, result.stderr
    assert_same_particles_and_statistics_to_rounding(tmp_path, one_process / "interface", 5)


def test_a_density_halo_too_small_is_exchanged_again(one_process, tmp_path):
    """With the density halo's margin below one support, every solve searches past it:
    the exchange and the pass are repeated, and the run is still one process's."""
    arguments = ["run", SCENE, "--out", str(tmp_path / "out"), "--steps", "10", *SETTINGS, *DOMAINS]
    exchanges = watched_run(tmp_path / "small_halo.py", "density", "self.density_exchanges", arguments,
                            prelude="from kernels.mpi import halo; halo.HALO_MARGIN = 0.5")  # fmt: skip
    assert min(exchanges) >= 2
    assert_same_particles_and_statistics_to_rounding(tmp_path / "out", one_process / "global", 10)


def test_a_cut_kept_and_a_sort_in_place(tmp_path):
    """A polytrope in equilibrium: the cut is kept while it balances the cost, and in the
    steps where no particle crosses it each rank sorts its own particles on its device,
    with no migration; the run is still one process's."""
    polytrope = "scenes/verify/polytrope.toml"
    settings = ["--steps", "10", "--set", "initial_conditions.particles=2000", "--set", "run.precision=f64",
                "--no-recording", "--quiet"]  # fmt: skip
    assert main(["run", polytrope, "--out", str(tmp_path / "one"), *settings]) == 0
    arguments = ["run", polytrope, "--out", str(tmp_path / "two"), *settings, *DOMAINS]
    assert len(watched_run(tmp_path / "in_place.py", "_sort_in_place", "1", arguments)) >= 2
    assert_same_particles_and_statistics_to_rounding(tmp_path / "two", tmp_path / "one", 10)


def test_outputs_are_gathered_on_rank_0_alone(tmp_path):
    """An output's arrays (gather_arrays: snapshots, checkpoints, recording frames) come to
    rank 0, equal to what every rank's get_arrays gives; the other ranks get None and
    receive nothing for them."""
    result = mpirun_script(
        tmp_path / "gather.py",
        f"""
        import numpy as np
        import sim
        from sim.parallel import world

        scene = sim.load_scene({SCENE!r}, ["initial_conditions.particles=2000", "run.decomposition=domains"])
        simulation = sim.Simulation(scene, log=lambda *args: None)
        simulation.step()
        backend = simulation.backend
        everywhere = backend.get_arrays("id", "position")
        before = backend.received_bytes
        gathered = backend.gather_arrays("id", "position")
        if world().rank == 0:
            assert all(np.array_equal(gathered[name], everywhere[name]) for name in everywhere)
            assert len(gathered["id"]) == 2000 and backend.received_bytes > before
            print("gathered on rank 0")
        else:
            assert gathered is None and backend.received_bytes == before
            assert simulation.gathered_particles("position") is None
        if world().rank == 0:
            assert np.array_equal(simulation.gathered_particles("position")["position"],
                                  simulation.particles("position")["position"])
        else:
            simulation.particles("position")
    """,
    )
    assert result.returncode == 0, result.stderr
    assert "gathered on rank 0" in result.stdout


@pytest.mark.parametrize("ranks", [2, 4])
def test_domains_in_a_periodic_box(tmp_path, ranks):
    """The Gresho vortex in its periodic box: the halo's cells are paired across the box's
    faces (their nearest periodic images), and the run is one process's."""
    gresho = "scenes/verify/gresho.toml"
    settings = ["--steps", "5", "--set", "initial_conditions.resolution=32", "--set", "run.precision=f64",
                "--no-recording", "--quiet"]  # fmt: skip
    assert main(["run", gresho, "--out", str(tmp_path / "one"), *settings]) == 0
    result = mpirun(ranks, "run", gresho, "--out", str(tmp_path / "many"), *settings, *DOMAINS)
    assert result.returncode == 0, result.stderr
    assert_same_particles_and_statistics_to_rounding(tmp_path / "many", tmp_path / "one", 5)


def test_domain_cut_and_rows():
    """Every domain gets a top cell, even where one cell outweighs a share; packed rows
    come back as the arrays they were."""
    cost = np.array([100.0, 1, 1, 1, 1])
    bounds = nonempty_bounds(cost, 4)
    assert bounds[0] == 0 and bounds[-1] == 5 and np.all(np.diff(bounds) >= 1)
    arrays = {"position": np.random.default_rng(1).normal(size=(7, 3)), "id": np.arange(7, dtype=np.int32),
              "key": np.arange(7, dtype=np.uint64) << np.uint64(40)}  # fmt: skip
    rows = Rows(arrays)
    back = rows.unpack(rows.data[::-1])
    for name, values in arrays.items():
        assert back[name].dtype == values.dtype and np.array_equal(back[name], values[::-1]), name
    none = Rows({name: values[:0] for name, values in arrays.items()})  # a rank that sends nothing
    assert none.data.shape == (0, rows.data.shape[1]) and none.unpack(none.data)["position"].shape == (0, 3)


def test_share_bounds_cut_equal_weights():
    assert share_bounds(np.ones(10), 4).tolist() == [0, 2, 5, 7, 10]
    weights = np.zeros(12)
    weights[[1, 2, 9, 10]] = 1  # the active particles of a sub-step: two on each side
    bounds = share_bounds(weights, 2)
    assert weights[: bounds[1]].sum() == weights[bounds[1] :].sum() == 2
    assert share_bounds(np.zeros(6), 3).tolist() == [0, 2, 4, 6]
    assert share_bounds(np.ones(2), 4).tolist()[-1] == 2 and np.all(np.diff(share_bounds(np.ones(2), 4)) >= 0)
