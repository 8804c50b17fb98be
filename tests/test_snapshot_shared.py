"""The speculation's snapshot, fetched once per iteration per agent process and shared
with the workers through files (services.worker.SharedArrays), not piped per alternate.

Answers known independently: the alternates' results of the full-bytes path (the job
decoded by ``services.worker.run_job`` from ``job_to_bytes``, what ``python -m
services.worker`` does on another host) and of the in-process library call
(``run_alternate`` on the snapshot object); the snapshot's arrays as the world made them;
the iterations a speculation is due (``i % interval == 0``). Real worker processes (the
fork server), a real router, world and agent processes."""

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from schemas.codec import encode


def _sc(vessels=2, sharing_steps=None):
    from world.fleet import with_vessels
    from world.scenarios import load_scenario

    sc = with_vessels(load_scenario("paper-fig15"), vessels)
    if sharing_steps:
        sc.speculation.steps = sharing_steps
    return sc


def _jobs(sc, sharing, iterations=5, vid="v0"):
    """The jobs of one speculation of ``vid`` after ``iterations`` steps of a world of
    ``sc``'s vessels (every ORG steering), as ``speculate`` makes them."""
    from org_agent.factory import make_org
    from org_agent.speculation import Experiment, SpecJob, make_experiments
    from world.sonar import build_sonar
    from world.world import World

    table = build_sonar(sc)
    w = World(sc, table, sharing=sharing)
    orgs = {v: make_org(sc, w, v) for v in w.vessel_ids}
    for _ in range(iterations):
        moves = {v: o.decide(w.sense(v)).move for v, o in orgs.items()}
        states = w.step(moves)
        for v, o in orgs.items():
            o.observe(states[v])
    org = orgs[vid]
    exps = [Experiment("none")] + make_experiments(org, w.iteration)
    assert len(exps) == 3
    state, snap = org.to_state(), w.snapshot()
    return table, snap, [SpecJob(state, snap, e, sc.speculation_steps, vid, sharing) for e in exps]


def _same(results, reference):
    assert [r.score for r in results] == [r.score for r in reference]
    assert [encode(r.knowledge) for r in results] == [encode(r.knowledge) for r in reference]
    assert [r.path for r in results] == [r.path for r in reference]
    assert [r.experiment.to_dict() for r in results] == [r.experiment.to_dict() for r in reference]


def _arrays(snap) -> dict:
    out = {"p_global": snap.p_global, "sensed": snap.sensed, "miss": snap.miss, "pings": snap.pings}
    out.update({f"p_view/{k}": v for k, v in snap.p_view.items()})
    out.update({f"last_ping/{k}": v for k, v in snap.last_ping.items()})
    return {k: v.copy() for k, v in out.items()}


@pytest.mark.parametrize("sharing", ["map", "none"])
def test_the_shared_path_gives_the_alternates_of_the_full_bytes_path(sharing):
    from org_agent.speculation import run_alternate
    from services.worker import fork_runner, job_to_bytes, result_from_bytes, run_job

    sc = _sc(2)
    table, snap, jobs = _jobs(sc, sharing)
    sd = sc.model_dump(mode="json")
    full = [result_from_bytes(run_job(job_to_bytes(j, sd))) for j in jobs]
    library = [run_alternate(j, sc, table) for j in jobs]
    runner = fork_runner(sc, table, tag="t-equal")
    try:
        shared = runner(jobs)
        again = runner(jobs)  # the snapshot file kept from the first call: every alternate starts afresh
        st = runner.stats()
        d = runner.shared.store.dir
        assert d.is_dir() and d.name.startswith(f"orgsearch-shm-{os.getpid()}-t-equal-")
    finally:
        runner.close()
    _same(full, library)
    _same(shared, full)
    _same(again, full)
    assert len({r.score for r in full}) > 1  # the alternates do differ: the comparison can tell
    # one snapshot file for both calls; per alternate only the small parts were piped
    assert st["alternates"] == 6 and st["snapshots_shared"] == 1
    assert st["snapshot_bytes"] >= sum(a.nbytes for a in _arrays(snap).values())
    # (the internal map here is smaller than SHARE_MIN_BYTES, so it is piped, as before)
    grid = sum(a.nbytes for a in _arrays(snap).values())
    assert st["piped_bytes"] / 6 <= len(job_to_bytes(jobs[0], sd)) - 0.95 * grid
    assert not d.exists()


