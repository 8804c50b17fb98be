"""Speculation: scores, adoption, experiments, and that the real vessel never moves."""

import copy

import numpy as np
import pytest

from org_agent.factory import make_org
from org_agent.properties import INTERNAL, REACTIVE, P
from org_agent.speculation import (Experiment, SpecJob, SpecResult, make_experiments, param_known, run_alternate,
                                   speculate)
from org_agent.sensing import stimulus_batch
from org_agent.symbols import MemoryObject, PropertyObject
from world.scenarios import load_scenario
from world.world import World


@pytest.fixture
def setup():
    sc = load_scenario("paper-fig15")
    w = World(sc)
    org = make_org(sc, w, "v0")
    for _ in range(5):
        d = org.decide(w.sense("v0"))
        org.observe(w.step({"v0": d.move})["v0"])
    return sc, w, org


def test_score_is_the_total_reduction_over_n_steps(setup):
    sc, w, org = setup
    snap = w.snapshot()
    job = SpecJob(org.to_state(), snap, Experiment("none"), 3, "v0", "map")
    res = run_alternate(job, sc, w.table)
    # the same three steps by hand on a copy of the world and of the ORG
    w2 = World(sc, w.table)
    w2.restore(snap)
    o2 = make_org(sc, w2, "v0")
    o2.load_state(copy.deepcopy(org.to_state()))
    p0 = w2.p_global.copy()
    for _ in range(3):
        d = o2.decide(w2.sense("v0"))
        o2.observe(w2.step({"v0": d.move})["v0"])
    assert res.score == pytest.approx(float((p0 - w2.p_global).sum()), rel=1e-12)
    assert res.score > 0


def test_speculation_never_moves_the_real_vessel(setup):
    sc, w, org = setup
    before = (w.p_global.copy(), dict(w.vessels), w.iteration)
    runner = lambda jobs: [run_alternate(j, sc, w.table) for j in jobs]  # noqa: E731
    entry = speculate(org, w.snapshot(), "map", runner)
    assert len(entry["scores"]) == 1 + len(entry["experiments"])
    np.testing.assert_array_equal(w.p_global, before[0])
    assert w.vessels == before[1] and w.iteration == before[2]


def _fixed_runner(scores, org):
    def run(jobs):
        out = []
        for j, s in zip(jobs, scores):
            k = copy.deepcopy(org.knowledge())
            k["num_objects"] = 3 if j.experiment.kind == "param" else k["num_objects"]
            out.append(SpecResult(s, k, j.experiment))
        return out

    return run


def _rule_wins_runner(org, w, kinds=None):
    """A runner in which the rule alternate wins (20 against 10): its clone learns the
    rule, as run_alternate does; ``kinds`` collects each call's job kinds."""
    from org_agent.memory import _mo_from_state

    def run(jobs):
        if kinds is not None:
            kinds.append([j.experiment.kind for j in jobs])
        out = []
        for j in jobs:
            if j.experiment.kind == "rule":
                alt = copy.deepcopy(org)
                alt.core.learn(_mo_from_state(j.experiment.rule), w.iteration)
                out.append(SpecResult(20.0, alt.knowledge(), j.experiment))
            else:
                out.append(SpecResult(10.0, copy.deepcopy(org.knowledge()), j.experiment))
        return out

    return run


def test_adopts_only_a_better_alternate(setup):
    sc, w, org = setup
    n0 = org.num_objects
    entry = speculate(org, w.snapshot(), "map", _fixed_runner([5.0, 1.0, 2.0], org))
    assert entry["adopted"] is None and org.num_objects == n0 and org.alternates_adopted == 0
    exps = make_experiments(org, 10)
    assert [e.kind for e in exps] == ["param", "rule"]


def test_adopting_a_parameter_learns_an_internal_rule(setup):
    """Speculation.m's rule on adopting a parameter: condition NUM_OBJECTS = the value won,
    effect PROB' = SMALL_NEG (-0.25), both INTERNAL | REACTIVE, learned at the snapshot's
    iteration; each adoption counts."""
    sc, w, org = setup
    snap = w.snapshot()
    entry = speculate(org, snap, "map", _fixed_runner([1.0, 5.0, 2.0], org))
    assert entry["adopted"] == 1 and org.alternates_adopted == 1
    value = entry["experiments"][0]["value"]
    assert org.num_objects == int(value)
    rules = [mo for mo in org.core.rows["rt"].items if mo.condition.type == INTERNAL | REACTIVE
             and mo.condition.has(P.NUM_OBJECTS)]
    assert rules and rules[-1].effect.get(P.DPROB) == pytest.approx(-0.25)
    rule = rules[-1]
    assert rule.condition.get(P.NUM_OBJECTS) == pytest.approx(value)
    assert rule.effect.type == INTERNAL | REACTIVE and rule.origin == "speculation"
    assert rule.last_iter == snap.iteration
    speculate(org, snap, "map", _fixed_runner([1.0, 5.0, 2.0], org))
    assert org.alternates_adopted == 2


