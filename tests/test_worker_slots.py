"""The host's bounded pool of speculation workers (services.worker_slots): N slots as
flock'ed files shared by every agent process of the host. Answers known independently:
at most N holders at once (counted by the test's own start/finish), a lock held by
another process (a real one, then SIGKILLed) blocks and is freed by the kernel, results
in payload order, and the fork runner's alternates equal the library call's."""

import os
import signal
import subprocess
import sys
import threading
import time

import pytest

from services.worker_slots import HostSlots, host_slots, slot_count


def test_the_slot_count_is_the_cores_or_the_environment():
    assert slot_count({}) == max(1, os.cpu_count() or 1)
    assert slot_count({"ORGSEARCH_SPEC_WORKERS": "3"}) == 3
    for bad in ("0", "-2", "two"):
        with pytest.raises(ValueError, match="ORGSEARCH_SPEC_WORKERS must be a positive integer"):
            slot_count({"ORGSEARCH_SPEC_WORKERS": bad})
    with pytest.raises(ValueError, match="at least one worker slot"):
        HostSlots(0, "/nonexistent")


def test_a_slot_held_elsewhere_is_not_taken_and_comes_free(tmp_path):
    a, b = HostSlots(2, tmp_path), HostSlots(2, tmp_path)
    got = {a.try_acquire(), a.try_acquire()}
    assert got == {0, 1} and a.try_acquire() is None
    assert b.try_acquire() is None  # another open file: as another process would see it
    a.release(1)
    assert b.try_acquire() == 1 and a.try_acquire() is None
    with pytest.raises(TimeoutError, match="no speculation worker slot free"):
        a.acquire(timeout_s=0.05)


def test_another_process_holds_the_slot_until_it_dies(tmp_path):
    code = ("import sys, time; from services.worker_slots import HostSlots; "
            f"s = HostSlots(1, {str(tmp_path)!r}); assert s.try_acquire() == 0; print('held', flush=True); "
            "time.sleep(60)")
    p = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, text=True)
    try:
        assert p.stdout.readline().strip() == "held"
        mine = HostSlots(1, tmp_path)
        assert mine.try_acquire() is None
        os.kill(p.pid, signal.SIGKILL)  # no cleanup of its own: the kernel drops the lock
        p.wait(timeout=10)
        assert mine.acquire(timeout_s=5) == 0
    finally:
        p.kill()
        p.wait()


def test_run_keeps_at_most_n_running_in_order_and_reaps_all_on_an_error(tmp_path):
    slots = HostSlots(2, tmp_path)
    live, peak, log = set(), [0], []

    def start(x):
        live.add(x)
        peak[0] = max(peak[0], len(live))
        log.append(("start", x))
        return x

    def finish(x):
        live.discard(x)
        log.append(("finish", x))
        if x == "boom":
            raise RuntimeError("worker boom died")
        return x * 2

    assert slots.run(list("abcde"), start, finish) == ["aa", "bb", "cc", "dd", "ee"]
    assert peak[0] == 2 and slots.held() == 0
    # the third starts only after the oldest is read
    assert log[:4] == [("start", "a"), ("start", "b"), ("finish", "a"), ("start", "c")]
    log.clear()
    with pytest.raises(RuntimeError, match="boom"):
        slots.run(["x", "boom", "y", "z"], start, finish)
    assert slots.held() == 0 and not live  # every started one finished
    assert ("start", "z") not in log  # nothing new starts after a failure


def test_run_waits_while_another_holds_every_slot(tmp_path):
    other, slots = HostSlots(1, tmp_path), HostSlots(1, tmp_path, poll_s=0.005)
    assert other.try_acquire() == 0
    started, result = [], []
    t = threading.Thread(target=lambda: result.append(slots.run([1, 2], lambda x: started.append(x) or x,
                                                                lambda x: x + 10)))
    t.start()
    time.sleep(0.3)
    assert started == [] and t.is_alive()
    other.release(0)
    t.join(timeout=10)
    assert result == [[11, 12]] and started == [1, 2] and slots.waits >= 1


def test_the_fork_runner_runs_its_alternates_under_the_host_slots(tmp_path, monkeypatch):
    from test_snapshot_shared import _jobs, _same, _sc

    from org_agent.speculation import run_alternate
    from services.worker import fork_runner

    monkeypatch.setenv("ORGSEARCH_SPEC_WORKERS", "1")
    sc = _sc(2)
    table, snap, jobs = _jobs(sc, "map")
    runner = fork_runner(sc, table, tag="t-slots", root=tmp_path)
    try:
        assert runner.pool.slots.n == 1 and runner.pool.slots.dir == tmp_path / "orgsearch-slots"
        got = runner(jobs)
        # one slot: the three jobs ran one after another, in one reused worker
        assert runner.pool.slots.peak == 1 and len(jobs) == 3 and runner.pool.spawned == 1
    finally:
        runner.close()
    _same(got, [run_alternate(j, sc, table) for j in jobs])
    assert host_slots(tmp_path / "missing" / "x").dir == tmp_path / "missing" / "x" / "orgsearch-slots"  # made
    (tmp_path / "file").write_text("")
    assert host_slots(tmp_path / "file", tmp_path / "b").dir == tmp_path / "b" / "orgsearch-slots"  # the fallback
