"""The run folder (SPEC section 11), written the same way by the local loop and the
world service.

    scenario.json        the resolved scenario
    summary.json         the figures of the run (see :meth:`Recorder.summary`)
    trajectory.jsonl     one row per vessel and iteration
    decisions.jsonl      per vessel and iteration: the winning stimuli (cell, and when the
                         run loop passes them, what the ORG sensed of each) and each
                         rule's firing strength for them (``orgsearch explain``)
    snapshots.npz        P_ND maps every ``snapshot_interval`` iterations and at the end
    view.npz             what ``orgsearch view`` replays beside the rest: the P_ND map of
                         every iteration a byte a cell (``p``: iterations + 1 rows,
                         round(P_ND * 255), ~1 KiB an iteration for paper-fig15 before
                         compression), the grid ``shape``, the ``vessels`` and their
                         ``start`` (x, y, z, heading) at iteration 0
    rules.jsonl          the rule base over time: clusters created, merged, replaced
    rulebase.json        each vessel's rule base at the end
    rulebase.jsonl       the rule base over time as rule text: per vessel, the clusters
                         added or changed (and the ids gone) since the last row, so the
                         rules behind any iteration's decision can be read back
    speculation.jsonl    one row per speculation
    events.jsonl         vessels gone/rejoined, rejected messages, checkpoints
    plots/*.png          the seed's Fig. 8, 9 and 12, the paths
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

from world.measures import mean_time_to_detection

__all__ = ["Recorder", "first_iteration_below", "path_metrics", "winner_properties", "scenario_area", "standard_json",
           "quantize_map", "stop_reason", "VIEW_FILE"]

#: the per-iteration map record of a run folder (``orgsearch view DIR``)
VIEW_FILE = "view.npz"


def quantize_map(p) -> np.ndarray:
    """A P_ND map as one byte a cell, round(P_ND * 255): what viewers draw."""
    return np.rint(np.clip(np.asarray(p, dtype=float), 0.0, 1.0) * 255.0).astype(np.uint8)


def stop_reason(run_spec, iteration: int, mean_p: float) -> str | None:
    """Why a run at ``iteration`` with mean P_ND ``mean_p`` ends now, or None to go on:
    ``until_p`` (the mean P_ND is at most ``run.until_p``), else ``until_iteration``, else
    ``iterations`` (the horizon). The local loop, the baselines and the world service all
    ask this before each iteration, so they stop at the same one."""
    if run_spec.until_p is not None and mean_p <= run_spec.until_p:
        return "until_p"
    if run_spec.until_iteration is not None and iteration >= run_spec.until_iteration:
        return "until_iteration"
    if iteration >= run_spec.iterations:
        return "iterations"
    return None


def first_iteration_below(series, threshold: float):
    for i, v in enumerate(series):
        if v <= threshold:
            return i
    return None


def path_metrics(positions: list, headings: list) -> tuple[float, float]:
    """(path length m, mean |turn| deg per iteration)."""
    p = np.asarray(positions, dtype=float).reshape(-1, 2)
    length = float(np.hypot(*np.diff(p, axis=0).T).sum()) if len(p) > 1 else 0.0
    h = np.asarray(headings, dtype=float)
    turns = np.abs(np.mod(np.diff(h) + 180.0, 360.0) - 180.0) if len(h) > 1 else np.zeros(0)
    return length, float(turns.mean()) if turns.size else 0.0


def winner_properties(stim, winners, prob_scale: float = 1.0, area=None, claim_share: float = 1.0,
                      claim_ahead: int = 0) -> list[dict]:
    """What the vessel sensed of each winning stimulus (flat cell indices ``winners``):
    the condition values its rules fired on; with ``area`` (x0, y0, x1, y1) also EDGE,
    the cell's distance from the nearest edge of the area. ``prob_sensed`` is PROB as the
    rules saw it: with ``claim_share`` below 1 (``org.claim_nearer``), a cell another
    sensed vessel (or its position ``claim_ahead`` steps ahead) is nearer to is marked
    ``claimed`` and its PROB carries the share."""
    from org_agent.sensing import claim_weights, edge_distance

    winners = np.asarray(winners, dtype=np.int64)
    if winners.size == 0 or stim.n == 0:
        return []
    k = np.searchsorted(stim.idx, winners)
    edge = edge_distance(stim.pos[k], area) if area is not None else None
    w = claim_weights(stim, claim_share, claim_ahead)  # the factors SensedBatch gave PROB
    w = np.ones(k.size) if w is None else w[k]
    out = [{"cell": int(stim.idx[j]), "pos": [round(float(v), 3) for v in stim.pos[j]],
            "prob": round(float(stim.prob[j]), 6),
            "prob_sensed": round(min(float(stim.prob[j]) * prob_scale, 1.0) * float(f), 6),
            "dist": round(float(stim.dist[j]), 3),
            "dtheta": round(float(stim.dtheta[j]), 4), "se": round(float(stim.se[j]), 4),
            "last_iter": int(stim.last_iter[j]), "rxss": bool(stim.rxss[j]), **({"claimed": True} if f != 1.0 else {})}
           for j, f in zip(k, w)]
    if edge is not None:
        for s, e in zip(out, edge):
            s["edge"] = round(float(e), 3)
    return out


def scenario_area(scenario) -> tuple[float, float, float, float]:
    """(0, 0, X, Y): the area EDGE is measured from (the grid's extent)."""
    sx, sy, _ = scenario.grid.size_m
    return 0.0, 0.0, float(sx), float(sy)


def _json_default(o):
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, (np.integer,)):
        return int(o)
    if isinstance(o, (np.floating,)):
        return float(o)
    raise TypeError(f"not JSON serialisable: {type(o)}")


