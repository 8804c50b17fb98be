"""``orgsearch run``, ``replay`` and ``scenarios``: a search into a run folder, its plots
again, the shipped scenarios."""

from __future__ import annotations

import json
import sys
from pathlib import Path

__all__ = ["add_subcommands", "scenario_for", "print_summary", "add_until_args", "apply_until"]


def add_until_args(p, env: bool = False) -> None:
    """``--until-p X`` and ``--until-iteration N``: stop the search early (run.until_p,
    run.until_iteration of the scenario; the horizon ``--iterations`` stays)."""
    import os

    def d(name):
        v = os.environ.get(name) if env else None
        return v if v not in (None, "") else None

    p.add_argument("--until-p", type=float, default=d("ORGSEARCH_UNTIL_P"), metavar="X",
                   help="stop once the mean P_ND is at most X (0..1); summary.json says ended: until_p")
    p.add_argument("--until-iteration", type=int, default=d("ORGSEARCH_UNTIL_ITERATION"), metavar="N",
                   help="stop after N iterations without changing the horizon (the ORG's ITER range): "
                        "ended: until_iteration")


def apply_until(sc, args) -> None:
    """Set run.until_p / run.until_iteration from the flags; ScenarioError if out of range."""
    from pydantic import ValidationError

    from world.scenarios import ScenarioError

    for flag, field in (("--until-p", "until_p"), ("--until-iteration", "until_iteration")):
        v = getattr(args, field, None)
        if v is None:
            continue
        try:
            setattr(sc.run, field, v)
        except ValidationError as e:
            raise ScenarioError(f"{flag} {v}: {e.errors(include_url=False)[0]['msg']}") from None


def add_subcommands(sub) -> None:
    from planners import PLANNERS

    p = sub.add_parser("run", help="run a search and write a run folder")
    p.add_argument("--scenario", required=True, help="a shipped scenario name or a scenario file (TOML/JSON)")
    p.add_argument("--out", required=True, help="the run folder to write")
    p.add_argument("--seed", type=int, default=None)
    p.add_argument("--iterations", type=int, default=None, help="the horizon (default: the scenario's)")
    add_until_args(p)
    p.add_argument("--agents", type=int, default=None, help="number of vessels (default: the scenario's)")
    p.add_argument("--sharing", choices=["none", "map", "map+rules"], default="map")
    p.add_argument("--local", action="store_true", help="step every ORG in this process, no Zenoh")
    p.add_argument("--planner", choices=list(PLANNERS), default="org")
    p.add_argument("--connect", default=None, help="join this Zenoh router instead of starting one")
    p.add_argument("--config", "-c", metavar="FILE", default=None,
                   help="a Zenoh configuration file (JSON5) for this command's session and, without --keys, every "
                        "service it starts (e.g. credentials to join a secured router)")
    p.add_argument("--cfg", metavar="KEY:VALUE", action="append", default=[],
                   help="any Zenoh configuration key for every session, VALUE in JSON5 (repeatable)")
    p.add_argument("--keys", metavar="DIR", default=None,
                   help="with --connect: a folder from `orgsearch services keys`; the launcher, the world and each "
                        "agent use their own configuration from it")
    p.add_argument("--run-id", default=None, help="the run id (key space org/<run>/...; default: random, or the "
                                                   "one run of --keys)")
    p.add_argument("--tls", action="store_true", help="the private router speaks mutual TLS (a per-run CA)")
    p.add_argument("--insecure", action="store_true",
                   help="the private router without credentials or access control (debugging only)")
    p.add_argument("--agent-processes", type=int, default=None, metavar="N",
                   help="over Zenoh: host the vessels in N agent processes, contiguous groups (default: as many as "
                        "cores; N >= the vessels: one process per vessel; with --keys: the groups the keys were made "
                        "for)")
    p.add_argument("--remote-vessels", default=None, metavar="V0,V1,...",
                   help="with --connect: these vessels' agents run on other hosts (behind their own routers, linked "
                        "to this one; docs/deploy.md): start none here, wait for them to join")
    p.add_argument("--restart-agents", action="store_true",
                   help="over Zenoh: start an agent process that dies again, with its vessels (they rejoin)")
    p.add_argument("--json", action="store_true", help="print summary.json")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.add_argument("--view", nargs="?", type=int, const=8050, default=None, metavar="PORT",
                   help="open the live page (orgsearch view) beside the run on 127.0.0.1:PORT (default 8050); "
                        "it stays after the run until Ctrl-C")
    p.add_argument("--view-host", default="127.0.0.1", metavar="HOST",
                   help="with --view: the address to serve the page on (default 127.0.0.1)")
    p.set_defaults(func=cmd_run)

    p = sub.add_parser("replay", help="plots and a summary of a run folder")
    p.add_argument("dir")
    p.set_defaults(func=cmd_replay)

    p = sub.add_parser("scenarios", help="list the shipped scenarios")
    p.set_defaults(func=cmd_scenarios)

