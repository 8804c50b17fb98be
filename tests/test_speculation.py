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
from schemas.codec import encode
from world.scenarios import load_scenario
from world.world import World


@pytest.fixture
def setup():
    sc = load_scenario("paper-fig15")
    sc.speculation.depth_experiments = False  # the param and rule kinds (the depth's: test_depth_experiments)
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
                mo = _mo_from_state(j.experiment.rule)
                mo.protected = True  # as run_alternate holds it
                alt.core.learn(mo, w.iteration)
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
        props = {p for p in orig.condition.props()
                 if np.any(np.isin(np.arange(space.cols(p).start, space.cols(p).stop), diff))}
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


# -- one alternate, by hand (run_alternate) and the experiments' draws (make_experiments) --

def _by_hand(sc, table, snap, state, vid, steps, sharing, num_objects=None, rule=None):
    """An alternate as section VII.C defines it, step by step: the world restored from the
    snapshot, the ORG from its state with the experiment applied, N decisions and steps;
    (P_ND cleared on the vessel's own map, its (x, y) after each step, the ORG)."""
    from org_agent.factory import org_from_state

    w2 = World(sc, table, sharing=sharing, reset=False)
    w2.restore(snap)
    w2.active = [vid]
    o2 = org_from_state(sc, w2, copy.deepcopy(state))
    if num_objects is not None:
        o2.num_objects = num_objects
    if rule is not None:
        rule.protected = True  # the experiment is held for the whole alternate
        o2.core.learn(rule, snap.iteration)
    own = w2.p_view[vid] if sharing == "none" else w2.p_global
    p0 = own.copy()
    path = []
    for _ in range(steps):
        d = o2.decide(w2.sense(vid))
        st = w2.step({vid: d.move})[vid]
        o2.observe(st)
        path.append(tuple(st.position[:2]))
    return float((p0 - own).sum()), path, o2


def test_a_param_and_a_rule_alternate_are_the_org_with_its_experiment(setup):
    from org_agent.memory import _mo_from_state

    sc, w, org = setup
    snap, state = w.snapshot(), org.to_state()
    exps = make_experiments(org, 10)
    param, rule = [e for e in exps if e.kind == "param"][0], [e for e in exps if e.kind == "rule"][0]
    for e in (param, rule):
        res = run_alternate(SpecJob(state, snap, e, 4, "v0", "map"), sc, w.table)
        kw = {"num_objects": int(e.value)} if e.kind == "param" else {"rule": _mo_from_state(e.rule)}
        score, path, o2 = _by_hand(sc, w.table, snap, state, "v0", 4, "map", **kw)
        assert res.score == pytest.approx(score, rel=1e-12) and res.score > 0
        assert [tuple(p) for p in res.path] == path and len(path) == 4
        assert res.experiment is e
        assert encode(res.knowledge) == encode(o2.knowledge())  # everything it learned on the way
        assert res.knowledge["num_objects"] == (int(param.value) if e is param else org.num_objects)
    # the rule alternate's rule base holds the experiment's rule, learned at the snapshot's iteration
    rt = res.knowledge["core"]["rows"]["rt"]
    new = _mo_from_state(rule.rule)
    held = [it for it in rt["items"] if np.allclose(it["condition"]["values"], new.condition.values)
            and it["effect"] is not None and np.allclose(it["effect"]["values"], new.effect.values)]
    assert len(held) == 1 and held[0]["last_iter"] == snap.iteration and held[0]["origin"] == "speculation"
    assert held[0]["protected"]
    assert org.num_objects != int(param.value)  # and the ORG that asked is as it was


def test_an_alternate_without_sharing_scores_its_own_map():
    """Sharing ``none``: the score is the P_ND cleared on the vessel's own map, which a
    partner's pings do not touch; with two vessels that differs from the global map's."""
    from world.fleet import with_vessels

    sc = with_vessels(load_scenario("paper-fig15"), 2)
    w = World(sc, sharing="none")
    orgs = {v: make_org(sc, w, v) for v in w.vessel_ids}
    for _ in range(6):
        states = w.step({v: o.decide(w.sense(v)).move for v, o in orgs.items()})
        for v, o in orgs.items():
            o.observe(states[v])
    snap, state = w.snapshot(), orgs["v1"].to_state()
    res = run_alternate(SpecJob(state, snap, Experiment("none"), 3, "v1", "none"), sc, w.table)
    score, path, _ = _by_hand(sc, w.table, snap, state, "v1", 3, "none")
    assert res.score == pytest.approx(score, rel=1e-12) and [tuple(p) for p in res.path] == path
    g, gpath, _ = _by_hand(sc, w.table, snap, state, "v1", 3, "map")  # the same steps scored on the global map
    assert abs(res.score - g) > 1e-6 * max(1.0, abs(g))


def test_an_alternate_reports_its_wall_and_cpu_time(setup):
    import time

    sc, w, org = setup
    t0, c0 = time.perf_counter(), time.process_time()
    res = run_alternate(SpecJob(org.to_state(), w.snapshot(), Experiment("none"), 2, "v0", "map"), sc, w.table)
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    assert 0 < res.wall_s <= wall and 0 < res.cpu_s <= cpu + 1e-6


