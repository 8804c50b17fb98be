"""``orgsearch view`` without a browser: what the page is served (from a run folder and
from the world's frames), the server's guards, the command's errors, and the viewer role
on a real secured router (it reads, and the router drops whatever it tries to put).

Known answers: the run folder's own files (trajectory.jsonl, snapshots.npz, summary.json),
``orgsearch explain``'s text (services.runs.explain.explain_iteration) and the world's
start positions (world.World from the run's scenario.json)."""

import asyncio
import json
import threading
import time
import urllib.error
import urllib.request

import numpy as np
import pytest

from schemas import keys
from schemas.messages import ScenarioReply, VesselStateModel, ViewFrame, from_wire, to_wire
from services.runs.explain import explain_iteration
from services.runs.run_folder import quantize_map
from services.view import ViewError, ViewServer, ViewState, load_run_folder


def _rows(path):
    return [json.loads(line) for line in path.read_text().splitlines() if line.strip()]


def test_a_replay_shows_the_run_folder(replay_run):
    from schemas.scenario import Scenario
    from world.world import World

    st = load_run_folder(replay_run)
    summary = json.loads((replay_run / "summary.json").read_text())
    assert sorted(st.frames) == list(range(31)) and st.ended == "iterations"
    for r in _rows(replay_run / "trajectory.jsonl"):
        v = st.frames[r["iteration"]]["vessels"][r["vessel"]]
        assert (v["x"], v["y"], v["heading"]) == (r["position"][0], r["position"][1], r["heading_deg"])
        assert v["centroid"] == r["centroid"][:2] and v["attention"] == r["attention"] and v["status"] == "alive"
    w = World(Scenario.model_validate(json.loads((replay_run / "scenario.json").read_text())))
    for vid, vs in w.vessels.items():
        v = st.frames[0]["vessels"][vid]
        assert (v["x"], v["y"], v["heading"]) == (vs.position[0], vs.position[1], vs.heading_deg)
    with np.load(replay_run / "snapshots.npz") as z:
        for t in (0, 25, 30):
            assert st.map_bytes(t) == quantize_map(z[f"p_global_{t}"]).tobytes()
    for t, m in enumerate(summary["mean_p_by_iteration"]):
        assert st.frames[t]["mean_p"] == m
        assert abs(np.frombuffer(st.map_bytes(t), np.uint8).mean() / 255 - m) <= 0.5 / 255
    assert st.t_marks() == {"t80": summary["t80"], "t90": summary["t90"]} and summary["t90"] is not None
    for vid, t in (("v0", 1), ("v2", 15), ("v1", 30)):  # the decision made at t - 1, as explain prints it
        e = st.explain(vid, t)
        assert e["iteration"] == t - 1 and e["text"] == explain_iteration(replay_run, t - 1, vid)
    assert "the start: no decision yet" in st.explain("v0", 0)["text"]
    with pytest.raises(ViewError, match="no vessel 'v7' in this run; vessels: v0, v1, v2"):
        st.explain("v7", 3)
    with pytest.raises(ViewError, match="iteration 31 is not in the view"):
        st.explain("v0", 31)


def _frame(sc, t, rows=None, run="r1", **kw):
    from world.world import World

    w = World(sc)
    return ViewFrame(run=run, sender="world", iteration=t, mean_p=0.5, shape=w.grid.shape,
                     p=quantize_map(w.p_global), vessels={v: VesselStateModel.of(w.vessels[v]) for v in w.vessel_ids},
                     rows=rows or {}, **kw)


