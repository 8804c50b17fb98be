"""Instinct 4's aim, ``sir_reach`` (docs/notes-search.md section 37): for a vessel
searching alone, the SE the favourable share of geometries keeps at T_physical, floored at
0 dB; 0 dB in a fleet. Worked out by hand on SE tables built for the purpose: SE falls
5 dB per km and differs by bearing (and, in one, by target depth)."""

import math

import numpy as np
import pytest

from org_agent.factory import make_org, org_from_state, sir_reach_for
from org_agent.properties import PropertySpace, P
from org_agent.rules import INSTINCTS, instincts_for, parse_rule
from schemas.scenario import OrgSpec, Scenario
from world.sonar import SETable
from world.sweep import se_at_reach
from world.world import World

#: the SE at range 0 on the table's four azimuths (N, W, S, E)
OFFSETS = np.array([20.0, 24.0, 28.0, 32.0])


def _table(offsets=OFFSETS, size=16000.0, depth_offsets=None, platform_offsets=None, sonar_offsets=None) -> SETable:
    """SE = offset(azimuth) - 5 dB/km x range (+ depth_offsets by target depth), the same
    at every platform position and sonar depth; ranges 250, 750, ... m, so 3000 m falls
    between two."""
    ranges = 500.0 * (np.arange(30) + 0.5)
    depths = 15.0 * (np.arange(13) + 1.0)
    px = py = np.array([size / 4, 3 * size / 4])
    sd = np.array([10.0, 50.0])
    az = np.array([0.0, 90.0, 180.0, 270.0])
    se = np.asarray(offsets, dtype=float)[None, None, None, :, None, None] - 5e-3 * ranges[None, None, None, None, :,
                                                                                         None]
    se = np.broadcast_to(se, (2, 2, 2, 4, 30, 13)).copy()
    if depth_offsets is not None:
        se += np.asarray(depth_offsets, dtype=float)
    if platform_offsets is not None:  # (2, 2): by platform x and y
        se += np.asarray(platform_offsets, dtype=float)[:, :, None, None, None, None]
    if sonar_offsets is not None:  # (2,): by sonar depth, 10 and 50 m
        se += np.asarray(sonar_offsets, dtype=float)[None, None, :, None, None, None]
    return SETable(px, py, sd, az, ranges, depths, se, source="test")


def _scenario(t_phys=3000.0, quantile=None, fleet=1):
    org = {}
    if quantile is not None:
        org["sir_reach_quantile"] = quantile
    return Scenario.model_validate({
        "sensing": {"t_physical_m": t_phys, "t_virtual_m": 16000.0}, "org": org,
        "speculation": {"enabled": False},
        "vessels": [{"id": f"v{i}", "start_m": [8000.0 + 2000.0 * i, 8000.0, 0.0], "heading_deg": 90.0}
                    for i in range(fleet)]})


def test_the_se_at_the_reach_by_hand():
    """At 3 km the four bearings give 20 - 15 = 5, 9, 13 and 17 dB, each on a quarter of
    the (position, bearing, target depth) samples. The 0.9 quantile lies in the top
    quarter: 17 dB; the median halfway between the second and third: 11 dB; the 0.25
    quantile at N/4 - 3/4 of N = 208 samples (numpy's linear rule): 5 + 0.25 x 4 = 6 dB."""
    w = World(_scenario(), table=_table())
    assert se_at_reach(w, quantile=0.9) == pytest.approx(17.0, abs=1e-9)
    assert se_at_reach(w, quantile=0.5) == pytest.approx(11.0, abs=1e-9)
    n = 2 * 2 * 4 * 13  # positions x bearings x target depths
    pos = 0.25 * (n - 1)  # 51.75: between the last 5 dB sample (51) and the first 9 dB one (52)
    assert se_at_reach(w, quantile=0.25) == pytest.approx(5.0 + (pos - 51) * 4.0, abs=1e-9)
    # at 5 km every bearing is 5 dB lower still: 17 - 10 = 7 at 0.9
    assert se_at_reach(World(_scenario(5000.0), table=_table()), quantile=0.9) == pytest.approx(7.0, abs=1e-9)
    with pytest.raises(ValueError, match="quantile"):
        se_at_reach(w, quantile=1.5)
    # every target depth counts: the deepest of 13 levels 40 dB up holds 1/13 = 7.7 % of
    # the samples, so the 0.95 quantile is there: 15 - 15 + 40 dB; the 0.9 one is 0 dB
    deep = np.zeros(13)
    deep[-1] = 40.0
    wd = World(_scenario(), table=_table(np.full(4, 15.0), depth_offsets=deep))
    assert se_at_reach(wd, quantile=0.95) == pytest.approx(40.0, abs=1e-9)
    assert se_at_reach(wd, quantile=0.9) == pytest.approx(0.0, abs=1e-9)