def test_with_fewer_alternates_than_kinds_the_kinds_take_turns(setup):
    """One alternate and three kinds: speculation k (iteration k x interval) tries kind
    k mod 3 in the order param, rule, modify."""
    sc, w, org = setup
    sc = sc.model_copy(deep=True)
    sc.speculation.alternates = 1
    sc.speculation.param_experiments = sc.speculation.new_rules = sc.speculation.modify_rules = True
    org.scenario = sc
    every = sc.speculation.interval
    kinds = [[e.kind for e in make_experiments(org, k * every)] for k in range(7)]
    assert kinds == [["param"], ["rule"], ["modify"], ["param"], ["rule"], ["modify"], ["param"]]


def test_parameter_values_cover_their_range_and_no_more(setup):
    """NUM_OBJECTS is drawn uniformly from its whole range [1, 15] (the ORG's own value
    excluded): over 300 speculations every value but the ORG's is drawn, none outside."""
    sc, w, org = setup
    sc = sc.model_copy(deep=True)
    sc.speculation.alternates, sc.speculation.new_rules = 1, False
    org.scenario = sc
    values = {e.value for k in range(300) for e in make_experiments(org, k)}
    assert values == {float(v) for v in range(1, 16)} - {float(org.num_objects)}


def test_a_rule_react_knows_is_not_tried_and_a_new_one_is(setup, monkeypatch):
    """Speculation.m discards a new rule a rule already reacts to: here the instinct's own
    condition (membership 1 to it), drawn every time, gives no rule experiment; a condition
    far from every rule gives one."""
    import org_agent.speculation as S

    sc, w, org = setup
    rt = org.core.rows["rt"]
    inst = [mo for mo in rt.items if mo.label == "instinct3"][0]
    assert org.core.react(inst.condition.as_batch()).indicator[0] >= rt.t_e  # known, by Eq. 2
    known = MemoryObject(inst.condition.copy(), inst.effect.copy(), origin="speculation")
    monkeypatch.setattr(S, "_random_rule", lambda space, rng: known)
    assert [e.kind for e in make_experiments(org, 10)] == ["param"]
    far = PropertyObject(inst.condition.type)
    for p in inst.condition.props():
        c = org.space.cols(p)
        far.set(p, np.where(np.abs(inst.condition.values[c] - org.space.lo[c]) >
                            np.abs(inst.condition.values[c] - org.space.hi[c]), org.space.lo[c], org.space.hi[c]))
    assert org.core.react(far.as_batch()).indicator[0] < rt.t_e
    new = MemoryObject(far, inst.effect.copy(), origin="speculation")
    monkeypatch.setattr(S, "_random_rule", lambda space, rng: new)
    assert [e.kind for e in make_experiments(org, 10)] == ["param", "rule"]


def test_random_rules_have_two_conditions_in_range_and_a_ddist_in_minus_one_to_one(setup):
    """Section VII.D's new rule: two distinct stimulus properties, each value uniform in
    its property's range (every column of POS on its own), effect DIST' uniform in [-1, 1];
    both types EXTERNAL | REACTIVE. Checked over 400 draws."""
    from org_agent.properties import EXTERNAL
    from org_agent.speculation import _random_rule

    sc, w, org = setup
    space = org.space
    rng = np.random.default_rng(7)
    rules = [_random_rule(space, rng) for _ in range(400)]
    dd = np.array([mo.effect.get(P.DDIST) for mo in rules])
    assert np.all((dd >= -1) & (dd <= 1)) and dd.min() < -0.9 and dd.max() > 0.9
    share_high = []
    pos_cols_differ = 0
    for mo in rules:
        props = mo.condition.props()
        assert len(props) == 2 and mo.condition.type == mo.effect.type == EXTERNAL | REACTIVE
        for p in props:
            c = space.cols(p)
            v = mo.condition.values[c]
            assert np.all((v >= space.lo[c]) & (v <= space.hi[c])), p
            share_high.extend(((v - space.lo[c]) / (space.hi[c] - space.lo[c])).tolist())
            u = (v - space.lo[c]) / (space.hi[c] - space.lo[c])
            if c.stop - c.start > 1 and np.ptp(u) > 1e-6:  # a draw per column
                pos_cols_differ += 1
    u = np.array(share_high)
    assert u.mean() == pytest.approx(0.5, abs=0.05) and u.max() > 0.95  # uniform over the whole range
    assert pos_cols_differ > 0


