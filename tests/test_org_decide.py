"""Org.decide's own arithmetic, where a mutation run over org_agent/org.py (stop 20) found
it untested: the reactive and long-term reactions averaged (SPEC section 5, step 2;
the seed's Effect = (LtEffect + RtStim) / 2), PROB relative to the most probable known
cell (docs/notes-search.md section 3), and the ORG's PROB and PROB' (step 1)."""

import math

import numpy as np
import pytest

from org_agent.factory import make_org
from org_agent.longterm import static_goal
from schemas.scenario import SEED_LONGTERM_RULE, Scenario
from world.physics import Move
from world.world import World

STEP = 4.44 * 90.0  # the default speed x step time: a full step (DIST' = large_neg = -1)


def _scenario(prior: float = 0.5, **org):
    org = {"dynamic_lt_goals": False, "boundary_images": False, "learn_constraints": False,
           "self_reflect": False, **org}
    return Scenario.model_validate({
        "grid": {"size_m": [40000.0, 16000.0, 195.0], "prior": prior},
        "sensing": {"t_physical_m": 3000.0, "t_virtual_m": 16000.0}, "org": org,
        "speculation": {"enabled": False},
        "vessels": [{"id": "v0", "start_m": [8000.0, 8000.0, 0.0], "heading_deg": 90.0}]})


def test_the_reactive_and_long_term_reactions_are_averaged():
    """One remembered goal 25 km due east, through the seed's distance-free long-term rule:
    m = exp(-5 (0.9 - 1)^2) = 0.951 >= 0.1, so it attracts, and its DIST' of -1 is a full
    step toward it, v_lt = (STEP, 0). The ORG without the goal gives v_rt (the same
    stimuli, the same rules). With it the intended velocity is (v_rt + v_lt) / 2."""
    sc = _scenario(longterm_rules=[SEED_LONGTERM_RULE], relative_prob=False)
    assert sc.physics.step_m == pytest.approx(STEP)
    w = World(sc)
    stim = w.sense("v0")
    alone = make_org(sc, w, "v0").decide(stim)
    assert alone.n_reacting > 0 and alone.lt_goals == 0
    v_rt = np.asarray(alone.intended)
    org = make_org(sc, w, "v0")
    g = static_goal((33000.0, 8000.0, -30.0), 0.9)
    g.origin = "goal"  # remembered (dynamic), not a waypoint of a pattern
    org.core.learn(g, 0)
    d = org.decide(stim)
    assert d.lt_goals == 1 and [m for _, m in d.lt_trace] == pytest.approx([math.exp(-5.0 * 0.1 ** 2)])
    assert np.asarray(d.intended) == pytest.approx((v_rt + np.array([STEP, 0.0])) / 2.0)
    assert not np.allclose(v_rt, [STEP, 0.0])  # the two differ, so the average is a real test


@pytest.mark.parametrize("prior", [0.4, 0.25])
def test_prob_is_relative_to_the_most_probable_known_cell(prior):
    """A uniform prior p: the most probable cell the ORG knows after its first sensing is p,
    so the scale is 1 / p; the seed's absolute P_ND (relative_prob off) is scale 1."""
    sc = _scenario(prior)
    w = World(sc)
    d = make_org(sc, w, "v0").decide(w.sense("v0"))
    assert d.prob_scale == pytest.approx(1.0 / prior)
    off = _scenario(prior, relative_prob=False)
    w = World(off)
    assert make_org(off, w, "v0").decide(w.sense("v0")).prob_scale == 1.0


def test_the_orgs_prob_is_the_mean_of_what_it_senses_and_prob_dash_its_change():
    sc = _scenario(0.5)
    w = World(sc)
    org = make_org(sc, w, "v0")
    s1 = w.sense("v0")
    org.decide(s1)
    assert org.prob == pytest.approx(0.5) and org.dprob == 0.0  # nothing to compare with yet
    w.step({"v0": Move((300.0, 0.0), 10.0)})
    s2 = w.sense("v0")
    p2 = float(np.mean(s2.prob))
    assert p2 < 0.5  # the first pings reduced P_ND
    org.decide(s2)
    assert org.prob == pytest.approx(p2) and org.dprob == pytest.approx(p2 - 0.5)
    # the internal map holds what was sensed, cell by cell
    assert org.internal_map[s2.idx] == pytest.approx(s2.prob)


