"""Many vessels per agent process (``orgsearch services agent --vessels v0,v1,...``), with
real routers and real processes on 127.0.0.1:

- one process hosting 4 vessels writes the run of 4 one-vessel processes (same scenario
  and seed): the same summary (less wall times) and the same trajectory and decisions;
- SIGKILL of a process hosting v0,v1 (launched by ``orgsearch run`` with
  ``restart_agents``) coasts exactly v0 and v1, and the launcher's restart of that
  process rejoins both;
- the credentials of the process hosting v0,v1 do not reach v2: the router drops its
  puts of v2's move and its declaration of v2's token, the world never sees them."""

import json
import signal
import threading
import time

import pytest

from schemas import keys
from schemas.messages import Tick, from_wire, to_wire
from zenoh_harness import Cluster, comparable, local_summary, scenario_file, subscribe, wait_for

pytestmark = pytest.mark.service


def _events(out):
    return [json.loads(line) for line in (out / "events.jsonl").read_text().splitlines()]


def test_one_process_of_four_vessels_writes_the_run_of_four_processes(tmp_path):
    from services.launcher import run_distributed

    sc, _ = scenario_file(tmp_path, 4, 8)
    sc.speculation.steps, sc.speculation.margin, sc.speculation.margin_abs = 3, 0.0, 0.0  # speculation adopts
    procs: dict = {}
    one = run_distributed(sc.model_copy(deep=True), tmp_path / "one", plots=False, agent_processes=1, procs_out=procs)
    # its own router: every process on this host, the protocol's puts may block
    assert set(procs) == {"world", "agent-v0.v1.v2.v3"} and all("--block-puts" in p.args for p in procs.values())
    four = run_distributed(sc.model_copy(deep=True), tmp_path / "four", plots=False, agent_processes=4)
    assert comparable(one) == comparable(four)
    assert one["agents"] == 4 and one["iterations"] == 8
    for f in ("trajectory.jsonl", "decisions.jsonl", "rules.jsonl", "rulebase.json"):
        assert (tmp_path / "one" / f).read_text() == (tmp_path / "four" / f).read_text(), f
    assert sorted(p.name for p in (tmp_path / "one" / "logs").glob("agent-*")) == ["agent-v0.v1.v2.v3.log"]
    assert sorted(p.name for p in (tmp_path / "four" / "logs").glob("agent-*")) == [
        f"agent-v{i}.log" for i in range(4)]
    log = (tmp_path / "one" / "logs" / "agent-v0.v1.v2.v3.log").read_text()
    assert all(f"vessel v{i} of run" in log for i in range(4))


