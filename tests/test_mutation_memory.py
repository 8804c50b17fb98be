"""LEARN, REACT and RECALL (Appendix A; SPEC section 4) in the cases the mutation run
found untested: the learning events, the relevance R_j term by term, merges of unequal
property sets, the listing variant, and the core's state.

Memberships by hand on NUM_OBJECTS (range [1, 15], sigma 20): a cluster at v has
r = max(15 - v, v - 1), so m(u, v) = exp(-20 ((u - v) / r)^2).
"""

import json
import math

import numpy as np
import pytest

from org_agent.memory import Core
from org_agent.properties import EXTERNAL, INTERNAL, LONGTERM, REACTIVE, P, PropertySpace
from org_agent.rules import parse_rule
from org_agent.symbols import MemoryObject, PropertyObject
from schemas.scenario import Scenario

IRT = INTERNAL | REACTIVE


@pytest.fixture
def space():
    sc = Scenario.model_validate({"sensing": {"t_physical_m": 3000.0, "t_virtual_m": 16000.0}})
    return PropertySpace.from_scenario(sc, -40.0, 40.0)


def m_num(u, v):
    return math.exp(-20.0 * ((u - v) / max(15.0 - v, v - 1.0)) ** 2)


def rule(value, eff=-0.25, obj_type=IRT, **kw):
    c = PropertyObject(obj_type).set(P.NUM_OBJECTS, value)
    e = None if eff is None else PropertyObject(obj_type).set(P.DPROB, eff)
    return MemoryObject(c, e, origin="user", **kw)


def decay(t, n, alpha=0.01):
    return t - alpha * t * math.exp(-1.0 / n)


def test_learning_events_by_hand(space):
    """created, created, merged, replaced, discarded, with the slot, cluster id, m and T_e
    of each (T_e decays on creation and replacement with N = max(1, clusters))."""
    core = Core(space, max_rt=2, t_e=0.9, alpha=0.01)
    t1 = decay(0.9, 1)
    t2 = decay(t1, 2)
    ev = core.learn(rule(10.0, -0.5), 3)
    assert ev == {"iteration": 3, "row": "rt", "slot": 0, "cluster": 1, "event": "created", "origin": "user",
                  "m": 0.0, "t_e": round(t1, 6)}
    m_b = m_num(8.0, 10.0)  # exp(-20 (2/9)^2) = 0.3724 < T_e: a new cluster
    ev = core.learn(rule(8.0, -0.5), 4)
    assert ev == {"iteration": 4, "row": "rt", "slot": 1, "cluster": 2, "event": "created", "origin": "user",
                  "m": round(m_b, 6), "t_e": round(t2, 6)}
    m_c = m_num(10.5, 10.0)  # 0.9400 >= T_e = 0.8935: merges into slot 0
    ev = core.learn(rule(10.5, -1.0), 5)
    assert ev == {"iteration": 5, "row": "rt", "slot": 0, "cluster": 1, "event": "merged", "origin": "user",
                  "m": round(m_c, 6), "t_e": round(t2, 6)}
    a = 10.0 - 10.0 * m_c + 10.5 * m_c  # the merged condition of slot 0
    # full: 14 is far from both; R_0 = (1 - m_0) + 5/6 + 1 + 1 + 1, R_1 = (1 - m_1) + 4/6 + 0 + 1 + 1
    m0, m1 = m_num(14.0, a), m_num(14.0, 8.0)
    assert (1 - m1) + 4 / 6 + 2 < (1 - m0) + 5 / 6 + 3
    ev = core.learn(rule(14.0), 6)
    assert ev == {"iteration": 6, "row": "rt", "slot": 1, "cluster": 3, "event": "replaced", "origin": "user",
                  "m": round(max(m0, m1), 6), "t_e": round(decay(t2, 2), 6), "replaced_id": 2}
    # a remembered stimulus (no effect) may not replace a rule: discarded, m to rules is 0
    ev = core.learn(rule(5.0, None), 7)
    assert ev == {"iteration": 7, "row": "rt", "slot": -1, "cluster": -1, "event": "discarded", "origin": "user",
                  "m": 0.0, "t_e": round(decay(t2, 2), 6)}
    assert [e["event"] for e in core.history] == ["created", "created", "merged", "replaced", "discarded"]
    assert core.history[-1] == ev
    assert core.rows["rt"].ids == [1, 3]
    # a service takes the events it sends on: then they are gone, and the next take holds
    # only what came after (a long run's history does not grow); the list is the same object
    history = core.history
    taken = core.take_events()
    assert [e["event"] for e in taken] == ["created", "created", "merged", "replaced", "discarded"]
    assert core.history is history and history == []
    assert core.take_events() == []
    ev = core.learn(rule(14.0), 8)
    assert core.take_events() == [ev] and ev["event"] == "merged"


