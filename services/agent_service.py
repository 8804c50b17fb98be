"""The agent service: the ORGs of one or more vessels in one process (SPEC section 10).

A process (:class:`AgentProcess`) holds one Zenoh session, one inbound queue, one
speculation runner (one fork server) and the world's frame (scenario, sonar table,
grid) for all its vessels; each vessel has its own :class:`AgentService` (its ORG, its
liveliness token, its keys, its answers and repeats), and messages are dispatched to it
by the vessel id of the key they came on. What follows holds for each vessel.

It fetches the run's scenario from the world (``world/scenario`` queryable), builds the
vessel's :class:`org_agent.agent.VesselAgent` exactly as the local loop does, announces
itself with a liveliness token and then answers the world:

- ``stimuli``: (re)load the ORG state if the world sent one, then ``act``: speculation
  when due, on the world's snapshot fetched by a get on ``world/snapshot`` (once per
  iteration for all the vessels of the process: :class:`SnapshotCache`), with every
  alternate in a short-lived worker process (:mod:`services.worker`, the snapshot's
  arrays in a shared file written once per iteration), then the decision;
  answers on ``move`` with the decision's recorded fields, the speculation log entry and
  the ORG's new rule-base events;
- ``filtered``: ``learn`` from the filtered state; answers on ``learned`` (events, and
  for ``map+rules`` the rules learned fresh this iteration) and, when asked, publishes
  the ORG's state on ``knowledge``;
- ``rules``: learn the other vessels' rules in the order given; answers on ``learned``;
- ``control/stop`` from the launcher, or the world's ``done`` tick: exit; also when the
  world's liveliness token has been gone for ``world_grace_s`` (the world ended or died
  and did not come back; a router restart or a world restart is shorter).

Every message is checked before the ORG sees it: its schema (:func:`from_wire`), the run,
the sender (``world``), and what it refers to (:mod:`services.inbound`: cells of the
grid, an ORG state that builds and decides, rules that fit, a snapshot of this run's
grid and vessels). A rejected message is logged and published on the vessel's
``rejected`` key; the ORG is untouched. Answers echo the challenge of the message they
answer; a repeated message gets the same answer again.
"""

from __future__ import annotations

import logging
import queue
import time

import zenoh

from schemas import keys
from schemas.messages import (DecisionModel, EventMsg, FilteredMsg, KnowledgeMsg, LearnedMsg, MoveMsg, RulesMsg,
                              ScenarioReply, SnapshotReply, StimuliMsg, StopMsg, Tick, WireError, from_wire, to_wire)
from services import inbound, wire
from services.inbound import Invalid
from services.zenoh_config import put_options

__all__ = ["AgentService", "AgentProcess", "Frame", "SnapshotCache", "build_frame", "fetch_scenario"]

log = logging.getLogger("orgsearch.agent")

_MODELS = {"stimuli": StimuliMsg, "filtered": FilteredMsg, "rules": RulesMsg}


def _scenario_of(info: ScenarioReply):
    from schemas.scenario import Scenario

    return Scenario.model_validate(info.scenario)


def fetch_scenario(session, run: str, timeout_s: float = 300.0) -> ScenarioReply:
    """Ask the world for the run's scenario, retrying until a valid one answers."""
    end = time.monotonic() + timeout_s
    while True:
        for reply in session.get(keys.scenario(run), timeout=5.0):
            if reply.ok is not None:
                try:
                    info = from_wire(ScenarioReply, reply.ok.payload.to_bytes())
                    if info.run != run or info.sender != "world":
                        raise Invalid("spoofed", f"scenario from {info.sender!r} of run {info.run!r}")
                    inbound.guarded("scenario", _scenario_of, info)
                    return info
                except (WireError, Invalid) as e:
                    log.warning("bad scenario reply: %s", e)
        if time.monotonic() > end:
            raise TimeoutError(f"no world service answered for run {run!r} within {timeout_s:.0f} s")
        time.sleep(0.5)


