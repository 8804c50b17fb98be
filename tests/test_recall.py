"""An idle ORG recalls far water (schemas.scenario ``recall_below``; docs/notes-search.md
section 35). While the best winner that is not a registered return fires below
``recall_below``, the ORG has nothing worth reacting to: its dynamic goal is the water its
internal map remembers beyond T_virtual where a pass would find the most P_ND, and its
goals react to the idle rules (the seed's distance-free rule) alone. Positions and masses
below are worked out by hand."""

import dataclasses
import math

import numpy as np
import pytest

from org_agent.factory import make_org
from org_agent.longterm import recall_goal
from org_agent.properties import P
from schemas.scenario import Scenario
from world.world import World


def _cells(nx, ny, depths):
    """(n, 3) cell centres of 1 km columns, flat in x, y, depth order."""
    x, y, z = np.meshgrid((np.arange(nx) + 0.5) * 1000.0, (np.arange(ny) + 0.5) * 1000.0, -np.asarray(depths),
                          indexing="ij")
    return np.stack([x.ravel(), y.ravel(), z.ravel()], axis=1)


def _flat(ix, iy, iz, ny=10, nz=2):
    return (ix * ny + iy) * nz + iz


def test_recall_takes_the_column_with_the_most_p_nd_within_reach_beyond_t_virtual():
    """A 10 x 10 km area, 2 depths, the vessel at (0.5, 0.5) km, T_virtual 3 km, reach 1
    column (3 x 3 columns summed). Cleared water (0) but for: one cell of 0.9 at column
    (9, 0); a 3 x 3 block of 0.5 at columns 6-8 x 6-8 (both depths), 0.625 at the deeper
    cell of its centre (7, 7): mass there 17 x 0.5 + 0.625 = 9.125, at the single cell's column only
    0.9; a registered return of 1.0 at (5, 0); unknown water at (0, 9), (1, 9); rich water
    0.95 within T_virtual at (1, 1)."""
    pos = _cells(10, 10, [30.0, 70.0])
    m = np.zeros(200)
    m[_flat(9, 0, 0)] = 0.9
    for ix in range(6, 9):
        for iy in range(6, 9):
            m[_flat(ix, iy, 0)] = m[_flat(ix, iy, 1)] = 0.5
    m[_flat(7, 7, 1)] = 0.625
    seen = np.zeros(200, dtype=bool)
    m[_flat(5, 0, 0)], seen[_flat(5, 0, 0)] = 1.0, True
    m[[_flat(0, 9, 0), _flat(1, 9, 1)]] = np.nan
    m[_flat(1, 1, 0)] = 0.95
    g = recall_goal(m, (10, 10, 2), pos, (500.0, 500.0), 3000.0, 1, 1.5, 0.2, seen)
    assert g.cell == _flat(7, 7, 1) and g.origin == "goal" and "recalled" in g.label
    assert g.condition.get(P.POS) == pytest.approx([7500.0, 7500.0, -70.0])
    assert g.condition.get(P.PROB) == 0.9375  # 0.625 x 1.5, exact in binary
    assert g.condition.get(P.DIST) == pytest.approx(3000.0)  # 9.9 km, capped at the top of DIST's range
    # no richer than the best sensed beyond T_physical: not recalled
    assert recall_goal(m, (10, 10, 2), pos, (500.0, 500.0), 3000.0, 1, 1.5, 0.9375, seen) is None
    assert recall_goal(m, (10, 10, 2), pos, (500.0, 500.0), 3000.0, 1, 1.5, 0.9374, seen).cell == _flat(7, 7, 1)
    # the same block again, nearer (columns 6-8 x 1-3, 7.3 km off against 9.9): equal mass,
    # the nearer is taken
    for ix in range(6, 9):
        for iy in range(1, 4):
            m[_flat(ix, iy, 0)] = m[_flat(ix, iy, 1)] = 0.5
    m[_flat(7, 2, 1)] = 0.625
    assert recall_goal(m, (10, 10, 2), pos, (500.0, 500.0), 3000.0, 1, 1.5, 0.2, seen).cell == _flat(7, 2, 1)
    # the registered return alone: never recalled, unless no record of returns is given
    m2 = np.where(seen, m, 0.0)
    assert recall_goal(m2, (10, 10, 2), pos, (500.0, 500.0), 3000.0, 1, 1.0, 0.0, seen) is None
    assert recall_goal(m2, (10, 10, 2), pos, (500.0, 500.0), 3000.0, 1, 1.0, 0.0, None).cell == _flat(5, 0, 0)
    # nothing remembered beyond T_virtual: nothing recalled
    assert recall_goal(np.where(np.hypot(pos[:, 0] - 500, pos[:, 1] - 500) > 3000, np.nan, 0.7), (10, 10, 2), pos,
                       (500.0, 500.0), 3000.0, 1, 1.0, 0.0) is None


