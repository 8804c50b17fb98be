"""The ORG between decisions: what it learns from the environment filter (``observe``),
what it offers the fleet and takes from it (``fresh_rules``, ``learn_shared``, sharing
``map+rules``), and its state's round trip. Answers worked out from the definitions:
SPEC section 7 (the constraint association: condition the intended change of velocity,
effect the change the filter let through, both INTERNAL | REACTIVE), section 10 (a vessel
offers the rules speculation found, once, and never echoes a rule it was given) and the
state's fields."""

from dataclasses import replace

import numpy as np
import pytest

from org_agent.factory import make_org, org_from_state
from org_agent.memory import _mo_to_state
from org_agent.org import _ScaledMap
from org_agent.properties import EXTERNAL, INTERNAL, REACTIVE, P
from org_agent.symbols import MemoryObject, PropertyObject
from world.fleet import with_vessels
from world.scenarios import load_scenario
from world.world import World


@pytest.fixture
def setup():
    sc = load_scenario("paper-fig15")
    w = World(sc)
    org = make_org(sc, w, "v0")
    return sc, w, org


def _constraints(org):
    return [mo for mo in org.core.rows["rt"].items if mo.origin == "constraint"]


def test_observe_learns_the_filters_correction_once(setup):
    sc, w, org = setup
    assert org.observe(w.vessels["v0"]) is None  # nothing decided yet: nothing to learn
    d = org.decide(w.sense("v0"))
    v_prev = np.asarray(w.vessels["v0"].velocity[:2], dtype=float)
    intended = np.asarray(d.intended, dtype=float)
    let_through = v_prev + (intended - v_prev) * 0.25 + np.array([40.0, -30.0])  # the filter's own answer
    filtered = replace(w.vessels["v0"], velocity=(float(let_through[0]), float(let_through[1]), 0.0),
                       iteration=1)
    before = len(_constraints(org))
    ev = org.observe(filtered)
    assert ev is not None and ev["event"] == "created" and ev["origin"] == "constraint" and ev["iteration"] == 1
    (mo,) = _constraints(org)
    assert before == 0
    assert mo.condition.type == mo.effect.type == INTERNAL | REACTIVE
    np.testing.assert_allclose(mo.condition.get(P.DPOS)[:2], intended - v_prev, rtol=0, atol=1e-9)
    np.testing.assert_allclose(mo.effect.get(P.DPOS)[:2], let_through - v_prev, rtol=0, atol=1e-9)
    assert org.observe(filtered) is None  # the decision was learned from once
    assert len(_constraints(org)) == 1


def test_observe_learns_nothing_when_the_filter_changed_nothing_or_learning_is_off(setup):
    sc, w, org = setup
    d = org.decide(w.sense("v0"))
    same = replace(w.vessels["v0"], velocity=(d.intended[0], d.intended[1], 0.0))
    assert org.observe(same) is None and _constraints(org) == []
    sc2 = sc.model_copy(deep=True)
    sc2.org.learn_constraints = False
    off = make_org(sc2, w, "v0")
    d = off.decide(w.sense("v0"))
    moved = replace(w.vessels["v0"], velocity=(d.intended[0] + 100.0, d.intended[1], 0.0))
    assert off.observe(moved) is None and _constraints(off) == []
    assert off.pending is None  # and the decision is not kept for later


def _speculation_rule(org, dist=3000.0, ddist=-0.5):
    cond = PropertyObject(EXTERNAL | REACTIVE).set(P.PROB, 0.8).set(P.DIST, dist)
    eff = PropertyObject(EXTERNAL | REACTIVE).set(P.DDIST, ddist)
    ev = org.core.learn(MemoryObject(cond, eff, origin="speculation"), 3)
    assert ev["event"] == "created"
    return ev["cluster"]