def test_live_frames_are_checked_and_statuses_follow_the_rows():
    from world.fleet import with_vessels
    from world.scenarios import load_scenario

    sc = with_vessels(load_scenario("paper-fig15"), 2)
    st = ViewState(sc.model_dump(mode="json"), "r1", "live", "tcp/127.0.0.1:1")

    def traj(t, coasted):
        return [json.dumps({"iteration": t, "vessel": v, "position": [1.0, 2.0, 0.0], "heading_deg": 0.0,
                            "coasted": v == "v1" and coasted}) for v in ("v0", "v1")]

    assert st.add_frame(_frame(sc, 0))["iteration"] == 0
    assert st.add_frame(_frame(sc, 0)) is None  # a repeat (a restarted world) is shown once
    f = st.add_frame(_frame(sc, 1, {"trajectory": traj(1, True)}))
    assert f["vessels"]["v1"]["status"] == "coasting" and f["vessels"]["v0"]["status"] == "alive"
    f = st.add_frame(_frame(sc, 2, {"trajectory": traj(2, False)}, ended="until_p"))
    assert f["vessels"]["v1"]["status"] == "rejoined" and st.ended == "until_p" and st.status == "ended"
    bad = [
        (_frame(sc, 3, run="r2"), "of run 'r2', this view is of run 'r1'"),
        (_frame(sc, 3, {"events": ["{not json"]}), "events row 0 of iteration 3 is not JSON"),
        (_frame(sc, 3, {"decisions": [json.dumps({"iteration": 3, "vessel": "v0"})]}), "decisions of 2 expected"),
        (_frame(sc, 3, {"trajectory": [json.dumps({"iteration": 3, "vessel": "v9"})]}), "vessel 'v9'"),
        (_frame(with_vessels(load_scenario("paper-fig15"), 3), 3), "the scenario has"),
    ]
    for msg, why in bad:
        with pytest.raises(ViewError, match=why):
            st.add_frame(msg)
    assert sorted(st.frames) == [0, 1, 2]


def _get(url, headers=None):
    req = urllib.request.Request(url, headers=headers or {})
    try:
        with urllib.request.urlopen(req, timeout=10) as r:
            return r.status, r.read(), dict(r.headers)
    except urllib.error.HTTPError as e:
        return e.code, e.read(), dict(e.headers)


def test_the_server_serves_the_page_read_only_on_loopback(replay_run):
    st = load_run_folder(replay_run)
    server = ViewServer(lambda: st, port=0).start()
    try:
        assert server.host == "127.0.0.1" and server._runner.addresses[0][0] == "127.0.0.1"
        base = server.url
        code, body, headers = _get(base)
        assert code == 200 and b"/static/view.js" in body and "script-src 'self'" in headers["Content-Security-Policy"]
        for asset in ("view.js", "view.css"):
            assert _get(base + "static/" + asset)[0] == 200
        assert _get(base + "static/../../secret")[0] == 404
        meta = json.loads(_get(base + "api/meta")[1])
        assert meta["mode"] == "replay" and meta["vessels"] == ["v0", "v1", "v2"] and meta["last"] == 30
        assert (meta["t80"], meta["t90"]) == (meta["summary"]["t80"], meta["summary"]["t90"])
        frames = json.loads(_get(base + "api/frames?since=28")[1])["frames"]
        assert [f["iteration"] for f in frames] == [28, 29, 30]
        with np.load(replay_run / "view.npz") as z:
            assert _get(base + "api/map?iteration=17")[1] == z["p"][17].tobytes()
        e = json.loads(_get(base + "api/explain?vessel=v1&iteration=12")[1])
        assert e["text"] == explain_iteration(replay_run, 11, "v1")
        code, body, _ = _get(base + "api/explain?vessel=v1&iteration=twelve")
        assert code == 400 and b"iteration must be an integer, got 'twelve'" in body
        code, body, _ = _get(base + "api/map?iteration=99")
        assert code == 404 and b"no map of iteration 99" in body
        # DNS rebinding: a page of another name that resolves here is refused
        code, body, _ = _get(base + "api/meta", {"Host": f"evil.example:{server.port}"})
        assert code == 421 and b"answers to 127.0.0.1" in body

        async def ws(origin):
            import aiohttp

            async with aiohttp.ClientSession() as s:
                async with s.ws_connect(base + "ws", headers={"Origin": origin}) as w:
                    return (await w.receive_json(timeout=10))["type"]

        assert asyncio.run(ws(base.rstrip("/"))) == "meta"
        import aiohttp

        with pytest.raises(aiohttp.WSServerHandshakeError) as err:
            asyncio.run(ws("http://evil.example"))
        assert err.value.status == 403
    finally:
        server.stop()


