"""The core's memory and its three modes: LEARN, REACT, RECALL (section VI, Appendix A).

Memory has a reactive row (rules whose condition type has the REACTIVE bit; max 10
clusters) and a long-term row (max 5 plus the static long-term goals and rules).

LEARN clusters a MemoryObject into its row. With m the best membership of the input to
the row's clusters and T_e the row's expansion threshold:
- m < T_e and the row not full: a new cluster;
- m < T_e and full: the cluster of least relevance
  R_j = (1 - m_j) + iter_j / iter_now + mergecount_j + E_j + O_j is replaced (E: has an
  effect; O: same type as the input); a cluster with an effect is only replaced by an
  input with an effect, and protected clusters (instincts) never are;
- otherwise the input merges into the best match: U <- U - U m + U_in m, for condition
  and effect, merge count + 1, iteration updated.
Memberships are taken to clusters of the same kind: a rule (with an effect) to rules, a
remembered stimulus (condition only) to remembered stimuli, so a goal never dissolves
into the rule that makes it attractive (the listing merges only when both have effects).
T_e decays on each creation or replacement: T_e <- T_e - alpha T_e exp(-1/N),
N = max(1, clusters).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from org_agent.fuzzy import (SMALL, MembershipPlan, PlanStructure, ReactionPlan, block_size, membership, react_blocks,
                             react_small, reaction, reaction_blocks)
from org_agent.properties import N_PROPS, REACTIVE, P, PropertySpace
from org_agent.symbols import MemoryObject, PropertyObject, StimulusBatch

__all__ = ["Core", "Row", "Reaction"]


@dataclass
class Reaction:
    """The core's reaction to a batch: effect values over ``cols`` and the membership
    indicator (the largest m_j over clusters with an effect) of each input."""

    cols: np.ndarray
    values: np.ndarray  # (S, C')
    valid: np.ndarray  # (S, C')
    indicator: np.ndarray  # (S,)
    strengths: np.ndarray  # (S, J) membership to each cluster with an effect of the inputs' type
    cluster_ids: list  # (J,) ids of those clusters
    #: position of each of ``cols`` by column, if known (else looked up)
    col_index: dict | None = field(default=None, repr=False, compare=False)

    def effect(self, p: P):
        """(values (S, size), valid (S,)) of property ``p``; all invalid where absent."""
        c = PropertySpace.cols(p)
        size = c.stop - c.start
        if self.col_index is not None:
            i = self.col_index.get(c.start)
            found = i is not None and i + size <= len(self.cols)
        else:
            i = int(np.searchsorted(self.cols, c.start))
            found = not (i + size > len(self.cols) or self.cols[i] != c.start)
        if not found:
            S = self.indicator.shape[0]
            return np.zeros((S, size)), np.zeros(S, dtype=bool)
        return self.values[:, i:i + size], self.valid[:, i]

    @property
    def null(self) -> bool:
        return not np.count_nonzero(self.valid)


def _plan_type(key: tuple) -> int:
    """The input type of a key of ``Row._eplans`` (("sel", t), ("m", space, effect_only,
    t, active) or ("r", space, t))."""
    return key[{"sel": 1, "m": 3, "r": 2}[key[0]]]


def _frozen(*arrays):
    for a in arrays:
        if isinstance(a, np.ndarray):
            a.setflags(write=False)
    return arrays


class Row:
    """One memory row: a list of clusters and cached arrays over them.

    Everything cached here (the stacked arrays, and the fuzzy core's per-row plans:
    what Eq. 2 and Eq. 3 need that does not depend on the input values) is dropped by
    :meth:`changed`, which every change of the row's clusters calls."""

    def __init__(self, name: str, capacity: int, t_e: float):
        self.name = name
        self.capacity = capacity
        self.t_e = t_e
        self.items: list[MemoryObject] = []
        self.ids: list[int] = []
        self._cache = None
        self._plans: dict = {}
        # what REACT caches over the clusters with an effect only (their slots, membership
        # and reaction plans, their types): kept by changed(effects=False)
        self._eplans: dict = {}
        # plans by everything they are computed from (the clusters' arrays, the input's
        # active set and type), kept across changes: a change to other clusters of the
        # row (a goal refreshed or learned) leaves the plans of its rules valid
        self._by_content: dict = {}
        self._structures: dict = {}  # PlanStructure by active sets and types (fuzzy.PlanStructure)

    def __len__(self):
        return len(self.items)

    def changed(self, effects: bool = True, types=None, same_slots: bool = False):
        """Drop what is cached over the row's clusters. ``effects=False``: the change
        touched only clusters without an effect (before and after: a goal refreshed,
        learned, merged or replaced by another goal, a waypoint reached), so the slots
        of the clusters with an effect and their contents are as they were and what is
        cached over them alone stays. ``types``: the condition types of every cluster
        the change touched, before and after (a merge: its cluster's; a replacement: the
        old one's and the new one's; a new last slot: its own). REACT's plans and slots
        for inputs of another type hold only clusters of that type, none of which
        changed or moved, so they stay (a constraint rule merged every iteration leaves
        the external rules' plans as they were). ``same_slots``: which clusters have an
        effect did not change either (a rule merged into a rule), so the slots of the
        clusters with an effect and their types stay too."""
        self._cache = None
        self._plans = {}
        if not effects:
            return
        if types is None:
            self._eplans = {}
            return
        drop = {int(t) for t in types}
        kept = ("sel", "types") if same_slots else ()
        self._eplans = {k: v for k, v in self._eplans.items()
                        if k in kept or (isinstance(k, tuple) and _plan_type(k) not in drop)}

    def values_changed(self, j: int) -> None:
        """Cluster ``j``'s condition and effect values changed, and nothing else: its
        active sets and type are as they were, and it had and has an effect (a rule
        merged into a rule on the properties both have, e.g. the constraint rule learned
        every iteration). The stacked arrays and REACT's plans for its type get the new
        row (``MembershipPlan.patched``, ``ReactionPlan.patched``: the bits of plans built
        anew) instead of being dropped; LEARN's and RECALL's plans over every cluster are
        dropped, as :meth:`changed` drops them."""
        mo = self.items[j]
        if self._cache is not None:
            cv, ca, types, ev, ea, has = self._cache
            cv, ev = cv.copy(), ev.copy()
            cv[j], ev[j] = mo.condition.values, mo.effect.values
            self._cache = (cv, ca, types, ev, ea, has)
        self._plans = {}
        t = int(mo.condition.type)
        sel = self._eplans.get(("sel", t))
        pos = [k for k, s in enumerate(sel.tolist()) if s == j] if sel is not None else ()
        for key, got in list(self._eplans.items()):
            if not isinstance(key, tuple) or key[0] == "sel" or _plan_type(key) != t:
                continue
            if len(pos) != 1:  # the slots are not known: built anew when asked
                del self._eplans[key]
            elif key[0] == "m":
                self._eplans[key] = got.patched(int(pos[0]), mo.condition.values) if got.live else got
            else:
                self._eplans[key] = (got[0].patched(int(pos[0]), mo.effect.values), got[1])

    def effect_types(self) -> frozenset:
        """The condition types of the clusters with an effect (an input of another type
        matches none of them: REACT gives m 0, a null reaction)."""
        t = self._eplans.get("types")
        if t is None:
            types = self.arrays()[2]
            self._eplans["types"] = t = frozenset(int(types[j]) for j in self.selection(True))
        return t

    def arrays(self):
        if self._cache is None:
            n = len(self.items)
            C = PropertySpace.n_cols
            cv, ca = np.zeros((n, C)), np.zeros((n, N_PROPS), dtype=bool)
            ev, ea = np.zeros((n, C)), np.zeros((n, N_PROPS), dtype=bool)
            types = np.zeros(n, dtype=int)
            for j, mo in enumerate(self.items):
                cv[j], ca[j], types[j] = mo.condition.values, mo.condition.active, mo.condition.type
                if mo.effect is not None:
                    ev[j], ea[j] = mo.effect.values, mo.effect.active
            self._cache = (cv, ca, types, ev, ea, np.logical_or.reduce(ea, axis=1))
        return self._cache

    def selection(self, effect_only: bool, u_type: int | None = None) -> np.ndarray:
        """Slots of the clusters REACT (``effect_only``: those with an effect; with
        ``u_type``, only those whose condition has that type, the only ones Eq. 2 lets
        match an input of that type) or LEARN / RECALL compare an input to."""
        cache = self._eplans if effect_only else self._plans
        key = "sel" if u_type is None or not effect_only else ("sel", int(u_type))
        sel = cache.get(key)
        if sel is None:
            _, _, types, _, _, has = self.arrays()
            if not effect_only:
                sel = np.arange(len(self))
            elif u_type is None:
                sel = has.nonzero()[0]
            else:
                sel = (has & (types == int(u_type))).nonzero()[0]
            cache[key] = sel = _frozen(sel)[0]
        return sel

    def _content_plan(self, key: tuple, build):
        plan = self._by_content.get(key)
        if plan is None:
            if len(self._by_content) >= 64:
                del self._by_content[next(iter(self._by_content))]
            self._by_content[key] = plan = build()
        return plan

    def membership_plan(self, space: PropertySpace, u_active, u_type: int, effect_only: bool) -> MembershipPlan:
        """Eq. 2 prepared for inputs of one active set and type (text variant)."""
        u_active = np.asarray(u_active, dtype=bool)
        key = ("m", id(space), effect_only, int(u_type), u_active.tobytes())
        cache = self._eplans if effect_only else self._plans
        plan = cache.get(key)
        if plan is None:
            cv, ca, types, _, _, _ = self.arrays()
            if effect_only:  # LEARN's and RECALL's plans take every cluster, as the arrays hold them
                sel = self.selection(effect_only, u_type)
                cv, ca, types = cv[sel], ca[sel], types[sel]

            def build():
                skey = key + (ca.tobytes(), types.tobytes())
                st = self._structures.get(skey)
                if st is None:
                    if len(self._structures) >= 64:
                        del self._structures[next(iter(self._structures))]
                    self._structures[skey] = st = PlanStructure(space, u_active, u_type, ca, types)
                pl = MembershipPlan(space, u_active, u_type, cv, ca, types, st)  # read-only as built
                pl.space = space  # id(space) stays this space's while the plan is kept
                return pl

            plan = self._typed_plan(key, int(u_type), cv, ca, types, build)
            cache[key] = plan
        return plan

    def _typed_plan(self, key: tuple, u_type: int, cv, ca, types, build):
        """The plan by content. REACT's plans hold only clusters of the inputs' type; LEARN
        and RECALL compare with every cluster of the row. A cluster of another type than
        the inputs' cannot match them (Eq. 2 matches types), and its row of an
        all-Gaussian plan holds zeros whatever its values (A = 0 where W is false, so its
        m is exp(+-0) x 0 = +0): such a plan is also kept under a key of the matching
        clusters' content alone, so a change to a cluster of another type (a constraint
        rule merged every iteration) finds it instead of building the same bits again. A
        plan with non-Gaussian columns reads every cluster's values there, and keeps the
        whole content's key."""
        match = types == u_type
        if np.count_nonzero(match) == match.size:
            return self._content_plan(key + (cv.tobytes(), ca.tobytes(), types.tobytes()), build)
        lean = key + ("typed", types.tobytes(), cv[match].tobytes(), ca[match].tobytes())
        plan = self._by_content.get(lean)
        if plan is None:
            plan = self._content_plan(key + (cv.tobytes(), ca.tobytes(), types.tobytes()), build)
            if not plan.live or plan.all_gauss:
                self._content_plan(lean, lambda: plan)
        return plan

    def reaction_plan(self, space: PropertySpace, u_type: int) -> tuple[ReactionPlan, list]:
        """Eq. 3 prepared for the clusters with an effect whose condition has type
        ``u_type``, and their ids."""
        key = ("r", id(space), int(u_type))
        got = self._eplans.get(key)
        if got is None:
            _, _, _, ev, ea, _ = self.arrays()
            sel = self.selection(True, u_type)
            ev, ea = ev[sel], ea[sel]

            def build():
                pl = ReactionPlan(space, ev, ea)  # read-only as built
                pl.space = space
                return pl

            plan = self._content_plan(key + (ev.tobytes(), ea.tobytes()), build)
            self._eplans[key] = got = (plan, [self.ids[j] for j in sel])
        return got


