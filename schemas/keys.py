"""Every Zenoh key expression of a run, with the model its payload carries.

All keys live under ``org/<run>/``; ``<id>`` is a vessel id of the scenario. Payloads
are msgpack-encoded models of :mod:`schemas.messages` (:func:`schemas.messages.to_wire`).

===============================  ==================  ==================  ===========================
key                              from -> to          model               when
===============================  ==================  ==================  ===========================
org/<run>/world/tick             world -> all        Tick                each phase of an iteration
org/<run>/vessel/<id>/stimuli    world -> agent      StimuliMsg          iteration start
org/<run>/vessel/<id>/move       agent -> world      MoveMsg             answer to stimuli
org/<run>/vessel/<id>/filtered   world -> agent      FilteredMsg         after the world's step
org/<run>/vessel/<id>/learned    agent -> world      LearnedMsg          answer to filtered / rules
org/<run>/vessel/<id>/rules      world -> agent      RulesMsg            map+rules, fresh rules exist
org/<run>/vessel/<id>/knowledge  agent -> world      KnowledgeMsg        checkpoint iterations, end
org/<run>/vessel/<id>/alive      agent (liveliness)  (token)             while the agent runs
org/<run>/vessel/<id>/rejected   agent -> viewers    EventMsg            the agent rejected a message
org/<run>/world/alive            world (liveliness)  (token)             while the world runs
org/<run>/world/snapshot         queryable on world  SnapshotReply       speculation, monitoring
org/<run>/world/scenario         queryable on world  ScenarioReply       an agent joins
org/<run>/world/events           world -> all        EventMsg            rejected, gone, rejoined, ...
org/<run>/world/frame            world -> viewers    ViewFrame           each recorded iteration
org/<run>/world/frames           queryable on world  ViewFrame (many)    a viewer joins: every frame so far
org/<run>/control/stop           launcher -> all     StopMsg             shutdown
orgsearch/router/<zid>/alive     router (liveliness) (token)             while the router runs
===============================  ==================  ==================  ===========================

``world/frame`` is for viewers (``orgsearch view``): one message per iteration with the
P_ND map (a byte a cell) and the run-folder rows of that iteration (a few KiB for
paper-fig15); ``world/frames?since=N`` answers with one reply per frame from iteration
``N`` on (ask with consolidation NONE: the replies share one key), so a viewer that
joins late draws the whole run.

``orgsearch/router/<zid>/alive`` is the one key outside a run: each
``orgsearch services router`` declares it (``<zid>`` its Zenoh id), so the world sees a
router of another host go when the link to that host is cut (its vessels' tokens go with
it) and pauses its clock instead of letting those vessels coast (docs/deploy.md).

The world accepts on a vessel's key only a message whose ``sender`` is that vessel; on a
secured router (:mod:`services.auth`) only that vessel's agent can put there at all.
"""

from __future__ import annotations

import re

from schemas import messages as m

__all__ = ["KEYS", "VESSEL_LEAVES", "tick", "stimuli", "move", "filtered", "learned", "rules", "knowledge",
           "alive", "snapshot", "scenario", "events", "stop", "vessel_key", "all_vessels", "parse_vessel_key",
           "valid_id", "world_alive", "rejected", "frame", "frames", "router_alive", "ROUTERS_ALIVE",
           "parse_router_key"]

_ID = re.compile(m.ID_PATTERN)


def valid_id(s: str) -> bool:
    return bool(_ID.match(s))


def _run(run: str) -> str:
    if not valid_id(run):
        raise ValueError(f"run id {run!r} must match {m.ID_PATTERN}")
    return f"org/{run}"


def tick(run: str) -> str:
    return f"{_run(run)}/world/tick"


def snapshot(run: str) -> str:
    return f"{_run(run)}/world/snapshot"


def scenario(run: str) -> str:
    return f"{_run(run)}/world/scenario"


def events(run: str) -> str:
    return f"{_run(run)}/world/events"


def frame(run: str) -> str:
    return f"{_run(run)}/world/frame"


