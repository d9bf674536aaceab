"""planetsim: SPH and Barnes-Hut gravity for planetary impacts.

import sim
scene = sim.load_scene("scenes/impact.toml", {"initial_conditions.particles": 5000})
simulation = sim.Simulation(scene)
simulation.step()
simulation.particles("position", "density")   # numpy arrays in id order
simulation.diagnostics()                      # energies, momentum, angular momentum

This file is the package's composition root, run before any ``sim.x`` module: imports in
sim/ go one way (sim/vocabulary.py -> sim/problems, sim/eos -> sim/scene.py ->
sim/simulation.py -> the runner and the command line; docs/layout.md), and what a lower
layer needs from a higher one is plugged in here.
"""

from . import problems  # importing it enters every initial_conditions.type in the registry (sim/vocabulary.py)
from .runner import run
from .scene import Scene, load_scene
from .settle import settle_body
from .simulation import Simulation, SimulationError
from .vocabulary import SceneError

problems.planets.use_settling(settle_body)  # settling a body runs a Simulation, which builds through the problems

__all__ = ["Scene", "SceneError", "Simulation", "SimulationError", "load_scene", "run"]
