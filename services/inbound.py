"""What an inbound message must pass beyond its schema before a service uses it: the
cross-checks against what it refers to (the stimuli the world sent, the grid, the
vessels of the run, the ORG's own structure), so that nothing accepted can crash a
later step. Every check raises :class:`Invalid` with a reason and a detail, and never
anything else: whatever a library raises on bad data becomes ``Invalid("schema", ...)``.

The ORG state and shared rules are checked by building them (on a throwaway ORG) and,
for a state, taking one decision with it on the current stimuli: whatever would fail
later fails here instead.
"""

from __future__ import annotations

import json
import math

import numpy as np

__all__ = ["Invalid", "guarded", "record_json", "speculation_entry", "rule_base", "shared_rules", "org_state",
           "snapshot", "stimuli", "RULE_BASE_KEYS"]

#: the keys and types of one row of Org.rule_base()
RULE_BASE_KEYS = {"row": str, "slot": int, "cluster": int, "origin": str, "merge_count": int, "last_iter": int,
                  "protected": bool, "label": str, "rule": str}
#: the most bytes a record taken from a message may add to the run folder
MAX_RECORD_BYTES = 1 << 20


class Invalid(Exception):
    def __init__(self, reason: str, detail: str):
        super().__init__(f"{reason}: {detail}")
        self.reason, self.detail = reason, detail


def guarded(what: str, fn, *args):
    """``fn(*args)``, any exception but Invalid turned into ``Invalid("schema", ...)``."""
    try:
        return fn(*args)
    except Invalid:
        raise
    except RecursionError:
        raise Invalid("schema", f"{what}: nested too deep") from None
    except Exception as e:  # noqa: BLE001 - any library error on foreign data is a rejection
        raise Invalid("schema", f"{what}: {type(e).__name__}: {str(e)[:200]}") from None


def record_json(obj, what: str, max_bytes: int = MAX_RECORD_BYTES) -> None:
    """``obj`` is standard JSON (no NaN or Infinity, no bytes) of at most ``max_bytes``."""
    try:
        text = json.dumps(obj, allow_nan=False, default=_plain)
    except (TypeError, ValueError, RecursionError) as e:
        raise Invalid("schema", f"{what} is not standard JSON: {str(e)[:120]}") from None
    if len(text) > max_bytes:
        raise Invalid("schema", f"{what} has {len(text)} bytes of JSON, more than {max_bytes}")


def _plain(o):
    if isinstance(o, np.ndarray) and o.dtype.kind in "biuf":
        return o.tolist()
    raise TypeError(f"{type(o).__name__} is not JSON")


def speculation_entry(entry, vid: str, iteration: int) -> None:
    if not isinstance(entry, dict):
        raise Invalid("schema", "speculation entry is not a map")
    if entry.get("vessel") != vid or entry.get("iteration") != iteration:
        raise Invalid("schema", f"speculation entry of vessel {entry.get('vessel')!r}, iteration "
                                f"{entry.get('iteration')!r}; expected {vid!r}, {iteration}")
    wall = entry.get("wall_s", 0.0)
    if isinstance(wall, bool) or not isinstance(wall, (int, float)) or not math.isfinite(wall) or wall < 0:
        raise Invalid("schema", f"speculation wall_s {wall!r}")
    adopted = entry.get("adopted")
    if adopted is not None and (isinstance(adopted, bool) or not isinstance(adopted, int)):
        raise Invalid("schema", f"speculation adopted {adopted!r}")
    if "skipped" in entry and not isinstance(entry["skipped"], str):
        raise Invalid("schema", "speculation skipped is not text")
    record_json(entry, "speculation entry")


def rule_base(rows) -> None:
    if not isinstance(rows, list):
        raise Invalid("schema", "rule base is not a list")
    for i, r in enumerate(rows):
        if not isinstance(r, dict) or set(r) != set(RULE_BASE_KEYS):
            raise Invalid("schema", f"rule base row {i} has keys {sorted(r) if isinstance(r, dict) else r!r}")
        for k, t in RULE_BASE_KEYS.items():
            v = r[k]
            if not isinstance(v, t) or (t is int and isinstance(v, bool)):
                raise Invalid("schema", f"rule base row {i}: {k} is {type(v).__name__}, not {t.__name__}")
    record_json(rows, "rule base")


def _reference_po(org):
    for row in org.core.rows.values():
        for mo in row.items:
            return mo.condition
    return None


