"""The peak-memory estimate (sim/memory.py): against the measured peaks of real runs, its
refusal of runs that cannot fit, the particle counts it reads from scenes, and what it
reads from /proc and the cgroup files (fake ones here)."""

from __future__ import annotations

import re
import time
from pathlib import Path

import h5py
import numpy as np
import pytest

from sim import eos, initial_conditions, memory
from sim.problems import PROBLEMS
from sim.scene import SceneError, load_scene
from sim.snapshot import write_snapshot
from sim.units import Units, gravitational_constant

ROOT = Path(__file__).resolve().parents[1]
GIB = 1 << 30


# -- the estimate against measured runs -------------------------------------------------------
# The estimate counts the transient of compiling the kernels (a first run with no Taichi cache),
# so a warm run sits further below it; 1.6 leaves room for that at 1e5 particles, where the
# base is still a third of the peak.
UPPER_BAND = 1.6


def measured_and_estimated(scene_path: str, overrides: list[str], tmp_path) -> tuple[int, memory.MemoryEstimate]:
    estimated = memory.estimate(load_scene(ROOT / scene_path, overrides), recording=False)
    measured = memory.measure_run(scene_path, overrides, steps=2, out_dir=tmp_path / "run", cwd=ROOT)
    assert measured.returncode == 0, measured.output
    assert 5e4 <= estimated.particles <= 2e5
    assert measured.peak_bytes <= estimated.peak_bytes <= UPPER_BAND * measured.peak_bytes, (
        f"measured {measured.peak_bytes / 1e6:.0f} MB, estimated {estimated.describe()}"
    )
    return measured.peak_bytes, estimated


@pytest.mark.parametrize(
    "scene_path, overrides",
    [
        ("scenes/verify/plummer.toml", ["initial_conditions.particles=100000"]),  # gravity only, f64
        ("scenes/verify/sedov.toml", ["initial_conditions.resolution=46"]),  # hydro only, periodic, f64
    ],
    ids=["plummer", "sedov"],
)
def test_measured_peak_lies_under_the_estimate_and_near_it(scene_path, overrides, tmp_path):
    measured_and_estimated(scene_path, overrides, tmp_path)


def test_measured_growth_with_the_particles_lies_under_the_estimates_and_near_it(tmp_path):
    """The impact (hydro + tree, f32) at two counts: each peak within the band, and the
    growth between them, where the base cancels, within the band of the estimate's growth."""
    runs = [
        measured_and_estimated("scenes/impact.toml", [f"initial_conditions.particles={n}"], tmp_path / str(n))
        for n in (50_000, 200_000)
    ]
    measured_growth = runs[1][0] - runs[0][0]
    estimated_growth = runs[1][1].peak_bytes - runs[0][1].peak_bytes
    assert measured_growth <= estimated_growth <= 1.5 * measured_growth, (measured_growth, estimated_growth)


# -- check ------------------------------------------------------------------------------------
FIGURES = re.compile(
    r"needs about (?P<needed>\S+) GB of memory(?: \((?P<each>\S+) GB for each of its (?P<ranks>\d+) ranks here\))? "
    r"and this machine has (?P<available>\S+) GB available \((?P<source>[^)]+)\)"
)
ROUNDING = 6e-3  # the figures have 3 significant digits


def figures(message: str) -> dict:
    found = FIGURES.search(message)
    assert found, message
    return found.groupdict()


@pytest.mark.parametrize("particles", [2_000_000_000, 1_000_000_000_000])
def test_check_refuses_what_no_machine_here_holds_in_one_line(particles):
    started = time.perf_counter()
    scene = load_scene(ROOT / "scenes/impact.toml", [f"initial_conditions.particles={particles}"])
    with pytest.raises(SceneError) as refused:
        memory.check(scene)
    assert time.perf_counter() - started < 2.0
    message = str(refused.value)
    assert "\n" not in message
    assert message.startswith(f"initial_conditions.particles = {particles}: ")
    assert "--force" in message and "mpiexec -n P" in message
    found = figures(message)
    assert float(found["needed"]) == pytest.approx(memory.estimate(scene).peak_bytes / 1e9, rel=ROUNDING)
    available, source = memory.available_bytes()
    assert float(found["available"]) == pytest.approx(available / 1e9, rel=0.05)  # free memory moves a little
    assert found["source"] == source and found["each"] is None
    assert float(found["needed"]) > float(found["available"])


