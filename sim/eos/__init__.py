"""Equations of state, one module per family (SWIFT's planetary set plus the ideal gas and
the polytrope), and the materials of a run packed for the backends' equation-of-state
stage, which evaluates them on the device (kernels/equation_of_state.py).

Every particle carries a material id (SWIFT/WoMa numbering, sim/eos/materials.py); the
scene's ``eos`` section is the gas of initial conditions that name no material (the
polytropes, the verification problems).  A family's class has ``material_id``,
``pack(units)`` (its row of the material table, code units) and host evaluations for
initial conditions (SI for the planetary families).
"""

from __future__ import annotations

import numpy as np

from kernels import equation_of_state as layout

from ..units import Units
from ..vocabulary import SceneError
from .hm80 import HM80
from .ideal_gas import IdealGas
from .materials import MATERIALS, material
from .polytrope import Polytrope
from .sesame import Sesame
from .tillotson import Tillotson

# gamma of WoMa's fixed-index ideal gases (idg.py); id 0 takes the scene's eos.gamma
IDEAL_GAS_GAMMA = {1: 1.4, 2: 1.29}


def create(eos) -> IdealGas | Polytrope:
    """The gas of a scene's ``eos`` section."""
    if eos.type == "ideal_gas":
        return IdealGas(gamma=eos.gamma)
    if eos.type == "polytrope":
        return Polytrope(constant=eos.polytrope_constant, index=eos.polytropic_index)
    raise ValueError(f"unknown equation of state {eos.type!r}; available: ideal_gas, polytrope")


def for_material(material_id: int, gas: IdealGas | Polytrope | None = None):
    """The equation of state of one material id; gas: the scene's (for ids 0 and 800; None:
    no scene gas, as for a planetary material alone)."""
    family = material(int(material_id)).family
    if gas is not None and material_id == gas.material_id:
        return gas
    if family == "ideal_gas":
        if material_id == 0:
            raise SceneError('material idg_def (0) takes the scene\'s eos.gamma: set eos.type = "ideal_gas"')
        return IdealGas(gamma=IDEAL_GAS_GAMMA[material_id], material_id=material_id)
    if family == "tillotson":
        return Tillotson(material_id)
    if family == "hm80":
        return HM80(material_id)
    if family in ("sesame", "aneos"):
        return Sesame(material_id)
    raise SceneError(f'material {MATERIALS[material_id].name} ({material_id}): set eos.type = "{family}" to use it')


def material_table(material_ids, gas: IdealGas | Polytrope, units: Units) -> layout.MaterialTable:
    """The packed table of every material in material_ids, in code units."""
    ids = np.unique(np.asarray(material_ids))
    rows = [for_material(int(i), gas).pack(units) for i in ids]
    kinds = np.array([r[0] for r in rows], dtype=np.int64)
    if layout.POLYTROPE in kinds and len(ids) > 1:
        raise SceneError("the barotropic polytrope (material 800) cannot share a run with other materials")
    offsets = np.cumsum([0] + [len(r[3]) for r in rows])
    table_layout = np.stack([r[2] for r in rows]).astype(np.int64)
    for k, r in enumerate(rows):  # offsets into the concatenated values
        if r[0] == layout.HM80:
            table_layout[k, layout.HM80_LOG_P] += offsets[k]
        elif r[0] == layout.SESAME:
            for slot in (layout.SESAME_LOG_RHO, layout.SESAME_LOG_U, layout.SESAME_LOG_P, layout.SESAME_LOG_C):
                table_layout[k, slot] += offsets[k]
    values = np.concatenate([r[3] for r in rows]) if rows else np.zeros(0)
    return layout.MaterialTable(ids.astype(np.int64), kinds, np.stack([r[1] for r in rows]), table_layout, values)