@pytest.mark.parametrize("sharing", ["map", "none"])
def test_the_speculation_snapshot_replays_as_the_whole_one_with_a_few_arrays(sharing):
    """World.speculation_snapshot: the alternates replayed from it (the library call and
    through the workers' shared files) are those of the whole snapshot, bit for bit; it
    holds three grid arrays in shared modes and two more per vessel asked for under
    ``none``, whatever the fleet; its last pings are the fleet's elementwise max."""
    from dataclasses import replace

    from org_agent.speculation import run_alternate
    from services.worker import fork_runner

    sc = _sc(3)
    table, whole, jobs = _jobs(sc, sharing, vid="v1")
    w_ids = list(whole.vessels)
    from world.world import World

    w = World(sc, table, sharing=sharing)
    w.restore(whole)
    spec = w.speculation_snapshot(["v1"])
    lp = np.maximum(np.maximum(whole.last_ping["v0"], whole.last_ping["v1"]), whole.last_ping["v2"])
    assert lp.max() == whole.iteration and np.array_equal(spec.last_ping_global, lp)
    grid = [spec.p_global, spec.sensed, spec.last_ping_global, *spec.p_view.values(), *spec.last_ping.values()]
    assert len(grid) == (3 if sharing != "none" else 5) and spec.miss is None and spec.pings is None
    assert set(spec.vessels) == set(w_ids)  # every vessel's state: the others' pings are predicted from them
    assert np.array_equal(spec.p_global, whole.p_global) and np.array_equal(spec.sensed, whole.sensed)
    reference = [run_alternate(j, sc, table) for j in jobs]
    spec_jobs = [replace(j, snapshot=spec) for j in jobs]
    _same([run_alternate(j, sc, table) for j in spec_jobs], reference)
    runner = fork_runner(sc, table, tag="t-spec")
    try:
        _same(runner(spec_jobs), reference)
    finally:
        runner.close()
    # the same from the whole snapshot's own selection (what the world service serves)
    sel = whole.for_vessels(["v1"])
    assert set(sel.p_view) == set(sel.last_ping) == {"v1"} and np.array_equal(sel.last_ping_global, lp)
    _same([run_alternate(replace(j, snapshot=sel), sc, table) for j in jobs], reference)
    if sharing == "none":
        other = w.speculation_snapshot(["v0"])
        with pytest.raises(KeyError, match="'v1' has no map of its own"):
            run_alternate(replace(jobs[0], snapshot=other), sc, table)
        with pytest.raises(KeyError, match="no vessel 'v9'"):
            w.speculation_snapshot(["v9"])


def test_without_room_for_the_files_the_jobs_go_whole_down_the_pipes(tmp_path, caplog):
    from services.worker import fork_runner, job_to_bytes, result_from_bytes, run_job

    sc = _sc(2)
    table, snap, jobs = _jobs(sc, "map")
    sd = sc.model_dump(mode="json")
    (tmp_path / "not-a-folder").write_text("")
    runner = fork_runner(sc, table, root=tmp_path / "not-a-folder")
    try:
        with caplog.at_level("WARNING", logger="orgsearch.worker"):
            got = runner(jobs)
    finally:
        runner.close()
    _same(got, [result_from_bytes(run_job(job_to_bytes(j, sd))) for j in jobs])
    assert runner.stats()["piped_bytes"] == sum(len(job_to_bytes(j, sd)) for j in jobs)
    assert "not-a-folder" in caplog.text and "piping the whole jobs" in caplog.text


def test_the_spawned_worker_on_the_full_bytes_gives_the_same_alternates():
    """``python -m services.worker`` per alternate, the job on stdin (the path of a worker
    on another host): the results of the in-process library call."""
    from org_agent.speculation import run_alternate
    from services.worker import spawn_runner

    sc = _sc(2)
    table, snap, jobs = _jobs(sc, "map")
    _same(spawn_runner(sc)(jobs), [run_alternate(j, sc, table) for j in jobs])


def test_a_local_run_with_speculation_processes_is_the_run_without(tmp_path):
    """``run --local`` with ``speculation.processes`` (pool_runner: the alternates in a
    process pool, the jobs pickled) writes the run of the in-process runner."""
    from services.runs.local import run_local

    sc = _sc(2)
    sc.run.iterations = 6  # a speculation at 5
    runs = {}
    for procs in (False, True):
        x = sc.model_copy(deep=True)
        x.speculation.processes = procs
        runs[procs] = run_local(x, tmp_path / str(procs), plots=False)
    drop = ("wall_s", "speculation_wall_share")
    assert {k: v for k, v in runs[True].items() if k not in drop} == {k: v for k, v in runs[False].items()
                                                                      if k not in drop}
    for f in ("trajectory.jsonl", "decisions.jsonl", "rules.jsonl"):
        assert (tmp_path / "True" / f).read_text() == (tmp_path / "False" / f).read_text(), f
    spec = [json.loads(ln) for ln in (tmp_path / "True" / "speculation.jsonl").read_text().splitlines()]
    assert [(e["iteration"], len(e["scores"])) for e in spec] == [(5, 3), (5, 3)]


