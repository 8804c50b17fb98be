"""Reading an ORG's dynamic long-term goals in tests (the goals VI.C.1 LEARNs from
stimuli): shared by tests/test_goals_skip_returns.py and tests/test_goal_by_prob.py."""

from org_agent.factory import make_org
from org_agent.longterm import GOAL_TYPE
from world.world import World


def goal_cells(org) -> list:
    """The cells of the dynamic goals in ``org``'s long-term row."""
    return [mo.cell for mo in org.core.rows["lt"].items
            if mo.effect is None and mo.condition.type == GOAL_TYPE and mo.origin == "goal"]


def first_goal(sc):
    """(world, stimuli, decision, goal cell) of vessel v0's first decision in ``sc``."""
    w = World(sc)
    org = make_org(sc, w, "v0")
    stim = w.sense("v0")
    d = org.decide(stim)
    cells = goal_cells(org)
    assert len(cells) == 1, "one dynamic goal after the first decision"
    return w, stim, d, cells[0]
