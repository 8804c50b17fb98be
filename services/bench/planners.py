"""``orgsearch bench --scenario NAME|FILE``: the ORG, the lawnmower, HEDAC and greedy on the
same world in one invocation, against the physical bound (SPEC section 11).

All run the same scenario with the same seed, iterations, sharing mode and sonar
table (built once; the ORG's own loop, :func:`services.runs.local.run_local`, builds the same
deterministic table). Each writes a full run folder under DIR/<planner>. The bench writes

    DIR/bench.json    {"scenario", "agents", "planners": {name: summary.json},
                       "bound": {"sweep_width_m", "t90", ...}, "ratios": {...}}
    DIR/bench.txt     the table as printed
    DIR/mean_pnd.png  mean P_ND vs iteration for every planner, with the bound's t90

Ratios are of t90 (lower is better for the ORG): org/lawnmower, org/hedac, org/greedy, org/bound;
null when either side never reached mean P_ND <= 0.1 of the initial within the run.
"""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path

__all__ = ["bench", "bench_cli", "table_rows", "format_table", "MARKS"]

MARKS = (25, 50, 100, 150)
PLANNER_ORDER = ("org", "lawnmower", "hedac", "greedy")


def _ratio(a, b):
    return None if a is None or b is None or b == 0 else round(a / b, 4)


def bench(scenario, out_dir, agents: int | None = None, seed: int | None = None, iterations: int | None = None,
          sharing: str = "map", log=None) -> dict:
    """Run every planner on ``scenario`` and write the bench folder; returns bench.json."""
    from planners import GreedyPlanner, HedacPlanner, LawnmowerPlanner
    from services.runs.baseline import run_planned
    from services.runs.local import run_local
    from world.fleet import with_vessels
    from world.sonar import build_sonar
    from world.sweep import bound_t90, sweep_width, widest_sweep
    from world.world import World

    log = log or (lambda msg: None)
    sc = with_vessels(scenario, agents) if agents else scenario.model_copy(deep=True)
    if seed is not None:
        sc.run.seed = int(seed)
    sc.run.iterations = int(iterations) if iterations is not None else max(sc.run.iterations, max(MARKS))
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    table = build_sonar(sc)
    world = World(sc, table, sharing=sharing)
    sw = sweep_width(world)  # at the vessels' sonar depth: the lawnmower's lane spacing
    # the bound at the widest depth: the ORG may change its sonar depth (speculation does)
    wide = widest_sweep(world)
    bound = bound_t90(world, wide.width_m)
    bound["pnd_width_m"] = wide.pnd_width(float(world.prior.mean()))
    bound["sonar_depth_m"] = wide.sonar_depth_m
    log(f"sweep width W = {sw.width_m:.0f} m at the vessels' sonar depth, {wide.width_m:.0f} m at "
        f"{wide.sonar_depth_m:.0f} m, the widest (T_physical {world.t_physical:.0f} m, step {world.step_m:.1f} m); "
        f"bound t90 = {bound['t90']} iterations")
    summaries = {}
    log("running org ...")
    summaries["org"] = run_local(sc.model_copy(deep=True), out / "org", sharing=sharing)
    log("running lawnmower ...")
    summaries["lawnmower"] = run_planned(sc.model_copy(deep=True), LawnmowerPlanner(sweep_width_m=sw.width_m),
                                         out / "lawnmower", sharing=sharing, table=table)
    log("running hedac ...")
    summaries["hedac"] = run_planned(sc.model_copy(deep=True), HedacPlanner(), out / "hedac", sharing=sharing,
                                     table=table)
    log("running greedy ...")
    summaries["greedy"] = run_planned(sc.model_copy(deep=True), GreedyPlanner(), out / "greedy", sharing=sharing,
                                      table=table)
    t90 = {k: v["t90"] for k, v in summaries.items()}
    result = {
        "scenario": sc.name,
        "agents": len(sc.vessels),
        "seed": sc.run.seed,
        "iterations": sc.run.iterations,
        "sharing": sharing,
        "planners": summaries,
        "bound": {"sweep_width_m": wide.width_m, "t90": bound["t90"],
                  **{k: v for k, v in bound.items() if k not in ("sweep_width_m", "t90")}},
        "ratios": {"org/lawnmower": _ratio(t90["org"], t90["lawnmower"]),
                   "org/hedac": _ratio(t90["org"], t90["hedac"]),
                   "org/greedy": _ratio(t90["org"], t90["greedy"]),
                   "org/bound": _ratio(t90["org"], bound["t90"])},
        "wall_s": time.perf_counter() - t0,
    }
    (out / "bench.json").write_text(json.dumps(result, indent=1))
    (out / "bench.txt").write_text(format_table(result) + "\n")
    _plot(result, out / "mean_pnd.png")
    return result


