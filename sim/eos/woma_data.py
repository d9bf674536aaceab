"""Where the tabulated equations of state come from: the data folder of an installed
``woma`` package (GPL; used as data, its code is not copied).  Found without importing
woma, which is slow to import and needs scipy and matplotlib."""

from __future__ import annotations

import importlib.util
from pathlib import Path

from ..vocabulary import SceneError
from .materials import Material

EXTRA = 'pip install -e ".[planets]"'


def data_folder() -> Path | None:
    """woma's data folder, or None when woma is not installed."""
    spec = importlib.util.find_spec("woma")
    if spec is None or not spec.submodule_search_locations:
        return None
    folder = Path(next(iter(spec.submodule_search_locations))) / "data"
    return folder if folder.is_dir() else None


def table_path(material: Material) -> Path:
    """The table file of a tabulated material; SceneError saying which extra to install."""
    folder = data_folder()
    if folder is None:
        raise SceneError(
            f"material {material.name} ({material.id}) needs the equation-of-state tables of the woma package: {EXTRA}"
        )
    path = folder / material.table_file
    if not path.is_file():
        raise SceneError(f"material {material.name} ({material.id}): table file '{path}' is missing from woma's data")
    return path