def _scenario(**org):
    org = {"boundary_images": False, **org}
    return Scenario.model_validate({
        "grid": {"size_m": [40000.0, 16000.0, 195.0], "prior": 0.01},
        "sensing": {"t_physical_m": 3000.0, "t_virtual_m": 16000.0}, "org": org,
        "speculation": {"enabled": False},
        "vessels": [{"id": "v0", "start_m": [8000.0, 8200.0, 0.0], "heading_deg": 90.0}]})


def _remembering(sc, block=True):
    """The ORG, its internal map holding a 4 x 4 km block of P_ND 0.4 at x 30-34 km,
    y 6-10 km (every depth), 22 km and more east, beyond T_virtual, and one column of 0.5
    at (36.5, 2.5) km, richer than any of the block's columns but far less than the block
    within reach of it (3 columns each way); unknown elsewhere."""
    w = World(sc)
    org = make_org(sc, w, "v0")
    g = w.grid
    col = lambda ix, iy: [(ix * g.ny + iy) * g.nz + iz for iz in range(g.nz)]
    for ix in range(30, 34):
        for iy in range(6, 10):
            org.internal_map[col(ix, iy)] = 0.4 if block else np.nan
    org.internal_map[col(36, 2)] = 0.5
    return w, org, g


def _bearing(v):
    return math.degrees(math.atan2(v[1], v[0]))


def test_an_org_with_nothing_to_react_to_heads_for_the_water_it_remembers():
    """Sensed water holds 0.01, 0.02 relative to the top remembered (0.5): it fires at most
    exp(-5 x 0.98^2) = 0.0082 < 0.02, so the ORG is idle. Every column of the block has
    the whole block within reach (3 columns each way: 16 x 4 x 0.4 = 25.6 against 2.0 at
    the single column); the nearest to (8, 8.2) km is (30, 8), centre (30.5, 8.5) km,
    PROB 0.4 x 2 = 0.8. The seed's rule gives it exp(-5 x 0.2^2) = 0.819, and the ORG heads
    for it alone: bearing atan2(0.3, 22.5) = 0.764 deg."""
    assert math.exp(-5.0 * 0.98 ** 2) < 0.02
    w, org, g = _remembering(_scenario())
    d = org.decide(w.sense("v0"))
    assert d.prob_scale == pytest.approx(2.0) and d.winner_indicator[0] < 0.02
    goals = [mo for mo in org.core.rows["lt"].items if mo.origin == "goal"]
    assert len(goals) == 1 and goals[0].cell == (30 * g.ny + 8) * g.nz
    assert goals[0].condition.get(P.POS)[:2] == pytest.approx([30500.0, 8500.0])
    assert d.lt_goals == 1 and [m for _, m in d.lt_trace] == pytest.approx([math.exp(-5.0 * 0.2 ** 2)])
    assert _bearing(d.intended) == pytest.approx(math.degrees(math.atan2(300.0, 22500.0)), abs=1e-6)
    assert np.hypot(*d.intended) == pytest.approx(w.step_m)


def test_the_recalled_water_is_the_single_column_when_the_block_is_forgotten():
    """The block unknown (NaN): the single column is all the far water remembered."""
    w, org, g = _remembering(_scenario(), block=False)
    org.decide(w.sense("v0"))
    goals = [mo for mo in org.core.rows["lt"].items if mo.origin == "goal"]
    assert len(goals) == 1 and goals[0].cell == (36 * g.ny + 2) * g.nz
    # a registered return seen there is never recalled: the ORG takes what it senses
    w, org, g = _remembering(_scenario(), block=False)
    org.returns_seen[(36 * g.ny + 2) * g.nz:(36 * g.ny + 3) * g.nz] = True
    org.decide(w.sense("v0"))
    assert not any(mo.origin == "goal" and mo.cell >= 30 * g.ny * g.nz for mo in org.core.rows["lt"].items)