class SnapshotCache:
    """The world's snapshot of one iteration, fetched once for all the vessels of a
    process: :meth:`get` returns the cached one if it is of the iteration asked for,
    else drops it and calls ``fetch`` (a vessel's own get, with its own errors: a fetch
    that fails caches nothing, so the next vessel asks again). :meth:`seen` drops it if
    the world's clock went back (a world resumed from an earlier checkpoint replays those
    iterations, possibly differently). ``gets`` counts the fetches, ``hits`` the
    snapshots served from the cache."""

    def __init__(self, vessels=()):
        self.iteration: int | None = None
        self.snapshot = None
        self.gets = 0
        self.hits = 0
        #: the vessels of the process: a get asks for what their alternates need
        self.vessels = list(vessels)

    def get(self, iteration: int, fetch):
        if self.snapshot is not None and self.iteration == iteration:
            self.hits += 1
            return self.snapshot
        self.iteration, self.snapshot = None, None  # one snapshot at a time
        self.gets += 1
        snap = fetch()
        self.iteration, self.snapshot = iteration, snap
        return snap

    def seen(self, iteration: int) -> None:
        if self.iteration is not None and iteration < self.iteration:
            self.iteration, self.snapshot = None, None


class Frame:
    """What the vessels of one process share: the scenario, the sharing mode, the
    world's frame (grid, table, vessel order), the speculation runner and the snapshot
    of the current iteration."""

    def __init__(self, sc, sharing: str, world, runner, vessels=()):
        self.sc, self.sharing, self.world, self.runner = sc, sharing, world, runner
        self.snapshots = SnapshotCache(vessels)

    def close(self) -> None:
        """Remove the runner's shared files (:mod:`services.worker`), logging what it did."""
        close = getattr(self.runner, "close", None)
        if close is None:
            return
        st = self.runner.stats()
        n = max(1, st["alternates"])
        log.info("speculation: %d snapshot get(s) (%d served from the process's cache), %d alternates in %d worker "
                 "process(es), %d bytes piped (%d per alternate), %d snapshot file(s) of %d bytes shared, table %d "
                 "bytes shared", self.snapshots.gets, self.snapshots.hits, st["alternates"],
                 st.get("workers_started", 0), st["piped_bytes"], st["piped_bytes"] // n, st["snapshots_shared"],
                 st["snapshot_bytes"], st["table_bytes"])
        close()


def build_frame(info: ScenarioReply, workers: str = "fork", tag: str = "", vessels=()) -> Frame:
    """``workers``: ``fork`` (forked workers, the grid's arrays in shared files named
    after ``tag``, default the run), ``spawn`` (``python -m services.worker``, the whole
    job on stdin) or ``inproc``; ``vessels``: the process's (its snapshot gets ask for
    what their alternates need, default every vessel of the run)."""
    from org_agent.speculation import in_process_runner
    from services.worker import fork_runner, spawn_runner
    from world.sonar import build_sonar
    from world.world import World

    sc = _scenario_of(info)
    table = build_sonar(sc)
    world = World(sc, table, sharing=info.sharing)  # the ORG's frame: grid, table, vessel order
    runner = {"fork": lambda: fork_runner(sc, table, tag=tag or info.run),
              "spawn": lambda: spawn_runner(sc),
              "inproc": lambda: in_process_runner(sc, table)}[workers]()
    return Frame(sc, info.sharing, world, runner, vessels or info.vessels)


