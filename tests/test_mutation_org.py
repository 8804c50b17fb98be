"""The property space, symbols, rule language, action selection and decision pieces in
the cases the mutation run found untested (SPEC sections 3, 6, 8, 9)."""

import math
import re
import warnings

import numpy as np
import pytest

from org_agent.action import attention_change, dist_effect_to_velocity
from org_agent.decision import constraint_rule, internal_longterm, self_reflect
from org_agent.memory import Core
from org_agent.properties import (EXTERNAL, GAUSSIAN, INTERNAL, LONGTERM, REACTIVE, VESSEL, P, PropertySpace,
                                  is_derivative, prop_by_name, type_name)
from org_agent import rules
from org_agent.action import mean
from org_agent.rules import RuleError, check_rules, parse_rule, rule_text
from org_agent.symbols import active_groups
from org_agent.symbols import MemoryObject, PropertyObject, StimulusBatch
from schemas.scenario import Scenario

IRT = INTERNAL | REACTIVE
ILT = INTERNAL | LONGTERM


def _scenario(**org):
    return Scenario.model_validate({"sensing": {"t_physical_m": 3000.0, "t_virtual_m": 16000.0}, "org": org})


@pytest.fixture
def space():
    return PropertySpace.from_scenario(_scenario(), -40.0, 40.0)


@pytest.fixture(autouse=True)
def _fresh_rule_texts():
    """Rule texts are kept by content for the process (rules._TEXTS): a text printed
    before (by another test, or by mutmut's first run in the process it forks) would be
    found there and the printing under test never run. Each test here starts empty."""
    rules._TEXTS.clear()
    yield
    rules._TEXTS.clear()


# -- the property space --------------------------------------------------------------------


def test_property_ranges_by_hand(space):
    """SPEC section 3 and the choices in properties.py, for a 16 x 16 x 0.195 km area,
    s = 4.44 m/s x 90 s = 399.6 m, SE in [-40, 40] dB and the gain table's -9.3 .. 1.7 dB,
    150 iterations, 8 sonar depths 10 .. 150 m."""
    s = 399.6
    expect = {
        P.SIR: [(-49.3, 41.7)], P.DSIR: [(-1, 1)], P.PROB: [(0, 1)], P.DPROB: [(-1, 1)],
        P.SPECULATE: [(0, 1)], P.DSPECULATE: [(-1, 1)],
        P.POS: [(0, 16000), (0, 16000), (-195, 0)], P.DPOS: [(-2 * s, 2 * s)] * 3,
        P.DIST: [(0, 16000)], P.DDIST: [(s, s)], P.THETA: [(-180, 180)], P.DTHETA: [(0, 180)],
        P.ITER: [(0, 150)], P.DITER: [(0, 1)], P.RXSS: [(0, 1)], P.DRXSS: [(-1, 1)],
        P.NUM_OBJECTS: [(1, 15)], P.DNUM_OBJECTS: [(0, 5)], P.SNR_DEPTH: [(10, 150)],
    }
    for p, ranges in expect.items():
        c = PropertySpace.cols(p)
        assert space.lo[c].tolist() == pytest.approx([lo for lo, _ in ranges]), p.name
        assert space.hi[c].tolist() == pytest.approx([hi for _, hi in ranges]), p.name
    assert space.sigma[PropertySpace.cols(P.PROB)][0] == 5.0
    assert np.count_nonzero(space.sigma == 20.0) == PropertySpace.n_cols - 1
    assert np.all(space.mf == GAUSSIAN)
    assert space.step_m == pytest.approx(s) and space.t_physical == 3000.0 and space.t_virtual == 16000.0
    assert space.sweep_width == 6000.0  # default W = 2 T_physical


def test_property_space_options():
    """The listing's THETA' range is [0, 0]; NUM_OBJECTS widens to the attention width if
    that is above 15; a given sweep width is kept."""
    sp = PropertySpace.from_scenario(_scenario(variant="listing", num_objects=20), -40.0, 40.0, sweep_width=4500.0)
    c = PropertySpace.cols(P.DTHETA)
    assert (sp.lo[c][0], sp.hi[c][0]) == (0.0, 0.0)
    assert sp.hi[PropertySpace.cols(P.NUM_OBJECTS)][0] == 20.0
    assert sp.sweep_width == 4500.0


