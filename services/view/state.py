"""What the page shows, built the same way from a live run's frames and from a run folder.

A :class:`ViewState` holds, per recorded iteration ``t`` (the world's clock after the
step), the mean P_ND, the P_ND map (a byte a cell, :func:`services.runs.run_folder.quantize_map`)
and every vessel's position, heading, attention centroid and status, plus the
run-folder rows behind them (trajectory, decisions, rule base, events), so that a clicked
vessel's last decision is explained by :func:`services.runs.explain.explain_decision`,
the lines ``orgsearch explain`` prints.

- live: :meth:`ViewState.add_frame` with each :class:`schemas.messages.ViewFrame` of
  the world (``world/frame``, and ``world/frames`` for what came before);
- replay: :func:`load_run_folder` reads trajectory.jsonl, decisions.jsonl,
  rulebase.jsonl, events.jsonl and view.npz (or, for a folder written before view.npz,
  the last snapshot of snapshots.npz at or before each iteration).

A vessel's status at ``t``: ``coasting`` if it coasted in the step to ``t`` (its agent
gone or late), ``rejoined`` if it coasted at some earlier iteration and answers again,
else ``alive``. Everything is checked on the way in; a bad frame raises
:class:`ViewError` naming what is wrong and changes nothing.
"""

from __future__ import annotations

import json
import math
import threading
from pathlib import Path

import numpy as np

from services.runs.explain import RuleContext, explain_decision, rulebase_from_rows
from services.runs.jsonl import read_jsonl
from services.runs.run_folder import VIEW_FILE, first_iteration_below, quantize_map

__all__ = ["ViewState", "ViewError", "load_run_folder"]

#: the longest run-folder row a frame may carry (characters)
MAX_ROW = 1 << 20


class ViewError(ValueError):
    """A frame or run folder the view cannot show; the message says what is wrong."""


def _finite(v) -> float | None:
    try:
        f = float(v)
    except (TypeError, ValueError):
        return None
    return f if math.isfinite(f) else None


