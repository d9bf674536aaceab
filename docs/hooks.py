"""MkDocs hooks: the pages whose content comes from the code or from committed outputs, so
that the site cannot go stale.

* ``scenes.md``: the table of scene keys between the keys-table markers, from the scene
  schema (``sim.scene.keys_table``, what ``planetsim keys`` prints);
* ``<!-- include: PATH -->``: the file at PATH (from the repository's root), its headings one
  level down, for the committed report and ``benchmarks/RESULTS.md``;
* the pictures those files show: ``report/plots/*.png`` as ``plots/``, and
  ``benchmarks/results/*.png`` as ``results/``, beside the pages that include them.
"""

from __future__ import annotations

import re
from pathlib import Path

from mkdocs.structure.files import File

ROOT = Path(__file__).resolve().parent.parent
INCLUDE = re.compile(r"^<!-- include: (\S+) -->$", re.MULTILINE)
PICTURES = {"report/plots": "plots", "benchmarks/results": "results"}
UNIT = re.compile(r"\[([^\]]*)\](?![(\[])")  # [length], [1]: a unit, not a link
KEYS = re.compile(r"(<!-- keys-table:start -->\n).*?(<!-- keys-table:end -->)", re.DOTALL)


def demoted(text: str) -> str:
    """Markdown with every heading one level deeper (fenced code left alone)."""
    lines, fenced = [], False
    for line in text.splitlines():
        if line.startswith("```"):
            fenced = not fenced
        lines.append("#" + line if not fenced and re.match(r"#{1,5} ", line) else line)
    return "\n".join(lines)


def units_escaped(markdown: str) -> str:
    """[length], [1] outside code spans written as text, so that no link is made of them."""
    parts = re.split(r"(`[^`\n]*`)", markdown)
    return "".join(part if part.startswith("`") else UNIT.sub(r"\\[\1\\]", part) for part in parts)


def on_files(files, config):
    for folder, served in PICTURES.items():
        for picture in sorted((ROOT / folder).glob("*.png")):
            files.append(File.generated(config, f"{served}/{picture.name}", abs_src_path=str(picture)))
    return files


def on_page_markdown(markdown, page, config, files):
    if page.file.src_uri == "scenes.md":
        from sim.scene import keys_table

        markdown = KEYS.sub(lambda m: m.group(1) + keys_table() + "\n" + m.group(2), markdown)
        markdown = units_escaped(markdown)
    return INCLUDE.sub(lambda m: demoted((ROOT / m.group(1)).read_text()), markdown)