def test_type_names():
    assert type_name(EXTERNAL | REACTIVE) == "external reactive"
    assert type_name(INTERNAL | LONGTERM) == "internal longterm"
    assert type_name(EXTERNAL | REACTIVE | VESSEL) == "external reactive vessel"
    assert type_name(0) == "? ?"


def test_property_names_and_derivatives():
    assert prop_by_name("  DIST ") == P.DIST
    with pytest.raises(KeyError, match="speed"):
        prop_by_name("Speed")
    derivative = {P.DSIR, P.DPROB, P.DSPECULATE, P.DPOS, P.DDIST, P.DTHETA, P.DITER, P.DRXSS, P.DNUM_OBJECTS}
    assert {p for p in P if is_derivative(p)} == derivative


# -- symbols -----------------------------------------------------------------------------------


def test_property_object_get_copy_and_batch_rows():
    """get gives a float for a one-element property and a 3-vector for POS; a copy is
    independent; a batch row is the i-th symbol with the batch's type."""
    po = PropertyObject(EXTERNAL | REACTIVE).set(P.PROB, 0.7).set(P.POS, [1.0, 2.0, -3.0])
    assert type(po.get(P.PROB)) is float and po.get(P.PROB) == 0.7
    assert po.get(P.POS).tolist() == [1.0, 2.0, -3.0]
    cp = po.copy()
    cp.values[PropertySpace.cols(P.PROB)] = 0.1
    cp.active[P.DIST] = True
    assert cp.get(P.POS).tolist() == [1.0, 2.0, -3.0] and po.get(P.PROB) == 0.7 and not po.has(P.DIST)
    batch = StimulusBatch(EXTERNAL | REACTIVE, np.stack([po.active, cp.active]), np.stack([po.values, cp.values]))
    row = batch.row(1)
    assert row.type == EXTERNAL | REACTIVE and row.get(P.PROB) == pytest.approx(0.1) and row.has(P.DIST)
    row.values[:] = 0.0
    assert batch.values[1, PropertySpace.cols(P.PROB)][0] == pytest.approx(0.1)


# -- the rule language -------------------------------------------------------------------------


R = "IF prob IS 0.5 THEN ddist IS 0.5"


@pytest.mark.parametrize("head, default, expect", [
    ("internal external", EXTERNAL | REACTIVE, EXTERNAL | REACTIVE),
    ("external internal", EXTERNAL | REACTIVE, INTERNAL | REACTIVE),
    ("longterm reactive", EXTERNAL | REACTIVE, EXTERNAL | REACTIVE),
    ("rt", EXTERNAL | LONGTERM, EXTERNAL | REACTIVE),
    ("lt", EXTERNAL | REACTIVE, EXTERNAL | LONGTERM),
    ("reactive longterm", INTERNAL | REACTIVE, INTERNAL | LONGTERM),
    ("internal vessel", EXTERNAL | REACTIVE, EXTERNAL | REACTIVE | VESSEL),
])
def test_type_words_later_ones_win(space, head, default, expect):
    mo = parse_rule(f"{head}: {R}", space, default)
    assert mo.condition.type == expect and mo.effect.type == expect


def test_unknown_type_word_message(space):
    text = f"sideways: {R}"
    msg = (f"rule {text!r}: unknown type word 'sideways' (use external|internal, reactive|longterm "
           "and vessel)")
    with pytest.raises(RuleError, match=re.escape(msg)):
        parse_rule(text, space)


def test_values_named_distances_vectors_and_broadcast(space):
    """t_virtual = 16000, t_physical = 3000, sweep_width = W = 6000; 'x,y,z' for POS, one
    number for all three elements."""
    mo = parse_rule("IF dist IS t_virtual AND pos IS 100,200.5,-30 THEN ddist IS -1 AND dist IS t_physical "
                    "INTENT dprob IS -1 AND speculate IS sweep_width", space)
    assert mo.condition.get(P.DIST) == 16000.0
    assert mo.condition.get(P.POS).tolist() == [100.0, 200.5, -30.0]
    assert mo.effect.get(P.DIST) == 3000.0 and mo.effect.get(P.SPECULATE) == 6000.0
    assert parse_rule("IF pos IS 5 THEN ddist IS -1", space).condition.get(P.POS).tolist() == [5.0, 5.0, 5.0]
    text = "IF pos IS 1,2 THEN ddist IS -1"
    with pytest.raises(RuleError, match=re.escape(f"rule {text!r}: property pos takes 3 numbers, got 2")):
        parse_rule(text, space)


