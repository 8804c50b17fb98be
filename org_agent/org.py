"""The ORG: one iteration of Fig. 2 (SPEC section 5).

1. Sense: every stimulus within T_virtual REACTs (in a fleet, a cell another sensed
   vessel is nearer to counts for less: org.claim_nearer); the top N by membership
   indicator are the attention focus (a fleet's vessel takes the top N water columns,
   each by its best cell: org.attend_columns); their effects become velocities and are
   averaged.
2. Long-term: the dynamic goal is learned, the goals react and their reaction is
   averaged with the reactive one (or drives alone when fewer than MinRtStimuli react,
   or when nothing sensed is worth reacting to: then the goal is far water recalled from
   the internal map, org.recall_below).
3. Decision: self-reflection, then the move goes to the world; :meth:`Org.observe`
   learns from what the environment filter made of it.

An ORG holds no world: it sees :class:`world.Stimuli` and returns a :class:`world.Move`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from org_agent.action import attention_change, dist_effect_to_velocity, mean
from org_agent.decision import constraint_rule, internal_longterm, self_reflect
from org_agent.longterm import (claimed_goal, current_waypoint, goal_from_stimulus, longterm_reaction,
                               reach_waypoints, recall_goal, static_goal)
from org_agent.memory import Core
from org_agent.properties import EXTERNAL, INTERNAL, LONGTERM, REACTIVE, P, PropertySpace
from org_agent.rules import instincts_for, parse_rule, rule_text
from org_agent.sensing import PEER_TYPE, SensedBatch, area_of, attention_focus, peer_batch
from org_agent.symbols import PropertyObject
from schemas.scenario import SEED_LONGTERM_RULE, Scenario
from world.grid import Grid
from world.physics import Move, VesselState

__all__ = ["Org", "Decision"]


@dataclass
class Decision:
    move: Move
    iteration: int
    n_sensed: int
    n_reacting: int
    winners: np.ndarray  # flat cell indices of the attention focus
    winner_indicator: np.ndarray
    winner_strengths: np.ndarray  # (W, J) firing strength of each rule for each winner
    rule_ids: list
    centroid: tuple | None
    intended: tuple  # velocity before self-reflection
    requested: tuple  # velocity sent to the world
    lt_goals: int
    lt_trace: list = field(default_factory=list)
    predicted_change: tuple | None = None
    prob_scale: float = 1.0  # the stimuli's PROB was their P_ND times this (relative_prob)


class _ScaledMap:
    """``internal_map * scale``, read one cell at a time (long-term goals read a few
    cells; scaling the whole map each iteration is a pass over every cell)."""

    __slots__ = ("map", "scale")

    def __init__(self, internal_map: np.ndarray, scale: float):
        self.map, self.scale = internal_map, scale

    def __getitem__(self, i):
        return self.map[i] * self.scale


#: the idle ORG's rules are numbered from here, apart from the main memory's clusters
IDLE_CLUSTER_IDS = 1_000_000


def _learn_rules(core: Core, texts, obj_type: int, origin: str) -> None:
    """LEARN each rule text into ``core`` as a protected cluster, at iteration 0."""
    for text in texts:
        mo = parse_rule(text, core.space, obj_type, origin=origin)
        mo.protected = True
        core.learn(mo, 0)


class Org:
    def __init__(self, scenario: Scenario, vessel_id: str, vessel_index: int, space: PropertySpace,
                 n_cells: int, seed: int | None = None, designer_rules: bool = True):
        """``designer_rules`` False: the memory starts empty, for a caller that loads a
        state next (:meth:`load_state` replaces the whole memory, so the designer's rules
        learned here would be thrown away; the idle ORG's rules, which no state carries,
        are learned either way)."""
        self.scenario = scenario
        self.spec = scenario.org
        self.vessel_id = vessel_id
        self.vessel_index = vessel_index
        self.seed = scenario.run.seed if seed is None else int(seed)
        self.space = space
        self.area = area_of(space)  # what EDGE is measured from
        o = self.spec
        # a human pattern is followed however far its next waypoint lies: with static
        # goals the seed's long-term rule (distance-free) joins the long-term rules
        lt_rules = list(o.longterm_rules)
        if o.static_goals and SEED_LONGTERM_RULE not in lt_rules:
            lt_rules.append(SEED_LONGTERM_RULE)
        lt_extra = len(lt_rules) + len(o.static_goals)
        separation = o.separation_rules if o.separation else []
        self.core = Core(space, o.max_rt_clusters + len(separation), o.max_lt_clusters + lt_extra,
                         o.expansion_threshold, o.expansion_decay, o.variant)
        if designer_rules:
            _learn_rules(self.core, instincts_for(o.instincts, space), EXTERNAL | REACTIVE, "instinct")
            _learn_rules(self.core, separation, PEER_TYPE, "instinct")
            _learn_rules(self.core, lt_rules, EXTERNAL | LONGTERM, "rule")
            for xyz in o.static_goals:
                self.core.learn(static_goal(xyz), 0)
        # the idle ORG's long-term rules, in a memory of their own (they react to the
        # goals remembered in self.core's long-term row)
        self.idle_core = None
        if o.idle_longterm_rules:
            self.idle_core = Core(space, 1, len(o.idle_longterm_rules), o.expansion_threshold, o.expansion_decay,
                                  o.variant)
            self.idle_core.next_id = IDLE_CLUSTER_IDS  # ids of their own: the rule base and explain tell them apart
            _learn_rules(self.idle_core, o.idle_longterm_rules, EXTERNAL | LONGTERM, "rule")
        self.num_objects = o.num_objects
        #: the sonar depth the ORG asks for (its SNR_DEPTH, an internal parameter that
        #: speculation may change); None: the vessel's, as it is
        self.sonar_depth: float | None = None
        self.prob: float | None = None
        self.dprob = 0.0
        self.internal_map = np.full(n_cells, np.nan)
        #: the cells where a return was registered (RxSS) when last sensed: a recalled goal
        #: is never one of them (their P_ND no ping reduces)
        self.returns_seen = np.zeros(n_cells, dtype=bool)
        grid = Grid.from_spec(scenario.grid)
        self._grid_shape = grid.shape
        #: a fleet's vessel attends to water columns, a vessel alone to cells (org.attend_columns)
        self._by_column = bool(o.attend_columns) and len(scenario.vessels) > 1
        #: a fleet's vessel aiming at the reach: searched water carries no signal excess
        #: (org.fleet_reach_aim, org_agent.sensing._sir)
        self._searched_sir = bool(o.fleet_reach_aim) and len(scenario.vessels) > 1 and space.sir_reach > 0
        self._cell_pos = grid.positions() if grid.n == n_cells else None  # what recall_goal reads
        self._reach_cols = int(round(space.t_physical / grid.cell_x))
        self.iteration = 0
        self.v_prev = np.zeros(2)
        self.pending: tuple | None = None
        self.speculations = 0
        self.alternates_adopted = 0
        self.shared_ids: list[int] = []  # rules already offered to other vessels (map+rules)
        self.fresh_goals: list = []  # new dynamic goals not yet offered (share_goals)

    # -- one iteration -----------------------------------------------------------------
    def state_object(self, vessel: VesselState) -> PropertyObject:
        """The ORG's own state as an INTERNAL|REACTIVE PropertyObject (Initdata.m)."""
        s = PropertyObject(INTERNAL | REACTIVE)
        s.set(P.POS, vessel.position).set(P.DPOS, vessel.velocity)
        s.set(P.PROB, self.prob if self.prob is not None else 0.0).set(P.DPROB, self.dprob)
        s.set(P.SNR_DEPTH, vessel.sonar_depth_m).set(P.NUM_OBJECTS, self.num_objects)
        s.set(P.THETA, vessel.heading_deg).set(P.SPECULATE, 1.0 if self.scenario.speculation.enabled else 0.0)
        return s

    def decide(self, stim) -> Decision:
        """React to what the vessel senses and return the intended move."""
        vessel: VesselState = stim.vessel
        self.iteration = stim.iteration
        self.fresh_goals = []  # offered in the iteration they are found, or not at all
        org_xy = np.asarray(vessel.position[:2], dtype=float)
        self.v_prev = np.asarray(vessel.velocity[:2], dtype=float)
        space = self.space

        # PROB: mean P_ND of what it senses; PROB' its change
        if stim.n:
            p = float(mean(stim.prob))
            self.dprob = 0.0 if self.prob is None else p - self.prob
            self.prob = p
            self.internal_map[stim.idx] = stim.prob
            self.returns_seen[stim.idx] = np.asarray(stim.rxss, dtype=bool)

        # 1. sense and attend
        scale = 1.0
        if self.spec.relative_prob:
            top = np.fmax.reduce(self.internal_map) if self.internal_map.size else np.nan  # NaN skipped
            if not np.isfinite(top):  # nothing known, or an infinity: the largest finite value, if any
                known = self.internal_map[np.isfinite(self.internal_map)]
                top = known.max() if known.size else 0.0
            top = float(top)
            scale = 1.0 / top if top > 1e-6 else 1.0
        self.prob_scale = scale
        batch = SensedBatch(stim, scale, self.area, self.spec.claim_nearer, self.spec.claim_ahead_steps,
                            self._searched_sir)
        r = self.core.react(batch)
        ddist, ok = r.effect(P.DDIST)
        indicator = np.where(ok & (r.indicator >= self.spec.min_firing), r.indicator, 0.0)  # no NaN
        reacting = indicator > 0
        n_reacting = int(np.count_nonzero(reacting))
        nz = self._grid_shape[2]
        cols = stim.idx // nz if self._by_column else None  # a cell's water column (world.grid)
        win = attention_focus(indicator, self.num_objects, finite=True, groups=cols, group_size=nz)
        v_rt = None
        if win.size:
            v_rt = mean(dist_effect_to_velocity(space, org_xy, stim.pos[win], ddist[win, 0]), axis=0)
            dnum, okn = r.effect(P.DNUM_OBJECTS)
            if np.count_nonzero(okn[win]):
                self.num_objects = attention_change(space, self.num_objects, float(mean(dnum[win][okn[win], 0])))

        # an ORG whose best winner that is not a registered return fires below recall_below
        # has nothing worth reacting to: it is idle, and recalls far water as its goal
        recall = False
        if self.spec.recall_below > 0 and self.spec.dynamic_lt_goals and win.size:
            real = win[~np.asarray(stim.rxss, dtype=bool)[win]]
            recall = bool(real.size == 0 or indicator[real[0]] < self.spec.recall_below)

        # 2. long-term goals: the best-ranked stimulus beyond T_physical joins the list
        if self.spec.dynamic_lt_goals and stim.n:
            # the largest indicator beyond T_physical, the lowest index among equals (the
            # indicator is >= 0, so 0 elsewhere leaves the choice as it is); while the best
            # winner fires below goal_by_prob_below, the largest PROB instead; a registered
            # return is passed over with goals_skip_returns
            beyond = stim.dist > space.t_physical
            if win.size and indicator[win[0]] < self.spec.goal_by_prob_below:
                far = np.where(beyond, batch.source(PropertySpace.cols(P.PROB).start), 0.0)
            else:
                far = np.where(beyond, indicator, 0.0)
            if self.spec.goals_skip_returns:
                far[np.asarray(stim.rxss, dtype=bool)] = 0.0
            best = int(far.argmax())
            # the recalled water must beat what the sensed goal was ranked by (PROB while
            # weak; when a registered return holds attention up, its indicator: as measured)
            recalled = recall_goal(self.internal_map, self._grid_shape, self._cell_pos, org_xy, space.t_virtual,
                                   self._reach_cols, scale, float(far[best]), self.returns_seen) \
                if recall and self._cell_pos is not None else None
            # a fleet's vessel that senses another: the densest water it claims (its share;
            # None without another sensed vessel, so a vessel alone keeps VI.C.1's goal)
            claimed = claimed_goal(self.internal_map, self._grid_shape, self._cell_pos, org_xy, stim.others,
                                   space.t_physical, space.t_virtual, self._reach_cols, scale, self.returns_seen) \
                if recalled is None and self.spec.claimed_goal and self._cell_pos is not None else None
            if recalled is not None:
                self.core.learn(recalled, self.iteration)
            elif claimed is not None:
                self.core.learn(claimed, self.iteration)
            elif far[best] > 0:
                goal = goal_from_stimulus(batch, int(best), int(stim.idx[best]))
                ev = self.core.learn(goal, self.iteration)
                if self.spec.share_goals and ev.get("event") in ("created", "replaced"):
                    self.fresh_goals.append(goal)  # offered to the fleet with the fresh rules
        reach_waypoints(self.core, org_xy, self.spec.waypoint_radius_m)
        following = current_waypoint(self.core) is not None
        idle = (n_reacting < self.spec.min_rt_stimuli or recall) and not following
        v_lt, n_goals, lt_trace = longterm_reaction(self.core, space, org_xy, _ScaledMap(self.internal_map, scale),
                                                    self.spec.lt_min_membership,
                                                    self.idle_core if idle else None)
        if (following or idle) and v_lt is not None:
            v = v_lt  # a human pattern being followed, or too little to react to
        elif v_rt is not None and v_lt is not None:
            v = (v_rt + v_lt) / 2.0
        elif v_rt is not None:
            v = v_rt
        else:
            v = v_lt if v_lt is not None else self.v_prev.copy()

        # separation instincts: other searchers (vessels, the boundary's images) react
        # without ranking, like long-term goals; their pushes add up. A waypoint of the
        # pattern may lie near the edge: the images wait while one is followed
        if self.spec.separation:
            peers = peer_batch(space, org_xy, stim.others, self.spec.boundary_images and not following, self.area)
            if peers.n:
                rp = self.core.react(peers)
                dd, okp = rp.effect(P.DDIST)
                if np.count_nonzero(okp):
                    v = np.asarray(v, dtype=float) + np.add.reduce(dist_effect_to_velocity(
                        space, org_xy, peers.values[okp][:, space.cols(P.POS)], dd[okp, 0]), axis=0)

        # 3. decision: self-reflection
        intended = np.asarray(v, dtype=float)
        requested, predicted = intended, None
        if self.spec.self_reflect:
            requested, predicted = self_reflect(self.core, intended, self.v_prev)
            # the state object only when an internal long-term rule can react to it
            rl = internal_longterm(self.core, self.state_object(vessel)) \
                if self.core.can_react(INTERNAL | LONGTERM) else None
            if rl is not None:
                # a rule's DPOS effect is normalised like every derivative effect of the
                # rule language (rules.py): applied, it is scaled by the range of DPOS
                dpos, okp = rl.effect(P.DPOS)
                if okp[0]:
                    requested = requested + dpos[0, :2] * space.range_hi(P.DPOS)
                dnum, okn = rl.effect(P.DNUM_OBJECTS)
                if okn[0]:
                    self.num_objects = attention_change(space, self.num_objects, float(dnum[0, 0]))
        self.pending = (intended.copy(), self.v_prev.copy())
        centroid = tuple(mean(stim.pos[win], axis=0).tolist()) if win.size else None  # Python floats
        depth = vessel.sonar_depth_m if self.sonar_depth is None else self.sonar_depth
        move = Move(velocity=(float(requested[0]), float(requested[1])), sonar_depth_m=depth,
                    attention=self.num_objects)
        return Decision(move, self.iteration, stim.n, n_reacting, stim.idx[win], indicator[win],
                        r.strengths[win] if r.strengths.size else np.zeros((win.size, 0)), r.cluster_ids,
                        centroid, (float(intended[0]), float(intended[1])), move.velocity, n_goals, lt_trace,
                        None if predicted is None else (float(predicted[0]), float(predicted[1])), scale)

    def observe(self, filtered: VesselState) -> dict | None:
        """Learn from the environment filter's correction of the last move."""
        if self.pending is None:
            return None
        intended, v_prev = self.pending
        self.pending = None
        if not self.spec.learn_constraints:
            return None
        mo = constraint_rule(intended, v_prev, filtered.velocity[:2])
        if mo is None:
            return None
        return self.core.learn(mo, filtered.iteration)

    # -- sharing (map+rules) -----------------------------------------------------------
    def fresh_rules(self) -> list[dict]:
        """Rules for external stimuli this ORG found by speculation and has not shared
        yet, in memory order; marks them shared. Constraint rules stay the vessel's own.
        With ``share_goals``, also the dynamic goals LEARN created in this iteration."""
        from org_agent.memory import _mo_to_state

        row = self.core.rows["rt"]
        out = []
        for cid, mo in zip(row.ids, row.items):
            if mo.origin == "speculation" and mo.effect is not None and mo.condition.type == EXTERNAL | REACTIVE \
                    and cid not in self.shared_ids:
                self.shared_ids.append(cid)
                out.append(_mo_to_state(mo))
        out.extend(_mo_to_state(g) for g in self.fresh_goals)
        self.fresh_goals = []
        return out

    def learn_shared(self, rules: list[dict], sender: str, iteration: int) -> list[dict]:
        """LEARN rules another vessel shared; returns the core's events."""
        from org_agent.memory import _mo_from_state

        events = []
        for st in rules:
            mo = _mo_from_state(st)
            mo.origin, mo.label, mo.merge_count, mo.protected = "shared", f"shared by {sender}", 0, False
            ev = self.core.learn(mo, iteration)
            if ev.get("cluster", -1) > 0:
                self.shared_ids.append(ev["cluster"])  # never echoed back
            events.append(ev)
        return events

    # -- knowledge and state -----------------------------------------------------------
    def knowledge(self) -> dict:
        """What speculation may hand over: memory and parameters, not the vessel's state."""
        return {"core": self.core.to_state(), "num_objects": self.num_objects, "sonar_depth": self.sonar_depth,
                "shared_ids": list(self.shared_ids)}

    def adopt(self, knowledge: dict) -> None:
        depth = knowledge.get("sonar_depth")  # checked first: a refused knowledge changes nothing
        if depth is not None:
            depth = float(depth)
            if not math.isfinite(depth) or depth < 0:
                raise ValueError(f"knowledge: sonar depth {depth!r} is not a depth")
        history = self.core.history
        self.core.load_state(knowledge["core"])
        self.core.history = history
        self.num_objects = int(knowledge["num_objects"])
        self.sonar_depth = depth
        self.shared_ids = [int(v) for v in knowledge.get("shared_ids", [])]

    def to_state(self) -> dict:
        return {"knowledge": self.knowledge(), "prob": self.prob, "dprob": self.dprob,
                "internal_map": self.internal_map.copy(), "returns_seen": self.returns_seen.copy(),
                "iteration": self.iteration,
                "speculations": self.speculations, "alternates_adopted": self.alternates_adopted,
                "vessel_id": self.vessel_id, "vessel_index": self.vessel_index, "seed": self.seed,
                "sweep_width_m": self.space.sweep_width, "sir_reach_db": self.space.sir_reach}

    def load_state(self, state: dict) -> None:
        self.adopt(state["knowledge"])
        self.prob = state["prob"]
        self.dprob = float(state["dprob"])
        self.internal_map = np.asarray(state["internal_map"], dtype=float).copy()
        seen = state.get("returns_seen")  # (a state from before it was kept: none seen)
        self.returns_seen = np.zeros(self.internal_map.size, dtype=bool) if seen is None else \
            np.asarray(seen, dtype=bool).copy()
        self.iteration = int(state["iteration"])
        self.speculations = int(state["speculations"])
        self.alternates_adopted = int(state["alternates_adopted"])

    def rule_base(self) -> list[dict]:
        """Every cluster as rule text, with its origin and merge count; the idle ORG's
        long-term rules as row ``lt-idle``."""
        out = []
        rows = list(self.core.rows.items())
        if self.idle_core is not None:
            rows.append(("lt-idle", self.idle_core.rows["lt"]))
        for name, row in rows:
            for slot, (cid, mo) in enumerate(zip(row.ids, row.items)):
                out.append({"row": name, "slot": slot, "cluster": cid, "origin": mo.origin,
                            "merge_count": mo.merge_count, "last_iter": mo.last_iter, "protected": mo.protected,
                            "label": mo.label, "rule": rule_text(mo)})
        return out
