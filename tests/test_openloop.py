"""The open-loop yardstick (services/bench/openloop.py): on a corridor the search finds the
plan a person would draw (straight down it to the hot spot), the plan it reports replays to its
t90 on the world library, it is deterministic by seed, and bad arguments are refused."""

import json
import math
from types import SimpleNamespace

import pytest

from schemas.scenario import Scenario
from services.bench.openloop import OpenLoopPlan, open_loop_cli, open_loop_search
from world.physics import Move
from world.sonar import build_sonar
from world.sweep import widest_sweep
from world.world import World


def _corridor(iterations=60):
    # 24 km long, 4 km wide; nearly all the prior in a hot spot at the west end; the
    # vessel starts west of the middle heading north, across the corridor, so the start
    # the search begins from (toward the area's centre) is east, away from the hot spot
    return Scenario.model_validate({
        "name": "corridor", "grid": {"size_m": [24000.0, 4000.0, 195.0], "prior": 0.001,
                                     "hotspots": [{"x_m": 3000.0, "y_m": 2000.0, "radius_m": 2500.0, "p": 0.9}]},
        "sensing": {"t_physical_m": 3000.0, "t_virtual_m": 16000.0}, "speculation": {"enabled": False},
        "run": {"iterations": iterations},
        "vessels": [{"id": "v0", "start_m": [11000.0, 2000.0, 0.0], "heading_deg": 90.0}]})


def _t90_of(sc, heading_of, depth):
    """t90 of a plan, played here step by step on the world library."""
    w = World(sc, build_sonar(sc))
    w.reset()
    p0 = w.mean_p()
    for t in range(1, sc.run.iterations + 1):
        h = heading_of(t)
        w.step({"v0": Move(velocity=(w.step_m * math.cos(h), w.step_m * math.sin(h)), sonar_depth_m=depth)})
        if w.mean_p() <= 0.1 * p0:
            return t
    return None


def test_on_a_corridor_the_search_sails_down_it():
    sc = _corridor()
    depth = widest_sweep(World(sc, build_sonar(sc))).sonar_depth_m
    west = _t90_of(sc, lambda t: math.pi, depth)
    assert west is not None
    for away in (0.0, math.pi / 2):  # toward the centre, and across the corridor
        assert _t90_of(sc, lambda t: away, depth) is None
    r = open_loop_search(sc, evals=60, seed=3)
    assert r["sonar_depth_m"] == depth
    assert r["rays"]["t90"] is not None and r["rays"]["t90"] <= west
    assert r["best"]["t90"] <= r["rays"]["t90"]
    first = math.radians(r["best"]["headings_deg"][0][0])
    assert math.cos(first) < -0.9  # west, within 25 degrees
    # the plan reported replays to the t90 reported, outside the search
    plan = OpenLoopPlan([[math.radians(h) for h in r["best"]["headings_deg"][0]]], r["best"]["block"])
    assert _t90_of(sc, lambda t: plan.heading(0, t), depth) == r["best"]["t90"]
    # the curve is the world's mean P_ND from the start, and crosses 0.1 of it at t90
    w = World(sc)
    w.reset()
    t = r["best"]["t90"]
    assert r["mean_p"][0] == pytest.approx(w.mean_p())
    assert r["mean_p"][t] <= 0.1 * r["mean_p"][0] < r["mean_p"][t - 1]
    assert r["evals"] == 1 + 2 * 72 + 60
    assert len(r["mean_p"]) == len(r["paths"]) == sc.run.iterations + 1  # iterations 0 to the horizon


def test_the_search_is_deterministic_by_seed():
    sc = _corridor(40)
    a = open_loop_search(sc, evals=40, seed=5, ray_step_deg=30.0)
    b = open_loop_search(sc, evals=40, seed=5, ray_step_deg=30.0)
    assert a["best"] == b["best"] and a["mean_p"] == b["mean_p"]


