"""The separation instincts: other searchers (vessels, the ORG's images in the boundary)
are stimuli of type ``vessel`` that react through rules in the rule language."""

import math

import numpy as np
import pytest

from org_agent.factory import make_org
from org_agent.properties import EXTERNAL, REACTIVE, VESSEL, P
from org_agent.rules import parse_rule, rule_text
from org_agent.sensing import boundary_images, peer_batch, stimulus_batch
from world.fleet import with_vessels
from world.scenarios import load_scenario
from world.world import World


def _org(sc, vid="v0"):
    w = World(sc)
    return w, make_org(sc, w, vid)


def test_boundary_images_are_mirror_points_in_the_four_edges():
    sc = load_scenario("paper-fig15")  # 16 x 16 km
    _, org = _org(sc)
    imgs = boundary_images(org.space, (3000.0, 12000.0))
    assert imgs[:, :2].tolist() == [[-3000.0, 12000.0], [29000.0, 12000.0], [3000.0, -12000.0], [3000.0, 20000.0]]


def test_peer_batch_holds_vessels_and_images_within_t_virtual():
    sc = load_scenario("paper-fig15")  # T_virtual 16 km
    _, org = _org(sc)
    b = peer_batch(org.space, (3000.0, 12000.0), [[5000.0, 12000.0, 0.0], [3000.0, 12000.0 - 17000.0, 0.0]])
    # the second vessel is 17 km away, the east image 26 km, the south image 24 km: not sensed
    assert b.type == EXTERNAL | REACTIVE | VESSEL
    assert sorted(b.values[:, org.space.cols(P.DIST)][:, 0].tolist()) == [2000.0, 6000.0, 8000.0]
    assert set(b.active[0].nonzero()[0]) == {P.POS, P.DIST}
    # within T_virtual includes T_virtual itself (16 km east of the vessel), not a metre more
    at = peer_batch(org.space, (0.0, 0.0), [[16000.0, 0.0, 0.0], [0.0, 16001.0, 0.0]], images=False)
    assert at.values[:, org.space.cols(P.DIST)][:, 0].tolist() == [16000.0]


def test_vessel_rules_parse_and_print_with_their_type():
    sc = load_scenario("paper-fig15")
    _, org = _org(sc)
    mo = parse_rule("vessel: IF dist IS sweep_width THEN ddist IS zero", org.space)
    assert mo.condition.type == EXTERNAL | REACTIVE | VESSEL
    assert mo.condition.get(P.DIST) == pytest.approx(org.space.sweep_width)
    assert rule_text(mo).startswith("external reactive vessel: IF dist IS")


def test_a_vessel_rule_never_reacts_to_a_cell_and_an_instinct_never_to_a_vessel():
    sc = load_scenario("paper-fig15")
    w, org = _org(sc)
    cells = org.core.react(stimulus_batch(w.sense("v0")))
    sep_ids = {cid for cid, mo in zip(org.core.rows["rt"].ids, org.core.rows["rt"].items)
               if mo.condition.type & VESSEL}
    assert len(sep_ids) == 2
    for k, cid in enumerate(cells.cluster_ids):
        if cid in sep_ids:
            assert not cells.strengths[:, k].any()
    peers = org.core.react(peer_batch(org.space, (8000.0, 8000.0), [[9000.0, 8000.0, 0.0]], images=False))
    for k, cid in enumerate(peers.cluster_ids):
        if cid not in sep_ids:
            assert not peers.strengths[:, k].any()


def test_the_push_from_a_vessel_is_eq3_between_the_two_default_rules():
    """A vessel 4 km east: by hand, Eq. 2 memberships to 'dist IS 0' (r = T_virtual) and
    'dist IS W' (r = max(W, T_virtual - W)), Eq. 3 averages their effects 1 and 0.01."""
    sc = load_scenario("paper-fig15")
    sc.org.boundary_images = False
    sc.org.instincts = []
    sc.org.longterm_rules = []
    sc.org.dynamic_lt_goals = False
    sc.org.self_reflect = False
    w, org = _org(sc)
    W, tv, d, s = org.space.sweep_width, 16000.0, 4000.0, sc.physics.step_m
    m0 = math.exp(-20.0 * (d / tv) ** 2)
    mw = math.exp(-20.0 * ((d - W) / max(W, tv - W)) ** 2)
    effect = (m0 * 1.0 + mw * 0.01) / (m0 + mw)
    st = w.vessels["v0"]
    stim = w.sense("v0")
    stim.others = np.array([[st.position[0] + d, st.position[1], 0.0]])
    # no cell reacts (no instincts): the move is the previous velocity plus the push
    v = np.asarray(org.decide(stim).move.velocity)
    expect = np.asarray(st.velocity[:2]) + np.array([-effect * s, 0.0])
    np.testing.assert_allclose(v, expect, rtol=1e-9)
    assert 0.9 < effect < 1.0


