"""One speculation on a big grid with forked workers, as an agent process runs it:
``python -c "from services.bench.speculation import speculation_bench; speculation_bench()"``.

paper-fig15's ORG and sonar with ``vessels`` vessels on a ``side`` x ``side`` km area of 1 km
columns and the text's 13 depth levels (256 x 256 x 13 = 851,968 cells by default); every
ORG steers for 5 iterations, then, per repeat, every vessel speculates (the unchanged ORG
and its 2 alternates, each in a worker forked from one fork server) on the one snapshot
of that iteration, as the vessels of one agent process do; between repeats the
snapshot counts as the next iteration's (its shared file is written again). Prints and
returns the wall of each speculation, the bytes piped per alternate and those of the
whole job (what the full-bytes path pipes), and the workers' peak RSS (VmHWM, sampled
every 0.2 s: :class:`services.bench.system.PeakRss`). Asserts nothing.

``mode``: ``shared`` (the default runner: snapshot, internal map and table in shared
files), ``snapshot`` (only the snapshot and the internal map shared, each worker builds
the table), ``bytes`` (the whole job in the pipe, each worker builds the table: the
runner before the shared files). A tree whose ``fork_runner`` takes no table runs
``bytes`` whatever is asked."""

from __future__ import annotations

import inspect
import json
import os
import resource
import time

from services.bench.micro import DEPTHS_13

__all__ = ["speculation_bench", "big_scenario"]


def big_scenario(side: int = 256, vessels: int = 3):
    from services.bench.system import scaled_scenario

    sc = scaled_scenario("paper-fig15", vessels, side)
    sc.grid.depths_m = list(DEPTHS_13)
    return type(sc).model_validate(sc.model_dump())


def speculation_bench(repeats: int = 2, side: int = 256, vessels: int = 3, mode: str = "shared", out=print) -> dict:
    from org_agent.factory import make_org
    from org_agent.speculation import Experiment, SpecJob, make_experiments
    from services import worker
    from services.bench.system import PeakRss
    from world.sonar import build_sonar
    from world.world import World

    if mode not in ("shared", "snapshot", "bytes"):
        raise ValueError(f"mode must be shared, snapshot or bytes, not {mode!r}")
    sc = big_scenario(side, vessels)
    table = build_sonar(sc)
    w = World(sc, table, sharing="map")
    orgs = {v: make_org(sc, w, v) for v in w.vessel_ids}
    for _ in range(5):
        states = w.step({v: o.decide(w.sense(v)).move for v, o in orgs.items()})
        for v, o in orgs.items():
            o.observe(states[v])
    snap = w.snapshot()
    if "table" not in inspect.signature(worker.fork_runner).parameters:  # a tree before the shared files
        mode, runner = "bytes", worker.fork_runner(sc)
    else:
        runner = {"shared": lambda: worker.fork_runner(sc, table), "snapshot": lambda: worker.fork_runner(sc),
                  "bytes": lambda: worker.fork_runner(sc, shared=False)}[mode]()
    sd = sc.model_dump(mode="json")
    walls, me = [], os.getpid()
    with PeakRss(lambda: [me]) as rss:
        for _ in range(repeats):
            for v in w.vessel_ids:
                org = orgs[v]
                exps = [Experiment("none")] + make_experiments(org, w.iteration)
                state = org.to_state()
                jobs = [SpecJob(state, snap, e, sc.speculation_steps, v, "map") for e in exps]
                t0 = time.perf_counter()
                runner(jobs)
                walls.append(time.perf_counter() - t0)
            if hasattr(runner, "shared"):
                runner.shared.drop_snapshot()  # the next repeat as the next iteration's snapshot
    full = len(worker.job_to_bytes(jobs[0], sd))
    stats = runner.stats() if hasattr(runner, "stats") else None
    piped = stats["piped_bytes"] / stats["alternates"] if stats else full
    res = {"mode": mode, "tree": os.path.dirname(os.path.dirname(worker.__file__)), "grid": list(w.grid.shape),
           "cells": w.grid.n, "walls_s": [round(x, 3) for x in walls], "median_wall_s": sorted(walls)[len(walls) // 2],
           "piped_per_alternate": piped, "full_job_bytes": full, "workers_seen": len(rss.workers),
           "workers_peak_mb": max(rss.workers, default=0) / 1024,
           "own_peak_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024, "stats": stats}
    if hasattr(runner, "close"):
        runner.close()
    out(json.dumps(res))
    return res