def scenario_for(args):
    from org_agent.properties import PropertySpace
    from org_agent.rules import check_rules
    from world.fleet import with_vessels
    from world.scenarios import ScenarioError, load_scenario

    sc = load_scenario(args.scenario)
    if getattr(args, "agents", None) is not None:
        if args.agents < 1:
            raise ScenarioError(f"--agents must be at least 1, got {args.agents}")
        sc = with_vessels(sc, args.agents)
    check_rules(sc, PropertySpace.from_scenario(sc, -100.0, 100.0), where=str(args.scenario))
    apply_until(sc, args)
    return sc


def print_summary(summary: dict, out: Path, as_json: bool) -> None:
    if as_json:
        print(json.dumps(summary, indent=1))
        return
    print(f"{summary['scenario']}: {summary['agents']} vessel(s), {summary['iterations']} iterations, "
          f"mean P_ND {summary['mean_p_initial']:.3f} -> {summary['mean_p_final']:.3f}, "
          f"t80 {summary['t80']}, t90 {summary['t90']}, wall {summary['wall_s']:.1f} s")
    print(f"run folder: {out}  (plots in {out / 'plots'})")


def cmd_run(args) -> int:
    from services.runs.local import run_local

    sc = scenario_for(args)
    out = Path(args.out)
    if args.view is not None and (args.local or args.planner != "org"):
        print("error: --view watches a run over Zenoh: drop --local / --planner, or replay the run folder "
              "afterwards with orgsearch view DIR", file=sys.stderr)
        return 2
    if args.view is not None and not 0 <= args.view <= 65535:
        print(f"error: --view port must be between 0 and 65535, got {args.view}", file=sys.stderr)
        return 2
    printed = []
    if args.planner != "org":
        from services.runs.baseline import run_planner

        summary = run_planner(sc, out, args)
    elif args.local:
        summary = run_local(sc, out, seed=args.seed, iterations=args.iterations, sharing=args.sharing,
                            progress=not args.quiet and not args.json)
    else:
        from services.launcher import run_distributed

        if args.agent_processes is not None and args.agent_processes < 1:
            print(f"error: --agent-processes must be at least 1, got {args.agent_processes}", file=sys.stderr)
            return 2
        if (args.keys or args.config or args.remote_vessels) and not args.connect:
            print("error: --keys, --config and --remote-vessels are for joining a router: give --connect ENDPOINT too",
                  file=sys.stderr)
            return 2
        remote = [v.strip() for v in (args.remote_vessels or "").split(",") if v.strip()]
        unknown = sorted(set(remote) - {v.id for v in sc.vessels})
        if unknown:
            print(f"error: --remote-vessels {','.join(unknown)}: no such vessel in the run (vessels: "
                  f"{','.join(v.id for v in sc.vessels)})", file=sys.stderr)
            return 2
        run_id = args.run_id
        if args.keys and run_id is None:
            runs = json.loads((Path(args.keys) / "bundle.json").read_text())["runs"]
            if len(runs) != 1:
                print(f"error: {args.keys} is for runs {runs}: choose one with --run-id", file=sys.stderr)
                return 2
            run_id = runs[0]
        def on_summary(summary):  # with --view, before the page lingers
            print_summary(summary, out, args.json)
            printed.append(True)

        try:
            summary = run_distributed(sc, out, seed=args.seed, iterations=args.iterations, sharing=args.sharing,
                                      connect=args.connect, progress=not args.quiet and not args.json, run_id=run_id,
                                      secure=not args.insecure, tls=args.tls, zenoh_config=args.config, cfg=args.cfg,
                                      keys_dir=args.keys, view_port=args.view, view_host=args.view_host,
                                      view_linger=args.view is not None, on_summary=on_summary,
                                      agent_processes=args.agent_processes, restart_agents=args.restart_agents,
                                      remote_vessels=remote)
        except (OSError, FileNotFoundError) as e:
            print(f"error: {e}", file=sys.stderr)
            return 2
    if not printed:
        print_summary(summary, out, args.json)
    return 0


def cmd_replay(args) -> int:
    from services.runs.effort import effort_lines, plot_effort, run_effort
    from services.runs.plots import plot_run

    run = Path(args.dir)
    if not (run / "summary.json").exists():
        print(f"error: {run} is not a run folder (no summary.json)", file=sys.stderr)
        return 2
    for p in plot_run(run):
        print(p)
    summary = json.loads((run / "summary.json").read_text())
    print_summary(summary, run, False)
    e = run_effort(run)  # where the vessel time went: None without every iteration's map
    if e is not None:
        for line in effort_lines(e):
            print(line)
        print(plot_effort(run, e))
    return 0


def cmd_scenarios(args) -> int:
    from world.scenarios import list_scenarios, load_scenario

    for name in list_scenarios():
        print(f"{name:20s} {load_scenario(name).description}")
    return 0
