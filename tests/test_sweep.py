"""Sweep width and bound against numbers worked out by hand (world/sweep.py)."""

import math

import numpy as np
import pytest

from schemas.scenario import Scenario
from world.sonar import SETable
from world.sweep import bound_t90, prior_area_90, se_many, sweep_width
from world.world import World


def _flat_table(se_db: float, size=16000.0) -> SETable:
    """A tiny SE table with the same SE everywhere: with Pd capped at 1 and pings only
    within T_physical, a huge SE makes a definite-range ("cookie cutter") detector."""
    ranges = 500.0 * (np.arange(30) + 0.5)
    depths = 15.0 * (np.arange(13) + 1.0)
    px = py = np.array([size / 4, 3 * size / 4])
    sd = np.array([10.0, 50.0])
    az = np.array([0.0, 90.0, 180.0, 270.0])
    se = np.full((2, 2, 2, 4, 30, 13), se_db)
    return SETable(px, py, sd, az, ranges, depths, se, source="test")


def _scenario(t_phys=3000.0, dt=90.0, gain=None, cap=1.0, **grid):
    sonar = {"pd_cap": cap}
    if gain is not None:
        sonar["directional_gain_db"] = gain
    return Scenario.model_validate({
        "grid": grid or {}, "sonar": sonar, "physics": {"dt_s": dt},
        "sensing": {"t_physical_m": t_phys, "t_virtual_m": 16000.0},
        "vessels": [{"id": "v0", "start_m": [8000.0, 8000.0, 0.0], "heading_deg": 90.0}],
    })


def test_definite_range_detector_has_sweep_width_2R():
    R = 3000.0
    w = World(_scenario(R), table=_flat_table(200.0))
    W = sweep_width(w).width_m
    # Pd = 1 at every ping within R, pings s = 399.6 m apart: q(x) = 1 wherever the chord
    # 2 sqrt(R^2 - x^2) holds at least one ping, i.e. except within s^2 / (8 R) = 6.7 m of
    # the edge on each side. So W = 2R to within 2 * 6.7 m.
    assert abs(W - 2 * R) <= 2 * 399.6 ** 2 / (8 * R) + 1.0
    assert W == pytest.approx(6000.0, rel=3e-3)


def test_definite_range_converges_to_2R_with_short_steps():
    R = 5000.0
    w = World(_scenario(R, dt=10.0), table=_flat_table(200.0))  # s = 44.4 m
    # the table is the same everywhere, so one pass stands for all
    assert sweep_width(w, headings=(90.0,), max_points=1).width_m == pytest.approx(2 * R, abs=1.0)


def test_constant_pd_detector_matches_the_analytic_lateral_range_curve():
    # SE constant and no directional gain: every ping within R detects with
    # p = Phi(SE / 6 dB). Over a uniform ping phase, the chord L(x) = 2 sqrt(R^2 - x^2)
    # holds k = floor(L / s) pings, or k + 1 with probability frac(L / s), so
    # E q(x) = 1 - (1 - p)^k (1 - f p). W = integral of that, done here on a fine grid.
    R, se = 3000.0, 3.0
    w = World(_scenario(R, gain=[0.0] * 10), table=_flat_table(se))
    p = 0.5 * (1 + math.erf(se / (6.0 * math.sqrt(2))))
    s = w.step_m
    x = np.linspace(-R, R, 200001)
    L = 2 * np.sqrt(np.maximum(R * R - x * x, 0.0))
    k = np.floor(L / s)
    f = L / s - k
    q = 1 - (1 - p) ** k * (1 - f * p)
    expected = float(np.sum((q[1:] + q[:-1]) / 2 * np.diff(x)))
    got = sweep_width(w, headings=(90.0,), max_points=1, phases=64).width_m
    assert got == pytest.approx(expected, rel=5e-3)
    assert got < 2 * R


def test_se_many_equals_the_tables_own_lookup():
    sc = _scenario(6000.0)
    w = World(sc)
    rng = np.random.default_rng(1)
    vx, vy = rng.uniform(0, 16000, 7), rng.uniform(0, 16000, 7)
    bearing = rng.uniform(-180, 180, (7, 5))
    rr = rng.uniform(0, 14000, (7, 5))
    di = rng.integers(0, 13, 5)
    got = se_many(w.table, vx, vy, 30.0, bearing, rr, di)
    for n in range(7):
        np.testing.assert_allclose(got[n], w.table.lookup(vx[n], vy[n], 30.0, bearing[n], rr[n], di))


def test_bound_uniform_prior():
    w = World(_scenario(3000.0), table=_flat_table(200.0))
    # 16 x 16 cells of 1 km^2, uniform prior: 90% of the mass is in ceil(0.9 * 256) = 231 cells
    assert prior_area_90(w) == pytest.approx(231e6)
    W = 6000.0
    b = bound_t90(w, W)
    assert b["t90"] == math.ceil(231e6 / (W * w.step_m))  # 231e6 / (6000 * 399.6) = 96.3 -> 97
    assert b["t90"] == 97
    assert bound_t90(w, W, vessels=3)["t90"] == math.ceil(231e6 / (3 * W * w.step_m))