def test_long_term_row_events_are_named_lt(space):
    """An INTERNAL|LT association goes to the long-term row."""
    core = Core(space)
    ev = core.learn(rule(10.0, obj_type=INTERNAL | LONGTERM), 0)
    assert ev["row"] == "lt" and ev["cluster"] == 1 and len(core.rows["lt"]) == 1 and len(core.rows["rt"]) == 0


def test_core_defaults_are_the_specs(space):
    """Reactive row 10 clusters, long-term row 5, T_e from 0.9 with alpha 0.01 (text form):
    the first creation gives T_e = 0.9 - 0.01 0.9 exp(-1)."""
    core = Core(space)
    assert core.rows["rt"].capacity == 10 and core.rows["lt"].capacity == 5
    assert core.rows["rt"].t_e == 0.9 and core.rows["lt"].t_e == 0.9
    core.learn(rule(10.0), 1)
    assert core.rows["rt"].t_e == pytest.approx(0.9 - 0.009 * math.exp(-1.0), rel=1e-12)
    assert core.to_state()["variant"] == "text" and core.to_state()["alpha"] == 0.01


def test_merge_into_the_best_match_that_is_not_the_first(space):
    """Clusters at 2 and 10; 10.3 is closest to slot 1, m = exp(-20 (0.3/9)^2) >= T_e."""
    core = Core(space, t_e=0.9, alpha=0.0)
    core.learn(rule(2.0), 1)
    core.learn(rule(10.0), 1)
    ev = core.learn(rule(10.3), 2)
    m = m_num(10.3, 10.0)
    assert ev["event"] == "merged" and ev["slot"] == 1
    assert core.rows["rt"].items[1].condition.get(P.NUM_OBJECTS) == pytest.approx(10.0 + 0.3 * m)
    assert core.rows["rt"].items[0].condition.get(P.NUM_OBJECTS) == 2.0


def test_a_match_equal_to_the_threshold_merges(space):
    """The text: m < T_e creates, otherwise merge; an exact repeat has m = 1 = T_e."""
    core = Core(space, t_e=1.0, alpha=0.0)
    core.learn(rule(8.0), 1)
    ev = core.learn(rule(8.0), 2)
    assert ev["event"] == "merged" and ev["m"] == 1.0 and len(core.rows["rt"]) == 1


def test_merge_counts_every_merge(space):
    core = Core(space, t_e=0.5, alpha=0.0)
    for it in range(3):
        core.learn(rule(8.0), it)
    assert core.rows["rt"].items[0].merge_count == 2 and core.rows["rt"].items[0].last_iter == 2


def test_merge_of_unequal_property_sets(space):
    """Cluster {NUM_OBJECTS 10, SNR_DEPTH 30}, input {NUM_OBJECTS 10.5, DITER 0.5}: N = 1 of
    M = 2, m = exp(-1/2) m_num(10.5, 10). Shared NUM_OBJECTS: 10 - 10 m + 10.5 m; SNR_DEPTH
    only in the cluster: kept at 30; DITER only in the input: adopted, 0.5; the active set
    is the union. The effects likewise: DPROB shared, DSIR adopted."""
    core = Core(space, t_e=0.5, alpha=0.0)
    c = PropertyObject(IRT).set(P.NUM_OBJECTS, 10.0).set(P.SNR_DEPTH, 30.0)
    core.learn(MemoryObject(c, PropertyObject(IRT).set(P.DPROB, -0.5)), 1)
    c2 = PropertyObject(IRT).set(P.NUM_OBJECTS, 10.5).set(P.DITER, 0.5)
    ev = core.learn(MemoryObject(c2, PropertyObject(IRT).set(P.DPROB, -1.0).set(P.DSIR, 0.75)), 2)
    m = math.exp(-0.5) * m_num(10.5, 10.0)
    assert ev["event"] == "merged" and ev["m"] == pytest.approx(m, abs=1e-6)
    mo = core.rows["rt"].items[0]
    assert sorted(mo.condition.props()) == [P.DITER, P.NUM_OBJECTS, P.SNR_DEPTH]
    assert mo.condition.get(P.NUM_OBJECTS) == pytest.approx(10.0 + 0.5 * m)
    assert mo.condition.get(P.SNR_DEPTH) == 30.0
    assert mo.condition.get(P.DITER) == 0.5
    assert sorted(mo.effect.props()) == sorted([P.DPROB, P.DSIR])
    assert mo.effect.get(P.DPROB) == pytest.approx(-0.5 - 0.5 * m)
    assert mo.effect.get(P.DSIR) == 0.75


