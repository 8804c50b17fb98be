"""Search measures: POS(t) and the mean time to detection (world/measures.py), by hand and
by a Monte Carlo of targets drawn from the prior along a recorded run."""

import json

import numpy as np
import pytest

from planners.base import Planner
from schemas.scenario import Scenario
from services.runs.baseline import run_planned
from world.measures import mean_time_to_detection, pos, posterior_from_miss
from world.physics import Move, VesselState
from world.sonar.table import SETable
from world.world import World

# standard normal CDF values (tables): Phi(0.5), Phi(1)
PHI_05 = 0.6914624612740131
PHI_1 = 0.8413447460685429


class East(Planner):
    name = "east"

    def decide(self, vid, stim, world):
        return Move(velocity=(world.step_m, 0.0), sonar_depth_m=10.0)


def _two_cells(false_target: bool = False):
    """Two 1 km cells in a row, P0 = 0.7 and 0.9; a vessel at (500, 500) heading east,
    500 m steps, T_physical 1000 m; SE 6 dB at range 0 falling linearly to 0 dB at 1 km,
    no directional gain, Pd = Phi(SE / 6). Ping 1 from (1000, 500) reaches both cells at
    500 m (SE 3, Pd Phi(0.5)); ping 2 from (1500, 500) reaches cell 1 at 0 m (Pd Phi(1)),
    cell 0 sits at exactly T_physical and is not reached."""
    sc = Scenario.model_validate({
        "name": "two-cells",
        "grid": {"size_m": [2000.0, 1000.0, 195.0], "cell_m": [1000.0, 1000.0], "depths_m": [30.0],
                 "prior": 0.7, "hotspots": [{"x_m": 1500.0, "y_m": 500.0, "radius_m": 100.0, "p": 0.9}],
                 "false_targets": [[1, 0, 0]] if false_target else []},
        "sonar": {"directional_gain_db": [0.0] * 10, "sonar_depths_m": [10.0]},
        "physics": {"speed_mps": 5.0, "dt_s": 100.0},
        "sensing": {"t_physical_m": 1000.0, "t_virtual_m": 16000.0},
        "speculation": {"enabled": False}, "run": {"iterations": 2},
        "vessels": [{"id": "v0", "start_m": [500.0, 500.0, 0.0], "heading_deg": 0.0, "sonar_depth_m": 10.0}],
    })
    se = np.zeros((1, 1, 1, 4, 2, 1))
    se[..., 0, 0], se[..., 1, 0] = 6.0, 0.0
    table = SETable(np.array([1000.0]), np.array([500.0]), np.array([10.0]), np.array([0.0, 90.0, 180.0, 270.0]),
                    np.array([0.0, 1000.0]), np.array([30.0]), se, source="test")
    return sc, table


def test_pos_two_cells_two_pings_by_hand(tmp_path):
    sc, table = _two_cells()
    s = run_planned(sc, East(), tmp_path / "run", table=table, plots=False)
    miss0, miss1 = 1 - PHI_05, (1 - PHI_05) * (1 - PHI_1)
    expect = [0.0, 1 - (0.7 * (1 - PHI_05) + 0.9 * (1 - PHI_05)) / 1.6, 1 - (0.7 * miss0 + 0.9 * miss1) / 1.6]
    assert s["pos_by_iteration"] == pytest.approx(expect, abs=1e-6)
    assert expect[2] == pytest.approx(0.837480, abs=1e-6)  # the numbers worked out on paper
    # MTTD over the 2-iteration horizon: (1 - 0) + (1 - POS(1)) + (1 - POS(2))
    assert s["mean_time_to_detection"] == pytest.approx(3 - expect[1] - expect[2], abs=1e-6)
    assert s["mean_time_to_detection"] == pytest.approx(1.471058, abs=1e-6)
    # the posterior the world keeps is the closed form of the miss product (Pfa 1e-5)
    w = World(sc, table)
    w.step({"v0": Move((500.0, 0.0), 10.0)})
    w.step({"v0": Move((500.0, 0.0), 10.0)})
    assert w.miss == pytest.approx([miss0, miss1], abs=1e-6)
    assert list(w.pings) == [1, 2]
    p0 = np.array([0.7, 0.9])
    m = np.array([miss0, miss1])
    n = np.array([1, 2])
    by_hand = p0 * m / (p0 * m + (1 - p0) * (1 - 1e-5) ** n)
    assert w.p_global == pytest.approx(by_hand, rel=1e-5)
    assert posterior_from_miss(w.prior, w.miss, w.pings, w.pfa) == pytest.approx(by_hand, rel=1e-5)


