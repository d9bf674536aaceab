"""Every teaching notebook (notebooks/*.ipynb) runs top to bottom, headless, at its tiny
size (PLANETSIM_NOTEBOOK_SMALL=1), with no error output.  Each notebook's own assert cells
check its physics (Sod's L1 error, the tree's force error, energy conservation, backends
agreeing), so an error here is a failed check or a broken lesson.

The widgets' callbacks never fire headless; each notebook runs its default setting once."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

nbformat = pytest.importorskip("nbformat", reason="the [notebook] extra is not installed")
nbclient = pytest.importorskip("nbclient", reason="the [notebook] extra is not installed")

NOTEBOOKS = sorted((Path(__file__).resolve().parents[1] / "notebooks").glob("*.ipynb"))
CELL_TIMEOUT_S = 240


def test_the_lessons_are_there():
    names = [path.name for path in NOTEBOOKS]
    for lesson in ("01_kernels", "02_shock_tube", "03_star", "04_gravity", "05_two_planets", "06_swapping_backends"):
        assert any(name.startswith(lesson) for name in names), f"{lesson} missing from {names}"


def test_each_lesson_ends_with_questions_answered_by_its_sliders():
    """The last cell asks two or three questions; each question that moves a control names
    it as the control is labelled (*eta*), and the notebook has such controls."""
    for path in NOTEBOOKS:
        notebook = nbformat.read(path, as_version=4)
        code = "\n".join(cell.source for cell in notebook.cells if cell.cell_type == "code")
        labels = re.findall(r'description="([^"]+)"', code)
        assert labels and ("slider_panel(" in code or ".observe(" in code), f"{path.name} has no sliders"
        last = notebook.cells[-1]
        assert last.cell_type == "markdown" and last.source.startswith("## Questions"), path.name
        questions = re.findall(r"^\d\. (.*(?:\n   .*)*)", last.source, flags=re.MULTILINE)
        assert 2 <= len(questions) <= 3, (path.name, questions)
        moving = [q for q in questions if re.match(r"(Move|Switch) \*", q)]
        assert len(moving) >= 2, f"{path.name}: fewer than two questions move a slider"
        for question in moving:
            for name in re.findall(r"\*([^*]+)\*", question):
                assert any(label.startswith(name) for label in labels), f"{path.name}: no control {name!r} in {labels}"


def _errors(notebook) -> list[str]:
    found = []
    for cell in notebook.cells:
        for output in cell.get("outputs", []):
            if output.output_type == "error":
                found.append(f"{output.ename}: {output.evalue}")
            elif output.output_type == "stream" and output.name == "stderr" and "Traceback" in output.text:
                found.append(output.text[-2000:])
    return found


@pytest.mark.parametrize("path", NOTEBOOKS, ids=[path.stem for path in NOTEBOOKS])
def test_notebook_runs_headless(path, monkeypatch):
    monkeypatch.setenv("PLANETSIM_NOTEBOOK_SMALL", "1")
    monkeypatch.setenv("RERUN_ANALYTICS", "0")
    notebook = nbformat.read(path, as_version=4)
    client = nbclient.NotebookClient(
        notebook,
        timeout=CELL_TIMEOUT_S,
        kernel_name="python3",
        resources={"metadata": {"path": str(path.parent)}},
        allow_errors=True,  # collected below, with every cell's error named
    )
    client.execute()
    errors = _errors(notebook)
    assert not errors, f"{path.name}:\n" + "\n".join(errors)