def _check_po(po, ref, what: str) -> None:
    if po is None:
        return
    if ref is not None and (po.active.shape != ref.active.shape or po.values.shape != ref.values.shape):
        raise Invalid("schema", f"{what}: {po.active.shape[0]} properties / {po.values.shape[0]} values, "
                                f"expected {ref.active.shape[0]} / {ref.values.shape[0]}")
    if not np.isfinite(po.values).all():
        raise Invalid("schema", f"{what}: a value is not finite")


def _check_mo(mo, ref, what: str) -> None:
    _check_po(mo.condition, ref, f"{what} condition")
    _check_po(mo.effect, ref, f"{what} effect")


def shared_rules(rules, reference_org) -> None:
    """Rules offered by another vessel (Org.fresh_rules / RulesMsg) build and fit the ORG."""
    from org_agent.memory import _mo_from_state

    if not isinstance(rules, list):
        raise Invalid("schema", "rules are not a list")
    ref = _reference_po(reference_org)
    for i, r in enumerate(rules):
        mo = guarded(f"rule {i}", _mo_from_state, r)
        _check_mo(mo, ref, f"rule {i}")
    record_json(rules, "rules")


def org_state(scenario, world, state, vid: str, stim=None, reference_org=None):
    """An ORG built from ``state`` (a throwaway), checked to be vessel ``vid``'s, to fit
    the grid and the property space, and to decide on ``stim`` without failing."""
    from org_agent.factory import org_from_state

    if not isinstance(state, dict):
        raise Invalid("schema", "ORG state is not a map")
    if state.get("vessel_id") != vid:
        raise Invalid("spoofed", f"ORG state of vessel {state.get('vessel_id')!r} for vessel {vid!r}")
    org = guarded("ORG state", org_from_state, scenario, world, state)
    if org.internal_map.shape != (world.grid.n,):
        raise Invalid("schema", f"ORG state: internal map of shape {org.internal_map.shape}, the grid has "
                                f"{world.grid.n} cells")
    if org.returns_seen.shape != (world.grid.n,):
        raise Invalid("schema", f"ORG state: registered returns of shape {org.returns_seen.shape}, the grid has "
                                f"{world.grid.n} cells")
    ref = _reference_po(reference_org) if reference_org is not None else None
    for name, row in org.core.rows.items():
        for slot, mo in enumerate(row.items):
            _check_mo(mo, ref, f"ORG state cluster {name}[{slot}]")
    guarded("ORG state rule base", org.rule_base)
    if stim is not None:
        guarded("a decision with this ORG state", org.decide, stim)
    return org


def snapshot(d, world, iteration: int, need=()):
    """A WorldSnapshot from ``d`` that fits ``world``'s grid and vessels at ``iteration``;
    under sharing ``none`` it carries the own maps of the vessels ``need``."""
    from world.world import WorldSnapshot

    if not isinstance(d, dict):
        raise Invalid("schema", "snapshot is not a map")
    s = guarded("snapshot", WorldSnapshot.from_dict, d)
    n, ids = world.grid.n, set(world.vessel_ids)
    if s.iteration != iteration:
        raise Invalid("stale", f"snapshot of iteration {s.iteration}, asked for {iteration}")
    arrays = [("p_global", s.p_global), ("sensed", s.sensed)] + [(f"p_view[{k}]", v) for k, v in s.p_view.items()] \
        + [(f"last_ping[{k}]", v) for k, v in s.last_ping.items()] \
        + ([("last_ping_global", s.last_ping_global)] if s.last_ping_global is not None else [])
    for name, a in arrays:
        if a.shape != (n,):
            raise Invalid("schema", f"snapshot {name} has shape {a.shape}, the grid has {n} cells")
    for name, a in arrays:
        if a.dtype.kind == "f" and not (np.isfinite(a).all() and (a >= 0).all() and (a <= 1).all()):
            raise Invalid("schema", f"snapshot {name} holds values outside [0, 1]")
    if set(s.vessels) != ids or not set(s.p_view) <= ids or not set(s.last_ping) <= ids or not set(s.active) <= ids:
        raise Invalid("schema", "snapshot vessels are not this run's")
    if world.sharing == "none":
        missing = [v for v in need if v not in s.p_view or v not in s.last_ping]
        if missing:
            raise Invalid("schema", f"snapshot without vessel {missing[0]}'s own map (sharing none)")
    if s.last_ping_global is None and not s.last_ping:
        raise Invalid("schema", "snapshot without any last pings")
    if s.last_ping_global is not None and s.last_ping_global.size and \
            (s.last_ping_global.min() < 0 or s.last_ping_global.max() > s.iteration):
        raise Invalid("schema", f"snapshot last_ping_global outside iterations 0..{s.iteration}")
    for k, v in s.vessels.items():
        if not all(math.isfinite(float(x)) for x in (*v.position, *v.velocity, v.heading_deg, v.sonar_depth_m)):
            raise Invalid("schema", f"snapshot vessel {k}: a number is not finite")
    return s


