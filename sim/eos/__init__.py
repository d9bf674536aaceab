"""Equations of state, one module each.  An equation of state is evaluated on the host
(numpy) between the density and force stages, so a new one is one module here and works
with every backend.

Interface: ``evolves_internal_energy`` (bool), ``pressure_sound_speed(rho, u) -> (P, c)``
and, for barotropic ones (u a function of rho), ``internal_energy(rho) -> u``.
"""

from __future__ import annotations

from .ideal_gas import IdealGas
from .polytrope import Polytrope


def create(eos) -> IdealGas | Polytrope:
    """The equation of state of a scene's ``eos`` section."""
    if eos.type == "ideal_gas":
        return IdealGas(gamma=eos.gamma)
    if eos.type == "polytrope":
        return Polytrope(constant=eos.polytrope_constant, index=eos.polytropic_index)
    raise ValueError(f"unknown equation of state {eos.type!r}; available: ideal_gas, polytrope")
