"""The formatter's settings hold together: the ruff that CI runs (.ci/run, from the [lint]
extra) is the one the pre-commit configuration runs, and formatting is left to it: only a
few tables of constants, whose layout carries meaning, opt out with ``# fmt: skip``."""

from __future__ import annotations

import re
import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
MOST_FORMAT_SKIPS = 20


def test_ci_and_pre_commit_run_the_same_ruff():
    extras = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["optional-dependencies"]
    (pinned,) = [spec for spec in extras["lint"] if spec.startswith("ruff")]
    version = pinned.split("==")[1]
    hooks = (ROOT / ".pre-commit-config.yaml").read_text()
    assert re.search(rf"ruff-pre-commit\s+rev: v{re.escape(version)}\b", hooks), (pinned, hooks)
    run = (ROOT / ".ci" / "run").read_text().splitlines()
    checks = [run.index(".venv/bin/ruff check ."), run.index(".venv/bin/ruff format --check .")]
    tests = next(i for i, line in enumerate(run) if "pytest" in line)
    assert max(checks) < tests, "ruff runs before the tests"
    assert "lint" in next(spec for spec in extras["test"] if spec.startswith("planetsim["))


def test_few_lines_opt_out_of_the_formatter():
    skips = [
        f"{path.relative_to(ROOT)}:{number}"
        for folder in ("sim", "kernels", "viewer")
        for path in sorted((ROOT / folder).rglob("*.py"))
        for number, line in enumerate(path.read_text().splitlines(), 1)
        if "fmt: skip" in line or "fmt: off" in line
    ]
    assert len(skips) <= MOST_FORMAT_SKIPS, skips
