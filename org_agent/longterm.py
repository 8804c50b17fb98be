"""Long-term goals (section VI.C; SPEC section 7).

- Static goals: a human-defined pattern of waypoints put in the long-term row before the
  run, protected and never merged with what LEARN brings (a pattern does not drift).
  They are followed in order: the first waypoint not yet reached is the current goal and
  attracts alone, through the long-term rules, while the dynamic goals wait; it is reached
  when the vessel passes within the waypoint radius, and then its PROB falls to 0 in the
  ORG's representation (achieved, like a goal whose P_ND was reduced) and the next one
  attracts. After the last one the ORG reacts as before.
- Dynamic goals (VI.C.1): each iteration the highest-ranked stimulus with
  T_physical < d <= T_virtual is learned into the long-term row (LEARN merges it with a
  similar remembered one). The row is finite, so old goals give way. An idle ORG recalls
  far water instead (:func:`recall_goal`), and a fleet's vessel that senses another takes
  the densest water it claims (:func:`claimed_goal`).

Each iteration every remembered goal is refreshed (its distance from the vessel, its P_ND
from the ORG's internal map) and REACTs against the long-term rules, without ranking.
A goal attracts while its membership indicator is at least ``lt_min_membership``:
goals whose P_ND has been reduced stop attracting by themselves, with no bookkeeping of
which were "achieved". Their translated effects are averaged into the long-term reaction.
"""

from __future__ import annotations

import numpy as np

from org_agent.action import dist_effect_to_velocity, mean
from org_agent.memory import Core
from org_agent.properties import EXTERNAL, LONGTERM, P, PropertySpace
from org_agent.sensing import nearer_claims
from org_agent.symbols import MemoryObject, PropertyObject, StimulusBatch

__all__ = ["goal_from_stimulus", "static_goal", "longterm_reaction", "current_waypoint", "reach_waypoints",
           "recall_goal", "claimed_goal", "GOAL_TYPE"]

GOAL_TYPE = EXTERNAL | LONGTERM
#: the first columns of POS, DIST and PROB
_X, _D, _P = PropertySpace.cols(P.POS).start, PropertySpace.cols(P.DIST).start, PropertySpace.cols(P.PROB).start


def goal_from_stimulus(batch: StimulusBatch, i: int, cell: int) -> MemoryObject:
    cond = PropertyObject(GOAL_TYPE)
    if hasattr(batch, "goal_values"):  # a SensedBatch: the three values without the whole row
        pos, prob, dist = batch.goal_values(i)
        cond.set(P.POS, pos).set(P.PROB, prob).set(P.DIST, dist)
        return MemoryObject(cond, None, origin="goal", cell=int(cell))
    values = batch.row(i).values
    for p in (P.POS, P.PROB, P.DIST):
        cond.set(p, values[PropertySpace.cols(p)])
    return MemoryObject(cond, None, origin="goal", cell=int(cell))


