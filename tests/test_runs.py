"""Whole runs: determinism, the run folder, and R1-R5 of SPEC section 11."""

import json

import numpy as np
import pytest

from services.runs.local import run_local
from world.scenarios import load_scenario


def _run(name, tmp_path, tag=None, **org):
    sc = load_scenario(name)
    for k, v in org.items():
        setattr(sc.org, k, v)
    return run_local(sc, tmp_path / (tag or name), plots=False)


def _strip(s):
    return {k: v for k, v in s.items() if k not in ("wall_s", "speculation_wall_share")}


def test_a_run_hands_the_learn_events_over_and_keeps_none(tmp_path, monkeypatch):
    """Every LEARN event of a local run lands in rules.jsonl once, and the ORGs keep none
    of them afterwards (a long run's history does not grow in the process)."""
    import services.runs.local as local
    from org_agent.agent import VesselAgent
    from org_agent.memory import Core

    agents, made = [], []

    class Recorded(VesselAgent):
        def __init__(self, *a, **k):
            super().__init__(*a, **k)
            agents.append(self)

    real = Core._event

    def counted(self, *a, **k):
        ev = real(self, *a, **k)
        made.append(ev)
        return ev

    monkeypatch.setattr(local, "VesselAgent", Recorded)
    monkeypatch.setattr(Core, "_event", counted)
    sc = load_scenario("paper-fig15")
    sc.speculation.enabled = False
    run_local(sc, tmp_path / "r", iterations=12, plots=False)
    rows = [json.loads(line) for line in (tmp_path / "r" / "rules.jsonl").read_text().splitlines()]
    assert len(agents) == 1 and len(rows) > 12  # a goal and a constraint most iterations
    assert [{k: v for k, v in r.items() if k != "vessel"} for r in rows] == made
    assert all(ag.org.core.history == [] for ag in agents)


def test_same_seed_same_summary(tmp_path):
    sc = load_scenario("paper-fig15")
    a = run_local(sc, tmp_path / "a", iterations=30, plots=False)
    b = run_local(load_scenario("paper-fig15"), tmp_path / "b", iterations=30, plots=False)
    assert _strip(a) == _strip(b)
    assert json.loads((tmp_path / "a" / "summary.json").read_text())["iterations"] == 30
    assert (tmp_path / "a" / "trajectory.jsonl").read_text() == (tmp_path / "b" / "trajectory.jsonl").read_text()


def test_run_folder_contents_and_plots(tmp_path):
    s = run_local(load_scenario("paper-fig15"), tmp_path / "r", iterations=26)
    run = tmp_path / "r"
    for f in ("scenario.json", "summary.json", "trajectory.jsonl", "decisions.jsonl", "snapshots.npz",
              "rules.jsonl", "rulebase.json", "speculation.jsonl", "events.jsonl"):
        assert (run / f).exists(), f
    for png in ("fig8_pnd_maps.png", "fig9_mean_pnd.png", "sonar_depth.png", "fig12_clusters.png", "paths.png"):
        assert (run / "plots" / png).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    for key in ("scenario", "planner", "agents", "sharing", "iterations", "dt_s", "mean_p_initial", "mean_p_final",
                "mean_p_by_iteration", "t80", "t90", "path_length_m", "mean_abs_turn_deg", "filter_corrections_m",
                "speculations", "alternates_adopted", "wall_s"):
        assert key in s
    snaps = np.load(run / "snapshots.npz")
    assert {"p_global_0", "p_global_25", "p_global_26"} <= set(snaps.files)
    assert len(s["mean_p_by_iteration"]) == 27
    # speculation every 5 iterations from iteration 5: 5, 10, 15, 20, 25
    assert s["speculations"] == 5
    rows = [json.loads(x) for x in (run / "trajectory.jsonl").read_text().splitlines()]
    assert len(rows) == 26 and all({"position", "velocity", "heading_deg", "attention", "centroid", "intended",
                                    "requested"} <= set(r) for r in rows)
    # path length from the trajectory, independently of the summary code
    pos = np.array([[1000.0 * 8, 800.0]] + [r["position"][:2] for r in rows])
    assert s["path_length_m"]["v0"] == pytest.approx(np.hypot(*np.diff(pos, axis=0).T).sum())


