"""A fleet vessel's dynamic goal is the water it claims (``org.claimed_goal``;
docs/notes-search.md section 41).

A vessel claims the cells no other sensed vessel lies nearer to (its Voronoi cell). Of
those it remembers beyond T_physical, its goal is the column whose T_physical box holds the
most P_ND, and in that box the most probable cell. The positions, masses and cells below
are worked out by hand, or by a plain loop over the columns written from that definition."""

import math

import numpy as np
import pytest

from org_agent.longterm import claimed_goal, recall_goal
from org_agent.properties import P
from schemas.scenario import Scenario
from world.scenarios import load_scenario

from goal_helpers import first_goal


def _cells(nx, ny):
    """(n, 3) centres of 1 km columns, one depth (30 m), flat in x, y order."""
    x, y = np.meshgrid((np.arange(nx) + 0.5) * 1000.0, (np.arange(ny) + 0.5) * 1000.0, indexing="ij")
    return np.stack([x.ravel(), y.ravel(), np.full(x.size, -30.0)], axis=1)


def _flat(ix, iy, ny=6):
    return ix * ny + iy


def _two_blobs():
    """A 12 x 6 km area, one depth, cleared (0) but for two blocks of 2 x 2 columns: 0.5 at
    x 0-1, y 0-1 (the vessel's side) and 0.9 at x 10-11, y 4-5 (the other's side)."""
    m = np.zeros(72)
    for ix, iy in ((0, 0), (0, 1), (1, 0), (1, 1)):
        m[_flat(ix, iy)] = 0.5
    for ix, iy in ((10, 4), (10, 5), (11, 4), (11, 5)):
        m[_flat(ix, iy)] = 0.9
    return m


VESSEL = (2500.0, 3000.0)
OTHER = np.array([[9500.0, 3000.0, 0.0]])  # the bisector is x = 6 km


def test_the_goal_is_the_densest_water_the_vessel_claims_not_the_densest_there_is():
    """Reach 1 column (3 x 3 boxes), T_physical 1 km. The 0.9 block (mass 3.6) lies nearer
    the other vessel; the vessel's own block has mass 2.0, held whole by the boxes of
    columns (0, 0), (0, 1), (1, 0) and (1, 1). Of those, (1, 1) (centre (1.5, 1.5) km) is
    the nearest, hypot(1.0, 1.5) = 1.80 km; in its box the four cells tie at 0.5 and (1, 1)
    is again the nearest, beyond T_physical."""
    pos, m = _cells(12, 6), _two_blobs()
    g = claimed_goal(m, (12, 6, 1), pos, VESSEL, OTHER, 1000.0, 16000.0, 1, 1.5)
    assert g.cell == _flat(1, 1) and g.origin == "goal" and g.label == "the densest water this vessel claims"
    assert g.condition.get(P.POS) == pytest.approx([1500.0, 1500.0, -30.0])
    assert g.condition.get(P.PROB) == 0.75  # 0.5 x 1.5
    assert g.condition.get(P.DIST) == pytest.approx(math.hypot(1000.0, 1500.0))
    # the same map without the claims (recall's measure beyond T_physical): the 0.9 block
    g_all = recall_goal(m, (12, 6, 1), pos, VESSEL, 16000.0, 1, 1.5, 0.0, beyond=1000.0)
    ix, iy = divmod(g_all.cell, 6)
    assert ix in (10, 11) and iy in (4, 5)
    # the other vessel on the vessel's side of the 0.9 block instead: that block is its own
    g2 = claimed_goal(m, (12, 6, 1), pos, (9500.0, 3000.0), np.array([[2500.0, 3000.0, 0.0]]), 1000.0, 16000.0,
                      1, 1.0)
    assert divmod(g2.cell, 6)[0] in (10, 11)