class AgentService:
    """One vessel's part of an agent process: its ORG, its checks and answers. ``run``
    serves it alone (an :class:`AgentProcess` of one vessel)."""

    def __init__(self, session, run: str, vessel: str, workers: str = "fork", start_timeout_s: float = 300.0,
                 world_grace_s: float = 60.0, snapshot_timeout_s: float = 120.0, block_puts: bool = False):
        self.z = session
        self._put_kw = put_options(block_puts)  # the answers block on a full queue (one host)
        self.run_id = run
        self.vid = vessel
        self.workers = workers
        self.start_timeout_s = start_timeout_s
        self.world_grace_s = float(world_grace_s)
        self.snapshot_timeout_s = float(snapshot_timeout_s)
        self.agent = None
        self.rejected = 0
        self._out: list = []
        self._answered: dict = {}  # leaf -> (iteration, challenge, [(key, message)]) of the last answer

    def _build(self, info: ScenarioReply, frame: Frame | None = None) -> None:
        from org_agent.agent import VesselAgent
        from org_agent.factory import make_org

        if self.vid not in info.vessels:
            raise SystemExit(f"vessel {self.vid!r} is not in run {self.run_id!r} (vessels: {info.vessels})")
        f = frame or build_frame(info, self.workers, vessels=[self.vid])
        self.sc, self.sharing, self.world = f.sc, f.sharing, f.world
        self.snapshots = f.snapshots
        self.agent = VesselAgent(f.sc, f.world, self.vid, f.runner, f.sharing)
        self.reference_org = make_org(f.sc, f.world, self.vid)

    def _new_events(self) -> list[dict]:
        return self.agent.org.core.take_events()

    def _snapshot(self, iteration: int):
        """The world's snapshot of ``iteration``: the process's (:class:`SnapshotCache`)
        if a vessel of it fetched it already, else fetched (:meth:`_fetch_snapshot`)."""
        return self.snapshots.get(iteration, lambda: self._fetch_snapshot(iteration))

    def _fetch_snapshot(self, iteration: int):
        """The world's snapshot of ``iteration``, retried while no world answers (a
        router restart); TimeoutError if the world has moved on or never answers."""
        end = time.monotonic() + self.snapshot_timeout_s
        while time.monotonic() < end:
            sel = f"{keys.snapshot(self.run_id)}?iteration={iteration};vessels={','.join(self.snapshots.vessels)}"
            for reply in self.z.get(sel, timeout=10.0):
                if reply.ok is None:
                    raise TimeoutError(f"the world has no snapshot of iteration {iteration}")
                try:
                    data = reply.ok.payload.to_bytes()
                    msg = from_wire(SnapshotReply, data)
                    if msg.run != self.run_id or msg.sender != "world":
                        raise Invalid("spoofed", f"snapshot from {msg.sender!r} of run {msg.run!r}")
                    snap = inbound.snapshot(msg.snapshot, self.world, iteration, need=self.snapshots.vessels)
                    log.info("%s: snapshot of iteration %d fetched (%d bytes)", self.vid, iteration, len(data))
                    return snap
                except WireError as e:
                    self._reject(keys.snapshot(self.run_id), Invalid(e.kind, str(e)))
                except Invalid as e:
                    self._reject(keys.snapshot(self.run_id), e)
            time.sleep(0.2)
        raise TimeoutError(f"no snapshot of iteration {iteration} from the world")

    def _put(self, key: str, msg) -> None:
        self._out.append((key, msg))
        self.z.put(key, to_wire(msg), **self._put_kw)

    def _reject(self, key: str, r: Invalid) -> None:
        self.rejected += 1
        log.warning("%s: rejected %s: %s: %s", self.vid, key, r.reason, r.detail)
        try:
            self.z.put(keys.rejected(self.run_id, self.vid),
                       to_wire(EventMsg(run=self.run_id, sender=self.vid, iteration=0, event="rejected", vessel=self.vid,
                                        key=str(key)[:200], reason=r.reason, detail={"detail": r.detail[:300]})))
        except Exception as e:  # noqa: BLE001 - reporting must not fail the agent
            log.warning("%s: could not report a rejection: %s", self.vid, e)

    # -- handlers ----------------------------------------------------------------------
    def check(self, leaf: str, msg) -> None:
        """Raise Invalid unless ``msg`` (schema-valid) may reach the ORG."""
        if leaf == "stimuli":
            inbound.stimuli(msg, self.world)
            if msg.vessel.iteration != msg.iteration:
                raise Invalid("schema", f"stimuli of iteration {msg.iteration} for a vessel at {msg.vessel.iteration}")
            if msg.org_state is not None:
                inbound.org_state(self.sc, self.world, msg.org_state, self.vid, stim=wire.stimuli(msg),
                                  reference_org=self.reference_org)
        elif leaf == "rules":
            for r in msg.rules:
                if r.source == self.vid or r.source not in self.world.vessel_ids:
                    raise Invalid("schema", f"a rule from {r.source!r}")
            inbound.shared_rules([r.rule for r in msg.rules], self.reference_org)

    def on_stimuli(self, msg: StimuliMsg) -> None:
        org = self.agent.org
        self.snapshots.seen(msg.iteration)
        if msg.org_state is not None:
            org.load_state(msg.org_state)
            org.pending = None
            org.core.take_events()  # events before the world rolled back are void
            self._answered.clear()  # answers given before the world rolled back are void
            log.info("%s: ORG state of iteration %s loaded", self.vid, msg.org_state.get("iteration"))
        t0 = time.perf_counter()
        spec0 = self.agent.spec_wall_s
        try:
            d, entry = self.agent.act(wire.stimuli(msg), lambda: self._snapshot(msg.iteration))
        except TimeoutError as e:  # the world moved on (this answer would be stale anyway)
            log.warning("%s: %s; skipping iteration %d", self.vid, e, msg.iteration)
            return
        t = {"act_s": time.perf_counter() - t0, "speculation_s": self.agent.spec_wall_s - spec0}
        mv = d.move
        self._put(keys.move(self.run_id, self.vid),
                  MoveMsg(run=self.run_id, sender=self.vid, iteration=msg.iteration, velocity=mv.velocity,
                          sonar_depth_m=mv.sonar_depth_m, attention=mv.attention, decision=DecisionModel.of(d),
                          speculation=entry, events=self._new_events(), timing=t, challenge=msg.challenge))

    def _learned(self, msg, phase: str, fresh: list) -> None:
        if msg.want_state:
            self._put(keys.knowledge(self.run_id, self.vid),
                      KnowledgeMsg(run=self.run_id, sender=self.vid, iteration=msg.iteration,
                                   state=self.agent.org.to_state(), challenge=msg.challenge))
        self._put(keys.learned(self.run_id, self.vid),
                  LearnedMsg(run=self.run_id, sender=self.vid, iteration=msg.iteration, phase=phase,
                             events=self._new_events(), fresh_rules=fresh, rule_base=self.agent.org.rule_base(),
                             timing={"learn_s": self._t_learn}, challenge=msg.challenge))

    def on_filtered(self, msg: FilteredMsg) -> None:
        t0 = time.perf_counter()
        self.agent.learn(wire.vessel_state(msg.vessel))
        fresh = self.agent.org.fresh_rules() if self.sharing == "map+rules" else []
        self._t_learn = time.perf_counter() - t0
        self._learned(msg, "filtered", fresh)

    def on_rules(self, msg: RulesMsg) -> None:
        import itertools

        t0 = time.perf_counter()
        for source, group in itertools.groupby(msg.rules, key=lambda r: r.source):
            self.agent.org.learn_shared([r.rule for r in group], source, msg.iteration)
        self._t_learn = time.perf_counter() - t0
        self._learned(msg, "rules", [])

    def handle(self, leaf: str, data: bytes) -> None:
        """One message on a vessel key: checked, then answered (or the last answer to it
        repeated); a bad one is rejected with its reason, the ORG untouched."""
        key = keys.vessel_key(self.run_id, self.vid, leaf)
        try:
            msg = from_wire(_MODELS[leaf], data)
            if msg.run != self.run_id or msg.sender != "world":
                raise Invalid("spoofed", f"a {leaf} message from {msg.sender!r} of run {msg.run!r}")
            last = self._answered.get(leaf)
            # a repeat of what was answered: the same iteration, and for a message that
            # carries an ORG state the very same message (its challenge), which the world
            # resends while it waits; a world that rolled back sends its state afresh
            if last and last[0] == msg.iteration and (getattr(msg, "org_state", None) is None
                                                       or last[1] == msg.challenge):
                for k, m in last[2]:  # the world repeated itself: the same answer again
                    if m.challenge != msg.challenge:
                        m = m.model_copy(update={"challenge": msg.challenge})
                    self.z.put(k, to_wire(m), **self._put_kw)
                return
            inbound.guarded(leaf, self.check, leaf, msg)
        except WireError as e:
            self._reject(key, Invalid(e.kind, str(e)))
            return
        except Invalid as e:
            self._reject(key, e)
            return
        self._out = []
        try:
            getattr(self, f"on_{leaf}")(msg)
        except Exception as e:  # noqa: BLE001 - the agent lives on; the world coasts the vessel
            log.exception("%s: handling %s of iteration %d failed", self.vid, leaf, msg.iteration)
            self._reject(key, Invalid("error", f"{type(e).__name__}: {e}"))
            return
        if self._out:
            self._answered[leaf] = (msg.iteration, msg.challenge, self._out)

    def run(self) -> int:
        return AgentProcess(self.z, self.run_id, [self.vid], workers=self.workers,
                            start_timeout_s=self.start_timeout_s, world_grace_s=self.world_grace_s,
                            snapshot_timeout_s=self.snapshot_timeout_s, services={self.vid: self}).run()


