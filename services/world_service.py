"""The world service: the grid, the sonar model, the P_ND maps, every vessel's physical
state and the lockstep clock (SPEC section 10).

One iteration, in exactly the order of :func:`services.runs.local.run_local`:

1. ``stimuli``: publish each live vessel's stimuli (with its stored ORG state when the
   agent has to reload it: after this service resumed from a checkpoint, or when a
   restarted agent rejoins) and wait for every live vessel's move, up to the deadline;
   a vessel whose liveliness token is gone coasts at once, a late one when the deadline
   passes (both recorded);
2. record the speculation log entries in vessel order; ``World.step`` with all moves;
3. ``filtered``: publish each vessel's filtered state and wait for what it learned (its
   rule-base events, for ``map+rules`` its fresh rules, and on checkpoint iterations its
   ORG state on the knowledge key);
4. ``rules`` (``map+rules``, only when some vessel learned a rule to share): relay the
   other vessels' fresh rules to each vessel in ``share_rules`` order and wait again;
5. record the iteration (``Recorder.rule_events`` per vessel, ``Recorder.iteration``) and
   every ``checkpoint_every`` iterations write ``checkpoint.msgpack`` (atomic rename):
   the world, the recorder's state and every ORG's state. A world service started on
   the same run folder and run id continues from it;
6. publish the iteration's :class:`schemas.messages.ViewFrame` on ``world/frame`` for
   viewers (the map a byte a cell, the vessels, the run-folder rows of the iteration),
   kept for the ``world/frames`` queryable.

The run ends at the horizon or earlier at ``run.until_p`` / ``run.until_iteration``
(:func:`services.runs.run_folder.stop_reason`, asked before each iteration exactly as the
local loop asks it); the last iteration's filtered phase then also collects every ORG's
state, and the ``done`` tick (with ``ended``) tells the agents to leave.

Every message on a vessel key is checked before it can touch anything: msgpack
(``codec``), the key's model (``schema``), the run id (``wrong-run``), the sender being
the key's vessel (``spoofed``), a vessel of the scenario (``unknown-vessel``), the
current iteration and phase and the challenge of the message it answers (``stale``),
one answer per vessel and phase (``duplicate``), for moves the physics (``impossible``:
a speed above ten steps per iteration, a sonar depth outside the volume) and the
decision's winners against the stimuli sent, and what refers to other data
(:mod:`services.inbound`: speculation entries, rule bases, shared rules and ORG states
built and checked). A rejected message is logged, published on the events key and
written to events.jsonl; nothing else changes. A stop is obeyed only from the launcher.

Faults: while the world's own link to the router is down (no router in
``session.info.routers_zid()``) the phase deadline is paused and nothing is resent; a
vessel whose token goes counts as gone only once the link has been up for
:data:`LIVE_GRACE_S` since (after a router restart every token is withdrawn and
declared again). The world declares its own token (``world/alive``); agents leave when
it has been gone for long.

Across hosts (a router a host, linked; docs/deploy.md) a cut between the world's host and
another one leaves the world's own link up, but the other host's router token
(``orgsearch/router/<zid>/alive``, :mod:`services.router`) goes together with the tokens
of the vessels behind it. While such a router is missing (at most ``router_grace_s``)
those vessels do not count as gone and the phase deadline pauses while the world waits
for one of them, as for a lost link of its own; when the router is back, their tokens
come back, the world sends its message again and the run goes on as an uninterrupted one
(``router_lost`` / ``router_restored`` in events.jsonl). A router missing longer than
``router_grace_s`` is given up (``router_given_up``): its vessels coast, and rejoin when
they come back.
"""

from __future__ import annotations

import logging
import math
import os
import queue
import secrets
import time
from pathlib import Path

import numpy as np

from schemas import keys
from schemas.codec import decode, encode
from schemas.messages import (VIEW_ROWS, EventMsg, FilteredMsg, KnowledgeMsg, LearnedMsg, MoveMsg, RulesMsg,
                              ScenarioReply, SharedRule, SnapshotReply, StimuliMsg, StopMsg, Tick, ViewFrame,
                              VesselStateModel, WireError, from_wire, to_wire)
from services import inbound, wire
from services.inbound import Invalid
from services.runs.run_folder import (Recorder, quantize_map, scenario_area, standard_json, stop_reason,
                                      winner_properties)
from services.zenoh_config import put_options
from world.physics import InvalidMove
from world.sonar import build_sonar
from world.world import World, WorldSnapshot

__all__ = ["WorldService", "CHECKPOINT", "load_checkpoint", "ROUTER_GRACE_S"]

log = logging.getLogger("orgsearch.world")