def test_false_targets_are_never_detected(tmp_path):
    sc, table = _two_cells(false_target=True)
    s = run_planned(sc, East(), tmp_path / "run", table=table, plots=False)
    assert s["pos_by_iteration"][2] == pytest.approx(1 - (0.7 * (1 - PHI_05) + 0.9) / 1.6, abs=1e-6)


def test_pos_and_mttd_functions():
    assert pos([0.5, 0.5], [1.0, 1.0]) == 0.0
    assert pos([0.2, 0.6], [0.0, 0.5]) == pytest.approx(1 - 0.3 / 0.8)
    # one ping with POS 1 at iteration 1: the mean time to detection is 1 iteration
    assert mean_time_to_detection([0.0, 1.0, 1.0, 1.0]) == 1.0
    assert mean_time_to_detection([0.0, 0.5, 0.75]) == pytest.approx(1.75)


def test_snapshot_carries_the_measures():
    sc, table = _two_cells()
    w = World(sc, table)
    w.step({"v0": Move((500.0, 0.0), 10.0)})
    snap = w.snapshot()
    w.step({"v0": Move((500.0, 0.0), 10.0)})
    w.restore(snap)
    assert w.miss == pytest.approx([1 - PHI_05, 1 - PHI_05], abs=1e-6)
    # older snapshots without the measures restart them
    d = snap.to_dict()
    del d["miss"], d["pings"]
    from world.world import WorldSnapshot

    w.restore(WorldSnapshot.from_dict(d))
    assert list(w.miss) == [1.0, 1.0] and list(w.pings) == [0, 0]


def _recorded_run(tmp_path):
    """Two lawnmower vessels for 30 iterations on paper-fig15's world (T_physical 6 km, so
    Pd runs from the cap down to ~0.15 at the fringe) with hot spots and false targets."""
    from planners import LawnmowerPlanner
    from world.fleet import with_vessels
    from world.scenarios import load_scenario

    sc = with_vessels(load_scenario("paper-fig15"), 2)
    sc.grid.hotspots = [{"x_m": 4000.0, "y_m": 5000.0, "radius_m": 2500.0, "p": 0.95},
                        {"x_m": 12000.0, "y_m": 3000.0, "radius_m": 1500.0, "p": 0.9}]
    sc.grid.prior = 0.4
    sc.grid.false_targets = [[3, 2, 0], [5, 5, 1], [12, 1, 3]]
    sc.run.iterations = 30
    out = tmp_path / "run"
    s = run_planned(sc, LawnmowerPlanner(), out, plots=False)
    return sc, out, s