def test_fresh_rules_offer_each_rule_speculation_found_once_and_nothing_else(setup):
    sc, w, org = setup
    d = org.decide(w.sense("v0"))
    org.observe(replace(w.vessels["v0"], velocity=(d.intended[0] + 150.0, d.intended[1], 0.0)))  # a constraint
    cid = _speculation_rule(org)
    row = org.core.rows["rt"]
    mo = row.items[row.ids.index(cid)]
    # an internal rule found by speculation (the parameter rule) is not for stimuli
    org.core.learn(MemoryObject(PropertyObject(INTERNAL | REACTIVE).set(P.NUM_OBJECTS, 4.0),
                                PropertyObject(INTERNAL | REACTIVE).set(P.DPROB, -0.25), origin="speculation"), 3)
    # a remembered stimulus of speculation's origin without an effect is no rule
    org.core.learn(MemoryObject(PropertyObject(EXTERNAL | REACTIVE).set(P.PROB, 0.1).set(P.SIR, -30.0), None,
                                origin="speculation"), 3)
    assert [o for o in row.items if o.origin == "constraint"] and len(row.items) >= 6
    out = org.fresh_rules()
    assert len(out) == 1 and out[0] == _mo_to_state(mo)
    assert cid in org.shared_ids
    assert org.fresh_rules() == []  # offered once
    cid2 = _speculation_rule(org, dist=9000.0, ddist=0.7)
    assert [r["effect"]["values"] for r in org.fresh_rules()] == \
        [_mo_to_state(row.items[row.ids.index(cid2)])["effect"]["values"]]


def test_a_shared_rule_is_learned_as_shared_and_never_offered_back():
    sc = with_vessels(load_scenario("paper-fig15"), 2)
    w = World(sc)
    a, b = make_org(sc, w, "v0"), make_org(sc, w, "v1")
    cid = _speculation_rule(a)
    offered = a.fresh_rules()
    assert len(offered) == 1
    events = b.learn_shared(offered, "v0", 7)
    assert [e["event"] for e in events] == ["created"] and events[0]["iteration"] == 7
    row = b.core.rows["rt"]
    got = row.items[row.ids.index(events[0]["cluster"])]
    assert (got.origin, got.label, got.merge_count, got.protected) == ("shared", "shared by v0", 0, False)
    np.testing.assert_array_equal(got.condition.values, a.core.rows["rt"].items[
        a.core.rows["rt"].ids.index(cid)].condition.values)
    assert b.fresh_rules() == []
    # a shared rule that merges into one of b's own speculation rules not yet offered:
    # that cluster now holds a's rule, so b does not offer it back
    own = _speculation_rule(b, dist=12000.0, ddist=0.9)
    twin = _mo_to_state(row.items[row.ids.index(own)])
    ev = b.learn_shared([twin], "v0", 8)
    assert [e["event"] for e in ev] == ["merged"] and ev[0]["cluster"] == own
    assert own in b.shared_ids and b.fresh_rules() == []


def test_the_state_round_trip_keeps_every_field(setup):
    sc, w, org = setup
    for it in range(3):
        d = org.decide(w.sense("v0"))
        org.observe(w.step({"v0": d.move})["v0"])
    _speculation_rule(org)
    org.fresh_rules()
    org.speculations, org.alternates_adopted, org.num_objects = 4, 2, 7
    st = org.to_state()
    assert st["vessel_index"] == 0 and st["sweep_width_m"] == org.space.sweep_width
    # another sweep width than the world's estimate: the state carries it
    other = make_org(sc, w, "v0", sweep_width=1234.5)
    assert org_from_state(sc, w, other.to_state()).space.sweep_width == 1234.5
    back = org_from_state(sc, w, st)
    for f in ("prob", "dprob", "iteration", "speculations", "alternates_adopted", "num_objects", "shared_ids",
              "vessel_id", "vessel_index", "seed"):
        assert getattr(back, f) == getattr(org, f), f
    assert back.prob is not None and back.iteration == 2 and back.shared_ids
    assert back.internal_map.dtype == np.float64
    np.testing.assert_array_equal(back.internal_map, org.internal_map)
    assert back.internal_map is not org.internal_map
    assert back.rule_base() == org.rule_base()