def test_an_alternate_writing_its_world_leaves_the_shared_arrays_unchanged():
    from org_agent.speculation import SpecJob, run_alternate
    from services.worker import SharedArrays, _snapshot_from_parts, _snapshot_parts, attach, fork_runner
    from world.sonar import build_sonar

    sc = _sc(2)
    table, snap, jobs = _jobs(sc, "map")
    before = _arrays(snap)
    store = SharedArrays("t-write")
    try:
        small, arrays = _snapshot_parts(snap)
        ref = store.put("snap", arrays)
        mine = _snapshot_from_parts(small, ref)  # copy-on-write, as a worker maps it
        r = run_alternate(SpecJob(jobs[0].org_state, mine, jobs[0].experiment, jobs[0].steps, "v0", "map"), sc,
                          table, own=True)
        assert r.score > 0 and not np.array_equal(mine.p_global, before["p_global"])  # it did write its world
        back = attach(ref)  # a fresh read-only map of the file: as it was written
        assert sorted(back) == sorted(before)
        for k, a in before.items():
            assert back[k].dtype == a.dtype and np.array_equal(back[k], a), k
        with pytest.raises(ValueError, match="read-only"):
            back["p_global"][0] = 0.5
        # the same through real workers: the runner's snapshot file after a speculation
        runner = fork_runner(sc, table, tag="t-write2")
        try:
            runner(jobs)
            kept = attach(runner.shared._snap_ref)
            for k, a in before.items():
                assert np.array_equal(kept[k], a), k
            fresh = build_sonar(sc).se
            t = attach(runner.shared.table_ref["ref"])
            assert np.array_equal(t["se"], fresh)
            # the runner's own table now reads the file too (one copy per process), read-only
            assert np.array_equal(table.se, fresh) and not table.se.flags.writeable
        finally:
            runner.close()
    finally:
        store.close()
    for k, a in _arrays(snap).items():  # and the agent's own snapshot object
        assert np.array_equal(a, before[k]), k


def test_a_reference_to_a_removed_or_truncated_file_names_the_problem(tmp_path):
    from services.worker import SharedArrays, SharedError, attach

    store = SharedArrays("t-bad", root=tmp_path)
    ref = store.put("x", {"a": np.arange(10.0)})
    assert np.array_equal(attach(ref)["a"], np.arange(10.0))
    with pytest.raises(SharedError, match="hold 80 bytes, the reference says 81"):
        attach({**ref, "size": 81})
    with pytest.raises(SharedError, match="lies outside"):
        attach({**ref, "arrays": {"a": ["<f8", [11], 0]}})
    with pytest.raises(SharedError, match="dtype object is not allowed|dtype"):
        attach({**ref, "arrays": {"a": ["|O", [1], 0]}})
    with pytest.raises(SharedError, match="malformed shape"):
        attach({**ref, "arrays": {"a": ["<f8", [-1], 0]}})
    with pytest.raises(SharedError, match="needs a path"):
        attach({"path": ref["path"]})
    # no bound but the file's: a 256 x 256 grid's SE table has more elements than a wire message may
    big = store.put("big", {"b": np.ones((1 << 24) + 1, dtype=bool)})
    assert attach(big)["b"].shape == ((1 << 24) + 1,) and bool(attach(big)["b"][-1])
    store.drop(big)
    store.drop(ref)
    with pytest.raises(SharedError, match="are gone"):
        attach(ref)
    store.close()
    assert not any(tmp_path.iterdir())


def test_a_directory_left_by_a_killed_owner_is_swept_by_the_next_store(tmp_path):
    from services.worker import SharedArrays

    code = ("import sys, time, numpy as np; from services.worker import SharedArrays; "
            f"s = SharedArrays('t-kill', root={str(tmp_path)!r}); s.put('a', {{'a': np.zeros(4)}}); "
            "print(s.dir, flush=True); time.sleep(60)")
    p = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, text=True,
                         env={**os.environ, "PYTHONPATH": str(Path(__file__).resolve().parents[1])})
    try:
        left = Path(p.stdout.readline().strip())
        assert left.is_dir() and len(list(left.iterdir())) == 1
    finally:
        p.kill()
        p.wait()
    assert left.is_dir()  # SIGKILL: nobody removed it
    mine = SharedArrays("t-sweep", root=tmp_path)
    try:
        assert not left.exists() and mine.dir.is_dir()
    finally:
        mine.close()