def test_every_platform_position_and_the_vessels_own_sonar_depth_count():
    """One of the four platform positions 40 dB up: its four bearings give 45, 49, 53 and
    57 dB, each on 13 of the 208 samples, the other positions' 5, 9, 13 and 17 dB on 39
    each. The 0.9 quantile, at sample 0.9 x 207 = 186.3 (sorted), falls among the 53 dB
    ones (samples 182-194); the median, at 103.5, among the 13 dB ones (78-116); the
    quantile's ends are the smallest and largest SE. A vessel whose sonar is at 50 m
    reads the 50 m rows (30 dB down)."""
    up = np.zeros((2, 2))
    up[1, 0] = 40.0
    w = World(_scenario(), table=_table(platform_offsets=up))
    assert se_at_reach(w, quantile=0.9) == pytest.approx(53.0, abs=1e-9)
    assert se_at_reach(w, quantile=0.5) == pytest.approx(13.0, abs=1e-9)
    assert se_at_reach(w, quantile=0.0) == pytest.approx(5.0, abs=1e-9)
    assert se_at_reach(w, quantile=1.0) == pytest.approx(57.0, abs=1e-9)
    sc = Scenario.model_validate({**_scenario(fleet=2).model_dump(mode="json"), "vessels": [
        {"id": "v0", "start_m": [8000.0, 8000.0, 0.0], "heading_deg": 90.0, "sonar_depth_m": 10.0},
        {"id": "v1", "start_m": [10000.0, 8000.0, 0.0], "heading_deg": 90.0, "sonar_depth_m": 50.0}]})
    w = World(sc, table=_table(sonar_offsets=[0.0, -30.0]))
    assert se_at_reach(w, "v0", 0.9) == pytest.approx(17.0, abs=1e-9)
    assert se_at_reach(w, "v1", 0.9) == pytest.approx(-13.0, abs=1e-9)


def test_sir_reach_is_floored_at_the_steepest_pd():
    """A sonar whose SE is below 0 at its reach on every bearing keeps instinct 4's 0 dB."""
    sc = _scenario(6000.0)  # 20..32 - 30 = -10..2 dB: the 0.9 quantile is 2 dB
    w = World(sc, table=_table())
    assert sir_reach_for(sc, w, "v0") == pytest.approx(2.0, abs=1e-9)
    w_low = World(sc, table=_table(OFFSETS - 10.0))  # -20, -16, -12, -8 dB: all below 0
    assert se_at_reach(w_low, quantile=0.9) == pytest.approx(-8.0, abs=1e-9)
    assert sir_reach_for(sc, w_low, "v0") == 0.0
    assert OrgSpec().sir_reach_quantile == 0.95
    # the quantile is the scenario's: at 0.5, (5 + 9)/2 ... at 6 km -10, -6, -2, 2: -4 -> 0
    assert sir_reach_for(_scenario(6000.0, 0.5), w, "v0") == 0.0


