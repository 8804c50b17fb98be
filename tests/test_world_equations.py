"""The world's equations against numbers worked out by hand from the seed."""

import math

import numpy as np
import pytest

from schemas.scenario import Scenario
from world.bayes import bayes_no_detection
from world.detection import PdModel, directional_gain
from world.physics import Move, VesselState, filter_move, snap_sonar_depth
from world.world import World


def test_bayes_update_by_hand():
    # P = 0.7, Pd = 0.5, Pfa = 1e-5: 0.35 / (0.35 + 0.99999 * 0.3)
    assert bayes_no_detection(0.7, 0.5, 1e-5) == pytest.approx(0.35 / 0.649997, rel=1e-12)
    # Pd = 0: only the false-alarm term moves it, (0.7) / (0.7 + 0.99999 * 0.3)
    assert bayes_no_detection(0.7, 0.0, 1e-5) == pytest.approx(0.7 / 0.999997, rel=1e-12)
    # Pd = 0.99 twice in turn
    p1 = 0.007 / (0.007 + 0.99999 * 0.3)
    p2 = 0.01 * p1 / (0.01 * p1 + 0.99999 * (1 - p1))
    assert bayes_no_detection(bayes_no_detection(0.7, 0.99), 0.99) == pytest.approx(p2, rel=1e-12)


def test_pd_from_gaussian_target_strength():
    pd = PdModel(0.0, 6.0, 0.99)
    # Pd = Phi(SE / 6): Phi(0) = 0.5, Phi(1) = 0.841345, Phi(-1) = 0.158655
    assert pd(0.0) == pytest.approx(0.5, abs=1e-4)
    assert pd(6.0) == pytest.approx(0.841345, abs=1e-4)
    assert pd(-6.0) == pytest.approx(0.158655, abs=1e-4)
    assert pd(30.0) == pytest.approx(0.99)  # capped
    shifted = PdModel(3.0, 6.0, 0.99)  # mean TS 3 dB: Pd(SE=-3) = 0.5
    assert shifted(-3.0) == pytest.approx(0.5, abs=1e-4)


def test_directional_gain_table_and_folding():
    table = [-9.3, -5.2, -2.8, -1.3, -0.2, 0.5, 0.9, 1.2, 1.5, 1.7]
    assert directional_gain(0.0, table) == pytest.approx(-9.3)
    assert directional_gain(90.0, table) == pytest.approx(1.7)
    assert directional_gain(15.0, table) == pytest.approx((-5.2 - 2.8) / 2)
    assert directional_gain(165.0, table) == pytest.approx((-5.2 - 2.8) / 2)  # folds to 15
    assert directional_gain(180.0, table) == pytest.approx(-9.3)
    assert directional_gain(47.0, table) == pytest.approx(-0.2 + 0.7 * (0.5 + 0.2))


def test_filter_speed_and_inertia_by_hand():
    st = VesselState((5000.0, 5000.0, 0.0), (0.0, 400.0, 0.0), 90.0, 10.0)
    out = filter_move(st, Move((1000.0, 0.0), 10.0), step_m=400.0, inertia=0.6,
                      size=(16000.0, 16000.0, 195.0), sonar_depths=np.array([10.0, 30.0]))
    # magnitude set to s = 400 keeping direction, then 0.4 * (400, 0) + 0.6 * (0, 400)
    assert out.velocity[:2] == pytest.approx((160.0, 240.0))
    assert out.position == pytest.approx((5160.0, 5240.0, 0.0))
    assert out.heading_deg == pytest.approx(math.degrees(math.atan2(240, 160)))


def test_filter_keeps_vessel_inside_and_at_surface():
    st = VesselState((15900.0, 100.0, 0.0), (400.0, 0.0, 0.0), 0.0, 10.0)
    out = filter_move(st, Move((400.0, -400.0), 10.0), 400.0, 0.6, (16000.0, 16000.0, 195.0), np.array([10.0]))
    assert 0 <= out.position[0] <= 16000 and 0 <= out.position[1] <= 16000
    assert out.position[2] == 0.0 and out.velocity[2] == 0.0


def test_zero_request_keeps_heading():
    st = VesselState((5000.0, 5000.0, 0.0), (0.0, 400.0, 0.0), 90.0, 10.0)
    out = filter_move(st, Move((0.0, 0.0), 10.0), 400.0, 0.6, (16000.0, 16000.0, 195.0), np.array([10.0]))
    assert out.velocity[:2] == pytest.approx((0.0, 400.0))


def test_sonar_depth_clamped_and_snapped():
    depths = np.array([10.0, 30.0, 50.0, 70.0])
    assert snap_sonar_depth(-5.0, depths) == 10.0
    assert snap_sonar_depth(44.0, depths) == 50.0
    assert snap_sonar_depth(500.0, depths) == 70.0


def test_impossible_move_rejected_and_state_kept():
    w = World(Scenario())
    before = w.snapshot()
    with pytest.raises(ValueError, match="non-finite"):
        w.step({"v0": Move((float("nan"), 1.0), 10.0)})
    assert w.iteration == before.iteration
    np.testing.assert_array_equal(w.p_global, before.p_global)


