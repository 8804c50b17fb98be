"""The ORG's iteration pieces: rules, attention, action, decision, long-term goals."""

import math

import numpy as np
import pytest

from org_agent.action import dist_effect_to_velocity
from org_agent.decision import constraint_rule, self_reflect
from org_agent.factory import make_org
from org_agent.memory import Core
from org_agent.properties import EXTERNAL, INTERNAL, LONGTERM, REACTIVE, P, PropertySpace
from org_agent.rules import RuleError, parse_rule, rule_text
from org_agent.sensing import attention_focus
from schemas.scenario import Scenario
from world.world import World


@pytest.fixture
def space():
    sc = Scenario.model_validate({"sensing": {"t_physical_m": 3000.0, "t_virtual_m": 16000.0}})
    return PropertySpace.from_scenario(sc, -40.0, 40.0)


def test_instinct3_in_the_rule_language(space):
    mo = parse_rule("IF prob IS large_pos AND dtheta IS zero AND dist IS 3000 THEN ddist IS large_neg "
                    "INTENT dprob IS large_neg", space)
    c, e = mo.condition, mo.effect
    assert c.type == EXTERNAL | REACTIVE
    assert sorted(c.props()) == sorted([P.PROB, P.DTHETA, P.DIST])
    assert c.get(P.PROB) == 1.0 and c.get(P.DTHETA) == pytest.approx(1.8) and c.get(P.DIST) == 3000.0
    assert e.get(P.DDIST) == -1.0 and e.get(P.DPROB) == -1.0
    alias = parse_rule("instinct3", space)
    np.testing.assert_array_equal(alias.condition.values, c.values)
    back = parse_rule(rule_text(mo), space)
    np.testing.assert_array_equal(back.condition.values, c.values)
    np.testing.assert_array_equal(back.effect.values, e.values)


def test_rule_language_types_and_errors(space):
    mo = parse_rule("internal longterm: IF num_objects IS 5 THEN dnum_objects IS small_pos", space)
    assert mo.condition.type == INTERNAL | LONGTERM
    with pytest.raises(RuleError, match="unknown property 'speed'"):
        parse_rule("IF speed IS large_pos THEN ddist IS large_neg", space)
    with pytest.raises(RuleError, match="'huge' is not a set"):
        parse_rule("IF prob IS huge THEN ddist IS large_neg", space)
    with pytest.raises(RuleError, match="motor function"):
        parse_rule("IF prob IS large_pos THEN dprob IS large_neg INTENT ddist IS large_neg", space)
    with pytest.raises(RuleError, match="normalised"):
        parse_rule("IF prob IS large_pos THEN ddist IS -3", space)
    with pytest.raises(RuleError, match="THEN"):
        parse_rule("IF prob IS large_pos", space)


def test_scenario_rule_error_names_the_rule():
    sc = Scenario.model_validate({"org": {"instincts": ["IF prb IS large_pos THEN ddist IS large_neg"]}})
    with pytest.raises(RuleError, match="prb"):
        make_org(sc, World(sc), "v0")


def test_dist_effect_translates_to_velocity(space):
    s = space.range_hi(P.DDIST)  # the step, 4.44 m/s * 90 s
    assert s == pytest.approx(399.6)
    v = dist_effect_to_velocity(space, [0.0, 0.0], np.array([[3000.0, 4000.0, -30.0], [0.0, -100.0, 0.0]]),
                                np.array([-1.0, 0.5]))
    assert v[0] == pytest.approx([0.6 * 399.6, 0.8 * 399.6])  # LARGE_NEG: a full step toward it
    assert v[1] == pytest.approx([0.0, 0.5 * 399.6])  # positive DIST': away, half a step


def test_attention_focus_top_n_deterministic():
    ind = np.array([0.1, 0.9, 0.5, 0.9, 0.0, 0.3])
    assert list(attention_focus(ind, 3)) == [1, 3, 2]
    assert list(attention_focus(ind, 10)) == [1, 3, 2, 5, 0]  # never a stimulus with m = 0
    for finite in (False, True):  # the decision's path (no NaN) chooses the same
        assert list(attention_focus(ind, 3, finite=finite)) == [1, 3, 2]
        assert list(attention_focus(ind, 0, finite=finite)) == []  # no attention: no winner
        assert list(attention_focus(ind, 6, finite=finite)) == [1, 3, 2, 5, 0]  # as many as stimuli
        assert list(attention_focus(ind, 5, finite=finite)) == [1, 3, 2, 5, 0]  # the five positive ones
        assert list(attention_focus(ind, 1, finite=finite)) == [1]  # the best alone (ties: lower index)
        assert attention_focus(ind, 0, finite=finite).dtype.kind == "i"  # indices, even when none
    # NaN (an indicator the caller did not clean) never wins, and the default path knows it
    nan = np.array([np.nan, 0.9, 0.5, np.nan, 0.3, 0.8])
    assert list(attention_focus(nan, 3)) == [1, 5, 2]
    assert list(attention_focus(nan, 5)) == [1, 5, 2, 4]