def test_normalised_effects_are_checked_in_then_and_intent(space):
    """A derivative effect is normalised to [-1, 1]: 1 is allowed, 1.5 is not, in THEN and in
    INTENT; a condition value is a plain number."""
    assert parse_rule("IF prob IS 1 THEN ddist IS 1", space).effect.get(P.DDIST) == 1.0
    for text in ("IF prob IS 1 THEN ddist IS 1.5", "IF prob IS 1 THEN ddist IS 1 INTENT dprob IS -3"):
        with pytest.raises(RuleError, match=re.escape(f"rule {text!r}: the effect on")):
            parse_rule(text, space)
    assert parse_rule("IF dsir IS 3 THEN ddist IS 1", space).condition.get(P.DSIR) == 3.0


def test_bad_value_messages_name_the_rule_and_the_choices(space):
    for text in ("IF prob IS huge THEN ddist IS 1", "IF prob IS 1 THEN ddist IS huge",
                 "IF prob IS 1 THEN ddist IS 1 INTENT dprob IS huge"):
        msg = (f"rule {text!r}: 'huge' is not a set (large_neg, medium_neg, small_neg, zero, small_pos, "
               "medium_pos, large_pos), a number, t_physical, t_virtual, sweep_width or sir_reach")
        with pytest.raises(RuleError, match=re.escape(msg)):
            parse_rule(text, space)


@pytest.mark.parametrize("text, part", [
    ("IF speed IS 1 THEN ddist IS 1", "IF"),
    ("IF prob IS 1 THEN speed IS 1", "THEN"),
    ("IF prob IS 1 THEN ddist IS 1 INTENT speed IS 1", "INTENT"),
])
def test_unknown_property_message(space, text, part):
    with pytest.raises(RuleError, match=re.escape(f"rule {text!r}: unknown property 'speed'; known: sir, dsir, "
                                                  "prob, dprob, speculate")):
        parse_rule(text, space)


@pytest.mark.parametrize("text, part, near", [
    ("IF prob large_pos AND dist IS 3 THEN ddist IS -1", "IF", "prob large_pos AND"),
    ("IF prob IS THEN ddist IS -1", "IF", "prob IS"),
    ("IF prob IS 1 THEN ddist -1", "THEN", "ddist -1"),
    ("IF prob IS 1 THEN ddist IS -1 INTENT dprob large_neg AND", "INTENT", "dprob large_neg AND"),
])
def test_clause_messages(space, text, part, near):
    msg = f"rule {text!r}: expected '<property> IS <value>' in the {part} part near {near!r}"
    with pytest.raises(RuleError, match=re.escape(msg)):
        parse_rule(text, space)


def test_structure_messages(space):
    cases = {
        "IF prob IS 1 OR dist IS 3 THEN ddist IS -1": "expected AND in the IF part, got 'OR'",
        "IF THEN ddist IS -1": "the IF part is empty",
        "WHEN prob IS 1 THEN ddist IS -1": "a rule starts with IF",
        "IF prob IS 1 INTENT dprob IS -1 THEN ddist IS -1": "INTENT comes after THEN",
    }
    for text, what in cases.items():
        with pytest.raises(RuleError, match=re.escape(f"rule {text!r}: {what}")):
            parse_rule(text, space)


def test_origin_and_label(space):
    """A rule's label is its text; an instinct alias is labelled by its lower-case name."""
    mo = parse_rule("  IF prob IS 1 THEN ddist IS -1  ", space)
    assert mo.origin == "rule" and mo.label == "IF prob IS 1 THEN ddist IS -1"
    alias = parse_rule("INSTINCT3", space, origin="instinct")
    assert alias.label == "instinct3" and alias.origin == "instinct"