def test_an_edge_pushes_a_vessel_inside_and_the_push_fades_a_sweep_width_out():
    sc = load_scenario("paper-fig15")
    sc.org.instincts, sc.org.longterm_rules, sc.org.dynamic_lt_goals, sc.org.self_reflect = [], [], False, False
    sc.vessels[0].start_m, sc.vessels[0].heading_deg = (500.0, 8000.0, 0.0), 90.0
    w, org = _org(sc)
    vx_near = org.decide(w.sense("v0")).move.velocity[0]
    assert vx_near > 0.9 * sc.physics.step_m  # image 1 km west: nearly a full step east
    sc.vessels[0].start_m = (8000.0, 8000.0, 0.0)  # every image 16 km away
    w, org = _org(sc)
    assert abs(org.decide(w.sense("v0")).move.velocity[0]) < 0.01 * sc.physics.step_m


def test_separation_off_leaves_the_move_alone():
    sc = with_vessels(load_scenario("paper-fig15"), 2)
    sc.vessels[0].start_m, sc.vessels[1].start_m = (8000.0, 8000.0, 0.0), (8500.0, 8000.0, 0.0)
    moves = {}
    for on in (False, True):
        s = sc.model_copy(deep=True)
        s.org.separation = on
        w = World(s)
        moves[on] = make_org(s, w, "v0").decide(w.sense("v0")).move.velocity
    assert moves[True][0] < moves[False][0] - 0.5 * sc.physics.step_m  # pushed west, away from v1 to its east


def _spread_after(tmp_path, tag, separation: bool, iterations: int = 20, instincts=("instinct3",),
                  claimed_goal: bool = False):
    import itertools
    import json

    from services.runs.local import run_local

    sc = load_scenario("harbour-x3")
    sc.speculation.enabled = False
    if instincts is not None:
        sc.org.instincts = list(instincts)
    sc.org.separation = separation
    sc.org.claimed_goal = claimed_goal  # off: the separation rules alone (the claimed goals spread a fleet too)
    run_local(sc, tmp_path / tag, iterations=iterations, plots=False)
    rows = [json.loads(x) for x in (tmp_path / tag / "trajectory.jsonl").read_text().splitlines()]
    pos = {r["vessel"]: r["position"][:2] for r in rows if r["iteration"] == iterations}
    return [math.dist(pos[a], pos[b]) for a, b in itertools.combinations(sorted(pos), 2)]


def test_a_fleet_leaving_one_harbour_spreads(tmp_path):
    """Three vessels start within 710 m of each other. The default separation rules push
    with Eq. 3 between 'dist IS 0' (effect 1, r = T_virtual) and 'dist IS W' (effect 0.01,
    r = max(W, T_virtual - W)); the two memberships are equal at
    d* = T_virtual W / (T_virtual + W) (by hand: exp(-20 (d / Tv)^2) = exp(-20 ((W - d) / W)^2)),
    closer than that a vessel is pushed away by more than half a step. After 20 iterations
    (8 km sailed each) every pair is at least d* / 2 apart and the mean pair d*; without the
    rules they sail together. That is with the seed's instinct 3 (the harbour fleet's rules
    before the shipped default became instinct 4) and VI.C.1's goal (the claimed goals
    spread a fleet by themselves: docs/notes-search.md section 41); with the shipped rules
    and goals every pair is still at least d* / 2 apart."""
    sc = load_scenario("harbour-x3")
    w, org = _org(sc)
    W, tv = org.space.sweep_width, sc.sensing.t_virtual_m
    d_star = tv * W / (tv + W)
    assert 5500.0 < d_star < 6500.0  # W ~ 9.6-10 km at paper-fig15's sonar
    spread = _spread_after(tmp_path, "sep", True)
    assert min(spread) > d_star / 2 and sum(spread) / len(spread) > d_star
    together = _spread_after(tmp_path, "nosep", False)
    assert sum(together) / len(together) < d_star / 2
    shipped = _spread_after(tmp_path, "shipped", True, instincts=None, claimed_goal=True)
    assert min(shipped) > d_star / 2
