"""Micro-benchmarks: one ORG decision for 1,024, 16,384 and 65,536 stimuli with 10 rules,
and one world step, and (``window_bench``) a world step and a sense at 16 x 16 and 256 x 256
columns for the same fleet (``orgsearch bench --micro``). Prints medians; asserts nothing.

Beside each decision it measures the *floor* on the same arrays: the array passes the
equations need and nothing else, i.e. Eq. 2 memberships of every stimulus to every rule
that can fire on it (the Gaussian exponent as a quadratic form, two matrix products,
then exp and the partial-information factor) and the reaction's weighted combination
(Eq. 3: two matrix products and a division), with the stimulus matrix over the rules'
condition columns and every per-rule array built beforehand. The floor is the faster of
that expression over all stimuli at once and the same passes in place over blocks of
2,048 rows (which keeps the temporaries in cache and each matrix product on one thread);
``decision / floor`` is printed beside each figure. Not in the floor: building the
stimulus matrix, Eq. 2's range test, the indicator, ranking, long-term goals,
self-reflection and learning.
Decision and floor are timed alternately, so load on the machine hits both alike.
"""

from __future__ import annotations

import statistics
import time

import numpy as np

from org_agent.factory import make_org
from org_agent.properties import GAUSSIAN, PropertySpace
from org_agent.sensing import stimulus_batch
from org_agent.speculation import _random_rule
from schemas.scenario import Scenario
from world.physics import Move
from world.world import World

__all__ = ["micro_bench", "floor_fn", "window_bench", "window_scenario"]


def _scenario(n_side: int) -> Scenario:
    size = 1000.0 * n_side
    return Scenario.model_validate({
        "name": f"bench-{n_side}",
        "grid": {"size_m": [size, size, 195.0]},
        "sensing": {"t_physical_m": 6000.0, "t_virtual_m": size * 1.5},
        "vessels": [{"id": "v0", "start_m": [size / 2, size / 2, 0.0], "heading_deg": 30.0}],
    })


#: the window bench's fleet: offsets (m) from the area's centre and headings (deg)
WINDOW_FLEET = (((-4000.0, -2000.0), 90.0), ((0.0, 0.0), 30.0), ((4000.0, 2000.0), 200.0))
#: the text's 13 target depth levels, every 15 m
DEPTHS_13 = [15.0 * k for k in range(13)]


def window_scenario(n_side: int) -> Scenario:
    """An ``n_side`` x ``n_side`` grid of 1 km columns, 13 depth levels, paper-fig15's
    T_physical 6 km and T_virtual 16 km, the same three vessels about the centre."""
    size = 1000.0 * n_side
    return Scenario.model_validate({
        "name": f"window-{n_side}",
        "grid": {"size_m": [size, size, 195.0], "depths_m": DEPTHS_13},
        "sensing": {"t_physical_m": 6000.0, "t_virtual_m": 16000.0},
        "vessels": [{"id": f"v{i}", "start_m": [size / 2 + dx, size / 2 + dy, 0.0], "heading_deg": h}
                    for i, ((dx, dy), h) in enumerate(WINDOW_FLEET)],
    })