@pytest.mark.parametrize("text, printed", [
    ("internal longterm: IF num_objects IS 5 THEN dnum_objects IS small_pos INTENT dprob IS -0.25",
     "internal longterm: IF num_objects IS 5 THEN dnum_objects IS 0.25 INTENT dprob IS -0.25"),
    ("vessel: IF dist IS 0 THEN ddist IS large_pos", "external reactive vessel: IF dist IS 0 THEN ddist IS 1"),
    ("IF prob IS 0.5 THEN dprob IS -1", "external reactive: IF prob IS 0.5 THEN dprob IS -1"),
    ("lt: IF prob IS 0.5 AND dist IS 3000 THEN ddist IS -1 AND dnum_objects IS 0.5",
     "external longterm: IF prob IS 0.5 AND dist IS 3000 THEN ddist IS -1 AND dnum_objects IS 0.5"),
    ("IF pos IS 100,200.5,-30 THEN ddist IS -1 INTENT dprob IS -1 AND dsir IS 0.5",
     "external reactive: IF pos IS 100,200.5,-30 THEN ddist IS -1 INTENT dsir IS 0.5 AND dprob IS -1"),
])
def test_rule_text_exactly(space, text, printed):
    assert rule_text(parse_rule(text, space)) == printed


def test_rule_text_of_a_memory_without_effect():
    c = PropertyObject(IRT).set(P.NUM_OBJECTS, 8.0)
    assert rule_text(MemoryObject(c, None)) == "internal reactive: IF num_objects IS 8"
    assert rule_text(MemoryObject(c, PropertyObject(IRT))) == "internal reactive: IF num_objects IS 8"


def test_rule_text_follows_the_rule_as_it_changes(space):
    """Rule texts are kept by content: a rule whose values, active properties or type
    change in place (a merge) prints its new text, and printing it again gives the same."""
    mo = parse_rule("IF prob IS 0.5 THEN ddist IS -1", space)
    assert rule_text(mo) == "external reactive: IF prob IS 0.5 THEN ddist IS -1"
    mo.condition.set(P.PROB, 0.75)
    assert rule_text(mo) == "external reactive: IF prob IS 0.75 THEN ddist IS -1"
    mo.effect.set(P.DDIST, -0.5)
    assert rule_text(mo) == "external reactive: IF prob IS 0.75 THEN ddist IS -0.5"
    mo.condition.set(P.DIST, 3000.0)
    assert rule_text(mo) == "external reactive: IF prob IS 0.75 AND dist IS 3000 THEN ddist IS -0.5"
    mo.condition.type = IRT
    assert rule_text(mo) == "internal reactive: IF prob IS 0.75 AND dist IS 3000 THEN ddist IS -0.5"
    mo.condition.set(P.DDIST, 0.0)
    assert rule_text(MemoryObject(mo.condition, None)) == \
        "internal reactive: IF prob IS 0.75 AND dist IS 3000 AND ddist IS 0"
    assert rule_text(mo) == "internal reactive: IF prob IS 0.75 AND dist IS 3000 AND ddist IS 0 THEN ddist IS -0.5"
    assert rule_text(parse_rule("IF prob IS 0.5 THEN ddist IS -1", space)) == \
        "external reactive: IF prob IS 0.5 THEN ddist IS -1"


def test_check_rules_names_the_field_and_index(space):
    sc = _scenario(longterm_rules=["IF prob IS large_pos THEN ddist IS large_neg", "IF prb IS 1 THEN ddist IS 1"])
    check_rules(_scenario(), space)  # the defaults parse
    with pytest.raises(RuleError, match=re.escape("scenario custom: org.longterm_rules[1]: rule 'IF prb IS 1")):
        check_rules(sc, space)
    sc = _scenario(instincts=["instinct3", "IF prob IS 1 THEN ddist IS 9"])
    with pytest.raises(RuleError, match=re.escape("s.toml: org.instincts[1]: rule 'IF prob IS 1 THEN ddist IS 9'")):
        check_rules(sc, space, where="s.toml")
    sc = _scenario(idle_longterm_rules=["IF prob IS large_pos THEN ddist IS -2"])
    with pytest.raises(RuleError, match=re.escape("org.idle_longterm_rules[0]: rule 'IF prob IS large_pos THEN")):
        check_rules(sc, space)
    sc = _scenario(separation_rules=["vessel: IF dist IS far THEN ddist IS 1"])
    with pytest.raises(RuleError, match=re.escape("org.separation_rules[0]: rule 'vessel: IF dist IS far")):
        check_rules(sc, space)