def test_a_plan_holds_its_last_block():
    plan = OpenLoopPlan([[0.0, 1.0, 2.0]], block=4)
    assert [plan.heading(0, t) for t in (1, 4, 5, 8, 9, 12, 13, 40)] == [0.0, 0.0, 1.0, 1.0, 2.0, 2.0, 2.0, 2.0]
    with pytest.raises(ValueError, match="block"):
        OpenLoopPlan([[0.0]], block=0)


def test_the_least_arguments_allowed_run():
    r = open_loop_search(_corridor(1), evals=0, block=1, ray_step_deg=90.0)
    assert r["evals"] == 1 + 2 * 4 and r["horizon"] == 1 and len(r["mean_p"]) == 2
    assert len(r["best"]["headings_deg"][0]) == 1
    with pytest.raises(ValueError, match="ray_step_deg"):
        open_loop_search(_corridor(1), evals=0, ray_step_deg=90.5)
    r = open_loop_search(_corridor(3), evals=1, block=2, ray_step_deg=0.5)
    assert r["evals"] == 1 + 2 * 720 + 1 and len(r["best"]["headings_deg"][0]) == 2


@pytest.mark.parametrize("kw, word", [({"evals": -1}, "evals"), ({"block": 0}, "block"),
                                       ({"ray_step_deg": 0.0}, "ray_step_deg"), ({"horizon": 0}, "horizon")])
def test_bad_arguments_are_refused(kw, word):
    with pytest.raises(ValueError, match=word):
        open_loop_search(_corridor(10), **kw)


def test_the_cli_writes_its_folder_and_refuses_a_missing_scenario(tmp_path, capsys):
    base = dict(agents=None, from_run=None, evals=5, seed=0, iterations=20, json=True, out=str(tmp_path / "ol"))
    assert open_loop_cli(SimpleNamespace(scenario=None, **base)) == 2
    assert "--scenario NAME|FILE or --from RUN_DIR" in capsys.readouterr().err
    f = tmp_path / "corridor.json"
    f.write_text(_corridor(20).model_dump_json())
    assert open_loop_cli(SimpleNamespace(scenario=str(f), **base)) == 0
    printed = json.loads(capsys.readouterr().out)
    on_disk = json.loads((tmp_path / "ol" / "openloop.json").read_text())
    assert printed["best"] == on_disk["best"] and printed["scenario"] == "corridor"
    assert (tmp_path / "ol" / "openloop.png").stat().st_size > 0
    assert open_loop_cli(SimpleNamespace(scenario=str(f), **{**base, "evals": -2})) == 2
    assert "evals" in capsys.readouterr().err


def test_the_hill_climb_turns_toward_water_the_rays_miss():
    # the prior is nearly all in a hot spot 25 degrees off the diagonal; the rays tried
    # (every 90 degrees, and the start toward the centre at 45) all pass more than
    # T_physical + its radius from it, so only the climb's turns can reach t90
    sc = Scenario.model_validate({
        "name": "offdiag", "grid": {"size_m": [20000.0, 20000.0, 195.0], "prior": 0.0005,
                                    "hotspots": [{"x_m": 16000.0, "y_m": 9000.0, "radius_m": 1000.0, "p": 0.9}]},
        "sensing": {"t_physical_m": 3000.0, "t_virtual_m": 16000.0}, "speculation": {"enabled": False},
        "run": {"iterations": 50},
        "vessels": [{"id": "v0", "start_m": [3000.0, 3000.0, 0.0], "heading_deg": 45.0}]})
    depth = widest_sweep(World(sc, build_sonar(sc))).sonar_depth_m
    for a in (0.0, 45.0, 90.0, 180.0, 270.0):
        assert _t90_of(sc, lambda t: math.radians(a), depth) is None
    assert _t90_of(sc, lambda t: math.atan2(6000.0, 13000.0), depth) is not None  # at the hot spot
    r = open_loop_search(sc, evals=150, seed=1, ray_step_deg=90.0)
    assert r["rays"]["t90"] is None
    assert r["best"]["t90"] is not None
    assert r["best"]["score"] < r["rays"]["score"]