def test_a_memory_merged_with_an_empty_effect_takes_it(space):
    """A remembered stimulus (no effect) and an input whose effect has no property: they
    are of one kind, so they merge, and the cluster adopts the (empty) effect."""
    core = Core(space, t_e=0.5, alpha=0.0)
    core.learn(rule(8.0, None), 1)
    mo = rule(8.0, None)
    mo.effect = PropertyObject(IRT)
    ev = core.learn(mo, 2)
    assert ev["event"] == "merged"
    kept = core.rows["rt"].items[0]
    assert kept.effect is not None and not kept.effect.active.any() and kept.merge_count == 1


# -- relevance R_j = (1 - m_j) + iter_j / iter_now + mergecount_j + E_j + O_j ------------


def test_relevance_similarity_recency_and_merges(space):
    """Input NUM_OBJECTS 8 (a rule) at iteration 10 into a full row of two rules:
    A at 7.5 learned at 10: R_A = (1 - m(8, 7.5)) + 10/10 + 0 + 1 + 1 = 3.085;
    B at 1 learned at 0 and merged once: R_B = (1 - m(8, 1)) + 0 + 1 + 1 + 1 = 3.993.
    A is replaced (smaller R)."""
    core = Core(space, max_rt=2, t_e=0.999, alpha=0.0)
    core.learn(rule(1.0), 0)
    core.learn(rule(1.0), 0)  # exact repeat: merged, merge count 1
    core.learn(rule(7.5), 10)
    r_a = (1 - m_num(8.0, 7.5)) + 1.0 + 0 + 1 + 1
    r_b = (1 - m_num(8.0, 1.0)) + 0.0 + 1 + 1 + 1
    assert r_a == pytest.approx(3.085, abs=1e-3) and r_b == pytest.approx(3.993, abs=1e-3)
    ids = list(core.rows["rt"].ids)
    ev = core.learn(rule(8.0), 10)
    assert ev["event"] == "replaced" and ev["slot"] == 1 and ev["replaced_id"] == ids[1]


def test_relevance_at_the_first_iteration(space):
    """iter_now = 1: A at 7.5 learned at 1, R_A = 0.085 + 1/1 + 2 = 3.085; B at 1 learned at
    0, R_B = 0.993 + 0 + 2 = 2.993: B is replaced."""
    core = Core(space, max_rt=2, t_e=0.999, alpha=0.0)
    core.learn(rule(1.0), 0)
    core.learn(rule(7.5), 1)
    ev = core.learn(rule(8.0), 1)
    assert ev["event"] == "replaced" and ev["slot"] == 0


def test_relevance_effect_term(space):
    """At iteration 10: a remembered stimulus M (no effect, E = 0, same type, learned at 5,
    m = 0 as it is of the other kind): R_M = 1 + 0.5 + 0 + 0 + 1 = 2.5; an external rule C
    (E = 1, O = 0, learned at 8, m = 0 by type): R_C = 1 + 0.8 + 0 + 1 + 0 = 2.8. M goes."""
    core = Core(space, max_rt=2, t_e=0.999, alpha=0.0)
    core.learn(rule(2.0, None), 5)
    core.learn(parse_rule("IF prob IS large_pos THEN ddist IS large_neg", space), 8)
    ev = core.learn(rule(8.0), 10)
    assert ev["event"] == "replaced" and ev["slot"] == 0
    assert core.rows["rt"].items[1].condition.type == EXTERNAL | REACTIVE


def test_relevance_type_term(space):
    """At iteration 10: an external rule C learned at 2: R_C = 1 + 0.2 + 0 + 1 + 0 = 2.2;
    an internal rule D at 1 learned at 0: R_D = (1 - exp(-5)) + 0 + 0 + 1 + 1 = 2.993. C goes."""
    core = Core(space, max_rt=2, t_e=0.999, alpha=0.0)
    core.learn(parse_rule("IF prob IS large_pos THEN ddist IS large_neg", space), 2)
    core.learn(rule(1.0), 0)
    ev = core.learn(rule(8.0), 10)
    assert ev["event"] == "replaced" and ev["slot"] == 0
    assert [mo.condition.type for mo in core.rows["rt"].items] == [IRT, IRT]


