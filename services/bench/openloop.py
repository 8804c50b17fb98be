"""``orgsearch bench --open-loop --scenario NAME|FILE`` (or ``--from RUN_DIR``): the best
open-loop plan a search finds.

A yardstick beside the sweep-width bound, from the other side: the bound says what no
planner can beat, this says what a planner who knew the whole world model in advance,
and could try thousands of plans on it, achieves. Neither is the ORG: it is a
centralised optimiser over the fleet's headings, used only to judge how much a target
on t90 leaves to gain (docs/notes-search.md section 33).

A plan gives each vessel one heading per block of ``block`` iterations; the move asks for
one step along it, and the environment filter (inertia, stay inside) turns the vessel as
it turns every planner's: it takes only a request's direction, v = (1 - w) s u + w v_prev.
Every vessel sails at the sonar depth where the sweep width is widest
(:func:`world.sweep.widest_sweep`). A plan is played on the world library from the
scenario's start (its run seed) and scored by

    score = t90 + (P(t90 - 1) / P(0) - 0.1) / 0.9,   P(t) the mean P_ND after iteration t,

t90 the first iteration with mean P_ND at most 0.1 of the initial (the horizon + 1 if
none): lower is better, and within one t90 the score says how near the plan came to
reaching 0.1 one iteration sooner, which is what lets a local search find a sooner t90.

The search, deterministic by ``seed``:
1. straight rays: coordinate descent over each vessel's single heading (every
   ``ray_step_deg`` degrees, two sweeps over the fleet), from each heading toward the
   centre of the area;
2. a hill climb from the best rays: each trial turns one vessel's heading in one block
   (and, half the time, in every later block) by a normal deviate of ``sigma_deg``; a
   trial at most as bad as the current plan replaces it.

``start`` (``--from RUN_DIR``): the climb also starts from a recorded run, e.g. the
ORG's own: one block per iteration, each vessel's recorded request (heading and length)
and sonar depth, which the world replays to the same path and t90; then the same plan
with every depth at the widest. The climb turns the headings of the better of the two.
So the result says how much hindsight on the whole world model could still improve that
run's path by local changes.

The result is a plan, not a bound: another search might find a better one. It is a
yardstick for short searches (t90 in tens of iterations: a fleet leaving a harbour, three
vessels on paper-fig15), where a few headings decide t90. Over a long search the climb
does not find what a systematic sweep does: on random-6 (two vessels, the lawnmower's t90
162) 2,289 plans in 95 s found none that reaches t90 in 200 iterations.
"""

from __future__ import annotations

import json
import math
import sys
import time
from pathlib import Path

import numpy as np

from services.runs.jsonl import read_jsonl

__all__ = ["OpenLoopPlan", "plan_from_run", "open_loop_search", "play", "open_loop_cli"]


