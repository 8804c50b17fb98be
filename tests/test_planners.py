"""Lawnmower coverage, greedy optimality, the planner run folder and the bench; the
lawnmower's lanes, route, strip assignment, orientation, pursuit and inertia correction by
hand (the survivors of docs/notes-mutation.md "Stop 43")."""

import json
import math

import numpy as np
import pytest

from schemas.scenario import Scenario
from planners import GreedyPlanner, LawnmowerPlanner
from planners.lawnmower import inertia_request, plan_lanes
from world.world import World


def _rect(sx, sy, vessels, t_phys=3000.0, **grid):
    return Scenario.model_validate({
        "name": "rect", "grid": {"size_m": [sx, sy, 195.0], **grid},
        "sensing": {"t_physical_m": t_phys, "t_virtual_m": 16000.0},
        "speculation": {"enabled": False}, "run": {"iterations": 20},
        "vessels": vessels,
    })


def _cell_centres(sx, sy, cell=1000.0):
    xs = (np.arange(int(sx / cell)) + 0.5) * cell
    ys = (np.arange(int(sy / cell)) + 0.5) * cell
    X, Y = np.meshgrid(xs, ys, indexing="ij")
    return np.stack([X.ravel(), Y.ravel()], axis=1)


def _dist_to_segments(pts, segs):
    """Distance of every point to the nearest of the segments ((x0, y0), (x1, y1))."""
    best = np.full(len(pts), np.inf)
    for a, b in segs:
        a, b = np.asarray(a, float), np.asarray(b, float)
        ab = b - a
        t = np.clip(((pts - a) @ ab) / max(ab @ ab, 1e-12), 0, 1)
        d = np.hypot(*(pts - (a + t[:, None] * ab)).T)
        best = np.minimum(best, d)
    return best


@pytest.mark.parametrize("k", [1, 3])
def test_lawnmower_lanes_cover_every_cell_within_half_the_sweep_width(k):
    sx, sy, W = 12000.0, 21000.0, 3000.0
    plan = plan_lanes((sx, sy), (1000.0, 1000.0), k, W)
    segs = [s for strip in plan["lanes"] for s in strip]
    # lanes along the longer side (y): x constant along every lane
    assert plan["along"] == 1
    assert all(a[0] == b[0] for a, b in segs)
    # K strips: 12 km / 1 = 12 km -> 4 lanes 3 km apart; 12 km / 3 = 4 km strips -> 2 lanes 2 km apart
    assert len(segs) == {1: 4, 3: 6}[k]
    d = _dist_to_segments(_cell_centres(sx, sy), segs)
    assert d.max() <= W / 2 + 1e-9


def test_lawnmower_driven_path_covers_the_rectangle():
    sx, sy, W = 12000.0, 9000.0, 3000.0
    sc = _rect(sx, sy, [{"id": "v0", "start_m": [6000.0, 4000.0, 0.0], "heading_deg": 90.0}])
    w = World(sc)
    lm = LawnmowerPlanner(sweep_width_m=W)
    lm.reset(w)
    assert lm.plan["along"] == 0  # 12 km > 9 km: lanes along x
    path = [w.vessels["v0"].position[:2]]
    for _ in range(200):
        if lm.passes["v0"] >= 1:
            break
        st = w.step(lm.moves(w))["v0"]
        path.append(st.position[:2])
        # every move went through the filter: constant speed at most one step
        assert math.hypot(*st.velocity[:2]) <= w.step_m + 1e-6
    assert lm.passes["v0"] >= 1, "the pattern was not finished in 200 iterations"
    segs = list(zip(path[:-1], path[1:]))
    d = _dist_to_segments(_cell_centres(sx, sy), segs)
    assert d.max() <= W / 2


def _reachable_closest(u, v_prev, s, w):
    """Brute force: the smallest angle to u of any filtered velocity one request can give."""
    best = 180.0
    for a in np.linspace(-math.pi, math.pi, 20001):
        v = (1 - w) * s * np.array([math.cos(a), math.sin(a)]) + w * v_prev
        best = min(best, math.degrees(math.acos(np.clip(v @ u / np.hypot(*v), -1, 1))))
    return best


