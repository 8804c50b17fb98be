"""Faults that lose nothing, with a secured router and real processes on 127.0.0.1.

- the router killed (SIGKILL) at a random iteration and started again on its port: the
  world's clock pauses while its link is down, everyone reconnects, and the run ends
  with the summary and trajectory of the uninterrupted (in-process) run, no vessel
  counted gone or late;
- a stop from the launcher reaches every agent; agents also leave when the world's
  token has gone for their grace period (the world killed and not restarted).
(Killing the world or an agent: tests/test_services_run.py.)"""

import json
import random
import time

import pytest

from schemas import keys
from schemas.messages import StopMsg, Tick, from_wire, to_wire
from zenoh_harness import Cluster, comparable, local_summary, scenario_file, subscribe, wait_for

pytestmark = pytest.mark.service


def test_router_killed_and_restarted_mid_run_loses_nothing(tmp_path):
    sc, f = scenario_file(tmp_path, 2, 20)
    local = local_summary(sc, tmp_path / "local")
    out = tmp_path / "run"
    kill_at = random.Random(10).randint(4, 14)
    c = Cluster(tmp_path, run="chaos1", vessels=["v0", "v1"])
    try:
        c.router()
        s = c.session("viewer")
        ticks = subscribe(s, keys.tick(c.run), lambda d: from_wire(Tick, d))
        c.world(f, out, "--pace", "0.15", "--deadline", "60")
        c.agent("v0")
        c.agent("v1")
        wait_for(ticks, lambda t: t[1].phase == "stimuli" and t[1].iteration >= kill_at, timeout=120)
        c.kill("router")
        time.sleep(1.5)
        c.start("router-restarted", "router")
        assert c.procs["world"].wait(timeout=180) == 0
    finally:
        c.close()
    summary = json.loads((out / "summary.json").read_text())
    assert comparable(summary) == comparable(local)
    assert (out / "trajectory.jsonl").read_text() == (tmp_path / "local" / "trajectory.jsonl").read_text()
    events = [json.loads(line) for line in (out / "events.jsonl").read_text().splitlines()]
    names = [e["event"] for e in events]
    assert "link_lost" in names and "link_restored" in names  # the blip happened, during the run
    assert not [e for e in events if e["event"] in ("vessel_gone", "late", "vessel_rejoined")]
    assert summary["coasted_iterations"] == {"v0": [], "v1": []}


def test_stop_reaches_every_agent_and_agents_leave_when_the_world_is_gone(tmp_path):
    sc, f = scenario_file(tmp_path, 2, 200)
    c = Cluster(tmp_path, run="chaos2", vessels=["v0", "v1", "v2"])
    try:
        c.router()
        s = c.session("viewer")
        ticks = subscribe(s, keys.tick(c.run), lambda d: from_wire(Tick, d))
        c.world(f, tmp_path / "run", "--pace", "0.1")
        for v in ("v0", "v1"):
            c.agent(v)
        wait_for(ticks, lambda t: t[1].phase == "stimuli" and t[1].iteration >= 3, timeout=120)
        launcher = c.session("launcher")
        launcher.put(keys.stop(c.run), b"")  # not a stop message: ignored
        time.sleep(1.0)
        assert all(c.procs[n].poll() is None for n in ("world", "agent-v0", "agent-v1"))
        launcher.put(keys.stop(c.run), to_wire(StopMsg(run=c.run, sender="launcher", iteration=0, reason="test")))
        for n in ("agent-v0", "agent-v1"):
            assert c.procs[n].wait(timeout=30) == 0
        assert c.procs["world"].wait(timeout=30) == 130  # interrupted: its checkpoint stays
        # a new world with agents of short grace; the world is killed: the agents leave
        while not ticks.empty():
            ticks.get()
        c.world(f, tmp_path / "run2", "--pace", "0.1", name="world2")
        for v in ("v0", "v1"):
            c.agent(v, f"agent2-{v}", "--world-grace", "3")
        wait_for(ticks, lambda t: t[1].phase == "filtered" and t[1].iteration >= 3, timeout=120)
        c.kill("world2")
        for v in ("v0", "v1"):
            assert c.procs[f"agent2-{v}"].wait(timeout=30) == 0
    finally:
        c.close()
    assert "the world has been gone" in c.log("agent2-v0")


def test_a_frozen_agent_under_blocking_puts_coasts_and_rejoins_and_the_world_keeps_its_link(tmp_path):
    """With --block-puts (one host: services/zenoh_config.py) an agent process frozen
    (SIGSTOP) for 6 s stops reading, and the world's puts to it may wait for room. The
    lease (2 s) closes the frozen process's link, so nothing waits longer: the world
    keeps its own link, coasts the frozen vessel once its token has been gone 2 s, and
    takes it back when the process runs again (SIGCONT) and reconnects; the other vessel
    is never gone."""
    import signal

    sc, f = scenario_file(tmp_path, 2, 40)
    out = tmp_path / "run"
    c = Cluster(tmp_path, run="chaos4", vessels=["v0", "v1"])
    try:
        c.router()
        s = c.session("viewer")
        ticks = subscribe(s, keys.tick(c.run), lambda d: from_wire(Tick, d))
        c.world(f, out, "--pace", "0.15", "--deadline", "60", "--block-puts")
        c.agent("v0", None, "--block-puts")
        c.agent("v1", None, "--block-puts")
        wait_for(ticks, lambda t: t[1].phase == "stimuli" and t[1].iteration >= 5, timeout=120)
        victim = c.procs["agent-v1"]
        victim.send_signal(signal.SIGSTOP)
        try:
            time.sleep(6.0)
        finally:
            victim.send_signal(signal.SIGCONT)
        assert c.procs["world"].wait(timeout=180) == 0, c.log("world")[-3000:]
    finally:
        c.close()
    summary = json.loads((out / "summary.json").read_text())
    assert summary["iterations"] == 40
    events = [json.loads(line) for line in (out / "events.jsonl").read_text().splitlines()]
    names = [e["event"] for e in events]
    assert "link_lost" not in names, names
    gone = [e["vessel"] for e in events if e["event"] == "vessel_gone"]
    back = [e["vessel"] for e in events if e["event"] == "vessel_rejoined"]
    assert gone == ["v1"] and back == ["v1"], names
    assert summary["coasted_iterations"]["v0"] == [] and summary["coasted_iterations"]["v1"]