CHECKPOINT = "checkpoint.msgpack"
#: seconds before a phase's message is repeated to a vessel that has not answered
RESEND_S = 1.0
#: ... doubling each time up to this (services.world_service.WorldService._collect)
RESEND_MAX_S = 8.0
#: seconds a vessel's token must stay gone, with the world's link up, before it coasts
LIVE_GRACE_S = 2.0
#: seconds the clock waits, by default, for another host's router that went missing
ROUTER_GRACE_S = 60.0
#: the world's answers: leaf -> model
_INBOUND = {"move": MoveMsg, "learned": LearnedMsg, "knowledge": KnowledgeMsg}

Rejected = Invalid


def load_checkpoint(out_dir, run: str) -> dict | None:
    p = Path(out_dir) / CHECKPOINT
    if not p.exists():
        return None
    ck = decode(p.read_bytes())
    return ck if ck.get("run") == run else None


class WorldService:
    def __init__(self, session, run: str, scenario, out_dir, sharing: str = "map", deadline_s: float = 60.0,
                 checkpoint_every: int = 10, start_timeout_s: float = 120.0, plots: bool = True, fresh: bool = False,
                 pace_s: float = 0.0, router_grace_s: float = ROUTER_GRACE_S, block_puts: bool = False):
        self.z = session
        # the protocol's puts block on a full queue (one host: services.zenoh_config)
        self._put_kw = put_options(block_puts)
        self.run_id = run
        self.sc = scenario
        self.out = Path(out_dir)
        self.sharing = sharing
        self.deadline_s = float(deadline_s)
        self.checkpoint_every = int(checkpoint_every)
        self.start_timeout_s = float(start_timeout_s)
        self.plots = plots
        self.pace_s = float(pace_s)  # minimum wall time of an iteration (demos, tests)
        self.router_grace_s = float(router_grace_s)
        if not self.router_grace_s >= 0:
            raise ValueError(f"router grace must be at least 0 s, got {router_grace_s}")
        self.n_iter = scenario.run.iterations
        self.q = inbound.InboundQueue()
        self.table = build_sonar(scenario)
        self.world = World(scenario, self.table, sharing=sharing)
        self.world.reset(scenario.run.seed)
        self.ids = list(self.world.vessel_ids)
        self.live: set[str] = set()
        self.suspect: dict[str, float] = {}  # vessel -> when its token went (not yet gone)
        self.link_up = True
        self.link_back = 0.0  # monotonic time the link last came back
        self.routers_missing: dict[str, float] = {}  # another host's router -> when its token went
        self.routers_back = 0.0  # monotonic time the last missing router came back
        self._challenges: dict[str, str] = {}  # vessel -> challenge of the phase message it answers
        self._stims: dict = {}  # vessel -> the stimuli of this iteration
        self._ref_org = None
        self._accepted: dict[str, bytes] = {}  # key -> the last answer accepted on it
        self.seen: set[str] = set()
        self.unsynced: set[str] = set()
        self.stored: dict[str, dict] = {}  # vessel -> Org.to_state() last received
        self.rule_bases: dict[str, list] = {}  # vessel -> Org.rule_base() last received
        self.wall_before = 0.0
        self.timing = {"messaging_s": 0.0, "speculation_s": 0.0, "world_compute_s": 0.0, "agent_compute_s": 0.0,
                       "rounds": 0, "rejected": 0, "link_down_s": 0.0, "router_lost_s": 0.0, "snapshot_queries": 0,
                       "snapshot_bytes": 0, "resent": 0}
        self.out.mkdir(parents=True, exist_ok=True)
        ck = None if fresh else load_checkpoint(self.out, run)
        if ck is not None:
            self._resume(ck)
        else:
            self.rec = Recorder(scenario, self.world, self.out, planner="org", sharing=sharing)
        self.rec.pending = {name: [] for name in VIEW_ROWS}  # the rows each iteration's ViewFrame carries
        self._frames: list[tuple[int, bytes]] = []  # (iteration, ViewFrame) published so far, for world/frames
        self._phase: tuple | None = None  # (phase, iteration, leaves awaited)
        #: (iteration, the speculation snapshot served, its encodings by the vessels asked for)
        self._snap: tuple = (-1, None, {})
        self._area = scenario_area(scenario)  # what each winner's EDGE is measured from
        self._claims = (scenario.org.claim_nearer, scenario.org.claim_ahead_steps)  # how winners were claimed
        sd = scenario.model_dump(mode="json")
        self._scenario_reply = to_wire(ScenarioReply(run=run, sender="world", iteration=self.world.iteration,
                                                     scenario=sd, sharing=sharing, seed=scenario.run.seed,
                                                     iterations=self.n_iter, vessels=self.ids,
                                                     checkpoint_every=self.checkpoint_every))

    # -- zenoh plumbing ----------------------------------------------------------------
    def _declare(self):
        z, run = self.z, self.run_id
        decl = []
        for leaf in _INBOUND:
            decl.append(z.declare_subscriber(
                keys.all_vessels(run, leaf),
                self._on_sample))
        decl.append(z.liveliness().declare_subscriber(
            keys.all_vessels(run, "alive"), lambda s: self.q.put(("live", str(s.key_expr), s.kind)), history=True))
        decl.append(z.liveliness().declare_subscriber(
            keys.ROUTERS_ALIVE, lambda s: self.q.put(("router", str(s.key_expr), s.kind)), history=True))
        decl.append(z.declare_subscriber(keys.stop(run), lambda s: self.q.put(("stop", str(s.key_expr),
                                                                                 s.payload.to_bytes()[:4096]))))
        decl.append(z.declare_queryable(keys.snapshot(run), self._on_snapshot_query))
        decl.append(z.declare_queryable(keys.scenario(run), self._on_scenario_query))
        decl.append(z.declare_queryable(keys.frames(run), self._on_frames_query))
        decl.append(z.liveliness().declare_token(keys.world_alive(run)))
        return decl

    def _on_sample(self, s) -> None:
        data = s.payload.to_bytes()
        self.q.put_data(("msg", str(s.key_expr), data), len(data))

    def _on_scenario_query(self, query):
        try:
            query.reply(keys.scenario(self.run_id), self._scenario_reply)
        except Exception as e:  # noqa: BLE001 - a query must never take the world down
            log.warning("scenario query: %s", e)

    def _on_frames_query(self, query):
        """A viewer joins: every frame from iteration ``since`` (default 0) on, one reply each."""
        try:
            since = query.parameters.get("since")
            try:
                since = int(str(since)[:12]) if since is not None else 0
            except ValueError:
                query.reply_err(f"since must be an iteration number, got {str(since)[:20]!r}".encode())
                return
            for it, data in list(self._frames):
                if it >= since:
                    query.reply(keys.frames(self.run_id), data)
        except Exception as e:  # noqa: BLE001 - a query must never take the world down
            log.warning("frames query: %s", e)

    def _publish_frame(self) -> None:
        """This iteration's ViewFrame on ``world/frame`` (kept for ``world/frames``)."""
        w, rec = self.world, self.rec
        p = rec.maps[-1] if rec.maps else quantize_map(w.p_global)
        msg = ViewFrame(run=self.run_id, sender="world", iteration=w.iteration, mean_p=min(1.0, max(0.0, w.mean_p())),
                        shape=w.grid.shape, p=p, vessels={v: VesselStateModel.of(w.vessels[v]) for v in self.ids},
                        rows=rec.take_rows(), ended=rec.stop_reason())
        self._frames.append((w.iteration, self._put(keys.frame(self.run_id), msg, protocol=False)))

    def _on_snapshot_query(self, query):
        """``world/snapshot?iteration=N;vessels=v0,v1``: what speculation alternates of those
        vessels (default: every vessel) replay the world from (World.speculation_snapshot):
        the shared arrays, and under sharing ``none`` those vessels' own maps. Encoded on
        the first get of a set of vessels, then served from the encoding."""
        try:
            it, src, encoded = self._snap  # one reference: the world's thread replaces it whole
            want = query.parameters.get("iteration")
            if src is None or (want is not None and str(want)[:20] != str(it)):
                query.reply_err(f"the world is at iteration {it}, not {str(want)[:20]}".encode())
                return
            asked = query.parameters.get("vessels")
            vessels = self.ids if asked is None else [v for v in str(asked)[:65536].split(",") if v]
            unknown = [v for v in vessels if v not in self.ids]
            if unknown or not vessels:
                query.reply_err(f"no vessel {unknown[0][:40]!r} in run {self.run_id}".encode() if unknown
                                else b"vessels: an empty list")
                return
            key = tuple(sorted(set(vessels))) if self.sharing == "none" else ()
            data = encoded.get(key)
            if data is None:
                data = encoded[key] = to_wire(SnapshotReply(run=self.run_id, sender="world", iteration=it,
                                                            snapshot=src.for_vessels(key).to_dict()))
            query.reply(keys.snapshot(self.run_id), data)
            self.timing["snapshot_queries"] += 1  # only the queries' thread writes these two
            self.timing["snapshot_bytes"] += len(data)
        except Exception as e:  # noqa: BLE001
            log.warning("snapshot query: %s", e)

    def _set_snapshot(self):
        """The state the snapshot gets of this iteration are served from: copied here, in the
        world's own thread, at a point where no phase is changing it."""
        s = self.world.speculation_snapshot()
        self._snap = (s.iteration, s, {})

    def _put(self, key: str, msg, protocol: bool = True) -> bytes:
        """Publish ``msg``; returns its bytes. A message of the protocol goes with the
        run's put options (``block_puts``); a view frame may always be dropped."""
        data = to_wire(msg)
        self.z.put(key, data, **(self._put_kw if protocol else {}))
        return data

    def _event(self, event: str, vessel=None, key=None, reason=None, **detail) -> None:
        it = self.world.iteration
        row = {"iteration": it, "event": event}
        for k, v in (("vessel", vessel), ("key", key), ("reason", reason)):
            if v is not None:
                row[k] = v
        if detail:
            row["detail"] = detail
        self.rec.event(row)
        self._put(keys.events(self.run_id), EventMsg(run=self.run_id, sender="world", iteration=it, event=event,
                                                     vessel=vessel, key=key, reason=reason, detail=detail))

    def _tick(self, phase: str, live, ended: str | None = None) -> None:
        self._put(keys.tick(self.run_id), Tick(run=self.run_id, sender="world", iteration=self.world.iteration,
                                               phase=phase, live=list(live), deadline_s=self.deadline_s,
                                               mean_p=min(1.0, max(0.0, self.world.mean_p())), ended=ended))

    # -- liveliness --------------------------------------------------------------------
    def _on_live(self, key: str, kind) -> str | None:
        parsed = keys.parse_vessel_key(key)
        if parsed is None or parsed[0] != self.run_id or parsed[1] not in self.ids:
            return None
        vid = parsed[1]
        import zenoh

        if kind == zenoh.SampleKind.PUT:
            if self.suspect.pop(vid, None) is not None:
                return vid  # back before it counted as gone (a router blip): nothing changed
            if vid not in self.live:
                self.live.add(vid)
                if vid in self.seen:
                    self.unsynced.add(vid)
                    self._event("vessel_rejoined", vessel=vid)
                    log.info("vessel %s rejoined at iteration %d", vid, self.world.iteration)
                self.seen.add(vid)
        elif vid in self.live and vid not in self.suspect:
            self.suspect[vid] = time.monotonic()
        return vid

    def _on_router(self, key: str, kind) -> None:
        """Another host's router token came or went (the world's own router is its link)."""
        import zenoh

        zid = keys.parse_router_key(key)
        if zid is None:
            return
        now = time.monotonic()
        if kind == zenoh.SampleKind.PUT:
            went = self.routers_missing.pop(zid, None)
            if went is not None:
                self.routers_back = now
                log.warning("router %s back after %.1f s at iteration %d", zid, now - went, self.world.iteration)
                self._event("router_restored", key=key, router=zid, after_s=round(now - went, 1))
            return
        try:
            own = {str(z) for z in self.z.info.routers_zid()}
        except Exception:  # noqa: BLE001 - a closing session
            own = set()
        if not own or zid in own or zid in self.routers_missing:
            return  # the world's own router, or its own link went: the link pause covers it
        self.routers_missing[zid] = now
        log.warning("router %s lost at iteration %d: the vessels behind it wait (up to %.0f s)", zid,
                    self.world.iteration, self.router_grace_s)
        self._event("router_lost", key=key, router=zid)

    def _routers_lost(self) -> bool:
        """Is a router of another host missing (within its grace)? Gives up the ones
        missing longer than ``router_grace_s``."""
        if not self.routers_missing:
            return False
        now = time.monotonic()
        for zid, t in sorted(self.routers_missing.items()):
            if now - t >= self.router_grace_s:
                del self.routers_missing[zid]
                log.warning("router %s missing %.0f s: given up, the vessels behind it coast", zid, now - t)
                self._event("router_given_up", key=keys.router_alive(zid), router=zid, after_s=round(now - t, 1))
        return bool(self.routers_missing)

    def _check_link(self) -> bool:
        """Is the world's own link to a router up? Records the transitions."""
        try:
            up = bool(list(self.z.info.routers_zid()))
        except Exception:  # noqa: BLE001 - a closing session
            up = False
        if up != self.link_up:
            self.link_up = up
            if up:
                self.link_back = time.monotonic()
                log.warning("link to the router restored at iteration %d", self.world.iteration)
                self._event("link_restored")
            else:
                log.warning("link to the router lost at iteration %d: the clock pauses", self.world.iteration)
                self.rec.event({"iteration": self.world.iteration, "event": "link_lost"})
        return up

    def _confirm_gone(self) -> set[str]:
        """Vessels whose token has stayed gone LIVE_GRACE_S with the link up and no
        other host's router missing: they coast."""
        if not self.suspect or not self._check_link() or self._routers_lost():
            return set()
        now = time.monotonic()
        gone = {v for v, t in self.suspect.items()
                if now - max(t, self.link_back, self.routers_back) >= LIVE_GRACE_S}
        for vid in sorted(gone):
            del self.suspect[vid]
            self.live.discard(vid)
            self._event("vessel_gone", vessel=vid)
            log.warning("vessel %s gone at iteration %d: it coasts", vid, self.world.iteration)
        return gone

    # -- validation --------------------------------------------------------------------
    def _validate(self, key: str, payload: bytes):
        """(leaf, vessel, message) of an acceptable answer, else raise Rejected (for
        anything at all that is wrong with it: no other exception leaves)."""
        return inbound.guarded("message", self._validate_inner, key, payload)

    def _validate_inner(self, key: str, payload: bytes):
        parsed = keys.parse_vessel_key(key)
        if parsed is None or parsed[2] not in _INBOUND:
            raise Rejected("unexpected-key", key)
        run, vid, leaf = parsed
        try:
            msg = from_wire(_INBOUND[leaf], payload)
        except WireError as e:
            raise Rejected(e.kind, str(e)) from None
        if msg.run != self.run_id or run != self.run_id:
            raise Rejected("wrong-run", f"run {msg.run!r}, this is {self.run_id!r}")
        if vid not in self.ids:
            raise Rejected("unknown-vessel", f"no vessel {vid!r} in this run")
        if msg.sender != vid:
            raise Rejected("spoofed", f"sender {msg.sender!r} on the key of vessel {vid!r}")
        phase = self._phase
        expected_leaves = phase[2] if phase else ()
        if phase is None or msg.iteration != phase[1] or leaf not in expected_leaves:
            raise Rejected("stale", f"{leaf} for iteration {msg.iteration}; the world waits for "
                                    f"{'/'.join(expected_leaves) or 'nothing'} of iteration "
                                    f"{phase[1] if phase else '-'}")
        if leaf == "learned" and msg.phase != phase[0]:
            raise Rejected("stale", f"learned for phase {msg.phase}, the world is in phase {phase[0]}")
        if msg.challenge != self._challenges.get(vid):
            raise Rejected("stale", f"{leaf} does not answer the world's current message to {vid} (challenge)")
        if leaf == "move":
            self._check_move(vid, msg)
        elif leaf == "knowledge":
            self._check_state(vid, msg.state)
        elif leaf == "learned":
            inbound.shared_rules(msg.fresh_rules, self._reference_org())
            inbound.rule_base(msg.rule_base)
            inbound.record_json(msg.events, "rule-base events")
        return leaf, vid, msg

    def _reference_org(self):
        if self._ref_org is None:
            from org_agent.factory import make_org

            self._ref_org = make_org(self.sc, self.world, self.ids[0])
        return self._ref_org

    def _check_move(self, vid: str, msg: MoveMsg) -> None:
        mv = wire.move(msg)
        try:
            mv.validate()
        except InvalidMove as e:
            raise Rejected("impossible", str(e)) from None
        step = self.sc.physics.step_m
        speed = math.hypot(*mv.velocity)
        if speed > 10.0 * step:
            raise Rejected("impossible", f"requested {speed:.1f} m per iteration, the vessel makes {step:.1f}")
        if not 0.0 <= mv.sonar_depth_m <= self.sc.grid.size_m[2]:
            raise Rejected("impossible", f"sonar depth {mv.sonar_depth_m} m outside the volume")
        if not 1 <= mv.attention <= 10000:
            raise Rejected("impossible", f"attention width {mv.attention}")
        w = msg.decision.winners
        if w.size and (w.min() < 0 or w.max() >= self.world.grid.n):
            raise Rejected("schema", "decision winners are not cells of the grid")
        stim = self._stims.get(vid)
        if w.size and (stim is None or not np.isin(w, stim.idx).all()):
            raise Rejected("schema", "decision winners are not among the stimuli the world sent")
        if stim is not None and msg.decision.n_sensed > stim.n:
            raise Rejected("schema", f"decision sensed {msg.decision.n_sensed} of {stim.n} stimuli")
        if msg.speculation is not None:
            inbound.speculation_entry(msg.speculation, vid, msg.iteration)
        inbound.record_json(msg.events, "rule-base events")
        inbound.record_json(msg.decision.model_dump(), "decision")

    def _check_state(self, vid: str, state: dict) -> None:
        inbound.org_state(self.sc, self.world, state, vid, reference_org=self._reference_org())

    def _check_stop(self, data: bytes) -> bool:
        """Is this a stop to obey (a StopMsg of this run from the launcher)? Else rejected."""
        key = keys.stop(self.run_id)
        try:
            msg = from_wire(StopMsg, data)
        except WireError as e:
            self._reject(key, Rejected(e.kind, str(e)))
            return False
        if msg.run != self.run_id or msg.sender != "launcher":
            self._reject(key, Rejected("spoofed", f"stop from {msg.sender!r} of run {msg.run!r}"))
            return False
        return True

    def _reject(self, key: str, r: Rejected) -> None:
        self.timing["rejected"] += 1
        parsed = keys.parse_vessel_key(key)
        log.warning("rejected %s: %s: %s", key, r.reason, r.detail)
        self._event("rejected", vessel=parsed[1] if parsed else None, key=key, reason=r.reason, detail=r.detail)

    # -- one phase ---------------------------------------------------------------------
    def _collect(self, phase: str, targets: list[str], leaves: tuple[str, ...], sent: dict) -> dict:
        """Wait until every target vessel still live has sent each of ``leaves`` for
        this phase, or the deadline; returns {(leaf, vessel): message}. What the phase
        sent a vessel (``sent``: vessel -> (key, payload)) is sent again after
        ``RESEND_S`` while it has not answered, then after twice as long each time, up to
        ``RESEND_MAX_S``: a put can reach the router before a just-joined agent's
        subscription has reached this session, and is then lost, or a send queue
        overflows (services.zenoh_config); a live vessel that is only busy (a speculation)
        needs no copy a second.
        Agents answer a repeated message with their first answer, so results do not
        depend on it; an identical repeated answer is ignored. A vessel whose token is
        gone is not sent to (no one hears it) until the token is back, then at once."""
        import zenoh

        self._phase = (phase, self.world.iteration, leaves)
        got: dict = {}
        payloads: dict = {}
        end = time.monotonic() + self.deadline_s
        interval = RESEND_S
        resend = time.monotonic() + interval
        waiting = {(leaf, v) for v in targets for leaf in leaves}
        last = time.monotonic()
        try:
            while waiting:
                now = time.monotonic()
                if not self._check_link():  # the clock pauses while the world is cut off
                    end += now - last
                    resend = now + 0.05
                    self.timing["link_down_s"] += now - last
                elif self.suspect and self._routers_lost() and any(v in self.suspect for _, v in waiting):
                    end += now - last  # ... and while a vessel it waits for is behind a lost router
                    self.timing["router_lost_s"] += now - last
                last = now
                left = end - now
                if left <= 0:
                    break
                gone = self._confirm_gone()
                if gone:
                    waiting = {w for w in waiting if w[1] not in gone}
                    continue
                if now >= resend:
                    for vid in sorted({v for _, v in waiting}):
                        if vid in sent and vid in self.live and vid not in self.suspect:  # a gone token: no one hears
                            self.z.put(*sent[vid], **self._put_kw)
                            self.timing["resent"] += 1
                    interval = min(2.0 * interval, RESEND_MAX_S)
                    resend = now + interval
                try:
                    item = self.q.get(timeout=min(left, 0.1))
                except queue.Empty:
                    continue
                kind, key, data = item
                if kind == "live":
                    if self._on_live(key, data) in self.live and data == zenoh.SampleKind.PUT:
                        resend = min(resend, now + 0.05)  # back (a cut link healed): send it again now
                        interval = RESEND_S
                    continue
                if kind == "router":
                    self._on_router(key, data)
                    continue
                if kind == "stop":
                    if self._check_stop(data):
                        raise KeyboardInterrupt("stop message")
                    continue
                if payloads.get(key) == data or self._accepted.get(key) == data:
                    continue  # the same answer again (to a repeated message)
                try:
                    leaf, vid, msg = self._validate(key, data)
                    if (leaf, vid) in got:
                        raise Rejected("duplicate", f"second {leaf} of vessel {vid} for iteration {msg.iteration}")
                    if vid not in targets:
                        raise Rejected("stale", f"vessel {vid} was not asked in this phase")
                except Rejected as r:
                    self._reject(key, r)
                    continue
                got[(leaf, vid)] = msg
                payloads[key] = self._accepted[key] = data
                waiting.discard((leaf, vid))
        finally:
            self._phase = None
        for leaf, vid in sorted(waiting):
            if vid in self.live:
                self._event("late", vessel=vid, reason=f"no {leaf} within {self.deadline_s} s")
        return got

    def _drain(self) -> None:
        """Handle what arrived between phases (liveliness, stray messages)."""
        while True:
            try:
                kind, key, data = self.q.get_nowait()
            except queue.Empty:
                return
            if kind == "live":
                self._on_live(key, data)
            elif kind == "router":
                self._on_router(key, data)
            elif kind == "stop":
                if self._check_stop(data):
                    raise KeyboardInterrupt("stop message")
            elif self._accepted.get(key) != data:  # not a late repeat of an accepted answer
                try:
                    self._validate(key, data)
                except Rejected as r:
                    self._reject(key, r)
        self._confirm_gone()

    def _wait_for_vessels(self, timeout: float) -> None:
        end = time.monotonic() + timeout
        while set(self.ids) - self.live and time.monotonic() < end:
            try:
                kind, key, data = self.q.get(timeout=0.2)
            except queue.Empty:
                continue
            if kind == "live":
                self._on_live(key, data)
            elif kind == "router":
                self._on_router(key, data)
            elif kind == "stop" and self._check_stop(data):
                raise KeyboardInterrupt("stop message")
        self.suspect.clear()
        for vid in self.ids:
            if vid not in self.live:
                self._event("vessel_gone", vessel=vid, reason="never joined")
                log.warning("vessel %s did not join within %.0f s: it coasts", vid, timeout)

    # -- the run -----------------------------------------------------------------------
    def run(self) -> dict:
        t0 = self._t_run = time.perf_counter()
        decl = self._declare()
        try:
            self._set_snapshot()
            self._wait_for_vessels(self.start_timeout_s if not self.unsynced else min(self.start_timeout_s, 10.0))
            self._publish_frame()
            while self.rec.stop_reason() is None:  # the horizon, or run.until_p / run.until_iteration
                self._iteration()
            wall = self.wall_before + (time.perf_counter() - t0)
            return self._finish(wall)
        finally:
            for d in decl:
                d.undeclare()

    def _iteration(self) -> None:
        w, run = self.world, self.run_id
        tw = time.perf_counter()
        self._drain()
        i = w.iteration
        self._set_snapshot()
        targets = [v for v in self.ids if v in self.live]
        self._tick("stimuli", targets)
        stims, sent = {}, {}
        self._stims = stims
        for vid in targets:
            state = self.stored.get(vid) if vid in self.unsynced else None
            stims[vid] = w.sense(vid)
            k = keys.stimuli(run, vid)
            sent[vid] = (k, self._put(k, StimuliMsg.of(run, stims[vid], state, self._challenge(vid))))
            self.unsynced.discard(vid)
        t_pub = time.perf_counter()
        got = self._collect("stimuli", targets, ("move",), sent)
        t_got = time.perf_counter()
        replies = {vid: got[("move", vid)] for vid in self.ids if ("move", vid) in got}
        moves = {vid: wire.move(m) for vid, m in replies.items()}
        decisions = {vid: wire.decision(m.decision, moves[vid], i) for vid, m in replies.items()}
        events = {vid: list(m.events) for vid, m in replies.items()}
        sensed = {vid: winner_properties(stims[vid], decisions[vid].winners, decisions[vid].prob_scale, self._area,
                                         *self._claims) for vid in decisions}
        spec_s = [float(m.timing.get("speculation_s", 0.0)) for m in replies.values()]
        agent_s = [float(m.timing.get("act_s", 0.0)) for m in replies.values()]
        for vid in self.ids:
            if vid in replies and replies[vid].speculation is not None:
                self.rec.speculation(replies[vid].speculation)
        coasted = {vid for vid in self.ids if vid not in moves}
        states = w.step(moves)
        j = w.iteration
        self._set_snapshot()
        last = stop_reason(self.sc.run, j, w.mean_p()) is not None  # the run ends after this iteration
        want = j % self.checkpoint_every == 0 or last
        t_step = time.perf_counter()
        # filtered -> learned
        targets = [v for v in self.ids if v in self.live]
        self._tick("filtered", targets)
        sent = {}
        for vid in targets:
            k = keys.filtered(run, vid)
            sent[vid] = (k, self._put(k, FilteredMsg(run=run, sender="world", iteration=j, vessel=_vs(states[vid]),
                                                     want_state=want, challenge=self._challenge(vid))))
        leaves = ("learned", "knowledge") if want else ("learned",)
        got = self._collect("filtered", targets, leaves, sent)
        t_learned = time.perf_counter()
        learn_s = [float(m.timing.get("learn_s", 0.0)) for (leaf, _), m in got.items() if leaf == "learned"]
        fresh = {}
        for (leaf, vid), m in got.items():
            if leaf == "learned":
                events.setdefault(vid, []).extend(m.events)
                fresh[vid] = m.fresh_rules
                self.rule_bases[vid] = m.rule_base
            else:
                self.stored[vid] = m.state
        if self.sharing == "map+rules" and any(fresh.values()):
            self._relay_rules(j, fresh, events, want)
        t_rules = time.perf_counter()
        for vid in self.ids:
            self.rec.rule_events(vid, events.get(vid, []))
            if vid in self.rule_bases:
                self.rec.rulebase(vid, j, self.rule_bases[vid])
        self.rec.iteration(j, states, moves, decisions, coasted, sensed=sensed)
        if j % self.checkpoint_every == 0 and not last:
            self._checkpoint()
        self._publish_frame()
        t_end = time.perf_counter()
        if self.pace_s > t_end - tw:
            time.sleep(self.pace_s - (t_end - tw))
        # where the wall time went: the two answer rounds are messaging plus the slowest
        # agent's work; the rest is the world's own
        a_max = max(agent_s, default=0.0)
        l_max = max(learn_s, default=0.0)
        self.timing["rounds"] += 1
        self.timing["speculation_s"] += max(spec_s, default=0.0)
        self.timing["agent_compute_s"] += a_max + l_max
        self.timing["messaging_s"] += max(0.0, (t_got - t_pub) - a_max) + max(0.0, (t_learned - t_step) - l_max) \
            + (t_rules - t_learned)
        self.timing["world_compute_s"] += (t_pub - tw) + (t_step - t_got) + (t_end - t_rules)

    def _relay_rules(self, j: int, fresh: dict, events: dict, want: bool) -> None:
        """``map+rules``: each vessel learns the others' fresh rules (share_rules order)."""
        run = self.run_id
        targets = [v for v in self.ids if v in self.live]
        self._tick("rules", targets)
        sent = {}
        for vid in targets:
            rules = [SharedRule(source=o, rule=r) for o in sorted(self.ids) if o != vid for r in fresh.get(o, [])]
            k = keys.rules(run, vid)
            sent[vid] = (k, self._put(k, RulesMsg(run=run, sender="world", iteration=j, rules=rules,
                                                  want_state=want, challenge=self._challenge(vid))))
        got = self._collect("rules", targets, ("learned", "knowledge") if want else ("learned",), sent)
        for (leaf, vid), m in got.items():
            if leaf == "learned":
                events.setdefault(vid, []).extend(m.events)
                self.rule_bases[vid] = m.rule_base
            else:
                self.stored[vid] = m.state

    def _challenge(self, vid: str) -> str:
        """A fresh challenge for this phase's message to ``vid`` (not from the run's
        seeded generators: it never touches a result)."""
        c = self._challenges[vid] = secrets.token_hex(8)
        return c

    # -- checkpoint and end ------------------------------------------------------------
    def _checkpoint(self) -> None:
        j = self.world.iteration
        self._event("checkpoint")
        ck = {"run": self.run_id, "iteration": j, "world": self.world.snapshot().to_dict(),
              "recorder": self.rec.to_state(), "stored": self.stored, "rule_bases": self.rule_bases,
              "sharing": self.sharing,
              "wall_s": self.wall_before + (time.perf_counter() - self._t_run), "timing": self.timing}
        tmp = self.out / (CHECKPOINT + ".tmp")
        with open(tmp, "wb") as f:
            f.write(encode(ck))
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, self.out / CHECKPOINT)
        log.info("checkpoint at iteration %d", j)

    def _resume(self, ck: dict) -> None:
        self.world.restore(WorldSnapshot.from_dict(ck["world"]))
        self.rec = Recorder.resume(self.sc, self.world, self.out, ck["recorder"], planner="org",
                                   sharing=self.sharing)
        self.stored = dict(ck["stored"])
        self.rule_bases = dict(ck["rule_bases"])
        self.wall_before = float(ck["wall_s"])
        self.timing.update(ck.get("timing", {}))
        self.unsynced = set(self.ids)  # every agent reloads its state at the checkpoint
        self._event("resumed")
        log.info("resumed from the checkpoint at iteration %d", ck["iteration"])

    def _finish(self, wall: float) -> dict:
        from org_agent.factory import org_from_state

        rulebases = {vid: org_from_state(self.sc, self.world, self.stored[vid]).rule_base()
                     for vid in self.ids if vid in self.stored}
        extra = {}
        if wall > 0:
            extra["speculation_wall_share"] = self.timing["speculation_s"] / wall
        self._tick("done", [v for v in self.ids if v in self.live], ended=self.rec.stop_reason())
        summary = self.rec.finish(wall, rulebases, extra=extra, plots=self.plots)
        it = max(1, self.timing["rounds"])
        t = dict(self.timing, dropped=self.q.dropped, wall_s=wall, iterations=self.world.iteration, vessels=len(self.ids),
                 per_iteration_s=wall / it, messaging_share=self.timing["messaging_s"] / wall if wall else 0.0,
                 speculation_share=self.timing["speculation_s"] / wall if wall else 0.0)
        (self.out / "timing.json").write_text(standard_json(t, indent=1))
        return summary


def _vs(st):
    from schemas.messages import VesselStateModel

    return VesselStateModel.of(st)

