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