# -- action selection -------------------------------------------------------------------------


def test_dist_effect_at_and_near_the_vessel(space):
    """Toward a stimulus 0.6 m east, LARGE_NEG is a full step s east; a stimulus at the
    vessel itself has no direction: no velocity. The vessel may be given as (x, y, z) and
    DIST' as the (W, 1) column of a reaction."""
    s = space.range_hi(P.DDIST)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no 0/0, no uninitialised output
        v = dist_effect_to_velocity(space, (100.0, 100.0, 0.0), np.array([[100.6, 100.0, -30.0], [100.0, 100.0, -30.0],
                                                                        [100.0, 90.0, -30.0]]),
                                    np.array([[-1.0], [-1.0], [0.5]]))
    assert v.shape == (3, 2)
    assert v[0] == pytest.approx([s, 0.0])
    assert v[1].tolist() == [0.0, 0.0]
    assert v[2] == pytest.approx([0.0, 0.5 * s])  # away from a stimulus to the south


def test_attention_change_by_hand(space):
    """N' scaled by hi(NUM_OBJECTS') = 5, rounded, kept in [1, 15]."""
    assert attention_change(space, 10, 0.25) == 11  # 10 + 1.25
    assert attention_change(space, 10, -0.45) == 8  # 10 - 2.25
    assert attention_change(space, 14, 1.0) == 15  # 19, capped
    assert attention_change(space, 2, -1.0) == 1  # -3, floored


# -- decision ---------------------------------------------------------------------------------


def test_self_reflection_ignores_a_reaction_without_a_velocity(space):
    """An internal rule on the intended change whose effect is not POS' (an intent only):
    it fires, but predicts no velocity, so the intended velocity goes unchanged."""
    core = Core(space)
    cond = PropertyObject(IRT).set(P.DPOS, [400.0, -400.0, 0.0])
    core.learn(MemoryObject(cond, PropertyObject(IRT).set(P.DPROB, -0.25)), 1)
    v_prev, intended = np.array([0.0, 400.0]), np.array([400.0, 0.0])
    r = core.react(PropertyObject(IRT).set(P.DPOS, [400.0, -400.0, 0.0]).as_batch())
    assert r.indicator[0] == pytest.approx(1.0)
    req, pred = self_reflect(core, intended, v_prev)
    assert pred is None and req.tolist() == [400.0, 0.0]


def test_internal_instincts_react_to_the_state(space):
    """An INTERNAL|LT rule 'num_objects IS 10 -> dnum_objects IS 0.5': the state with
    N = 10 matches it exactly (m = 1, effect 0.5) whatever the state object's own type;
    N = 15 is far (m = exp(-20 (5/9)^2) > 0), a state with no common property gets None."""
    core = Core(space)
    core.learn(MemoryObject(PropertyObject(ILT).set(P.NUM_OBJECTS, 10.0),
                            PropertyObject(ILT).set(P.DNUM_OBJECTS, 0.5)), 1)
    state = PropertyObject(EXTERNAL | REACTIVE).set(P.NUM_OBJECTS, 10.0)
    r = internal_longterm(core, state)
    assert r is not None and r.indicator[0] == pytest.approx(1.0)
    assert r.effect(P.DNUM_OBJECTS)[0][0, 0] == pytest.approx(0.5)
    assert state.type == EXTERNAL | REACTIVE
    far = internal_longterm(core, PropertyObject(IRT).set(P.NUM_OBJECTS, 15.0))
    assert far is not None and far.indicator[0] == pytest.approx(math.exp(-20 * (5 / 9) ** 2))
    assert internal_longterm(core, PropertyObject(IRT).set(P.SNR_DEPTH, 30.0)) is None
    assert internal_longterm(Core(space), state) is None