def test_experiments_are_new_and_seeded(setup):
    sc, w, org = setup
    a = make_experiments(copy.deepcopy(org), 20)
    b = make_experiments(copy.deepcopy(org), 20)
    assert [e.to_dict() for e in a] == [e.to_dict() for e in b]
    param = [e for e in a if e.kind == "param"][0]
    assert 1 <= param.value <= 15 and param.value != org.num_objects
    # a value that won before is known to REACT through the internal rule it left, and
    # is not drawn again from the same stream (Speculation.m's "tried before")
    assert not param_known(org, param.value)
    org2 = copy.deepcopy(org)
    cond = PropertyObject(INTERNAL | REACTIVE).set(P.NUM_OBJECTS, param.value)
    org2.core.learn(MemoryObject(cond, PropertyObject(INTERNAL | REACTIVE).set(P.DPROB, -0.25)), 10)
    assert param_known(org2, param.value)
    again = [e for e in make_experiments(org2, 20) if e.kind == "param"]
    assert again and again[0].value != param.value
    rule = [e for e in a if e.kind == "rule"][0]
    from org_agent.memory import _mo_from_state

    mo = _mo_from_state(rule.rule)
    assert len(mo.condition.props()) == 2 and -1 <= mo.effect.get(P.DDIST) <= 1
    known = org.core.react(mo.condition.as_batch()).indicator
    assert known.size == 0 or known[0] < org.core.rows["rt"].t_e


def test_never_adopts_within_the_margin(setup):
    """Adopted only if score > base (1 + margin) + margin_abs: by hand at base 10 with the
    defaults (20 %, 3 cells of P_ND), the bar is 15; at 5 % it would be 13.5."""
    sc, w, org = setup
    assert sc.speculation.margin == 0.2 and sc.speculation.margin_abs == 3.0
    for alt, adopted in ((12.05, None), (15.0, None), (15.0001, 1)):
        o = copy.deepcopy(org)
        entry = speculate(o, w.snapshot(), "map", _fixed_runner([10.0, alt, 1.0], o))
        assert entry["needed"] == pytest.approx(15.0)
        assert entry["adopted"] == adopted, alt
        assert o.alternates_adopted == (0 if adopted is None else 1)
    o = copy.deepcopy(org)
    o.scenario = sc.model_copy(deep=True)
    o.scenario.speculation.margin = 0.05
    entry = speculate(o, w.snapshot(), "map", _fixed_runner([10.0, 13.5001, 1.0], o))
    assert entry["needed"] == pytest.approx(13.5) and entry["adopted"] == 1


def test_a_vessel_in_searched_water_does_not_adopt_a_few_cells_gain(setup):
    """Two adoptions of the runs they cost (docs/notes-search.md section 26): random-59's
    first, base 0.43 against 0.58, and random-45's last, 0.0 against 2.16. Their bars with
    the defaults are 0.43 x 1.2 + 3 = 3.516 and 3.0, so neither is adopted (with the old
    0.05 both were)."""
    sc, w, org = setup
    for base, alt, bar in ((0.43, 0.58, 3.516), (0.0, 2.16, 3.0)):
        o = copy.deepcopy(org)
        entry = speculate(o, w.snapshot(), "map", _fixed_runner([base, alt, alt], o))
        assert entry["needed"] == pytest.approx(bar)
        assert entry["adopted"] is None and o.alternates_adopted == 0


def test_an_adopted_rule_experiment_is_in_the_rule_base_and_fires_later(setup):
    """The rule alternate wins: the ORG takes its knowledge, the random rule stands in its
    memory, and in later decisions it reacts to stimuli (non-zero firing strength)."""
    sc, w, org = setup
    from org_agent.memory import _mo_from_state

    entry = speculate(org, w.snapshot(), "map", _rule_wins_runner(org, w))
    k = entry["adopted"]
    assert entry["experiments"][k - 1]["kind"] == "rule"
    new = [(cid, mo) for cid, mo in zip(org.core.rows["rt"].ids, org.core.rows["rt"].items)
           if mo.origin == "speculation"]
    assert len(new) == 1
    cid, mo = new[0]
    assert np.allclose(mo.condition.values, _mo_from_state(entry["experiments"][k - 1]["rule"]).condition.values)
    fired = 0.0
    for _ in range(10):
        d = org.decide(w.sense("v0"))
        org.observe(w.step({"v0": d.move})["v0"])
        if cid in d.rule_ids:
            fired = max(fired, float(np.max(d.winner_strengths[:, d.rule_ids.index(cid)], initial=0.0)))
        r = org.core.react(stimulus_batch(w.sense("v0")))
        if cid in r.cluster_ids:
            fired = max(fired, float(r.strengths[:, r.cluster_ids.index(cid)].max()))
    assert fired > 0.0