def recall_goal(internal_map: np.ndarray, shape, cell_pos: np.ndarray, org_xy, t_virtual: float, reach: int,
                scale: float, best_sensed: float, returns_seen: np.ndarray | None = None,
                region: np.ndarray | None = None, beyond: float | None = None) -> MemoryObject | None:
    """The water an idle ORG recalls as its dynamic goal, or None.

    Of the cells the ORG remembers (``internal_map`` finite, (nx, ny, nz) ``shape``, flat
    in x, y, depth order) beyond ``t_virtual`` of ``org_xy`` (or beyond ``beyond``) and
    with no registered return seen (``returns_seen``), and with ``region`` only those in
    it (the water a fleet's vessel claims: :func:`claimed_goal`; the others hold no mass
    for it), take the column whose (2 reach + 1)^2 columns around
    it hold the most remembered P_ND (the mass a pass there could reduce; ``reach`` is
    T_physical in columns; a box with no such cell is passed over), the nearest such column
    among equals (then the lowest index), and in its box the most probable of those cells
    (the nearest among equals, then the lowest index): the centre column's own water may be
    cleared while the columns around it hold the mass. Its PROB is its P_ND times
    ``scale``; a goal no richer than ``best_sensed`` (the best PROB sensed beyond
    T_physical) is not recalled.
    The goal holds POS, PROB and DIST (capped at ``t_virtual``, the top of DIST's range)."""
    nx, ny, nz = (int(v) for v in shape)
    m = np.asarray(internal_map, dtype=float)
    d = np.hypot(cell_pos[:, 0] - float(org_xy[0]), cell_pos[:, 1] - float(org_xy[1]))
    known = np.isfinite(m)
    if returns_seen is not None:
        known &= ~np.asarray(returns_seen, dtype=bool)
    if region is not None:
        known &= np.asarray(region, dtype=bool)
    cand = np.where(known & (d > (t_virtual if beyond is None else beyond)), m, 0.0)  # NaN-free
    col_best = cand.reshape(nx, ny, nz).max(axis=2)
    if not np.count_nonzero(col_best > 0):
        return None
    r = max(0, int(reach))
    x0, x1 = np.clip(np.arange(nx) - r, 0, nx), np.clip(np.arange(nx) + r + 1, 0, nx)
    y0, y1 = np.clip(np.arange(ny) - r, 0, ny), np.clip(np.arange(ny) + r + 1, 0, ny)

    def box_sums(a):  # each column's (2 reach + 1)^2 box, clipped at the area's edge
        c = np.zeros((nx + 1, ny + 1))
        c[1:, 1:] = a.cumsum(0).cumsum(1)
        return (c[x1][:, y1] - c[x0][:, y1] - c[x1][:, y0] + c[x0][:, y0]).ravel()

    # the sums of a box of nearly cleared water come out of the cumulative sums a few ulps
    # of the water around it below 0 (0.9 + 0.1 + ... less the same in another order), and
    # a maximum below 0 would leave no box at the tie test below: no box holds less than 0
    mass = np.maximum(box_sums(np.where(known, m, 0.0).reshape(nx, ny, nz).sum(axis=2)), 0.0)
    mass = np.where(box_sums((col_best > 0).astype(float)) > 0.5, mass, -1.0)  # a box with a candidate
    top = np.flatnonzero(mass >= mass.max() * (1.0 - 1e-9))  # equal masses, whatever the box sums' rounding
    col_d = d.reshape(nx * ny, nz)[top, 0]
    k = int(top[np.lexsort((top, col_d))[0]])
    # the goal is the most probable candidate in that box, not in its centre column, whose
    # own water may be cleared while the columns around it hold the mass (strips left on
    # both sides of a pass); the nearest among equals, then the lowest index
    kx, ky = divmod(k, ny)
    in_box = np.zeros((nx, ny, nz), dtype=bool)
    in_box[x0[kx]:x1[kx], y0[ky]:y1[ky], :] = True
    cb = np.where(in_box.ravel(), cand, 0.0)
    ties = np.flatnonzero(cb >= cb.max() * (1.0 - 1e-9))
    i = int(ties[np.lexsort((ties, d[ties]))[0]])
    p = min(float(cand[i]) * float(scale), 1.0)
    if p <= best_sensed:
        return None
    cond = PropertyObject(GOAL_TYPE).set(P.POS, np.asarray(cell_pos[i], dtype=float)).set(P.PROB, p)
    cond.set(P.DIST, min(float(d[i]), float(t_virtual)))
    return MemoryObject(cond, None, origin="goal", label="recalled from the internal map", cell=i)


def claimed_goal(internal_map: np.ndarray, shape, cell_pos: np.ndarray, org_xy, others, t_physical: float,
                 t_virtual: float, reach: int, scale: float,
                 returns_seen: np.ndarray | None = None) -> MemoryObject | None:
    """A fleet vessel's dynamic goal: the water it claims, or None (no other vessel sensed,
    or nothing claimed beyond T_physical).

    The vessel claims the cells no other sensed vessel (``others``, (K, 3)) lies nearer to
    (its Voronoi cell, :func:`org_agent.sensing.nearer_claims`; a tie stays its own). Of
    those it remembers beyond ``t_physical``, the goal is :func:`recall_goal`'s: the column
    whose (2 reach + 1)^2 box holds the most claimed P_ND, and in that box the most probable
    claimed cell; any PROB above 0 will do. The fleet divides the water left by nearness,
    and each vessel keeps a goal in its own share, however far it lies."""
    others = np.asarray(others, dtype=float).reshape(-1, 3)
    if not others.shape[0]:
        return None
    d = np.hypot(cell_pos[:, 0] - float(org_xy[0]), cell_pos[:, 1] - float(org_xy[1]))
    mine = ~nearer_claims(cell_pos, d, others)
    goal = recall_goal(internal_map, shape, cell_pos, org_xy, t_virtual, reach, scale, 0.0, returns_seen,
                       region=mine, beyond=t_physical)
    if goal is not None:
        goal.label = "the densest water this vessel claims"
    return goal