def test_monte_carlo_reproduces_pos_and_the_posterior(tmp_path):
    """Targets drawn from the prior (each cell independently holds one with P0_c), then
    along the recorded run each ping draws a detection in every cell it reaches: with Pd
    (recomputed from trajectory.jsonl with the world's ping model) in a cell holding a
    target, with Pfa (1e-5, Appendix B) in an empty one (a false alarm).

    Compared, within three standard errors:
    - the fraction of the present targets truly detected by iteration t against
      summary.json's POS(t) for every t (false alarms are not detections of a target);
    - among the cells where no detection (true or false) was declared by the end, the
      number holding a target against the sum of the final P_ND of those cells, overall
      and in bins of P_ND. The world's P_ND is the Bayes posterior of exactly this
      experiment (Pfa included), so the comparison is exact in expectation. Drawing no
      false alarms would shift it by (1 - Pfa)^n, under 0.05% here: below the test's
      resolution, so the test cannot tell Pfa = 1e-5 from 0."""
    sc, out, s = _recorded_run(tmp_path)
    world = World(sc)
    rows = [json.loads(line) for line in (out / "trajectory.jsonl").read_text().splitlines()]
    pings = {}  # iteration -> [(idx, pd)] in vessel-id order, as the world pings
    for r in sorted(rows, key=lambda r: (r["iteration"], r["vessel"])):
        st = VesselState(tuple(r["position"]), tuple(r["velocity"]), r["heading_deg"], r["sonar_depth_m"])
        pings.setdefault(r["iteration"], []).append(world.ping_pd(st))
    H = s["iterations"]
    prior = world.prior
    rng = np.random.default_rng(20240611)
    N = 3000
    present = rng.random((N, prior.size)) < prior
    detected = np.zeros_like(present)
    alarmed = np.zeros_like(present)
    per_trial_targets = present.sum(axis=1).astype(float)
    n_pd_mid = 0
    for t in range(1, H + 1):
        for idx, pd in pings[t]:
            n_pd_mid += int(((pd > 0.05) & (pd < 0.95)).sum())
            u = rng.random((N, idx.size))
            hit = present[:, idx] & (u < pd)
            false_alarm = ~present[:, idx] & (u < world.pfa)
            detected[:, idx] |= hit
            alarmed[:, idx] |= hit | false_alarm
        d = detected.sum(axis=1).astype(float)
        frac = d.sum() / per_trial_targets.sum()
        # ratio estimator: SE from the spread of d_k - POS * T_k over the trials
        pos_t = s["pos_by_iteration"][t]
        se = np.sqrt(np.var(d - pos_t * per_trial_targets, ddof=1) * N) / per_trial_targets.sum()
        assert se < 2e-3  # resolution worth the name
        assert abs(frac - pos_t) < 3 * se, (t, frac, pos_t, se)
    assert n_pd_mid > 1000  # the run has many pings of intermediate Pd: not a cookie cutter
    assert 0.3 < s["pos_by_iteration"][H] < 0.95
    # posterior P_ND among the cells never detected
    p_nd = np.load(out / "snapshots.npz")[f"p_global_{H}"]
    quiet = ~alarmed
    holding = present & quiet
    p_rep = np.broadcast_to(p_nd, present.shape)
    for lo, hi in [(0.0, 1.01), (0.0, 0.05), (0.05, 0.3), (0.3, 0.6), (0.6, 1.01)]:
        sel = quiet & (p_rep >= lo) & (p_rep < hi)
        assert sel.sum() > 5000, (lo, hi)
        expect = p_rep[sel].sum()
        se = np.sqrt((p_rep[sel] * (1 - p_rep[sel])).sum())
        got = holding[sel].sum()
        assert abs(got - expect) < 3 * se, (lo, hi, got, expect, se)


def test_pos_of_a_world_with_nothing_to_find_is_zero():
    # no prior mass: nothing is there to be detected, so no detection probability (and
    # no 0 / 0)
    assert pos([0.0, 0.0], [0.3, 1.0]) == 0.0
    assert pos(np.zeros(3), np.zeros(3)) == 0.0


def test_posterior_from_miss_by_hand():
    # P_ND = p m / (p m + (1 - p)(1 - pfa)^n): a cell of prior 0.5 missed with 0.5 after
    # two pings at pfa 0.1 is 0.25 / (0.25 + 0.5 * 0.81) = 0.25 / 0.655; a certain target
    # (prior 1) surely detected (miss 0) leaves 0 / 0, which the closed form reads as 0
    got = posterior_from_miss([0.5, 1.0, 0.2], [0.5, 0.0, 1.0], [2, 1, 0], pfa=0.1)
    assert got == pytest.approx([0.25 / 0.655, 0.0, 0.2])
    assert np.isfinite(got).all()