# -- over Zenoh: a real router, world and agent process ---------------------------------

def _shared_dir(log: str) -> Path:
    lines = [ln for ln in log.splitlines() if "map shared arrays from " in ln]
    assert len(lines) == 1, log[-2000:]
    return Path(lines[0].rsplit("map shared arrays from ", 1)[1].strip())


@pytest.mark.service
def test_two_vessels_in_one_process_get_one_snapshot_per_iteration_and_its_files_go(tmp_path):
    from schemas import keys
    from schemas.messages import StopMsg, to_wire
    from zenoh_harness import Cluster, scenario_file

    sc, f = scenario_file(tmp_path, 2, 11)
    interval = sc.speculation.interval
    due = [i for i in range(1, 11) if i % interval == 0]  # stimuli iterations 0..10
    assert due == [5, 10]
    out = tmp_path / "run"
    c = Cluster(tmp_path, run="snap1", vessels=["v0", "v1"], groups=[["v0", "v1"]])
    try:
        c.router()
        world = c.world(f, out)
        agent = c.agents(["v0", "v1"])
        assert world.wait(timeout=25) == 0
        # the world's "done" tick ends it; the launcher's stop too, if the tick was missed
        c.session("launcher").put(keys.stop(c.run), to_wire(StopMsg(run=c.run, sender="launcher", iteration=0)))
        assert agent.wait(timeout=15) == 0
    finally:
        c.close()
    spec = [json.loads(ln) for ln in (out / "speculation.jsonl").read_text().splitlines()]
    assert sorted((s["iteration"], s["vessel"]) for s in spec) == [(i, v) for i in due for v in ("v0", "v1")]
    timing = json.loads((out / "timing.json").read_text())
    assert timing["snapshot_queries"] == len(due)  # not one per vessel: 4
    log = c.log("agent-v0.v1")
    fetched = [ln for ln in log.splitlines() if "snapshot of iteration" in ln and "fetched" in ln]
    assert [int(ln.split("snapshot of iteration ")[1].split()[0]) for ln in fetched] == due
    assert f"{len(due)} snapshot get(s) ({len(due)} served from the process's cache)" in log
    from services.bench.system import speculation_traffic

    t = speculation_traffic(tmp_path / "logs")
    assert (t["gets"], t["hits"], t["alternates"], t["snapshot_files"]) == (2, 2, 2 * 2 * 3, 2)
    from services.worker_slots import slot_count

    assert 1 <= t["workers"] <= slot_count()  # the 12 alternates in reused workers, at most one per slot
    # the files hold the arrays the world sent (less msgpack's framing and the small parts)
    assert 0.9 * timing["snapshot_bytes"] < t["snapshot_bytes"] < timing["snapshot_bytes"]
    d = _shared_dir(log)
    assert d.name.startswith(f"orgsearch-shm-{agent.pid}-snap1-")
    assert not d.exists()


@pytest.mark.service
def test_sigterm_removes_the_agent_process_shared_files(tmp_path):
    from schemas import keys
    from schemas.messages import Tick, from_wire
    from zenoh_harness import Cluster, scenario_file, subscribe, wait_for

    sc, f = scenario_file(tmp_path, 2, 40)
    c = Cluster(tmp_path, run="snap2", vessels=["v0", "v1"], groups=[["v0", "v1"]])
    try:
        c.router()
        ticks = subscribe(c.session("viewer"), keys.tick(c.run), lambda d: from_wire(Tick, d))
        c.world(f, tmp_path / "run", "--pace", "0.2")
        agent = c.agents(["v0", "v1"])
        wait_for(ticks, lambda t: t[1].phase == "stimuli" and t[1].iteration >= 7, timeout=25)
        d = _shared_dir(c.log("agent-v0.v1"))
        names = [p.name.split("-", 1)[1] for p in d.iterdir()]
        # the table, the snapshot of the last speculation (5 or, if this test lags, 10), and
        # during a speculation the ORG state of the vessel speculating
        assert "table.bin" in names and len([n for n in names if n.startswith("snap-")]) == 1, names
        assert all(n in ("table.bin", "org-v0.bin", "org-v1.bin") or n.startswith("snap-") for n in names), names
        agent.send_signal(signal.SIGTERM)
        assert agent.wait(timeout=15) == 130
        assert not d.exists()
    finally:
        c.close()