def stimuli(msg, world) -> None:
    """A StimuliMsg's arrays refer to cells of the grid, sorted and unique, with
    probabilities in [0, 1] (the ORG indexes its maps with them)."""
    n = world.grid.n
    idx = msg.idx
    if idx.size and (idx.min() < 0 or idx.max() >= n):
        raise Invalid("schema", f"stimuli cells outside the grid of {n} cells")
    if idx.size > 1 and not (np.diff(idx) > 0).all():
        raise Invalid("schema", "stimuli cells are not sorted and unique")
    if msg.prob.size and ((msg.prob < 0).any() or (msg.prob > 1).any()):
        raise Invalid("schema", "stimuli probabilities outside [0, 1]")
    if msg.last_iter.size and (msg.last_iter.min() < -1 or msg.last_iter.max() > msg.iteration):
        raise Invalid("schema", "stimuli last-ping iterations outside the run so far")
    if set(msg.other_ids) - set(world.vessel_ids):
        raise Invalid("schema", "stimuli name vessels not in this run")
    # physically possible numbers (an overflow later would turn into NaN moves)
    size = np.asarray(world.grid.size, dtype=float)
    reach = float(np.linalg.norm(size)) * 2.0 + 1.0
    for name, a in (("pos", msg.pos), ("others", msg.others), ("others' velocities", msg.others_vel),
                    ("vessel position", np.asarray(msg.vessel.position))):
        if a.size and np.abs(a).max() > reach:
            raise Invalid("schema", f"stimuli {name} beyond {reach:.0f} m")
    if msg.dist.size and ((msg.dist < 0).any() or msg.dist.max() > reach):
        raise Invalid("schema", "stimuli distances outside the volume")
    for name in ("bearing", "dtheta"):
        a = getattr(msg, name)
        if a.size and np.abs(a).max() > 720.0:
            raise Invalid("schema", f"stimuli {name} beyond 720 degrees")
    if msg.se.size and np.abs(msg.se).max() > 1e6:
        raise Invalid("schema", "stimuli signal excess out of range")
    v = msg.vessel
    if max(abs(v.velocity[0]), abs(v.velocity[1]), abs(v.velocity[2])) > reach or abs(v.heading_deg) > 720.0 \
            or abs(v.sonar_depth_m) > reach:
        raise Invalid("schema", "stimuli vessel state out of range")


class InboundQueue:
    """What a service's Zenoh callbacks hand its main loop: data bounded in count and
    bytes (beyond either bound a message is dropped and counted; a phase message or an
    answer lost this way is sent again, see RESEND_S), control items (liveliness, stop)
    never dropped. ``get`` and ``get_nowait`` behave like ``queue.Queue``'s."""

    def __init__(self, max_items: int = 10000, max_bytes: int = 256 << 20):
        import queue
        import threading

        self._q = queue.Queue()
        self._lock = threading.Lock()
        self.max_items, self.max_bytes = max_items, max_bytes
        self.items = self.bytes = self.dropped = 0

    def put_data(self, item: tuple, nbytes: int) -> bool:
        with self._lock:
            if self.items >= self.max_items or self.bytes + nbytes > self.max_bytes:
                self.dropped += 1
                return False
            self.items += 1
            self.bytes += nbytes
        self._q.put((nbytes, item))
        return True

    def put(self, item: tuple) -> None:
        self._q.put((None, item))

    def _took(self, entry):
        nbytes, item = entry
        if nbytes is not None:
            with self._lock:
                self.items -= 1
                self.bytes -= nbytes
        return item

    def get(self, timeout: float | None = None):
        return self._took(self._q.get(timeout=timeout))

    def get_nowait(self):
        return self._took(self._q.get_nowait())

    def empty(self) -> bool:
        return self._q.empty()
