"""The world library: grid, sonar model, Bayesian update, vessel physics, scenarios.

Plain numpy; no messaging. The same library predicts the environment inside speculation.
"""

from world.bayes import bayes_no_detection
from world.detection import PdModel, directional_gain
from world.grid import Grid
from world.physics import InvalidMove, Move, VesselState, filter_move
from world.scenarios import ScenarioError, list_scenarios, load_scenario
from world.sonar import SETable, build_sonar
from world.world import SHARING_MODES, Stimuli, World, WorldSnapshot

__all__ = [
    "bayes_no_detection", "PdModel", "directional_gain", "Grid", "InvalidMove", "Move",
    "VesselState", "filter_move", "ScenarioError", "list_scenarios", "load_scenario",
    "SETable", "build_sonar", "SHARING_MODES", "Stimuli", "World", "WorldSnapshot",
]