# -- REACT and RECALL ---------------------------------------------------------------------


def test_react_takes_only_clusters_with_an_effect(space):
    """A remembered stimulus at 8 (exact match, m = 1) and a rule at 10: the indicator is
    the rule's m(8, 10), the only cluster in the reaction."""
    core = Core(space, t_e=0.999, alpha=0.0)
    core.learn(rule(8.0, None), 1)
    core.learn(rule(10.0, -0.5), 1)
    r = core.react(PropertyObject(IRT).set(P.NUM_OBJECTS, 8.0).as_batch())
    assert r.indicator[0] == pytest.approx(m_num(8.0, 10.0), rel=1e-9)
    assert r.cluster_ids == [core.rows["rt"].ids[1]] and r.strengths.shape == (1, 1)
    vals, ok = r.effect(P.DPROB)
    assert ok[0] and vals[0, 0] == pytest.approx(-0.5)


def test_react_to_a_row_of_memories_only_is_null(space):
    """No cluster with an effect: indicator 0, no values, a null reaction."""
    core = Core(space)
    core.learn(rule(8.0, None), 1)
    r = core.react(PropertyObject(IRT).set(P.NUM_OBJECTS, 8.0).as_batch())
    assert r.indicator.tolist() == [0.0] and r.null and r.values.shape == (1, 0) and r.cluster_ids == []


def test_react_of_an_empty_core(space):
    """An empty row: a null reaction of the batch's size with every effect absent."""
    core = Core(space)
    s = PropertyObject(IRT).set(P.NUM_OBJECTS, 8.0)
    r = core.react(s.as_batch())
    assert r.cols.size == 0 and r.values.shape == (1, 0) and r.valid.shape == (1, 0)
    assert r.strengths.shape == (1, 0) and r.cluster_ids == [] and r.indicator.tolist() == [0.0]
    for p in (P.SIR, P.DPOS):
        vals, ok = r.effect(p)
        assert vals.shape == (1, PropertySpace.cols(p).stop - PropertySpace.cols(p).start)
        assert ok.dtype == bool and not ok.any()


def test_recall_one_memory_and_the_effect_filter(space):
    """RECALL ranks similar conditions of the row by m > 0: a rule at 10 (slot 0), a memory
    at 9.3 (slot 1) and an external rule (slot 2, m = 0 by type, never recalled)."""
    core = Core(space, t_e=0.999, alpha=0.0)
    core.learn(rule(10.0), 1)
    assert core.recall(PropertyObject(IRT).set(P.NUM_OBJECTS, 9.5)) == [(0, pytest.approx(m_num(9.5, 10.0)))]
    core.learn(rule(9.3, None), 1)
    core.learn(parse_rule("IF prob IS large_pos THEN ddist IS large_neg", space), 1)
    q = PropertyObject(IRT).set(P.NUM_OBJECTS, 9.5)
    m0, m1 = m_num(9.5, 10.0), m_num(9.5, 9.3)
    assert m1 > m0
    assert core.recall(q) == [(1, pytest.approx(m1)), (0, pytest.approx(m0))]
    assert core.recall(q, with_effect=True) == [(0, pytest.approx(m0))]
    assert core.recall(q, with_effect=False) == [(1, pytest.approx(m1))]


# -- the listing variant -------------------------------------------------------------------


def two_prop_rule():
    c = PropertyObject(IRT).set(P.NUM_OBJECTS, 10.0).set(P.SNR_DEPTH, 30.0)
    return MemoryObject(c, PropertyObject(IRT).set(P.DPROB, -0.5))


def test_react_text_and_listing(space):
    """Rule {NUM_OBJECTS 10, SNR_DEPTH 30} -> DPROB -0.5, input {NUM_OBJECTS 8} (N = 1, M = 2):
    text m = exp(-1/2) m(8, 10), O = -0.5 (Eq. 3); listing m = m(8, 10) / 2 and
    O = m (-0.5) / 1 (bestMatch divides by the number of clusters with an effect)."""
    q = PropertyObject(IRT).set(P.NUM_OBJECTS, 8.0).as_batch()
    mk = m_num(8.0, 10.0)
    text, listing = Core(space), Core(space, variant="listing")
    for core in (text, listing):
        core.learn(two_prop_rule(), 1)
    r = text.react(q)
    assert r.indicator[0] == pytest.approx(math.exp(-0.5) * mk, rel=1e-9)
    assert r.effect(P.DPROB)[0][0, 0] == pytest.approx(-0.5)
    r = listing.react(q)
    assert r.indicator[0] == pytest.approx(mk / 2, rel=1e-9)
    assert r.effect(P.DPROB)[0][0, 0] == pytest.approx(-0.5 * mk / 2, rel=1e-9)


