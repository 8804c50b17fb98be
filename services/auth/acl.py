"""The router's access-control list for one or more runs: default deny, and each role
allowed exactly what the protocol (:mod:`schemas.keys`) gives it.

A role is a Zenoh subject: its user name (``transport/auth/usrpwd``) and, with mutual
TLS, also its certificate's common name (both must match). The roles:

- ``world``: publishes ticks, events, viewer frames, every vessel's stimuli, filtered
  states and relayed rules; answers the snapshot, scenario and frames queryables; declares the world's
  liveliness token; hears the vessels' moves, learned, knowledge, tokens and the stop.
- ``agent-<id>``: publishes only its own vessel's move, learned, knowledge and
  rejected (what it refused, for viewers), declares
  only its own token; hears only its own vessel's stimuli, filtered and rules, the
  ticks, the stop and the world's token; may query the snapshot and the scenario.
- ``agent-<id>.<id>...`` (an agent process hosting several vessels, :func:`agent_role`
  of its vessels; ``.`` never occurs in an id): the union of those vessels' grants and
  nothing more: a process hosting v0 and v1 is refused v2's keys and token.
- ``launcher``: the only one that may put ``control/stop``; follows ticks, events and
  tokens (progress, shutdown).
- ``viewer``: may only subscribe (data and tokens) under ``org/<run>/**`` and query the
  scenario and the frames so far; it can put, declare or answer nothing.
- ``router-<name>`` (``links``, on the main router): the router of another host, linked
  to this one; and on that router, the main router (``uplink``: its certificate's
  common name ``router`` with TLS, else its Zenoh id; and the interface the link
  leaves by, when known). A link carries whatever the
  clients on either side were allowed, so it may put, declare and answer anything of
  the runs (``org/<run>/**``) and the routers' tokens; each router still checks its own
  clients, in and out, as above (docs/deploy.md).

The world also hears the routers' tokens (``orgsearch/router/*/alive``): a router of
another host that goes with the vessels behind it pauses the clock.

Zenoh's ACL filters per message and direction at the router: ``ingress`` is what a
session sends to the router, ``egress`` what the router forwards to it. Both are
listed: a put needs its sender's ingress and each receiver's egress. A message the ACL
denies is dropped at the router without an error at the sender.
"""

from __future__ import annotations

__all__ = ["ROLES_FIXED", "agent_role", "agent_roles", "roles_for", "acl_config", "pack", "link_role",
           "ALL_MESSAGES", "UPLINK"]

ROLES_FIXED = ("world", "launcher", "viewer")
#: the subject of the main router on a linked router's access-control list
UPLINK = "uplink"
#: every message type Zenoh's access control filters
ALL_MESSAGES = ("put", "delete", "declare_subscriber", "query", "reply", "declare_queryable", "liveliness_token",
                "liveliness_query", "declare_liveliness_subscriber")

_TO_AGENT = ("stimuli", "filtered", "rules")
_FROM_AGENT = ("move", "learned", "knowledge")


def agent_role(*vids: str) -> str:
    """The role of an agent process hosting ``vids`` (in that order): ``agent-v0`` for
    one vessel, ``agent-v0.v1.v2`` for several."""
    if not vids:
        raise ValueError("an agent process hosts at least one vessel")
    return "agent-" + ".".join(vids)


def pack(vessels: list[str], processes: int | None) -> list[list[str]]:
    """``vessels`` in ``processes`` contiguous groups of sizes differing by at most one
    (the first groups the larger); ``None``, or as many processes as vessels or more:
    one group per vessel."""
    vessels = list(vessels)
    n = len(vessels) if processes is None else max(1, min(int(processes), len(vessels)))
    q, r = divmod(len(vessels), n) if vessels else (0, 0)
    out, i = [], 0
    for g in range(n if vessels else 0):
        size = q + (1 if g < r else 0)
        out.append(vessels[i:i + size])
        i += size
    return out


def agent_roles(vessels: list[str], groups=()) -> dict[str, list[str]]:
    """agent role -> the vessels it hosts: one per vessel, then one per group of several."""
    out = {agent_role(v): [v] for v in vessels}
    known = set(vessels)
    for grp in groups:
        grp = list(grp)
        if not grp or len(set(grp)) != len(grp) or not set(grp) <= known:
            raise ValueError(f"agent process group {grp} is not a set of the vessels {list(vessels)}")
        out.setdefault(agent_role(*grp), grp)
    return out


def roles_for(vessels: list[str], groups=()) -> list[str]:
    return [*ROLES_FIXED, *agent_roles(vessels, groups)]


def link_role(name: str) -> str:
    """The user (and certificate common name) of the router of host ``name``."""
    from schemas.keys import valid_id

    if not valid_id(name):
        raise ValueError(f"{name!r} is not a valid router name (letters, digits, '_' and '-')")
    return f"router-{name}"


