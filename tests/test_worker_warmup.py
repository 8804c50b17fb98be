"""The speculation fork server is warmed before it forks (services/worker_warmup.py): its
workers inherit the warm-up instead of running it themselves. That their results stay
those of an alternate run in-process is tests/test_snapshot_shared.py's check."""

import os

from services.worker import _ForkPool
from services.worker_warmup import report_warmed_in


def test_workers_fork_from_a_server_that_ran_the_warm_up():
    _check_warmed(_ForkPool(slots=None))


def test_a_fork_server_started_for_another_pool_is_replaced_by_a_warmed_one():
    import multiprocessing as mp
    from multiprocessing import forkserver

    forkserver._forkserver._stop()  # whatever server an earlier test of this process left
    # as world.sonar.pe does while it builds a table: the process's fork server, other preload
    ctx = mp.get_context("forkserver")
    ctx.set_forkserver_preload(["json"])
    p = ctx.Process(target=os.getpid)
    p.start()
    p.join(30)
    assert p.exitcode == 0
    _check_warmed(_ForkPool(slots=None))


def _check_warmed(pool):
    pids = []
    for _ in range(2):
        parent, child = pool.ctx.Pipe()
        p = pool.ctx.Process(target=report_warmed_in, args=(child,), daemon=True)
        p.start()
        child.close()
        assert parent.poll(60), "the worker did not answer"
        warmed, worker = parent.recv()
        p.join(10)
        pids.append((warmed, worker))
    (w1, p1), (w2, p2) = pids
    assert w1 is not None and w1 == w2  # both warmed once, by the same process
    assert w1 not in (p1, p2, os.getpid())  # the fork server: neither the workers nor this process
    assert p1 != p2