def window_bench(repeat: int = 21, out=print, sides=(16, 256)) -> dict:
    """One world step (the moves, the three pings, the sensed mask; restoring the world
    before each step is not timed; the pings compute the cells within T_virtual that the
    next sense of the same states reads again) and one sense of every vessel from states
    not yet pinged (the whole cost of a sense), on the small and the
    large grid for the same fleet, timed alternately; the ratios are medians of the
    per-repeat ratios (issue 11's target: large/small step at most 2)."""
    worlds = [World(window_scenario(n)) for n in sides]
    snaps = [w.snapshot() for w in worlds]
    moves = {"v0": Move((300.0, 200.0), 10.0), "v1": Move((-200.0, 300.0), 0.0)}

    def step_fn(w, snap):
        def run():
            w.restore(snap)
            t = time.perf_counter()
            w.step(moves)
            return time.perf_counter() - t
        return run

    def sense_fn(w):
        def run():
            w._near.clear()  # states not yet pinged: the sense computes their cells' geometry
            t = time.perf_counter()
            for vid in w.vessel_ids:
                w.sense(vid)
            return time.perf_counter() - t
        return run

    results = {}
    for what, fns in (("world_step", [step_fn(w, s) for w, s in zip(worlds, snaps)]),
                      ("sense", [sense_fn(w) for w in worlds])):
        for f in fns:
            f()
        times = [[] for _ in fns]
        for _ in range(repeat):
            for t, f in zip(times, fns):
                t.append(f())
        med = [statistics.median(t) for t in times]
        ratio = statistics.median(b / a for a, b in zip(times[0], times[-1]))
        results[what] = {"ms": {f"{n}x{n}": m * 1e3 for n, m in zip(sides, med)}, "ratio": ratio}
        out(f"{what:10s} ({len(WINDOW_FLEET)} vessels, 13 levels): "
            + ", ".join(f"{n}x{n} {m * 1e3:7.3f} ms" for n, m in zip(sides, med))
            + f"; {sides[-1]}/{sides[0]} {ratio:5.2f} (median of ratios)")
    results["cells"] = {f"{n}x{n}": w.grid.n for n, w in zip(sides, worlds)}
    results["sensed_cells"] = {f"{n}x{n}": sum(w.sense(v).n for v in w.vessel_ids) for n, w in zip(sides, worlds)}
    results["pinged_cells"] = {f"{n}x{n}": sum(w.ping_pd(w.vessels[v])[0].size for v in w.vessel_ids)
                               for n, w in zip(sides, worlds)}
    out("cells " + ", ".join(f"{k} {v}" for k, v in results["cells"].items()) + "; sensed (all vessels) "
        + ", ".join(f"{k} {v}" for k, v in results["sensed_cells"].items()) + "; pinged "
        + ", ".join(f"{k} {v}" for k, v in results["pinged_cells"].items()))
    return results


def _median(fn, repeat: int) -> float:
    fn()
    times = []
    for _ in range(repeat):
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
    return statistics.median(times)


def _paired(fa, fb, repeat: int) -> tuple[float, float, float]:
    """Medians of fa and fb timed alternately, and the median of their ratios."""
    fa(), fb()
    ta, tb = [], []
    for _ in range(repeat):
        t = time.perf_counter()
        fa()
        ta.append(time.perf_counter() - t)
        t = time.perf_counter()
        fb()
        tb.append(time.perf_counter() - t)
    return statistics.median(ta), statistics.median(tb), statistics.median(a / b for a, b in zip(ta, tb))