def test_the_rule_base_lists_every_cluster_with_its_record(setup):
    sc, w, org = setup
    rb = org.rule_base()
    rt, lt = org.core.rows["rt"], org.core.rows["lt"]
    assert [(r["row"], r["slot"], r["cluster"]) for r in rb] == \
        [("rt", k, c) for k, c in enumerate(rt.ids)] + [("lt", k, c) for k, c in enumerate(lt.ids)]
    for r, mo in zip(rb, rt.items + lt.items):
        assert (r["origin"], r["merge_count"], r["last_iter"], r["protected"], r["label"]) == \
            (mo.origin, mo.merge_count, mo.last_iter, mo.protected, mo.label)
    # the designer's rules: protected, learned at iteration 0
    assert all(r["protected"] and r["last_iter"] == 0 for r in rb if r["origin"] in ("instinct", "rule"))
    assert any(r["protected"] for r in rb)


def test_long_term_goals_read_the_internal_map_times_the_scale():
    m = np.array([0.1, 0.4, np.nan, 0.25])
    s = _ScaledMap(m, 2.5)
    assert s[1] == pytest.approx(1.0) and s[3] == pytest.approx(0.625) and np.isnan(s[2])


def test_a_new_org_starts_from_its_scenario(setup):
    """What a new ORG holds before its first decision: its seed (the scenario's unless
    given), the designer's rules as protected clusters of origin ``instinct`` (reactive,
    separation included) and ``rule`` (long-term) learned at iteration 0, room for the
    separation rules beside max_rt_clusters, the core's variant, static goals at iteration
    0, the idle ORG's rules in a core of their own, and zero counters."""
    from org_agent.org import PEER_TYPE

    sc, w, org = setup
    o = sc.org
    assert org.seed == sc.run.seed and make_org(sc, w, "v0", seed=42).seed == 42
    rt, lt = org.core.rows["rt"], org.core.rows["lt"]
    assert rt.capacity == o.max_rt_clusters + len(o.separation_rules)
    assert [mo.origin for mo in rt.items] == ["instinct"] * (len(o.instincts) + len(o.separation_rules))
    assert sum(mo.condition.type == PEER_TYPE for mo in rt.items) == len(o.separation_rules) == 2
    assert [mo.origin for mo in lt.items] == ["rule"] * len(o.longterm_rules)
    assert all(mo.protected and mo.last_iter == 0 for mo in rt.items + lt.items)
    assert org.core.variant == "text" and org.idle_core is None
    assert (org.prob, org.dprob, org.iteration, org.speculations, org.alternates_adopted) == (None, 0.0, 0, 0, 0)
    assert org.v_prev.shape == (2,) and not org.v_prev.any() and org.pending is None and org.shared_ids == []

    sc2 = sc.model_copy(deep=True)
    sc2.org.separation = False
    sc2.org.variant = "listing"
    sc2.org.static_goals = [(4000.0, 5000.0, -30.0)]
    sc2.org.idle_longterm_rules = ["IF prob IS large_pos THEN ddist IS large_neg INTENT dprob IS large_neg"]
    other = make_org(sc2, w, "v0")
    rt2, lt2 = other.core.rows["rt"], other.core.rows["lt"]
    assert rt2.capacity == o.max_rt_clusters and all(mo.condition.type != PEER_TYPE for mo in rt2.items)
    assert other.core.variant == "listing"
    goals = [mo for mo in lt2.items if mo.origin == "static_goal"]
    assert len(goals) == 1 and goals[0].last_iter == 0
    idle = other.idle_core
    assert idle is not None and idle.variant == "listing" and idle.rows["lt"].capacity == 1
    assert [(mo.origin, mo.protected, mo.last_iter) for mo in idle.rows["lt"].items] == [("rule", True, 0)]


