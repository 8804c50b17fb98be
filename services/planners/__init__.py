"""Baseline planners beside the ORG (SPEC section 11): they steer the same vessels through
the same :class:`world.World` and the same environment filter.

- ``lawnmower``: a parallel sweep, track spacing from the sonar's sweep width;
- ``greedy``: each iteration, the one of 16 headings with the largest predicted P_ND
  reduction one step ahead.
"""

from services.planners.base import Planner, make_planner, PLANNERS
from services.planners.greedy import GreedyPlanner
from services.planners.lawnmower import LawnmowerPlanner

__all__ = ["Planner", "make_planner", "PLANNERS", "GreedyPlanner", "LawnmowerPlanner"]
