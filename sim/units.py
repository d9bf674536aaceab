"""Code units: the scene states its length and mass units in SI, and its time unit or
that the time unit makes G = 1.  Everything inside the simulator is in code units."""

from __future__ import annotations

import math
from dataclasses import dataclass

from .vocabulary import AUTO

G_SI = 6.67430e-11  # m^3 kg^-1 s^-2 (CODATA 2018)


@dataclass(frozen=True)
class Units:
    length_m: float
    mass_kg: float
    time_s: float

    @classmethod
    def from_scene(cls, units) -> Units:
        time_s = units.time_s
        if time_s == "auto":
            time_s = math.sqrt(units.length_m**3 / (G_SI * units.mass_kg))
        return cls(units.length_m, units.mass_kg, time_s)

    @property
    def density_si(self) -> float:
        """One code density in kg/m^3."""
        return self.mass_kg / self.length_m**3

    @property
    def pressure_si(self) -> float:
        """One code pressure in Pa."""
        return self.mass_kg / (self.length_m * self.time_s**2)

    @property
    def speed_si(self) -> float:
        """One code speed in m/s."""
        return self.length_m / self.time_s

    @property
    def specific_energy_si(self) -> float:
        """One code specific energy in J/kg."""
        return self.speed_si**2

    @property
    def gravitational_constant(self) -> float:
        """G in code units."""
        return G_SI * self.mass_kg * self.time_s**2 / self.length_m**3

    def cgs(self) -> dict[str, float]:
        """The unit attributes of a SWIFT snapshot's Units group."""
        return {
            "Unit length in cgs (U_L)": self.length_m * 100.0,
            "Unit mass in cgs (U_M)": self.mass_kg * 1000.0,
            "Unit time in cgs (U_t)": self.time_s,
            "Unit current in cgs (U_I)": 1.0,
            "Unit temperature in cgs (U_T)": 1.0,
        }


def gravitational_constant(scene) -> float:
    """G in the scene's code units: gravity.constant, or from the units section when auto."""
    if scene.gravity.constant == AUTO:
        return Units.from_scene(scene.units).gravitational_constant
    return scene.gravity.constant