def test_r1_rapid_reduction_then_diminishing_returns(tmp_path):
    """Fig. 8-9: the reduction is front-loaded. The seed's '> 80 % within 50 iterations'
    is out of geometric reach at 133 m per iteration (see README), so the test asserts
    the shape: the first 50 iterations remove more than any later 50."""
    s = _run("paper-fig8", tmp_path)
    p = np.asarray(s["mean_p_sensed_by_iteration"])
    first = p[0] - p[50]
    later = [p[i] - p[i + 50] for i in range(50, len(p) - 50, 25)]
    assert first > 0.35 * p[0]
    assert first > max(later)


def test_r2_instinct_complexity_with_many_stimuli(tmp_path):
    """Fig. 10-11 (T_virtual 14 km): an instinct that ranks by P_ND alone gives an erratic,
    long path; instinct 3 a much shorter and smoother one."""
    i1 = _run("paper-fig10", tmp_path, "i1", instincts=["instinct1"])
    i3 = _run("paper-fig11", tmp_path)
    assert i3["mean_abs_turn_deg"]["v0"] < 0.7 * i1["mean_abs_turn_deg"]["v0"]
    assert i3["t80"] is not None and (i1["t80"] is None or i3["t80"] < i1["t80"])


def test_r1_the_org_reduces_faster_than_the_lawnmower(tmp_path):
    """R1 as SPEC section 11 reads it: rapid reduction versus an exhaustive, longer path.
    On paper-fig8's world the ORG's mean P_ND is below the lawnmower's at 50 and at 100."""
    from planners import LawnmowerPlanner
    from services.runs.baseline import run_planned
    from world.sweep import sweep_width
    from world.world import World

    org = _run("paper-fig8", tmp_path)
    sc = load_scenario("paper-fig8")
    lm = run_planned(sc, LawnmowerPlanner(sweep_width_m=sweep_width(World(sc)).width_m), tmp_path / "lm",
                     plots=False)
    for i in (50, 100):
        assert org["mean_p_by_iteration"][i] < lm["mean_p_by_iteration"][i], i


def _r3(tmp_path):
    return _run("paper-fig13", tmp_path), _run("paper-fig14", tmp_path)


def test_r3_constraint_learning_smooths_the_path(tmp_path):
    """Fig. 13-14: with learning from constraints the path is smoother (less turning, fewer
    filter corrections) and the P_ND reduction nearly the same."""
    a, b = _r3(tmp_path)
    assert b["mean_abs_turn_deg"]["v0"] < a["mean_abs_turn_deg"]["v0"]
    assert b["filter_corrections_m"]["v0"] < a["filter_corrections_m"]["v0"]
    assert abs(a["mean_p_by_iteration"][100] - b["mean_p_by_iteration"][100]) < 0.05 * a["mean_p_initial"]


@pytest.mark.xfail(strict=True, reason=(
    "not reproduced with the seed's instinct 3: self-reflection as the seed defines it, "
    "(intended + predicted) / 2 + current, moves the request halfway toward the filter's learned "
    "answer, so a vessel that learned the inertia turns about 30 % slower; at constant speed a path "
    "is shorter only if t90 comes sooner, and the slower turns leave corners for later. With the "
    "shipped rules it holds (the next test; docs/notes-search.md sections 7 and 11)"))
def test_r3_learning_gives_a_shorter_path_to_the_same_reduction(tmp_path):
    """The rest of the seed's R3 claim: t90 no later and a shorter path to t90."""
    a, b = _r3(tmp_path)
    assert b["t90"] is not None and a["t90"] is not None and b["t90"] <= a["t90"]
    assert b["path_length_to_t90_m"]["v0"] < a["path_length_to_t90_m"]["v0"]