def test_view_command_errors(tmp_path, capsys, replay_run):
    from services.cli import main

    assert main(["view", str(tmp_path / "nowhere")]) == 2
    assert "is not a folder" in capsys.readouterr().err
    (tmp_path / "running").mkdir()
    assert main(["view", str(tmp_path / "running")]) == 2
    assert "no summary.json: not a finished run folder" in capsys.readouterr().err
    assert main(["view", str(replay_run), "--connect", "tcp/127.0.0.1:1"]) == 2
    assert "--connect are for a live run" in capsys.readouterr().err
    assert main(["view", "--connect", "tcp/127.0.0.1:1"]) == 2
    assert "a live view needs --run ID" in capsys.readouterr().err
    assert main(["view", "--run", "bad/id"]) == 2
    assert "is not a run id" in capsys.readouterr().err
    assert main(["view", str(replay_run), "--port", "70000"]) == 2
    assert "--port must be between 0 and 65535" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(["view", "--keys", str(tmp_path), "--config", "x.json5"])
    assert "not allowed with argument" in capsys.readouterr().err
    from services.cli.main import build_parser

    assert build_parser().parse_args(["view", str(replay_run)]).host == "127.0.0.1"
    busy = ViewServer(lambda: None, port=0).start()  # a port already taken is named
    try:
        assert main(["view", str(replay_run), "--port", str(busy.port)]) == 2
        assert f"cannot listen on 127.0.0.1:{busy.port}" in capsys.readouterr().err
    finally:
        busy.stop()


@pytest.mark.service
def test_the_viewer_role_reads_and_the_router_drops_its_puts(tmp_path):
    """On a secured router the viewer gets the scenario and the frames; whatever it puts,
    tokens it declares or queries it answers never reach anyone (a second viewer session,
    which hears everything under the run, sees the world's data and none of it), and the
    run ends as the in-process one."""
    from zenoh_harness import Cluster, comparable, local_summary, scenario_file

    run = "vw1"
    sc, f = scenario_file(tmp_path, 1, 8)
    local = local_summary(sc, tmp_path / "local")
    out = tmp_path / "run"
    c = Cluster(tmp_path, run=run, vessels=["v0"])
    stop = threading.Event()
    marker = b"from-the-viewer"
    try:
        c.router()
        watcher = c.session("viewer")
        heard, tokens = [], []
        watcher.declare_subscriber(f"org/{run}/**", lambda s: heard.append((str(s.key_expr), s.payload.to_bytes())))
        watcher.liveliness().declare_subscriber(f"org/{run}/**", lambda s: tokens.append(str(s.key_expr)),
                                                history=True)
        viewer = c.session("viewer")
        token = viewer.liveliness().declare_token(keys.alive(run, "v1"))
        fake = viewer.declare_queryable(keys.snapshot(run), lambda q: q.reply(keys.snapshot(run), b"\x80"))
        c.world(f, out, "--pace", "0.3")
        c.agent("v0")
        targets = [keys.move(run, "v0"), keys.stop(run), keys.tick(run), keys.frame(run), keys.events(run),
                   keys.stimuli(run, "v0"), keys.filtered(run, "v0"), keys.knowledge(run, "v0")]

        def spam():
            while not stop.is_set():
                for k in targets:
                    viewer.put(k, marker)
                time.sleep(0.02)

        t = threading.Thread(target=spam, daemon=True)
        t.start()
        info = None
        end = time.monotonic() + 60
        while info is None and time.monotonic() < end:  # the viewer may ask for the scenario
            for reply in viewer.get(keys.scenario(run), timeout=5.0):
                if reply.ok is not None:
                    info = from_wire(ScenarioReply, reply.ok.payload.to_bytes())
            time.sleep(0.2)
        assert info is not None and info.vessels == ["v0"]
        while not [k for k, p in heard if k == keys.frame(run) and from_wire(ViewFrame, p).iteration >= 3]:
            assert time.monotonic() < end, "no frame of iteration 3"
            time.sleep(0.1)
        import zenoh

        history = [r.ok.payload.to_bytes() for r in viewer.get(f"{keys.frames(run)}?since=1", timeout=5.0,
                                                               consolidation=zenoh.ConsolidationMode.NONE)
                   if r.ok is not None]  # ... and for the frames so far
        assert c.procs["world"].wait(timeout=120) == 0
        stop.set()
        t.join(5)
        del token, fake
    finally:
        stop.set()
        c.close()
    frames = {from_wire(ViewFrame, p).iteration: p for k, p in heard if k == keys.frame(run)}
    assert sorted(frames) == list(range(9))  # the positive control: the world's frames arrive
    assert from_wire(ViewFrame, frames[8]).ended == "iterations"
    got = [from_wire(ViewFrame, p).iteration for p in history]
    assert len(got) >= 3 and got == list(range(1, len(got) + 1))
    assert all(p == frames[i] for i, p in zip(got, history))  # the very frames that were published
    assert not [k for k, p in heard if p == marker]
    assert keys.alive(run, "v1") not in tokens and keys.alive(run, "v0") in tokens
    summary = json.loads((out / "summary.json").read_text())
    assert comparable(summary) == comparable(local)
    events = _rows(out / "events.jsonl")
    assert [e for e in events if e["event"] in ("rejected", "late", "vessel_gone")] == []
    assert "rejected" not in c.log("agent-v0")