def _standard(o, depth: int = 0):
    """``o`` with what standard JSON cannot hold replaced: a non-finite number by null,
    bytes by their hex, anything else unknown by its repr (cut short)."""
    if isinstance(o, float):
        return o if math.isfinite(o) else None
    if isinstance(o, (np.floating, np.integer, np.bool_)):
        return _standard(o.item(), depth)
    if isinstance(o, np.ndarray):
        return _standard(o.tolist(), depth)
    if isinstance(o, (bytes, bytearray)):
        return bytes(o[:256]).hex()
    if depth > 50:
        return None
    if isinstance(o, dict):
        return {str(k): _standard(v, depth + 1) for k, v in o.items()}
    if isinstance(o, (list, tuple)):
        return [_standard(v, depth + 1) for v in o]
    if o is None or isinstance(o, (str, int, bool)):
        return o
    return repr(o)[:200]


def standard_json(obj, **kw) -> str:
    """JSON text of ``obj`` that is standard JSON (RFC 8259: no NaN, no Infinity): the
    fast path when ``obj`` already is, else a cleaned copy (:func:`_standard`)."""
    try:
        return json.dumps(obj, default=_json_default, allow_nan=False, **kw)
    except (TypeError, ValueError):
        return json.dumps(_standard(obj), allow_nan=False, **kw)