class ViewState:
    """The records of one run as the page needs them (thread-safe: one lock)."""

    def __init__(self, scenario: dict, run: str, mode: str, source: str, summary: dict | None = None,
                 final_rulebase: dict | None = None):
        from schemas.scenario import Scenario

        try:
            sc = Scenario.model_validate(scenario)
        except Exception as e:  # noqa: BLE001 - pydantic's error, named
            raise ViewError(f"the run's scenario is not valid: {str(e)[:300]}") from None
        self.scenario = sc
        self.scenario_json = scenario
        self.ctx = RuleContext(scenario)
        self.run = run
        self.mode = mode  # "live" | "replay"
        self.source = source
        self.summary = summary
        self.final_rulebase = final_rulebase or {}
        self.shape = tuple(int(n) for n in sc.grid.shape)
        self.n_cells = self.shape[0] * self.shape[1] * self.shape[2]
        self.vessels = [v.id for v in sc.vessels]
        self.lock = threading.Lock()
        self.frames: dict[int, dict] = {}  # t -> page frame (JSON-able, without the map)
        self.maps: dict[int, bytes] = {}  # t -> the map, a byte a cell
        self.traj: dict[tuple[str, int], dict] = {}
        self.decisions: dict[tuple[str, int], dict] = {}
        self.rb_rows: list[dict] = []
        self.events: list[dict] = []
        self.ever_coasted: set[str] = set()
        self.last = -1  # the last iteration added
        self.ended: str | None = None
        self.status = "live" if mode == "live" else "replay"
        self.message = ""

    # -- building ----------------------------------------------------------------------
    def _vessel(self, vid: str, position, heading, row: dict | None) -> dict:
        coasted = bool(row.get("coasted")) if row else False
        if coasted:
            status = "coasting"
            self.ever_coasted.add(vid)
        elif vid in self.ever_coasted:
            status = "rejoined"
        else:
            status = "alive"
        c = row.get("centroid") if row else None
        return {"x": float(position[0]), "y": float(position[1]), "heading": float(heading),
                "centroid": [float(c[0]), float(c[1])] if c else None,
                "attention": row.get("attention") if row else None,
                "sonar_depth_m": row.get("sonar_depth_m") if row else None, "status": status}

    def _add(self, t: int, mean_p: float, p: np.ndarray, positions: dict, rows: dict, ended: str | None) -> dict:
        """Add iteration ``t`` (checked by the caller); the page frame."""
        traj = {r["vessel"]: r for r in rows.get("trajectory", [])}
        for r in rows.get("trajectory", []):
            self.traj[(r["vessel"], t)] = r
        for r in rows.get("decisions", []):
            self.decisions[(r["vessel"], int(r["iteration"]))] = r
        self.rb_rows.extend(rows.get("rulebase", []))
        events = [{"iteration": int(e.get("iteration", t)), "event": str(e.get("event", "?"))[:40],
                   **({"vessel": str(e["vessel"])[:64]} if e.get("vessel") else {}),
                   **({"reason": str(e["reason"])[:80]} if e.get("reason") else {})}
                  for e in rows.get("events", [])]
        self.events.extend(events)
        vessels = {vid: self._vessel(vid, pos, heading, traj.get(vid)) for vid, (pos, heading) in positions.items()}
        frame = {"iteration": t, "mean_p": mean_p, "vessels": vessels, "events": events, "ended": ended}
        self.frames[t] = frame
        self.maps[t] = bytes(p)
        self.last = max(self.last, t)
        if ended:
            self.ended = ended
            self.status = "ended" if self.mode == "live" else self.status
        return frame

    def add_frame(self, msg) -> dict | None:
        """A live :class:`schemas.messages.ViewFrame`; the page frame, or None for a frame
        already shown (the world repeats iterations after a restart). ViewError if bad."""
        if msg.run != self.run or msg.sender != "world":
            raise ViewError(f"a frame from {msg.sender!r} of run {msg.run!r}, this view is of run {self.run!r}")
        if tuple(msg.shape) != self.shape:
            raise ViewError(f"a frame of grid shape {tuple(msg.shape)}, the scenario's is {self.shape}")
        if sorted(msg.vessels) != sorted(self.vessels):
            raise ViewError(f"a frame with vessels {sorted(msg.vessels)}, the scenario has {sorted(self.vessels)}")
        t = msg.iteration
        rows = {}
        for name, lines in msg.rows.items():
            parsed = []
            for k, line in enumerate(lines):
                if len(line) > MAX_ROW:
                    raise ViewError(f"{name} row {k} of iteration {t} is {len(line)} characters long")
                try:
                    r = json.loads(line)
                except ValueError as e:
                    raise ViewError(f"{name} row {k} of iteration {t} is not JSON: {e}") from None
                if not isinstance(r, dict):
                    raise ViewError(f"{name} row {k} of iteration {t} is not an object")
                parsed.append(r)
            rows[name] = parsed
        for r in rows.get("trajectory", []):
            if r.get("vessel") not in self.vessels or r.get("iteration") != t:
                raise ViewError(f"a trajectory row of vessel {r.get('vessel')!r} at iteration {r.get('iteration')!r} "
                                f"in the frame of iteration {t}")
        for r in rows.get("decisions", []):
            if r.get("vessel") not in self.vessels or r.get("iteration") != t - 1:
                raise ViewError(f"a decision of vessel {r.get('vessel')!r} at iteration {r.get('iteration')!r} "
                                f"in the frame of iteration {t} (decisions of {t - 1} expected)")
        for r in rows.get("rulebase", []):
            if r.get("vessel") not in self.vessels or not isinstance(r.get("changed"), list) \
                    or not isinstance(r.get("gone"), list) or not isinstance(r.get("iteration"), int):
                raise ViewError(f"a malformed rule-base row in the frame of iteration {t}")
        positions = {vid: (vs.position, vs.heading_deg) for vid, vs in msg.vessels.items()}
        with self.lock:
            if t in self.frames:
                return None
            if t < self.last:
                raise ViewError(f"frame of iteration {t} after that of {self.last}")
            return self._add(t, float(msg.mean_p), msg.p, positions, rows, msg.ended)

    # -- reading -----------------------------------------------------------------------
    def meta(self) -> dict:
        sc = self.scenario
        with self.lock:
            first = self.frames.get(min(self.frames)) if self.frames else None
            out = {
                "mode": self.mode, "run": self.run, "source": self.source, "status": self.status,
                "message": self.message, "scenario": sc.name, "description": sc.description,
                "grid": {"nx": self.shape[0], "ny": self.shape[1], "nz": self.shape[2],
                         "size_m": list(sc.grid.size_m), "depths_m": list(sc.grid.depths_m)},
                "vessels": self.vessels, "iterations": sc.run.iterations, "until_p": sc.run.until_p,
                "until_iteration": sc.run.until_iteration, "t_physical_m": sc.sensing.t_physical_m,
                "first": first["iteration"] if first else None, "last": self.last if self.frames else None,
                "ended": self.ended,
            }
        if self.summary is not None:
            s = self.summary
            out["summary"] = {k: s.get(k) for k in ("t80", "t90", "mean_p_initial", "mean_p_final", "iterations",
                                                    "ended", "planner", "sharing", "agents")}
        return out

    def frames_since(self, since: int = 0) -> list[dict]:
        with self.lock:
            return [self.frames[t] for t in sorted(self.frames) if t >= since]

    def map_bytes(self, t: int) -> bytes:
        with self.lock:
            if t not in self.maps:
                raise ViewError(f"no map of iteration {t} (the view has iterations "
                                f"{min(self.maps) if self.maps else '-'} to {self.last})")
            return self.maps[t]

    def explain(self, vessel: str, t: int) -> dict:
        """The last decision of ``vessel`` as of the page's iteration ``t`` (the one made
        at ``t - 1``), in the words of ``orgsearch explain``."""
        if vessel not in self.vessels:
            raise ViewError(f"no vessel {vessel!r} in this run; vessels: {', '.join(self.vessels)}")
        with self.lock:
            if t not in self.frames:
                raise ViewError(f"iteration {t} is not in the view (it has {min(self.frames) if self.frames else '-'}"
                                f" to {self.last})")
            i = t - 1
            d = self.decisions.get((vessel, i))
            if d is None:
                planner = (self.summary or {}).get("planner", "org")
                why = ("the start: no decision yet" if t == 0 else
                       f"planner {planner!r} records no decisions" if planner != "org" else
                       f"{vessel} coasted (no decision from its agent)"
                       if self.frames[t]["vessels"][vessel]["status"] == "coasting" else "no decision recorded")
                return {"vessel": vessel, "iteration": i, "text": f"iteration {t}, vessel {vessel}: {why}"}
            rules_at = rulebase_from_rows(self.rb_rows, vessel, t)
            lines = explain_decision(d, self.ctx, rules_at, self.final_rulebase.get(vessel, []),
                                     self.traj.get((vessel, i)), self.traj.get((vessel, t)))
        return {"vessel": vessel, "iteration": i, "text": "\n".join(lines).rstrip()}

    def t_marks(self) -> dict:
        """t80 / t90 of the frames so far (first iteration with mean P_ND at most 0.2 /
        0.1 of the initial), as summary.json computes them; None if not reached."""
        with self.lock:
            if 0 not in self.frames:  # no start recorded: summary.json's, if this is a replay
                s = self.summary or {}
                return {"t80": s.get("t80"), "t90": s.get("t90")}
            its = sorted(self.frames)
            series = [self.frames[t]["mean_p"] for t in its]
        p0 = series[0]
        out = {}
        for name, share in (("t80", 0.2), ("t90", 0.1)):
            k = first_iteration_below(series, share * p0)
            out[name] = its[k] if k is not None else None
        return out