def static_goal(xyz, prob: float = 1.0) -> MemoryObject:
    cond = PropertyObject(GOAL_TYPE).set(P.POS, np.asarray(xyz, dtype=float)).set(P.PROB, prob).set(P.DIST, 0.0)
    return MemoryObject(cond, None, origin="static_goal", protected=True)


def current_waypoint(core: Core) -> int | None:
    """Slot (in the long-term row) of the first static goal not yet reached, or None."""
    for j, mo in enumerate(core.rows["lt"].items):
        if mo.origin == "static_goal" and mo.condition.get(P.PROB) > 0:
            return j
    return None


def reach_waypoints(core: Core, org_xy, radius_m: float) -> list[int]:
    """Mark the current waypoint reached (PROB 0) while the vessel is within ``radius_m``
    of it, in order; returns the cluster ids reached."""
    row, out = core.rows["lt"], []
    j = current_waypoint(core)
    while j is not None:
        pos = row.items[j].condition.get(P.POS)
        if np.hypot(pos[0] - org_xy[0], pos[1] - org_xy[1]) > radius_m:
            break
        row.items[j].condition.set(P.PROB, 0.0)
        row.changed(effects=False)  # a static goal has no effect
        out.append(row.ids[j])
        j = current_waypoint(core)
    return out


def longterm_reaction(core: Core, space: PropertySpace, org_xy, internal_map: np.ndarray, min_m: float,
                      rules: Core | None = None):
    """(velocity (2,) or None, number of attracting goals, [(cluster id, m)]): the goals
    remembered in ``core`` react to its long-term rules, or to those of ``rules``."""
    row = core.rows["lt"]
    wp = current_waypoint(core)
    if wp is not None:  # a human pattern is being followed: its current waypoint alone
        goals = [wp]
    else:
        goals = [j for j, mo in enumerate(row.items)
                 if mo.effect is None and mo.condition.type == GOAL_TYPE and mo.origin != "static_goal"]
    if not goals:
        return None, 0, []
    # every goal refreshed at once, the numbers goal by goal would give: DIST from the
    # vessel, PROB the internal map's where the goal's cell is known (finite)
    items = [row.items[j] for j in goals]
    V = np.array([mo.condition.values for mo in items])  # (G, C), a copy
    x, d, p = _X, _D, _P
    V[:, d] = np.hypot(V[:, x] - float(org_xy[0]), V[:, x + 1] - float(org_xy[1]))
    cells = np.array([mo.cell for mo in items])
    at = (cells >= 0).nonzero()[0]
    if at.size:
        prob = np.asarray(internal_map[cells[at]], dtype=float)
        ok = np.isfinite(prob)
        V[at[ok], p] = prob[ok]
    for k, mo in enumerate(items):
        mo.condition.values[d] = V[k, d]
        mo.condition.values[p] = V[k, p]
    row.changed(effects=False)  # goals have no effect: the long-term rules' plans stay
    batch = StimulusBatch(GOAL_TYPE, np.array([mo.condition.active for mo in items]), V)
    r = (core if rules is None else rules).react(batch)
    ddist, ok = r.effect(P.DDIST)
    keep = ok & (r.indicator >= min_m) & (r.indicator > 0)
    ind = r.indicator.tolist()  # Python floats
    trace = [(row.ids[goals[k]], ind[k]) for k in keep.nonzero()[0].tolist()]
    if not np.count_nonzero(keep):
        return None, 0, trace
    v = dist_effect_to_velocity(space, org_xy, batch.values[keep][:, space.cols(P.POS)], ddist[keep, 0])
    return mean(v, axis=0), int(np.count_nonzero(keep)), trace