def frames(run: str) -> str:
    return f"{_run(run)}/world/frames"


def world_alive(run: str) -> str:
    return f"{_run(run)}/world/alive"


def stop(run: str) -> str:
    return f"{_run(run)}/control/stop"


#: every router's liveliness token (outside any run: a router serves several)
ROUTERS_ALIVE = "orgsearch/router/*/alive"

_ZID = re.compile(r"^[0-9a-f]{1,32}$")


def router_alive(zid) -> str:
    """``orgsearch/router/<zid>/alive``: the token of the router whose Zenoh id is ``zid``."""
    z = str(zid)
    if not _ZID.match(z):
        raise ValueError(f"router id {z!r} is not a Zenoh id (1-32 hex digits)")
    return f"orgsearch/router/{z}/alive"


def parse_router_key(key: str) -> str | None:
    """The Zenoh id of a router token's key, None for any other key."""
    parts = str(key).split("/")
    if len(parts) != 4 or parts[:2] != ["orgsearch", "router"] or parts[3] != "alive" or not _ZID.match(parts[2]):
        return None
    return parts[2]


def vessel_key(run: str, vid: str, leaf: str) -> str:
    if vid != "*" and not valid_id(vid):
        raise ValueError(f"vessel id {vid!r} must match {m.ID_PATTERN}")
    return f"{_run(run)}/vessel/{vid}/{leaf}"


def stimuli(run: str, vid: str) -> str:
    return vessel_key(run, vid, "stimuli")


def move(run: str, vid: str) -> str:
    return vessel_key(run, vid, "move")


def filtered(run: str, vid: str) -> str:
    return vessel_key(run, vid, "filtered")


def learned(run: str, vid: str) -> str:
    return vessel_key(run, vid, "learned")


def rules(run: str, vid: str) -> str:
    return vessel_key(run, vid, "rules")


def knowledge(run: str, vid: str) -> str:
    return vessel_key(run, vid, "knowledge")


def alive(run: str, vid: str) -> str:
    return vessel_key(run, vid, "alive")


def rejected(run: str, vid: str) -> str:
    return vessel_key(run, vid, "rejected")


def all_vessels(run: str, leaf: str) -> str:
    """``org/<run>/vessel/*/<leaf>``: one subscription for every vessel."""
    return vessel_key(run, "*", leaf)


def parse_vessel_key(key: str) -> tuple[str, str, str] | None:
    """(run, vessel id, leaf) of a vessel key, None for any other key."""
    parts = str(key).split("/")
    if len(parts) != 5 or parts[0] != "org" or parts[2] != "vessel":
        return None
    return parts[1], parts[3], parts[4]


#: leaf -> (model, direction) of the per-vessel keys
VESSEL_LEAVES = {
    "stimuli": (m.StimuliMsg, "world -> agent"),
    "move": (m.MoveMsg, "agent -> world"),
    "filtered": (m.FilteredMsg, "world -> agent"),
    "learned": (m.LearnedMsg, "agent -> world"),
    "rules": (m.RulesMsg, "world -> agent"),
    "knowledge": (m.KnowledgeMsg, "agent -> world"),
    "alive": (None, "agent liveliness token"),
    "rejected": (m.EventMsg, "agent -> viewers"),
}

#: key name -> (key function, model or None, direction)
KEYS = {
    "tick": (tick, m.Tick, "world -> all"),
    "snapshot": (snapshot, m.SnapshotReply, "queryable on world"),
    "scenario": (scenario, m.ScenarioReply, "queryable on world"),
    "events": (events, m.EventMsg, "world -> all"),
    "frame": (frame, m.ViewFrame, "world -> viewers"),
    "frames": (frames, m.ViewFrame, "queryable on world"),
    "stop": (stop, m.StopMsg, "launcher -> all"),
    "world_alive": (world_alive, None, "world liveliness token"),
    **{leaf: (globals()[leaf], model, d) for leaf, (model, d) in VESSEL_LEAVES.items()},
}
