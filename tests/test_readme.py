"""The README and the documentation site: the two commands are the ones CI runs, the README
stays short and links only to what exists, and the site builds with every scene key.  The
demo's stated figures are checked against a run of it in tests/test_demo.py."""

from __future__ import annotations

import importlib.util
import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

from sim.scene import keys_table

ROOT = Path(__file__).resolve().parent.parent


def figures_module():
    """docs/figures.py (a script, not a package module) as a module."""
    spec = importlib.util.spec_from_file_location("docs_figures", ROOT / "docs" / "figures.py")
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # its dataclass looks its module up there
    spec.loader.exec_module(module)
    return module


figures = figures_module()


def test_the_readme_test_command_is_what_ci_runs():
    demo, tests = figures.commands()
    assert demo.startswith("python3 -m venv .venv && .venv/bin/pip install -e . && ")
    assert tests in (ROOT / ".ci" / "run").read_text().splitlines()
    arguments = figures.demo_arguments()
    assert arguments[0] == "run" and (ROOT / arguments[1]).is_file()


def test_the_readme_is_short_and_links_only_to_what_exists():
    text = (ROOT / "README.md").read_text()
    assert len(text.splitlines()) <= 160
    for target in re.findall(r"\]\(([^)#]+)\)", text):
        if not target.startswith("https://"):
            assert (ROOT / target).exists(), target


def test_the_documentation_builds_strictly_with_every_scene_key(tmp_path):
    """mkdocs build --strict (a warning, e.g. a broken link, fails it), and the scene-keys page
    holds every key of the schema."""
    mkdocs = shutil.which("mkdocs", path=str(Path(sys.executable).parent))
    assert mkdocs, "mkdocs is not installed: pip install -e '.[docs]'"
    site = tmp_path / "site"
    result = subprocess.run(
        [mkdocs, "build", "--strict", "--site-dir", str(site)],
        cwd=ROOT,
        capture_output=True,
        text=True,
        env={**os.environ, "NO_MKDOCS_2_WARNING": "1"},
        check=False,
    )
    assert result.returncode == 0, result.stderr[-2000:]
    page = (site / "scenes" / "index.html").read_text()
    keys = re.findall(r"^\| `([^`]+)` \|", keys_table(), re.MULTILINE)
    assert len(keys) > 100
    missing = [key for key in keys if f"<code>{key.split(' (')[0]}" not in page]
    assert not missing, missing
    assert "Simulation" in (site / "api" / "index.html").read_text()
