"""The wire messages: one pydantic model per key expression (see :mod:`schemas.keys`).

Every message carries the run id, the sender (a vessel id, ``world`` or ``launcher``)
and the iteration it belongs to. Arrays are numpy arrays (carried by
:mod:`schemas.codec` as dtype, shape and raw bytes, so they arrive bit-exact); a model
checks their kind and number of dimensions. Models forbid unknown fields.

    raw = to_wire(MoveMsg(...))
    msg = from_wire(MoveMsg, raw)   # raises WireError (CodecError or ValidationError inside)

Checked before anything costs: :func:`from_wire` refuses a payload over
:data:`MAX_WIRE_BYTES`; the codec bounds every array's shape; a model refuses an array
where it expects anything but an array (pydantic would walk it row by row); every
number a model declares (floats, float arrays, nested models) must be finite. Fields
typed ``dict[str, Any]`` (ORG states, snapshots, rules, the scenario) are opaque here:
whoever reads them checks them against their own schema.

A phase message of the world (stimuli, filtered, rules) carries a ``challenge``, fresh
for each vessel and phase; the answers echo it, so a replayed or forged answer (one that
was not made for this very message) is refused.

The models are built from the libraries' objects by duck typing (``StimuliMsg.of``);
turning them back into ``world`` and ``org_agent`` objects is the services' job
(:mod:`services.wire`), so this package imports neither.
"""

from __future__ import annotations

import math
from typing import Annotated, Any, Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, PlainValidator, ValidationError, model_validator

from schemas.codec import CodecError, decode, encode

__all__ = [
    "ID_PATTERN", "Msg", "VesselStateModel", "Tick", "StimuliMsg", "DecisionModel", "MoveMsg", "FilteredMsg",
    "LearnedMsg", "SharedRule", "RulesMsg", "KnowledgeMsg", "SnapshotReply", "ScenarioReply", "EventMsg",
    "StopMsg", "ViewFrame", "VIEW_ROWS", "ENDED", "WireError", "to_wire", "from_wire", "MAX_WIRE_BYTES",
    "CHALLENGE_PATTERN", "check_finite",
]

#: run ids, vessel ids and senders
ID_PATTERN = r"^[A-Za-z0-9_-]{1,64}$"
#: a phase message's challenge (hex; empty only in messages built by hand, e.g. tests)
CHALLENGE_PATTERN = r"^[0-9a-f]{0,32}$"
#: the longest payload any model is decoded from
MAX_WIRE_BYTES = 64 << 20


def _array(kinds: str, ndim: int):
    def check(v):
        if not isinstance(v, np.ndarray):
            raise ValueError(f"expected a numpy array, got {type(v).__name__}")
        if v.dtype.kind not in kinds:
            raise ValueError(f"expected an array of kind {kinds!r}, got dtype {v.dtype}")
        if v.ndim != ndim:
            raise ValueError(f"expected a {ndim}-d array, got shape {v.shape}")
        return v

    return Annotated[np.ndarray, PlainValidator(check)]


def _array_fields(cls) -> frozenset:
    got = cls.__dict__.get("_array_field_names")
    if got is None:
        got = frozenset(n for n, f in cls.model_fields.items() if f.annotation is np.ndarray)
        cls._array_field_names = got
    return got


Floats = _array("f", 1)
Bytes1 = _array("u", 1)
Floats2 = _array("f", 2)
Ints = _array("iu", 1)
Bools = _array("b", 1)


class _Base(BaseModel):
    model_config = ConfigDict(extra="forbid", arbitrary_types_allowed=True)

    @model_validator(mode="before")
    @classmethod
    def _no_stray_arrays(cls, data):
        if isinstance(data, dict):
            arrays = _array_fields(cls)
            for name, v in data.items():
                if isinstance(v, np.ndarray) and name not in arrays:
                    want = cls.model_fields[name].annotation if name in cls.model_fields else "no such field"
                    raise ValueError(f"{name}: expected {want}, got an array of shape {v.shape}")
        return data


class Msg(_Base):
    run: str = Field(pattern=ID_PATTERN)
    sender: str = Field(pattern=ID_PATTERN)
    iteration: int = Field(ge=0)