class OpenLoopPlan:
    """The fleet's headings (radians), one row per vessel (id order), one column per block;
    optionally the length of each request (m; default one step: the filter takes only its
    direction, but a zero request keeps the vessel's heading) and its sonar depth (m;
    default the search's depth), both shaped as the headings."""

    def __init__(self, headings, block: int, reach=None, depths=None):
        self.headings = np.asarray(headings, dtype=float)
        self.block = int(block)
        if self.headings.ndim != 2 or self.block < 1:
            raise ValueError(f"a plan needs (vessels, blocks) headings and a block of at least 1 iteration, got "
                             f"shape {self.headings.shape} and block {block}")
        self.reach = None if reach is None else np.asarray(reach, dtype=float)
        self.depths = None if depths is None else np.asarray(depths, dtype=float)
        for name, a in (("reach", self.reach), ("depths", self.depths)):
            if a is not None and a.shape != self.headings.shape:
                raise ValueError(f"the plan's {name} has shape {a.shape}, its headings {self.headings.shape}")

    def column(self, iteration: int) -> int:
        """The block of iteration ``iteration`` (1-based); the last block holds on."""
        return min((iteration - 1) // self.block, self.headings.shape[1] - 1)

    def heading(self, i: int, iteration: int) -> float:
        """Vessel ``i``'s heading in iteration ``iteration`` (1-based)."""
        return float(self.headings[i, self.column(iteration)])

    def with_headings(self, headings) -> "OpenLoopPlan":
        return OpenLoopPlan(headings, self.block, self.reach, self.depths)

    def to_dict(self) -> dict:
        d = {"block": self.block, "headings_deg": np.degrees(self.headings).round(3).tolist()}
        if self.reach is not None:
            d["reach_m"] = self.reach.round(3).tolist()
        if self.depths is not None:
            d["sonar_depths_m"] = self.depths.tolist()
        return d


def plan_from_run(run_dir):
    """(scenario, plan) of a run folder: one block per iteration, each vessel's recorded
    request and sonar depth (trajectory.jsonl), vessels in id order."""
    from schemas.scenario import Scenario

    run = Path(run_dir)
    try:
        sc = Scenario.model_validate_json((run / "scenario.json").read_text())
        rows = read_jsonl(run / "trajectory.jsonl", missing_ok=False)
    except (OSError, ValueError) as e:
        raise ValueError(f"{run}: not a run folder with scenario.json and trajectory.jsonl ({e})") from None
    vids = sorted(v.id for v in sc.vessels)
    by = {(r["vessel"], int(r["iteration"])): r for r in rows if "requested" in r}
    n = max((it for _, it in by), default=0)
    if n == 0:
        raise ValueError(f"{run}: trajectory.jsonl records no requested move")
    H, R, D = (np.zeros((len(vids), n)) for _ in range(3))
    for i, v in enumerate(vids):
        for t in range(1, n + 1):
            r = by.get((v, t))
            if r is None:
                raise ValueError(f"{run}: no requested move of {v} at iteration {t} (a vessel that left or coasted "
                                 "cannot be replayed)")
            rx, ry = (float(x) for x in r["requested"][:2])
            H[i, t - 1], R[i, t - 1], D[i, t - 1] = math.atan2(ry, rx), math.hypot(rx, ry), float(r["sonar_depth_m"])
    return sc, OpenLoopPlan(H, 1, R, D)


def play(world, plan: OpenLoopPlan, depth: float, horizon: int, until_t90: bool = True):
    """Play ``plan`` on ``world`` from its reset: (t90 or None, mean P_ND after each
    iteration from 0, the vessels' positions after each iteration)."""
    from world.physics import Move

    world.reset()
    vids = sorted(world.active)
    if plan.headings.shape[0] != len(vids):
        raise ValueError(f"the plan has {plan.headings.shape[0]} vessels, the world {len(vids)}")
    step = world.step_m
    p0 = world.mean_p()
    series = [p0]
    paths = [[tuple(world.vessels[v].position[:2]) for v in vids]]
    t90 = None
    for t in range(1, horizon + 1):
        moves = {}
        b = plan.column(t)
        for i, v in enumerate(vids):
            h = float(plan.headings[i, b])
            reach = step if plan.reach is None else float(plan.reach[i, b])
            d = depth if plan.depths is None else float(plan.depths[i, b])
            moves[v] = Move(velocity=(reach * math.cos(h), reach * math.sin(h)), sonar_depth_m=d)
        world.step(moves)
        series.append(world.mean_p())
        paths.append([tuple(world.vessels[v].position[:2]) for v in vids])
        if t90 is None and series[-1] <= 0.1 * p0:
            t90 = t
            if until_t90:
                break
    return t90, series, paths


def _score(t90, series, horizon: int) -> float:
    """The module docstring's score of a play: ``series`` runs from iteration 0 to t90, or
    to the horizon if t90 is None."""
    p0 = series[0]
    t = horizon + 1 if t90 is None else t90
    before = series[t - 1]
    return t + (before / p0 - 0.1) / 0.9 if p0 > 0 else float(t)


def open_loop_search(scenario, evals: int = 3000, seed: int = 0, block: int = 4, ray_step_deg: float = 5.0,
                     sigma_deg: float = 17.0, horizon: int | None = None, start: OpenLoopPlan | None = None,
                     progress: bool = False) -> dict:
    """Search open-loop plans for ``scenario`` (module docstring); returns the result
    with the best plan, its t90 and mean P_ND curve, the best straight rays' and, with
    ``start`` (a recorded run's plan, :func:`plan_from_run`), the start's own."""
    from services.runs.progress import iteration_bar
    from world.sonar import build_sonar
    from world.sweep import widest_sweep
    from world.world import World

    if evals < 0:
        raise ValueError(f"evals must be at least 0, got {evals}")
    if block < 1:
        raise ValueError(f"block must be at least 1 iteration, got {block}")
    if not 0 < ray_step_deg <= 90:
        raise ValueError(f"ray_step_deg must be in (0, 90], got {ray_step_deg}")
    sc = scenario.model_copy(deep=True)
    horizon = int(horizon if horizon is not None else sc.run.iterations)
    if horizon < 1:
        raise ValueError(f"the horizon must be at least 1 iteration, got {horizon}")
    t0 = time.perf_counter()
    world = World(sc, build_sonar(sc), sharing="map")
    depth = float(widest_sweep(world).sonar_depth_m)
    world.reset()
    vids = sorted(world.active)
    k, nb = len(vids), max(1, math.ceil(horizon / block))
    if start is not None and start.headings.shape[0] != k:
        raise ValueError(f"the start plan has {start.headings.shape[0]} vessels, the scenario {k}")
    cx, cy = world.grid.size[0] / 2.0, world.grid.size[1] / 2.0
    toward = [math.atan2(cy - world.vessels[v].position[1], cx - world.vessels[v].position[0]) for v in vids]
    n_evals = 0

    def evaluate(plan: OpenLoopPlan):
        nonlocal n_evals
        n_evals += 1
        t90, series, _ = play(world, plan, depth, horizon)
        return _score(t90, series, horizon), t90

    def ray_plan(headings) -> OpenLoopPlan:
        return OpenLoopPlan(np.repeat(np.asarray(headings, dtype=float)[:, None], nb, axis=1), block)

    # 1. straight rays, coordinate descent
    rays = np.array(toward, dtype=float)
    best, best_t = evaluate(ray_plan(rays))
    candidates = np.radians(np.arange(0.0, 360.0, ray_step_deg))
    bar = iteration_bar(2 * k * len(candidates) + evals + (2 if start is not None else 0),
                        f"open loop {sc.name} x{k}", progress)
    for _sweep in range(2):
        for i in range(k):
            for a in candidates:
                trial = rays.copy()
                trial[i] = a
                s, t = evaluate(ray_plan(trial))
                bar.update()
                if s < best:
                    rays, best, best_t = trial, s, t
    ray_score, ray_t90 = best, best_t
    plan = ray_plan(rays)
    # the recorded run, and the same at the widest depth
    started = None
    if start is not None:
        widest = OpenLoopPlan(start.headings, start.block, start.reach, np.full_like(start.headings, depth))
        s_rec, t_rec = evaluate(start)
        s_wide, t_wide = evaluate(widest)
        bar.update(2)
        started = {"t90": t_rec, "score": round(s_rec, 6), "t90_widest_depth": t_wide,
                   "score_widest_depth": round(s_wide, 6), "climbed_from": "rays"}
        for label, p, s, t in (("recorded", start, s_rec, t_rec), ("widest depth", widest, s_wide, t_wide)):
            if s < best:
                plan, best, best_t, started["climbed_from"] = p, s, t, label
    # 2. hill climb, turning headings before the current t90 (later ones change nothing)
    rng = np.random.default_rng(seed)
    sigma = math.radians(sigma_deg)
    cols = plan.headings.shape[1]
    for _ in range(evals):
        G = plan.headings.copy()
        live = cols if best_t is None else min(cols, math.ceil(best_t / plan.block))
        i, b = int(rng.integers(k)), int(rng.integers(live))
        turn = rng.normal(0.0, sigma)
        if rng.random() < 0.5:
            G[i, b:] += turn
        else:
            G[i, b] += turn
        trial = plan.with_headings(G)
        s, t = evaluate(trial)
        bar.update()
        if s <= best:
            if t != best_t:
                bar.set_postfix(t90=t)
            plan, best, best_t = trial, s, t
    bar.close()
    t90, series, paths = play(world, plan, depth, horizon, until_t90=False)
    out = {
        "scenario": sc.name, "agents": k, "vessels": vids, "area_m": [float(x) for x in world.grid.size[:2]],
        "horizon": horizon, "sonar_depth_m": depth,
        "seed": int(seed), "evals": n_evals, "wall_s": round(time.perf_counter() - t0, 3),
        "rays": {"t90": ray_t90, "score": round(ray_score, 6), "headings_deg": np.degrees(rays).round(3).tolist()},
        "best": {"t90": t90, "score": round(best, 6), **plan.to_dict()},
        "mean_p": series, "paths": paths,
    }
    if started is not None:
        out["start"] = started
    return out


def format_result(r: dict) -> str:
    p0 = r["mean_p"][0]
    t90 = r["best"]["t90"]

    def t(x):  # a t90, or ">horizon" for a plan that never reached it
        return x or f">{r['horizon']}"

    lines = [f"open loop {r['scenario']} x{r['agents']}: {r['evals']} plans played in {r['wall_s']:.1f} s "
             f"(sonar depth {r['sonar_depth_m']:g} m, the widest sweep)",
             f"  best straight rays: t90 {t(r['rays']['t90'])}, "
             f"headings {', '.join(f'{h:.0f}' for h in r['rays']['headings_deg'])} deg",
             f"  best plan found:    t90 {t(t90)}"]
    if "start" in r:
        st = r["start"]
        lines.insert(2, f"  the recorded run replayed: t90 {t(st['t90'])}; at the widest depth "
                        f"{t(st['t90_widest_depth'])} (the climb started from: {st['climbed_from']})")
    if t90 is not None and t90 > 1:
        lines.append(f"  its mean P_ND one iteration sooner: {r['mean_p'][t90 - 1] / p0:.3f} of the initial "
                     f"(t90 needs 0.100)")
    marks = [t for t in (10, 20, 25, 30, 40, 50, 100, 150, 200) if t < len(r["mean_p"])]
    lines.append("  mean P_ND / initial at " + ", ".join(f"{t}: {r['mean_p'][t] / p0:.3f}" for t in marks))
    return "\n".join(lines)


def _plot(r: dict, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (a, b) = plt.subplots(1, 2, figsize=(10, 4.5))
    p = np.asarray(r["paths"], dtype=float) / 1000.0
    t90 = r["best"]["t90"] or len(p) - 1
    for i, v in enumerate(r["vessels"]):
        a.plot(p[: t90 + 1, i, 0], p[: t90 + 1, i, 1], lw=1.2, label=v)
    a.set_xlim(0, r["area_m"][0] / 1000.0)
    a.set_ylim(0, r["area_m"][1] / 1000.0)
    a.set_aspect("equal")
    a.set_xlabel("x (km)")
    a.set_ylabel("y (km)")
    a.set_title(f"best open-loop plan to t90 {r['best']['t90']}")
    a.legend(fontsize=7)
    m = np.asarray(r["mean_p"]) / r["mean_p"][0]
    b.plot(np.arange(len(m)), m)
    b.axhline(0.1, color="grey", lw=0.8, ls="--")
    b.set_xlabel("iteration")
    b.set_ylabel("mean P_ND / initial")
    b.set_title(f"{r['scenario']} x{r['agents']}")
    fig.tight_layout()
    fig.savefig(path, dpi=80)
    plt.close(fig)


def open_loop_cli(args) -> int:
    """``orgsearch bench --open-loop (--scenario NAME|FILE [--agents K] | --from RUN_DIR)
    [--evals N] [--seed N] [--iterations T] [--out DIR] [--json]``."""
    from world.fleet import with_vessels
    from world.scenarios import load_scenario

    start = None
    try:
        if getattr(args, "from_run", None):
            if args.scenario or args.agents:
                raise ValueError("--from takes the run folder's own scenario and fleet: leave out --scenario "
                                 "and --agents")
            sc, start = plan_from_run(args.from_run)
        elif getattr(args, "scenario", None):
            sc = load_scenario(args.scenario)
            if args.agents:
                sc = with_vessels(sc, args.agents)
        else:
            raise ValueError("--open-loop needs --scenario NAME|FILE or --from RUN_DIR")
        r = open_loop_search(sc, evals=args.evals if args.evals is not None else 3000,
                             seed=args.seed if args.seed is not None else 0, horizon=args.iterations,
                             start=start, progress=not args.json)
    except ValueError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    out = Path(args.out) if args.out else Path(f"openloop-{sc.name}-x{r['agents']}")
    out.mkdir(parents=True, exist_ok=True)
    (out / "openloop.json").write_text(json.dumps(r, indent=1) + "\n")
    _plot(r, out / "openloop.png")
    if args.json:
        print(json.dumps({k: v for k, v in r.items() if k != "paths"}, indent=1))
    else:
        print(format_result(r))
        print(f"open-loop folder: {out}  (openloop.json, openloop.png)")
    return 0
