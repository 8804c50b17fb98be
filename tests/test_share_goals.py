"""Dynamic long-term goals shared with the fleet (``org.share_goals`` with ``map+rules``):
a vessel's new goal (VI.C.1: the best-ranked stimulus beyond T_physical) is offered with
its fresh rules; the others LEARN it into their long-term rows, where it draws them
through the long-term rules like a goal of their own. Memberships by hand from Eq. 2."""

import math

import numpy as np
import pytest

from org_agent.factory import make_org
from org_agent.longterm import GOAL_TYPE
from org_agent.properties import P
from schemas.scenario import Scenario
from world.world import World


def _scenario(**org):
    return Scenario.model_validate({
        "grid": {"size_m": [32000.0, 16000.0, 195.0]},
        "sensing": {"t_physical_m": 3000.0, "t_virtual_m": 16000.0},
        "org": {"share_goals": True, **org}, "speculation": {"enabled": False},
        "vessels": [{"id": "v0", "start_m": [4000.0, 8000.0, 0.0], "heading_deg": 0.0},
                    {"id": "v1", "start_m": [28000.0, 8000.0, 0.0], "heading_deg": 180.0}]})


def _goals(org):
    row = org.core.rows["lt"]
    return [mo for mo in row.items if mo.effect is None and mo.condition.type == GOAL_TYPE]


def test_a_new_goal_is_offered_once_with_its_cell_and_learned_by_the_other_vessel():
    sc = _scenario()
    w = World(sc, sharing="map+rules")
    a, b = make_org(sc, w, "v0"), make_org(sc, w, "v1")
    d = a.decide(w.sense("v0"))
    offered = a.fresh_rules()
    assert len(offered) == 1 and offered[0]["effect"] is None  # a goal, not a rule
    mine = _goals(a)
    assert len(mine) == 1 and offered[0]["cell"] == mine[0].cell >= 0
    # the goal is the best-ranked stimulus beyond T_physical: its position and distance
    pos = np.asarray(offered[0]["condition"]["values"])[a.space.cols(P.POS)]
    assert np.hypot(pos[0] - 4000.0, pos[1] - 8000.0) > sc.sensing.t_physical_m
    assert a.fresh_rules() == []  # offered once
    before = len(_goals(b))
    b.learn_shared(offered, "v0", 0)
    got = _goals(b)
    assert len(got) == before + 1 and got[-1].origin == "shared" and got[-1].cell == mine[0].cell
    assert got[-1].condition.get(P.POS) == pytest.approx(pos)
    assert d.lt_goals >= 0


def test_a_goal_found_and_not_collected_in_its_iteration_is_not_offered_later():
    """Goals are offered in the iteration they are found: after two decisions without a
    collection, what is offered is what the second one created (from the core's events),
    not the first one's goal as well."""
    sc = _scenario()
    w = World(sc, sharing="map+rules")
    a = make_org(sc, w, "v0")
    a.decide(w.sense("v0"))
    first = [e for e in a.core.history if e["row"] == "lt" and e["origin"] == "goal"
             and e["event"] in ("created", "replaced")]
    assert len(first) == 1
    w.step({"v0": a.decide(w.sense("v0")).move})
    n0 = len(a.core.history)
    a.decide(w.sense("v0"))
    second = [e for e in a.core.history[n0:] if e["row"] == "lt" and e["origin"] == "goal"
              and e["event"] in ("created", "replaced")]
    assert len(a.fresh_rules()) == len(second)


def test_without_share_goals_no_goal_is_offered():
    sc = _scenario(share_goals=False)
    w = World(sc, sharing="map+rules")
    a = make_org(sc, w, "v0")
    a.decide(w.sense("v0"))
    assert _goals(a) and a.fresh_rules() == []


def test_a_shared_goal_draws_the_receiver_through_the_designers_rule():
    """A goal shared 3.5 km east of the receiver (0.5 km beyond its T_physical 3 km): by
    hand exp(-20 ((3.5 - 3) / 13)^2) (r = max(Tv - Tp, Tp) = 13 km) times the PROB term, over the
    0.1 at which goals attract; the receiver's long-term pull points east."""
    from org_agent.longterm import longterm_reaction, static_goal
    from org_agent.memory import _mo_to_state

    sc = _scenario(relative_prob=False, dynamic_lt_goals=False)
    w = World(sc, sharing="map+rules")
    b = make_org(sc, w, "v1")
    g = static_goal((28000.0 + 4000.0 - 500.0, 8000.0, -30.0), 0.9)
    g.origin = "goal"
    b.learn_shared([_mo_to_state(g)], "v0", 0)
    v, n, trace = longterm_reaction(b.core, b.space, (28000.0, 8000.0), b.internal_map, 0.1)
    m = math.exp(-20.0 * (500.0 / 13000.0) ** 2) * math.exp(-5.0 * 0.1 ** 2)
    assert n == 1 and [x for _, x in trace] == pytest.approx([m])
    assert v[0] > 0 and v[1] == pytest.approx(0.0, abs=1e-9)


def test_a_goal_that_replaces_another_in_a_full_row_is_offered_too():
    """With the long-term row full a new goal replaces the least relevant one (LEARN,
    SPEC section 7): that is a new goal as much as a created one, and it is offered in
    its iteration with its cell."""
    sc = _scenario(max_lt_clusters=2)
    w = World(sc, sharing="map+rules")
    a = make_org(sc, w, "v0")
    for _ in range(60):
        n0 = len(a.core.history)
        d = a.decide(w.sense("v0"))
        new = [e for e in a.core.history[n0:] if e["row"] == "lt" and e["origin"] == "goal"
               and e["event"] in ("created", "replaced")]
        offered = a.fresh_rules()
        assert len(offered) == len(new)
        if new and new[-1]["event"] == "replaced":
            row = a.core.rows["lt"]
            assert offered[-1]["cell"] == row.items[new[-1]["slot"]].cell >= 0
            break
        w.step({"v0": d.move})
    else:
        pytest.fail("no goal replaced another in 60 iterations")