def test_without_recall_the_remembered_water_does_not_draw_it():
    """recall_below 0: the same ORG takes its goal from what it senses (the best beyond
    T_physical, 16 km at most) and reacts to its winners; nothing heads for the block."""
    w, org, g = _remembering(_scenario(recall_below=0.0))
    d = org.decide(w.sense("v0"))
    assert not any(mo.origin == "goal" and mo.cell >= 30 * g.ny * g.nz for mo in org.core.rows["lt"].items)
    assert abs(_bearing(d.intended) - 0.764) > 5.0


def test_a_registered_return_firing_strongly_does_not_hold_an_idle_org():
    """One sensed cell 3.5 km east holds the top P_ND (0.5: PROB 1) and fires far above
    0.02. As a registered return (a false target) it does not count: the ORG recalls the
    block and heads for it as above. As real water it is what the ORG reacts to."""
    w, org, g = _remembering(_scenario())
    stim = w.sense("v0")
    i = int(np.argmin(np.hypot(stim.pos[:, 0] - 11500.0, stim.pos[:, 1] - 8500.0) + 1e3 * (stim.pos[:, 2] != -30.0)))
    prob, rx = stim.prob.copy(), np.asarray(stim.rxss, dtype=bool).copy()
    prob[i], rx[i] = 0.5, True
    d = org.decide(dataclasses.replace(stim, prob=prob, rxss=rx))
    assert d.winners[0] == stim.idx[i] and d.winner_indicator[0] > 0.5 and d.winner_indicator[1] < 0.02
    assert org.returns_seen[stim.idx[i]] and org.returns_seen.sum() == 1
    assert _bearing(d.intended) == pytest.approx(math.degrees(math.atan2(300.0, 22500.0)), abs=1e-6)
    # with an attention of one the return is the only winner: no real winner at all
    w, org, g = _remembering(_scenario(num_objects=1))
    d = org.decide(dataclasses.replace(stim, prob=prob, rxss=rx))
    assert d.winners.tolist() == [stim.idx[i]]
    assert _bearing(d.intended) == pytest.approx(math.degrees(math.atan2(300.0, 22500.0)), abs=1e-6)
    w, org, g = _remembering(_scenario())
    rx[i] = False
    d = org.decide(dataclasses.replace(stim, prob=prob, rxss=rx))
    assert d.winners[0] == stim.idx[i] and not org.returns_seen.any()
    assert not any(mo.origin == "goal" and mo.cell >= 30 * g.ny * g.nz for mo in org.core.rows["lt"].items)


def test_the_returns_seen_travel_with_the_org_state():
    from org_agent.factory import org_from_state

    w, org, g = _remembering(_scenario())
    org.returns_seen[[3, 77]] = True
    back = org_from_state(org.scenario, w, org.to_state())
    assert back.returns_seen.dtype == bool and np.flatnonzero(back.returns_seen).tolist() == [3, 77]
    old = org.to_state()
    del old["returns_seen"]  # a state from before they were kept: none seen
    assert not org_from_state(org.scenario, w, old).returns_seen.any()