def test_instinct4_aims_at_sir_reach():
    """The instinct's SIR condition is the ORG's sir_reach: 17 dB on the 3 km table,
    0 dB where the floor holds; its text names the symbol."""
    assert "sir IS sir_reach" in INSTINCTS["instinct4"]
    for t_phys, expect in ((3000.0, 17.0), (6000.0, 2.0)):
        sc = _scenario(t_phys)
        w = World(sc, table=_table())
        org = make_org(sc, w, "v0")
        assert org.space.sir_reach == pytest.approx(expect, abs=1e-9)
        mo = parse_rule("instinct4", org.space, origin="instinct")
        assert mo.condition.get(P.SIR) == pytest.approx(expect, abs=1e-9)
    sc = _scenario(6000.0)
    org = make_org(sc, World(sc, table=_table(OFFSETS - 10.0)), "v0")
    assert parse_rule("instinct4", org.space, origin="instinct").condition.get(P.SIR) == 0.0


def test_the_org_attends_to_the_cells_at_the_aim():
    """On a uniform prior the winners are the cells whose SIR (SE + the array's gain) is
    nearest the aim, by Eq. 2's membership exp(-20 ((se - aim) / r)^2),
    r = max(hi - aim, aim - lo): with the aim at 17 dB they are not the cells nearest 0 dB."""
    sc = Scenario.model_validate({**_scenario().model_dump(mode="json"),
                                  "org": {"instincts": ["instinct4"], "longterm_rules": [],
                                          "dynamic_lt_goals": False, "relative_prob": False}})
    w = World(sc, table=_table())
    org = make_org(sc, w, "v0")
    aim = org.space.sir_reach
    assert aim == pytest.approx(17.0)
    stim = w.sense("v0")
    d = org.decide(stim)
    c = PropertySpace.cols(P.SIR)
    lo, hi = float(org.space.lo[c][0]), float(org.space.hi[c][0])
    r = max(abs(hi - aim), abs(lo - aim))
    m = np.exp(-5.0 * (stim.prob - 1.0) ** 2) * np.exp(-20.0 * ((stim.se - aim) / r) ** 2)
    n = sc.org.num_objects
    kth = np.sort(m)[-n]
    won = np.isin(stim.idx, d.winners)
    assert d.winners.size == n and np.all(m[won] >= kth - 1e-12)
    assert np.median(np.abs(stim.se[won] - aim)) < np.median(np.abs(stim.se[won]))


def test_the_aim_travels_with_the_state_and_a_bad_one_is_refused():
    sc = _scenario()
    w = World(sc, table=_table())
    org = make_org(sc, w, "v0")
    state = org.to_state()
    assert state["sir_reach_db"] == pytest.approx(17.0)
    back = org_from_state(sc, w, {**state, "sir_reach_db": 4.5})  # the state's, not the table's
    assert back.space.sir_reach == 4.5
    for bad in (math.nan, -1.0, "6", True):
        with pytest.raises(ValueError, match="sir_reach_db"):
            org_from_state(sc, w, {**state, "sir_reach_db": bad})
    # 0 dB (a fleet's, or a sonar below 0 at its reach) and a fraction of a dB are aims too
    assert org_from_state(sc, w, {**state, "sir_reach_db": 0.0}).space.sir_reach == 0.0
    assert org_from_state(sc, w, {**state, "sir_reach_db": 0.5}).space.sir_reach == 0.5
    # the sweep width and the seed come from the state as well, and a bad width is refused
    back = org_from_state(sc, w, {**state, "sweep_width_m": 4321.0, "seed": 77})
    assert (back.space.sweep_width, back.seed) == (4321.0, 77)
    for bad in (math.inf, -5.0, "wide"):
        with pytest.raises(ValueError, match="sweep_width_m"):
            org_from_state(sc, w, {**state, "sweep_width_m": bad})


def _instinct_labels(org) -> list[str]:
    return [r["label"] for r in org.rule_base() if r["origin"] == "instinct" and not r["label"].startswith("vessel")]