def _one_hot_cell_world() -> World:
    """10 x 10 cells of prior 0.001 and a hot spot of 0.99 (radius 100 m) at the centre of
    cell (4, 4); the vessel at the area's centre."""
    sc = _scenario(3000.0, size_m=(10000.0, 10000.0, 195.0), prior=0.001,
                   hotspots=[{"x_m": 4500.0, "y_m": 4500.0, "radius_m": 100.0, "p": 0.99}])
    sc.vessels[0].start_m = (5000.0, 5000.0, 0.0)
    return World(sc, table=_flat_table(200.0, 10000.0))


def test_bound_hot_spot_prior_needs_only_the_hot_cell():
    # 10 x 10 cells with prior 0.001 and one hot spot of 0.99 (radius 100 m) at the centre
    # of cell (4, 4): total mass ~ 0.99 + 99 * 0.001 = 1.089, 90% of it = 0.98 < 0.99, so
    # clearing that one cell would do: A90 = 1 km^2.
    w = _one_hot_cell_world()
    assert prior_area_90(w) == pytest.approx(1e6)
    assert bound_t90(w, 6000.0)["t90"] == 1


def _two_depth_table(se_shallow: float, se_deep: float, size=16000.0) -> SETable:
    """_flat_table with SE ``se_shallow`` at the 10 m sonar depth and ``se_deep`` at 50 m."""
    t = _flat_table(0.0, size)
    se = t.se.copy()
    se[:, :, 0], se[:, :, 1] = se_shallow, se_deep
    return SETable(t.platform_x, t.platform_y, t.sonar_depths, t.azimuths_deg, t.ranges, t.depths, se, "test")


def test_the_widest_sweep_is_at_the_depth_that_sees_and_equal_depths_count_once():
    from world.sweep import distinct_sonar_depths, widest_sweep

    R = 3000.0
    # at 10 m the sonar hears nothing (Pd ~ 0, W ~ 0); at 50 m it is a cookie cutter (W = 2R)
    w = World(_scenario(R), table=_two_depth_table(-200.0, 200.0))
    assert w.vessels["v0"].sonar_depth_m == 10.0 and sweep_width(w).width_m < 1.0
    wide = widest_sweep(w)
    assert wide.sonar_depth_m == 50.0 and wide.width_m == pytest.approx(6000.0, rel=3e-3)
    assert distinct_sonar_depths(w.table) == [10.0, 50.0]
    same = World(_scenario(R), table=_two_depth_table(200.0, 200.0))
    assert distinct_sonar_depths(same.table) == [10.0]  # the same SE: the same W, computed once
    assert widest_sweep(same).sonar_depth_m == 10.0
    # the bound follows the widest W: a uniform 16 x 16 km area, one vessel
    b = bound_t90(w, wide.width_m)
    assert b["t90"] == math.ceil(0.9 * 16000.0 ** 2 / (wide.width_m * w.step_m))


def test_the_baselines_sail_at_the_widest_depth_when_asked():
    from planners import HedacPlanner, LawnmowerPlanner

    w = World(_scenario(3000.0), table=_two_depth_table(-200.0, 200.0))
    stim = w.sense("v0")
    with pytest.raises(ValueError, match="sweep width above 0"):
        LawnmowerPlanner().reset(w)  # at 10 m this sonar detects nothing: no lanes to space
    own = LawnmowerPlanner(sweep_width_m=6000.0)
    own.reset(w)
    assert own.decide("v0", stim, w).sonar_depth_m == 10.0 and own.params()["sonar_depth_m"] is None
    deep = LawnmowerPlanner(sonar_depth_m="widest")
    deep.reset(w)
    assert deep.decide("v0", stim, w).sonar_depth_m == 50.0
    # lanes spaced by the W of the depth it sails at: 16 km in ceil(16 / 6) = 3 lanes
    assert deep.sweep_width_m == pytest.approx(6000.0, rel=3e-3)
    assert deep.params()["lane_spacing_m"] == [pytest.approx(16000.0 / 3)]
    fixed = LawnmowerPlanner(sonar_depth_m=47.0)  # snapped to the table's 50 m
    fixed.reset(w)
    assert fixed.depth == 50.0
    h = HedacPlanner(sonar_depth_m="widest")
    h.reset(w)
    assert h.decide("v0", stim, w).sonar_depth_m == 50.0 and h.sweep_width_m == pytest.approx(6000.0, rel=3e-3)
    with pytest.raises(ValueError, match="sonar_depth_m 'deepest'"):
        LawnmowerPlanner(sonar_depth_m="deepest").reset(w)
    # the world takes the depth at the next step
    assert w.step({"v0": deep.decide("v0", stim, w)})["v0"].sonar_depth_m == 50.0


