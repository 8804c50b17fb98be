"""The world: grid, P_ND maps, vessels and the clock, behind a Gym-like contract.

    world = World(scenario)
    states = world.reset(seed)
    stimuli = world.sense("v0")                  # what vessel v0 senses now
    states = world.step({"v0": Move(...)})      # filtered states after moves and pings
    snap = world.snapshot(); world.restore(snap)

One step: every vessel's intended move goes through the environment filter (vessels in
id order; a vessel without a move coasts), then every vessel pings in id order and the
cells within T_physical of it get the Bayesian update (Appendix B). Pings therefore start
with the second iteration, as in the seed. The world keeps the global P_ND map and, for
sharing mode ``none``, a per-vessel map updated by that vessel's own pings only, and for
the search measures (:mod:`world.measures`) the global view of the pings: per cell the
product of (1 - Pd) over every ping (``miss``) and the number of pings (``pings``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from functools import cached_property

import numpy as np

from schemas.scenario import Scenario
from world.bayes import bayes_no_detection
from world.claims import FleetPings
from world.detection import PdModel, directional_gain
from world.grid import Grid
from world.measures import pos
from world.physics import Move, VesselState, coast, filter_move, snap_sonar_depth
from world.sonar.factory import build_sonar
from world.sonar.table import SETable

__all__ = ["World", "Stimuli", "WorldSnapshot", "SHARING_MODES", "default_starts"]

SHARING_MODES = ("none", "map", "map+rules")


@dataclass
class Stimuli:
    """Everything a vessel senses in one iteration, as arrays over the sensed cells."""

    iteration: int
    vessel: VesselState
    idx: np.ndarray  # (S,) flat cell index
    pos: np.ndarray  # (S, 3)
    dist: np.ndarray  # (S,) horizontal distance, m
    bearing: np.ndarray  # (S,) math angle from the vessel to the cell, deg
    dtheta: np.ndarray  # (S,) angle between heading and bearing, [0, 180] deg
    se: np.ndarray  # (S,) signal excess incl. directional gain, dB
    prob: np.ndarray  # (S,) P_ND as this vessel may see it
    last_iter: np.ndarray  # (S,) iteration of the last ping (0: never)
    rxss: np.ndarray  # (S,) bool, false target (return signal registered)
    others: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))  # other vessels within T_virtual
    other_ids: list = field(default_factory=list)
    #: (K, 3) each other vessel's last step (its velocity per iteration, m), row by row with others
    others_vel: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))

    @property
    def n(self) -> int:
        return int(self.idx.shape[0])


@dataclass
class WorldSnapshot:
    iteration: int
    p_global: np.ndarray
    p_view: dict
    last_ping: dict
    sensed: np.ndarray
    vessels: dict  # id -> VesselState
    active: list
    #: per cell, prod of (1 - Pd) over every ping and the number of pings (None: none yet)
    miss: np.ndarray | None = None
    pings: np.ndarray | None = None
    #: per cell, the last ping's iteration over the fleet (None: the max of ``last_ping``,
    #: which then holds every vessel's); a speculation snapshot carries it instead
    last_ping_global: np.ndarray | None = None

    def copy(self) -> "WorldSnapshot":
        return WorldSnapshot(self.iteration, self.p_global.copy(), {k: v.copy() for k, v in self.p_view.items()},
                             {k: v.copy() for k, v in self.last_ping.items()}, self.sensed.copy(),
                             dict(self.vessels), list(self.active),
                             None if self.miss is None else self.miss.copy(),
                             None if self.pings is None else self.pings.copy(),
                             None if self.last_ping_global is None else self.last_ping_global.copy())

    def to_dict(self) -> dict:
        d = {"iteration": self.iteration, "p_global": self.p_global, "p_view": self.p_view,
             "last_ping": self.last_ping, "sensed": self.sensed,
             "vessels": {k: v.to_dict() for k, v in self.vessels.items()}, "active": self.active}
        if self.miss is not None:
            d["miss"], d["pings"] = self.miss, self.pings
        if self.last_ping_global is not None:
            d["last_ping_global"] = self.last_ping_global
        return d

    @classmethod
    def from_dict(cls, d: dict) -> "WorldSnapshot":
        miss, lpg = d.get("miss"), d.get("last_ping_global")
        return cls(int(d["iteration"]), np.asarray(d["p_global"], dtype=float),
                   {k: np.asarray(v, dtype=float) for k, v in d["p_view"].items()},
                   {k: np.asarray(v, dtype=np.int64) for k, v in d["last_ping"].items()},
                   np.asarray(d["sensed"], dtype=bool),
                   {k: VesselState.from_dict(v) for k, v in d["vessels"].items()}, list(d["active"]),
                   None if miss is None else np.asarray(miss, dtype=float),
                   None if miss is None else np.asarray(d["pings"], dtype=np.int64),
                   None if lpg is None else np.asarray(lpg, dtype=np.int64))

    def for_vessels(self, vessels) -> "WorldSnapshot":
        """What a speculation alternate of any of ``vessels`` replays the world from
        (:meth:`World.speculation_snapshot`), taken from this snapshot (not copied)."""
        keep = set(vessels)
        own = lambda d: {k: v for k, v in d.items() if k in keep}  # noqa: E731
        return WorldSnapshot(self.iteration, self.p_global, own(self.p_view), own(self.last_ping), self.sensed,
                             dict(self.vessels), list(self.active), None, None, self.fleet_last_ping())

    def fleet_last_ping(self) -> np.ndarray:
        """The last ping over the fleet: ``last_ping_global`` itself when carried, else the
        elementwise max of every vessel's (a new array, one vessel at a time)."""
        if self.last_ping_global is not None:
            return self.last_ping_global
        lp = list(self.last_ping.values())
        if not lp:
            raise ValueError("a snapshot without any vessel's last pings")
        out = lp[0].copy()
        for a in lp[1:]:
            np.maximum(out, a, out=out)
        return out


