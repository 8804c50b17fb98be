"""Speculation on the sonar depth (``speculation.depth_experiments``): SNR_DEPTH is one of
the ORG's internal parameters (the seed's state object carries it, and its NextState
clamps and snaps it to a tabulated depth), so an alternate may sail at another of the
table's depths; the depth that wins is adopted and becomes an internal rule REACT knows."""

from __future__ import annotations

import copy

import numpy as np
import pytest

from org_agent.factory import make_org, org_from_state
from org_agent.properties import INTERNAL, REACTIVE, P
from org_agent.speculation import Experiment, SpecJob, SpecResult, depth_known, make_experiments, run_alternate, speculate
from world.physics import Move, filter_move
from world.scenarios import load_scenario
from world.world import World


def _fig15(depths: bool = True, others: bool = False):
    sc = load_scenario("paper-fig15")
    sc.speculation.depth_experiments = depths
    sc.speculation.param_experiments = others
    sc.speculation.new_rules = others
    w = World(sc)
    org = make_org(sc, w, "v0")
    for _ in range(5):
        d = org.decide(w.sense("v0"))
        org.observe(w.step({"v0": d.move})["v0"])
    return sc, w, org


def test_the_org_asks_for_its_own_depth_or_keeps_the_vessels():
    sc, w, org = _fig15()
    assert w.vessels["v0"].sonar_depth_m == 10.0
    assert org.decide(w.sense("v0")).move.sonar_depth_m == 10.0
    org.sonar_depth = 90.0
    assert org.decide(w.sense("v0")).move.sonar_depth_m == 90.0


def _one_step_score(sc, w, snap, state, depth):
    """P_ND cleared by one step of the ORG at ``depth``, by hand: its decision on the
    snapshot, the physics filter with that depth, the ping's Pd from that state and
    Appendix B's update p' = (1 - Pd) p / ((1 - Pd) p + (1 - Pfa)(1 - p)) on the cells it
    reaches."""
    w2 = World(sc, w.table, reset=False)
    w2.restore(snap)
    o2 = org_from_state(sc, w2, copy.deepcopy(state))
    d = o2.decide(w2.sense("v0"))
    st = filter_move(w2.vessels["v0"], Move(d.move.velocity, depth), sc.physics.step_m, sc.physics.inertia,
                     w2.grid.size, w.table.sonar_depths)
    assert st.sonar_depth_m == depth
    idx, pd = w2.ping_pd(st)
    p, pfa = snap.p_global[idx], sc.sonar.pfa
    return float((p - (1 - pd) * p / ((1 - pd) * p + (1 - pfa) * (1 - p))).sum())


def test_a_depth_alternate_pings_from_its_depth():
    sc, w, org = _fig15()
    snap, state = w.snapshot(), org.to_state()
    deep = run_alternate(SpecJob(state, snap, Experiment("depth", 90.0), 1, "v0", "map"), sc, w.table)
    none = run_alternate(SpecJob(state, snap, Experiment("none"), 1, "v0", "map"), sc, w.table)
    at90, at10 = _one_step_score(sc, w, snap, state, 90.0), _one_step_score(sc, w, snap, state, 10.0)
    assert deep.score == pytest.approx(at90, rel=1e-9)
    assert none.score == pytest.approx(at10, rel=1e-9)
    assert abs(at90 - at10) > 0.05 * at10  # the depth matters here: the test would see it ignored
    assert deep.knowledge["sonar_depth"] == 90.0 and none.knowledge["sonar_depth"] is None


def test_depth_experiments_draw_the_tables_other_depths_and_not_a_known_one():
    sc, w, org = _fig15()
    drawn = [e for it in range(5, 400, 5) for e in make_experiments(org, it, depth_now=10.0)]
    assert drawn and {e.kind for e in drawn} == {"depth"}
    values = {e.value for e in drawn}
    assert values == {30.0, 50.0, 70.0, 90.0, 110.0, 130.0, 150.0}  # every other depth, never 10
    # once 90 m has won it is an internal rule REACT knows, and it is not drawn again
    assert not depth_known(org, 90.0)
    runner = _wins(org, "depth", 90.0)
    entry = speculate(org, w.snapshot(), "map", runner)
    assert entry["adopted"] is not None and org.sonar_depth == 90.0
    assert depth_known(org, 90.0) and not depth_known(org, 30.0)
    later = {e.value for it in range(5, 400, 5) for e in make_experiments(org, it, depth_now=90.0)}
    assert 90.0 not in later and {30.0, 150.0} <= later


def _wins(org, kind, value):
    """A runner in which every alternate of ``kind`` scores 20 against 10, its knowledge
    that of an ORG that sailed at ``value``."""

    def run(jobs):
        out = []
        for j in jobs:
            k = copy.deepcopy(org.knowledge())
            if j.experiment.kind == kind:
                j.experiment.value = value
                k["sonar_depth"] = value
                out.append(SpecResult(20.0, k, j.experiment))
            else:
                out.append(SpecResult(10.0, k, j.experiment))
        return out

    return run


