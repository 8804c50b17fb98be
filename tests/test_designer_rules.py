"""The designer's rules that are the shipped default (docs/notes-search.md sections 10
and 13): instinct 4 on the SIR property, the edge instinct on the EDGE property and the
long-term rule that prefers goals just beyond the sensor's reach. Memberships by hand
from Eq. 2 (SPEC section 4): for a Gaussian column m_k = exp(-sigma ((u - v) / r)^2),
r = max(|hi - v|, |lo - v|), sigma 5 for PROB and 20 for the rest; every condition's
properties are active in the stimuli, so p_j = 1."""

import math

import numpy as np
import pytest

from org_agent.factory import make_org, space_for
from org_agent.memory import Core
from org_agent.properties import EXTERNAL, LONGTERM, N_PROPS, REACTIVE, P, PropertySpace
from org_agent.rules import INSTINCTS, parse_rule
from org_agent.sensing import SensedBatch, edge_distance, stimulus_batch
from org_agent.symbols import StimulusBatch
from schemas.scenario import LONGTERM_RULE, SEED_LONGTERM_RULE, OrgSpec, Scenario
from world.scenarios import load_scenario
from world.world import World


def _scenario(**org):
    return Scenario.model_validate({
        "sensing": {"t_physical_m": 6000.0, "t_virtual_m": 16000.0}, "org": org,
        "speculation": {"enabled": False},
        "vessels": [{"id": "v0", "start_m": [8000.0, 8000.0, 0.0], "heading_deg": 90.0}]})


def test_the_shipped_rules_are_instinct4_the_edge_instinct_and_the_designers_longterm_rule():
    assert OrgSpec().instincts == ["instinct4", "edge"] and OrgSpec().longterm_rules == [LONGTERM_RULE]
    assert INSTINCTS["instinct4"] == ("IF prob IS large_pos AND sir IS sir_reach THEN ddist IS large_neg "
                                      "INTENT dprob IS large_neg")
    assert INSTINCTS["edge"] == ("IF prob IS large_pos AND edge IS 0 AND dist IS 0.5*t_physical "
                                 "THEN ddist IS large_neg INTENT dprob IS large_neg")
    # the paper's scenarios reproduce the seed: its instinct, its long-term rule and its
    # dynamic goal (the best-ranked far stimulus, whatever the firing)
    for name in ("paper-fig8", "paper-fig13", "paper-fig15", "paper-fig16"):
        sc = load_scenario(name)
        assert sc.org.instincts[0] in ("instinct1", "instinct3") and sc.org.longterm_rules == [SEED_LONGTERM_RULE]
        assert sc.org.goal_by_prob_below == 0.0


def test_instinct4_membership_by_hand():
    sc = _scenario()
    w = World(sc)
    space = space_for(sc, w.table)
    c = PropertySpace.cols(P.SIR)
    lo, hi = float(space.lo[c][0]), float(space.hi[c][0])
    assert lo == pytest.approx(w.table.se_min + min(sc.sonar.directional_gain_db))
    r_sir = max(abs(hi), abs(lo))  # the condition's value is 0 dB
    core = Core(space)
    core.learn(parse_rule("instinct4", space, EXTERNAL | REACTIVE, origin="instinct"), 0)
    rows = [(1.0, 0.0), (0.8, -10.0), (1.0, 25.0), (0.5, 3.0)]  # (PROB, SE dB)
    vals = np.zeros((len(rows), PropertySpace.n_cols))
    active = np.zeros((len(rows), N_PROPS), dtype=bool)
    active[:, [P.DIST, P.POS, P.PROB, P.ITER, P.DTHETA, P.SIR]] = True
    for i, (p, se) in enumerate(rows):
        vals[i, PropertySpace.cols(P.PROB)] = p
        vals[i, c] = se
        vals[i, PropertySpace.cols(P.DIST)] = 3000.0
    r = core.react(StimulusBatch(EXTERNAL | REACTIVE, active, vals))
    expect = [math.exp(-5.0 * (p - 1.0) ** 2) * math.exp(-20.0 * (se / r_sir) ** 2) for p, se in rows]
    assert r.indicator == pytest.approx(expect, rel=1e-9)
    assert expect[0] == 1.0 and expect[2] < expect[1]  # 25 dB over the threshold: far less than 10 dB under
    ddist, ok = r.effect(P.DDIST)
    assert ok.all() and ddist[:, 0] == pytest.approx([-1.0] * 4)  # one rule: its effect (Eq. 3)


