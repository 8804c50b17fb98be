"""The system over Zenoh with a real router and real processes on 127.0.0.1.

Answers are known independently: the in-process run (services.runs.local.run_local) of
the same scenario and seed writes the summary a distributed run must reproduce."""

import json
import time

import pytest

from schemas import keys
from schemas.messages import Tick, from_wire
from zenoh_harness import Cluster, comparable, local_summary, scenario_file, subscribe, wait_for

pytestmark = pytest.mark.service


def _tick(data):
    return from_wire(Tick, data)


@pytest.mark.parametrize("agents,sharing", [(1, "map"), (3, "none"), (3, "map+rules")])
def test_launcher_run_matches_the_local_run(tmp_path, agents, sharing):
    from services.launcher import run_distributed

    sc, _ = scenario_file(tmp_path, agents, 15)
    # the seed's 3-step horizon and any gain adopted, so map+rules has rules to share in 15 iterations
    sc.speculation.steps, sc.speculation.margin, sc.speculation.margin_abs = 3, 0.0, 0.0
    sc_local = sc.model_copy(deep=True)
    from services.runs.local import run_local

    local = run_local(sc_local, tmp_path / "local", sharing=sharing, plots=False)
    dist = run_distributed(sc, tmp_path / "zenoh", sharing=sharing, plots=False)
    assert comparable(dist) == comparable(local)
    assert dist["agents"] == agents and dist["iterations"] == 15
    for f in ("trajectory.jsonl", "decisions.jsonl", "rules.jsonl", "rulebase.json", "rulebase.jsonl"):
        assert (tmp_path / "zenoh" / f).read_text() == (tmp_path / "local" / f).read_text(), f
    if sharing == "map+rules":  # the world relayed rules, and they were learned
        assert '"origin":"shared"' in (tmp_path / "zenoh" / "rules.jsonl").read_text()
    # a sonar depth adopted from a worker's alternate reached the vessel, over Zenoh as locally
    rows = [json.loads(x) for x in (tmp_path / "zenoh" / "trajectory.jsonl").read_text().splitlines()]
    start = rows[0]["sonar_depth_m"]  # iteration 1: the first speculation is at 5
    assert any(r["sonar_depth_m"] != start for r in rows)


def test_shared_goals_over_zenoh_match_the_local_run(tmp_path):
    """``org.share_goals`` with ``map+rules``: the goals (memory objects without an
    effect) pass the world's relay and its checks, each vessel LEARNs the others' into its
    long-term row, and the run equals the in-process one byte for byte."""
    from services.launcher import run_distributed
    from services.runs.local import run_local

    sc, _ = scenario_file(tmp_path, 3, 12)
    sc.speculation.enabled = False
    sc.org.share_goals = True
    local = run_local(sc.model_copy(deep=True), tmp_path / "local", sharing="map+rules", plots=False)
    dist = run_distributed(sc, tmp_path / "zenoh", sharing="map+rules", plots=False)
    assert comparable(dist) == comparable(local)
    for f in ("trajectory.jsonl", "decisions.jsonl", "rules.jsonl", "rulebase.json"):
        assert (tmp_path / "zenoh" / f).read_text() == (tmp_path / "local" / f).read_text(), f
    rows = [json.loads(x) for x in (tmp_path / "zenoh" / "rules.jsonl").read_text().splitlines()]
    shared = [r for r in rows if r["origin"] == "shared"]
    assert shared and all(r["row"] == "lt" for r in shared)  # goals, in the long-term rows
    assert {r["vessel"] for r in shared} == {"v0", "v1", "v2"}


def test_sigkill_of_an_agent_coasts_it_and_a_restart_rejoins(tmp_path):
    sc, f = scenario_file(tmp_path, 3, 30)
    out = tmp_path / "run"
    c = Cluster(tmp_path, run="kill1")
    try:
        c.router()
        s = c.session()
        ticks = subscribe(s, keys.tick(c.run), _tick)
        c.world(f, out, "--deadline", "30", "--pace", "0.2")
        for v in ("v0", "v1", "v2"):
            c.agent(v)
        wait_for(ticks, lambda t: t[1].phase == "stimuli" and t[1].iteration >= 6, timeout=90)
        c.kill("agent-v1")
        t = wait_for(ticks, lambda t: t[1].phase == "stimuli" and "v1" not in t[1].live, timeout=30)
        gone_at = t[1].iteration
        wait_for(ticks, lambda t: t[1].phase == "stimuli" and t[1].iteration >= gone_at + 3, timeout=60)
        c.agent("v1", name="agent-v1-restarted")
        t = wait_for(ticks, lambda t: t[1].phase == "stimuli" and "v1" in t[1].live, timeout=60)
        back_at = t[1].iteration
        assert c.procs["world"].wait(timeout=120) == 0
    finally:
        c.close()
    summary = json.loads((out / "summary.json").read_text())
    assert summary["iterations"] == 30 and summary["agents"] == 3
    events = [json.loads(l) for l in (out / "events.jsonl").read_text().splitlines()]
    gone = [e for e in events if e["event"] == "vessel_gone"]
    assert [(e["vessel"]) for e in gone] == ["v1"]
    g = gone[0]["iteration"]
    assert g <= gone_at
    rejoined = [e for e in events if e["event"] == "vessel_rejoined"]
    assert [e["vessel"] for e in rejoined] == ["v1"] and rejoined[0]["iteration"] <= back_at
    r = rejoined[0]["iteration"]
    # the vessel coasted in every step from the one it missed until it answered again: the
    # restarted agent gets the stimuli of the iteration that starts after its token is seen
    # (the same iteration, if seen between iterations or after the step; else the next)
    coasted = summary["coasted_iterations"]["v1"]
    assert coasted in (list(range(g + 1, r + 1)), list(range(g + 1, r + 2)))
    assert summary["coasted_iterations"]["v0"] == [] and summary["coasted_iterations"]["v2"] == []
    rows = [json.loads(l) for l in (out / "trajectory.jsonl").read_text().splitlines()]
    v1 = {row["iteration"]: row for row in rows if row["vessel"] == "v1"}
    assert sorted(v1) == list(range(1, 31))
    assert [i for i in v1 if v1[i]["coasted"]] == coasted


def test_sigkill_of_the_world_and_a_restart_continue_from_the_checkpoint(tmp_path):
    sc, f = scenario_file(tmp_path, 3, 24)
    local = local_summary(sc, tmp_path / "local")
    out = tmp_path / "run"
    c = Cluster(tmp_path, run="wk1")
    try:
        c.router()
        s = c.session()
        ticks = subscribe(s, keys.tick(c.run), _tick)
        c.world(f, out, "--checkpoint-every", "5", "--pace", "0.1")
        for v in ("v0", "v1", "v2"):
            c.agent(v)
        wait_for(ticks, lambda t: t[1].phase == "filtered" and t[1].iteration >= 13, timeout=90)
        c.kill("world")
        time.sleep(0.5)
        c.world(f, out, "--checkpoint-every", "5", name="world-restarted")
        assert c.procs["world-restarted"].wait(timeout=120) == 0
    finally:
        c.close()
    summary = json.loads((out / "summary.json").read_text())
    assert comparable(summary) == comparable(local)
    assert (out / "trajectory.jsonl").read_text() == (tmp_path / "local" / "trajectory.jsonl").read_text()
    events = [json.loads(l) for l in (out / "events.jsonl").read_text().splitlines()]
    resumed = [e for e in events if e["event"] == "resumed"]
    assert len(resumed) == 1 and resumed[0]["iteration"] in (10, 15)
    assert not [e for e in events if e["event"] in ("vessel_gone", "late")]
