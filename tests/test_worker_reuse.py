"""Forked speculation workers serve several jobs (services.worker: ``ORGSEARCH_SPEC_JOBS``
per worker, 1 = a new process per alternate). Answers known independently: the
alternates' results of the in-process library call (``run_alternate`` on the snapshot
object), whatever order and whichever worker runs them; the number of processes a
worker's job budget implies (ceil(jobs / budget) for one slot); a worker killed while
idle, or ended by a job it cannot read, leaves the next speculation to a new one. Real
worker processes from the fork server."""

import os
import signal
import time

import pytest

from test_snapshot_shared import _jobs, _same, _sc


def test_the_jobs_per_worker_default_and_the_environment():
    from services.worker import JOBS_PER_WORKER, jobs_per_worker

    assert jobs_per_worker({}) == JOBS_PER_WORKER > 1
    assert jobs_per_worker({"ORGSEARCH_SPEC_JOBS": "1"}) == 1
    assert jobs_per_worker({"ORGSEARCH_SPEC_JOBS": "7"}) == 7
    for bad in ("0", "-1", "many", "2.5"):
        with pytest.raises(ValueError, match="ORGSEARCH_SPEC_JOBS must be a positive integer"):
            jobs_per_worker({"ORGSEARCH_SPEC_JOBS": bad})


@pytest.fixture
def one_slot(monkeypatch, tmp_path):
    monkeypatch.setenv("ORGSEARCH_SPEC_WORKERS", "1")
    return tmp_path


def _runner(root, tag, sc, table, jobs=None, monkeypatch=None):
    from services.worker import fork_runner

    if jobs is not None:
        monkeypatch.setenv("ORGSEARCH_SPEC_JOBS", str(jobs))
    return fork_runner(sc, table, tag=tag, root=root)


def test_a_reused_worker_gives_each_alternate_the_library_calls_result_in_any_order(one_slot):
    from org_agent.speculation import run_alternate

    sc = _sc(2)
    table, snap, jobs = _jobs(sc, "map")
    _, snap2, jobs2 = _jobs(sc, "map", iterations=7, vid="v1")  # another vessel, another snapshot
    ref = [run_alternate(j, sc, table) for j in jobs]
    ref2 = [run_alternate(j, sc, table) for j in jobs2]
    runner = _runner(one_slot, "t-reuse", sc, table)
    try:
        first = runner(jobs)
        other = runner(jobs2[::-1])
        again = runner(jobs[::-1])  # the same jobs after the worker ran others, last first
        assert runner.pool.spawned == 1 and runner.stats()["workers_started"] == 1
        pid = runner.pool.idle[0].proc.pid
    finally:
        runner.close()
    _same(first, ref)
    _same(other, ref2[::-1])
    _same(again, ref[::-1])
    assert pid != os.getpid()


@pytest.mark.parametrize("budget, started", [(1, 6), (2, 3), (4, 2), (256, 1)])
def test_a_worker_serves_its_budget_of_jobs_then_a_new_one_takes_over(one_slot, monkeypatch, budget, started):
    from org_agent.speculation import run_alternate

    sc = _sc(2)
    table, snap, jobs = _jobs(sc, "map")
    ref = [run_alternate(j, sc, table) for j in jobs]
    runner = _runner(one_slot, f"t-budget{budget}", sc, table, budget, monkeypatch)
    try:
        got = runner(jobs) + runner(jobs)
        assert runner.pool.spawned == started  # ceil(6 / budget) on one slot
        assert all(w.left >= 1 for w in runner.pool.idle) and len(runner.pool.idle) <= 1
    finally:
        runner.close()
    _same(got, ref + ref)


def test_an_idle_worker_killed_or_a_job_that_kills_its_worker_leaves_the_next_to_a_new_one(one_slot):
    from org_agent.speculation import run_alternate

    sc = _sc(2)
    table, snap, jobs = _jobs(sc, "map")
    ref = [run_alternate(j, sc, table) for j in jobs]
    runner = _runner(one_slot, "t-killed", sc, table)
    try:
        _same(runner(jobs), ref)
        (w,) = runner.pool.idle
        os.kill(w.proc.pid, signal.SIGKILL)
        w.proc.join(10)
        _same(runner(jobs), ref)  # not an error: the dead idle worker is replaced
        assert runner.pool.spawned == 2
        # a job the worker cannot read ends it; the error names the worker, nothing waits
        (w2,) = runner.pool.idle
        with pytest.raises(RuntimeError, match=f"speculation worker {w2.proc.pid} died"):
            runner.pool.run([b"\x93not a job"])
        assert runner.pool.idle == [] and not w2.proc.is_alive()
        assert runner.pool.slots.held() == 0  # its slot is free again
        _same(runner(jobs), ref)
        assert runner.pool.spawned == 3
    finally:
        runner.close()


def test_closing_the_runner_ends_its_idle_workers(one_slot):
    sc = _sc(2)
    table, snap, jobs = _jobs(sc, "map")
    runner = _runner(one_slot, "t-close", sc, table)
    runner(jobs)
    procs = [w.proc for w in runner.pool.idle]
    assert len(procs) == 1 and procs[0].is_alive()
    runner.close()
    end = time.monotonic() + 10
    while procs[0].is_alive() and time.monotonic() < end:
        time.sleep(0.05)
    assert not procs[0].is_alive() and procs[0].exitcode == 0 and runner.pool.idle == []