def test_sonar_depths_with_the_same_se_share_a_class():
    t = _flat_table(0.0)
    se = np.concatenate([t.se, t.se[:, :, :1]], axis=2)  # a third sonar depth, the same as the first
    se[:, :, 1] = 5.0
    three = SETable(t.platform_x, t.platform_y, np.array([10.0, 50.0, 90.0]), t.azimuths_deg, t.ranges, t.depths,
                    se, "test")
    assert three.sonar_depth_class.tolist() == [0, 1, 0]
    se2 = se.copy()
    se2[1, 1, 2, 3, 29, 12] += 1e-9  # one value in one corner differs: another sonar
    assert SETable(t.platform_x, t.platform_y, three.sonar_depths, t.azimuths_deg, t.ranges, t.depths, se2,
                   "test").sonar_depth_class.tolist() == [0, 1, 2]


def test_the_bound_with_end_caps_by_hand():
    # a uniform 16 x 12 km area (192 cells of 1 km^2): A90 = ceil(0.9 * 192) = 173 km^2; one
    # vessel of W = 6 km at a 399.6 m step clears 2.3976 km^2 an iteration: 173 / 2.3976 =
    # 72.2 -> 73; less one end cap, the disk of radius W / 2 (28.27 km^2): 60.4 -> 61
    w = World(_scenario(3000.0, size_m=(16000.0, 12000.0, 195.0)), table=_flat_table(200.0))
    assert w.step_m == pytest.approx(399.6)
    b = bound_t90(w, 6000.0)
    rate = 6000.0 * w.step_m
    assert b == pytest.approx({
        "sweep_width_m": 6000.0, "t90": 73, "t90_end_caps": 61, "area_90_m2": 173e6, "area_m2": 192e6,
        "clear_rate_m2_per_iteration": rate})
    # three vessels: three end caps, three times the rate: 173 / 7.19 = 24.1 -> 25, and
    # (173 - 84.8) / 7.19 = 12.3 -> 13
    b3 = bound_t90(w, 6000.0, vessels=3)
    assert (b3["t90"], b3["t90_end_caps"]) == (25, 13)
    # end caps larger than A90: no iteration needed by that bound, not a negative one
    # (the one-hot-cell world: A90 = 1 km^2 against a 28.27 km^2 cap)
    hot = _one_hot_cell_world()
    assert prior_area_90(hot) == pytest.approx(1e6)
    assert bound_t90(hot, 6000.0)["t90_end_caps"] == 0
    # a sonar that sweeps nothing has no bound
    none = bound_t90(w, 0.0)
    assert none["t90"] is None and none["t90_end_caps"] is None


def _loop_q(pd_fn, x, s, R, phases):
    """q(x) by its definition, one ping at a time: phase k puts the pings at (i + (k + 1/2) / P) s
    along the track; those within range R of the target count; q = 1 - prod (1 - Pd)."""
    out = []
    for xm in x:
        qs = []
        for k in range(phases):
            miss = 1.0
            for i in range(-50, 51):
                a = (i + (k + 0.5) / phases) * s
                if math.hypot(a, xm) < R:
                    miss *= 1.0 - min(max(pd_fn(a, xm), 0.0), 1.0)
            qs.append(1.0 - miss)
        out.append(sum(qs) / phases)
    return np.array(out)


def test_the_lateral_range_curve_against_its_definition():
    from world.sweep import lateral_range_curve

    s, R = 400.0, 2300.0

    def pd_fn(a, x):  # a Pd that changes along the track (ahead and astern differ) and is
        return 0.3 + 0.25 * math.sin(a / 700.0) + 0.1 * math.cos(x / 900.0)  # above 0 and below 1

    def ping_pd(along, lateral):
        return np.array([[pd_fn(a, x) for x in lateral] for a in along])

    x = np.array([0.0, 650.0, 1700.0, 2250.0, 2400.0])
    for phases in (1, 3, 8):
        q = lateral_range_curve(ping_pd, x, s, R, phases)
        assert q.shape == (5,)
        assert q == pytest.approx(_loop_q(pd_fn, x, s, R, phases), abs=1e-12)
    assert lateral_range_curve(ping_pd, x, s, R, 3)[-1] == 0.0  # beyond the reach: no ping
    # a ping exactly at the reach does not count (range < R): one phase, pings at (i + 1/2) s,
    # R = 2.5 s: four pings of 0.5 within range at x = 0, not six
    q = lateral_range_curve(lambda a, lat: np.full((len(a), len(lat)), 0.5), np.array([0.0]), s, 2.5 * s, 1)
    assert q[0] == pytest.approx(1 - 0.5 ** 4)
    # a Pd above 1 is capped at 1 (a sure detection), below 0 at 0
    q = lateral_range_curve(lambda a, lat: np.full((len(a), len(lat)), 1.2), np.array([0.0]), s, R, 2)
    assert q[0] == 1.0
    q = lateral_range_curve(lambda a, lat: np.full((len(a), len(lat)), -0.2), np.array([0.0]), s, R, 2)
    assert q[0] == 0.0