def test_constraint_learning_and_self_reflection(space):
    v_prev = np.array([0.0, 400.0])
    intended = np.array([400.0, 0.0])
    filtered = 0.4 * intended + 0.6 * v_prev
    mo = constraint_rule(intended, v_prev, filtered)
    assert mo.condition.type == INTERNAL | REACTIVE
    assert mo.condition.get(P.DPOS) == pytest.approx([400.0, -400.0, 0.0])
    assert mo.effect.get(P.DPOS) == pytest.approx([160.0, -160.0, 0.0])
    assert constraint_rule(v_prev, v_prev, v_prev) is None
    core = Core(space)
    core.learn(mo, 1)
    req, pred = self_reflect(core, intended, v_prev)
    # one rule, exact match: predicted change = (160, -160); (intended + predicted) / 2 + current
    assert pred == pytest.approx([160.0, -160.0])
    assert req == pytest.approx(v_prev + (np.array([400.0, -400.0]) + np.array([160.0, -160.0])) / 2)


def test_org_moves_toward_high_probability_ahead():
    sc = Scenario.model_validate({"sensing": {"t_physical_m": 3000.0, "t_virtual_m": 16000.0},
                                  "org": {"instincts": ["instinct3"], "dynamic_lt_goals": False},
                                  "speculation": {"enabled": False},
                                  "vessels": [{"id": "v0", "start_m": [8000.0, 4000.0, 0.0], "heading_deg": 90.0}]})
    w = World(sc)
    w.p_global[w.positions[:, 0] > 8000] = 0.05  # heading north; the east is already searched
    org = make_org(sc, w, "v0")
    d = org.decide(w.sense("v0"))
    assert d.winners.size == sc.org.num_objects
    assert np.all(w.positions[d.winners, 0] < 8000)  # attention only on unsearched cells
    assert d.move.velocity[0] < 0 < d.move.velocity[1]  # ahead and to the west, toward them


def test_long_term_goals_drive_when_nothing_reacts():
    sc = Scenario.model_validate({"sensing": {"t_physical_m": 3000.0, "t_virtual_m": 16000.0},
                                  "org": {"instincts": [], "static_goals": [[2000.0, 14000.0, 0.0]]},
                                  "speculation": {"enabled": False},
                                  "vessels": [{"id": "v0", "start_m": [8000.0, 8000.0, 0.0], "heading_deg": 0.0}]})
    w = World(sc)
    org = make_org(sc, w, "v0")
    d = org.decide(w.sense("v0"))
    assert d.n_reacting == 0 and d.lt_goals == 1
    v = np.asarray(d.intended)
    expect = np.array([2000.0 - 8000.0, 14000.0 - 8000.0])
    assert v / np.linalg.norm(v) == pytest.approx(expect / np.linalg.norm(expect))


def test_a_waypoint_pattern_is_followed_in_order_then_the_org_reacts_again():
    """Static goals as a human-defined pattern: each waypoint passed within 1 km, in the
    order given, then the ORG returns to reacting to the stimuli."""
    from org_agent.longterm import current_waypoint

    wps = [[3000.0, 3000.0, 0.0], [13000.0, 3000.0, 0.0], [13000.0, 13000.0, 0.0], [1000.0, 15000.0, 0.0]]
    sc = Scenario.model_validate({"sensing": {"t_physical_m": 6000.0}, "org": {"static_goals": wps},
                                  "speculation": {"enabled": False},
                                  "vessels": [{"id": "v0", "start_m": [8000.0, 800.0, 0.0], "heading_deg": 90.0}]})
    w = World(sc)
    org = make_org(sc, w, "v0")
    first, pos, done_at = {}, [], None
    for it in range(140):
        d = org.decide(w.sense("v0"))
        st = w.step({"v0": d.move})["v0"]
        org.observe(st)
        pos.append(st.position[:2])
        for k, (x, y, _) in enumerate(wps):
            if k not in first and math.hypot(st.position[0] - x, st.position[1] - y) <= 1000.0:
                first[k] = it
        if done_at is None and current_waypoint(org.core) is None:
            done_at = it
    assert sorted(first) == [0, 1, 2, 3]
    assert [first[k] for k in range(4)] == sorted(first.values())  # in order
    assert done_at is not None and done_at <= first[3] + 1  # the pattern ends at its last waypoint
    # then it reacts again: the moves follow the stimuli, and P_ND keeps falling
    p_done = w.mean_p()
    lt = org.core.rows["lt"]
    statics = {cid for cid, mo in zip(lt.ids, lt.items) if mo.origin == "static_goal"}
    for _ in range(20):
        d = org.decide(w.sense("v0"))
        org.observe(w.step({"v0": d.move})["v0"])
        assert d.n_reacting > 0 and not statics & {g for g, _ in d.lt_trace}
    assert w.mean_p() < p_done


def test_static_goals_never_merge_with_what_learn_brings():
    sc = Scenario.model_validate({"org": {"static_goals": [[3000.0, 3000.0, 0.0], [3400.0, 3000.0, 0.0]]}})
    w = World(sc)
    org = make_org(sc, w, "v0")
    lt = org.core.rows["lt"]
    statics = [mo for mo in lt.items if mo.origin == "static_goal"]
    assert len(statics) == 2  # 400 m apart, yet two goals
    from org_agent.longterm import goal_from_stimulus
    from org_agent.sensing import stimulus_batch

    stim = w.sense("v0")
    k = int(np.argmin(np.hypot(stim.pos[:, 0] - 3000.0, stim.pos[:, 1] - 3000.0)))
    ev = org.core.learn(goal_from_stimulus(stimulus_batch(stim), k, int(stim.idx[k])), 1)
    assert ev["event"] != "merged" or lt.items[ev["slot"]].origin != "static_goal"
    assert [mo.condition.get(P.POS).tolist() for mo in statics] == [[3000.0, 3000.0, 0.0], [3400.0, 3000.0, 0.0]]
