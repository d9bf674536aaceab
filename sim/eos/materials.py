"""The materials planetsim knows, numbered as SWIFT and WoMa number them: id = type * 100 + unit.

Each id has WoMa's name (``Til_iron``, ``ANEOS_forsterite``, ...), which scenes may use
instead of the number, the family of its equation of state (one module of ``sim/eos/``
each) and, for tabulated materials, the data file of the ``woma`` package that holds its
table (``pip install -e ".[planets]"``).

Two ids are planetsim's own, outside SWIFT's types: 800 is the barotropic polytrope
P = K rho^(1 + 1/n) of the toy star and the gaseous-planet scenes.  SWIFT's id 0 is the
ideal gas of its compile-time adiabatic index; here its gamma is the scene's ``eos.gamma``
(WoMa calls id 0 ``idg_HHe`` with gamma = 1.4: set ``eos.gamma = 1.4`` to match it).
"""

from __future__ import annotations

from dataclasses import dataclass

TYPE_FACTOR = 100


@dataclass(frozen=True)
class Material:
    id: int
    name: str  # WoMa's spelling
    family: str  # ideal_gas | polytrope | tillotson | hm80 | sesame | aneos
    description: str
    table_file: str | None = None  # file name in woma's data folder

    @property
    def needs_table(self) -> bool:
        return self.table_file is not None


MATERIALS: dict[int, Material] = {
    m.id: m
    for m in (
        Material(0, "idg_def", "ideal_gas", "ideal gas, gamma = eos.gamma (SWIFT's default ideal gas)"),
        Material(1, "idg_N2", "ideal_gas", "ideal gas, gamma = 1.4 (WoMa's N2)"),
        Material(2, "idg_CO2", "ideal_gas", "ideal gas, gamma = 1.29 (WoMa's CO2)"),
        Material(100, "Til_iron", "tillotson", "Tillotson iron (Melosh 1989)"),
        Material(101, "Til_granite", "tillotson", "Tillotson granite (Melosh 1989)"),
        Material(102, "Til_water", "tillotson", "Tillotson water"),
        Material(103, "Til_basalt", "tillotson", "Tillotson basalt (Benz & Asphaug 1999)"),
        Material(104, "Til_ice", "tillotson", "Tillotson water ice (SWIFT)"),
        Material(200, "HM80_HHe", "hm80", "Hubbard & MacFarlane (1980) H-He atmosphere", "HM80_HHe.txt"),
        Material(201, "HM80_ice", "hm80", "Hubbard & MacFarlane (1980) H2O-CH4-NH3 ice", "HM80_ice.txt"),
        Material(202, "HM80_rock", "hm80", "Hubbard & MacFarlane (1980) SiO2-MgO-FeS-FeO rock", "HM80_rock.txt"),
        Material(300, "SESAME_iron", "sesame", "SESAME iron 2140", "SESAME_iron_2140.txt"),
        Material(301, "SESAME_basalt", "sesame", "SESAME basalt 7530", "SESAME_basalt_7530.txt"),
        Material(302, "SESAME_water", "sesame", "SESAME water 7154", "SESAME_water_7154.txt"),
        Material(303, "SS08_water", "sesame", "water, Senft & Stewart (2008)", "SS08_water.txt"),
        Material(304, "AQUA", "sesame", "water, AQUA (Haldemann et al. 2020)", "AQUA_H20.txt"),
        Material(305, "CMS19_H", "sesame", "hydrogen, Chabrier et al. (2019)", "CMS19_H.txt"),
        Material(306, "CMS19_He", "sesame", "helium, Chabrier et al. (2019)", "CMS19_He.txt"),
        Material(307, "CD21_HHe", "sesame", "H-He mixture, Chabrier & Debras (2021)", "CD21_HHe.txt"),
        Material(
            400, "ANEOS_forsterite", "aneos", "ANEOS forsterite (Stewart et al. 2019)", "ANEOS_forsterite_S19.txt"
        ),
        Material(401, "ANEOS_iron", "aneos", "ANEOS iron (Stewart 2020)", "ANEOS_iron_S20.txt"),
        Material(402, "ANEOS_Fe85Si15", "aneos", "ANEOS Fe85Si15 (Stewart 2020)", "ANEOS_Fe85Si15_S20.txt"),
        Material(800, "polytrope", "polytrope", "planetsim's barotropic polytrope P = K rho^(1+1/n)"),
    )
}
BY_NAME: dict[str, Material] = {m.name: m for m in MATERIALS.values()}
CORE_MATERIALS = ("Til_iron", "SESAME_iron", "ANEOS_iron", "ANEOS_Fe85Si15")
"""Iron and iron alloys, what planetary cores are made of; the rest of a body is its mantle."""
IDEAL_GAS_ID = 0
POLYTROPE_ID = 800


def material(key: int | str) -> Material:
    """The material of an id or a WoMa name; ValueError naming the known ones otherwise."""
    if isinstance(key, bool):
        raise ValueError(f"unknown material {key!r}")
    if isinstance(key, int) and key in MATERIALS:
        return MATERIALS[key]
    if isinstance(key, str) and key in BY_NAME:
        return BY_NAME[key]
    known = ", ".join(f"{m.id} {m.name}" for m in MATERIALS.values())
    raise ValueError(f"unknown material {key!r}; known: {known}")


def material_name(material_id: int) -> str:
    """WoMa's name of an id, or 'material <id>' for one planetsim does not know."""
    found = MATERIALS.get(int(material_id))
    return found.name if found else f"material {int(material_id)}"