def _one_cell_world(**sensing):
    sc = Scenario.model_validate({
        "grid": {"size_m": [3000.0, 3000.0, 195.0], "depths_m": [30.0]},
        "sensing": sensing or {"t_physical_m": 3000.0, "t_virtual_m": 16000.0},
        "vessels": [{"id": "a", "start_m": [1500.0, 500.0, 0.0], "heading_deg": 90.0},
                    {"id": "b", "start_m": [1500.0, 2500.0, 0.0], "heading_deg": -90.0}],
    })
    return sc, World(sc)


def test_pings_update_only_within_t_physical_and_start_after_first_iteration():
    sc = Scenario.model_validate({
        "grid": {"size_m": [16000.0, 16000.0, 195.0]},
        "sensing": {"t_physical_m": 3000.0, "t_virtual_m": 16000.0},
        "vessels": [{"id": "v0", "start_m": [8000.0, 8000.0, 0.0], "heading_deg": 0.0}],
    })
    w = World(sc)
    assert np.all(w.p_global == 0.7)  # no ping at iteration 0 (the first)
    w.step({"v0": Move((400.0, 0.0), 10.0)})
    d = np.hypot(w.positions[:, 0] - w.vessels["v0"].position[0], w.positions[:, 1] - w.vessels["v0"].position[1])
    assert np.all(w.p_global[d >= 3000.0] == 0.7)
    assert np.all(w.p_global[d < 3000.0] < 0.7)


def test_several_vessels_apply_updates_in_turn():
    sc, w = _one_cell_world()
    # 9 cells; both vessels stay inside, all cells within 3 km of both
    w.step({"a": Move((0.0, 1.0), 10.0), "b": Move((0.0, -1.0), 10.0)})
    # recompute each vessel's Pd for each cell independently of the world's ping code
    expect = np.full(w.grid.n, 0.7)
    for vid in ("a", "b"):
        st = w.vessels[vid]
        rx, ry = w.positions[:, 0] - st.position[0], w.positions[:, 1] - st.position[1]
        r = np.hypot(rx, ry)
        bearing = np.degrees(np.arctan2(ry, rx))
        dtheta = np.abs(np.mod(bearing - st.heading_deg + 180, 360) - 180)
        se = w.table.lookup(st.position[0], st.position[1], st.sonar_depth_m, bearing, r, w.depth_idx)
        se = se + directional_gain(dtheta, sc.sonar.directional_gain_db)
        pd = np.array([min(0.99, 0.5 * (1 + math.erf(s / (6 * math.sqrt(2))))) for s in se])
        inside = r < 3000.0
        expect[inside] = (1 - pd[inside]) * expect[inside] / ((1 - pd[inside]) * expect[inside]
                                                             + (1 - 1e-5) * (1 - expect[inside]))
    np.testing.assert_allclose(w.p_global, expect, rtol=2e-4)


def test_false_targets_keep_their_probability():
    sc = Scenario.model_validate({"grid": {"false_targets": [[8, 8, 0]]},
                                  "vessels": [{"id": "v0", "start_m": [8500.0, 7000.0, 0.0], "heading_deg": 90.0}]})
    w = World(sc)
    for _ in range(5):
        w.step({"v0": Move((0.0, 400.0), 10.0)})
    ft = w.grid.flat_index(8, 8, 0)
    neighbour = w.grid.flat_index(8, 8, 1)
    p = 0.7
    for _ in range(int(w.last_ping["v0"][ft] > 0) * 5):  # Pd = 0: only the false-alarm term acts
        p = p / (p + 0.99999 * (1 - p))
    assert w.last_ping["v0"][ft] == 5
    assert w.p_global[ft] == pytest.approx(p, rel=1e-12)
    assert w.p_global[neighbour] < 0.5


def test_snapshot_restore_reproduces_the_future():
    w = World(Scenario())
    for _ in range(3):
        w.step({"v0": Move((300.0, 300.0), 10.0)})
    snap = w.snapshot()
    for _ in range(4):
        w.step({"v0": Move((-300.0, 100.0), 30.0)})
    after = (w.p_global.copy(), w.vessels["v0"])
    w.restore(snap)
    assert w.iteration == 3
    for _ in range(4):
        w.step({"v0": Move((-300.0, 100.0), 30.0)})
    np.testing.assert_array_equal(w.p_global, after[0])
    assert w.vessels["v0"] == after[1]


def test_sensing_thresholds():
    sc = Scenario.model_validate({"sensing": {"t_physical_m": 3000.0, "t_virtual_m": 5000.0},
                                  "vessels": [{"id": "v0", "start_m": [8000.0, 8000.0, 0.0], "heading_deg": 0.0}]})
    w = World(sc)
    st = w.sense("v0")
    assert st.n > 0 and np.all(st.dist <= 5000.0)
    d = np.hypot(w.positions[:, 0] - 8000.0, w.positions[:, 1] - 8000.0)
    assert st.n == int((d <= 5000.0).sum())
    # dTHETA: the angle between heading (east) and the bearing, in [0, 180]
    k = np.argmin(np.abs(st.pos[:, 0] - 8500.0) + np.abs(st.pos[:, 1] - 8500.0))
    assert st.dtheta[k] == pytest.approx(45.0)