@pytest.mark.service
def test_a_failed_snapshot_is_not_cached_and_each_vessel_gets_its_error(tmp_path):
    """Two vessels of one frame against a real world waiting at iteration 0: a snapshot
    the world does not have fails for each vessel with the world's answer (nothing
    cached), the one it has is fetched once and served to both; it holds no vessel's own
    map (sharing map), and a get for a vessel not in the run is refused by name."""
    import zenoh  # noqa: F401 - the session below

    from schemas import keys
    from services.agent_service import AgentService, build_frame, fetch_scenario
    from zenoh_harness import Cluster, scenario_file

    sc, f = scenario_file(tmp_path, 2, 5)
    c = Cluster(tmp_path, run="snap3")
    try:
        c.router()
        c.world(f, tmp_path / "run", "--start-timeout", "60")
        s = c.session()
        info = fetch_scenario(s, c.run, timeout_s=20)
        frame = build_frame(info, "inproc")
        a, b = (AgentService(s, c.run, v, workers="inproc", snapshot_timeout_s=5) for v in ("v0", "v1"))
        a._build(info, frame)
        b._build(info, frame)
        for svc in (a, b):
            with pytest.raises(TimeoutError, match="the world has no snapshot of iteration 7"):
                svc._snapshot(7)
        assert frame.snapshots.gets == 2 and frame.snapshots.hits == 0
        first = a._snapshot(0)
        assert b._snapshot(0) is first and first.iteration == 0
        assert frame.snapshots.gets == 3 and frame.snapshots.hits == 1
        frame.snapshots.seen(0)
        assert frame.snapshots.snapshot is first  # the same iteration again: kept
        # what a get asks for: the alternates of its vessels; in a shared mode no vessel's
        # own map, so any set of vessels gets the same few arrays
        assert frame.snapshots.vessels == ["v0", "v1"]
        assert first.p_view == {} and first.last_ping == {} and first.last_ping_global.shape == first.p_global.shape

        def get(sel):
            (r,) = list(s.get(f"{keys.snapshot(c.run)}?iteration=0;{sel}", timeout=10))
            return r.ok.payload.to_bytes() if r.ok is not None else r.err.payload.to_bytes()

        assert get("vessels=v0") == get("vessels=v0,v1") == get("vessels=v1")
        assert b"no vessel 'v7'" in get("vessels=v0,v7")
    finally:
        c.close()


def test_the_depth_rows_per_level_are_those_of_every_cell():
    """World.depth_idx, found per level and repeated over the columns, is the table's
    nearest target depth of every cell's own depth (the whole-grid formula)."""
    from world.sonar import build_sonar
    from world.world import World

    sc = _sc(2)
    for depths in ([15.0 * k for k in range(13)], [5.0, 100.0, 101.0], [190.0]):
        x = sc.model_copy(deep=True)
        x.grid.depths_m = depths
        w = World(x, build_sonar(x))
        whole = np.abs(np.abs(w.positions[:, 2])[:, None] - w.table.depths[None, :]).argmin(axis=1)
        assert w.depth_idx.shape == (w.grid.n,) and np.array_equal(w.depth_idx, whole)


def test_a_worker_table_is_the_built_table():
    from services.worker import SharedArrays, _table_arrays, attach
    from world.sonar import build_sonar
    from world.sonar.table import SETable

    sc = _sc(1)
    built = build_sonar(sc)
    store = SharedArrays("t-table")
    try:
        ref = store.put("table", _table_arrays(built))
        t = SETable.checked(**attach(ref), source=built.source, se_min=built.se_min, se_max=built.se_max)
        assert (t.se_min, t.se_max) == (float(built.se.min()), float(built.se.max()))
        u = SETable.checked(**attach(ref))  # no extremes given: read from the map
        assert (u.se_min, u.se_max) == (t.se_min, t.se_max)
        for f in ("platform_x", "platform_y", "sonar_depths", "azimuths_deg", "ranges", "depths", "se"):
            assert np.array_equal(getattr(t, f), getattr(built, f)), f
        assert np.array_equal(t.lookup(3000.0, 5000.0, 10.0, np.array([0.0, 95.0]), np.array([500.0, 5500.0]),
                                       np.array([0, 2])),
                              built.lookup(3000.0, 5000.0, 10.0, np.array([0.0, 95.0]), np.array([500.0, 5500.0]),
                                           np.array([0, 2])))
        with pytest.raises(ValueError, match="SE array has shape"):
            SETable.checked(**{**attach(ref), "depths": built.depths[:-1]})
        with pytest.raises(ValueError, match="needs se"):
            SETable.checked(**{k: v for k, v in attach(ref).items() if k != "se"})
        with pytest.raises(ValueError, match="no field 'colour'"):
            SETable.checked(**attach(ref), colour=1)
    finally:
        store.close()