def test_the_claims_follow_the_bisector():
    """The vessel at (1.5, 4.5) km, the other at (8.5, 4.5) km: the bisector is x = 5 km.
    The vessel's block, columns x 3-4, y 4-5, holds 0.5 but 0.6 at (4, 4); the cell
    centres lie 2.0-3.16 km from it and 4.0-5.1 km from the other, so all four are its own
    (the nearest, (4.5, 4.5), by 3.0 against 4.0 km). The block of 0.9 at x 5-6, y 0-1 lies
    nearer the other (e.g. (5.5, 1.5): 4.24 against 5.0 km). T_physical 0.5 km, reach 1:
    the four boxes holding the whole own block tie at 2.1, the nearest column is (3, 4)
    (2.0 km), and in its box the most probable cell is (4, 4)."""
    pos = _cells(12, 6)
    m = np.zeros(72)
    for ix, iy in ((3, 4), (3, 5), (4, 5)):
        m[_flat(ix, iy)] = 0.5
    m[_flat(4, 4)] = 0.6
    for ix, iy in ((5, 0), (5, 1), (6, 0), (6, 1)):
        m[_flat(ix, iy)] = 0.9
    g = claimed_goal(m, (12, 6, 1), pos, (1500.0, 4500.0), np.array([[8500.0, 4500.0, 0.0]]), 500.0, 16000.0, 1, 1.0)
    assert g.cell == _flat(4, 4)
    assert g.condition.get(P.PROB) == 0.6


def test_no_other_vessel_sensed_no_claimed_goal():
    pos, m = _cells(12, 6), _two_blobs()
    assert claimed_goal(m, (12, 6, 1), pos, VESSEL, np.zeros((0, 3)), 1000.0, 16000.0, 1, 1.0) is None


def test_cells_within_t_physical_and_registered_returns_are_passed_over():
    """T_physical 2 km: of the vessel's block, (1, 1) lies 1.80 km off, within it; (1, 0)
    (hypot(1.0, 2.5) = 2.69 km), (0, 1) (hypot(2.0, 1.5) = 2.50 km) and (0, 0) (hypot(2.0,
    2.5) = 3.20 km) lie beyond. With (0, 1) a registered return, the boxes of columns
    (0, 0)-(1, 1) hold the other three (mass 1.5), the nearest column is (1, 1), and in its
    box (1, 0) and (0, 0) tie at 0.5: the nearer, (1, 0), is the goal. With (1, 0) a return
    too, (0, 0); with all three, the claimed water holds no candidate and there is no goal."""
    pos, m = _cells(12, 6), _two_blobs()
    seen = np.zeros(72, dtype=bool)
    seen[_flat(0, 1)] = True
    assert claimed_goal(m, (12, 6, 1), pos, VESSEL, OTHER, 2000.0, 16000.0, 1, 1.0, seen).cell == _flat(1, 0)
    seen[_flat(1, 0)] = True
    assert claimed_goal(m, (12, 6, 1), pos, VESSEL, OTHER, 2000.0, 16000.0, 1, 1.0, seen).cell == _flat(0, 0)
    seen[_flat(0, 0)] = True
    assert claimed_goal(m, (12, 6, 1), pos, VESSEL, OTHER, 2000.0, 16000.0, 1, 1.0, seen) is None


T_PHYS = 3000.0