class VesselStateModel(_Base):
    """:class:`world.physics.VesselState` on the wire."""

    position: tuple[float, float, float]
    velocity: tuple[float, float, float]
    heading_deg: float
    sonar_depth_m: float
    iteration: int = Field(ge=0)

    @classmethod
    def of(cls, st) -> "VesselStateModel":
        return cls(position=st.position, velocity=st.velocity, heading_deg=st.heading_deg,
                   sonar_depth_m=st.sonar_depth_m, iteration=st.iteration)



class Tick(Msg):
    """The world's clock: a new phase of an iteration has begun."""

    phase: Literal["stimuli", "filtered", "rules", "done"]
    live: list[str]
    deadline_s: float = Field(gt=0)
    #: the mean P_ND over the whole area at ``iteration`` (progress lines)
    mean_p: float | None = Field(None, ge=0, le=1)
    #: on ``done``: why the run ended (summary.json's ``ended``)
    ended: str | None = Field(None, max_length=32)


class StimuliMsg(Msg):
    """What one vessel senses at ``iteration`` (world.Stimuli), and its physical state.
    ``org_state`` is set when the world wants the agent to (re)load its ORG: after the
    world resumed from a checkpoint, or when a restarted agent rejoins its vessel."""

    vessel: VesselStateModel
    idx: Ints
    pos: Floats2
    dist: Floats
    bearing: Floats
    dtheta: Floats
    se: Floats
    prob: Floats
    last_iter: Ints
    rxss: Bools
    others: Floats2
    other_ids: list[str]
    #: (K, 3) each other vessel's last step (m), row by row with ``others``
    others_vel: Floats2
    org_state: dict[str, Any] | None = None
    challenge: str = Field(default="", pattern=CHALLENGE_PATTERN)

    @model_validator(mode="after")
    def _lengths(self):
        n = self.idx.shape[0]
        for name in ("dist", "bearing", "dtheta", "se", "prob", "last_iter", "rxss"):
            if getattr(self, name).shape[0] != n:
                raise ValueError(f"{name} has {getattr(self, name).shape[0]} entries, idx has {n}")
        if self.pos.shape != (n, 3):
            raise ValueError(f"pos has shape {self.pos.shape}, expected ({n}, 3)")
        if self.others.shape[1:] != (3,) or self.others.shape[0] != len(self.other_ids):
            raise ValueError("others must be (K, 3) with one id per row")
        if self.others_vel.shape != self.others.shape:
            raise ValueError(f"others_vel has shape {self.others_vel.shape}, others {self.others.shape}")
        return self

    @classmethod
    def of(cls, run: str, stim, org_state: dict | None = None, challenge: str = "") -> "StimuliMsg":
        return cls(run=run, sender="world", iteration=stim.iteration, vessel=VesselStateModel.of(stim.vessel),
                   idx=stim.idx, pos=stim.pos, dist=stim.dist, bearing=stim.bearing, dtheta=stim.dtheta,
                   se=stim.se, prob=stim.prob, last_iter=stim.last_iter, rxss=stim.rxss,
                   others=np.asarray(stim.others, dtype=float).reshape(-1, 3), other_ids=list(stim.other_ids),
                   others_vel=np.asarray(stim.others_vel, dtype=float).reshape(-1, 3),
                   org_state=org_state, challenge=challenge)



class DecisionModel(_Base):
    """The fields of :class:`org_agent.Decision` the run folder records (the move apart)."""

    n_sensed: int = Field(ge=0)
    n_reacting: int = Field(ge=0)
    winners: Ints
    winner_indicator: Floats
    winner_strengths: Floats2
    rule_ids: list[int]
    centroid: tuple[float, float, float] | None
    intended: tuple[float, float]
    requested: tuple[float, float]
    lt_goals: int = Field(ge=0)
    lt_trace: list[tuple[int, float]]
    predicted_change: tuple[float, float] | None
    prob_scale: float = Field(1.0, gt=0)

    @model_validator(mode="after")
    def _lengths(self):
        w = self.winners.shape[0]
        if self.winner_indicator.shape[0] != w or self.winner_strengths.shape[0] != w:
            raise ValueError("winners, winner_indicator and winner_strengths disagree in length")
        if self.winner_strengths.shape[1] != len(self.rule_ids):
            raise ValueError("winner_strengths needs one column per rule id")
        return self

    @classmethod
    def of(cls, d) -> "DecisionModel":
        return cls(n_sensed=d.n_sensed, n_reacting=d.n_reacting, winners=np.asarray(d.winners),
                   winner_indicator=np.asarray(d.winner_indicator, dtype=float),
                   winner_strengths=np.asarray(d.winner_strengths, dtype=float).reshape(len(d.winners), -1),
                   rule_ids=list(d.rule_ids), centroid=d.centroid, intended=d.intended, requested=d.requested,
                   lt_goals=d.lt_goals, lt_trace=list(d.lt_trace), predicted_change=d.predicted_change,
                   prob_scale=d.prob_scale)