def test_estimate_grows_in_proportion_to_the_particles_at_large_counts():
    def needed(particles: float) -> float:
        scene = load_scene(ROOT / "scenes/impact.toml", [f"initial_conditions.particles={particles:.0f}"])
        return memory.estimate(scene).peak_bytes

    assert needed(1e12) / needed(2e9) == pytest.approx(500, rel=1e-3)  # the base is lost in both


def write_meminfo(proc: Path, available_bytes: int, **others_kb: int) -> None:
    proc.mkdir(parents=True, exist_ok=True)
    fields = {"MemTotal": 64 * GIB // 1024, "MemAvailable": available_bytes // 1024, **others_kb}
    (proc / "meminfo").write_text("".join(f"{name}:  {value} kB\n" for name, value in fields.items() if value >= 0))


def test_check_compares_with_the_memory_given_and_counts_every_rank_on_the_node(tmp_path):
    scene = load_scene(ROOT / "scenes/impact.toml", ["initial_conditions.particles=1000000"])
    needed = memory.estimate(scene, ranks=4).peak_bytes
    write_meminfo(tmp_path / "proc", int(3.5 * needed))  # room for three ranks of four
    roots = {"proc_root": tmp_path / "proc", "sys_root": tmp_path / "sys"}
    assert memory.check(scene, ranks=4, ranks_on_node=3, **roots).peak_bytes == needed
    with pytest.raises(SceneError) as refused:
        memory.check(scene, ranks=4, ranks_on_node=4, **roots)
    found = figures(str(refused.value))
    assert float(found["needed"]) == pytest.approx(4 * needed / 1e9, rel=ROUNDING)
    assert float(found["each"]) == pytest.approx(needed / 1e9, rel=ROUNDING) and found["ranks"] == "4"
    assert float(found["available"]) == pytest.approx(3.5 * needed / 1e9, rel=ROUNDING)
    assert found["source"] == "MemAvailable"


def test_replicated_ranks_are_told_to_use_domains(tmp_path):
    scene = load_scene(ROOT / "scenes/impact.toml", ["run.decomposition=replicated"])
    write_meminfo(tmp_path / "proc", 1 << 20)
    with pytest.raises(SceneError, match='run.decomposition = "domains"'):
        memory.check(scene, ranks=2, proc_root=tmp_path / "proc", sys_root=tmp_path / "sys")


# -- what the estimate counts -----------------------------------------------------------------
def impact(*overrides: str):
    return load_scene(ROOT / "scenes/impact.toml", list(overrides))


def test_breakdown_adds_up_and_describe_is_one_line():
    estimated = memory.estimate(impact("initial_conditions.particles=300000"))
    assert sum(estimated.breakdown.values()) == estimated.peak_bytes
    line = estimated.describe()
    assert "\n" not in line and "300000 particles" in line and f"{estimated.peak_bytes / 1e9:.3g} GB" in line


def test_each_stage_costs_what_it_adds():
    def peak(*overrides):
        return memory.estimate(impact("initial_conditions.particles=1000000", *overrides)).peak_bytes

    plain = peak()
    assert peak("run.precision=f64") > plain
    assert peak("gravity.method=fmm") > plain > peak("gravity.method=direct")
    assert peak("timestep.individual=true") > plain
    assert peak("gravity.enabled=false") < plain and peak("hydro.enabled=false") < plain
    assert memory.estimate(impact("initial_conditions.particles=1000000"), recording=False).peak_bytes < plain


def test_neighbour_list_counted_while_the_taichi_backend_keeps_it():
    fits = memory.NEIGHBOUR_LIST_BYTES // (4 * memory.NEIGHBOUR_LIST_CAPACITY)
    assert "neighbour list" in memory.estimate(impact(f"initial_conditions.particles={fits}")).breakdown
    assert "neighbour list" not in memory.estimate(impact(f"initial_conditions.particles={fits + 1}")).breakdown
    assert "neighbour list" not in memory.estimate(impact("run.backend=warp")).breakdown
    sedov = load_scene(ROOT / "scenes/verify/sedov.toml")  # periodic: no list
    assert "neighbour list" not in memory.estimate(sedov).breakdown


def test_neighbour_list_constants_are_the_taichi_backends():
    import kernels.taichi

    assert memory.NEIGHBOUR_LIST_CAPACITY == kernels.taichi.NEIGHBOUR_LIST_CAPACITY
    assert memory.NEIGHBOUR_LIST_BYTES == kernels.taichi.NEIGHBOUR_LIST_BYTES


def test_domains_share_the_particles_and_replicated_ranks_hold_all():
    scene = impact("initial_conditions.particles=100000000")
    alone = memory.estimate(scene).peak_bytes
    assert memory.estimate(scene, ranks=64).peak_bytes < memory.estimate(scene, ranks=8).peak_bytes < alone
    # a rank's own particles shrink with the rank count; the initial conditions of all of them and
    # the gathered outputs (rank 0) do not
    own = [memory.estimate(scene, ranks=ranks).breakdown["particle state"] for ranks in (1, 64)]
    assert own[1] < own[0] / 16
    assert memory.estimate(scene, ranks=64).breakdown["other ranks' particles"] > 0
    replicated = impact("initial_conditions.particles=100000000", "run.decomposition=replicated")
    assert memory.estimate(replicated, ranks=64).peak_bytes >= alone
    assert memory.own_particles(1000, 1) == 1000 and memory.own_particles(1000, 2) == 1000  # the halo is it all


def test_settling_counted_only_when_the_planets_settle():
    rocky = load_scene(ROOT / "scenes/rocky_impact.toml")
    unsettled = load_scene(ROOT / "scenes/rocky_impact.toml", ["initial_conditions.settle_crossings=0"])
    assert memory.estimate(rocky).breakdown["settling"] > 0
    assert "settling" not in memory.estimate(unsettled).breakdown


# -- particle counts, from the keys alone -------------------------------------------------------
COUNT_CASES = {  # type -> (scene, overrides): each built here to compare its count
    "impact": ("scenes/impact.toml", ["initial_conditions.particles=1001"]),
    "polytrope": ("scenes/stress/escaper.toml", []),
    "toy_star": ("scenes/toy_star.toml", []),
    "plummer": ("scenes/verify/plummer.toml", ["initial_conditions.particles=777"]),
    "shock_tube": ("scenes/verify/sod.toml", []),
    "sedov": ("scenes/verify/sedov.toml", ["initial_conditions.resolution=17"]),
    "noh": ("scenes/verify/noh.toml", ["initial_conditions.spacing=0.031"]),
    "square": ("scenes/verify/square.toml", ["initial_conditions.resolution=30", "initial_conditions.cube_size=0.4"]),
    "interface": ("scenes/verify/interface.toml", []),
    "gresho": ("scenes/verify/gresho.toml", ["initial_conditions.resolution=50"]),
    "kelvin_helmholtz": ("scenes/verify/kelvin_helmholtz.toml", ["initial_conditions.resolution=48"]),
    "kelvin_helmholtz_planetary": (
        "scenes/verify/kelvin_helmholtz_planetary.toml",
        ["initial_conditions.resolution=20"],
    ),
    "rayleigh_taylor": ("scenes/verify/rayleigh_taylor.toml", ["initial_conditions.resolution=10"]),
    "evrard": ("scenes/verify/evrard.toml", ["initial_conditions.particles=999"]),
    "particles": ("scenes/stress/planar.toml", []),
    "planets": (
        "scenes/rocky_impact.toml",
        ["initial_conditions.particles=500", "initial_conditions.settle_crossings=0"],
    ),
}


def built_count(scene) -> int:
    return initial_conditions.build(scene, eos.create(scene.eos), gravitational_constant(scene)).n


@pytest.mark.parametrize("kind", sorted(COUNT_CASES))
def test_particle_count_is_what_the_builder_makes(kind):
    scene = load_scene(ROOT / COUNT_CASES[kind][0], COUNT_CASES[kind][1])
    assert scene.initial_conditions.type == kind
    count, key, value = memory.particle_count(scene)
    assert count == built_count(scene)
    assert key.startswith("initial_conditions.") and value


def test_every_initial_conditions_type_has_a_count():
    assert set(PROBLEMS) - {"snapshot"} <= set(COUNT_CASES)


def test_noh_sphere_counted_by_its_volume_beyond_the_exact_limit():
    radius, spacing = 1.0, 2.0 / (memory.EXACT_SPHERE_AXIS + 2)  # just past the point-by-point count
    exact = 4.0 / 3.0 * np.pi * (radius / spacing) ** 3
    assert memory._sphere_count(radius, spacing) == pytest.approx(exact, rel=1e-9)
    small = 2.0 / memory.EXACT_SPHERE_AXIS  # on the exact side, the lattice's own count is within 1%
    assert memory._sphere_count(radius, small) == pytest.approx(4.0 / 3.0 * np.pi / small**3, rel=0.01)


def test_snapshot_count_from_the_file_without_reading_its_particles(tmp_path):
    n = 37
    rng = np.random.default_rng(1)
    path = write_snapshot(
        tmp_path / "snapshot.hdf5",
        {
            "position": rng.normal(size=(n, 3)), "velocity": np.zeros((n, 3)), "mass": np.full(n, 1.0 / n),
            "internal_energy": np.ones(n), "smoothing_length": np.full(n, 0.5), "id": np.arange(n),
        },
        time=0.0, units=Units(1.0, 1.0, 1.0),
    )  # fmt: skip
    scene_file = tmp_path / "scene.toml"
    scene_file.write_text(f'[initial_conditions]\ntype = "snapshot"\nfile = "{path}"\n')
    scene = load_scene(scene_file)
    assert memory.particle_count(scene) == (built_count(scene), "initial_conditions.file", repr(str(path)))
    header_only = tmp_path / "header_only.hdf5"  # a count beyond 32 bits: NumPart_Total's high word
    with h5py.File(header_only, "w") as f:
        f.create_group("Header").attrs.update({"NumPart_Total": [5, 0, 0], "NumPart_Total_HighWord": [3, 0, 0]})
    assert memory._snapshot_count(str(header_only)) == 5 + (3 << 32)
    with pytest.raises(SceneError, match="cannot open as HDF5"):
        memory._snapshot_count(str(tmp_path / "missing.hdf5"))


# -- what the machine can give: fake /proc and /sys -----------------------------------------------
def fake_machine(tmp_path, cgroup_lines: str, files: dict[str, str], available: int = 20 * GIB):
    """A /proc with meminfo and self/cgroup, and a /sys holding the given files."""
    proc, sys_root = tmp_path / "proc", tmp_path / "sys"
    write_meminfo(proc, available)
    (proc / "self").mkdir()
    (proc / "self" / "cgroup").write_text(cgroup_lines)
    for relative, text in files.items():
        path = sys_root / relative
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(text)
    return {"proc_root": proc, "sys_root": sys_root}


def test_meminfo_alone_without_cgroup_limits(tmp_path):
    roots = fake_machine(tmp_path, "0::/\n", {"fs/cgroup/cgroup.controllers": "cpu memory\n"}, available=7 * GIB)
    assert memory.available_bytes(**roots) == (7 * GIB, "MemAvailable")


def test_meminfo_of_a_kernel_without_memavailable(tmp_path):
    write_meminfo(tmp_path / "proc", -1, MemFree=1000, Buffers=200, Cached=30)
    assert memory.available_bytes(tmp_path / "proc", tmp_path / "sys") == (1230 * 1024, "MemAvailable")


def test_cgroup_v2_limit_of_an_ancestor_binds(tmp_path):
    limit, usage, inactive = 8 * GIB, 3 * GIB, 1 * GIB
    roots = fake_machine(
        tmp_path,
        "0::/batch.slice/job42\n",
        {
            "fs/cgroup/cgroup.controllers": "cpu memory\n",
            "fs/cgroup/batch.slice/memory.max": f"{limit}\n",
            "fs/cgroup/batch.slice/memory.current": f"{usage}\n",
            "fs/cgroup/batch.slice/memory.stat": f"anon 123\ninactive_file {inactive}\nactive_file 5\n",
            "fs/cgroup/batch.slice/job42/memory.max": "max\n",
            "fs/cgroup/batch.slice/job42/memory.current": f"{usage}\n",
        },
    )
    assert memory.available_bytes(**roots) == (limit - (usage - inactive), "cgroup v2 memory.max")


def test_cgroup_v2_limit_looser_than_memavailable_does_not_bind(tmp_path):
    roots = fake_machine(
        tmp_path,
        "0::/job\n",
        {"fs/cgroup/cgroup.controllers": "memory\n", "fs/cgroup/job/memory.max": f"{64 * GIB}\n",
         "fs/cgroup/job/memory.current": f"{GIB}\n"},
        available=5 * GIB,
    )  # fmt: skip
    assert memory.available_bytes(**roots) == (5 * GIB, "MemAvailable")


def test_cgroup_v1_limit_binds_and_its_unlimited_ancestors_do_not(tmp_path):
    limit, usage, inactive = 4 * GIB, GIB, GIB // 2
    roots = fake_machine(
        tmp_path,
        "5:cpu,cpuacct:/slurm/job7\n4:memory:/slurm/job7\n0::/\n",
        {
            "fs/cgroup/memory/memory.limit_in_bytes": "9223372036854771712\n",
            "fs/cgroup/memory/memory.usage_in_bytes": f"{10 * GIB}\n",
            "fs/cgroup/memory/slurm/job7/memory.limit_in_bytes": f"{limit}\n",
            "fs/cgroup/memory/slurm/job7/memory.usage_in_bytes": f"{usage}\n",
            "fs/cgroup/memory/slurm/job7/memory.stat": f"cache 9\ntotal_inactive_file {inactive}\n",
        },
    )
    assert memory.available_bytes(**roots) == (limit - (usage - inactive), "cgroup v1 memory.limit_in_bytes")


def test_cgroup_v1_in_a_container_whose_mount_root_is_its_cgroup(tmp_path):
    roots = fake_machine(
        tmp_path,
        "4:memory:/docker/0123abcd\n",  # a path of the host's hierarchy, not under this mount
        {"fs/cgroup/memory/memory.limit_in_bytes": f"{2 * GIB}\n",
         "fs/cgroup/memory/memory.usage_in_bytes": f"{GIB // 4}\n"},
    )  # fmt: skip
    assert memory.available_bytes(**roots) == (2 * GIB - GIB // 4, "cgroup v1 memory.limit_in_bytes")


def test_unreadable_cgroup_files_leave_memavailable(tmp_path):
    roots = fake_machine(tmp_path, "0::/gone\n4:memory:/also/gone\n", {}, available=3 * GIB)
    assert memory.available_bytes(**roots) == (3 * GIB, "MemAvailable")


def test_without_meminfo_the_physical_memory_and_without_that_no_refusal(tmp_path, monkeypatch):
    roots = {"proc_root": tmp_path / "no-proc", "sys_root": tmp_path / "no-sys"}
    physical, source = memory.available_bytes(**roots)
    assert source == "physical memory" and physical > 0
    monkeypatch.setattr(memory, "_physical_memory", lambda: None)
    assert memory.available_bytes(**roots) == (0, "unknown")
    huge = load_scene(ROOT / "scenes/impact.toml", ["initial_conditions.particles=1000000000000"])
    assert memory.check(huge, **roots).particles == 1_000_000_000_000  # nothing to compare with: no refusal