def _fleet(n_vessels=2, **org):
    """A 30 x 16 km area at P_ND 0.05, hot spots of 0.6 at (4, 3) km (radius 2 km) and of
    0.95 at (20, 12) km (2.5 km), and one column of 0.95 at (8.5, 13.5) km (radius 0.6 km:
    no other column's centre); v0 at (8, 8) km, v1 at (20, 6) km. The broad 0.95 spot is
    12.6 km from v0 and 6 km from v1 (v1's water); the 0.6 spot 6.4 km from v0 and 16.3 km
    from v1, and the single column 5.5 km from v0 and 13.7 km from v1 (both v0's)."""
    vessels = [{"id": "v0", "start_m": [8000.0, 8000.0, 0.0], "heading_deg": 0.0},
               {"id": "v1", "start_m": [20000.0, 6000.0, 0.0], "heading_deg": 180.0}][:n_vessels]
    return Scenario.model_validate({
        "grid": {"size_m": [30000.0, 16000.0, 195.0], "prior": 0.05,
                 "hotspots": [{"x_m": 4000.0, "y_m": 3000.0, "radius_m": 2000.0, "p": 0.6},
                              {"x_m": 20000.0, "y_m": 12000.0, "radius_m": 2500.0, "p": 0.95},
                              {"x_m": 8500.0, "y_m": 13500.0, "radius_m": 600.0, "p": 0.95}]},
        "sensing": {"t_physical_m": T_PHYS, "t_virtual_m": 16000.0},
        "org": dict(org), "speculation": {"enabled": False}, "vessels": vessels})


def _reference_goal(w, stim, reach):
    """The claimed goal by its definition, in loops: the cells v0 sensed (its internal map
    after the first sense) that v1 is not nearer to, beyond T_physical; each column's box
    of (2 reach + 1)^2 columns summed over them; the largest, the nearest column among
    equals; in its box the most probable such cell, the nearest among equals."""
    g = w.grid
    me, other = np.asarray(stim.vessel.position[:2]), np.asarray(stim.others[0][:2])
    known = {int(i): float(p) for i, p in zip(stim.idx, stim.prob)}
    pos = g.positions()

    def mine(i):
        return math.dist(pos[i, :2], other) >= math.dist(pos[i, :2], me)

    def dist(i):
        return math.dist(pos[i, :2], me)

    best = None
    for cx in range(g.nx):
        for cy in range(g.ny):
            box = [g.flat_index(x, y, z) for x in range(cx - reach, cx + reach + 1)
                   for y in range(cy - reach, cy + reach + 1) for z in range(g.nz)
                   if 0 <= x < g.nx and 0 <= y < g.ny]
            box = [int(i) for i in box if int(i) in known and mine(int(i))]
            cand = [i for i in box if dist(i) > T_PHYS and known[i] > 0]
            if not cand:
                continue
            key = (-sum(known[i] for i in box), dist(int(g.flat_index(cx, cy, 0))))
            if best is None or key < best[0]:
                best = (key, cand)
    cand = best[1]
    return min(cand, key=lambda i: (-known[i], dist(i), i))


def test_a_fleet_vessel_takes_the_densest_water_it_claims_as_its_goal():
    w, stim, _, cell = first_goal(_fleet())
    assert len(stim.others) == 1  # v1 is sensed (12.2 km off, within T_virtual)
    assert cell == _reference_goal(w, stim, round(T_PHYS / w.grid.cell_x))
    x, y, _ = w.grid.positions()[cell]
    assert math.hypot(x - 4000.0, y - 3000.0) <= 2000.0  # in v0's own hot spot


def test_without_the_option_or_alone_the_goal_is_the_seeds():
    """Without the option v0's goal is VI.C.1's, the far stimulus the instincts rank best:
    the single column of 0.95, far less water than the 0.6 spot. A vessel alone has no
    claims, and the option changes nothing for it."""
    w, _, _, cell = first_goal(_fleet(claimed_goal=False))
    assert tuple(w.grid.positions()[cell][:2]) == (8500.0, 13500.0)
    _, _, _, alone_on = first_goal(_fleet(n_vessels=1))
    _, _, _, alone_off = first_goal(_fleet(n_vessels=1, claimed_goal=False))
    assert alone_on == alone_off


def test_the_default_and_the_paper_scenarios_pin():
    """Shipped on; the paper-fig scenarios keep VI.C.1's goal (the seed's ORG)."""
    assert _fleet().org.claimed_goal is True
    for name in ("paper-fig13", "paper-fig15", "paper-fig8"):
        assert load_scenario(name).org.claimed_goal is False