RuleEvent = dict[str, int | float | str]


class MoveMsg(Msg):
    """A vessel's intended move for ``iteration``, with what the run folder records of
    the decision, the speculation log entry (if it speculated) and the ORG's new
    rule-base events (``core.history``) since its last message."""

    velocity: tuple[float, float]
    sonar_depth_m: float
    attention: int
    decision: DecisionModel
    speculation: dict[str, Any] | None = None
    events: list[RuleEvent] = []
    timing: dict[str, float] = {}
    challenge: str = Field(default="", pattern=CHALLENGE_PATTERN)



class FilteredMsg(Msg):
    """The vessel's state after the environment filter (``iteration`` is the world's
    clock after the step). ``want_state``: also send the ORG's state on the knowledge
    key (a checkpoint or the end is due)."""

    vessel: VesselStateModel
    want_state: bool = False
    challenge: str = Field(default="", pattern=CHALLENGE_PATTERN)


class LearnedMsg(Msg):
    """The agent learned from a FilteredMsg (``phase`` filtered) or from the other
    vessels' rules (``phase`` rules): its new rule-base events, its rule base and, for
    ``map+rules``, the rules it offers to the others (Org.fresh_rules)."""

    phase: Literal["filtered", "rules"]
    events: list[RuleEvent] = []
    fresh_rules: list[dict[str, Any]] = []
    #: the ORG's rule base after learning (Org.rule_base()), for rulebase.jsonl
    rule_base: list[dict[str, Any]] = []
    timing: dict[str, float] = {}
    challenge: str = Field(default="", pattern=CHALLENGE_PATTERN)


class SharedRule(_Base):
    source: str = Field(pattern=ID_PATTERN)
    rule: dict[str, Any]


class RulesMsg(Msg):
    """``map+rules``: the rules the other vessels offer this iteration, grouped by
    sender in the order every agent learns them (services.runs.local.share_rules)."""

    rules: list[SharedRule]
    want_state: bool = False
    challenge: str = Field(default="", pattern=CHALLENGE_PATTERN)


class KnowledgeMsg(Msg):
    """The ORG's serialized state (org_agent.Org.to_state) at ``iteration``, kept with
    the world's checkpoint so that a restarted agent resumes with what it learned."""

    state: dict[str, Any]
    challenge: str = Field(default="", pattern=CHALLENGE_PATTERN)


class SnapshotReply(Msg):
    """The world at ``iteration`` (world.WorldSnapshot.to_dict)."""

    snapshot: dict[str, Any]


class ScenarioReply(Msg):
    """The run's resolved scenario and settings, for agents joining the run."""

    scenario: dict[str, Any]
    sharing: Literal["none", "map", "map+rules"]
    seed: int
    iterations: int
    vessels: list[str]
    checkpoint_every: int = Field(ge=1)


class EventMsg(Msg):
    """Rejected messages (with the key and the reason), vessels gone or rejoined,
    checkpoints, resume, the end of the run."""

    event: str
    vessel: str | None = None
    key: str | None = None
    reason: str | None = None
    detail: dict[str, Any] = {}


#: why a run ended (summary.json ``ended``): its horizon, ``until_p``, ``until_iteration``
ENDED = ("iterations", "until_p", "until_iteration")
#: the run-folder files whose rows a ViewFrame carries
VIEW_ROWS = ("trajectory", "decisions", "rulebase", "events")


