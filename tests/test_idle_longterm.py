"""An idle ORG and its long-term memory (the seed, VI.C.1: the dynamic long-term list
"is used to keep the ORG reacting to some input in situations when no desirable stimulus
is within sensor range. This reduces the chance the ORG stagnates"; schemas.scenario
``idle_longterm_rules``). Idle: fewer than ``min_rt_stimuli`` stimuli fire at
``min_firing`` or more. Memberships by hand from Eq. 2 (sigma 5 for PROB, 20 for DIST)."""

import math

import numpy as np
import pytest

from org_agent.factory import make_org
from org_agent.longterm import static_goal
from schemas.scenario import SEED_LONGTERM_RULE, Scenario
from world.world import World


def _scenario(prior: float, **org):
    org = {"relative_prob": False, "dynamic_lt_goals": False, "boundary_images": False, "min_firing": 0.05, **org}
    return Scenario.model_validate({
        "grid": {"size_m": [40000.0, 16000.0, 195.0], "prior": prior},
        "sensing": {"t_physical_m": 3000.0, "t_virtual_m": 16000.0}, "org": org,
        "speculation": {"enabled": False},
        "vessels": [{"id": "v0", "start_m": [8000.0, 8000.0, 0.0], "heading_deg": 90.0}]})


def _with_far_goal(sc, prob: float = 0.9):
    """The ORG with one remembered goal 25 km east of the vessel (beyond T_virtual)."""
    w = World(sc)
    org = make_org(sc, w, "v0")
    g = static_goal((33000.0, 8000.0, -30.0), prob)
    g.origin = "goal"  # remembered (dynamic), not a waypoint of a pattern
    org.core.learn(g, 0)
    return w, org


def test_an_idle_org_sails_for_a_remembered_goal_however_far():
    """Prior 0.01 everywhere: the best any cell fires is exp(-5 (0.01 - 1)^2) = 0.0074 under
    min_firing 0.05, so no stimulus reacts and the ORG is idle. The goal 25 km away is
    beyond T_virtual, outside the designer's rule's DIST range (m 0 there), but the seed's
    distance-free rule gives exp(-5 (0.9 - 1)^2) = 0.951: the ORG heads east for it."""
    assert math.exp(-5.0 * 0.99 ** 2) < 0.05
    sc = _scenario(0.01, idle_longterm_rules=[SEED_LONGTERM_RULE])
    w, org = _with_far_goal(sc)
    d = org.decide(w.sense("v0"))
    assert d.n_reacting == 0 and d.winners.size == 0
    assert d.lt_goals == 1 and [m for _, m in d.lt_trace] == pytest.approx([math.exp(-5.0 * 0.1 ** 2)])
    v = np.asarray(d.intended)
    assert v[0] > 0 and v[1] == pytest.approx(0.0, abs=1e-9)


def test_without_idle_rules_the_far_goal_does_not_attract():
    """The same ORG without idle rules (the default is the seed's rule): the designer's
    rule cannot reach the goal (m 0), nothing reacts, and the ORG keeps its velocity
    (north)."""
    sc = _scenario(0.01, idle_longterm_rules=[])
    w, org = _with_far_goal(sc)
    stim = w.sense("v0")
    d = org.decide(stim)
    assert d.n_reacting == 0 and d.lt_goals == 0
    v = np.asarray(d.intended)
    v_prev = np.asarray(stim.vessel.velocity[:2], dtype=float)
    assert v_prev[1] > 0 and v_prev[0] == pytest.approx(0.0, abs=1e-9)
    assert v == pytest.approx(v_prev)


def test_an_org_with_stimuli_to_react_to_is_not_idle():
    """Prior 0.7: cells fire far above min_firing (exp(-5 0.09) = 0.64 times the SIR
    term), so the idle rules do not apply: the far goal does not attract."""
    sc = _scenario(0.7, idle_longterm_rules=[SEED_LONGTERM_RULE])
    w, org = _with_far_goal(sc)
    d = org.decide(w.sense("v0"))
    assert d.n_reacting >= sc.org.min_rt_stimuli and d.lt_goals == 0


def test_min_firing_drops_weak_stimuli_from_the_ranking():
    """min_firing 0 (the seed): every sensed cell fires a little (0.0074 at prior 0.01)
    and reacts; at 0.05 none does."""
    for mf, reacting in ((0.0, True), (0.05, False)):
        sc = _scenario(0.01, min_firing=mf)
        w = World(sc)
        org = make_org(sc, w, "v0")
        stim = w.sense("v0")
        d = org.decide(stim)
        assert (d.n_reacting == stim.n) if reacting else (d.n_reacting == 0)


def test_the_idle_rules_are_in_the_rule_base_apart():
    """The rule base the run folder writes lists the idle rules as row ``lt-idle``, and
    only when there are some."""
    w, org = _with_far_goal(_scenario(0.7, idle_longterm_rules=[SEED_LONGTERM_RULE]))
    idle = [r["rule"] for r in org.rule_base() if r["row"] == "lt-idle"]
    # the seed's rule as the rule base prints it: large_pos is PROB 1, large_neg -1
    assert idle == ["external longterm: IF prob IS 1 THEN ddist IS -1 INTENT dprob IS -1"]
    assert [r["cluster"] for r in org.rule_base() if r["row"] == "lt-idle"] == [1_000_001]  # ids of their own
    w, org = _with_far_goal(_scenario(0.7, idle_longterm_rules=[]))
    assert not [r for r in org.rule_base() if r["row"] == "lt-idle"]


def test_an_org_with_exactly_min_rt_stimuli_reacting_is_not_idle():
    """The bound: with exactly ``min_rt_stimuli`` stimuli firing the ORG still reacts (idle
    is fewer than that), so the far goal does not attract; with one more it would."""
    sc = _scenario(0.7, idle_longterm_rules=[SEED_LONGTERM_RULE])
    w, org = _with_far_goal(sc)
    n = org.decide(w.sense("v0")).n_reacting
    assert n > 0
    for need, idle in ((n, False), (n + 1, True)):
        sc2 = _scenario(0.7, idle_longterm_rules=[SEED_LONGTERM_RULE], min_rt_stimuli=need)
        w, org = _with_far_goal(sc2)
        d = org.decide(w.sense("v0"))
        assert d.n_reacting == n and d.lt_goals == (1 if idle else 0)