def test_an_adopted_depth_is_asked_for_and_learned_as_an_internal_rule():
    sc, w, org = _fig15()
    snap = w.snapshot()
    entry = speculate(org, snap, "map", _wins(org, "depth", 130.0))
    assert entry["adopted"] == 1 and org.alternates_adopted == 1
    assert org.decide(w.sense("v0")).move.sonar_depth_m == 130.0
    rules = [mo for mo in org.core.rows["rt"].items if mo.condition.type == INTERNAL | REACTIVE
             and mo.condition.has(P.SNR_DEPTH)]
    assert len(rules) == 1 and rules[0].origin == "speculation" and rules[0].last_iter == snap.iteration
    assert rules[0].condition.get(P.SNR_DEPTH) == 130.0 and rules[0].effect.get(P.DPROB) == pytest.approx(-0.25)
    # the vessel goes there at the next step, snapped to the table as the seed's NextState does
    st = w.step({"v0": org.decide(w.sense("v0")).move})["v0"]
    assert st.sonar_depth_m == 130.0


def test_within_the_margin_the_depth_stays():
    sc, w, org = _fig15()

    def run(jobs):  # the depth alternate at 14.9, the bar 10 x 1.2 + 3 = 15
        return [SpecResult(14.9 if j.experiment.kind == "depth" else 10.0, copy.deepcopy(org.knowledge()),
                           j.experiment) for j in jobs]

    entry = speculate(org, w.snapshot(), "map", run)
    assert entry["adopted"] is None and org.sonar_depth is None


def test_the_depth_is_knowledge_and_a_broken_one_is_refused():
    sc, w, org = _fig15()
    org.sonar_depth = 70.0
    back = org_from_state(sc, w, copy.deepcopy(org.to_state()))
    assert back.sonar_depth == 70.0
    old = copy.deepcopy(org.knowledge())
    del old["sonar_depth"]  # a state written before the field: the vessel's depth
    back.adopt(old)
    assert back.sonar_depth is None
    back.sonar_depth, back.num_objects = 50.0, 4
    before = copy.deepcopy(back.knowledge())
    for bad in (float("nan"), -5.0, float("inf")):
        k = copy.deepcopy(org.knowledge())
        k["sonar_depth"] = bad
        with pytest.raises(ValueError, match="sonar depth"):
            back.adopt(k)
        assert back.sonar_depth == 50.0 and back.num_objects == 4  # refused whole: nothing changed
    assert np.array_equal(np.array(before["core"]["rows"]["rt"]["ids"]), np.array(back.core.rows["rt"].ids))


def test_on_by_default_taking_turns_with_the_other_kinds():
    sc = load_scenario("paper-fig15")
    assert sc.speculation.depth_experiments is True and sc.speculation.alternates == 2
    _, w, org = _fig15(depths=True, others=True)
    # three kinds, two alternates: each speculation (every 5 iterations) starts one kind later
    kinds = [[e.kind for e in make_experiments(org, it, depth_now=10.0)] for it in (5, 10, 15, 20)]
    assert kinds == [["rule", "depth"], ["depth", "param"], ["param", "rule"], ["rule", "depth"]]
    _, w, org = _fig15(depths=False, others=True)
    assert [e.kind for e in make_experiments(org, 10, depth_now=10.0)] == ["param", "rule"]


def test_neither_the_depth_asked_for_nor_the_vessels_in_its_snapshot_is_drawn():
    sc, w, org = _fig15()
    org.sonar_depth = 130.0  # asked for, not yet learned as a rule (the vessel still at 10 m)
    drawn = {e.value for it in range(5, 400, 5) for e in make_experiments(org, it, depth_now=10.0)}
    assert 130.0 not in drawn and 10.0 in drawn
    # speculate takes the vessel's depth from its snapshot: at 10 m, 10 m is never tried
    org.sonar_depth = None
    seen = []

    def run(jobs):
        seen.extend(j.experiment for j in jobs if j.experiment.kind == "depth")
        return [SpecResult(10.0, copy.deepcopy(org.knowledge()), j.experiment) for j in jobs]

    snap = w.snapshot()
    assert snap.vessels["v0"].sonar_depth_m == 10.0
    for it in range(5, 200, 5):
        snap.iteration = it
        speculate(org, snap, "map", run)
    assert len(seen) > 10 and 10.0 not in {e.value for e in seen}


def test_a_table_of_one_sonar_depth_has_no_depth_to_try():
    sc = load_scenario("paper-fig15")
    sc.sonar.sonar_depths_m = [10.0]
    sc.speculation.param_experiments = sc.speculation.new_rules = False
    w = World(sc)
    org = make_org(sc, w, "v0")
    assert make_experiments(org, 5, depth_now=10.0) == []
    entry = speculate(org, w.snapshot(), "map", lambda jobs: [])
    assert entry["skipped"] == "no new experiment"


def test_a_depth_at_the_surface_and_a_knowledge_without_the_newer_fields_are_taken():
    sc, w, org = _fig15()
    for depth in (0.0, 0.5):
        k = copy.deepcopy(org.knowledge())
        k["sonar_depth"] = depth
        org.adopt(k)
        assert org.sonar_depth == depth
    old = copy.deepcopy(org.knowledge())
    del old["sonar_depth"], old["shared_ids"]  # a state of an older ORG
    org.adopt(old)
    assert org.sonar_depth is None and org.shared_ids == []