class Core:
    def __init__(self, space: PropertySpace, max_rt: int = 10, max_lt: int = 5, t_e: float = 0.9,
                 alpha: float = 0.01, variant: str = "text"):
        self.space = space
        self.alpha = alpha
        self.variant = variant
        self.rows = {"rt": Row("rt", max_rt, t_e), "lt": Row("lt", max_lt, t_e)}
        self.history: list[dict] = []
        self.next_id = 0

    @staticmethod
    def row_name(obj_type: int) -> str:
        return "rt" if obj_type & REACTIVE else "lt"

    def row_for(self, obj_type: int) -> Row:
        return self.rows[self.row_name(obj_type)]

    def can_react(self, obj_type: int) -> bool:
        """Whether some cluster with an effect has condition type ``obj_type``: if none
        has, REACT to inputs of that type gives m 0 everywhere (Eq. 2 matches types
        only), so a null reaction with indicator 0."""
        return int(obj_type) in self.row_for(obj_type).effect_types()

    # -- membership --------------------------------------------------------------------
    def memberships(self, batch: StimulusBatch, row: Row, effect_only: bool) -> tuple[np.ndarray, np.ndarray]:
        """(m (S, J), the J slots): to every cluster of the row (LEARN, RECALL), or for REACT
        (``effect_only``) to the clusters with an effect of the batch's type, the only ones
        Eq. 2 lets match it. The listing's variant keeps every cluster with an effect:
        its bestMatch divides the reaction by their number."""
        if self.variant != "text":
            cv, ca, types, ev, ea, has = row.arrays()
            sel = np.flatnonzero(has) if effect_only else np.arange(len(row))
            m = membership(self.space, batch.values, batch.active, batch.type, cv[sel], ca[sel], types[sel],
                           self.variant)
            return m, sel
        sel = row.selection(effect_only, batch.type)
        groups = batch.groups()
        if len(groups) == 1:
            plan = row.membership_plan(self.space, groups[0][1], batch.type, effect_only)
            if not plan.live:
                return np.zeros((batch.n, len(sel))), sel
            return plan.membership(batch.take(plan.cols)), sel
        m = np.zeros((batch.n, len(sel)))
        for rows, act in groups:
            plan = row.membership_plan(self.space, act, batch.type, effect_only)
            if plan.live:
                m[rows] = plan.membership(batch.take(plan.cols, rows))
        return m, sel

    # -- REACT -------------------------------------------------------------------------
    def react(self, batch: StimulusBatch) -> Reaction:
        row = self.row_for(batch.type)
        S = batch.n
        if len(row) == 0:
            return Reaction(np.zeros(0, int), np.zeros((S, 0)), np.zeros((S, 0), bool), np.zeros(S),
                            np.zeros((S, 0)), [])
        if self.variant == "text" and S:
            fast = self._react_text(batch, row)
            if fast is not None:
                return fast
        m, sel = self.memberships(batch, row, effect_only=True)
        _, _, _, ev, ea, _ = row.arrays()
        cols, values, valid = reaction(self.space, m, ev[sel], ea[sel], self.variant)
        indicator = m.max(axis=1) if m.shape[1] else np.zeros(S)
        return Reaction(cols, values, valid, indicator, m, [row.ids[j] for j in sel])

    def _react_text(self, batch, row: Row) -> Reaction | None:
        """REACT with the row's cached plans, Eq. 2 and Eq. 3 fused block by block (the
        same bits as memberships() then reaction()); None when no cluster of the batch's
        type has an effect."""
        rplan, ids = row.reaction_plan(self.space, batch.type)
        J, K = len(ids), len(rplan.cols)
        if J == 0 or K == 0:
            return None
        S = batch.n
        groups = batch.groups()
        if S <= SMALL and len(groups) == 1:
            plan = row.membership_plan(self.space, groups[0][1], batch.type, True)
            if plan.live:
                m, values, valid, indicator = react_small(plan, rplan, batch.take(plan.cols))
                return Reaction(rplan.cols, values, valid, indicator, m, list(ids), rplan.index)
        plans = [(rows, row.membership_plan(self.space, act, batch.type, True)) for rows, act in groups]
        values = np.zeros((S, K))
        valid = np.zeros((S, K), dtype=bool)
        indicator = np.zeros(S)
        if len(plans) == 1:
            plan = plans[0][1]
            if not plan.live:  # no cluster can match: m 0, a null reaction
                return Reaction(rplan.cols, values, valid, indicator, np.zeros((S, J)), list(ids), rplan.index)
            m = np.empty((S, J))
            if hasattr(batch, "matrix") and S <= block_size(J, max(len(plan.cols), K)):
                # one block: the input matrix and its bounds from one copy of the columns
                inputs, lo, hi = batch.matrix(plan.cols)
                bounds = (lo, hi)
            else:
                bounds = batch.bounds(plan.cols) if hasattr(batch, "bounds") else None
                inputs = batch.sources(plan.cols) if hasattr(batch, "sources") else batch.take(plan.cols)
            react_blocks(plan, rplan, inputs, m, values, valid, indicator, bounds)
        else:  # memberships group by group (as membership() does), Eq. 3 over all rows
            m = np.zeros((S, J))
            for rows, plan in plans:
                if plan.live:
                    m[rows] = plan.membership(batch.take(plan.cols, rows))
            reaction_blocks(rplan, m, values, valid, indicator)
        return Reaction(rplan.cols, values, valid, indicator, m, list(ids), rplan.index)

    # -- RECALL ------------------------------------------------------------------------
    def recall(self, cond: PropertyObject, with_effect: bool | None = None) -> list[tuple[int, float]]:
        """Similar remembered conditions of the same row, ranked by membership:
        [(slot, m)], m > 0, descending. ``with_effect`` filters rules/memories."""
        row = self.row_for(cond.type)
        if len(row) == 0:
            return []
        m, sel = self.memberships(cond.as_batch(), row, effect_only=False)
        _, _, _, _, _, has = row.arrays()
        out = [(int(j), float(m[0, k])) for k, j in enumerate(sel)
               if m[0, k] > 0 and (with_effect is None or bool(has[j]) == with_effect)]
        return sorted(out, key=lambda t: (-t[1], t[0]))

    # -- LEARN -------------------------------------------------------------------------
    def learn(self, mo: MemoryObject, iteration: int) -> dict:
        row = self.row_for(mo.condition.type)
        mo.last_iter = iteration
        if len(row) == 0:
            return self._create(row, mo, iteration, 0.0)
        has_effect = not _no_effect(mo)
        m = self._rule_memberships(mo, row) if has_effect else None
        if m is None:
            m, _ = self.memberships(mo.condition.as_batch(), row, effect_only=False)
        _, _, types, _, _, has = row.arrays()
        # a rule clusters with rules, a remembered stimulus with remembered stimuli, and
        # nothing merges into a static goal (a human-defined waypoint stays where it is)
        fixed = np.array([it.origin == "static_goal" for it in row.items])
        m = np.where((has == has_effect) & ~fixed, m[0], 0.0)
        best = int(m.argmax())
        if m[best] >= row.t_e:
            return self._merge(row, best, mo, float(m[best]), iteration)
        if len(row) < row.capacity:
            return self._create(row, mo, iteration, float(m[best]))
        eligible = np.array([not it.protected and (has_effect or not has[j]) for j, it in enumerate(row.items)])
        if not np.count_nonzero(eligible):
            return self._event(row, -1, -1, "discarded", mo, iteration, float(m[best]))
        rel = ((1.0 - m) + np.array([it.last_iter for it in row.items]) / max(iteration, 1)
               + np.array([it.merge_count for it in row.items]) + has.astype(float)
               + (types == mo.condition.type).astype(float))
        rel = np.where(eligible, rel, np.inf)
        j = int(rel.argmin())
        old_id = row.ids[j]
        effects = not (_no_effect(row.items[j]) and _no_effect(mo))
        types = (row.items[j].condition.type, mo.condition.type)
        row.items[j] = mo
        row.ids[j] = self._new_id()
        row.changed(effects, types)
        self._decay(row)
        ev = self._event(row, j, row.ids[j], "replaced", mo, iteration, float(m[best]))
        ev["replaced_id"] = old_id
        return ev

    def _rule_memberships(self, mo: MemoryObject, row: Row) -> np.ndarray | None:
        """(1, J) memberships of a rule's condition to the row's clusters, as LEARN uses
        them, through REACT's cached plan; None where that plan does not apply.

        A rule merges only into a rule (LEARN masks the rest), and Eq. 2 gives 0 to a
        cluster of another type, so only the rules of the input's type can count, and
        those are the clusters of REACT's plan for that type (a constraint rule REACTed
        to in self-reflection, then learned after the step: the plan is still cached).
        When every cluster of that type is a rule, the whole row's plan compares the
        same columns for them, through the same matrix products, so it gives them the
        same bits. Otherwise (a cluster of that type without an effect could widen the
        compared columns) None, and LEARN computes the whole row's."""
        if self.variant != "text":
            return None
        t = mo.condition.type
        sel = row.selection(True, t)
        types = row.arrays()[2]
        if sel.size != int(np.count_nonzero(types == t)):
            return None
        m = np.zeros((1, len(row)))
        if sel.size:
            plan = row.membership_plan(self.space, mo.condition.active, t, True)
            if plan.live:
                m[0, sel] = plan.membership(mo.condition.values[plan.cols][None, :])[0]
        return m

    def _create(self, row: Row, mo: MemoryObject, iteration: int, m: float) -> dict:
        row.items.append(mo)
        row.ids.append(self._new_id())
        row.changed(not _no_effect(mo), (mo.condition.type,))  # a new last slot: the others are as they were
        self._decay(row)
        return self._event(row, len(row) - 1, row.ids[-1], "created", mo, iteration, m)

    def _merge(self, row: Row, j: int, mo: MemoryObject, m: float, iteration: int) -> dict:
        target = row.items[j]
        effects = not (_no_effect(target) and mo.effect is None)
        had = not _no_effect(target)
        half = self.variant == "listing"
        c_active = target.condition.active
        e_active = None if target.effect is None else target.effect.active
        target.condition = _merge_objects(target.condition, mo.condition, m, half)
        if mo.effect is not None:
            target.effect = mo.effect.copy() if target.effect is None else _merge_objects(target.effect, mo.effect,
                                                                                         m, half)
        target.merge_count += 1
        target.last_iter = iteration
        if (had and self.variant == "text" and np.array_equal(c_active, target.condition.active)
                and np.array_equal(e_active, target.effect.active)):
            row.values_changed(j)  # a rule merged into a rule on the properties it has
        else:
            # a merge keeps the cluster's type; a rule merged into a rule keeps the slots of the rules
            row.changed(effects, (target.condition.type,), had == (not _no_effect(target)))
        return self._event(row, j, row.ids[j], "merged", mo, iteration, m)

    def _decay(self, row: Row) -> None:
        n = max(1, len(row))
        row.t_e = row.t_e - self.alpha * row.t_e * math.exp(-1.0 / n)

    def _new_id(self) -> int:
        self.next_id += 1
        return self.next_id

    def take_events(self) -> list[dict]:
        """The events of :attr:`history` since the last take, oldest first; they are then
        forgotten, so the history of a long-lived ORG whose events are taken (a service
        sending them on) does not grow with the run."""
        events = list(self.history)
        self.history.clear()  # in place: Org.adopt keeps this list object
        return events

    def _event(self, row: Row, slot: int, cid: int, event: str, mo: MemoryObject, iteration: int, m: float) -> dict:
        ev = {"iteration": iteration, "row": row.name, "slot": slot, "cluster": cid, "event": event,
              "origin": mo.origin, "m": round(m, 6), "t_e": round(row.t_e, 6)}
        self.history.append(ev)
        return ev

    # -- state -------------------------------------------------------------------------
    def to_state(self) -> dict:
        rows = {}
        for name, row in self.rows.items():
            rows[name] = {
                "capacity": row.capacity, "t_e": row.t_e, "ids": list(row.ids),
                "items": [_mo_to_state(mo) for mo in row.items],
            }
        return {"rows": rows, "next_id": self.next_id, "alpha": self.alpha, "variant": self.variant}

    def load_state(self, state: dict) -> None:
        self.alpha = float(state["alpha"])
        self.variant = state["variant"]
        self.next_id = int(state["next_id"])
        for name, rs in state["rows"].items():
            row = Row(name, int(rs["capacity"]), float(rs["t_e"]))
            row.ids = [int(i) for i in rs["ids"]]
            row.items = [_mo_from_state(d) for d in rs["items"]]
            self.rows[name] = row