def test_constraint_rule_tolerance_and_origin():
    """The filter taught something when the actual change differs from the intended one by
    more than tol (1e-6 m by default): a 0.5 m correction counts; identical non-zero changes
    do not; a difference of exactly tol does not."""
    v_prev = np.array([0.0, 400.0])
    mo = constraint_rule([400.0, 0.0], v_prev, [400.0, 0.5])
    assert mo is not None and mo.origin == "constraint"
    assert mo.condition.get(P.DPOS).tolist() == [400.0, -400.0, 0.0]
    assert mo.effect.get(P.DPOS).tolist() == [400.0, -399.5, 0.0]
    assert constraint_rule([160.0, 240.0], v_prev, [160.0, 240.0]) is None
    assert constraint_rule([400.0, 0.0], v_prev, [400.0, 0.5], tol=0.5) is None


def test_rule_texts_are_kept_by_content_and_the_store_starts_over_when_full(monkeypatch, space):
    """The same content prints once (the same string object again); a full store is
    emptied and refilled, and every text stays right."""
    monkeypatch.setattr(rules, "_TEXTS_MAX", 3)
    texts = {f"IF prob IS 0.{k} THEN ddist IS -1": f"external reactive: IF prob IS 0.{k} THEN ddist IS -1"
             for k in range(1, 6)}
    mos = {t: parse_rule(t, space) for t in texts}
    first = rule_text(mos["IF prob IS 0.1 THEN ddist IS -1"])
    assert rule_text(mos["IF prob IS 0.1 THEN ddist IS -1"]) is first and len(rules._TEXTS) == 1
    sizes = []
    for t, printed in texts.items():
        assert rule_text(mos[t]) == printed
        sizes.append(len(rules._TEXTS))
    assert sizes == [1, 2, 3, 1, 2]  # the fourth new text found the store full: emptied, then kept


def test_a_range_multiple_and_a_colon_in_a_value_are_read_as_written(space):
    """'0*t_physical' is a factor >= 0 (zero allowed); with two stars the factor is all
    before the last one ('2*3' is not a number); a colon inside the rule's values is not
    a type prefix: the value is what is wrong, and the error says so."""
    mo = parse_rule("IF dist IS 0*t_physical THEN ddist IS -1", space)
    assert mo.condition.get(P.DIST) == 0.0
    with pytest.raises(RuleError, match=re.escape("the factor '2*3' is not a number")):
        parse_rule("IF dist IS 2*3*t_physical THEN ddist IS -1", space)
    with pytest.raises(RuleError, match=re.escape("'0:5' is not a set")):
        parse_rule("IF prob IS 0:5 THEN ddist IS -1", space)
    with pytest.raises(RuleError, match=re.escape("'0:5' is not a set")):
        parse_rule("lt: IF prob IS 0:5 THEN ddist IS -1", space)


def test_active_groups_of_two_rows_none_and_one():
    """Rows grouped by active set, in the order of the set's bit key: two rows with
    different sets are two groups; no rows is one empty group of the width's mask."""
    a = np.array([[True, False, True], [False, True, False]])
    g = active_groups(a)
    assert [r.tolist() for r, _ in g] == [[1], [0]]  # keys 2 (row 1) and 5 (row 0)
    assert [m.tolist() for _, m in g] == [[False, True, False], [True, False, True]]
    (rows, m), = active_groups(np.zeros((0, 3), dtype=bool))
    assert rows is None and m.dtype == bool and m.tolist() == [False, False, False]
    (rows, m), = active_groups(np.array([[True, False, True]] * 2))
    assert rows is None and m.tolist() == [True, False, True]


def test_mean_of_integers_along_an_axis():
    """The wrapper-free mean falls back to numpy's for arrays that are not float64."""
    assert mean(np.array([[1, 2], [3, 5]]), axis=0).tolist() == [2.0, 3.5]
    assert mean(np.array([[1.0, 2.0], [3.0, 5.0]]), axis=0).tolist() == [2.0, 3.5]
    assert mean(np.array([1, 2, 6])) == 3.0
    assert mean(np.array([[1.0, 2.0], [3.0, 6.0]])) == 3.0  # no axis: over every element