def test_the_edge_instinct_is_left_out_where_instinct4_aims_at_the_reach():
    """Aimed at the reach, instinct 4 sweeps the edge strip itself: the ORG learns no edge
    instinct beside it. Aimed at 0 dB it does (a fleet's vessels always), and so does an
    ORG without instinct 4."""
    near = _scenario(3000.0)
    org = make_org(near, World(near, table=_table()), "v0")
    assert org.space.sir_reach > 0 and _instinct_labels(org) == ["instinct4"]
    far = _scenario(6000.0)
    org = make_org(far, World(far, table=_table(OFFSETS - 10.0)), "v0")
    assert org.space.sir_reach == 0.0 and _instinct_labels(org) == ["instinct4", "edge"]
    # a fleet's vessels aim at the reach too (org.fleet_reach_aim) and learn no edge
    # instinct; without the option they keep 0 dB and the edge instinct, whatever their sonar
    fleet = _scenario(3000.0, fleet=2)
    w = World(fleet, table=_table())
    assert OrgSpec().fleet_reach_aim is True
    for vid in ("v0", "v1"):
        assert se_at_reach(w, vid) == pytest.approx(17.0) and sir_reach_for(fleet, w, vid) == pytest.approx(17.0)
        org = make_org(fleet, w, vid)
        assert org.space.sir_reach == pytest.approx(17.0) and _instinct_labels(org) == ["instinct4"]
    off = Scenario.model_validate({**fleet.model_dump(mode="json"),
                                   "org": {**fleet.org.model_dump(mode="json"), "fleet_reach_aim": False}})
    w = World(off, table=_table())
    for vid in ("v0", "v1"):
        assert sir_reach_for(off, w, vid) == 0.0
        org = make_org(off, w, vid)
        assert org.space.sir_reach == 0.0 and _instinct_labels(org) == ["instinct4", "edge"]
        assert parse_rule("instinct4", org.space, origin="instinct").condition.get(P.SIR) == 0.0
    # a fraction of a dB above 0 is an aim at the reach too
    space = make_org(near, World(near, table=_table()), "v0").space
    space.sir_reach = 0.5
    assert instincts_for(["instinct4", "edge"], space) == ["instinct4"]
    space.sir_reach = 0.0
    assert instincts_for(["instinct4", "edge"], space) == ["instinct4", "edge"]
    seed = Scenario.model_validate({**near.model_dump(mode="json"),
                                    "org": {"instincts": ["instinct3", "edge"]}})
    org = make_org(seed, World(seed, table=_table()), "v0")
    assert _instinct_labels(org) == ["instinct3", "edge"]


def _fleet_org_scenario(**org):
    """Two vessels 2 km apart on the 3 km test table; instinct 4 alone, no goals, no
    claims, separation or columns, PROB the sensed P_ND itself."""
    base = _scenario(3000.0, fleet=2)
    return Scenario.model_validate({**base.model_dump(mode="json"), "org": {
        "instincts": ["instinct4"], "longterm_rules": [], "dynamic_lt_goals": False, "relative_prob": False,
        "claim_nearer": 1.0, "separation": False, "attend_columns": False, "claimed_goal": False, **org}})


