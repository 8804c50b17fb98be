"""``orgsearch services router|world|agent|worker``: the long-running processes, each on
its own, with the Zenoh flags of :mod:`services.zenoh_config`; ``orgsearch services
keys``: the credentials and configuration files of a secured deployment. Every option has an
``ORGSEARCH_*`` environment default (:data:`ENV`), which is how compose.yaml configures
them. SIGINT and SIGTERM end a service cleanly (session closed, token withdrawn)."""

from __future__ import annotations

import logging
import os
import signal
import sys

from services.zenoh_config import ENV_ZENOH, add_zenoh_args, config_from_args

__all__ = ["add_subcommands", "ENV"]

#: environment variable -> (service, flag); the Zenoh ones apply to every service
ENV = {
    "ORGSEARCH_RUN": ("world agent", "--run"),
    "ORGSEARCH_SCENARIO": ("world", "--scenario"),
    "ORGSEARCH_AGENTS": ("world", "--agents"),
    "ORGSEARCH_SHARING": ("world", "--sharing"),
    "ORGSEARCH_OUT": ("world", "--out"),
    "ORGSEARCH_SEED": ("world", "--seed"),
    "ORGSEARCH_ITERATIONS": ("world", "--iterations"),
    "ORGSEARCH_UNTIL_P": ("world", "--until-p"),
    "ORGSEARCH_UNTIL_ITERATION": ("world", "--until-iteration"),
    "ORGSEARCH_DEADLINE": ("world", "--deadline"),
    "ORGSEARCH_CHECKPOINT_EVERY": ("world", "--checkpoint-every"),
    "ORGSEARCH_ROUTER_GRACE": ("world", "--router-grace"),
    "ORGSEARCH_VESSEL": ("agent", "--vessel"),
    "ORGSEARCH_VESSELS": ("agent", "--vessels"),
    "ORGSEARCH_WORKERS": ("agent", "--workers"),
    "ORGSEARCH_WORLD_GRACE": ("agent", "--world-grace"),
    "ORGSEARCH_BLOCK_PUTS": ("world agent", "--block-puts"),
    **{k: ("router world agent", v) for k, v in ENV_ZENOH.items()},
}


def _env(name: str, default=None, cast=str):
    v = os.environ.get(name)
    return cast(v) if v not in (None, "") else default


def _flag(value: str) -> bool:
    """An environment variable as a switch: 1, true, yes or on (any case) is on."""
    return value.strip().lower() in ("1", "true", "yes", "on")


def _add_block_puts(p) -> None:
    """``--block-puts`` (or ORGSEARCH_BLOCK_PUTS) of the world and the agents (services.zenoh_config)."""
    p.add_argument("--block-puts", action="store_true", default=_env("ORGSEARCH_BLOCK_PUTS", False, _flag),
                   help="a full send queue makes a protocol message's put wait instead of dropping it: for one "
                        "host, where no link between routers can be cut (the launcher sets it with its own router)")


def _setup(args) -> None:
    logging.basicConfig(level=getattr(logging, args.log_level.upper()), stream=sys.stderr,
                        format="%(asctime)s %(name)s %(levelname)s %(message)s")

    def term(signum, frame):
        raise KeyboardInterrupt(f"signal {signum}")

    signal.signal(signal.SIGTERM, term)


def cmd_router(args) -> int:
    from services.router import serve

    _setup(args)
    if not args.listen and not os.environ.get("ORGSEARCH_LISTEN") and not args.config:
        args.listen = ["tcp/127.0.0.1:7447"]
    return serve(config_from_args(args))


def cmd_world(args) -> int:
    import zenoh

    from services.world_service import WorldService
    from world.fleet import with_vessels
    from world.scenarios import load_scenario

    _setup(args)
    for name in ("run", "scenario", "out"):
        if not getattr(args, name):
            print(f"error: services world needs --{name} (or ORGSEARCH_{name.upper()})", file=sys.stderr)
            return 2
    sc = load_scenario(args.scenario)
    if args.agents:
        sc = with_vessels(sc, args.agents)
    if args.seed is not None:
        sc.run.seed = args.seed
    if args.iterations is not None:
        sc.run.iterations = args.iterations
    from services.cli.run import apply_until

    apply_until(sc, args)
    for flag, v in (("--deadline", args.deadline), ("--router-grace", args.router_grace)):
        if not v >= 0:
            print(f"error: services world {flag} must be at least 0 s, got {v}", file=sys.stderr)
            return 2
    try:
        with zenoh.open(config_from_args(args)) as session:
            svc = WorldService(session, args.run, sc, args.out, sharing=args.sharing, deadline_s=args.deadline,
                               checkpoint_every=args.checkpoint_every, start_timeout_s=args.start_timeout,
                               plots=not args.no_plots, fresh=args.fresh, pace_s=args.pace,
                               router_grace_s=args.router_grace, block_puts=args.block_puts)
            s = svc.run()
        logging.getLogger("orgsearch.world").info("run %s done: mean P_ND %.4f -> %.4f", args.run,
                                                  s["mean_p_initial"], s["mean_p_final"])
        return 0
    except KeyboardInterrupt:
        logging.getLogger("orgsearch.world").info("interrupted; the checkpoint stays for a restart")
        return 130


