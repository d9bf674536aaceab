"""A planetsim snapshot or a SWIFT/WoMa initial-conditions file (``type = "snapshot"``)."""

from __future__ import annotations

from ..initial_conditions import InitialConditions
from ..vocabulary import REQUIRED, Key
from .problem import Problem

SCHEMA = {
    "file": Key("str", REQUIRED, "HDF5 snapshot to start from (planetsim/SWIFT dataset names)"),
}


def build(scene, ic, eos, G, rng) -> InitialConditions:
    """A planetsim snapshot or a SWIFT/WoMa initial-conditions file, converted from its
    Units group to the scene's code units (sim.snapshot.read_snapshot)."""
    from ..snapshot import read_snapshot
    from ..units import Units

    data = read_snapshot(ic.file, Units.from_scene(scene.units))
    return InitialConditions(
        data["position"],
        data["velocity"],
        data["mass"],
        data["internal_energy"],
        data["smoothing_length"],
        data.get("material_id"),
        info=[f"snapshot: {ic.file}, t = {data['time']:g} [time]; {data['frame']}"],
        periodic_box=data["periodic_box"],
        body_id=data["body_id"],
    )


PROBLEM = Problem("snapshot", SCHEMA, build)