# -- replay ---------------------------------------------------------------------------
def load_run_folder(run_dir) -> ViewState:
    """A finished run folder as a ViewState (replay)."""
    run = Path(run_dir)
    if not run.is_dir():
        raise ViewError(f"{run} is not a folder")
    if not (run / "summary.json").exists():
        raise ViewError(f"{run} has no summary.json: not a finished run folder (watch a running search live with "
                        f"--connect ENDPOINT --run ID)")
    for f in ("scenario.json", "trajectory.jsonl"):
        if not (run / f).exists():
            raise ViewError(f"{run} has no {f}")
    try:
        summary = json.loads((run / "summary.json").read_text())
        scenario = json.loads((run / "scenario.json").read_text())
        final = json.loads((run / "rulebase.json").read_text()) if (run / "rulebase.json").exists() else {}
    except ValueError as e:
        raise ViewError(f"{run}: {e}") from None
    st = ViewState(scenario, summary.get("run", run.name), "replay", str(run), summary=summary, final_rulebase=final)
    series = summary.get("mean_p_by_iteration")
    if not isinstance(series, list) or not series:
        raise ViewError(f"{run}/summary.json has no mean_p_by_iteration")
    n_it = len(series) - 1
    traj = read_jsonl(run / "trajectory.jsonl", error=ViewError)
    decisions = read_jsonl(run / "decisions.jsonl", error=ViewError)
    rulebase = read_jsonl(run / "rulebase.jsonl", error=ViewError)
    events = read_jsonl(run / "events.jsonl", error=ViewError)
    maps, start = _maps(run, st, n_it)
    by_t: dict[int, dict] = {}
    for r in traj:
        by_t.setdefault(int(r["iteration"]), {}).setdefault("trajectory", []).append(r)
    for r in decisions:
        by_t.setdefault(int(r["iteration"]) + 1, {}).setdefault("decisions", []).append(r)
    for r in rulebase:
        by_t.setdefault(int(r["iteration"]), {}).setdefault("rulebase", []).append(r)
    for r in events:
        by_t.setdefault(min(max(int(r.get("iteration", 0)), 0), n_it), {}).setdefault("events", []).append(r)
    ended = summary.get("ended")
    positions = {vid: (start[vid][:3], start[vid][3]) for vid in st.vessels} if start else None
    for t in range(n_it + 1):
        rows = by_t.get(t, {})
        tr = {r["vessel"]: r for r in rows.get("trajectory", [])}
        if t > 0 or positions is None:
            if set(tr) != set(st.vessels):
                if t == 0:  # no start recorded (a folder written before view.npz): from iteration 1 on
                    continue
                raise ViewError(f"{run}/trajectory.jsonl lacks vessels {sorted(set(st.vessels) - set(tr))} at "
                                f"iteration {t}")
            positions = {vid: (tr[vid]["position"], tr[vid]["heading_deg"]) for vid in st.vessels}
        st._add(t, float(series[t]), maps[t], positions, rows, ended if t == n_it else None)
    return st