def default_starts(scenario: Scenario) -> list[tuple[tuple[float, float, float], float]]:
    """Start position and heading for every vessel: the file's own, else spread.

    Vessels without a start are spread along the southern edge in equal strips (a
    planner's default for a fleet entering an area), heading north; a lone vessel without
    a start starts at the seed's (1000, 1000) heading toward the centre.
    """
    sx, sy, _ = scenario.grid.size_m
    out = []
    k = len(scenario.vessels)
    for i, v in enumerate(scenario.vessels):
        if v.start_m is not None:
            start = tuple(float(c) for c in v.start_m)
        elif k == 1:
            start = (min(1000.0, sx / 2), min(1000.0, sy / 2), 0.0)
        else:
            start = ((i + 0.5) * sx / k, min(1000.0, sy / 2), 0.0)
        if v.heading_deg is not None:
            h = float(v.heading_deg)
        else:
            h = math.degrees(math.atan2(sy / 2 - start[1], sx / 2 - start[0])) if k == 1 else 90.0
        out.append(((start[0], start[1], 0.0), h))
    return out


class _Near:
    """What :meth:`World._near_of` keeps for one vessel state: its water columns within
    T_virtual (ascending) and each column's distance, bearing and dTHETA. Its cells (the
    columns' depths in order: ascending flat indices) and each cell's distance, bearing
    and dTHETA (its column's) are made at the first read, read-only."""

    __slots__ = ("state", "cols", "iz", "col_dist", "col_bearing", "col_dtheta", "_idx", "_cells", "se", "bins",
                 "se_ping")

    def __init__(self, state, cols, iz, col_dist, col_bearing, col_dtheta):
        self.state, self.cols, self.iz = state, cols, iz
        self.col_dist, self.col_bearing, self.col_dtheta = col_dist, col_bearing, col_dtheta
        self._idx = self._cells = None
        self.se = None  # SE over every cell, once a sense asked for it
        # set by a step pinging from the state: each column's table bins and directional
        # gain, and SE over the cells of the columns the ping reaches (d < T_physical)
        self.bins = self.se_ping = None

    @property
    def idx(self) -> np.ndarray:
        if self._idx is None:
            self._idx = _column_cells(self.cols, self.iz)
            self._idx.setflags(write=False)
        return self._idx

    def cells(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(distance, bearing, dTHETA) of every cell."""
        if self._cells is None:
            self._cells = tuple(a.repeat(self.iz.size) for a in (self.col_dist, self.col_bearing, self.col_dtheta))
            for a in self._cells:
                a.setflags(write=False)
        return self._cells


def _column_cells(cols: np.ndarray, iz: np.ndarray) -> np.ndarray:
    """Flat cell indices of the columns ``cols`` (ascending) at every depth ``iz`` (the
    grid's levels, 0 .. nz - 1): ascending."""
    return (cols[:, None] * iz.size + iz[None, :]).ravel()


#: grid -> its cells' centres (n, 3), read-only: the same numbers for every world of that
#: grid, built once per process (a speculation worker builds a world per alternate)
_POSITIONS: dict[tuple, np.ndarray] = {}


def _cell_positions(grid: Grid) -> np.ndarray:
    key = (grid.nx, grid.ny, grid.nz, grid.cell_x, grid.cell_y, grid.depths.tobytes())
    pos = _POSITIONS.get(key)
    if pos is None:
        if len(_POSITIONS) >= 8:
            del _POSITIONS[next(iter(_POSITIONS))]
        pos = grid.positions()
        pos.setflags(write=False)
        _POSITIONS[key] = pos
    return pos


class World:
    def __init__(self, scenario: Scenario, table: SETable | None = None, sharing: str = "map",
                 reset: bool = True, measures: bool = True):
        """``reset=False``: for a world that :meth:`restore` sets at once (a speculation's
        alternate), the per-vessel maps of :meth:`reset` (two grid-wide arrays per vessel)
        are not built only to be replaced; until a restore or reset the world has no state.
        ``measures=False``: the world keeps no measures (POS's misses, the pings per cell,
        the sensed marks), which nothing of a speculation alternate reads; the map, the
        last pings and the vessels are as they would be."""
        if sharing not in SHARING_MODES:
            raise ValueError(f"sharing must be one of {SHARING_MODES}, got {sharing!r}")
        self.scenario = scenario
        self.sharing = sharing
        self.grid = Grid.from_spec(scenario.grid)
        self.table = table if table is not None else build_sonar(scenario)
        s = scenario.sonar
        self.pd_model = PdModel(s.ts_mean_db, s.ts_sigma_db, s.pd_cap)
        self.gain_table = np.asarray(s.directional_gain_db, dtype=float)
        self.pfa = s.pfa
        self.step_m = scenario.physics.step_m
        self.inertia = scenario.physics.inertia
        self.t_physical = scenario.sensing.t_physical_m
        self.t_virtual = scenario.sensing.t_virtual_m
        self.measures = measures
        self.positions = _cell_positions(self.grid)  # read-only, shared
        self._xc, self._yc, self._iz = self.grid.xc, self.grid.yc, np.arange(self.grid.nz)
        self.rxss = self.grid.false_target_mask(scenario.grid)
        self._any_rxss = bool(self.rxss.any())
        # the table's depth row of every cell: the same for every column, so found per
        # level and repeated (not a cells x table-depths array of distances)
        nz = self.grid.nz
        self.depth_idx = np.tile(self.table.depth_index(-self.positions[:nz, 2]), self.grid.nx * self.grid.ny)
        self.vessel_ids = [v.id for v in scenario.vessels]
        #: shared modes: a vessel senses the map as the others' next pings will leave it
        self.claims = scenario.sensing.claims
        #: how many of each other vessel's next pings its claims hold
        self.claims_steps = scenario.sensing.claims_steps
        #: vessel id -> (its state, the cells and Pd of its predicted next pings)
        self._pred: dict[str, tuple] = {}
        #: (the active vessels in order, their states, world.claims.FleetPings of them)
        self._fleet: tuple | None = None
        #: vessel id -> _Near of its current state (the cells within T_virtual of it and
        #: their geometry, the ping's SE): what its ping, its sensed mark and its sense share
        self._near: dict[str, _Near] = {}
        if reset:
            self.reset(scenario.run.seed)
        else:
            self.seed = scenario.run.seed

    @cached_property
    def prior(self) -> np.ndarray:
        """The grid's prior P_T (flat), computed at first use and kept (read-only): a
        speculation alternate's world, which never resets and keeps no POS, never asks."""
        p = self.grid.prior(self.scenario.grid)
        p.setflags(write=False)
        return p

    # -- Gym-like contract -------------------------------------------------------------
    def reset(self, seed: int | None = None) -> dict[str, VesselState]:
        self.seed = self.scenario.run.seed if seed is None else int(seed)
        self.iteration = 0
        self.p_global = self.prior.copy()
        self.p_view = {vid: self.prior.copy() for vid in self.vessel_ids}
        self.last_ping = {vid: np.zeros(self.grid.n, dtype=np.int64) for vid in self.vessel_ids}
        self.last_ping_global = np.zeros(self.grid.n, dtype=np.int64)
        self.sensed = np.zeros(self.grid.n, dtype=bool)
        self.miss = np.ones(self.grid.n) if self.measures else None
        self.pings = np.zeros(self.grid.n, dtype=np.int64) if self.measures else None
        self.vessels: dict[str, VesselState] = {}
        for spec, (start, h) in zip(self.scenario.vessels, default_starts(self.scenario)):
            depth = spec.sonar_depth_m if spec.sonar_depth_m is not None else float(self.table.sonar_depths[0])
            hr = math.radians(h)
            v = (self.step_m * math.cos(hr), self.step_m * math.sin(hr), 0.0)
            self.vessels[spec.id] = VesselState(start, v, h, snap_sonar_depth(depth, self.table.sonar_depths), 0)
        self.active = list(self.vessel_ids)
        self._mark_sensed()
        return dict(self.vessels)

    def view(self, vid: str) -> np.ndarray:
        """The P_ND map vessel ``vid`` senses: its own for sharing ``none``, else global."""
        if self.sharing != "none":
            return self.p_global
        if vid not in self.p_view:
            raise KeyError(f"vessel {vid!r} has no map of its own here (a snapshot for other vessels)")
        return self.p_view[vid]

    def sense(self, vid: str) -> Stimuli:
        st = self.vessels[vid]
        near = self._near_of(vid, st)
        (dist, bearing, dtheta), idx, se = near.cells(), near.idx, self._near_se(near)
        # other vessels: with a shared map the fleet's positions are shared too and sensed
        # like any internal representation, within T_virtual; with sharing none a vessel
        # knows only what its own sensor reaches, those within T_physical (Table 3), and
        # nothing of them if its sensors cannot detect a vessel (sense_other_vessels)
        reach = self.t_physical if self.sharing == "none" else self.t_virtual
        others, other_ids, others_vel = [], [], []
        # in vessel-id order; a speculation alternate's world holds its own vessel alone
        blind = self.sharing == "none" and not self.scenario.sensing.sense_other_vessels
        other_active = set() if blind else set(self.active) - {vid}
        for oid in (self.vessel_ids if other_active else ()):
            if oid in other_active:
                op = self.vessels[oid].position
                if math.hypot(op[0] - st.position[0], op[1] - st.position[1]) <= reach:
                    others.append(op)
                    other_ids.append(oid)
                    others_vel.append(self.vessels[oid].velocity)
        prob = self.view(vid).take(idx)  # a gather is a new array; take is the cheaper gather
        last = self.last_ping[vid] if self.sharing == "none" else self.last_ping_global
        if self.claims and self.sharing != "none":
            prob = self._claimed(vid, idx, prob)
        return Stimuli(self.iteration, st, idx, self.positions.take(idx, axis=0), dist, bearing, dtheta, se,
                       prob, last.take(idx), self.rxss.take(idx),
                       np.asarray(others, dtype=float).reshape(-1, 3), other_ids,
                       np.asarray(others_vel, dtype=float).reshape(-1, 3))

    def _claimed(self, vid: str, idx: np.ndarray, prob: np.ndarray) -> np.ndarray:
        """``prob`` (of cells ``idx``) as the other vessels' next pings will leave it, each
        other vessel keeping its course (what sharing the map and the fleet's positions
        tells a vessel; the world's own filter, Pd and Bayes update predict it). The
        fleet's pings are summed by cell once per state of the fleet, in odds form
        (world.claims): each sensing vessel takes its cells' sums less its own ping."""
        if all(v == vid for v in self.active):  # no other vessel (a speculation alternate)
            return prob  # the sense's own gather, which nothing else holds
        return self._fleet_pings().claimed(vid, idx, prob)

    def _fleet_pings(self) -> FleetPings:
        """Every active vessel's predicted next ping(s), summed by cell (world.claims): built
        once per state of the fleet (the same for every vessel that senses in it; the key
        holds the states themselves, so their identities cannot be reused) and kept."""
        order = sorted(self.active)
        key = [self.vessels[v] for v in order]
        hit = self._fleet
        if hit is not None and hit[0] == order and len(hit[1]) == len(key) \
                and all(a is b for a, b in zip(hit[1], key)):
            return hit[2]
        self._predict_pings([v for v in order if not self._predicted(v)])
        pings = [self._predicted_pings(v) for v in order]
        fp = FleetPings(order, pings, self.pfa)
        self._fleet = (order, key, fp)
        return fp

    def _predicted(self, oid: str) -> bool:
        hit = self._pred.get(oid)
        return hit is not None and hit[0] is self.vessels[oid]

    def _predict_pings(self, oids) -> None:
        """:meth:`_predicted_pings` of the vessels ``oids`` computed together: each one's
        predicted states and their cells within T_physical as :meth:`ping_pd` finds them,
        then one SE gather (:meth:`_column_bins`, :meth:`_gather_bins`) and one Pd for all
        of them (the values of one ping at a time, element by element), kept as it keeps
        them."""
        if not oids:
            return
        states, geo = [], []
        for oid in oids:
            at = self.vessels[oid]
            for _ in range(self.claims_steps):
                at = filter_move(at, coast(at), self.step_m, self.inertia, self.grid.size, self.table.sonar_depths)
                states.append(at)
                geo.append(self._column_geometry(at, self.t_physical, inclusive=False))
        cols, dist, bearing, dtheta = (np.concatenate([g[k] for g in geo]) for k in range(4))
        idx = self._cells(cols)
        pd = self._pd(self._gather_bins(*self._column_bins(states, [g[0].size for g in geo], bearing, dist,
                                                           dtheta)).reshape(-1), idx)
        bounds = np.cumsum([0] + [g[0].size * self.grid.nz for g in geo])
        k = 0
        for oid in oids:
            lo, hi = bounds[k], bounds[k + self.claims_steps]
            self._pred[oid] = (self.vessels[oid], idx[lo:hi], pd[lo:hi])
            k += self.claims_steps

    def _predicted_pings(self, oid: str) -> tuple[np.ndarray, np.ndarray]:
        """(the cells the next ``sensing.claims_steps`` pings of vessel ``oid`` reach, their
        Pd), ``oid`` keeping its course (the world's filter from each predicted state to
        the next): the same for every vessel that senses it in an iteration, so computed
        once per state of ``oid`` and kept. The key is the state object itself (a frozen
        VesselState, held here so that its identity cannot be reused): a step or a restore
        that gives ``oid`` another state computes anew. The arrays are private: callers
        index them (copies) and never write into them."""
        if not self._predicted(oid):
            self._predict_pings([oid])
        _, cells, pd = self._pred[oid]
        return cells, pd

    def step(self, moves: dict[str, Move]) -> dict[str, VesselState]:
        """Apply the moves (filtered), then the pings; advance the clock by one."""
        for vid in moves:
            if vid not in self.vessels:
                raise KeyError(f"no vessel {vid!r} in this world")
        new = {}
        for vid in sorted(self.active):
            st = self.vessels[vid]
            move = moves.get(vid) or coast(st)
            new[vid] = filter_move(st, move, self.step_m, self.inertia, self.grid.size, self.table.sonar_depths)
        self.vessels.update(new)
        self.iteration += 1
        order = sorted(self.active)
        self._prepare_pings(order)
        for vid in order:
            self._ping(vid)
        self._mark_sensed()
        return {vid: self.vessels[vid] for vid in sorted(self.active)}

    def snapshot(self) -> WorldSnapshot:
        return WorldSnapshot(self.iteration, self.p_global, self.p_view, self.last_ping, self.sensed,
                             dict(self.vessels), list(self.active), self.miss, self.pings).copy()

    def speculation_snapshot(self, vessels=None) -> WorldSnapshot:
        """What a speculation alternate of any of ``vessels`` (default: every vessel) needs
        to replay this world: the shared map, the sensed marks, the fleet's states and the
        last ping over the fleet; under sharing ``none`` also those vessels' own maps and
        last pings (what they sense), in shared modes no per-vessel array (a vessel there
        senses the shared map). Not the measures (miss, pings), which an alternate does not
        score. A few grid arrays whatever the fleet's size, not two per vessel; a copy."""
        own = (self.vessel_ids if vessels is None else list(vessels)) if self.sharing == "none" else []
        unknown = [v for v in own if v not in self.p_view]
        if unknown:
            raise KeyError(f"no vessel {unknown[0]!r} in this world")
        return WorldSnapshot(self.iteration, self.p_global.copy(), {v: self.p_view[v].copy() for v in own},
                             {v: self.last_ping[v].copy() for v in own}, self.sensed.copy(), dict(self.vessels),
                             list(self.active), None, None, self.last_ping_global.copy())

    def restore(self, snap: WorldSnapshot, copy: bool = True) -> None:
        """The world as ``snap`` was. ``copy=False`` adopts the snapshot's arrays instead
        of copying them (the world then writes into them): only for a snapshot that is
        this world's own, such as a speculation worker's private copy-on-write map."""
        if copy:
            snap = snap.copy()
        self.iteration = snap.iteration
        self.p_global = snap.p_global
        self.p_view = dict(snap.p_view)
        self.last_ping = dict(snap.last_ping)
        self.last_ping_global = snap.fleet_last_ping()
        self.sensed = snap.sensed
        # a snapshot without the measures (older checkpoints) restarts them from "no ping"
        if not self.measures:
            self.miss = self.pings = None
        else:
            self.miss = snap.miss if snap.miss is not None else np.ones(self.grid.n)
            self.pings = snap.pings if snap.pings is not None else np.zeros(self.grid.n, dtype=np.int64)
        self.vessels = dict(snap.vessels)
        self.active = list(snap.active)

    # -- measures ----------------------------------------------------------------------
    def mean_p(self) -> float:
        return float(self.p_global.mean())

    def mean_p_sensed(self) -> float:
        """Mean P_ND over the cells that have come within T_virtual of a vessel: the
        quantity the seed's Fig. 9 plots (Orgsim.m averages over initialised elements).
        A world without measures keeps its sensed marks as reset or restored (all False,
        or a snapshot's), never updated: it has no such mean, a clear error as for POS."""
        if not self.measures:
            raise ValueError("this world keeps no measures (measures=False): it has no mean P_ND over sensed cells")
        return float(self.p_global[self.sensed].mean()) if self.sensed.any() else float(self.p_global.mean())

    def pos(self) -> float:
        """POS: the probability that a target present at the start has been detected by
        now (:func:`world.measures.pos`)."""
        if self.miss is None:
            raise ValueError("this world keeps no measures (measures=False): it has no POS")
        return pos(self.prior, self.miss)

    # -- internals ---------------------------------------------------------------------
    def _se(self, st: VesselState, bearing, dist, dtheta, idx) -> np.ndarray:
        base = self.table.lookup(st.position[0], st.position[1], st.sonar_depth_m, bearing, dist,
                                 self.depth_idx[idx])
        return base + directional_gain(dtheta, self.gain_table)

    def _column_bins(self, states, counts, bearing, dist, dtheta):
        """(flat index, 1 - w, w, directional gain) of water columns, state k for the next
        ``counts[k]`` of the columns (bearing, distance, dTHETA): what an SE lookup finds
        before it gathers (``SETable.column_bins``), the gain once per column (dTHETA is the
        column's), for :meth:`_gather_bins`."""
        flat, w1, w = self.table.column_bins([st.position[0] for st in states], [st.position[1] for st in states],
                                             [st.sonar_depth_m for st in states], counts, bearing, dist)
        return flat, w1, w, directional_gain(dtheta, self.gain_table)

    def _gather_bins(self, flat, w1, w, gain) -> np.ndarray:
        """(columns, depths) SE of the columns whose :meth:`_column_bins` these are, at the
        grid's levels: the values :meth:`_se` gives their cells."""
        se = self.table.gather_columns(flat, w1, w, self.depth_idx[:self.grid.nz])
        se += gain[:, None]
        return se

    def _prepare_pings(self, order) -> None:
        """SE where the vessels of ``order`` ping (the cells within T_physical of each
        state that has none yet), in one gather for all of them: the values one vessel's
        :meth:`_se` gives. The table's platform and bins and the directional gain of every
        column within T_virtual are found here, once per column, so the first sense
        gathers the rest (:meth:`_near_se`) without finding them again."""
        todo = [n for n in (self._near_of(v, self.vessels[v]) for v in order) if n.se is None and n.se_ping is None]
        if not todo:
            return
        # one state (a speculation alternate): its arrays as they are, not concatenated copies
        cols = [(n.col_bearing, n.col_dist, n.col_dtheta) for n in todo]
        b, d, dt = cols[0] if len(cols) == 1 else [np.concatenate(c) for c in zip(*cols)]
        flat, w1, w, gain = self._column_bins([n.state for n in todo], [c[0].size for c in cols], b, d, dt)
        s = 0
        for n, (bn, _, _) in zip(todo, cols):
            e = s + bn.size
            n.bins = (flat[s:e], w1[s:e], w[s:e], gain[s:e])
            s = e
        for n, se in zip(todo, self._gather(todo, [self._ping_columns(n) for n in todo])):
            n.se_ping = se.reshape(-1)

    def _ping_columns(self, near: "_Near") -> np.ndarray:
        """Which of ``near``'s columns a ping from its state reaches (d < T_physical; the
        distance is the column's, the same for its depths)."""
        return near.col_dist < self.t_physical

    def _gather(self, nears, masks=None) -> list:
        """SE (columns, depths) over the columns of each of ``nears`` (where its mask of
        ``masks``, one per column, is true), from its kept bins, in one gather for all."""
        parts = [n.bins for n in nears] if masks is None else [[a[m] for a in n.bins] for n, m in zip(nears, masks)]
        se = self._gather_bins(*(parts[0] if len(parts) == 1 else [np.concatenate(c) for c in zip(*parts)]))
        if len(nears) == 1:
            return [se]
        return np.split(se, np.cumsum([p[0].size for p in parts])[:-1])

    def _near_of(self, vid: str, st: VesselState) -> "_Near":
        """The water columns within T_virtual of state ``st`` of vessel ``vid`` (inclusive,
        ascending) with their distance, bearing and dTHETA (:class:`_Near`; its cells made
        when read): computed once per state object and kept (the key is the state itself,
        held so that its identity cannot be reused). The ping from that state takes its
        columns within T_physical from them, its sensed mark all of them, and the next
        sense of it reads them with the ping's SE bins: each element is the same
        operations on the same numbers whatever the radius or the subset, so these are the
        cells and values :meth:`ping_pd` and a fresh geometry compute, bit for bit.
        Read-only."""
        hit = self._near.get(vid)
        if hit is not None and hit.state is st:
            return hit
        cols, d, bearing, dtheta = self._column_geometry(st, self.t_virtual, inclusive=True)
        for a in (cols, d, bearing, dtheta):
            a.setflags(write=False)
        near = self._near[vid] = _Near(st, cols, self._iz, d, bearing, dtheta)
        return near

    def _near_se(self, near: "_Near") -> np.ndarray:
        """SE over the cells of ``near``, computed at its first sense and kept. For a
        state a step pinged from, the cells it pinged have theirs from the step
        (:meth:`_prepare_pings`), and the rest is gathered then for every state the step
        pinged from that no sense has read yet, in one gather; for a state no step made
        (the start, a restore) it is computed here alone."""
        if near.se is not None:
            return near.se
        if near.se_ping is None:
            dist, bearing, dtheta = near.cells()
            se = self._se(near.state, bearing, dist, dtheta, near.idx)
            se.setflags(write=False)
            near.se = se
            return se
        todo = [n for n in self._near.values() if n.se is None and n.se_ping is not None]
        if near not in todo:  # a state no longer the vessel's own (an old reference)
            todo.append(near)
        # every column from its bins: the ping's cells again (the same values) rather
        # than a gather by mask and an assembly, which cost more than they save
        for n, se in zip(todo, self._gather(todo)):
            n.se = se.reshape(-1)  # (column, depth): the cells' order
            n.se.setflags(write=False)
            n.se_ping = n.bins = None
        return near.se

    def _columns(self, p, radius: float, inclusive: bool):
        """The (ix, iy) columns whose centre is within ``radius`` of the point ``p``
        (horizontally): (column index ``ix * ny + iy``, ascending; rx; ry; distance).

        Only the columns inside the radius's bounding box are measured (the regular grid's
        index arithmetic: a column farther than ``radius`` along x or y is out), so the cost
        follows the radius, not the area. Each column's rx, ry and distance are the same
        floating-point operations on the same numbers as over every cell, bit for bit."""
        g = self.grid
        dx = self._xc - p[0]
        dy = self._yc - p[1]
        # hypot(dx, dy) >= |dx|: a column out along one axis is out; the margin of a cell
        # only keeps the box safe, the exact test below decides
        ix = (np.abs(dx) <= radius + g.cell_x).nonzero()[0]
        iy = (np.abs(dy) <= radius + g.cell_y).nonzero()[0]
        rx, ry = dx[ix], dy[iy]
        d = np.hypot(rx[:, None], ry[None, :])
        inside = d <= radius if inclusive else d < radius
        a, b = inside.nonzero()  # C order: ascending (ix, iy)
        return ix[a] * g.ny + iy[b], rx[a], ry[b], d[inside]  # d[inside]: d[a, b], the same C order

    def _cells(self, cols: np.ndarray) -> np.ndarray:
        """Flat cell indices of the columns ``cols`` (ascending) at every depth: ascending."""
        return _column_cells(cols, self._iz)

    def _geometry(self, st: VesselState, radius: float, inclusive: bool):
        """(cells within ``radius`` of the vessel, their distance, bearing, dTHETA), the
        cells in ascending flat index; computed per column and repeated over depth."""
        cols, d, bearing, dtheta = self._column_geometry(st, radius, inclusive)
        nz = self.grid.nz
        return self._cells(cols), np.repeat(d, nz), np.repeat(bearing, nz), np.repeat(dtheta, nz)

    def _column_geometry(self, st: VesselState, radius: float, inclusive: bool):
        """(the columns within ``radius`` of the vessel, ascending, their distance,
        bearing and dTHETA)."""
        cols, rx, ry, d = self._columns(st.position, radius, inclusive)
        bearing = np.degrees(np.arctan2(ry, rx))
        dtheta = np.abs(np.mod(bearing - st.heading_deg + 180.0, 360.0) - 180.0)
        return cols, d, bearing, dtheta

    def ping_pd(self, st: VesselState) -> tuple[np.ndarray, np.ndarray]:
        """(cells a ping from state ``st`` reaches (d < T_physical), their Pd); false
        targets have Pd 0. What a ping would do, without doing it (planners predict with it)."""
        idx, dist, bearing, dtheta = self._geometry(st, self.t_physical, inclusive=False)
        return idx, self._pd(self._se(st, bearing, dist, dtheta, idx), idx)

    def _ping_cells(self, vid: str) -> tuple[np.ndarray, np.ndarray]:
        """(the cells vessel ``vid``'s ping reaches, their Pd): taken from the cells within
        T_virtual of its state (SensingSpec keeps T_virtual >= T_physical), which are
        :meth:`ping_pd`'s cells and Pd bit for bit, with the SE the next sense reads
        (:meth:`_near_se`)."""
        near = self._near_of(vid, self.vessels[vid])
        if near.se is None and near.se_ping is None:
            self._prepare_pings([vid])
        reach = self._ping_columns(near)
        idx = self._cells(near.cols[reach])
        # the step's SE of those columns, or (a state sensed before its ping) the sense's
        se = near.se_ping if near.se_ping is not None else near.se.reshape(-1, self.grid.nz)[reach]
        return idx, self._pd(se.reshape(-1), idx)

    def _pd(self, se: np.ndarray, idx: np.ndarray) -> np.ndarray:
        """Pd of the cells ``idx`` at SE ``se``; false targets have Pd 0."""
        pd = self.pd_model(se)
        if self._any_rxss:
            pd[self.rxss.take(idx)] = 0.0
        return pd

    def _ping(self, vid: str) -> None:
        view = self.p_view.get(vid)
        # restored from a speculation snapshot, a shared mode's world holds no vessel's own
        # map (nothing reads it there: the vessel senses the shared map and last pings)
        if view is None and self.sharing == "none":
            raise KeyError(f"vessel {vid!r} has no map of its own here (a snapshot for other vessels)")
        idx, pd = self._ping_cells(vid)
        if idx.size == 0:
            return
        self.p_global[idx] = bayes_no_detection(self.p_global[idx], pd, self.pfa)
        if view is not None:
            view[idx] = bayes_no_detection(view[idx], pd, self.pfa)
            self.last_ping[vid][idx] = self.iteration
        self.last_ping_global[idx] = self.iteration
        if self.measures:
            self.miss[idx] *= 1.0 - pd
            self.pings[idx] += 1

    def _mark_sensed(self) -> None:
        if not self.measures:
            return
        # whole columns: the rows of the (column, depth) view (a view whatever the mask's
        # stride: the mask is one-dimensional)
        by_column = self.sensed.reshape(-1, self.grid.nz)
        for vid in self.active:
            by_column[self._near_of(vid, self.vessels[vid]).cols] = True