def _at(series, i):
    return series[i] if i < len(series) else None


def table_rows(result: dict) -> tuple[list[str], list[list[str]]]:
    head = ["planner", "t80", "t90"] + [f"P_ND@{m}" for m in MARKS] + ["path km/vessel", "mean turn deg", "wall s"]
    rows = []

    def it(v):
        return "-" if v is None else str(v)

    for name in PLANNER_ORDER:
        s = result["planners"].get(name)
        if s is None:
            continue
        series = s["mean_p_by_iteration"]
        paths = list(s["path_length_m"].values())
        turns = list(s["mean_abs_turn_deg"].values())
        rows.append([name, it(s["t80"]), it(s["t90"])]
                    + ["-" if _at(series, m) is None else f"{_at(series, m):.4f}" for m in MARKS]
                    + [f"{sum(paths) / len(paths) / 1000:.1f}", f"{sum(turns) / len(turns):.1f}", f"{s['wall_s']:.1f}"])
    b = result["bound"]
    rows.append(["bound", "-", it(b["t90"])] + ["-"] * len(MARKS) + ["-", "-", "-"])
    return head, rows


def format_table(result: dict) -> str:
    head, rows = table_rows(result)
    widths = [max(len(head[i]), *(len(r[i]) for r in rows)) for i in range(len(head))]
    line = lambda cells: "  ".join(c.rjust(w) if i else c.ljust(w) for i, (c, w) in enumerate(zip(cells, widths)))
    b = result["bound"]
    s0 = result["planners"]["org"]
    out = [f"bench {result['scenario']}: {result['agents']} vessel(s), {result['iterations']} iterations, seed "
           f"{result['seed']}, sharing {result['sharing']}; mean P_ND initial {s0['mean_p_initial']:.4f}",
           line(head), line(["-" * w for w in widths])]
    out += [line(r) for r in rows]
    r = result["ratios"]
    fmt = lambda v: "-" if v is None else f"{v:.2f}"
    out.append("")
    out.append(f"sweep width W = {b['sweep_width_m']:.0f} m; bound t90 = ceil(A90 / (K W s)) = {b['t90']} "
               f"(A90 {b['area_90_m2'] / 1e6:.0f} km^2 of {b['area_m2'] / 1e6:.0f}; with end caps {b['t90_end_caps']})")
    out.append(f"t90 ratios: org/lawnmower {fmt(r['org/lawnmower'])}, org/hedac {fmt(r['org/hedac'])}, "
               f"org/greedy {fmt(r['org/greedy'])}, "
               f"org/bound {fmt(r['org/bound'])}")
    return "\n".join(out)


def _plot(result: dict, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7.5, 4.5), constrained_layout=True)
    for name in PLANNER_ORDER:
        s = result["planners"].get(name)
        if s is None:
            continue
        label = f"{name} (t90 {s['t90'] if s['t90'] is not None else '-'})"
        ax.plot(s["mean_p_by_iteration"], label=label)
    p0 = result["planners"]["org"]["mean_p_initial"]
    ax.axhline(0.1 * p0, color="grey", lw=0.8, ls=":")
    ax.text(0, 0.1 * p0, " 10% of initial", fontsize=8, va="bottom")
    b = result["bound"]
    if b.get("t90") is not None:
        ax.axvline(b["t90"], color="k", lw=0.8, ls="--", label=f"bound t90 {b['t90']} (W {b['sweep_width_m'] / 1000:.1f} km)")
    ax.set_xlabel("iteration")
    ax.set_ylabel("mean P_ND")
    ax.set_ylim(0, p0 * 1.05)
    ax.legend()
    ax.set_title(f"{result['scenario']}, {result['agents']} vessel(s): mean P_ND vs iteration")
    fig.savefig(path, dpi=90)
    plt.close(fig)


def bench_cli(args) -> int:
    """``orgsearch bench --scenario NAME|FILE [--agents K] [--seed N] [--out DIR] [--json]``."""
    from world.scenarios import load_scenario

    if not getattr(args, "scenario", None):
        print("error: bench needs --scenario NAME|FILE (or --micro / --system)", file=sys.stderr)
        return 2
    sc = load_scenario(args.scenario)
    k = args.agents or len(sc.vessels)
    out = Path(args.out) if args.out else Path(f"bench-{sc.name}-x{k}")
    log = (lambda m: print(m, file=sys.stderr, flush=True)) if not args.json else None
    result = bench(sc, out, agents=args.agents, seed=args.seed, iterations=args.iterations, log=log)
    if args.json:
        print(json.dumps(result, indent=1))
    else:
        print(format_table(result))
        print(f"bench folder: {out}  (bench.json, mean_pnd.png, one run folder per planner)")
    return 0