@pytest.mark.parametrize("start,dnum,expect", [(10, -0.4, 8), (10, 0.6, 13), (12, 1.0, 15), (3, -1.0, 1)])
def test_an_effect_on_dnum_objects_among_the_winners_changes_the_attention(start, dnum, expect):
    """One instinct with a NUM_OBJECTS' effect: every stimulus it fires on reacts with that
    effect alone (Eq. 3 over one rule), so the winners' mean is ``dnum`` and the attention
    becomes round(N + dnum x hi(NUM_OBJECTS')) within [1, 15] (hi 5; SPEC section 8): 10 -
    2 = 8, 10 + 3 = 13, 12 + 5 capped at 15, 3 - 5 floored at 1. The next decision ranks
    that many winners."""
    rule = f"IF prob IS large_pos THEN ddist IS large_neg AND dnum_objects IS {dnum}"
    sc = _scenario(num_objects=start, instincts=[rule], longterm_rules=[], separation=False)
    w = World(sc)
    org = make_org(sc, w, "v0")
    stim = w.sense("v0")
    first = org.decide(stim)
    assert len(first.winners) == start and org.num_objects == expect
    assert first.move.attention == expect
    assert len(org.decide(stim).winners) == expect


def test_an_internal_longterm_rule_reacts_to_the_orgs_state():
    """An internal long-term rule (an internal instinct, SPEC section 9) reacts to the ORG's
    own state after self-reflection. Its condition PROB 0.5 is the ORG's PROB (the mean P_ND
    sensed, 0.5 under a uniform prior of 0.5), so it fires, and its effects are its own
    (Eq. 3 over one rule): NUM_OBJECTS' 0.6 makes the attention round(10 + 0.6 x 5) = 13,
    and DPOS 0.25 east adds 0.25 x hi(DPOS) = 0.25 x 2 steps to the velocity requested.
    With no constraint rule self-reflection leaves the intended velocity as it is."""
    rule = "internal longterm: IF prob IS 0.5 THEN dpos IS 0.25,0,0 AND dnum_objects IS 0.6"
    sc = _scenario(0.5, self_reflect=True, longterm_rules=[SEED_LONGTERM_RULE, rule])
    w = World(sc)
    org = make_org(sc, w, "v0")
    d = org.decide(w.sense("v0"))
    assert org.prob == pytest.approx(0.5)
    assert org.num_objects == 13 and d.move.attention == 13
    assert np.subtract(d.requested, d.intended) == pytest.approx([0.25 * 2.0 * STEP, 0.0])
    assert d.predicted_change is None
    # the same ORG without the rule: the same intended velocity, nothing added
    base = _scenario(0.5, self_reflect=True, longterm_rules=[SEED_LONGTERM_RULE])
    w = World(base)
    b = make_org(base, w, "v0").decide(w.sense("v0"))
    assert b.requested == pytest.approx(d.intended) and b.move.attention == 10


def test_the_decision_records_its_winners_centroid_and_the_predicted_change():
    """The record of a decision: the centroid is the mean position of the winners, and
    with one constraint rule (condition: an intended change c, effect: the actual change f)
    self-reflection predicts f for any intended change it matches (Eq. 3 over one rule)
    and requests v_prev + (delta + f) / 2 (SPEC section 9), delta = intended - v_prev."""
    from org_agent.decision import CONSTRAINT_TYPE
    from org_agent.properties import P
    from org_agent.symbols import MemoryObject, PropertyObject

    sc = _scenario(0.5, self_reflect=True, longterm_rules=[])
    w = World(sc)
    org = make_org(sc, w, "v0")
    stim = w.sense("v0")
    ref = make_org(sc, w, "v0").decide(stim)
    delta = np.asarray(ref.intended) - np.asarray(stim.vessel.velocity[:2])
    f = np.array([120.0, -80.0])
    org.core.learn(MemoryObject(PropertyObject(CONSTRAINT_TYPE).set(P.DPOS, [*delta, 0.0]),
                                PropertyObject(CONSTRAINT_TYPE).set(P.DPOS, [*f, 0.0]), origin="constraint"), 0)
    d = org.decide(stim)
    pos = {int(c): stim.pos[k] for k, c in enumerate(stim.idx)}
    assert d.centroid == pytest.approx(tuple(np.mean([pos[int(c)] for c in d.winners], axis=0)))
    assert len(d.winners) == 10 and d.intended == pytest.approx(ref.intended)
    assert d.predicted_change == pytest.approx(tuple(f))
    v_prev = np.asarray(stim.vessel.velocity[:2])
    assert d.requested == pytest.approx(tuple(v_prev + (delta + f) / 2.0))
    assert d.move.velocity == d.requested