def _maps(run: Path, st: ViewState, n_it: int):
    """(map of each iteration 0..n_it, {vessel: (x, y, z, heading)} at the start or None)."""
    view = run / VIEW_FILE
    if view.exists():
        with np.load(view, allow_pickle=False) as z:
            p, shape = z["p"], tuple(int(v) for v in z["shape"])
            ids, start = [str(v) for v in z["vessels"]], z["start"]
        if shape != st.shape or p.shape != (n_it + 1, st.n_cells) or p.dtype != np.uint8:
            raise ViewError(f"{view}: maps of shape {p.shape} ({p.dtype}) for grid {shape}; expected "
                            f"({n_it + 1}, {st.n_cells}) uint8 for grid {st.shape}")
        return list(p), {vid: [float(v) for v in start[k]] for k, vid in enumerate(ids)}
    snap = run / "snapshots.npz"
    if not snap.exists():
        raise ViewError(f"{run} has neither {VIEW_FILE} nor snapshots.npz: no P_ND maps to show")
    with np.load(snap, allow_pickle=False) as z:
        its = sorted(int(k.split("_")[-1]) for k in z.files if k.startswith("p_global_"))
        snaps = {t: quantize_map(z[f"p_global_{t}"]) for t in its}
    out, cur = [], snaps[its[0]]
    for t in range(n_it + 1):
        cur = snaps.get(t, cur)
        out.append(cur)
    return out, None
