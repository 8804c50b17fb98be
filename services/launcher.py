"""``orgsearch run`` over Zenoh: the whole system on this machine with one command.

Without ``connect`` the launcher opens a Zenoh router in its own process on
127.0.0.1 (a free port), secured by default: credentials made for this run only (a
password per role, with ``tls`` also a certificate authority and certificates for
mutual TLS) are written 0600 in a private temporary folder, the router requires them
and enforces the run's access-control list (:mod:`services.auth`), and the folder is
deleted at the end. With ``connect`` every process joins that router instead, each with
its own configuration from ``keys_dir`` (``orgsearch services keys``) or all with
``zenoh_config``/``cfg``. It starts
the world service and the agent processes (``orgsearch services ...``, with this
source tree first on PYTHONPATH): by default the vessels packed in contiguous groups
into as many processes as cores (``os.cpu_count()``), each process with one session
and one speculation fork server for its vessels and the credentials of a role allowed
exactly their keys (``agent-v0.v1...``); ``agent_processes=N`` asks for N processes (as
many as vessels or more: one per vessel). With ``keys_dir`` and no ``agent_processes``
the processes are the groups the keys folder was made for (``orgsearch services keys
--agent-processes N``), else one per vessel. With ``restart_agents`` an agent process
that dies is started again with the same vessels (they rejoin). It follows the world's clock for the progress bar
(iterations and the mean P_ND, from the ticks), and when the world has written the run
folder it stops the agents (stop message, then SIGINT, then SIGKILL) and closes the
router. Each process logs to ``<out>/logs/``.

With ``remote_vessels`` (and ``connect``) the agents of those vessels run on other hosts,
behind their own routers linked to this one (docs/deploy.md): the launcher starts none for
them, the world waits for them to join, and the stop at the end reaches them too.

With ``view_port`` it also starts ``orgsearch view`` for the run (the ``viewer`` role's
credentials of the run's bundle: it can subscribe and query, never put) on
``view_host:view_port``; with ``view_linger`` the page stays, and the router with it,
after the run until Ctrl-C.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import tempfile
import time
import uuid
from pathlib import Path

__all__ = ["run_distributed", "service_cmd", "child_env", "stop_process", "agent_groups"]

#: how many times ``restart_agents`` starts one agent process again
MAX_RESTARTS = 5
#: seconds a dead agent process stays dead before ``restart_agents`` starts it again:
#: longer than the world's grace for a withdrawn token (world_service.LIVE_GRACE_S), so
#: that its vessels count as gone and rejoin with their stored ORG state; a process back
#: within the grace would look like a router blip and go on with fresh ORGs
RESTART_DELAY_S = 3.5

_ROOT = str(Path(__file__).resolve().parent.parent)


def child_env(extra: dict | None = None) -> dict:
    """The environment of a child service: this source tree first on PYTHONPATH."""
    env = dict(os.environ)
    env["PYTHONPATH"] = _ROOT + (os.pathsep + env["PYTHONPATH"] if env.get("PYTHONPATH") else "")
    env.setdefault("PYTHONUNBUFFERED", "1")
    env.update(extra or {})
    return env


def service_cmd(service: str, *args: str) -> list[str]:
    return [sys.executable, "-m", "services.cli", "services", service, *args]


def stop_process(p: subprocess.Popen, grace_s: float = 5.0) -> int | None:
    """Wait ``grace_s`` for ``p`` to exit, then SIGINT, then SIGKILL."""
    for sig in (None, signal.SIGINT, signal.SIGKILL):
        if p.poll() is not None:
            break
        if sig is not None:
            p.send_signal(sig)
        try:
            p.wait(timeout=grace_s)
        except subprocess.TimeoutExpired:
            pass
    return p.poll()


def agent_groups(vessels: list[str], agent_processes: int | None = None, keys_dir=None) -> list[list[str]]:
    """The vessels of each agent process: ``agent_processes`` contiguous groups; without
    it the groups of the keys folder (its ``bundle.json``) if they cover the vessels,
    one per vessel for a keys folder without groups, else as many groups as cores."""
    from services.auth import pack

    if agent_processes is not None:
        if agent_processes < 1:
            raise ValueError(f"--agent-processes must be at least 1, got {agent_processes}")
        return pack(vessels, agent_processes)
    if keys_dir is not None:
        try:
            groups = json.loads((Path(keys_dir) / "bundle.json").read_text()).get("groups") or []
        except (OSError, ValueError):
            groups = []
        groups = [g for g in groups if set(g) <= set(vessels)]  # e.g. the vessels of this host only
        covered = [v for g in groups for v in g]
        if groups and sorted(covered) == sorted(vessels) and len(set(covered)) == len(covered):
            return [list(g) for g in groups]
        return pack(vessels, None)
    return pack(vessels, os.cpu_count() or 1)


def _bundle_roles(keys_dir: Path, vessels: list[str], viewer: bool = False,
                  groups: list[list[str]] | None = None) -> dict[str, Path]:
    """role -> configuration file of a keys folder, checked to hold every role needed."""
    from services.auth import agent_role

    groups = groups if groups is not None else [[v] for v in vessels]
    roles = ("launcher", "world", *(agent_role(*g) for g in groups), *(("viewer",) if viewer else ()))
    files = {r: keys_dir / f"{r}.json5" for r in roles}
    missing = [str(f) for f in files.values() if not f.exists()]
    if missing:
        packed = "" if all(len(g) == 1 for g in groups) else f" --agent-processes {len(groups)}"
        raise FileNotFoundError(f"{keys_dir} lacks {', '.join(missing)} (make them with orgsearch services keys "
                                f"--vessels {','.join(vessels)}{packed})")
    return files


def _check_port(host: str, port: int) -> int:
    """``port`` if a page can listen on ``host:port`` now (0 stays 0: any free port);
    OSError naming the port otherwise, before anything has started."""
    import socket

    try:
        infos = socket.getaddrinfo(host, port, type=socket.SOCK_STREAM)
    except socket.gaierror as e:
        raise OSError(f"--view: cannot serve on {host!r}: {e}") from None
    fam, _, _, _, addr = infos[0]
    with socket.socket(fam, socket.SOCK_STREAM) as s:
        try:
            s.bind(addr)
        except OSError as e:
            raise OSError(f"--view: port {port} on {host} is not free ({e.strerror}): choose another") from None
    return port


def _view_url(log: Path, p: subprocess.Popen, timeout_s: float = 30.0) -> str | None:
    """The URL ``orgsearch view`` prints once it listens (None if it exited first)."""
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        for line in log.read_text().splitlines() if log.exists() else []:
            if line.startswith("orgsearch view: "):
                return line.split()[2]
        if p.poll() is not None:
            return None
        time.sleep(0.1)
    return None


def run_distributed(scenario, out_dir, seed: int | None = None, iterations: int | None = None, sharing: str = "map",
                    connect: str | None = None, progress: bool = False, deadline_s: float = 60.0,
                    workers: str = "fork", checkpoint_every: int = 10, plots: bool = True,
                    run_id: str | None = None, secure: bool = True, tls: bool = False,
                    zenoh_config: str | None = None, cfg: list[str] = (), keys_dir: str | None = None,
                    procs_out: dict | None = None, view_port: int | None = None, view_host: str = "127.0.0.1",
                    view_linger: bool = False, on_summary=None, agent_processes: int | None = None,
                    restart_agents: bool = False, pace_s: float = 0.0, remote_vessels=()) -> dict:
    """Run the search as world + agent processes over Zenoh; returns summary.json.
    ``agent_processes``: how many agent processes host the vessels (module docstring);
    ``restart_agents``: start a dead agent process again with its vessels; ``pace_s``:
    the world's minimum seconds per iteration (tests, demos); ``remote_vessels``: vessels
    whose agents run elsewhere (needs ``connect``).
    ``procs_out``: filled with name -> Popen of every process started (benches).
    ``view_port``: also serve the live page there (0: a free port; the URL is printed
    on stderr); ``view_linger``: keep it after the run until Ctrl-C, once
    ``on_summary(summary)`` has been called."""
    import zenoh

    from schemas import keys
    from schemas.messages import StopMsg, Tick, WireError, from_wire, to_wire
    from services.auth import Bundle, agent_role
    from services.router import announce, free_port
    from services.zenoh_config import make_config

    out = Path(out_dir)
    (out / "logs").mkdir(parents=True, exist_ok=True)
    sc = scenario.model_copy(deep=True)
    if seed is not None:
        sc.run.seed = seed
    if iterations is not None:
        sc.run.iterations = iterations
    run = run_id or uuid.uuid4().hex[:12]
    if view_port is not None:
        view_port = _check_port(view_host, view_port)
    tmp = tempfile.TemporaryDirectory(prefix="orgsearch-")  # 0700, removed at the end
    vessels = [v.id for v in sc.vessels]
    remote = list(remote_vessels)
    if remote and not connect:
        raise ValueError("agents on other hosts need a router they can reach: give --connect (docs/deploy.md)")
    unknown = sorted(set(remote) - set(vessels))
    if unknown:
        raise ValueError(f"--remote-vessels {','.join(unknown)}: no such vessel in the run (vessels: "
                         f"{','.join(vessels)})")
    here = [v for v in vessels if v not in remote]
    groups = agent_groups(here, agent_processes, keys_dir if connect else None) if here else []
    child_cfg = [a for c in cfg for a in ("--cfg", c)]
    role_args: dict[str, list[str]] = {}
    if connect:
        endpoint = connect
        if keys_dir:
            files = _bundle_roles(Path(keys_dir), vessels, viewer=view_port is not None, groups=groups)
            zconf = make_config("client", connect=[endpoint], config_file=str(files["launcher"]), cfg=cfg)
            role_args = {r: ["--config", str(f)] for r, f in files.items()}
        else:
            zconf = make_config("client", connect=[endpoint], config_file=zenoh_config, cfg=cfg)
            role_args = {r: ["--config", zenoh_config] if zenoh_config else []
                         for r in ("world", "viewer", *(agent_role(*g) for g in groups))}
    else:
        endpoint = f"{'tls' if tls else 'tcp'}/127.0.0.1:{free_port()}"
        if secure or tls:
            files = Bundle.generate([run], vessels, tls=tls, groups=groups).write(Path(tmp.name) / "keys", listen=[endpoint],
                                                                     connect=[endpoint])
            zconf = make_config("router", config_file=str(files["router"]), cfg=cfg)
            role_args = {r: ["--config", str(f)] for r, f in files.items() if r != "router"}
        else:
            zconf = make_config("router", listen=[endpoint], config_file=zenoh_config, cfg=cfg)
    # with its own router every process is on this host, and its puts may block
    # (services.zenoh_config); joined to a router that may link hosts, they may not
    block = [] if connect else ["--block-puts"]
    scen_file = Path(tmp.name) / "scenario.json"
    scen_file.write_text(sc.model_dump_json())
    procs: dict[str, subprocess.Popen] = {} if procs_out is None else procs_out
    logs = []
    bar = None
    session = zenoh.open(zconf)
    router_token = None if connect else announce(session)  # the private router's token, as any router's
    try:
        ticks = []
        if progress:
            from tqdm import tqdm

            bar = tqdm(total=sc.run.iterations, desc=f"{sc.name} x{len(sc.vessels)} over Zenoh", unit="it",
                       mininterval=1.0)

            def on_tick(sample):
                try:
                    t = from_wire(Tick, sample.payload.to_bytes())
                except WireError:
                    return
                if t.phase == "filtered" and t.sender == "world":
                    ticks.append(t.iteration)
                    if t.mean_p is not None:
                        bar.set_postfix(mean_p=f"{t.mean_p:.3f}", refresh=False)
                    bar.update(max(0, t.iteration - bar.n))

            tick_sub = session.declare_subscriber(keys.tick(run), on_tick)
        env = child_env()

        def start(name: str, cmd: list[str], mode: str = "w"):
            f = open(out / "logs" / f"{name}.log", mode)
            logs.append(f)
            procs[name] = subprocess.Popen(cmd, env=env, stdout=f, stderr=subprocess.STDOUT,
                                           stdin=subprocess.DEVNULL)

        if view_port is not None:
            start("view", [sys.executable, "-m", "services.cli", "view", "--connect", endpoint, "--run", run,
                           "--port", str(view_port), "--host", view_host, *role_args.get("viewer", []), *child_cfg])
            url = _view_url(out / "logs" / "view.log", procs["view"])
            print(f"view: {url or 'did not start (see ' + str(out / 'logs' / 'view.log') + ')'}", file=sys.stderr)
        start("world", service_cmd("world", "--run", run, "--scenario", str(scen_file), "--sharing", sharing,
                                   "--out", str(out), "--deadline", str(deadline_s), "--checkpoint-every",
                                   str(checkpoint_every), "--connect", endpoint, "--fresh",
                                   *(["--pace", str(pace_s)] if pace_s else []), *block,
                                   *([] if plots else ["--no-plots"]), *role_args.get("world", []), *child_cfg))
        agent_cmds, hosts = {}, {}
        for g in groups:
            role = agent_role(*g)
            hosting = ("--vessel", g[0]) if len(g) == 1 else ("--vessels", ",".join(g))
            agent_cmds[role] = service_cmd("agent", "--run", run, *hosting, "--workers", workers, "--connect",
                                           endpoint, *block, *role_args.get(role, []), *child_cfg)
            hosts[role] = g
            start(role, agent_cmds[role])
        world, warned, restarts, died_at = procs["world"], set(), {}, {}
        while world.poll() is None:
            time.sleep(0.1)
            dead = {n for n, p in procs.items() if n != "world" and p.poll() not in (None, 0, 130)} - warned
            if restart_agents:
                again = {n for n in dead & set(agent_cmds) if restarts.get(n, 0) < MAX_RESTARTS}
                now = time.monotonic()
                for n in again:
                    died_at.setdefault(n, now)
                dead -= again  # not a warning while it waits for its restart
                again = {n for n in again if now - died_at[n] >= RESTART_DELAY_S}
                for n in sorted(again):
                    del died_at[n]
                    restarts[n] = restarts.get(n, 0) + 1
                    print(f"warning: {n} exited with {procs[n].returncode}; restarting it (vessels "
                          f"{', '.join(hosts[n])} rejoin; restart {restarts[n]})", file=sys.stderr)
                    start(n, agent_cmds[n], mode="a")
            if dead:
                coast = [v for n in sorted(dead) for v in hosts.get(n, [])]
                print(f"warning: {', '.join(sorted(dead))} exited; "
                      f"{'vessels ' + ', '.join(coast) + ' coast' if coast else 'the view is gone'} "
                      f"(see {out / 'logs'})", file=sys.stderr)
                warned |= dead
        if world.returncode != 0:
            tail = (out / "logs" / "world.log").read_text()[-3000:]
            raise RuntimeError(f"the world service exited with {world.returncode}:\n{tail}")
        summary = json.loads((out / "summary.json").read_text())
        if bar is not None:
            bar.total = bar.n = summary["iterations"]  # an early stop (until_*) fills the bar
            bar.set_postfix(mean_p=f"{summary['mean_p_final']:.3f}", ended=summary.get("ended"), refresh=False)
            bar.close()
        view = procs.get("view")
        if view_linger and view is not None and view.poll() is None:
            for name, p in procs.items():
                if name != "view":
                    stop_process(p, grace_s=5.0)
            if on_summary is not None:
                on_summary(summary)
            print(f"the view stays at {url} (press Ctrl-C to close it)", file=sys.stderr)

            def close(signum, frame):
                raise KeyboardInterrupt(f"signal {signum}")

            import threading

            main = threading.current_thread() is threading.main_thread()
            handlers = {sig: signal.signal(sig, close) for sig in (signal.SIGINT, signal.SIGTERM)} if main else {}
            try:
                view.wait()
            except KeyboardInterrupt:
                pass
            finally:
                for sig, h in handlers.items():
                    signal.signal(sig, h)
        return summary
    finally:
        try:
            session.put(keys.stop(run), to_wire(StopMsg(run=run, sender="launcher", iteration=0, reason="launcher")))
        except Exception:  # noqa: BLE001 - best effort during shutdown
            pass
        if "view" in procs and procs["view"].poll() is None:
            procs["view"].send_signal(signal.SIGINT)  # the page has no run left to wait for
        for p in procs.values():
            stop_process(p, grace_s=5.0)
        if bar is not None:
            bar.close()
            tick_sub.undeclare()
        if router_token is not None:
            router_token.undeclare()
        session.close()
        for f in logs:
            f.close()
        tmp.cleanup()
