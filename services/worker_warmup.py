"""Warms the speculation fork server before it forks (services.worker._ForkPool preloads
this module, so only the fork server imports it): one small alternate, an ORG on a 4 x 4
km area for three steps with the analytic sonar, run and thrown away.

Every worker is a fresh fork of the server. A server that has only imported the
libraries hands each worker cold code (Python 3.11 specialises a function's bytecode
as it runs, per process) and library state that is set up on first use; each worker
then warms them again, for one alternate only. Warmed once here, every worker inherits
them. Measured (docs/notes-host.md, stop 22): a 64-vessel speculation's alternate in a
forked worker 68 -> 54 ms of CPU; in-process 36 ms.

Nothing of the warm-up reaches a worker's result: the alternate's world, ORG and table
are its own objects, dropped before the server forks, and the code keeps no cache
across objects (the memory rows' plans live in their rows). No zenoh is imported: the
fork server stays single-threaded."""

from __future__ import annotations

import logging
import os

from org_agent.factory import make_org
from org_agent.speculation import Experiment, SpecJob, run_alternate
from schemas.scenario import Scenario
from world.sonar import build_sonar
from world.world import World

__all__ = ["warm_up", "warmed_in", "report_warmed_in"]

log = logging.getLogger(__name__)

#: the pid of the process that ran the warm-up: in a worker, its fork server's
_WARMED_IN: int | None = None


def warm_up(steps: int = 3) -> float:
    """Run one small alternate and return its score."""
    sc = Scenario.model_validate({
        "name": "fork-server-warm-up",
        "grid": {"size_m": [4000.0, 4000.0, 195.0]},
        "sensing": {"t_physical_m": 2000.0, "t_virtual_m": 4000.0},
        "vessels": [{"id": "v0", "start_m": [1000.0, 1000.0, 0.0], "heading_deg": 45.0},
                    {"id": "v1", "start_m": [3000.0, 3000.0, 0.0], "heading_deg": 225.0}],
    })
    table = build_sonar(sc)
    world = World(sc, table)
    org = make_org(sc, world, "v0")
    job = SpecJob(org.to_state(), world.snapshot(), Experiment("none"), steps, "v0", "map")
    return run_alternate(job, sc, table, own=True).score


def warmed_in() -> int | None:
    """The pid of the process whose import ran the warm-up (None if it failed)."""
    return _WARMED_IN


def report_warmed_in(conn) -> None:
    """A worker's target: sends (warmed_in(), its own pid) down ``conn``: a worker of a
    warmed server reports the server's pid, not its own."""
    conn.send((warmed_in(), os.getpid()))
    conn.close()


try:
    warm_up()
    _WARMED_IN = os.getpid()
except Exception:  # a warm-up that fails leaves the server as it was: cold, still working
    log.warning("the speculation fork server's warm-up failed", exc_info=True)