def test_a_modify_experiment_moves_one_condition_of_one_existing_rule(setup):
    """speculation.modify_rules: the experiment names an existing external rule by its
    cluster id; its effect is that rule's, exactly one property's condition differs, by at
    most a quarter of the property's range and within it, and REACT tells it apart from
    the rule it came from (membership below T_e). The alternate run uses it in its place."""
    sc, w, org = setup
    from org_agent.memory import _mo_from_state

    sc = sc.model_copy(deep=True)
    sc.speculation.modify_rules, sc.speculation.new_rules, sc.speculation.param_experiments = True, False, False
    org.scenario = sc
    exps = make_experiments(org, 10)
    assert exps and all(e.kind == "modify" for e in exps)
    row = org.core.rows["rt"]
    space = org.space
    for e in exps:
        orig = row.items[row.ids.index(int(e.value))]
        new = _mo_from_state(e.rule)
        assert np.array_equal(new.effect.values, orig.effect.values)
        diff = np.flatnonzero(~np.isclose(new.condition.values, orig.condition.values))
        props = {p for p in orig.condition.props() if np.any(np.isin(np.arange(space.cols(p).start, space.cols(p).stop), diff))}
        assert len(props) == 1
        p = props.pop()
        c = space.cols(p)
        step = np.abs(new.condition.values[c] - orig.condition.values[c])
        assert np.all(step <= 0.25 * (space.hi[c] - space.lo[c]) + 1e-12)
        assert np.all((new.condition.values[c] >= space.lo[c]) & (new.condition.values[c] <= space.hi[c]))
        m = org.core.memberships(new.condition.as_batch(), row, effect_only=False)[0][0, row.ids.index(int(e.value))]
        assert m < row.t_e
    # the alternate (no steps: its knowledge as it starts) holds the modified rule in the
    # slot of the original, and everything else as it was
    e = exps[0]
    res = run_alternate(SpecJob(org.to_state(), w.snapshot(), e, 0, "v0", "map"), sc, w.table)
    rt = res.knowledge["core"]["rows"]["rt"]
    assert rt["ids"] == row.ids
    k = row.ids.index(int(e.value))
    assert np.allclose(rt["items"][k]["condition"]["values"], _mo_from_state(e.rule).condition.values)
    assert not np.allclose(rt["items"][k]["condition"]["values"], row.items[k].condition.values)
    for j, mo in enumerate(row.items):
        if j != k:
            assert np.allclose(rt["items"][j]["condition"]["values"], mo.condition.values)


def test_a_speculation_is_counted_and_an_adoption_leaves_its_events(setup):
    """What the run folder reports of a speculation: every one counts in ``speculations``
    (summary.json), its entry names the iteration and the scores, the unchanged ORG is
    the first job (kind ``none``), and an adoption adds one ``adopted`` event to the
    history for each slot whose cluster changed (here the one new rule)."""
    sc, w, org = setup
    kinds = []
    n0, h0 = org.speculations, len(org.core.history)
    snap = w.snapshot()
    entry = speculate(org, snap, "map", _fixed_runner([5.0, 1.0, 2.0], org))
    assert org.speculations == n0 + 1
    assert entry["iteration"] == snap.iteration and entry["scores"] == [5.0, 1.0, 2.0]
    assert entry["adopted"] is None and len(org.core.history) == h0
    entry = speculate(org, snap, "map", _rule_wins_runner(org, w, kinds))
    assert org.speculations == n0 + 2 and kinds[0][0] == "none"
    assert entry["scores"][0] == 10.0 and entry["adopted"] is not None
    rt = org.core.rows["rt"]
    new = [j for j, mo in enumerate(rt.items) if mo.origin == "speculation"]
    ev = [e for e in org.core.history[h0:] if e["event"] == "adopted"]
    assert len(new) == 1
    assert [(e["row"], e["slot"], e["cluster"]) for e in ev] == [("rt", new[0], rt.ids[new[0]])]
    assert ev[0]["iteration"] == snap.iteration and ev[0]["origin"] == "speculation"
    assert ev[0]["m"] == 0.0 and ev[0]["t_e"] == round(rt.t_e, 6) and entry["vessel"] == org.vessel_id


def test_the_speculation_entry_says_why_it_skipped_and_what_the_alternates_cost(setup):
    """speculation.jsonl: with no experiment to try the entry says so and has no scores;
    otherwise it carries each alternate's CPU seconds to the microsecond."""
    sc, w, org = setup
    o = copy.deepcopy(org)
    o.scenario = sc.model_copy(deep=True)
    o.scenario.speculation.param_experiments = o.scenario.speculation.new_rules = False
    entry = speculate(o, w.snapshot(), "map", _fixed_runner([1.0], o))
    assert entry["skipped"] == "no new experiment" and entry["scores"] == [] and entry["adopted"] is None
    assert o.speculations == org.speculations

    def timed(jobs):
        return [SpecResult(1.0, copy.deepcopy(org.knowledge()), j.experiment, cpu_s=0.1234567 * (k + 1))
                for k, j in enumerate(jobs)]

    entry = speculate(copy.deepcopy(org), w.snapshot(), "map", timed)
    assert entry["alternates_cpu_s"] == [0.123457, 0.246913, 0.37037]
