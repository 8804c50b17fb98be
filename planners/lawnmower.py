"""The lawnmower baseline: a parallel sweep (SPEC section 11).

Plan:
- lanes run along the longer side of the area (for a square, the orientation with the
  shorter transit from the vessels' starts to their first lane);
- K vessels split the area across the lanes into K equal strips, assigned in order of
  their start positions;
- in a strip of width w the lanes are n = ceil(w / W) apart by d = w / n <= W (W the
  sonar's sweep width, :func:`world.sweep.sweep_width`, or clamped to the strip), at
  the strip's lo + (j + 1/2) d, so every point of the strip is within d/2 <= W/2 of a
  lane; along the lanes they reach from the first to the last row of cell centres;
- a vessel sails its strip boustrophedon from the lane and the end nearest its start,
  and when it is done sweeps the pattern back the other way, and so on.

Steering: pure pursuit along the polyline (aim a lookahead ahead of the projection on
the current leg), then the requested direction is corrected for the filter's inertia so
that the filtered velocity points at the aim whenever the turn can be made in one step
(otherwise as close to it as one step allows). Every move still goes through the world's
environment filter: the planner only chooses what to ask for.
"""

from __future__ import annotations

import math

import numpy as np

from planners.base import Planner, sonar_choice
from world.physics import Move

__all__ = ["LawnmowerPlanner", "plan_lanes", "inertia_request"]


def plan_lanes(size_xy, cell_xy, k: int, width_m: float, along: int | None = None) -> dict:
    """Lane geometry: along axis (0 = lanes along x), strips [(lo, hi)] across, and per
    strip the lane segments [((x0, y0), (x1, y1)), ...] ordered lo to hi."""
    if not width_m > 0:
        raise ValueError(f"lane spacing needs a sweep width above 0, got {width_m} m (a sonar that detects "
                         "nothing at this depth)")
    if along is None:
        along = 0 if size_xy[0] >= size_xy[1] else 1
    la, lc = float(size_xy[along]), float(size_xy[1 - along])
    e0, e1 = min(cell_xy[along] / 2.0, la / 2.0), max(la - cell_xy[along] / 2.0, la / 2.0)
    w = lc / k
    strips, lanes, spacing = [], [], []
    for i in range(k):
        lo, hi = i * w, (i + 1) * w
        n = max(1, int(math.ceil(w / width_m - 1e-9)))
        d = w / n
        segs = []
        for j in range(n):
            c = lo + (j + 0.5) * d
            a, b = [0.0, 0.0], [0.0, 0.0]
            a[along], b[along] = e0, e1
            a[1 - along] = b[1 - along] = c
            segs.append((tuple(a), tuple(b)))
        strips.append((lo, hi))
        lanes.append(segs)
        spacing.append(d)
    return {"along": along, "strips": strips, "lanes": lanes, "spacing": spacing, "width_m": float(width_m)}


def _route(lanes: list, start_xy) -> list:
    """Boustrophedon waypoints through a strip's lanes from the lane and end nearest the start."""
    p = np.asarray(start_xy, dtype=float)
    first, last = lanes[0], lanes[-1]
    d_first = min(np.hypot(*(np.asarray(first[0]) - p)), np.hypot(*(np.asarray(first[1]) - p)))
    d_last = min(np.hypot(*(np.asarray(last[0]) - p)), np.hypot(*(np.asarray(last[1]) - p)))
    order = lanes if d_first <= d_last else lanes[::-1]
    a, b = order[0]
    flip = np.hypot(*(np.asarray(b) - p)) < np.hypot(*(np.asarray(a) - p))
    wps = []
    for j, (a, b) in enumerate(order):
        seg = [a, b] if (j % 2 == 0) != flip else [b, a]
        wps.extend(seg)
    return [np.asarray(w, dtype=float) for w in wps]


def inertia_request(u, v_prev, step_m: float, inertia: float) -> np.ndarray:
    """The unit request r such that the filtered v = (1 - w) s r + w v_prev points along
    the unit vector ``u`` (or as close to it as one step can turn)."""
    u = np.asarray(u, dtype=float)
    c = inertia * np.asarray(v_prev, dtype=float)
    a = (1.0 - inertia) * step_m
    if a <= 0:
        return u
    uc = float(u @ c)
    disc = uc * uc - float(c @ c) + a * a
    if disc >= 0:
        k = uc + math.sqrt(disc)
        if k > 0:
            r = (k * u - c) / a
            return r / max(np.hypot(*r), 1e-12)
    # the aim is beyond one step's turn: the tangent direction of the reachable circle
    cn = math.hypot(*c)
    if cn <= a:
        return u
    delta = math.asin(a / cn)
    cross = c[0] * u[1] - c[1] * u[0]
    ang = math.atan2(c[1], c[0]) + math.copysign(delta, cross if cross != 0 else 1.0)
    vt = cn * math.cos(delta) * np.array([math.cos(ang), math.sin(ang)])
    r = (vt - c) / a
    return r / max(np.hypot(*r), 1e-12)


