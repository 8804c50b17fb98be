"""``orgsearch bench``: the ORG against the baselines and the bound on one scenario
(``--scenario``) or on a declared suite of cases (``--suite [FILE]``), the decision and
world-step timings (``--micro``), the services over Zenoh (``--system``), N hostile
messages against a secured run (``--fuzz N``), K runs through one router (``--soak K``),
the best open-loop plan a search finds on one scenario (``--open-loop``)."""

from __future__ import annotations

__all__ = ["add_subcommands"]


def add_subcommands(sub) -> None:
    p = sub.add_parser("bench", help="benchmarks")
    p.add_argument("--micro", action="store_true", help="ORG decision and world step timings")
    p.add_argument("--system", action="store_true",
                   help="1, 3 and 8 vessels (or --agents K) over Zenoh: wall per iteration, agent processes, peak RSS")
    p.add_argument("--vessels", default=None, metavar="K,K,...",
                   help="system: these fleet sizes, each on an area scaled to it (16 sqrt(K/4) km, at least 16)")
    p.add_argument("--grid", type=int, default=None, metavar="N",
                   help="system: an N x N km area (N x N columns of 1 km) for every fleet")
    p.add_argument("--agent-processes", type=int, default=None, metavar="N",
                   help="system: host the vessels in N agent processes (default: as many as cores)")
    p.add_argument("--fuzz", type=int, metavar="N", default=None,
                   help="N random and mutated messages against a secured run: crashes, hangs, memory, summaries")
    p.add_argument("--soak", type=int, metavar="K", default=None,
                   help="K runs through one long-lived router: its RSS and open files after each")
    p.add_argument("--open-loop", action="store_true",
                   help="with --scenario or --from: the best open-loop plan a search over the fleet's headings finds "
                        "(a yardstick for t90 targets, not a planner)")
    p.add_argument("--from", dest="from_run", default=None, metavar="RUN_DIR",
                   help="open loop: also climb from this run folder's recorded moves (e.g. the ORG's)")
    p.add_argument("--evals", type=int, default=None, metavar="N",
                   help="open loop: plans tried by the hill climb after the straight rays (default 3000)")
    p.add_argument("--scenario", default=None)
    p.add_argument("--suite", nargs="?", const="default", default=None, metavar="FILE",
                   help="every planner on a suite of cases (default: the shipped suite)")
    p.add_argument("--jobs", type=int, default=None, help="suite: parallel processes (default: the cores)")
    p.add_argument("--keep-runs", action="store_true", help="suite: keep every run folder under OUT/runs")
    p.add_argument("--cases", default=None, help="suite: only these cases (comma-separated names)")
    p.add_argument("--planners", default=None, help="suite: only these planners (comma-separated)")
    p.add_argument("--seeds", default=None, help="suite: these run seeds for every case (comma-separated)")
    p.add_argument("--random", default=None, metavar="FROM:N",
                   help="suite: instead of the file's cases, N random scenarios from seed FROM on (the file's "
                        "planners, variants and run seeds), to judge a change on scenarios no choice has seen")
    p.add_argument("--random-reach", type=float, default=None, metavar="M",
                   help="suite, with --random: only random scenarios with this T_physical (3000, 5000 or 6000 m)")
    p.add_argument("--random-agents", default=None, metavar="K,K,...",
                   help="suite, with --random: only random scenarios with these fleet sizes (e.g. 1, or 2,3,4)")
    p.add_argument("--starts", type=int, default=None, metavar="N",
                   help="suite: N runs per planner and seed, the unmoved start and starts moved 1 m (1-5)")
    p.add_argument("--agents", type=int, default=None)
    p.add_argument("--seed", type=int, default=None)
    p.add_argument("--iterations", type=int, default=None)
    p.add_argument("--out", default=None)
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=cmd_bench)


def cmd_bench(args) -> int:
    if args.micro:
        from services.bench.micro import micro_bench

        micro_bench()
        return 0
    if args.fuzz is not None:
        from services.bench.fuzz import fuzz_cli

        kw = {k: v for k, v in (("scenario", args.scenario), ("agents", args.agents), ("seed", args.seed),
                                ("iterations", args.iterations)) if v is not None}
        return fuzz_cli(args.fuzz, **kw)
    if args.soak is not None:
        from services.bench.soak import soak

        kw = {k: v for k, v in (("scenario", args.scenario), ("agents", args.agents),
                                ("iterations", args.iterations)) if v is not None}
        soak(args.soak, **kw)
        return 0
    if args.system:
        from services.bench.system import system_bench

        if args.agent_processes is not None and args.agent_processes < 1:
            import sys

            print(f"error: --agent-processes must be at least 1, got {args.agent_processes}", file=sys.stderr)
            return 2
        fleet = (args.agents,) if args.agents else (1, 3, 8)
        if args.vessels:
            try:
                fleet = tuple(int(x) for x in args.vessels.split(","))
                if not fleet or min(fleet) < 1:
                    raise ValueError
            except ValueError:
                import sys

                print(f"error: --vessels takes fleet sizes >= 1 separated by commas, got {args.vessels!r}",
                      file=sys.stderr)
                return 2
        try:
            res = system_bench(iterations=args.iterations, fleet=fleet, agent_processes=args.agent_processes,
                               scale=bool(args.vessels), grid=args.grid, scenario=args.scenario or "paper-fig15")
        except ValueError as e:
            import sys

            print(f"error: {e}", file=sys.stderr)
            return 2
        if args.json:
            import json

            print(json.dumps(res, indent=1, default=str))
        return 0
    if args.open_loop:
        from services.bench.openloop import open_loop_cli

        return open_loop_cli(args)
    if args.suite is not None:
        from services.bench.suite import SuiteError, suite_cli

        try:
            return suite_cli(args)
        except SuiteError as e:
            import sys

            print(f"error: {e}", file=sys.stderr)
            return 2
    from services.bench.planners import bench_cli

    return bench_cli(args)