def _grants(runs: list[str], vessels: list[str], groups=()) -> dict[str, list[tuple[str, tuple[str, ...], list[str]]]]:
    """role -> [(flow, messages, key expressions)]"""

    def k(fmt: str) -> list[str]:
        return [fmt.format(r=f"org/{r}") for r in runs]

    def each(leaves, vid="*") -> list[str]:
        vids = [vid] if isinstance(vid, str) else list(vid)
        return [key for v in vids for leaf in leaves for key in k(f"{{r}}/vessel/{v}/{leaf}")]

    from schemas.keys import ROUTERS_ALIVE

    liveliness_sub = ("declare_liveliness_subscriber", "liveliness_query")
    g = {
        "world": [
            ("ingress", ("put",), k("{r}/world/tick") + k("{r}/world/events") + k("{r}/world/frame")
             + each(_TO_AGENT)),
            ("ingress", ("declare_subscriber",), each(_FROM_AGENT) + k("{r}/control/stop")),
            ("ingress", ("declare_queryable", "reply"), k("{r}/world/snapshot") + k("{r}/world/scenario")
             + k("{r}/world/frames")),
            ("ingress", liveliness_sub, each(("alive",)) + [ROUTERS_ALIVE]),
            ("ingress", ("liveliness_token",), k("{r}/world/alive")),
            ("egress", ("put",), each(_FROM_AGENT) + k("{r}/control/stop")),
            ("egress", ("query",), k("{r}/world/snapshot") + k("{r}/world/scenario") + k("{r}/world/frames")),
            ("egress", ("liveliness_token",), each(("alive",)) + [ROUTERS_ALIVE]),
        ],
        "launcher": [
            ("ingress", ("put",), k("{r}/control/stop")),
            ("ingress", ("declare_subscriber",), k("{r}/world/tick") + k("{r}/world/events") + each(("rejected",))),
            ("ingress", liveliness_sub, each(("alive",)) + k("{r}/world/alive")),
            ("egress", ("put",), k("{r}/world/tick") + k("{r}/world/events") + each(("rejected",))),
            ("egress", ("liveliness_token",), each(("alive",)) + k("{r}/world/alive")),
        ],
        "viewer": [
            ("ingress", ("declare_subscriber",) + liveliness_sub, k("{r}/**")),
            ("ingress", ("query",), k("{r}/world/scenario") + k("{r}/world/frames")),
            ("egress", ("put", "liveliness_token"), k("{r}/**")),
            ("egress", ("reply",), k("{r}/world/scenario") + k("{r}/world/frames")),
        ],
    }
    for role, v in agent_roles(vessels, groups).items():
        g[role] = [
            ("ingress", ("put",), each(_FROM_AGENT + ("rejected",), v)),
            ("ingress", ("declare_subscriber",), each(_TO_AGENT, v) + k("{r}/control/stop") + k("{r}/world/tick")),
            ("ingress", ("query",), k("{r}/world/snapshot") + k("{r}/world/scenario")),
            ("ingress", ("liveliness_token",), each(("alive",), v)),
            ("ingress", liveliness_sub, k("{r}/world/alive")),
            ("egress", ("put",), each(_TO_AGENT, v) + k("{r}/control/stop") + k("{r}/world/tick")),
            ("egress", ("reply",), k("{r}/world/snapshot") + k("{r}/world/scenario")),
            ("egress", ("liveliness_token",), k("{r}/world/alive")),
        ]
    return g


def _link_grants(runs: list[str]) -> list[tuple[str, tuple[str, ...], list[str]]]:
    from schemas.keys import ROUTERS_ALIVE

    keys = [f"org/{r}/**" for r in runs] + [ROUTERS_ALIVE]
    return [("ingress", ALL_MESSAGES, keys), ("egress", ALL_MESSAGES, keys)]


def acl_config(runs: list[str], vessels: list[str], tls: bool = False, groups=(), links=(),
               uplink: dict | None = None) -> dict:
    """The ``access_control`` section of a router's configuration; ``groups``: the
    vessels of each agent process hosting several (a role each, :func:`agent_role`);
    ``links``: the names of the routers of other hosts that link to this one (subject
    ``router-<name>``: its user name, and with TLS its certificate); ``uplink``: on such
    a router, the main router's subject (``{"cert_common_names": ["router"]}`` or
    ``{"zids": [...]}``, optionally with ``"interfaces"``: the main router sends no user
    name over the link it accepts)."""
    from schemas.keys import valid_id

    for x in [*runs, *vessels]:
        if not valid_id(x):
            raise ValueError(f"{x!r} is not a valid run or vessel id (letters, digits, '_' and '-')")
    if not runs:
        raise ValueError("an access-control list needs at least one run id")
    grants = _grants(list(runs), list(vessels), groups)
    names = {}
    links = list(links)
    if len(set(links)) != len(links):
        raise ValueError(f"router names repeat: {links}")
    for name in links:
        grants[link_role(name)] = _link_grants(list(runs))
    if uplink is not None:
        if not set(uplink) & {"cert_common_names", "zids"} or set(uplink) - {"cert_common_names", "zids", "interfaces"}:
            raise ValueError(f"the uplink subject is cert_common_names or zids (and interfaces), got {uplink}")
        grants[UPLINK] = _link_grants(list(runs))
        names[UPLINK] = dict(uplink)
    rules, subjects, policies = [], [], []
    for role, gs in grants.items():
        ids = []
        for n, (flow, messages, key_exprs) in enumerate(gs):
            rid = f"{role}-{n}"
            rules.append({"id": rid, "permission": "allow", "flows": [flow], "messages": list(messages),
                          "key_exprs": key_exprs})
            ids.append(rid)
        if role in names:
            subject = {"id": role, **names[role]}
        else:
            subject = {"id": role, "usernames": [role]}
            if tls:
                subject["cert_common_names"] = [role]
        subjects.append(subject)
        policies.append({"id": role, "rules": ids, "subjects": [role]})
    return {"enabled": True, "default_permission": "deny", "rules": rules, "subjects": subjects,
            "policies": policies}