class Recorder:
    def __init__(self, scenario, world, out_dir: str | Path, planner: str = "org", sharing: str = "map"):
        self.scenario = scenario
        self.world = world
        self.out = Path(out_dir)
        self.out.mkdir(parents=True, exist_ok=True)
        (self.out / "plots").mkdir(exist_ok=True)
        self.planner = planner
        self.sharing = sharing
        self.vessel_ids = list(world.vessel_ids)
        self.mean_p = [world.mean_p()]
        self.mean_p_sensed = [world.mean_p_sensed()]
        self.pos = [world.pos()]
        self.positions = {v: [world.vessels[v].position[:2]] for v in self.vessel_ids}
        self.headings = {v: [world.vessels[v].heading_deg] for v in self.vessel_ids}
        self.corrections = {v: [] for v in self.vessel_ids}
        self.coasted = {v: [] for v in self.vessel_ids}
        self.centroids = {v: [] for v in self.vessel_ids}
        self.snapshots = {"p_global_0": world.p_global.copy()}
        self.maps = [quantize_map(world.p_global)]
        self.start = {v: [*world.vessels[v].position, world.vessels[v].heading_deg] for v in self.vessel_ids}
        #: when set (a list per file), every row written is also kept here until taken
        #: (:meth:`take_rows`): the world service sends them to viewers
        self.pending: dict[str, list[str]] | None = None
        self.spec_count = 0
        self.adopted = 0
        self.spec_wall = 0.0
        self._files = {name: open(self.out / f"{name}.jsonl", "w") for name in self.FILES}
        self._rulebase_last: dict[str, dict] = {}
        (self.out / "scenario.json").write_text(scenario.model_dump_json(indent=2))

    FILES = ("trajectory", "decisions", "rules", "speculation", "events", "rulebase")
    _STATE = ("mean_p", "mean_p_sensed", "pos", "positions", "headings", "corrections", "coasted", "centroids",
              "snapshots", "spec_count", "adopted", "spec_wall", "_rulebase_last", "maps", "start")

    def to_state(self) -> dict:
        """What a checkpoint keeps: the accumulated figures and the length of every
        .jsonl file (flushed), so that :meth:`resume` continues the folder exactly."""
        for f in self._files.values():
            f.flush()
        return {**{k: getattr(self, k) for k in self._STATE},
                "offsets": {name: f.tell() for name, f in self._files.items()}}

    @classmethod
    def resume(cls, scenario, world, out_dir, state: dict, planner: str = "org", sharing: str = "map") -> "Recorder":
        """A recorder continuing a run folder from :meth:`to_state`: the .jsonl files are
        cut back to their length at the checkpoint."""
        rec = cls.__new__(cls)
        rec.scenario, rec.world, rec.out, rec.planner, rec.sharing = scenario, world, Path(out_dir), planner, sharing
        rec.vessel_ids = list(world.vessel_ids)
        for k in cls._STATE:
            # a checkpoint from before POS (or the view's maps) was recorded: that history is unknown
            setattr(rec, k, state[k] if k in state else {"pos": [None] * len(state["mean_p"]), "maps": None,
                                                         "start": None}[k])
        rec.pending = None
        rec._files = {}
        for name in cls.FILES:
            f = open(rec.out / f"{name}.jsonl", "r+")
            f.truncate(int(state["offsets"][name]))
            f.seek(0, 2)
            rec._files[name] = f
        return rec

    def _write(self, name: str, row: dict) -> None:
        line = standard_json(row, separators=(",", ":"))
        self._files[name].write(line + "\n")
        if self.pending is not None and name in self.pending:
            self.pending[name].append(line)

    def take_rows(self) -> dict[str, list[str]]:
        """The rows written since the last call, per file (``pending`` files only)."""
        out = {k: v for k, v in (self.pending or {}).items() if v}
        if self.pending is not None:
            self.pending = {k: [] for k in self.pending}
        return out

    def stop_reason(self) -> str | None:
        """:func:`stop_reason` of the run as recorded so far."""
        return stop_reason(self.scenario.run, len(self.mean_p) - 1, self.mean_p[-1])

    def event(self, row: dict) -> None:
        self._write("events", row)

    def rule_events(self, vessel: str, events: list[dict]) -> None:
        for ev in events:
            self._write("rules", {"vessel": vessel, **ev})

    def rulebase(self, vessel: str, iteration: int, rules: list[dict]) -> None:
        """Record the vessel's rule base (``Org.rule_base()``) as of ``iteration`` (the
        world's clock after the step): the clusters new or changed since the last row."""
        last = self._rulebase_last.get(vessel, {})
        now = {int(r["cluster"]): r for r in rules}
        changed = [r for cid, r in now.items() if last.get(cid) != r]
        gone = sorted(cid for cid in last if cid not in now)
        if changed or gone or vessel not in self._rulebase_last:
            self._write("rulebase", {"iteration": iteration, "vessel": vessel, "changed": changed, "gone": gone})
        self._rulebase_last[vessel] = now

    def speculation(self, entry: dict) -> None:
        self.spec_count += 0 if entry.get("skipped") else 1
        self.adopted += 1 if entry.get("adopted") is not None else 0
        self.spec_wall += float(entry.get("wall_s", 0.0))
        self._write("speculation", entry)

    def iteration(self, it: int, states: dict, moves: dict, decisions: dict, coasted: set = frozenset(),
                  sensed: dict | None = None) -> None:
        """Record iteration ``it`` (the world's clock after the step). ``sensed``: per
        vessel, :func:`winner_properties` of its decision."""
        w = self.world
        self.mean_p.append(w.mean_p())
        self.mean_p_sensed.append(w.mean_p_sensed())
        self.pos.append(w.pos())
        for vid in self.vessel_ids:
            st = states.get(vid, w.vessels[vid])
            mv = moves.get(vid)
            d = decisions.get(vid)
            self.positions[vid].append(st.position[:2])
            self.headings[vid].append(st.heading_deg)
            corr = None
            if mv is not None:
                corr = math.hypot(mv.velocity[0] - st.velocity[0], mv.velocity[1] - st.velocity[1])
                self.corrections[vid].append(corr)
            if vid in coasted:
                self.coasted[vid].append(it)
            row = {"iteration": it, "vessel": vid, "position": st.position, "velocity": st.velocity,
                   "heading_deg": st.heading_deg, "sonar_depth_m": st.sonar_depth_m,
                   "attention": mv.attention if mv is not None else None,
                   "requested": mv.velocity if mv is not None else None,
                   "correction_m": corr, "coasted": vid in coasted,
                   "mean_p_view": float(w.view(vid).mean())}
            if d is not None:
                row.update({"centroid": d.centroid, "intended": d.intended, "n_sensed": d.n_sensed,
                            "n_reacting": d.n_reacting, "lt_goals": d.lt_goals,
                            "predicted_change": d.predicted_change})
                self.centroids[vid].append(d.centroid)
                self._write("decisions", {"iteration": it - 1, "vessel": vid, "winners": d.winners,
                                          "indicator": np.round(d.winner_indicator, 6),
                                          "strengths": np.round(d.winner_strengths, 6), "rules": d.rule_ids,
                                          "lt": d.lt_trace, "attention": mv.attention if mv is not None else None,
                                          "n_sensed": d.n_sensed, "n_reacting": d.n_reacting,
                                          "prob_scale": d.prob_scale,
                                          **({"stimuli": sensed[vid]} if sensed and vid in sensed else {})})
            self._write("trajectory", row)
        if self.maps is not None:
            self.maps.append(quantize_map(w.p_global))
        if it % self.scenario.run.snapshot_interval == 0:
            self._snapshot(it)

    def _snapshot(self, it: int) -> None:
        self.snapshots[f"p_global_{it}"] = self.world.p_global.copy()
        if self.sharing == "none":
            for vid in self.vessel_ids:
                self.snapshots[f"p_{vid}_{it}"] = self.world.p_view[vid].copy()

    def summary(self, wall_s: float, extra: dict | None = None) -> dict:
        p0 = self.mean_p[0]
        paths, turns, corr = {}, {}, {}
        for vid in self.vessel_ids:
            paths[vid], turns[vid] = path_metrics(self.positions[vid], self.headings[vid])
            c = self.corrections[vid]
            corr[vid] = float(np.mean(c)) if c else 0.0
        t90 = first_iteration_below(self.mean_p, 0.1 * p0)
        s = {
            "scenario": self.scenario.name,
            "planner": self.planner,
            "agents": len(self.vessel_ids),
            "vessels": self.vessel_ids,
            "sharing": self.sharing,
            "seed": self.world.seed,
            "iterations": len(self.mean_p) - 1,
            "dt_s": self.scenario.physics.dt_s,
            "sonar_model": self.scenario.sonar.model,
            "mean_p_initial": p0,
            "mean_p_final": self.mean_p[-1],
            "mean_p_by_iteration": self.mean_p,
            "mean_p_sensed_by_iteration": self.mean_p_sensed,
            "t80": first_iteration_below(self.mean_p, 0.2 * p0),
            "t90": t90,
            "pos_by_iteration": self.pos,
            "mean_time_to_detection": (mean_time_to_detection(self.pos)
                                       if all(v is not None for v in self.pos) else None),
            "path_length_m": paths,
            "mean_abs_turn_deg": turns,
            "filter_corrections_m": corr,
            "path_length_to_t90_m": {v: path_metrics(self.positions[v][:t90 + 1], self.headings[v][:t90 + 1])[0]
                                     for v in self.vessel_ids} if t90 is not None else None,
            "coasted_iterations": self.coasted,
            "speculations": self.spec_count,
            "alternates_adopted": self.adopted,
            "speculation_wall_share": (self.spec_wall / wall_s) if wall_s > 0 else 0.0,
            "wall_s": wall_s,
            "ended": self.stop_reason() or "stopped",
        }
        if extra:
            s.update(extra)
        return s

    def finish(self, wall_s: float, rulebases: dict, extra: dict | None = None, plots: bool = True) -> dict:
        it = len(self.mean_p) - 1
        if f"p_global_{it}" not in self.snapshots:
            self._snapshot(it)
        for f in self._files.values():
            f.close()
        np.savez_compressed(self.out / "snapshots.npz", **self.snapshots,
                            grid_shape=np.asarray(self.world.grid.shape))
        if self.maps is not None and self.start is not None:
            np.savez_compressed(self.out / VIEW_FILE, p=np.stack(self.maps), shape=np.asarray(self.world.grid.shape),
                                vessels=np.asarray(self.vessel_ids), start=np.asarray(
                                    [self.start[v] for v in self.vessel_ids], dtype=float).reshape(-1, 4))
        (self.out / "rulebase.json").write_text(standard_json(rulebases, indent=1))
        summary = self.summary(wall_s, extra)
        (self.out / "summary.json").write_text(standard_json(summary, indent=1))
        if plots:
            from services.runs.plots import plot_run

            plot_run(self.out)
        return summary