def cmd_agent(args) -> int:
    import zenoh

    from services.agent_service import AgentProcess

    _setup(args)
    # --vessels (or ORGSEARCH_VESSELS) wins over --vessel (or ORGSEARCH_VESSEL)
    vessels = [v.strip() for v in (args.vessels or "").split(",") if v.strip()] or ([args.vessel] if args.vessel else [])
    if not args.run or not vessels:
        print("error: services agent needs --run and --vessel or --vessels (or ORGSEARCH_RUN, ORGSEARCH_VESSEL, "
              "ORGSEARCH_VESSELS)", file=sys.stderr)
        return 2
    if len(set(vessels)) != len(vessels):
        print(f"error: services agent: a vessel repeats in {','.join(vessels)}", file=sys.stderr)
        return 2
    try:
        with zenoh.open(config_from_args(args)) as session:
            return AgentProcess(session, args.run, vessels, workers=args.workers,
                                start_timeout_s=args.start_timeout, world_grace_s=args.world_grace,
                                block_puts=args.block_puts).run()
    except KeyboardInterrupt:
        return 130


def cmd_keys(args) -> int:
    from services.auth import Bundle

    runs = [r.strip() for r in args.run.split(",") if r.strip()]
    vessels = [v.strip() for v in args.vessels.split(",") if v.strip()]
    scheme = "tls" if args.tls else "tcp"
    listen = args.listen or [f"{scheme}/127.0.0.1:7447"]
    connect = args.connect or [listen[0].replace("0.0.0.0", "127.0.0.1")]
    for ep in (*listen, *connect):
        if not ep.startswith(f"{scheme}/"):
            print(f"error: endpoint {ep} does not use {scheme} (--tls {'given' if args.tls else 'not given'})",
                  file=sys.stderr)
            return 2
    try:
        groups = [[v.strip() for v in g.split(",") if v.strip()] for g in args.group]
        if args.agent_processes is not None:
            from services.auth import pack

            groups += pack(vessels, args.agent_processes)
        routers, interfaces = [], {}
        for r in (r.strip() for a in args.router for r in a.split(",")):
            if r:
                name, _, iface = r.partition("=")
                routers.append(name)
                if iface:
                    interfaces[name] = iface
        if args.link and not args.link.startswith(f"{scheme}/"):
            raise ValueError(f"--link {args.link} does not use {scheme} (--tls {'given' if args.tls else 'not given'})")
        b = Bundle.generate(runs, vessels, tls=args.tls, hosts=args.host, groups=groups, routers=routers,
                            link=args.link, interfaces=interfaces)
        files = b.write(args.out, listen=listen, connect=connect, paths_as=args.paths_as)
    except (ValueError, PermissionError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    for role, f in files.items():
        print(f"{role:12s} {f}")
    print(f"(0600 files in a 0700 folder; runs {', '.join(runs)}; {'mutual TLS' if args.tls else 'user/password'}"
          f" + access control)")
    if b.routers and not b.tls and set(b.interfaces) != set(b.routers):
        print("warning: without --tls a router of another host knows the main router by its Zenoh id only, which a "
              "client of that router could claim while the link is down: give its interface (--router NAME=IFACE) "
              "or use --tls (docs/deploy.md)", file=sys.stderr)
    if b.routers:
        print(f"(router.json5 on the world's host, listening on {', '.join(listen)}; "
              + "; ".join(f"router-{n}.json5 on host {n}" for n in b.routers)
              + f", listening on {', '.join(connect)} and linked to {b.link}; every client connects to "
              f"{', '.join(connect)} on its own host: docs/deploy.md)")
    return 0


def cmd_worker(args) -> int:
    from services.worker import main

    return main()


def add_subcommands(sub) -> None:
    p = sub.add_parser("services", help="run one service: router, world, agent or speculation worker")
    ss = p.add_subparsers(dest="service", required=True)

    r = ss.add_parser("router", help="a Zenoh router (default listen tcp/127.0.0.1:7447)")
    add_zenoh_args(r, default_mode="router")
    r.set_defaults(func=cmd_router)

    w = ss.add_parser("world", help="the world service: grid, P_ND map, clock, run folder")
    w.add_argument("--run", default=_env("ORGSEARCH_RUN"), help="run id (the key space org/<run>/...)")
    w.add_argument("--scenario", default=_env("ORGSEARCH_SCENARIO"), help="a shipped scenario name or a file")
    w.add_argument("--agents", type=int, default=_env("ORGSEARCH_AGENTS", None, int), help="number of vessels")
    w.add_argument("--sharing", choices=["none", "map", "map+rules"], default=_env("ORGSEARCH_SHARING", "map"))
    w.add_argument("--out", default=_env("ORGSEARCH_OUT"), help="the run folder")
    w.add_argument("--seed", type=int, default=_env("ORGSEARCH_SEED", None, int))
    w.add_argument("--iterations", type=int, default=_env("ORGSEARCH_ITERATIONS", None, int),
                   help="the horizon (default: the scenario's)")
    from services.cli.run import add_until_args

    add_until_args(w, env=True)
    w.add_argument("--deadline", type=float, default=_env("ORGSEARCH_DEADLINE", 60.0, float),
                   help="seconds a live vessel is waited for in each phase (default 60)")
    w.add_argument("--checkpoint-every", type=int, default=_env("ORGSEARCH_CHECKPOINT_EVERY", 10, int))
    w.add_argument("--router-grace", type=float, default=_env("ORGSEARCH_ROUTER_GRACE", 60.0, float),
                   help="seconds the clock waits for another host's router that went missing (a cut link) before "
                        "the vessels behind it coast (default 60, as the agents' --world-grace; docs/deploy.md)")
    w.add_argument("--start-timeout", type=float, default=120.0, help="seconds to wait for every vessel to join")
    w.add_argument("--pace", type=float, default=0.0, help="minimum seconds per iteration (demos, tests)")
    w.add_argument("--no-plots", action="store_true")
    w.add_argument("--fresh", action="store_true", help="ignore a checkpoint of this run in --out")
    _add_block_puts(w)
    add_zenoh_args(w)
    w.set_defaults(func=cmd_world)

    a = ss.add_parser("agent", help="the ORG agents of one or more vessels in one process")
    a.add_argument("--run", default=_env("ORGSEARCH_RUN"))
    a.add_argument("--vessel", default=_env("ORGSEARCH_VESSEL"), help="the vessel this process hosts")
    a.add_argument("--vessels", default=_env("ORGSEARCH_VESSELS"), metavar="V0,V1,...",
                   help="the vessels this process hosts (comma-separated; one session and one speculation fork "
                        "server for all; its credentials must be those of role agent-V0.V1...)")
    a.add_argument("--workers", choices=["fork", "spawn", "inproc"], default=_env("ORGSEARCH_WORKERS", "fork"),
                   help="speculation workers: forked from a fork server (default), new interpreters, or none")
    a.add_argument("--start-timeout", type=float, default=300.0, help="seconds to wait for the world service")
    a.add_argument("--world-grace", type=float, default=_env("ORGSEARCH_WORLD_GRACE", 60.0, float),
                   help="leave when the world's token has been gone this many seconds (default 60)")
    _add_block_puts(a)
    add_zenoh_args(a)
    a.set_defaults(func=cmd_agent)

    k = ss.add_parser("worker", help="one speculation alternate: msgpack job on stdin, result on stdout")
    k.set_defaults(func=cmd_worker)

    y = ss.add_parser("keys", help="credentials and Zenoh configurations of a secured deployment")
    y.add_argument("--run", required=True, help="the run id (or several, comma-separated) the router admits")
    y.add_argument("--vessels", required=True, help="the vessel ids, comma-separated (an agent role each)")
    y.add_argument("--out", required=True, help="the folder to write (made 0700; files 0600)")
    y.add_argument("--agent-processes", type=int, default=None, metavar="N",
                   help="also the roles of N agent processes hosting the vessels in contiguous groups, as "
                        "`orgsearch run --agent-processes N` packs them (agent-v0.v1... each)")
    y.add_argument("--group", action="append", default=[], metavar="V0,V1,...",
                   help="also the role of one agent process hosting these vessels (repeatable)")
    y.add_argument("--tls", action="store_true", help="mutual TLS: a certificate authority and a certificate per role")
    y.add_argument("--listen", action="append", default=None,
                   help="the router's endpoint(s) (default tcp/127.0.0.1:7447, or tls/... with --tls)")
    y.add_argument("--connect", action="append", default=None,
                   help="the endpoint the services connect to (default: the listen endpoint)")
    y.add_argument("--host", action="append", default=[],
                   help="a further name or address in the certificates (e.g. the router's host name)")
    y.add_argument("--router", action="append", default=[], metavar="NAME[=IFACE]",
                   help="also the configuration of the router of another host, linked to the main one "
                        "(router-NAME.json5; repeatable or comma-separated); IFACE: the network interface of that host "
                        "its link leaves by (without --tls the only proof that the link is the main router's; "
                        "docs/deploy.md)")
    y.add_argument("--link", default=None, metavar="ENDPOINT",
                   help="with --router: the main router's endpoint those routers connect to, on the hosts' "
                        "network (one of its --listen endpoints, e.g. tcp/10.0.0.1:7448)")
    y.add_argument("--paths-as", default=None, metavar="DIR",
                   help="write file paths as the services will see this folder (e.g. /keys in containers)")
    y.set_defaults(func=cmd_keys)

    for q in (r, w, a, k):
        q.add_argument("--log-level", default=os.environ.get("ORGSEARCH_LOG_LEVEL", "info"),
                       choices=["debug", "info", "warning", "error"])