def floor_fn(org, stim, block: int | None = None):
    """The floor of one decision on ``stim``: Eq. 2 memberships of every stimulus to the
    rules of its type that have an effect, and Eq. 3's weighted combination, nothing else
    (everything that depends only on the rules is computed here, outside the timing)."""
    space = org.space
    batch = stimulus_batch(stim, org.prob_scale)
    cv, ca, types, ev, ea, has = org.core.rows["rt"].arrays()
    u_active = batch.active[0]
    common = ca & u_active[None, :]
    sel = np.flatnonzero(has & (types == batch.type) & common.any(axis=1))
    cv, ca, ev, ea, common = cv[sel], ca[sel], ev[sel], ea[sel], common[sel]
    wcol = PropertySpace.col_mask(common)
    cols = np.flatnonzero(wcol.any(axis=0))
    U = np.ascontiguousarray(batch.values[:, cols])
    V, W = cv[:, cols], wcol[:, cols]
    lo, hi = space.lo[cols], space.hi[cols]
    r = np.maximum(np.maximum(np.abs(hi - V), np.abs(lo - V)), 1e-12)
    A = np.where(space.mf[cols] == GAUSSIAN, space.sigma[cols] / (r * r), 0.0) * W
    AV, c = A * V, (A * V * V).sum(axis=1)
    M, N = ca.sum(axis=1), common.sum(axis=1)
    p = np.exp(-(M - N) / np.maximum(M, 1.0))
    ecol = PropertySpace.col_mask(ea)
    ecols = np.flatnonzero(ecol.any(axis=0))
    E, D = ev[:, ecols] * ecol[:, ecols], ecol[:, ecols].astype(float)

    def passes(Ub):
        m = np.exp(np.minimum(-((Ub * Ub) @ A.T - 2.0 * Ub @ AV.T + c), 0.0)) * p
        num, den = m @ E, m @ D
        return m, np.divide(num, den, out=np.zeros_like(num), where=den > 0)

    if block is None:
        return lambda: passes(U)
    # the same passes in place over blocks of rows, the per-rule rows tiled to the block
    S, J, K = U.shape[0], len(sel), E.shape[1]
    B = min(S, block)
    tmp, second, ct, pt = np.empty((B, len(cols))), np.empty((B, J)), np.tile(c, (B, 1)), np.tile(p, (B, 1))
    m, num, den = np.empty((S, J)), np.empty((B, K)), np.empty((B, K))
    values, valid = np.zeros((S, K)), np.empty((S, K), dtype=bool)

    def blocked():
        for s in range(0, S, B):
            e = min(S, s + B)
            n, Ub, mb = e - s, U[s:e], m[s:e]
            np.multiply(Ub, Ub, out=tmp[:n])
            np.matmul(tmp[:n], A.T, out=mb)
            np.multiply(Ub, 2.0, out=tmp[:n])
            np.matmul(tmp[:n], AV.T, out=second[:n])
            np.subtract(second[:n], mb, out=mb)
            np.subtract(mb, ct[:n], out=mb)
            np.minimum(mb, 0.0, out=mb)
            np.exp(mb, out=mb)
            np.multiply(mb, pt[:n], out=mb)
            np.matmul(mb, E, out=num[:n])
            np.matmul(mb, D, out=den[:n])
            np.greater(den[:n], 0, out=valid[s:e])
            np.divide(num[:n], den[:n], out=values[s:e], where=valid[s:e])
        return m, values

    return blocked


def micro_bench(repeat: int = 21, out=print) -> dict:
    results = {}
    for n_side in (16, 64, 128):
        sc = _scenario(n_side)
        world = World(sc)
        org = make_org(sc, world, "v0")
        rng = np.random.default_rng(0)
        while len([m for m in org.core.rows["rt"].items if m.effect is not None]) < 10:
            org.core.learn(_random_rule(org.space, rng), 0)
        stim = world.sense("v0")
        n_rules = sum(m.effect is not None for m in org.core.rows["rt"].items)
        org.decide(stim)
        decide = lambda: org.decide(stim)  # noqa: E731
        dec, fl_whole, ratio_whole = _paired(decide, floor_fn(org, stim), repeat)
        dec_b, fl_block, ratio_block = _paired(decide, floor_fn(org, stim, 2048), repeat)
        if fl_block < fl_whole:
            dec, fl, ratio = dec_b, fl_block, ratio_block
        else:
            fl, ratio = fl_whole, ratio_whole

        def sense_cold():  # a state not yet pinged: the sense computes its cells' geometry
            world._near.clear()
            world.sense("v0")

        sense = _median(sense_cold, repeat)
        snap = world.snapshot()

        def step():
            world.restore(snap)
            world.step({"v0": Move((300.0, 200.0), 10.0)})

        stp = _median(step, repeat)
        results[stim.n] = {"decision_ms": dec * 1e3, "floor_ms": fl * 1e3, "floor_whole_ms": fl_whole * 1e3,
                           "floor_blocked_ms": fl_block * 1e3, "decision_over_floor": ratio,
                           "sense_ms": sense * 1e3, "world_step_ms": stp * 1e3, "rules": n_rules,
                           "cells": world.grid.n}
        out(f"stimuli {stim.n:6d} ({n_rules} rules): ORG decision {dec * 1e3:7.3f} ms median, "
            f"floor {fl * 1e3:6.3f} ms (decision/floor {ratio:4.1f}), "
            f"world sense {sense * 1e3:6.2f} ms, world step {stp * 1e3:6.2f} ms")
    results["window"] = window_bench(repeat, out)
    return results