def test_recall_goal_on_a_row_of_columns_worked_by_hand():
    """Eight 1 km columns in a row (y 0.5 km), two depths, the vessel at x 4.5 km,
    T_virtual 2.5 km: columns 0, 1 and 7 (4, 3 and 3 km off) are beyond it. P_ND by
    column (depth 0, depth 1): 0 (0.3, 0.3), 1 (0.5, 0), 4 (0.9, 0.9: within T_virtual),
    7 (0.3, 0.2), the rest 0. Reach 0: each column's own mass, 0.6 / 0.5 / 0.5, so column
    0 and in it the first of its equal cells, flat index 0; PROB 0.3 x 4 = 1.2, capped at
    1. Reach 1: column 0 holds 0.6 + 0.5 = 1.1, as much as column 1, which is nearer."""
    pos = _cells(8, 1, [30.0, 70.0])
    m = np.zeros(16)
    m[[0, 1]] = 0.3
    m[2] = 0.5
    m[[8, 9]] = 0.9
    m[[14, 15]] = 0.3, 0.2
    g = recall_goal(m, (8, 1, 2), pos, (4500.0, 500.0), 2500.0, 0, 4.0, 0.0)
    assert g.cell == 0 and g.condition.get(P.PROB) == 1.0
    assert g.condition.get(P.POS) == pytest.approx([500.0, 500.0, -30.0])
    assert g.condition.get(P.DIST) == pytest.approx(2500.0)
    g1 = recall_goal(m, (8, 1, 2), pos, (4500.0, 500.0), 2500.0, 1, 1.0, 0.0)
    assert g1.cell == 2 and g1.condition.get(P.PROB) == pytest.approx(0.5)
    # the same row run north (one column wide): the same cells, since a flat index is
    # (ix ny + iy) nz + iz with ix = 0
    pos_t = pos[:, [1, 0, 2]]
    for reach, scale, cell in ((0, 4.0, 0), (1, 1.0, 2)):
        gt = recall_goal(m, (1, 8, 2), pos_t, (500.0, 4500.0), 2500.0, reach, scale, 0.0)
        assert gt is not None and gt.cell == cell
    # one depth level (a column is one cell): the row at depth 0 only, 0.3 / 0.5 / 0.3
    g2 = recall_goal(m[0::2], (8, 1, 1), _cells(8, 1, [30.0]), (4500.0, 500.0), 2500.0, 0, 1.0, 0.0)
    assert g2.cell == 1 and g2.condition.get(P.PROB) == pytest.approx(0.5)


def test_recall_takes_the_richest_cell_of_the_box_when_its_centre_is_cleared():
    """Strips left on both sides of a pass: a 10 x 10 km area, 2 depths, the vessel at
    (0.5, 0.5) km, T_virtual 3 km, reach 1 column. P_ND 0.5 (both depths) in columns x = 6
    and x = 8 for y = 5..9; column 7 between them at 1e-20 (what a pass's updates leave);
    0 elsewhere. The boxes centred on (7, 6), (7, 7), (7, 8) hold both strips' three rows:
    2 x 3 x 2 x 0.5 = 6.0; any other box at most 4.0 (two rows of both strips, or three of
    one: 3.0). The nearest of the three is (7, 6), centre (7.5, 6.5) km, whose own water is
    1e-20. In its box (x 6-8, y 5-7) the richest cells are the strips' 0.5; the nearest,
    (6, 5) at 7.81 km against 9.43 for (8, 5), depth 0 first. PROB 0.5 x 1.5 = 0.75."""
    pos = _cells(10, 10, [30.0, 70.0])
    m = np.zeros(200)
    for iy in range(5, 10):
        for ix in (6, 8):
            m[[_flat(ix, iy, 0), _flat(ix, iy, 1)]] = 0.5
        m[[_flat(7, iy, 0), _flat(7, iy, 1)]] = 1e-20
    g = recall_goal(m, (10, 10, 2), pos, (500.0, 500.0), 3000.0, 1, 1.5, 0.001)
    assert g is not None and g.cell == _flat(6, 5, 0)
    assert g.condition.get(P.POS) == pytest.approx([6500.0, 5500.0, -30.0])
    assert g.condition.get(P.PROB) == pytest.approx(0.75)
    # column 7 at exactly 0: its boxes still hold the most, and the goal is the same cell
    m0 = np.where(m < 1e-10, 0.0, m)
    assert recall_goal(m0, (10, 10, 2), pos, (500.0, 500.0), 3000.0, 1, 1.5, 0.001).cell == _flat(6, 5, 0)
    # column 7 unknown (never sensed) and T_virtual 7 km: every strip cell is beyond it (the
    # nearest, (6, 5), is 7.81 km off), so the boxes on column 7 still hold the most, 6.0
    m1 = m0.copy()
    m1[[_flat(7, iy, iz) for iy in range(10) for iz in (0, 1)]] = np.nan
    g1 = recall_goal(m1, (10, 10, 2), pos, (500.0, 500.0), 7000.0, 1, 1.0, 0.001)
    assert g1.cell == _flat(6, 5, 0)
    # seen from the other corner, (0.5, 9.5) km with T_virtual 4 km, and 0.9 remembered at
    # both depths of column (0, 6), 3 km off (within T_virtual, in none of the strips'
    # boxes): of the three boxes holding 6.0 the nearest is on (7, 8) (7.07 km against
    # 7.28 for (7, 7)), x 6-8 and y 7-9; its nearest strip cell is (6, 9), 6.0 km off
    # (6.18 for (6, 8)). A box's sum adds back the water below and left of it, which for
    # the box on (7, 8) holds that column
    m2 = m.copy()
    m2[[_flat(0, 6, 0), _flat(0, 6, 1)]] = 0.9
    g2 = recall_goal(m2, (10, 10, 2), pos, (500.0, 9500.0), 4000.0, 1, 1.0, 0.001)
    assert g2.cell == _flat(6, 9, 0) and g2.label == "recalled from the internal map"