@pytest.mark.service
def test_run_with_view_opens_the_page_beside_the_run_and_keeps_it(tmp_path):
    """`orgsearch run --view PORT`: the launcher makes the run's viewer credentials and
    starts the page; after the run the page stays (with the whole run) until Ctrl-C."""
    import signal
    import subprocess
    import sys

    from services.launcher import child_env
    from services.router import free_port

    port = free_port()
    out = tmp_path / "run"
    err_file = tmp_path / "stderr.txt"
    p = subprocess.Popen([sys.executable, "-m", "services.cli", "run", "--scenario", "paper-fig15", "--iterations", "6",
                          "--out", str(out), "--view", str(port), "--quiet"], env=child_env(),
                         stdout=subprocess.PIPE, stderr=open(err_file, "w"), text=True)
    try:
        metas = []
        end = time.monotonic() + 120
        while time.monotonic() < end and p.poll() is None:
            try:
                metas.append(json.loads(_get(f"http://127.0.0.1:{port}/api/meta")[1]))
            except (urllib.error.URLError, ConnectionError, ValueError):
                pass
            if metas and metas[-1].get("status") == "ended":
                break
            time.sleep(0.2)
        assert metas and metas[-1]["status"] == "ended" and metas[-1]["ended"] == "iterations"
        assert metas[-1]["last"] == 6 and metas[-1]["vessels"] == ["v0"] and metas[-1]["mode"] == "live"
        frames = json.loads(_get(f"http://127.0.0.1:{port}/api/frames")[1])["frames"]
        assert [f["iteration"] for f in frames] == list(range(7))  # every iteration, from the first
        while "press Ctrl-C to close it" not in err_file.read_text():
            assert p.poll() is None and time.monotonic() < end, err_file.read_text()
            time.sleep(0.2)
        assert (out / "summary.json").exists()  # the run is over, its world and agents gone ...
        time.sleep(1.0)
        assert p.poll() is None  # ... and the page stays
        assert json.loads(_get(f"http://127.0.0.1:{port}/api/meta")[1])["status"] == "ended"
        p.send_signal(signal.SIGINT)  # until Ctrl-C
        stdout, _ = p.communicate(timeout=60)
        stderr = err_file.read_text()
    finally:
        if p.poll() is None:
            p.kill()
            p.communicate()
    assert p.returncode == 0, stderr
    assert "paper-fig15: 1 vessel(s), 6 iterations" in stdout
    assert f"view: http://127.0.0.1:{port}/" in stderr and "press Ctrl-C to close it" in stderr
    summary = json.loads((out / "summary.json").read_text())
    traj = {r["iteration"]: r for r in _rows(out / "trajectory.jsonl")}
    for f in frames[1:]:
        assert (f["vessels"]["v0"]["x"], f["vessels"]["v0"]["y"]) == tuple(traj[f["iteration"]]["position"][:2])
        assert f["mean_p"] == summary["mean_p_by_iteration"][f["iteration"]]
    view_log = (out / "logs" / "view.log").read_text()
    assert "frame rejected" not in view_log and "viewer.json5" not in view_log
    with pytest.raises((urllib.error.URLError, ConnectionError)):
        urllib.request.urlopen(f"http://127.0.0.1:{port}/api/meta", timeout=2)  # and it is gone