def test_r3_learning_pays_with_the_shipped_rules(tmp_path):
    """The seed's whole R3 claim on Fig. 13/14's world with the ORG's shipped rules (instinct 4,
    here aimed at the reach, +6.3 dB, with no edge instinct beside it: a lone vessel with a 3 km
    sonar; and the designer's long-term rule): learning from constraints reaches t90 no later, on a
    shorter path, turning less. Without it the vessel aims at the fringe cells around it and
    turns back and forth between them (mean turn about 20 deg per iteration); the learned
    constraints keep its requests within what the filter allows."""
    from schemas.scenario import OrgSpec

    shipped = OrgSpec()
    rules = {"instincts": shipped.instincts, "longterm_rules": shipped.longterm_rules}
    a = _run("paper-fig13", tmp_path, "off", **rules)
    b = _run("paper-fig14", tmp_path, "on", **rules)
    assert b["t90"] is not None and (a["t90"] is None or b["t90"] <= a["t90"])
    # a path to the same reduction: a's whole path if a never reached it
    a_path = a["path_length_to_t90_m"]["v0"] if a["t90"] is not None else a["path_length_m"]["v0"]
    assert b["path_length_to_t90_m"]["v0"] < a_path
    assert b["mean_abs_turn_deg"]["v0"] < a["mean_abs_turn_deg"]["v0"]
    assert b["filter_corrections_m"]["v0"] < a["filter_corrections_m"]["v0"]


@pytest.mark.parametrize("name", ["paper-fig15", "paper-fig16"])
def test_r4_whole_area_covered(tmp_path, name):
    s = _run(name, tmp_path)
    assert s["mean_p_initial"] == pytest.approx(0.7)
    assert s["mean_p_final"] <= 0.05
    assert s["t90"] is not None and s["t90"] <= 150


def test_r5_memory_fills_learned_clusters_replaced_instinct_never(tmp_path):
    sc = load_scenario("paper-fig15")
    _run("paper-fig15", tmp_path)
    run = tmp_path / "paper-fig15"
    rb = json.loads((run / "rulebase.json").read_text())["v0"]
    rt = [c for c in rb if c["row"] == "rt"]
    # the reactive memory is full: the seed's 10 clusters, plus a slot per separation instinct
    assert len(rt) == sc.org.max_rt_clusters + len(sc.org.separation_rules)
    events = [json.loads(x) for x in (run / "rules.jsonl").read_text().splitlines()]
    inst = [e for e in events if e["origin"] == "instinct" and e["event"] == "created"]
    assert len(inst) == 1 + len(sc.org.separation_rules)
    replaced = [e for e in events if e["event"] == "replaced" and e["row"] == "rt"]
    assert replaced  # learned clusters get replaced
    assert not {e["replaced_id"] for e in replaced} & {e["cluster"] for e in inst}
    assert rt[0]["origin"] == "instinct" and rt[0]["cluster"] == inst[0]["cluster"]


def test_three_vessels_cooperate_and_share(tmp_path):
    from world.fleet import with_vessels

    one = _run("paper-fig15", tmp_path)
    out = {}
    for sharing in ("none", "map", "map+rules"):
        sc = with_vessels(load_scenario("paper-fig15"), 3)
        sc.speculation.margin = sc.speculation.margin_abs = 0.0  # adopt any gain, so rules get shared
        out[sharing] = run_local(sc, tmp_path / sharing, iterations=60, sharing=sharing, plots=False)
    assert out["map"]["agents"] == 3 and len(out["map"]["path_length_m"]) == 3
    # sharing the map beats each vessel searching on its own view, and three beat one
    assert out["map"]["mean_p_by_iteration"][40] < out["none"]["mean_p_by_iteration"][40]
    assert out["map"]["t90"] <= 0.45 * one["t90"]
    rules = [json.loads(x) for x in (tmp_path / "map+rules" / "rules.jsonl").read_text().splitlines()]
    shared = [r for r in rules if r["origin"] == "shared"]
    assert shared and {r["vessel"] for r in shared} <= {"v0", "v1", "v2"}
    plain = [json.loads(x) for x in (tmp_path / "map" / "rules.jsonl").read_text().splitlines()]
    assert not [r for r in plain if r["origin"] == "shared"]