def test_an_idle_org_recalls_strips_either_side_of_a_cleared_column():
    """The ORG of the tests above (at (8, 8.2) km, T_virtual 16 km, reach 3 columns)
    remembers two strips of 0.4 (every depth) at x 30 and x 36 km, y 6-9 km, with column 33
    between them cleared to 1e-20, and nothing else. Only boxes centred on x 33 (x 30-36)
    hold both strips: 2 x 4 x 0.4 x 4 depths; of those the nearest is (33, 8). Its own
    water is 1e-20, so the goal must come from its box: the nearest of the strips' cells,
    (30, 8), centre (30.5, 8.5) km, PROB 0.4 / 0.4 = 1 (the top remembered). The ORG is idle
    (the sensed 0.01, PROB 0.025, fires below 0.02) and heads for it alone, bearing
    atan2(0.3, 22.5)."""
    sc = _scenario()
    w = World(sc)
    org = make_org(sc, w, "v0")
    g = w.grid
    col = lambda ix, iy: [(ix * g.ny + iy) * g.nz + iz for iz in range(g.nz)]
    for iy in range(6, 10):
        org.internal_map[col(30, iy)] = org.internal_map[col(36, iy)] = 0.4
        org.internal_map[col(33, iy)] = 1e-20
    d = org.decide(w.sense("v0"))
    assert d.prob_scale == pytest.approx(2.5) and d.winner_indicator[0] < 0.02
    goals = [mo for mo in org.core.rows["lt"].items if mo.origin == "goal"]
    assert len(goals) == 1 and goals[0].cell == (30 * g.ny + 8) * g.nz
    assert goals[0].condition.get(P.PROB) == pytest.approx(1.0)
    assert d.lt_goals == 1 and [m for _, m in d.lt_trace] == pytest.approx([1.0])
    assert _bearing(d.intended) == pytest.approx(math.degrees(math.atan2(300.0, 22500.0)), abs=1e-6)


def test_recall_survives_a_box_whose_cumulative_sums_come_out_below_zero():
    """A 3 x 3 km area, one depth, the vessel at (0.5, 0.5) km, reach 0, every cell known:
    P_ND by column (x, y) 0.5 0.5 0.8 / 0.4 0.7 0.7 / 0.9 0.1 and 1e-21 at (2, 2). Beyond
    2.5 km lies (2, 2) alone (2.83 km; the next, (2, 1) and (1, 2), 2.24 km), so it is the
    one candidate and the goal, with PROB 1e-21 > 0 and DIST 2.83 km. Its box's sum through
    the cumulative sums is (2.8 + 0.8 ... less the rest) in floating point, -4.4e-16: with
    that as the largest mass no box passed the tie test and the call raised an IndexError
    (found on random-2517 by a balanced-claims variant). The same through claimed_goal with
    another vessel far off (every cell is this one's)."""
    from org_agent.longterm import claimed_goal

    m = np.array([0.5, 0.5, 0.8, 0.4, 0.7, 0.7, 0.9, 0.1, 1e-21])
    pos = _cells(3, 3, [15.0])
    c = np.zeros((4, 4))
    c[1:, 1:] = m.reshape(3, 3).cumsum(0).cumsum(1)
    assert c[3, 3] - c[2, 3] - c[3, 2] + c[2, 2] < 0  # what made the box's sum negative
    g = recall_goal(m, (3, 3, 1), pos, (500.0, 500.0), 16000.0, 0, 1.0, 0.0, beyond=2500.0)
    assert g is not None and g.cell == 8
    assert g.condition.get(P.PROB) == pytest.approx(1e-21)
    assert g.condition.get(P.DIST) == pytest.approx(2000.0 * math.sqrt(2.0))
    gc = claimed_goal(m, (3, 3, 1), pos, (500.0, 500.0), np.array([[-50000.0, -50000.0, 0.0]]), 2500.0,
                      16000.0, 0, 1.0)
    assert gc is not None and gc.cell == 8