def test_inertia_request_points_the_filtered_velocity_at_the_aim():
    s, w = 400.0, 0.6
    v_prev = np.array([0.0, s])  # heading north
    # v = 0.4 s r + 0.6 v_prev can point along u iff 0.6 s sin(angle to north) <= 0.4 s,
    # i.e. within 41.8 deg of north: math angles 48.2 .. 131.8 deg
    for ang in (50.0, 60.0, 90.0, 120.0, 131.0):
        u = np.array([math.cos(math.radians(ang)), math.sin(math.radians(ang))])
        r = inertia_request(u, v_prev, s, w)
        v = (1 - w) * s * r + w * v_prev
        assert abs(np.hypot(*r) - 1) < 1e-9
        assert math.degrees(math.atan2(v[1], v[0])) == pytest.approx(ang, abs=1e-6)
    # beyond one step's turn: the request gives the reachable direction closest to u
    for ang in (0.0, -90.0, 170.0):
        u = np.array([math.cos(math.radians(ang)), math.sin(math.radians(ang))])
        r = inertia_request(u, v_prev, s, w)
        v = (1 - w) * s * r + w * v_prev
        got = math.degrees(math.acos(np.clip(v @ u / np.hypot(*v), -1, 1)))
        assert got == pytest.approx(_reachable_closest(u, v_prev, s, w), abs=0.05)


def _reduction_by_stepping(world, vid, heading):
    """P_ND reduction of one step along ``heading``, by the world itself (snapshot, step, restore)."""
    snap = world.snapshot()
    before = world.view(vid).sum()
    h = math.radians(heading)
    from world.physics import Move

    world.step({vid: Move((world.step_m * math.cos(h), world.step_m * math.sin(h)), world.vessels[vid].sonar_depth_m)})
    after = world.view(vid).sum()
    world.restore(snap)
    return before - after


def test_greedy_never_picks_a_heading_with_a_lower_predicted_reduction():
    sc = _rect(14000.0, 12000.0, [{"id": "v0", "start_m": [3000.0, 2500.0, 0.0], "heading_deg": 20.0}],
               prior=0.4, hotspots=[{"x_m": 9000.0, "y_m": 6000.0, "radius_m": 2500.0, "p": 0.9}],
               false_targets=[[5, 5, 0]])
    w = World(sc)
    g = GreedyPlanner()
    g.reset(w)
    for it in range(12):
        red = np.array([_reduction_by_stepping(w, "v0", h) for h in np.arange(16) * 22.5])
        mv = g.moves(w)["v0"]
        chosen = math.degrees(math.atan2(mv.velocity[1], mv.velocity[0])) % 360.0
        k = int(round(chosen / 22.5)) % 16
        assert chosen == pytest.approx(k * 22.5, abs=1e-6)
        assert red[k] >= red.max() - 1e-9 * max(1.0, red.max()), (it, k, red)
        # and the planner's own prediction is what the world then does
        np.testing.assert_allclose(g.last["v0"]["reductions"], red, rtol=1e-9, atol=1e-12)
        w.step({"v0": mv})


def test_greedy_shared_map_predicts_earlier_vessels_pings():
    sc = _rect(12000.0, 12000.0, [{"id": "v0", "start_m": [5000.0, 5000.0, 0.0], "heading_deg": 0.0},
                                  {"id": "v1", "start_m": [6000.0, 5500.0, 0.0], "heading_deg": 90.0}])
    w = World(sc)
    g = GreedyPlanner()
    g.reset(w)
    for _ in range(3):
        moves = g.moves(w)
        predicted = sum(g.last[v]["reductions"][g.last[v]["chosen"]] for v in ("v0", "v1"))
        before = w.p_global.sum()
        w.step(moves)
        assert before - w.p_global.sum() == pytest.approx(predicted, rel=1e-9)