def _no_effect(mo: MemoryObject) -> bool:
    """Whether REACT leaves ``mo`` out (Row.arrays()' ``has``: an effect with an active property)."""
    return mo.effect is None or not np.count_nonzero(mo.effect.active)


def _merge_objects(old: PropertyObject, new: PropertyObject, m: float, half: bool = False) -> PropertyObject:
    """U <- U - U m + U_in m on common properties; properties only the input has are
    adopted (mergeNodes in the listing). ``half``: the listing's mergeNodes, which takes
    half that step."""
    merged = old.values - old.values * m + new.values * m
    if half:
        merged = (merged + old.values) / 2.0
    values = np.where(PropertySpace.col_mask(old.active & new.active), merged, old.values)
    only_new = new.active & ~old.active
    if np.count_nonzero(only_new):
        values = np.where(PropertySpace.col_mask(only_new), new.values, values)
    return PropertyObject(old.type, old.active | new.active, values)


def _po_to_state(po: PropertyObject | None):
    if po is None:
        return None
    return {"type": int(po.type), "active": po.active.astype(bool).tolist(), "values": po.values.tolist()}


def _po_from_state(d) -> PropertyObject | None:
    if d is None:
        return None
    return PropertyObject(int(d["type"]), np.asarray(d["active"], dtype=bool), np.asarray(d["values"], dtype=float))


def _mo_to_state(mo: MemoryObject) -> dict:
    return {"condition": _po_to_state(mo.condition), "effect": _po_to_state(mo.effect),
            "merge_count": mo.merge_count, "last_iter": mo.last_iter, "origin": mo.origin,
            "protected": mo.protected, "label": mo.label, "cell": mo.cell}


def _mo_from_state(d: dict) -> MemoryObject:
    return MemoryObject(_po_from_state(d["condition"]), _po_from_state(d["effect"]), int(d["merge_count"]),
                        int(d["last_iter"]), d["origin"], bool(d["protected"]), d.get("label", ""),
                        int(d.get("cell", -1)))