def test_the_org_attends_to_the_cells_instinct4_ranks_first():
    """On a uniform prior the winners are the N cells with the largest by-hand membership:
    those whose signal excess is nearest 0 dB, whatever their bearing."""
    sc = _scenario(dynamic_lt_goals=False, relative_prob=False)
    w = World(sc)
    org = make_org(sc, w, "v0")
    stim = w.sense("v0")
    d = org.decide(stim)
    c = PropertySpace.cols(P.SIR)
    r_sir = max(abs(float(org.space.lo[c][0])), abs(float(org.space.hi[c][0])))
    m = np.exp(-5.0 * (stim.prob - 1.0) ** 2) * np.exp(-20.0 * (stim.se / r_sir) ** 2)
    n = sc.org.num_objects
    assert d.winners.size == n
    kth = np.sort(m)[-n]
    assert set(stim.idx[m > kth + 1e-12]) <= set(d.winners.tolist())
    assert np.all(m[np.isin(stim.idx, d.winners)] >= kth - 1e-12)
    assert np.max(np.abs(stim.se[np.isin(stim.idx, d.winners)])) < np.median(np.abs(stim.se))


def test_the_longterm_rule_prefers_goals_just_beyond_the_reach():
    """A remembered goal 1 km beyond T_physical attracts; one at T_virtual does not: by
    hand, exp(-20 ((d - Tp) / r)^2), r = max(Tv - Tp, Tp) = 10 km: exp(-0.2) = 0.819 at
    7 km, exp(-20) ~ 2e-9 at 16 km, under the 0.1 at which goals attract."""
    from org_agent.longterm import longterm_reaction, static_goal

    sc = _scenario()
    w = World(sc)
    space = space_for(sc, w.table)
    core = Core(space, 10, 5)
    core.learn(parse_rule(LONGTERM_RULE, space, EXTERNAL | LONGTERM, origin="rule"), 0)
    near, far = static_goal((8000.0, 8000.0 + 7000.0, 0.0)), static_goal((8000.0 + 16000.0, 8000.0, 0.0))
    for g in (near, far):
        g.origin = "goal"  # a remembered goal (not a waypoint of a pattern)
        core.learn(g, 0)
    v, n, trace = longterm_reaction(core, space, (8000.0, 8000.0), np.zeros(0), 0.1)
    r = max(16000.0 - 6000.0, 6000.0)
    m_near = math.exp(-20.0 * ((7000.0 - 6000.0) / r) ** 2)
    assert m_near == pytest.approx(0.8187, abs=1e-4)
    assert n == 1 and [m for _, m in trace] == pytest.approx([m_near])
    assert v[0] == pytest.approx(0.0, abs=1e-9) and v[1] > 0  # toward the near goal (north), not the far (east)


def test_a_waypoint_far_beyond_the_reach_still_attracts():
    """With a pattern the seed's distance-free rule joins the long-term rules: a waypoint
    15 km away (membership to the designer's rule exp(-20 (9 / 10)^2) ~ 9e-8, under 0.1)
    is followed: the intended move points at it."""
    sc = _scenario(static_goals=[[8000.0, 15500.0, 0.0]])
    sc.vessels[0].start_m = (8000.0, 500.0, 0.0)
    w = World(sc)
    org = make_org(sc, w, "v0")
    lt_rules = [row["rule"] for row in org.rule_base() if row["row"] == "lt" and "THEN" in row["rule"]]
    assert len(lt_rules) == 2  # the designer's and the seed's
    d = org.decide(w.sense("v0"))
    assert d.lt_goals == 1
    v = np.asarray(d.intended)
    assert v[0] == pytest.approx(0.0, abs=1e-6) and v[1] > 0