def test_the_state_object_is_the_vessel_and_the_org_as_one_internal_property_object(setup):
    """Initdata.m's ORG state: POS and DPOS the vessel's position and last displacement,
    PROB its mean sensed P_ND (0 before it has sensed) and PROB' its change, SNR_DEPTH,
    NUM_OBJECTS, THETA the heading and SPECULATE 1 with speculation on (0 off), as one
    INTERNAL | REACTIVE object."""
    sc, w, org = setup
    v = replace(w.vessels["v0"], position=(1200.0, 3400.0, 0.0), velocity=(30.0, -40.0, 0.0), heading_deg=75.0,
                sonar_depth_m=70.0)
    s = org.state_object(v)
    assert s.type == INTERNAL | REACTIVE
    assert sorted(s.props()) == sorted([P.POS, P.DPOS, P.PROB, P.DPROB, P.SNR_DEPTH, P.NUM_OBJECTS, P.THETA,
                                        P.SPECULATE])
    np.testing.assert_array_equal(s.get(P.POS), [1200.0, 3400.0, 0.0])
    np.testing.assert_array_equal(s.get(P.DPOS), [30.0, -40.0, 0.0])
    assert (s.get(P.PROB), s.get(P.DPROB), s.get(P.SNR_DEPTH), s.get(P.NUM_OBJECTS), s.get(P.THETA),
            s.get(P.SPECULATE)) == (0.0, 0.0, 70.0, float(org.num_objects), 75.0, 1.0)
    org.prob, org.dprob, org.num_objects = 0.42, -0.03, 6
    s = org.state_object(v)
    assert (s.get(P.PROB), s.get(P.DPROB), s.get(P.NUM_OBJECTS)) == (pytest.approx(0.42), pytest.approx(-0.03), 6.0)
    sc2 = sc.model_copy(deep=True)
    sc2.speculation.enabled = False
    assert make_org(sc2, w, "v0").state_object(v).get(P.SPECULATE) == 0.0


def test_an_org_from_a_state_holds_the_state_s_memory_alone_and_decides_as_its_source(setup):
    """org_from_state builds the ORG without learning the designer's rules (the state's
    memory replaces them): its memory is the state's cluster for cluster, even a state in
    which a designer rule is gone, no event of the rules' creation is in its history,
    the idle ORG's rules (no state carries them) are there, and it decides what the ORG
    it came from decides, bit for bit."""
    sc, w, org = setup
    for _ in range(4):
        d = org.decide(w.sense("v0"))
        org.observe(w.step({"v0": d.move})["v0"])
    st = org.to_state()
    back = org_from_state(sc, w, st)
    assert back.core.history == []
    for name, row in org.core.rows.items():
        got = back.core.rows[name]
        assert (got.ids, got.capacity) == (row.ids, row.capacity)
        for a, b in zip(got.items, row.items):
            np.testing.assert_array_equal(a.condition.values, b.condition.values)
    assert back.core.next_id == org.core.next_id
    # a state without the first instinct: the rebuilt memory does not have it either
    st2 = org.to_state()
    rows = st2["knowledge"]["core"]["rows"]["rt"]
    dropped = rows["ids"].pop(0)
    rows["items"].pop(0)
    assert dropped not in org_from_state(sc, w, st2).core.rows["rt"].ids
    # the same decision from the same stimuli, bit for bit
    stim = w.sense("v0")
    d0, d1 = org.decide(stim), back.decide(stim)
    assert d1.move.velocity == d0.move.velocity and d1.intended == d0.intended
    np.testing.assert_array_equal(d1.winners, d0.winners)
    # an empty memory when asked for, the idle ORG's rules learned all the same
    sc2 = sc.model_copy(deep=True)
    sc2.org.idle_longterm_rules = ["IF prob IS large_pos THEN ddist IS large_neg INTENT dprob IS large_neg"]
    bare = make_org(sc2, w, "v0", designer_rules=False)
    assert all(len(r) == 0 for r in bare.core.rows.values())
    assert [mo.origin for mo in bare.idle_core.rows["lt"].items] == ["rule"]