def test_planner_run_folder_has_the_org_summary_fields(tmp_path):
    from services.runs.baseline import run_planned
    from services.runs.local import run_local

    sc = _rect(8000.0, 8000.0, [{"id": "v0", "start_m": [1000.0, 1000.0, 0.0], "heading_deg": 45.0}])
    org = run_local(sc.model_copy(deep=True), tmp_path / "org", iterations=4, plots=False)
    for name in ("lawnmower", "greedy", "hedac"):
        s = run_planned(sc.model_copy(deep=True), name, tmp_path / name, iterations=4, plots=False)
        assert s["planner"] == name
        assert set(org) - set(s) == set()
        assert len(s["mean_p_by_iteration"]) == 5
        on_disk = json.loads((tmp_path / name / "summary.json").read_text())
        assert on_disk["planner"] == name and on_disk["t90"] == s["t90"]
        for f in ("trajectory.jsonl", "snapshots.npz", "scenario.json", "rulebase.json"):
            assert (tmp_path / name / f).exists()


def test_bench_runs_every_planner_on_the_same_world(tmp_path, capsys):
    from services.cli import main

    sc = _rect(8000.0, 8000.0, [{"id": "v0", "start_m": [1000.0, 1000.0, 0.0], "heading_deg": 45.0}])
    f = tmp_path / "tiny.json"
    f.write_text(sc.model_dump_json())
    assert main(["bench", "--scenario", str(f), "--agents", "2", "--iterations", "30", "--seed", "3",
                 "--out", str(tmp_path / "b"), "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert set(out) >= {"scenario", "agents", "planners", "bound", "ratios"}
    assert out["agents"] == 2
    assert set(out["planners"]) == {"org", "lawnmower", "hedac", "greedy"}
    assert set(out["ratios"]) == {"org/lawnmower", "org/hedac", "org/greedy", "org/bound"}
    assert out["bound"]["sweep_width_m"] > 0 and out["bound"]["t90"] >= 1
    # the bound at the widest sonar depth: at least the W the lawnmower spaces its lanes by
    # (the vessels' own depth), and the depth is one of the table's
    lm_w = out["planners"]["lawnmower"]["planner_params"]["sweep_width_m"]
    assert out["bound"]["sweep_width_m"] >= lm_w - 1e-6
    assert out["bound"]["sonar_depth_m"] in sc.sonar.sonar_depths_m
    for name, s in out["planners"].items():
        assert s["planner"] == name and s["agents"] == 2 and s["seed"] == 3 and s["iterations"] == 30
        assert s["mean_p_initial"] == out["planners"]["org"]["mean_p_initial"]
    t = out["planners"]
    if t["org"]["t90"] is not None and t["lawnmower"]["t90"] is not None:
        assert out["ratios"]["org/lawnmower"] == pytest.approx(t["org"]["t90"] / t["lawnmower"]["t90"], abs=1e-4)
    assert (tmp_path / "b" / "mean_pnd.png").exists() and (tmp_path / "b" / "bench.json").exists()


@pytest.mark.parametrize("planner", ["lawnmower", "greedy", "hedac"])
def test_cli_run_planner(tmp_path, capsys, planner):
    from services.cli import main

    sc = _rect(8000.0, 8000.0, [{"id": "v0", "start_m": [1000.0, 1000.0, 0.0], "heading_deg": 45.0}])
    f = tmp_path / "tiny.json"
    f.write_text(sc.model_dump_json())
    assert main(["run", "--planner", planner, "--scenario", str(f), "--agents", "2", "--iterations", "5",
                 "--out", str(tmp_path / planner), "--json"]) == 0
    s = json.loads(capsys.readouterr().out)
    assert s["planner"] == planner and s["agents"] == 2 and s["iterations"] == 5
    assert (tmp_path / planner / "plots" / "paths.png").exists()


def test_plan_lanes_by_hand():
    # 12 x 21 km, three strips of 4 km across x; W 3 km: ceil(4 / 3) = 2 lanes 2 km apart in
    # each, at lo + 1 km and lo + 3 km, from the first row of cell centres (0.5 km) to the last
    plan = plan_lanes((12000.0, 21000.0), (1000.0, 1000.0), 3, 3000.0)
    assert plan == {
        "along": 1, "strips": [(0.0, 4000.0), (4000.0, 8000.0), (8000.0, 12000.0)],
        "lanes": [[((c, 500.0), (c, 20500.0)) for c in (lo + 1000.0, lo + 3000.0)] for lo in (0.0, 4000.0, 8000.0)],
        "spacing": [2000.0] * 3, "width_m": 3000.0}
    # a square lays its lanes along x unless told; one lane down the middle of a strip
    # narrower than W (9 km across, W 10 km)
    sq = plan_lanes((9000.0, 9000.0), (1000.0, 1000.0), 1, 10000.0)
    assert sq["along"] == 0 and sq["lanes"] == [[((500.0, 4500.0), (8500.0, 4500.0))]]
    # a sweep width under a metre is still a width: 8 m across at 0.5 m is 16 lanes
    assert len(plan_lanes((10.0, 8.0), (1.0, 1.0), 1, 0.5)["lanes"][0]) == 16
    # an area shorter than a cell: the lane is the point at its middle
    tiny = plan_lanes((600.0, 300.0), (1000.0, 1000.0), 1, 3000.0)
    assert tiny["lanes"] == [[((300.0, 150.0), (300.0, 150.0))]]
    with pytest.raises(ValueError, match=r"sweep width above 0, got 0.0 m \(a sonar that detects nothing at "
                                         r"this depth\)$"):
        plan_lanes((9000.0, 9000.0), (1000.0, 1000.0), 1, 0.0)


def test_the_route_starts_at_the_lane_and_end_nearest_the_start():
    from planners.lawnmower import _route

    lanes = [((c, 500.0), (c, 20500.0)) for c in (1000.0, 3000.0, 5000.0)]

    def route(x, y, lanes=lanes):
        return [tuple(float(v) for v in w) for w in _route(lanes, (x, y))]

    up_down = [(1000.0, 500.0), (1000.0, 20500.0), (3000.0, 20500.0), (3000.0, 500.0), (5000.0, 500.0),
               (5000.0, 20500.0)]
    assert route(900.0, 400.0) == up_down
    # from the far lane's north end: the lanes in reverse, the first one southward
    assert route(5200.0, 20000.0) == [(5000.0, 20500.0), (5000.0, 500.0), (3000.0, 500.0), (3000.0, 20500.0),
                                      (1000.0, 20500.0), (1000.0, 500.0)]
    # from the first lane's north end: the first lane southward
    assert route(1000.0, 20400.0)[:3] == [(1000.0, 20500.0), (1000.0, 500.0), (3000.0, 500.0)]
    # equidistant from both outer lanes and from both ends: the first lane, south to north
    assert route(3000.0, 10500.0) == up_down
    # each lane's distance is to its nearer end, whichever that is: two lanes 2 km apart,
    # from (1.5, 0.4) km the first lane's south end is 0.51 km off and the last's 1.50 km
    two = [((c, 500.0), (c, 20500.0)) for c in (1000.0, 3000.0)]
    assert route(1500.0, 400.0, two)[0] == (1000.0, 500.0)
    assert route(2500.0, 400.0, two)[0] == (3000.0, 500.0)


def _lm_world(size, starts):
    return World(_rect(size[0], size[1], [{"id": v, "start_m": [x, y, 0.0], "heading_deg": 90.0}
                                          for v, (x, y) in starts.items()]))


def test_the_lawnmower_assigns_strips_by_start_and_picks_the_square_orientation_by_transit():
    # 8 x 20 km: lanes along y, strips x 0-4 and 4-8 km; the western start takes the
    # western strip whatever its id, and sails from its start to its strip's first waypoint
    w = _lm_world((8000.0, 20000.0), {"v0": (7000.0, 1000.0), "v1": (1000.0, 19000.0)})
    lm = LawnmowerPlanner(sweep_width_m=4000.0)
    lm.reset(w)
    assert lm.strip_of == {"v1": 0, "v0": 1}
    # one lane per strip (4 km / 4 km), at x = 2 and 6 km, from y 0.5 to 19.5 km
    assert [tuple(p) for p in lm.routes["v1"]] == [(1000.0, 19000.0), (2000.0, 19500.0), (2000.0, 500.0)]
    assert [tuple(p) for p in lm.routes["v0"]] == [(7000.0, 1000.0), (6000.0, 500.0), (6000.0, 19500.0)]
    # a 12 km square, W 3 km, four lanes either way. From (0.5, 6) km the first lane along x
    # starts 4.5 km off ((0.5, 1.5) km), along y 5.59 km ((1.5, 0.5) km): along x is taken
    for start, along in (((500.0, 6000.0), 0), ((6000.0, 500.0), 1), ((6000.0, 6000.0), 0)):
        w = _lm_world((12000.0, 12000.0), {"v0": start})
        lm = LawnmowerPlanner(sweep_width_m=3000.0)
        lm.reset(w)
        assert lm.plan["along"] == along, start  # the centre is a tie: the first (along x)
    # sides that differ by a cell are not a square: lanes along the longer, whatever the
    # transit (from (6, 0.5) km along y would be 4.5 km against 5.57)
    w = _lm_world((12000.0, 11000.0), {"v0": (6000.0, 500.0)})
    lm = LawnmowerPlanner(sweep_width_m=3000.0)
    lm.reset(w)
    assert lm.plan["along"] == 0


def test_the_lawnmower_aims_along_its_route_and_sweeps_it_back_when_done():
    w = _lm_world((12000.0, 9000.0), {"v0": (6000.0, 4000.0)})
    lm = LawnmowerPlanner(sweep_width_m=3000.0)
    lm.reset(w)
    step = 400.0
    A, B, C = np.array([0.0, 0.0]), np.array([4000.0, 0.0]), np.array([4000.0, 3000.0])
    # before A's end of the first leg: the aim is 1.5 steps along it from A
    lm.routes["v0"], lm.leg["v0"] = [A, B, C], 0
    assert lm._aim("v0", np.array([-100.0, 50.0]), step) == pytest.approx([600.0, 0.0], abs=1e-9)
    # on the leg: 1.5 steps ahead of the projection
    assert lm._aim("v0", np.array([1000.0, 30.0]), step) == pytest.approx([1600.0, 0.0], abs=1e-9)
    # exactly a step short of B the leg holds (its aim is capped at B); closer, the next leg
    assert lm._aim("v0", np.array([3600.0, 0.0]), step) == pytest.approx([4000.0, 0.0], abs=1e-9)
    assert lm.leg["v0"] == 0
    assert lm._aim("v0", np.array([3700.0, 0.0]), step) == pytest.approx([4000.0, 600.0], abs=1e-9)
    assert lm.leg["v0"] == 1
    # past B's end of a leg (t >= its length) also moves on
    lm.routes["v0"], lm.leg["v0"] = [A, B, C], 0
    assert lm._aim("v0", np.array([4500.0, -2000.0]), step) == pytest.approx([4000.0, 600.0], abs=1e-9)
    # the last leg done: the pattern is swept back from where the vessel is
    p = np.array([4000.0, 3100.0])
    lm.routes["v0"], lm.leg["v0"], lm.passes["v0"] = [A, B, C], 2, 3
    aim = lm._aim("v0", p, step)
    assert [tuple(q) for q in lm.routes["v0"]] == [(4000.0, 3100.0), (4000.0, 0.0), (0.0, 0.0)]
    assert lm.passes["v0"] == 4 and lm.leg["v0"] == 0
    assert aim == pytest.approx([4000.0, 3100.0 - 600.0], abs=1e-9)
    # a two-point route is aimed along, not jumped to its end
    lm.routes["v0"], lm.leg["v0"] = [A, B], 0
    assert lm._aim("v0", A.copy(), step) == pytest.approx([600.0, 0.0], abs=1e-9)


def test_the_lawnmower_request_with_nowhere_to_go_holds_the_heading_and_corrects_for_inertia():
    w = _lm_world((12000.0, 9000.0), {"v0": (6000.0, 4000.0)})
    st = w.vessels["v0"]
    p = np.asarray(st.position[:2], dtype=float)
    lm = LawnmowerPlanner(sweep_width_m=3000.0)
    lm.reset(w)
    lm.routes["v0"], lm.leg["v0"] = [p.copy(), p.copy()], 0  # every waypoint where it is
    mv = lm.decide("v0", None, w)
    assert mv.velocity == pytest.approx((0.0, w.step_m), abs=1e-9)  # heading 90: north
    # an aim at 60 deg (30 deg off the heading, within one step's 41.8): corrected, the
    # filtered step points at it; not, the request is the bare direction
    for comp in (True, False):
        lm = LawnmowerPlanner(sweep_width_m=3000.0, compensate_inertia=comp)
        lm.reset(w)
        lm.routes["v0"], lm.leg["v0"] = [p.copy(), p + 3000.0 * np.array([0.5, math.sqrt(0.75)])], 0
        mv = lm.decide("v0", None, w)
        r = np.asarray(mv.velocity) / w.step_m
        if comp:
            v = (1 - w.inertia) * w.step_m * r + w.inertia * np.asarray(st.velocity[:2])
            assert math.degrees(math.atan2(v[1], v[0])) == pytest.approx(60.0, abs=1e-6)
        else:
            assert r == pytest.approx([0.5, math.sqrt(0.75)], abs=1e-12)


def test_inertia_request_with_a_short_step_and_with_full_inertia():
    # a 2 m step (a = 0.8 m, the discriminant under 1 m^2): the same geometry as 400 m
    s, w = 2.0, 0.6
    v_prev = np.array([0.0, s])
    for ang in (50.0, 90.0, 131.0):
        u = np.array([math.cos(math.radians(ang)), math.sin(math.radians(ang))])
        v = (1 - w) * s * inertia_request(u, v_prev, s, w) + w * v_prev
        assert math.degrees(math.atan2(v[1], v[0])) == pytest.approx(ang, abs=1e-6)
    # beyond one step's turn from headings off the axes: the reachable direction closest
    # to the aim, on the aim's side (the brute force above); pairs where the side's sign,
    # c x u, and its near misses (c0 / u1 - c1 u0, c1 u1 - c1 u0, c0 u1 - c1 / u0) disagree
    for heading, ang in ((60.0, 5.0), (170.0, 230.0), (30.0, -95.7)):
        vp = s * np.array([math.cos(math.radians(heading)), math.sin(math.radians(heading))])
        u = np.array([math.cos(math.radians(ang)), math.sin(math.radians(ang))])
        v = (1 - w) * s * inertia_request(u, vp, s, w) + w * vp
        got = math.degrees(math.acos(np.clip(v @ u / np.hypot(*v), -1, 1)))
        assert got == pytest.approx(_reachable_closest(u, vp, s, w), abs=0.05), (heading, ang)
    # inertia 1: no request turns the vessel; the aim itself is returned
    u = np.array([0.6, 0.8])
    assert inertia_request(u, v_prev, s, 1.0) == pytest.approx(u)


def test_greedy_ties_go_to_the_smallest_turn_then_the_lower_index():
    g = GreedyPlanner()  # headings k * 22.5 deg
    red = np.zeros(16)
    red[[0, 4, 12]] = 5.0  # 0, 90 and 270 deg equally good
    assert g.choose(red, 80.0) == 4  # 10 deg to 90, 80 to 0, 170 to 270
    assert g.choose(red, 350.0) == 0  # 10 deg across north
    assert g.choose(red, 180.0) == 4  # 90 and 270 both 90 deg off: the lower index
    # equal turns either way: the lower index, whichever side it lies on
    two = np.zeros(16)
    two[[1, 15]] = 1.0  # 22.5 and 337.5 from a heading of 0
    assert g.choose(two, 0.0) == 1
    two = np.zeros(16)
    two[[3, 5]] = 1.0  # 67.5 and 112.5 from a heading of 90
    assert g.choose(two, 90.0) == 3
    two = np.zeros(16)
    two[[0, 15]] = 1.0  # 0 and 337.5 from 348.75: 11.25 deg each
    assert g.choose(two, 348.75) == 0
    # turns that differ by less than a degree still rank: 11.1 deg to 22.5 beats 11.4 to 0
    two = np.zeros(16)
    two[[0, 1]] = 1.0
    assert g.choose(two, 11.4) == 1
    # the tie band is 1e-9 of the best reduction (at least 1e-9): within it the smaller turn
    # wins, outside it the larger reduction
    red = np.zeros(16)
    red[0], red[1] = 1000.0, 1000.0 - 1e-7  # within 1e-6
    assert g.choose(red, 22.5) == 1
    red[0], red[1] = 0.5, 0.5 - 1.5e-9  # outside 1e-9
    assert g.choose(red, 22.5) == 0
    red[0], red[1] = 1.0, 1.0 - 1e-9  # on the band's edge: tied
    assert g.choose(red, 22.5) == 1


def test_greedy_ping_prediction_of_one_cell_and_of_none():
    from planners.greedy import ping_prediction
    from world.physics import VesselState

    sc = _rect(4000.0, 4000.0, [{"id": "v0", "start_m": [1500.0, 1500.0, 0.0], "heading_deg": 0.0}],
               t_phys=600.0, prior=0.4, depths_m=[30.0])
    w = World(sc)
    st = w.vessels["v0"]
    # at a cell centre with a 600 m reach: the one cell below (the next centres are 1 km off)
    red, idx, new = ping_prediction(w, st, w.p_global)
    i2, pd = w.ping_pd(st)
    assert idx.size == 1 and i2.size == 1 and 0.0 < pd[0] < 1.0
    p, q = 0.4, float(pd[0])
    post = p * (1 - q) / (p * (1 - q) + (1 - w.pfa) * (1 - p))
    assert new == pytest.approx([post]) and red == pytest.approx(p - post)
    # at a cell corner every centre is 707 m off: no cell, no reduction
    corner = VesselState((2000.0, 2000.0, 0.0), st.velocity, st.heading_deg, st.sonar_depth_m, 0)
    red, idx, new = ping_prediction(w, corner, w.p_global)
    assert red == 0.0 and idx.size == 0 and new.size == 0


def test_greedy_without_a_shared_map_predicts_on_each_vessels_own():
    vessels = [{"id": "v0", "start_m": [5000.0, 5000.0, 0.0], "heading_deg": 0.0},
               {"id": "v1", "start_m": [6000.0, 5500.0, 0.0], "heading_deg": 90.0}]
    w = World(_rect(12000.0, 12000.0, vessels), sharing="none")
    g = GreedyPlanner()
    g.reset(w)
    moves = g.moves(w)
    own, _ = g.evaluate("v1", w)  # v1's own map: v0's next ping is not on it
    np.testing.assert_allclose(g.last["v1"]["reductions"], own, rtol=1e-12)
    for v in ("v0", "v1"):  # each asks for a full step along its chosen heading
        h = math.radians(g.last[v]["heading_deg"])
        assert moves[v].velocity == pytest.approx((w.step_m * math.cos(h), w.step_m * math.sin(h)))
    # with a shared map v1 would predict on the map v0's ping leaves, which differs
    shared = World(_rect(12000.0, 12000.0, vessels))
    g2 = GreedyPlanner()
    g2.reset(shared)
    g2.moves(shared)
    assert not np.allclose(g2.last["v1"]["reductions"], own, rtol=1e-9)