def test_killing_a_process_coasts_exactly_its_vessels_and_the_launcher_restart_rejoins_them(tmp_path):
    from services.launcher import run_distributed

    sc, _ = scenario_file(tmp_path, 4, 30)
    out = tmp_path / "run"
    c = Cluster(tmp_path, run="multi2", vessels=["v0", "v1", "v2", "v3"], groups=[["v0", "v1"], ["v2", "v3"]])
    procs, result = {}, {}
    try:
        c.router()
        ticks = subscribe(c.session("viewer"), keys.tick(c.run), lambda d: from_wire(Tick, d))

        def launch():
            try:
                result["summary"] = run_distributed(sc, out, connect=c.endpoint, keys_dir=str(c.keys), run_id=c.run,
                                                    plots=False, deadline_s=30, pace_s=0.2, restart_agents=True,
                                                    procs_out=procs)
            except BaseException as e:  # noqa: BLE001 - reported by the test
                result["error"] = e

        t = threading.Thread(target=launch, daemon=True)
        t.start()
        wait_for(ticks, lambda t: t[1].phase == "stimuli" and t[1].iteration >= 6, timeout=120)
        assert set(procs) >= {"world", "agent-v0.v1", "agent-v2.v3"} and "agent-v0" not in procs
        assert not any("--block-puts" in p.args for p in procs.values())  # a router that may link hosts
        victim = procs["agent-v0.v1"]
        victim.send_signal(signal.SIGKILL)
        gone = wait_for(ticks, lambda t: t[1].phase == "stimuli" and not {"v0", "v1"} & set(t[1].live), timeout=30)
        assert {"v2", "v3"} <= set(gone[1].live)
        back = wait_for(ticks, lambda t: t[1].phase == "stimuli" and {"v0", "v1"} <= set(t[1].live), timeout=90)
        assert procs["agent-v0.v1"] is not victim  # the launcher started it again
        t.join(timeout=180)
        assert not t.is_alive() and "error" not in result, result.get("error")
    finally:
        c.close()
    summary = result["summary"]
    assert summary["iterations"] == 30 and summary["agents"] == 4
    events = _events(out)
    assert sorted(e["vessel"] for e in events if e["event"] == "vessel_gone") == ["v0", "v1"]
    assert sorted(e["vessel"] for e in events if e["event"] == "vessel_rejoined") == ["v0", "v1"]
    coasted = summary["coasted_iterations"]
    assert coasted["v2"] == [] and coasted["v3"] == []
    for v in ("v0", "v1"):
        got = coasted[v]
        assert got and got == list(range(got[0], got[-1] + 1)) and got[0] <= gone[1].iteration
        assert got[-1] <= back[1].iteration
    rows = [json.loads(line) for line in (out / "trajectory.jsonl").read_text().splitlines()]
    for v in ("v0", "v1", "v2", "v3"):
        mine = {r["iteration"]: r for r in rows if r["vessel"] == v}
        assert sorted(mine) == list(range(1, 31))
        assert [i for i in mine if mine[i]["coasted"]] == coasted[v]
    assert (out / "logs" / "agent-v0.v1.log").read_text().count("vessel v0 of run") == 2


def test_the_credentials_of_the_process_hosting_v0_v1_do_not_reach_v2(tmp_path):
    from test_services_security import _move

    run = "multi3"
    sc, f = scenario_file(tmp_path, 3, 8)
    local = local_summary(sc, tmp_path / "local")
    out = tmp_path / "run"
    c = Cluster(tmp_path, run=run, vessels=["v0", "v1", "v2"], groups=[["v0", "v1"]])
    stop = threading.Event()
    try:
        c.router()
        viewer = c.session("viewer")
        tokens, data = [], []
        viewer.liveliness().declare_subscriber(keys.all_vessels(run, "alive"),
                                               lambda s: tokens.append((str(s.key_expr), str(s.kind))), history=True)
        viewer.declare_subscriber(f"org/{run}/**", lambda s: data.append(str(s.key_expr)))
        intruder = c.session("agent-v0.v1")
        intruder_token = intruder.liveliness().declare_token(keys.alive(run, "v2"))
        c.world(f, out, "--pace", "0.1", "--start-timeout", "60")
        c.agents(["v0", "v1"])

        def spam():
            i = 0
            while not stop.is_set():
                m = _move("v2", i % 9).model_copy(update={"run": run})
                intruder.put(keys.move(run, "v2"), to_wire(m))
                i += 1
                time.sleep(0.01)

        th = threading.Thread(target=spam, daemon=True)
        th.start()
        end = time.monotonic() + 90
        while not {(keys.alive(run, v), "SampleKind.PUT") for v in ("v0", "v1")} <= set(tokens) \
                and time.monotonic() < end:
            time.sleep(0.2)
        time.sleep(1.0)  # the spam goes on meanwhile
        # the positive control: the process's own tokens are seen, with the same credentials
        assert {(keys.alive(run, v), "SampleKind.PUT") for v in ("v0", "v1")} <= set(tokens)
        assert keys.alive(run, "v2") not in [k for k, _ in tokens]
        assert keys.move(run, "v2") not in data
        c.agent("v2")  # v2's own process, its own role
        assert c.procs["world"].wait(timeout=180) == 0
        stop.set()
        th.join(5)
        del intruder_token
    finally:
        stop.set()
        c.close()
    summary = json.loads((out / "summary.json").read_text())
    assert comparable(summary) == comparable(local)
    assert [e for e in _events(out) if e["event"] in ("rejected", "late", "vessel_gone")] == []
    assert summary["coasted_iterations"] == {"v0": [], "v1": [], "v2": []}