@pytest.mark.parametrize("cell", [7, 0])
def test_a_remembered_goal_is_refreshed_from_the_vessel_and_the_map(cell):
    """Each iteration a goal's DIST is its distance from the vessel (x and y apart here,
    so swapping them shows) and its PROB the internal map's value at its cell (the first
    cell of the grid too); by hand: goal at (10, 8) km from the vessel at (3, 8) km:
    d = 7 km, m_dist = exp(-20 (1/10)^2); the map says P_ND 0.6 at its cell:
    m_prob = exp(-5 (0.6 - 1)^2)."""
    from org_agent.longterm import longterm_reaction, static_goal

    sc = _scenario()
    w = World(sc)
    space = space_for(sc, w.table)
    core = Core(space, 10, 5)
    core.learn(parse_rule(LONGTERM_RULE, space, EXTERNAL | LONGTERM, origin="rule"), 0)
    g = static_goal((10000.0, 8000.0, -30.0))
    g.origin, g.cell = "goal", cell
    g.condition.set(P.PROB, 0.9)  # as learned; the map's 0.6 must replace it
    core.learn(g, 0)
    internal_map = np.full(16, np.nan)
    internal_map[cell] = 0.6
    v, n, trace = longterm_reaction(core, space, (3000.0, 8000.0), internal_map, 0.1)
    goal = core.rows["lt"].items[[mo.effect is None for mo in core.rows["lt"].items].index(True)]
    assert goal.condition.get(P.DIST) == pytest.approx(7000.0)
    assert goal.condition.get(P.PROB) == pytest.approx(0.6)
    m = math.exp(-20.0 * (1000.0 / 10000.0) ** 2) * math.exp(-5.0 * 0.4 ** 2)
    assert n == 1 and [x for _, x in trace] == pytest.approx([m])
    assert v[0] > 0 and v[1] == pytest.approx(0.0, abs=1e-9)  # east, toward it
    # an unknown cell (NaN in the map) keeps the PROB the goal was learned with
    internal_map[cell] = np.nan
    longterm_reaction(core, space, (3000.0, 8000.0), internal_map, 0.1)
    assert goal.condition.get(P.PROB) == pytest.approx(0.6)


