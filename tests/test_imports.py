"""Imports run one way: no import circle among the modules of sim/, kernels/ and viewer/.

The graph is read from the source (standard library ``ast``, nothing is imported): every
``import`` and ``from ... import`` of a module of these packages counts, at the top of a
file, inside a function or under ``if TYPE_CHECKING:`` alike, since a circle that only
type annotations or a deferred import close is still a circle in the design.  A package's
``__init__`` imported on the way to a submodule is not counted (Python runs it first for
every module of the package; that is the composition root's job, not a dependency).

The layering this holds (docs/layout.md): sim/vocabulary.py (the scene's words, imports
nothing of sim/) -> sim/eos, sim/problems -> sim/scene.py -> sim/simulation.py -> the runner,
the report, the campaign and the command line.
"""

from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("sim", "kernels", "viewer")


def module_name(path: Path) -> str:
    parts = list(path.relative_to(ROOT).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts = parts[:-1]
    return ".".join(parts)


def project_modules() -> dict[str, Path]:
    """{dotted name: file} of every module of the packages."""
    return {module_name(path): path for package in PACKAGES for path in sorted((ROOT / package).rglob("*.py"))}


def imported_modules(name: str, path: Path, modules: dict[str, Path]) -> set[str]:
    """The project modules that module ``name`` imports anywhere in its file."""
    package = name.split(".") if path.name == "__init__.py" else name.split(".")[:-1]

    def known(dotted: str) -> str | None:
        """dotted, or the nearest enclosing module of it that exists."""
        while dotted and dotted not in modules:
            dotted = dotted.rpartition(".")[0]
        return dotted or None

    found = set()
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            targets = [known(alias.name) for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package[: len(package) - (node.level - 1)]
                source = ".".join(base + ([node.module] if node.module else []))
            else:
                source = node.module or ""
            # `from package import module` imports the module; `from module import name` the module
            targets = [
                f"{source}.{alias.name}" if f"{source}.{alias.name}" in modules else known(source)
                for alias in node.names
            ]
        else:
            continue
        found.update(t for t in targets if t and t.split(".")[0] in PACKAGES)
    found.discard(name)
    return found


def import_graph() -> dict[str, set[str]]:
    modules = project_modules()
    return {name: imported_modules(name, path, modules) for name, path in modules.items()}


def circles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components of more than one module (Tarjan, iterative)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    found = []
    for root in sorted(graph):
        if root in index:
            continue
        work = [(root, iter(sorted(graph[root])))]
        index[root] = low[root] = len(index)
        stack.append(root)
        on_stack.add(root)
        while work:
            node, children = work[-1]
            child = next(children, None)
            if child is not None:
                if child not in index:
                    index[child] = low[child] = len(index)
                    stack.append(child)
                    on_stack.add(child)
                    work.append((child, iter(sorted(graph[child]))))
                elif child in on_stack:
                    low[node] = min(low[node], index[child])
                continue
            work.pop()
            if work:
                parent = work[-1][0]
                low[parent] = min(low[parent], low[node])
            if low[node] == index[node]:
                component = []
                while True:
                    member = stack.pop()
                    on_stack.discard(member)
                    component.append(member)
                    if member == node:
                        break
                if len(component) > 1:
                    found.append(sorted(component))
    return found


def cycle_path(graph: dict[str, set[str]], component: list[str]) -> list[str]:
    """One circle through the component's first module: a -> b -> ... -> a (breadth first)."""
    start, members = component[0], set(component)
    previous: dict[str, str] = {}
    queue = [start]
    while queue:
        node = queue.pop(0)
        for child in sorted(graph[node] & members):
            if child == start:
                path = [node]
                while path[-1] != start:
                    path.append(previous[path[-1]])
                return [start, *reversed(path[:-1]), start]
            if child not in previous:
                previous[child] = node
                queue.append(child)
    raise AssertionError(f"no circle through {start}")


def test_the_graph_sees_imports_everywhere():
    """The walk finds the kinds of import the test is about: in a function, under TYPE_CHECKING."""
    graph = import_graph()
    assert "sim.vocabulary" in graph["sim.scene"]
    assert "sim.problems" in graph["sim"]  # the composition root fills the registry
    assert "kernels.params" in graph["kernels.switches"]  # under TYPE_CHECKING
    assert "sim.problems.planets" in graph["sim.campaign.bodies"]  # inside a function


def test_no_import_circles():
    graph = import_graph()
    found = circles(graph)
    message = "\n".join(
        f"import circle of {len(c)} modules: {', '.join(c)}\n  e.g. {' -> '.join(cycle_path(graph, c))}" for c in found
    )
    assert not found, message


def test_vocabulary_imports_nothing_of_sim():
    graph = import_graph()
    assert not {name for name in graph["sim.vocabulary"] if name.split(".")[0] == "sim"}, graph["sim.vocabulary"]
    assert not graph["sim.vocabulary"] - {name for name in graph if name.startswith("kernels")}