def test_a_modify_experiment_targets_a_rule_for_stimuli_and_keeps_its_record(setup):
    """Only a rule for external stimuli with an effect is modified (not the separation
    rules of the ``vessel`` type, not an internal rule); the modified rule keeps its
    merge count, last iteration, origin, protection and cell, and its label says so."""
    from org_agent.memory import _mo_from_state
    from org_agent.properties import EXTERNAL

    sc, w, org = setup
    sc = sc.model_copy(deep=True)
    sc.speculation.modify_rules, sc.speculation.new_rules, sc.speculation.param_experiments = True, False, False
    org.scenario = sc
    cond = PropertyObject(INTERNAL | REACTIVE).set(P.NUM_OBJECTS, 4.0)
    org.core.learn(MemoryObject(cond, PropertyObject(INTERNAL | REACTIVE).set(P.DPROB, -0.25)), 5)
    row = org.core.rows["rt"]
    assert {mo.condition.type for mo in row.items if mo.effect is not None} > {EXTERNAL | REACTIVE}
    targets = set()
    for k in range(20):
        for e in make_experiments(org, k):
            j = row.ids.index(int(e.value))
            orig, new = row.items[j], _mo_from_state(e.rule)
            assert orig.condition.type == EXTERNAL | REACTIVE and orig.effect is not None
            assert (new.merge_count, new.last_iter, new.origin, new.protected, new.cell) == \
                (orig.merge_count, orig.last_iter, orig.origin, orig.protected, orig.cell)
            assert new.label == (orig.label + " (modified by speculation)").strip()
            for p in new.condition.props():  # clipped to each property's range
                c = org.space.cols(p)
                v = new.condition.values[c]
                assert np.all((v >= org.space.lo[c]) & (v <= org.space.hi[c])), p
            targets.add(j)
    assert targets


def test_a_rule_experiment_is_held_through_a_full_row_for_the_whole_alternate():
    """The reactive row full (instincts, separation rules, constraints): every constraint
    that merges nowhere replaces the least relevant unprotected cluster (Appendix A's
    R_j), and a fresh rule with no merges is that cluster. The alternate must still
    score the experiment for all N steps, and hand it over if it wins."""
    from org_agent.memory import _mo_from_state

    sc = load_scenario("paper-fig15")
    sc.speculation.depth_experiments = False  # a rule alternate at every speculation
    w = World(sc)
    org = make_org(sc, w, "v0")
    for _ in range(70):  # the row fills at iteration 70 (12 of 12)
        d = org.decide(w.sense("v0"))
        org.observe(w.step({"v0": d.move})["v0"])
    rt = org.core.rows["rt"]
    assert len(rt) == rt.capacity
    rule = [e for e in make_experiments(org, w.iteration) if e.kind == "rule"][0]
    steps = sc.speculation_steps
    res = run_alternate(SpecJob(org.to_state(), w.snapshot(), rule, steps, "v0", "map"), sc, w.table)
    end = res.knowledge["core"]["rows"]["rt"]
    # clusters were replaced on the way: ids at the end that the row did not hold, and
    # that are not the experiment's own
    new = _mo_from_state(rule.rule)
    held = [j for j, it in enumerate(end["items"]) if np.allclose(it["condition"]["values"], new.condition.values)
            and it["effect"] is not None and np.allclose(it["effect"]["values"], new.effect.values)]
    replaced = [cid for j, cid in enumerate(end["ids"]) if cid not in rt.ids and j not in held]
    assert replaced, "no replacement in the alternate: the row was not under pressure"
    assert len(held) == 1
    it = end["items"][held[0]]
    assert it["origin"] == "speculation" and it["protected"] and it["last_iter"] == w.iteration


def test_an_adopted_rule_experiment_is_released_to_learn_like_any_rule(setup):
    """Held for its alternate, the rule arrives protected with the winner's knowledge;
    adopted, it is learned knowledge like any other (unprotected: LEARN's replacement may
    take it), and the designer's rules stay protected."""
    sc, w, org = setup
    entry = speculate(org, w.snapshot(), "map", _rule_wins_runner(org, w))
    k = entry["adopted"]
    assert k is not None and entry["experiments"][k - 1]["kind"] == "rule"
    rt = org.core.rows["rt"]
    mine = [mo for mo in rt.items if mo.origin == "speculation"]
    assert len(mine) == 1 and mine[0].protected is False
    inst = [mo.protected for mo in rt.items if mo.origin == "instinct"]
    assert len(inst) == 3 and all(inst)  # the scenario file's instinct 3 and the two separation rules


def test_an_experiment_goes_to_a_worker_and_back_as_written():
    """What the worker pipe carries: an experiment's dict and back, for each kind; a dict
    without the optional fields is the experiment of that kind with none."""
    rule = {"condition": {"type": 5, "active": [True, False], "values": [0.5, 0.0]}, "effect": None}
    for e in (Experiment("none"), Experiment("param", 7.0), Experiment("rule", None, rule),
              Experiment("modify", 3.0, rule)):
        d = e.to_dict()
        assert d == {"kind": e.kind, "value": e.value, "rule": e.rule}
        back = Experiment.from_dict(d)
        assert (back.kind, back.value, back.rule) == (e.kind, e.value, e.rule)
    bare = Experiment.from_dict({"kind": "param"})
    assert (bare.kind, bare.value, bare.rule) == ("param", None, None)