def test_listing_learn_uses_its_membership_and_half_merge(space):
    """Listing: m = m(10.5, 10) / 2 for the two-property rule; mergeNodes takes half the
    step: U <- (U - U m + U_in m + U) / 2 = U + (U_in - U) m / 2."""
    core = Core(space, t_e=0.2, alpha=0.0, variant="listing")
    core.learn(two_prop_rule(), 1)
    mo = MemoryObject(PropertyObject(IRT).set(P.NUM_OBJECTS, 10.5), PropertyObject(IRT).set(P.DPROB, -1.0))
    ev = core.learn(mo, 2)
    m = m_num(10.5, 10.0) / 2
    assert ev["event"] == "merged" and ev["m"] == pytest.approx(m, abs=1e-6)
    kept = core.rows["rt"].items[0]
    assert kept.condition.get(P.NUM_OBJECTS) == pytest.approx(10.0 + 0.5 * m / 2)
    assert kept.effect.get(P.DPROB) == pytest.approx(-0.5 - 0.5 * m / 2)


# -- state -----------------------------------------------------------------------------------


def test_state_round_trip_through_json(space):
    """Everything LEARN built comes back: rows, ids, T_e, every item field; a loaded core
    goes on as the original (same ids, same row names, same variant)."""
    core = Core(space, max_rt=3, t_e=0.95, alpha=0.02, variant="listing")
    inst = parse_rule("instinct3", space, origin="instinct")
    inst.protected = True
    core.learn(inst, 0)
    mem = rule(8.0, None, label="cell memory", cell=42)
    core.learn(mem, 4)
    core.learn(rule(12.0, -0.5, obj_type=INTERNAL | LONGTERM), 5)
    state = json.loads(json.dumps(core.to_state()))
    assert all(isinstance(a, bool) for a in state["rows"]["rt"]["items"][0]["condition"]["active"])
    back = Core(space)
    back.load_state(state)
    assert back.variant == "listing" and back.alpha == 0.02 and back.next_id == core.next_id
    for name in ("rt", "lt"):
        a, b = core.rows[name], back.rows[name]
        assert (b.name, b.capacity, b.t_e, b.ids) == (a.name, a.capacity, a.t_e, a.ids)
        for x, y in zip(a.items, b.items, strict=True):
            assert (y.merge_count, y.last_iter, y.origin, y.protected, y.label, y.cell) == \
                   (x.merge_count, x.last_iter, x.origin, x.protected, x.label, x.cell)
            assert y.condition.type == x.condition.type
            np.testing.assert_array_equal(y.condition.active, x.condition.active)
            np.testing.assert_array_equal(y.condition.values, x.condition.values)
            assert (y.effect is None) == (x.effect is None)
            if x.effect is not None:
                np.testing.assert_array_equal(y.effect.values, x.effect.values)
    assert back.rows["rt"].items[0].protected and back.rows["rt"].items[1].label == "cell memory"
    assert back.rows["rt"].items[1].cell == 42
    for c in (core, back):
        ev = c.learn(rule(3.0), 6)
        assert ev["row"] == "rt" and ev["cluster"] == 4
        ev = c.learn(rule(3.0, obj_type=INTERNAL | LONGTERM), 6)
        assert ev["row"] == "lt"
    np.testing.assert_array_equal(back.rows["rt"].items[-1].condition.values,
                                  core.rows["rt"].items[-1].condition.values)


def test_state_written_before_labels_and_cells_loads(space):
    """Items stored without 'label' and 'cell' load as label '' and cell -1 (none)."""
    core = Core(space)
    core.learn(rule(8.0, label="x", cell=3), 1)
    state = core.to_state()
    for item in state["rows"]["rt"]["items"]:
        del item["label"], item["cell"]
    back = Core(space)
    back.load_state(state)
    mo = back.rows["rt"].items[0]
    assert mo.label == "" and mo.cell == -1