class ViewFrame(Msg):
    """One recorded iteration for viewers (``orgsearch view``): the world's clock
    ``iteration`` after the step, the mean P_ND, the global P_ND map quantised to a byte
    a cell (``round(P_ND * 255)``, flat in the grid's C order, ``shape`` (nx, ny, nz)),
    every vessel's physical state, and the rows the run folder got for this iteration,
    as the very JSON lines written to its files (``rows[name]`` for ``name.jsonl`` of
    :data:`VIEW_ROWS`), so a live view and a replay read the same records. ``ended``:
    set on the last frame of the run."""

    mean_p: float = Field(ge=0, le=1)
    shape: tuple[int, int, int]
    p: Bytes1
    vessels: dict[str, VesselStateModel]
    rows: dict[Literal["trajectory", "decisions", "rulebase", "events"], list[str]] = {}
    ended: Literal["iterations", "until_p", "until_iteration"] | None = None

    @model_validator(mode="after")
    def _map(self):
        nx, ny, nz = self.shape
        if min(self.shape) < 1 or self.p.shape[0] != nx * ny * nz:
            raise ValueError(f"p has {self.p.shape[0]} cells, shape {self.shape} needs {nx * ny * nz}")
        if self.p.dtype != np.uint8:
            raise ValueError(f"p must be uint8, got {self.p.dtype}")
        return self


class StopMsg(Msg):
    """Shut down (the world at the end of the run, or the launcher)."""

    reason: str = "done"


class WireError(ValueError):
    """A payload that is not a valid message of the expected model. ``kind`` is
    ``codec`` (not msgpack / bad array) or ``schema`` (pydantic validation failed)."""

    def __init__(self, kind: str, message: str):
        super().__init__(message)
        self.kind = kind


def to_wire(msg: BaseModel) -> bytes:
    return encode(msg.model_dump())


def check_finite(msg: BaseModel, where: str = "") -> None:
    """Raise ValueError naming the first non-finite number among the fields a model
    declares (floats, float arrays, tuples and lists of them, nested models); opaque
    ``dict[str, Any]`` fields are left to their readers."""
    for name, field in type(msg).model_fields.items():
        if "Any" in str(field.annotation):
            continue
        bad = _first_non_finite(getattr(msg, name))
        if bad is not None:
            raise ValueError(f"{where}{name}{bad} is not a finite number")


def _first_non_finite(v, depth: int = 0) -> str | None:
    if isinstance(v, bool) or v is None or isinstance(v, (int, str)):
        return None
    if isinstance(v, float):
        return "" if not math.isfinite(v) else None
    if isinstance(v, np.ndarray):
        if v.dtype.kind in "fc" and v.size and not np.isfinite(v).all():
            return f"[{int(np.flatnonzero(~np.isfinite(v.ravel()))[0])}]"
        return None
    if isinstance(v, BaseModel):
        try:
            check_finite(v, ".")
        except ValueError as e:
            return "." + str(e).split(" is not", 1)[0].lstrip(".")
        return None
    if depth < 4 and isinstance(v, (list, tuple)):
        for i, x in enumerate(v):
            b = _first_non_finite(x, depth + 1)
            if b is not None:
                return f"[{i}]{b}"
    if depth < 4 and isinstance(v, dict):
        for k, x in v.items():
            b = _first_non_finite(x, depth + 1)
            if b is not None:
                return f"[{k!r}]{b}"
    return None


def from_wire(model: type[BaseModel], data: bytes):
    """The ``model`` in ``data``, or :class:`WireError` (``codec``: not msgpack, a bad or
    oversized array, too long; ``schema``: the model refused it, or a number in it is
    not finite)."""
    try:
        obj = decode(data, max_bytes=MAX_WIRE_BYTES)
    except CodecError as e:
        raise WireError("codec", str(e)) from None
    if not isinstance(obj, dict):
        raise WireError("schema", f"expected a map for {model.__name__}, got {type(obj).__name__}")
    try:
        msg = model.model_validate(obj)
    except ValidationError as e:
        first = e.errors(include_url=False)[0]
        loc = ".".join(str(p) for p in first["loc"]) or "(top level)"
        raise WireError("schema", f"{model.__name__}: {e.error_count()} error(s), first at {loc}: "
                                  f"{str(first['msg'])[:200]}") from None
    except (RecursionError, MemoryError, OverflowError) as e:
        raise WireError("schema", f"{model.__name__}: {type(e).__name__}") from None
    try:
        check_finite(msg)
    except ValueError as e:
        raise WireError("schema", f"{model.__name__}: {e}") from None
    return msg