class AgentProcess:
    """The process part: one session, one inbound queue, one speculation runner (fork
    server) for ``vessels``; each vessel's messages go to its own :class:`AgentService`.
    A stop, the run's end or the world gone for ``world_grace_s`` ends them all."""

    def __init__(self, session, run: str, vessels: list[str], workers: str = "fork", start_timeout_s: float = 300.0,
                 world_grace_s: float = 60.0, snapshot_timeout_s: float = 120.0, services: dict | None = None,
                 block_puts: bool = False):
        vessels = list(vessels)
        if not vessels or len(set(vessels)) != len(vessels):
            raise ValueError(f"an agent process hosts distinct vessels, not {vessels}")
        self.z, self.run_id, self.vessels, self.workers = session, run, vessels, workers
        self.start_timeout_s = start_timeout_s
        self.world_grace_s = float(world_grace_s)
        self.q = inbound.InboundQueue()
        self.services = services or {v: AgentService(session, run, v, workers=workers,
                                                     start_timeout_s=start_timeout_s, world_grace_s=world_grace_s,
                                                     snapshot_timeout_s=snapshot_timeout_s, block_puts=block_puts)
                                        for v in vessels}
        self.frame: Frame | None = None
        self._world_gone_at: float | None = None

    @property
    def tag(self) -> str:
        return ",".join(self.vessels)

    def _reject(self, key: str, r: Invalid) -> None:
        """A bad control message, reported on the first vessel's ``rejected`` key."""
        self.services[self.vessels[0]]._reject(key, r)

    # -- main loop ---------------------------------------------------------------------
    def _on_world_token(self, sample) -> None:
        self.q.put(("world", None, sample.kind == zenoh.SampleKind.PUT))

    def _control(self, leaf: str, data: bytes) -> bool:
        """Handle a stop or a tick; True if the agent should exit."""
        if leaf == "stop":
            try:
                msg = from_wire(StopMsg, data)
            except WireError as e:
                self._reject(keys.stop(self.run_id), Invalid(e.kind, str(e)))
                return False
            if msg.run != self.run_id or msg.sender != "launcher":
                self._reject(keys.stop(self.run_id), Invalid("spoofed", f"stop from {msg.sender!r}"))
                return False
            log.info("%s: stop (%s)", self.tag, msg.reason)
            return True
        try:
            t = from_wire(Tick, data)
        except WireError as e:
            self._reject(keys.tick(self.run_id), Invalid(e.kind, str(e)))
            return False
        if t.run == self.run_id and t.sender == "world" and t.phase == "done":
            log.info("%s: the run is done (%s)", self.tag, t.ended or "ended")
            return True
        return False

    def run(self) -> int:
        z, run = self.z, self.run_id

        def data(vid, leaf):
            def cb(s):
                b = s.payload.to_bytes()
                self.q.put_data((leaf, vid, b), len(b))
            return cb

        decl = [z.declare_subscriber(keys.vessel_key(run, vid, leaf), data(vid, leaf))
                for vid in self.vessels for leaf in _MODELS]
        decl.append(z.declare_subscriber(keys.stop(run),
                                         lambda s: self.q.put(("stop", None, s.payload.to_bytes()[:4096]))))
        decl.append(z.declare_subscriber(keys.tick(run), data(None, "tick")))
        tokens = []
        try:
            info = fetch_scenario(z, run, self.start_timeout_s)
            for vid in self.vessels:  # every vessel must be in the run before any is built
                if vid not in info.vessels:
                    raise SystemExit(f"vessel {vid!r} is not in run {run!r} (vessels: {info.vessels})")
            self.frame = build_frame(info, self.workers, vessels=self.vessels)
            for vid in self.vessels:
                self.services[vid]._build(info, self.frame)
            decl.append(z.liveliness().declare_subscriber(keys.world_alive(run), self._on_world_token, history=True))
            for vid in self.vessels:
                tokens.append(z.liveliness().declare_token(keys.alive(run, vid)))
                log.info("vessel %s of run %s ready", vid, run)
            self._world_gone_at = time.monotonic()  # until its token is seen
            while True:
                if self._world_gone_at is not None and time.monotonic() - self._world_gone_at > self.world_grace_s:
                    log.info("%s: the world has been gone for %.0f s; leaving", self.tag, self.world_grace_s)
                    return 0
                try:
                    leaf, vid, data = self.q.get(timeout=0.5)
                except queue.Empty:
                    continue
                if leaf == "world":
                    self._world_gone_at = None if data else time.monotonic()
                elif leaf in ("stop", "tick"):
                    if self._control(leaf, data):
                        return 0
                else:
                    self.services[vid].handle(leaf, data)
        finally:
            for t in tokens:
                t.undeclare()
            for d in decl:
                d.undeclare()
            if self.frame is not None:
                self.frame.close()
