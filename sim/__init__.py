"""planetsim: SPH and Barnes-Hut gravity for planetary impacts.

import sim
scene = sim.load_scene("scenes/impact.toml", {"initial_conditions.particles": 5000})
simulation = sim.Simulation(scene)
simulation.step()
simulation.particles("position", "density")   # numpy arrays in id order
simulation.diagnostics()                      # energies, momentum, angular momentum
"""

from .runner import run
from .scene import Scene, SceneError, load_scene
from .simulation import Simulation, SimulationError

__all__ = ["Scene", "SceneError", "Simulation", "SimulationError", "load_scene", "run"]