def test_a_recorded_run_replays_to_its_own_path_and_t90(replay_run):
    from services.bench.openloop import play, plan_from_run

    summary = json.loads((replay_run / "summary.json").read_text())
    rows = [json.loads(line) for line in (replay_run / "trajectory.jsonl").read_text().splitlines()]
    sc, plan = plan_from_run(replay_run)
    assert plan.block == 1 and plan.headings.shape == (3, 30)
    w = World(sc, build_sonar(sc))
    t90, series, paths = play(w, plan, depth=-1.0, horizon=30, until_t90=False)  # the recorded depths, not -1
    assert summary["t90"] is not None and t90 == summary["t90"]
    vids = sorted(v.id for v in sc.vessels)
    for r in rows:
        assert paths[r["iteration"]][vids.index(r["vessel"])] == pytest.approx(tuple(r["position"][:2]), abs=1e-6)
    # climbed from it: never later than the run, and the start's figures reported
    res = open_loop_search(sc, evals=20, seed=0, ray_step_deg=90.0, horizon=30, start=plan)
    assert res["start"]["t90"] == summary["t90"]
    widest = widest_sweep(World(sc, build_sonar(sc))).sonar_depth_m
    at_widest = OpenLoopPlan(plan.headings, 1, plan.reach, [[widest] * 30] * 3)
    assert res["start"]["t90_widest_depth"] == play(World(sc, build_sonar(sc)), at_widest, -1.0, 30)[0]
    scores = {"rays": res["rays"]["score"], "recorded": res["start"]["score"],
              "widest depth": res["start"]["score_widest_depth"]}
    assert res["start"]["climbed_from"] == min(scores, key=scores.get)
    assert res["best"]["t90"] is not None and res["best"]["t90"] <= summary["t90"]
    assert res["best"]["score"] <= min(scores.values())
    # what a person reads
    from services.bench.openloop import format_result

    text = format_result(res)
    assert f"the recorded run replayed: t90 {summary['t90']}; at the widest depth {res['start']['t90_widest_depth']}" \
        in text
    assert f"best plan found:    t90 {res['best']['t90']}" in text
    p0 = res["mean_p"][0]
    assert f"one iteration sooner: {res['mean_p'][res['best']['t90'] - 1] / p0:.3f}" in text
    assert f"10: {res['mean_p'][10] / p0:.3f}, 20: {res['mean_p'][20] / p0:.3f}, 25:" in text


def test_a_folder_that_is_not_a_run_is_refused(tmp_path):
    from services.bench.openloop import plan_from_run

    with pytest.raises(ValueError, match="not a run folder"):
        plan_from_run(tmp_path)
    (tmp_path / "scenario.json").write_text(_corridor(5).model_dump_json())
    row = {"iteration": 1, "vessel": "v0", "position": [0, 0, 0]}
    (tmp_path / "trajectory.jsonl").write_text(json.dumps(row) + "\n")
    with pytest.raises(ValueError, match="records no requested move"):
        plan_from_run(tmp_path)
    rows = [{"iteration": t, "vessel": "v0", "position": [0, 0, 0], "requested": [3.0 * t, 4.0 * t],
             "sonar_depth_m": 10.0 * t} for t in (1, 2, 4)]
    (tmp_path / "trajectory.jsonl").write_text("".join(json.dumps(r) + "\n" for r in rows))
    with pytest.raises(ValueError, match="no requested move of v0 at iteration 3"):
        plan_from_run(tmp_path)
    # with iteration 3 too: each iteration's request and depth in its own column
    rows.insert(2, {**rows[0], "iteration": 3, "requested": [0.0, -2.0], "sonar_depth_m": 50.0})
    (tmp_path / "trajectory.jsonl").write_text("".join(json.dumps(r) + "\n" for r in rows))
    sc, plan = plan_from_run(tmp_path)
    assert sc.name == "corridor" and plan.block == 1
    assert plan.headings[0].tolist() == pytest.approx([math.atan2(4, 3)] * 2 + [-math.pi / 2, math.atan2(4, 3)])
    assert plan.reach[0].tolist() == pytest.approx([5.0, 10.0, 2.0, 20.0])
    assert plan.depths[0].tolist() == [10.0, 20.0, 50.0, 40.0]