def test_searched_water_carries_no_signal_excess_for_a_fleet_aiming_at_the_reach():
    """A fleet's vessel aims at the reach, 17 dB. Every cell whose SE lies within 40 dB of
    the aim is searched (P_ND 0.001), the rest (SE below -23 dB, far off) holds 0.5. Eq. 2's
    membership, by hand: exp(-5 (prob - 1)^2) exp(-20 ((sir - aim) / r)^2), r = max(hi - aim,
    aim - lo). With the SE as it is, the searched cells at the aim score exp(-5 x 0.998)
    = 0.0068 and the far water at most 0.287 x exp(-20 (40 / r)^2), less: the winners would
    be searched water. Searched water's SIR 60 dB lower (PROB below 0.02) puts it 60 dB off
    the aim, and the winners are the far water's cells nearest the aim."""
    from org_agent.sensing import SEARCHED_SIR_DROP_DB, SensedBatch

    sc = _fleet_org_scenario()
    w = World(sc, table=_table())
    org = make_org(sc, w, "v0")
    aim = org.space.sir_reach
    assert aim == pytest.approx(17.0) and org._searched_sir
    stim0 = w.sense("v0")
    searched = np.abs(stim0.se - aim) < 40.0
    assert 0 < np.count_nonzero(searched) < stim0.n - sc.org.num_objects
    w.p_global[stim0.idx[searched]] = 0.001
    w.p_global[stim0.idx[~searched]] = 0.5
    stim = w.sense("v0")
    assert np.array_equal(stim.idx, stim0.idx)
    c = PropertySpace.cols(P.SIR)
    lo, hi = float(org.space.lo[c][0]), float(org.space.hi[c][0])
    r = max(abs(hi - aim), abs(lo - aim))

    def m(sir):
        return np.exp(-5.0 * (stim.prob - 1.0) ** 2) * np.exp(-20.0 * ((sir - aim) / r) ** 2)

    n = sc.org.num_objects
    plain = m(stim.se)
    assert np.all(searched[np.argsort(plain)[-n:]])  # without the drop: searched water wins
    sir = np.where(stim.prob < 0.02, stim.se - 60.0, stim.se)
    want = m(sir)
    kth = np.sort(want)[-n]
    d = org.decide(stim)
    won = np.isin(stim.idx, d.winners)
    assert d.winners.size == n and not np.any(won & searched)
    assert np.all(want[won] >= kth - 1e-12)
    # the sensed SIR itself, column by column, row by row and as one batch
    b = SensedBatch(stim, 1.0, searched_sir=True)
    col = int(PropertySpace.start[P.SIR])
    assert SEARCHED_SIR_DROP_DB == 60.0
    assert np.array_equal(b.source(col), sir)
    assert np.array_equal(b.batch().values[:, col], sir)
    i, j = int(np.flatnonzero(searched)[0]), int(np.flatnonzero(~searched)[0])
    assert b.row(i).get(P.SIR) == stim.se[i] - 60.0 and b.row(j).get(P.SIR) == stim.se[j]
    assert np.array_equal(SensedBatch(stim, 1.0).source(col), stim.se)  # off: the SE as sensed


def test_a_lone_vessel_and_a_fleet_aiming_at_0_db_sense_the_se_as_it_is():
    """The drop is a fleet's with the aim at the reach: not a vessel alone (its reach aim
    is section 37's, unchanged), nor a fleet whose sonar keeps 0 dB or without the option."""
    lone = _scenario(3000.0)
    assert not make_org(lone, World(lone, table=_table()), "v0")._searched_sir
    low = _fleet_org_scenario()
    assert not make_org(low, World(low, table=_table(OFFSETS - 40.0)), "v0")._searched_sir
    off = _fleet_org_scenario(fleet_reach_aim=False)
    assert not make_org(off, World(off, table=_table()), "v0")._searched_sir


def test_every_paper_scenario_pins_the_fleets_0_db_aim():
    """The paper-fig scenarios are the seed's ORG: a fleet made of one (paper-fig13 x 3,
    whose 3 km sonar would aim at +6.3 dB) keeps 0 dB; the suite sets the shipped value."""
    from world.scenarios import list_scenarios, load_scenario

    papers = [n for n in list_scenarios() if n.startswith("paper-fig")]
    assert len(papers) == 14
    for name in papers:
        assert load_scenario(name).org.fleet_reach_aim is False, name
    assert load_scenario("harbour-x3").org.fleet_reach_aim is True


def test_the_searched_threshold_is_strict():
    """PROB below 0.02 is searched water (SE - 60 dB); at 0.02 and above the SE stays."""
    from types import SimpleNamespace

    from org_agent.sensing import _sir

    stim = SimpleNamespace(se=np.array([5.0, 5.0, 5.0, -3.0]))
    prob = np.array([0.0199, 0.02, 0.5, 0.0])
    assert list(_sir(stim, prob, True)) == [-55.0, 5.0, 5.0, -63.0]
    assert list(_sir(stim, prob, False)) == [5.0, 5.0, 5.0, -3.0]
