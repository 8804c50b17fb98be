"""The sweep width W of the sonar model and the physical bound it implies (SPEC section 11).

Definitions (what ``orgsearch bench`` reports):

- Lateral range curve. A vessel runs a straight track at constant heading, pinging once
  per iteration, one step s = speed * dt apart, exactly as the world does: each ping
  reaches the cells at horizontal range r < T_physical, with
  Pd = PdModel(SE_table(position, sonar depth, bearing, r, target depth) + gain(dTHETA)).
  For a target at lateral range x from the track, the pings i of the pass give the
  cumulative detection probability q(x) = 1 - prod_i (1 - Pd_i). The pings' along-track
  phase relative to the target is averaged over ``phases`` equally spaced offsets in
  [0, s), so q(x) does not depend on where the target happens to sit between two pings.
- Sweep width: W = integral of q(x) dx over x in (-T_physical, T_physical) (both sides of
  the track), averaged over the grid's target depth levels (mean P_ND weighs every depth
  level equally) and over a set of passes: the four cardinal headings through sample
  platform positions of the SE table, since SE depends on position and look direction.
  W is the width of the "cookie cutter" (Pd = 1 inside W/2, 0 outside) that detects as
  many targets per unit track length as the real sonar (Koopman's sweep width).
- Clearing rate: a vessel clears at most W s of area per iteration (W v per unit time).
- Bound on t90. t90 is the first iteration with mean P_ND <= 0.1 of the initial mean. For
  the cookie cutter a swept cell's P_ND drops to ~0 and an unswept cell keeps its prior,
  so mean P_ND <= 0.1 of the initial needs the swept cells to hold at least 90% of the
  prior mass; the smallest such area, A90, is the area of the fewest grid columns that
  carry 90% of the prior mass (A90 = 0.9 A for a uniform prior; less with hot spots,
  which a planner may clear first). K vessels need at least
  ``t90_bound = ceil(A90 / (K W s))`` iterations. A vessel may change its sonar depth
  (the ORG's speculation does), so the bench takes W at the table's depth where it is
  widest (:func:`widest_sweep`).

How good a bound this is, honestly:
- optimistic for the planner in two ways: a swept cell with q < 1 keeps part of its
  P_ND, and the Bayes update (Appendix B) lowers P_ND by only
  q (1 - p) / (1 - q p) <= q of it (see :meth:`SweepWidth.pnd_width`); boundary waste
  (swath outside the area, turns) is ignored;
- not a strict lower bound in one way: the rate W s is the steady state of a straight
  pass. The first pings of a run reach a whole disk of radius T_physical (the "end cap"
  of the track), area the steady-state rate does not count. ``t90_end_caps`` subtracts
  one end cap per vessel, the disk of the equivalent cookie cutter (radius W/2), from
  A90: a weaker bound that holds for the cookie cutter whatever the path (the area within
  W/2 of a path of length L is at most W L + pi W^2 / 4). Where T_physical is large
  against the area (paper-fig15: 6 km in a 16 km square) the two differ a lot; report
  both.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from world.detection import directional_gain

__all__ = ["SweepWidth", "lateral_range_curve", "se_many", "sweep_width", "widest_sweep", "sweep_width_estimate",
           "se_at_reach", "bound_t90", "prior_area_90"]


@dataclass
class SweepWidth:
    """W and the lateral range curve it integrates (mean over passes and depths)."""

    width_m: float
    lateral_m: np.ndarray  # (M,) signed lateral range, + to port
    cum_pd: np.ndarray  # (M,) mean cumulative Pd of a straight pass
    step_m: float
    r_max_m: float
    sonar_depth_m: float
    passes: int
    per_depth_m: list = field(default_factory=list)  # W per target depth level

    def pnd_width(self, prior: float) -> float:
        """The P_ND-equivalent width for a uniform prior p: integral of the fraction of
        P_ND one pass removes, q (1 - p) / (1 - q p) <= q (so this is <= W)."""
        q = self.cum_pd
        frac = q * (1.0 - prior) / np.maximum(1.0 - q * prior, 1e-12)
        return float(frac.sum() * (self.lateral_m[1] - self.lateral_m[0]))

    def to_dict(self) -> dict:
        return {"sweep_width_m": self.width_m, "step_m": self.step_m, "r_max_m": self.r_max_m,
                "sonar_depth_m": self.sonar_depth_m, "passes": self.passes, "per_depth_m": self.per_depth_m}


def se_many(table, vx, vy, sonar_depth_m: float, bearing_deg, range_m, depth_idx) -> np.ndarray:
    """:meth:`world.sonar.SETable.lookup` for many platform positions at once.

    vx, vy (N,); bearing_deg, range_m (N, M); depth_idx (M,) or (N, M). Same rules as the
    table's lookup: nearest platform, sonar depth, azimuth and target depth, range linear.
    """
    vx = np.asarray(vx, dtype=float)
    vy = np.asarray(vy, dtype=float)
    ix = table.nearest(table.platform_x, vx)[:, None]
    iy = table.nearest(table.platform_y, vy)[:, None]
    isd = table.sonar_depth_index(sonar_depth_m)
    ia = table.azimuth_index(bearing_deg)
    r0, dr = table.ranges[0], table.ranges[1] - table.ranges[0]
    fr = np.clip((np.asarray(range_m, dtype=float) - r0) / dr, 0.0, len(table.ranges) - 1.0)
    i0 = np.minimum(fr.astype(int), len(table.ranges) - 2)
    w = fr - i0
    di = np.broadcast_to(np.asarray(depth_idx), fr.shape)
    se = table.se
    return se[ix, iy, isd, ia, i0, di] * (1.0 - w) + se[ix, iy, isd, ia, i0 + 1, di] * w


def lateral_range_curve(ping_pd, lateral_m, step_m: float, r_max_m: float, phases: int = 8) -> np.ndarray:
    """Cumulative Pd q(x) of a straight pass, averaged over the ping phase.

    ``ping_pd(along (N,), lateral (M,)) -> Pd (N, M, ...)`` gives the single-ping Pd of a
    target at lateral offset x when the vessel is ``along`` metres past it along the track
    (the caller handles geometry, SE and gain; trailing axes, e.g. target depths, are
    kept). Pings with range >= ``r_max_m`` count as 0. Returns q of shape (M, ...).
    """
    x = np.asarray(lateral_m, dtype=float)
    imax = int(math.ceil(r_max_m / step_m)) + 1
    i = np.arange(-imax, imax + 1)
    phi = (np.arange(phases) + 0.5) / phases
    along = ((i[None, :] + phi[:, None]) * step_m).ravel()  # (phases * I,)
    pd = np.asarray(ping_pd(along, x), dtype=float)
    rng = np.hypot(along[:, None], x[None, :]).reshape(len(along), len(x), *([1] * (pd.ndim - 2)))
    pd = np.where(rng < r_max_m, np.clip(pd, 0.0, 1.0), 0.0)
    with np.errstate(divide="ignore"):
        logmiss = np.log1p(-pd).reshape(phases, len(i), *pd.shape[1:]).sum(axis=1)  # (phases, M, ...)
    return (1.0 - np.exp(logmiss)).mean(axis=0)


def _pass_points(table, size, max_points: int) -> list[tuple[float, float]]:
    """Sample platform positions (inside the area) the passes go through."""
    px = np.asarray(table.platform_x, dtype=float)
    py = np.asarray(table.platform_y, dtype=float)
    px = px[(px >= 0) & (px <= size[0])] if np.any((px >= 0) & (px <= size[0])) else np.array([size[0] / 2])
    py = py[(py >= 0) & (py <= size[1])] if np.any((py >= 0) & (py <= size[1])) else np.array([size[1] / 2])
    n = max(1, int(math.floor(math.sqrt(max_points))))
    if len(px) > n:
        px = px[np.unique(np.linspace(0, len(px) - 1, n).round().astype(int))]
    if len(py) > n:
        py = py[np.unique(np.linspace(0, len(py) - 1, n).round().astype(int))]
    return [(float(a), float(b)) for a in px for b in py]


def sweep_width(world, sonar_depth_m: float | None = None, headings=(0.0, 90.0, 180.0, 270.0),
                max_points: int = 9, phases: int = 8, dx_m: float | None = None) -> SweepWidth:
    """W of ``world``'s sonar model (its SE table, PdModel, directional gain, T_physical and
    step), for the given sonar depth (default: the first vessel's)."""
    table = world.table
    s = float(world.step_m)
    R = float(world.t_physical)
    if sonar_depth_m is None:
        sonar_depth_m = world.vessels[world.vessel_ids[0]].sonar_depth_m
    dx = dx_m if dx_m is not None else R / 150.0
    n = max(2, int(math.ceil(2 * R / dx)))
    dx = 2 * R / n
    x = -R + (np.arange(n) + 0.5) * dx  # midpoints: the jump at +-R falls on a cell edge
    grid_di = table.depth_index(world.grid.depths)  # (nz,) the table depth of every level
    levels, counts = np.unique(grid_di, return_counts=True)
    weights = counts / counts.sum()
    points = _pass_points(table, world.grid.size, max_points)
    curves = np.zeros((n, len(levels)))
    npass = 0
    for h in headings:
        hr = math.radians(h)
        u = np.array([math.cos(hr), math.sin(hr)])
        nrm = np.array([-u[1], u[0]])  # to port
        for cx, cy in points:
            c = np.array([cx, cy])

            def ping_pd(along, lat):
                vxy = c[None, :] + along[:, None] * u[None, :]  # (N, 2)
                rel = lat[None, :, None] * nrm[None, None, :] - along[:, None, None] * u[None, None, :]
                rng = np.hypot(rel[..., 0], rel[..., 1])
                bearing = np.degrees(np.arctan2(rel[..., 1], rel[..., 0]))
                dtheta = np.abs(np.mod(bearing - h + 180.0, 360.0) - 180.0)
                gain = directional_gain(dtheta, world.gain_table)
                se = np.stack([se_many(table, vxy[:, 0], vxy[:, 1], sonar_depth_m, bearing, rng, d)
                               for d in levels], axis=-1)  # (N, M, L)
                return world.pd_model(se + gain[..., None])

            curves += lateral_range_curve(ping_pd, x, s, R, phases)
            npass += 1
    curves /= max(npass, 1)
    per_level = curves.sum(axis=0) * dx
    per_depth = [float(per_level[int(np.searchsorted(levels, d))]) for d in grid_di]
    mean_curve = curves @ weights
    return SweepWidth(float(mean_curve.sum() * dx), x, mean_curve, s, R, float(sonar_depth_m), npass, per_depth)


def prior_area_90(world, fraction: float = 0.9) -> float:
    """A90: the area (m^2) of the fewest grid columns holding ``fraction`` of the prior
    mass (0.9 A for a uniform prior)."""
    col = world.grid.column_mean(world.prior).ravel()
    order = np.sort(col)[::-1]
    cum = np.cumsum(order)
    k = int(np.searchsorted(cum, fraction * cum[-1] * (1 - 1e-12)) + 1)
    return min(k, col.size) * world.grid.cell_x * world.grid.cell_y


def distinct_sonar_depths(table) -> list[float]:
    """The table's sonar depths, each kept only if its SE differs from every depth kept
    before it (equal SE: the same sonar for every target, so the same W)."""
    cls = table.sonar_depth_class
    return [float(table.sonar_depths[k]) for k in range(len(cls)) if cls[k] == k]


def widest_sweep(world, **kw) -> SweepWidth:
    """W at the sonar depth where it is widest: the most a vessel that may choose its
    depth clears per unit track. A bound for such a vessel too: at each ping the area
    it sweeps, summed over the depth levels, is L W(d) s for the depth d it is at, so at
    most L max_d W(d) s (W is the mean over the levels)."""
    best = None
    for d in distinct_sonar_depths(world.table):
        sw = sweep_width(world, d, **kw)
        if best is None or sw.width_m > best.width_m:
            best = sw
    return best


def sweep_width_estimate(world, vessel_id: str | None = None) -> float:
    """A quick W (tens of milliseconds, within a few percent of :func:`sweep_width`): two
    headings through two platform positions, two ping phases, a coarser lateral grid.
    What an ORG knows of its sonar when it is built (the rule language's ``sweep_width``)."""
    vid = vessel_id if vessel_id is not None else world.vessel_ids[0]
    depth = world.vessels[vid].sonar_depth_m
    return sweep_width(world, depth, headings=(0.0, 90.0), max_points=2, phases=2,
                       dx_m=float(world.t_physical) / 40.0).width_m


def se_at_reach(world, vessel_id: str | None = None, quantile: float = 0.95) -> float:
    """The ``quantile`` of the signal excess at the sonar's reach (dB, the table's, before
    the array's gain): the SE table at range T_physical over its platform positions,
    azimuths and target depths, at the vessel's sonar depth. At 0.95 it is the SE that
    the most favourable 5 % of geometries exceed there. Where it is above 0 dB the reach
    cuts the sonar off while it still detects well (the SE = 0 contour of those
    geometries lies beyond the reach, in water no ping reaches); the ORG's instinct 4
    then aims at it (``sir_reach``, org_agent.factory.sir_reach_for)."""
    if not 0.0 <= quantile <= 1.0:
        raise ValueError(f"se_at_reach: quantile {quantile!r} is not in [0, 1]")
    t = world.table
    vid = vessel_id if vessel_id is not None else world.vessel_ids[0]
    px, py = np.meshgrid(t.platform_x, t.platform_y, indexing="ij")
    nd = t.se.shape[-1]
    # the table's azimuths as atan2 bearings (counter-clockwise from east), one per column
    bearings = np.mod(np.asarray(t.azimuths_deg, dtype=float) + 90.0, 360.0)
    b, d = np.meshgrid(bearings, np.arange(nd), indexing="ij")
    n = px.size
    se = se_many(t, px.ravel(), py.ravel(), world.vessels[vid].sonar_depth_m,
                 np.broadcast_to(b.ravel(), (n, b.size)), np.full((n, b.size), float(world.t_physical)), d.ravel())
    return float(np.quantile(se, quantile))


def bound_t90(world, width_m: float, vessels: int | None = None) -> dict:
    """The physical bound on t90 in iterations (module docstring): ``t90`` and the weaker
    ``t90_end_caps``."""
    k = len(world.vessel_ids) if vessels is None else int(vessels)
    rate = k * width_m * world.step_m  # m^2 per iteration
    a90 = prior_area_90(world)
    caps = k * math.pi * (width_m / 2.0) ** 2
    return {
        "sweep_width_m": width_m,
        "t90": int(math.ceil(a90 / rate)) if rate > 0 else None,
        "t90_end_caps": int(math.ceil(max(0.0, a90 - caps) / rate)) if rate > 0 else None,
        "area_90_m2": a90,
        "area_m2": world.grid.size[0] * world.grid.size[1],
        "clear_rate_m2_per_iteration": rate,
    }