def test_a_plan_for_another_fleet_is_refused():
    from services.bench.openloop import play

    sc = _corridor(5)
    with pytest.raises(ValueError, match="the plan has 2 vessels, the world 1"):
        play(World(sc), OpenLoopPlan([[0.0], [0.0]], 1), depth=10.0, horizon=5)
    with pytest.raises(ValueError, match="the start plan has 2 vessels, the scenario 1"):
        open_loop_search(sc, evals=0, start=OpenLoopPlan([[0.0], [0.0]], 1))
    with pytest.raises(ValueError, match="reach has shape"):
        OpenLoopPlan([[0.0, 1.0]], 1, reach=[[1.0]])
    with pytest.raises(ValueError, match="depths has shape"):
        OpenLoopPlan([[0.0, 1.0]], 1, depths=[[1.0]])


def test_a_plan_keeps_its_requests_and_depths():
    plan = OpenLoopPlan([[0.0, 1.0]], 1, reach=[[400.0, 0.0]], depths=[[10.0, 90.0]])
    turned = plan.with_headings([[0.5, 1.5]])
    assert turned.headings.tolist() == [[0.5, 1.5]] and plan.headings.tolist() == [[0.0, 1.0]]
    assert turned.reach.tolist() == [[400.0, 0.0]] and turned.depths.tolist() == [[10.0, 90.0]]
    d = turned.to_dict()
    assert d["reach_m"] == [[400.0, 0.0]] and d["sonar_depths_m"] == [[10.0, 90.0]]
    assert d["headings_deg"] == [[round(math.degrees(0.5), 3), round(math.degrees(1.5), 3)]]
    assert set(OpenLoopPlan([[0.0]], 2).to_dict()) == {"block", "headings_deg"}
    # whole numbers are taken as floats: a climb's turn is added in place
    ints = OpenLoopPlan([[0, 1]], 1, reach=[[1, 2]], depths=[[10, 30]])
    assert ints.headings.dtype == ints.reach.dtype == ints.depths.dtype == float


def test_a_zero_request_keeps_the_heading_and_a_depth_is_asked_for():
    from services.bench.openloop import play

    sc = _corridor(2)  # the vessel starts heading north
    w = World(sc)
    # a request of length 0 east: the filter keeps the vessel's heading; then one east
    _, _, paths = play(w, OpenLoopPlan([[0.0, 0.0]], 1, reach=[[0.0, 400.0]], depths=[[30.0, 70.0]]), 10.0, 2,
                       until_t90=False)
    (x0, y0), (x1, y1), (x2, y2) = paths[0][0], paths[1][0], paths[2][0]
    assert x1 == pytest.approx(x0) and y1 > y0  # north
    assert x2 > x1  # then east
    assert w.vessels["v0"].sonar_depth_m == 70.0


def test_the_score_by_hand():
    from services.bench.openloop import _score

    # t90 at 3: one iteration sooner the mean was 0.2 of a 0.5 start, 0.4 of it:
    # 3 + (0.4 - 0.1) / 0.9
    assert _score(3, [0.5, 0.4, 0.2, 0.04], 10) == pytest.approx(3 + 0.3 / 0.9, abs=1e-12)
    # never: the horizon + 1, and the last mean (0.45 of 0.5 is 0.9): 11 + 0.8 / 0.9
    assert _score(None, [0.5] * 10 + [0.45], 10) == pytest.approx(11 + 0.8 / 0.9, abs=1e-12)
    # a sooner t90 always scores lower, however near the later one came
    assert _score(4, [0.5, 0.5, 0.5, 0.5, 0.0], 10) < _score(5, [0.5, 0.4, 0.3, 0.2, 0.0501, 0.0], 10)
    assert _score(2, [0.0, 0.0, 0.0], 5) == 2.0  # nothing to find
