"""The optional separation instinct: a vessel sensed close by pushes the ORG away; off
by default, so it changes nothing unless the scenario asks for it."""

import numpy as np

from org_agent.action import separation_velocity
from org_agent.factory import make_org
from world.fleet import with_vessels
from world.scenarios import load_scenario
from world.world import World


def test_separation_velocity_points_away_and_fades_with_distance():
    sc = load_scenario("paper-fig15")
    w = World(sc)
    org = make_org(sc, w, "v0")
    step = sc.physics.step_m
    v = separation_velocity(org.space, (5000.0, 5000.0), [[6000.0, 5000.0, 0.0]], 4000.0)
    assert np.allclose(v, [-0.75 * step, 0.0])
    assert separation_velocity(org.space, (5000.0, 5000.0), [[9500.0, 5000.0, 0.0]], 4000.0) is None
    assert separation_velocity(org.space, (5000.0, 5000.0), np.zeros((0, 3)), 4000.0) is None


def test_the_instinct_turns_a_vessel_away_from_a_close_neighbour():
    sc = with_vessels(load_scenario("paper-fig15"), 2)
    sc.vessels[0].start_m, sc.vessels[1].start_m = (8000.0, 8000.0, 0.0), (8500.0, 8000.0, 0.0)
    moves = {}
    for on in (False, True):
        s = sc.model_copy(deep=True)
        s.org.separation = on
        w = World(s)
        moves[on] = make_org(s, w, "v0").decide(w.sense("v0")).move.velocity
    assert moves[True][0] < moves[False][0]  # pushed west, away from v1 to its east