def test_host_names_and_binding_rules():
    from services.cli.view import _loopback
    from services.view.server import LOOPBACK_NAMES, _hostname

    assert [_hostname(h) for h in ("127.0.0.1:8050", "LOCALHOST:1", "[::1]:8050", "http://[::1]:8050", "evil.example",
                                   "http://evil.example:8050")] == \
        ["127.0.0.1", "localhost", "::1", "::1", "evil.example", "evil.example"]
    assert ViewServer(lambda: None).allowed == LOOPBACK_NAMES  # the default: this machine only
    assert ViewServer(lambda: None, host="0.0.0.0").allowed is None  # asked for every address: any name
    assert ViewServer(lambda: None, host="10.1.2.3").allowed == LOOPBACK_NAMES | {"10.1.2.3"}
    assert _loopback("127.0.0.1") and _loopback("::1") and _loopback("localhost")
    assert not _loopback("0.0.0.0") and not _loopback("10.1.2.3") and not _loopback("example.org")


def test_a_broken_line_in_a_run_folder_is_named_by_each_reader(tmp_path, capsys, replay_run):
    """One reader of a run folder's JSON lines (run_folder.read_jsonl) for the view, explain
    and the open loop: a line that is not JSON is named by file and line, in each one's own
    error, and a missing optional file is no rows."""
    import shutil

    from services.bench.openloop import plan_from_run
    from services.cli import main
    from services.runs.explain import ExplainError, explain_iteration
    from services.runs.jsonl import read_jsonl

    run = tmp_path / "run"
    shutil.copytree(replay_run, run)
    rows = (run / "trajectory.jsonl").read_text().splitlines()
    n = len(rows)
    rows.insert(1, "  ")  # a blank line is skipped, and counted in the line numbers
    (run / "trajectory.jsonl").write_text("\n".join(rows) + "\n")
    got = read_jsonl(run / "trajectory.jsonl")
    assert len(got) == n > 3 and got[1] == json.loads(rows[2])
    rows[3] = rows[3][:-5]  # the fourth line cut short
    (run / "trajectory.jsonl").write_text("\n".join(rows) + "\n")
    want = f"{run / 'trajectory.jsonl'}: line 4 is not JSON"
    with pytest.raises(ViewError, match="line 4 is not JSON"):
        load_run_folder(run)
    assert main(["view", str(run)]) == 2 and want in capsys.readouterr().err
    with pytest.raises(ExplainError, match="line 4 is not JSON"):
        explain_iteration(run, 5, "v0")
    assert main(["explain", str(run), "--iteration", "5"]) == 2 and want in capsys.readouterr().err
    with pytest.raises(ValueError, match="line 4 is not JSON"):
        plan_from_run(run)
    assert read_jsonl(run / "nothing.jsonl") == []
    with pytest.raises(FileNotFoundError):
        read_jsonl(run / "nothing.jsonl", missing_ok=False)