@pytest.mark.parametrize("fast", [True, False])
def test_a_goal_learned_from_a_stimulus_carries_its_position_prob_and_distance(fast):
    """The dynamic goal (VI.C.1) is the stimulus as sensed: its POS, its PROB (P_ND times
    the ORG's scale, capped at 1) and its DIST, remembered for its cell; both batch kinds."""
    from org_agent.longterm import GOAL_TYPE, goal_from_stimulus
    from org_agent.sensing import SensedBatch, edge_distance, stimulus_batch

    sc = _scenario()
    w = World(sc)
    w.p_global[:] = np.linspace(0.1, 0.6, w.p_global.size)
    stim = w.sense("v0")
    batch = SensedBatch(stim, 1.5) if fast else stimulus_batch(stim, 1.5)
    for i in (0, stim.n // 2, stim.n - 1):
        mo = goal_from_stimulus(batch, i, int(stim.idx[i]))
        assert mo.condition.type == GOAL_TYPE and mo.effect is None
        assert mo.origin == "goal" and mo.cell == int(stim.idx[i])
        assert mo.condition.get(P.POS) == pytest.approx(stim.pos[i])
        assert mo.condition.get(P.PROB) == pytest.approx(min(stim.prob[i] * 1.5, 1.0))
        assert mo.condition.get(P.DIST) == pytest.approx(stim.dist[i])
        assert sorted(int(p) for p in mo.condition.props()) == sorted([int(P.POS), int(P.PROB), int(P.DIST)])


def test_edge_is_each_sensed_cells_distance_from_the_nearest_edge():
    """EDGE by hand: min(x, X - x, y, Y - y) for the cell centres of a 16 x 12 km area."""
    sc = Scenario.model_validate({"grid": {"size_m": [16000.0, 12000.0, 195.0]}, "speculation": {"enabled": False},
                                  "vessels": [{"id": "v0", "start_m": [3000.0, 9000.0, 0.0]}]})
    w = World(sc)
    org = make_org(sc, w, "v0")
    assert org.area == (0.0, 0.0, 16000.0, 12000.0)
    c = PropertySpace.cols(P.EDGE)
    assert (org.space.lo[c][0], org.space.hi[c][0]) == (0.0, 6000.0)  # half the shorter side
    stim = w.sense("v0")
    want = {(500.0, 11500.0): 500.0, (3500.0, 9500.0): 2500.0, (6500.0, 6500.0): 5500.0, (12500.0, 4500.0): 3500.0}
    fast, full = SensedBatch(stim, 1.0, org.area), stimulus_batch(stim, 1.0, org.area)
    for (x, y), e in want.items():
        i = int(np.flatnonzero((stim.pos[:, 0] == x) & (stim.pos[:, 1] == y))[0])
        assert fast.source(c.start)[i] == e and full.values[i, c.start] == e and fast.row(i).get(P.EDGE) == e
        assert full.active[i, P.EDGE] and fast.row(i).active[P.EDGE]
    assert not stimulus_batch(stim).active[:, P.EDGE].any()  # no area given: not sensed
    # an area whose corner is not the origin: 2 km x 3 km off it, 10 x 8 km
    pos = np.array([[2500.0, 9000.0, -30.0], [7000.0, 3200.0, 0.0], [11900.0, 7000.0, 0.0], [13000.0, 7000.0, 0.0]])
    assert edge_distance(pos, (2000.0, 3000.0, 12000.0, 11000.0)).tolist() == [500.0, 200.0, 100.0, -1000.0]


def test_edge_instinct_membership_by_hand_and_its_pull_to_the_edge():
    """The edge instinct's m = exp(-5 (p - 1)^2) exp(-20 (e / r_e)^2) exp(-20 ((d - 3000) / r_d)^2),
    r_e = 8000 (the condition 0 in [0, 8000]), r_d = 13000 (3000 in [0, 16000]). On a uniform
    prior a vessel 2.5 km inside the west edge, heading north: unsearched cells on the edge
    about 3 km away rank first, so the ORG steers west; with instinct 4 alone it attends to
    the cells at SE 0 dB all round and heads on north-east, away from the edge."""
    base = {"sensing": {"t_physical_m": 6000.0, "t_virtual_m": 16000.0}, "speculation": {"enabled": False},
            "vessels": [{"id": "v0", "start_m": [2500.0, 8000.0, 0.0], "heading_deg": 0.0}]}
    sc = Scenario.model_validate({**base, "org": {"instincts": ["edge"], "longterm_rules": [],
                                                  "dynamic_lt_goals": False, "relative_prob": False,
                                                  "separation": False, "self_reflect": False}})
    w = World(sc)
    org = make_org(sc, w, "v0")
    stim = w.sense("v0")
    x, y = stim.pos[:, 0], stim.pos[:, 1]
    e = np.minimum(np.minimum(x, 16000.0 - x), np.minimum(y, 16000.0 - y))
    m = (np.exp(-5.0 * (stim.prob - 1.0) ** 2) * np.exp(-20.0 * (e / 8000.0) ** 2)
         * np.exp(-20.0 * ((stim.dist - 3000.0) / 13000.0) ** 2))
    r = org.core.react(SensedBatch(stim, 1.0, org.area))
    assert r.indicator == pytest.approx(m, rel=1e-9)
    d = org.decide(stim)
    assert np.all(stim.pos[np.isin(stim.idx, d.winners), 0] == 500.0)  # the edge column
    assert d.intended[0] < 0  # toward the edge
    alone = Scenario.model_validate({**base, "org": {"instincts": ["instinct4"], "longterm_rules": [],
                                                     "dynamic_lt_goals": False, "relative_prob": False,
                                                     "separation": False, "self_reflect": False}})
    w2 = World(alone)
    d2 = make_org(alone, w2, "v0").decide(w2.sense("v0"))
    assert d2.intended[0] > 0


def test_without_goals_or_attracting_goals_there_is_no_longterm_reaction_and_idle_rules_replace_the_row_s():
    """No remembered goal: no velocity, 0 goals. A goal at T_virtual (16 km: the
    designer's rule gives exp(-20) there, under 0.1): still none, 0 goals, an empty trace.
    The same goal reacting to other rules (``rules``, the idle ORG's: the seed's
    distance-free rule, m = exp(-5 (0.9 - 1)^2) = 0.951) attracts: 1 goal, east."""
    from org_agent.longterm import longterm_reaction, static_goal

    sc = _scenario()
    w = World(sc)
    space = space_for(sc, w.table)
    core = Core(space, 10, 5)
    core.learn(parse_rule(LONGTERM_RULE, space, EXTERNAL | LONGTERM, origin="rule"), 0)
    assert longterm_reaction(core, space, (0.0, 8000.0), np.zeros(0), 0.1) == (None, 0, [])
    g = static_goal((16000.0, 8000.0, 0.0), prob=0.9)
    g.origin = "goal"
    core.learn(g, 0)
    v, n, trace = longterm_reaction(core, space, (0.0, 8000.0), np.zeros(0), 0.1)
    assert v is None and n == 0 and trace == []
    idle = Core(space, 1, 1)
    idle.learn(parse_rule(SEED_LONGTERM_RULE, space, EXTERNAL | LONGTERM, origin="rule"), 0)
    v, n, trace = longterm_reaction(core, space, (0.0, 8000.0), np.zeros(0), 0.1, idle)
    assert n == 1 and [m for _, m in trace] == pytest.approx([math.exp(-5.0 * 0.1 ** 2)])
    assert v[0] > 0 and v[1] == pytest.approx(0.0, abs=1e-9)


def test_waypoints_are_reached_within_the_radius_inclusive_in_order_several_at_once():
    """reach_waypoints marks the current waypoint reached (PROB 0) while the vessel is
    within the radius of it (1 km exactly counts), then the next, in the same call when
    it is within reach too; it returns the ids reached, and nothing when none is."""
    from org_agent.longterm import current_waypoint, reach_waypoints, static_goal

    sc = _scenario()
    space = space_for(sc, World(sc).table)
    core = Core(space, 10, 5)
    for xyz in ((1000.0, 0.0, 0.0), (1500.0, 500.0, 0.0), (9000.0, 9000.0, 0.0)):
        core.learn(static_goal(xyz), 0)
    row = core.rows["lt"]
    ids = list(row.ids)
    assert reach_waypoints(core, (0.0, 0.0 - 1.0), 1000.0) == []  # 1000.0005 m: not yet
    assert current_waypoint(core) == 0
    assert reach_waypoints(core, (0.0, 0.0), 1000.0) == [ids[0]]  # exactly 1 km
    assert current_waypoint(core) == 1 and row.items[0].condition.get(P.PROB) == 0.0
    # the second from (1000, 0) is 707 m off, the third 12 km: the second alone
    assert reach_waypoints(core, (800.0, 0.0), 1000.0) == [ids[1]]
    core.learn(static_goal((9500.0, 9000.0, 0.0)), 0)  # a fourth, 500 m past the third
    assert reach_waypoints(core, (9200.0, 9000.0), 1000.0) == [ids[2], row.ids[3]]  # both at once
    assert current_waypoint(core) is None