class LawnmowerPlanner(Planner):
    name = "lawnmower"

    def __init__(self, sweep_width_m: float | None = None, lookahead_steps: float = 1.5,
                 compensate_inertia: bool = True, sonar_depth_m: float | str | None = None):
        """``sonar_depth_m``: see :func:`planners.base.sonar_choice` (None: the vessels' own)."""
        self.sweep_width_m = sweep_width_m
        self.sonar_depth_m = sonar_depth_m
        self.lookahead_steps = float(lookahead_steps)
        self.compensate = compensate_inertia
        self.plan: dict | None = None
        self.routes: dict[str, list] = {}
        self.leg: dict[str, int] = {}
        self.passes: dict[str, int] = {}
        self.strip_of: dict[str, int] = {}

    def reset(self, world) -> None:
        self.depth, width = sonar_choice(world, self.sonar_depth_m)
        if self.sweep_width_m is None:
            from world.sweep import sweep_width

            self.sweep_width_m = width if width is not None else sweep_width(world).width_m
        size = world.grid.size[:2]
        cell = (world.grid.cell_x, world.grid.cell_y)
        vids = list(world.vessel_ids)
        starts = {v: np.asarray(world.vessels[v].position[:2], dtype=float) for v in vids}
        options = [None] if abs(size[0] - size[1]) >= min(cell) else [0, 1]
        best = None
        for along in options:
            plan = plan_lanes(size, cell, len(vids), self.sweep_width_m, along)
            across = 1 - plan["along"]
            order = sorted(vids, key=lambda v: (starts[v][across], vids.index(v)))
            routes = {v: [starts[v]] + _route(plan["lanes"][i], starts[v]) for i, v in enumerate(order)}
            transit = sum(float(np.hypot(*(r[1] - r[0]))) for r in routes.values())
            if best is None or transit < best[0] - 1e-6:
                best = (transit, plan, routes, {v: i for i, v in enumerate(order)})
        _, self.plan, self.routes, self.strip_of = best
        self.leg = {v: 0 for v in vids}
        self.passes = {v: 0 for v in vids}

    def lanes(self) -> list:
        """All lane segments of the plan."""
        return [seg for strip in self.plan["lanes"] for seg in strip]

    def _aim(self, vid: str, p: np.ndarray, step: float) -> np.ndarray:
        route = self.routes[vid]
        for _ in range(2 * len(route) + 4):
            i = self.leg[vid]
            if i >= len(route) - 1:
                # pattern done: sweep it back the other way from here
                self.routes[vid] = route = [p.copy()] + route[-2::-1]
                self.leg[vid] = i = 0
                self.passes[vid] += 1
            a, b = route[i], route[i + 1]
            ab = b - a
            lab = float(np.hypot(*ab))
            t = float((p - a) @ ab) / lab if lab > 0 else 1.0
            if lab == 0 or np.hypot(*(b - p)) < step or t >= lab:
                self.leg[vid] = i + 1
                continue
            d = ab / lab
            return a + d * min(lab, max(t, 0.0) + self.lookahead_steps * step)
        return route[-1]  # a degenerate route (every waypoint within a step): hold on

    def decide(self, vid: str, stim, world) -> Move:
        st = world.vessels[vid]
        p = np.asarray(st.position[:2], dtype=float)
        aim = self._aim(vid, p, world.step_m)
        u = aim - p
        n = float(np.hypot(*u))
        u = u / n if n > 0 else np.array([math.cos(math.radians(st.heading_deg)), math.sin(math.radians(st.heading_deg))])
        r = inertia_request(u, st.velocity[:2], world.step_m, world.inertia) if self.compensate else u
        return Move(velocity=(float(r[0] * world.step_m), float(r[1] * world.step_m)), sonar_depth_m=self.sonar_depth(st))

    def params(self) -> dict:
        p = self.plan or {}
        return {"sweep_width_m": self.sweep_width_m, "sonar_depth_m": self.depth, "lanes_along": "xy"[p.get("along", 0)],
                "lanes_per_strip": [len(s) for s in p.get("lanes", [])], "lane_spacing_m": p.get("spacing", []),
                "strip_of": self.strip_of, "passes_completed": self.passes}
