"""The command line never shows a traceback and never exits 0 with an error: a property-based
fuzz of argument lists for every command (hypothesis), run in this process through
``sim.cli.main`` as the console script runs it.  The runs it makes are kept tiny (60
particles, a few steps), so that a valid argument list is cheap too."""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from sim.cli import main

IMPACT = "scenes/impact.toml"
TINY = ["--set", "initial_conditions.particles=60", "--set", "run.max_steps=3", "--quiet"]

junk = st.sampled_from(["", "-", "--", "x", "nan", "inf", "-1", "0", "1e400", "é", "--nope", "a=b", "=1", " "])
counts = st.sampled_from(["-3", "0", "1", "2", "two", "", "1.5", "nan"])
times = st.sampled_from(["-1", "0", "0.01", "nan", "inf", "x", "1e-300"])
checkpoint_every = st.sampled_from(["0", "1", "2", "2m", "-1", "x", "0m", "m", "1e9m"])
ports = st.sampled_from(["-1", "0", "70000", "port", "65536"])  # never a free, valid port: no server starts
overrides = st.sampled_from(
    ["hydro.eta=-1", "hydro.eta=1.3", "nope=1", "=", "x", "run.precision=f128", "timestep.cfl=0.2", "gravity.theta=nan",
     "initial_conditions.particles=-5", "run.backend=reference", "hydro.kernel=cubic"]
)  # fmt: skip


def option(name: str, values) -> st.SearchStrategy[list[str]]:
    return values.map(lambda value: [name, value])


def groups(*strategies, max_size: int) -> st.SearchStrategy[list[str]]:
    return st.lists(st.one_of(*strategies), max_size=max_size).map(lambda gs: [token for g in gs for token in g])


# options that a run takes, and mistakes: a list mixes a few of each, so that a mistake is
# often the only one and reaches the check it is meant for
good_run_options = st.one_of(
    option("--steps", st.sampled_from(["0", "1", "2"])), option("--t-end", st.sampled_from(["0.01", "0.05"])),
    option("--every", st.sampled_from(["1", "2"])), option("--snapshot-every", st.sampled_from(["0", "1"])),
    option("--checkpoint-every", st.sampled_from(["1", "2", "1e9m"])), option("--device", st.just("cpu")),
    option("--backend", st.sampled_from(["taichi", "reference"])),
    option("--set", st.sampled_from(["timestep.cfl=0.2", "hydro.eta=1.3", "gravity.theta=0.5"])),
    st.sampled_from([["--overwrite"], ["--no-recording"], ["--force"]]),
)  # fmt: skip
bad_run_options = st.one_of(
    option("--steps", counts), option("--t-end", times), option("--every", counts),
    option("--snapshot-every", counts), option("--checkpoint-every", checkpoint_every),
    option("--serve", ports), option("--connect", st.sampled_from(["x", "rerun+http://127.0.0.1:1/proxy"])),
    option("--backend", st.sampled_from(["nope", ""])), option("--device", st.sampled_from(["cuda", "gpu"])),
    option("--set", overrides), junk.map(lambda j: [j]),
)  # fmt: skip
run_options = (
    st.tuples(st.lists(good_run_options, max_size=3), st.lists(bad_run_options, max_size=1))
    .flatmap(lambda parts: st.permutations(parts[0] + parts[1]))
    .map(lambda gs: [token for g in gs for token in g])
)
resume_options = st.lists(
    st.one_of(
        option("--steps", counts), option("--t-end", times), option("--set", overrides),
        option("--checkpoint", st.sampled_from(["checkpoint.hdf5", "checkpoint_previous.hdf5", "nope.hdf5", "../x"])),
        option("--serve", ports), junk.map(lambda j: [j]),
    ),
    max_size=4,
).map(lambda groups: [token for group in groups for token in group])  # fmt: skip
analyse_options = st.lists(
    st.one_of(
        option("--snapshot", st.sampled_from(["snapshot_0002.hdf5", "nope.hdf5", "run.json", ""])),
        option("--min-particles", counts), option("--planet-density", times), option("--satellite-density", times),
        st.sampled_from([["--all"], ["--quiet"]]), junk.map(lambda j: [j]),
    ),
    max_size=4,
).map(lambda groups: [token for group in groups for token in group])  # fmt: skip


@pytest.fixture(scope="module")
def folders(tmp_path_factory):
    """A finished run with checkpoints (resumed and analysed by the fuzz), an empty folder, a
    file where a folder should be, and a scene that does not parse."""
    root = tmp_path_factory.mktemp("fuzz")
    run = root / "run"
    assert main(["run", IMPACT, "--out", str(run), "--steps", "2", "--checkpoint-every", "1",
                 "--snapshot-every", "1", *TINY]) == 0  # fmt: skip
    (root / "empty").mkdir()
    (root / "file").write_text("not a folder")
    (root / "bad.toml").write_text("[run\nprecision = ")
    return root


def check(arguments: list[str], capsys) -> None:
    try:
        code = main(arguments)
    except SystemExit as exit:  # argparse: --help (0) or a usage error (2)
        code = exit.code
    captured = capsys.readouterr()
    assert "Traceback" not in captured.err, (arguments, captured.err)
    assert "internal error" not in captured.err, (arguments, captured.err)
    if code == 0:
        assert "error:" not in captured.err, (arguments, captured.err)
    else:
        assert "error" in captured.err, (arguments, code, captured.err)


FUZZ = settings(max_examples=80, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])


# a mistake that only one option value reaches (tried: a bug planted behind --connect x)
# is found within about 300 examples; 200 of the run's arguments take about 15 s
@settings(FUZZ, max_examples=200)
@given(
    scene=st.sampled_from([IMPACT, IMPACT, IMPACT, "nope.toml", "bad.toml", "scenes"]),  # mostly past the scene
    out=st.sampled_from(["new", "new", "new", "run", "empty", "file", "file/below"]),
    options=run_options,
)
def test_run_arguments(folders, capsys, scene, out, options):
    scene = str(folders / scene) if scene == "bad.toml" else scene
    target = folders / out
    if out == "new":
        shutil.rmtree(target, ignore_errors=True)
    check(["run", scene, "--out", str(target), *options, *TINY], capsys)


@FUZZ
@given(folder=st.sampled_from(["run", "empty", "file", "nope"]), options=resume_options)
def test_resume_arguments(folders, capsys, folder, options):
    check(["resume", str(folders / folder), *options, "--quiet"], capsys)


@FUZZ
@given(folder=st.sampled_from(["run", "empty", "file", "nope"]), options=analyse_options)
def test_analyse_and_other_commands(folders, capsys, folder, options):
    check(["analyse", str(folders / folder), *options], capsys)


@FUZZ
@given(st.lists(junk | st.sampled_from(["keys", "crosscheck", "report", "--help", "run", "--update"]), max_size=4))
def test_any_words(capsys, words):
    if words[:1] == ["report"]:
        words = [*words, "--backend", "nope"]  # never a whole report
    if words[:1] == ["crosscheck"]:
        words = [*words, *TINY[:2], "--steps", "1"]
    if "--update" in words:
        return  # rewrites a file: tested in test_cli
    check(words, capsys)


def test_fuzz_prepared_a_real_run(folders):
    assert Path(folders / "run" / "run.json").exists()