def _nothing_sensed(stim):
    """``stim`` with no cell in it (a vessel whose T_virtual holds no cell centre)."""
    import dataclasses

    e = np.zeros(0)
    return dataclasses.replace(stim, idx=np.zeros(0, dtype=np.int64), pos=np.zeros((0, 3)), dist=e, bearing=e,
                               dtheta=e, se=e, prob=e, last_iter=np.zeros(0, dtype=np.int64),
                               rxss=np.zeros(0, dtype=bool))


def test_an_org_that_has_sensed_nothing_keeps_its_course_at_scale_one():
    """Nothing sensed yet: the internal map holds no known cell, so PROB's scale is 1 (no
    most probable cell to be relative to); nothing reacts and no goal is remembered, so
    the ORG keeps its last velocity. The record says so: no winners, no centroid, an
    empty strength table, the iteration and the number sensed (0)."""
    sc = _scenario(0.5)
    w = World(sc)
    org = make_org(sc, w, "v0")
    stim = _nothing_sensed(w.sense("v0"))
    d = org.decide(stim)
    assert d.prob_scale == 1.0 and org.prob is None
    assert d.iteration == stim.iteration == 0 and d.n_sensed == 0 and d.n_reacting == 0
    assert len(d.winners) == 0 and d.centroid is None and d.winner_strengths.shape == (0, 0)
    assert d.requested == pytest.approx(tuple(stim.vessel.velocity[:2])) and d.lt_goals == 0
    # then a real sensing: the scale is 1 / the most probable cell known, 1 / 0.5
    w.step({"v0": Move((0.0, 300.0), 10.0)})
    s2 = w.sense("v0")
    d2 = org.decide(s2)
    assert d2.iteration == s2.iteration == 1 and d2.n_sensed == s2.n > 0
    assert d2.prob_scale == pytest.approx(1.0 / float(np.max(s2.prob)))


def test_with_min_rt_stimuli_zero_a_remembered_goal_alone_steers_an_org_that_senses_nothing():
    """``min_rt_stimuli`` 0: an ORG with no reacting stimulus is not idle, and its
    long-term reaction alone sets the velocity: one goal 25 km due east through the
    seed's distance-free long-term rule is a full step east (DIST' -1)."""
    sc = _scenario(0.5, longterm_rules=[SEED_LONGTERM_RULE], min_rt_stimuli=0)
    w = World(sc)
    org = make_org(sc, w, "v0")
    g = static_goal((33000.0, 8000.0, -30.0), 0.9)
    g.origin = "goal"
    org.core.learn(g, 0)
    d = org.decide(_nothing_sensed(w.sense("v0")))
    assert d.lt_goals == 1 and d.n_reacting == 0
    assert d.requested == pytest.approx((STEP, 0.0))


def test_a_stimulus_firing_exactly_at_min_firing_reacts():
    """``min_firing``: a stimulus reacts if a rule fires on it at least this strongly. At
    a threshold equal to the strongest firing, the stimuli firing that strongly react
    and every other does not."""
    sc = _scenario(0.5)
    w = World(sc)
    stim = w.sense("v0")
    top = float(make_org(sc, w, "v0").decide(stim).winner_indicator[0])
    at = _scenario(0.5, min_firing=top)
    d = make_org(at, w, "v0").decide(stim)
    assert d.n_reacting >= 1 and float(d.winner_indicator.min()) == top
    assert len(d.winners) == d.n_reacting


def test_the_reactive_velocity_is_the_mean_of_the_winners_pulls_by_hand():
    """One rule, IF prob IS large_pos THEN ddist IS large_neg: Eq. 3 over one cluster gives
    every reacting stimulus that rule's DIST' (m E / m D = E), -1, a full step toward it
    (section 8). The intended velocity is the mean of the winners' pulls, STEP times the
    mean of the unit vectors toward them, worked out here from the winners' cells."""
    sc = _scenario(0.5, instincts=["IF prob IS large_pos THEN ddist IS large_neg"], separation=False,
                   relative_prob=False, num_objects=12, longterm_rules=[])
    w = World(sc)
    stim = w.sense("v0")
    d = make_org(sc, w, "v0").decide(stim)
    assert len(d.winners) == 12 and d.lt_goals == 0
    xy = np.asarray(w.vessels["v0"].position[:2])
    units = [(w.positions[c][:2] - xy) / np.hypot(*(w.positions[c][:2] - xy)) for c in d.winners]
    by_hand = STEP * np.sum(units, axis=0) / 12.0
    assert np.asarray(d.intended) == pytest.approx(by_hand, rel=1e-12)
    assert np.hypot(*by_hand) < 0.999 * STEP  # the winners lie in several directions: the mean is shorter
