"""Measures of a search beside t80/t90 (search theory: Koopman, Stone; SPEC section 11).

The world keeps, per cell, the product of (1 - Pd) over every ping so far (all vessels,
whatever the sharing mode: the global view; false targets have Pd 0), ``World.miss``.
From it and the prior P0:

- POS(t), the probability that a target present at the start has been detected by
  iteration t: POS(t) = 1 - sum_c P0_c prod_i (1 - Pd_c,i) / sum_c P0_c, the product over
  the pings up to iteration t. POS(0) = 0 (pings start with the first step).
- The mean time to detection over a horizon of H iterations,
  MTTD = sum_{t=0..H} (1 - POS(t)) = E[min(T, H + 1)] for the detection time T (the
  iteration of the first ping that detects a target present at the start): a target
  still undetected at the horizon counts H + 1. In iterations; lower is better.

POS concerns true detections only: a false alarm in an empty cell (Pfa in Appendix B)
is not a detection of the target, so Pfa does not enter POS. It does enter the posterior
P_ND the world keeps: P_ND_c = P0 m / (P0 m + (1 - P0)(1 - Pfa)^n) for a cell with miss
product m after n pings, which the sequential updates of :func:`world.bayes.
bayes_no_detection` compose to.

Where the vessels' time goes (:func:`sweep_effort`): each vessel-iteration up to a given
iteration (t90, say) is put in one of four classes by the water columns around the
vessel after its step, a column counting as swept from the first iteration its P_ND
(mean over depth) is at most ``swept_below`` of its P_ND at iteration 0:

- ``sweeping``: a column within T_physical became swept at this iteration;
- ``in reach``: unswept columns lie within T_physical, but none became swept;
- ``fringe``: the nearest unswept column lies beyond T_physical but within T_physical
  plus ``fringe_m``;
- ``transit``: no unswept column within that.

A column that two vessels reach in the same iteration counts as swept for both. Beside
the classes, the columns swept per vessel-iteration in each third of the iterations: a
sonar that clears its swath in one pass sweeps W x step / cell area at best (2.4 columns
for a 6 km swath, a 400 m step and 1 km cells).
"""

from __future__ import annotations

import numpy as np

__all__ = ["pos", "mean_time_to_detection", "posterior_from_miss", "sweep_effort", "EFFORT_CLASSES"]


def pos(prior, miss) -> float:
    """POS = 1 - sum P0 * miss / sum P0 (module docstring)."""
    prior = np.asarray(prior, dtype=float)
    total = float(prior.sum())
    if total <= 0:
        return 0.0
    return 1.0 - float(prior @ np.asarray(miss, dtype=float)) / total


def mean_time_to_detection(pos_series) -> float:
    """sum over t = 0..H of (1 - POS(t)) for ``pos_series`` = [POS(0), ..., POS(H)]."""
    p = np.asarray(pos_series, dtype=float)
    return float((1.0 - p).sum())


def posterior_from_miss(prior, miss, pings, pfa: float) -> np.ndarray:
    """P_ND of every cell in closed form from its miss product and its number of pings."""
    prior = np.asarray(prior, dtype=float)
    num = prior * np.asarray(miss, dtype=float)
    den = num + (1.0 - prior) * (1.0 - pfa) ** np.asarray(pings, dtype=float)
    return np.divide(num, den, out=np.zeros_like(num), where=den > 0)


#: the classes of :func:`sweep_effort`, in its order
EFFORT_CLASSES = ("sweeping", "in reach", "fringe", "transit")


def sweep_effort(col_p, col_xy, tracks, reach_m: float, until: int, swept_below: float = 0.3,
                 fringe_m: float = 2000.0) -> dict:
    """Where the vessels' time went up to iteration ``until`` (module docstring).

    ``col_p`` (T + 1, C): each water column's mean P_ND at iterations 0..T; ``col_xy``
    (C, 2): the columns' centres (m); ``tracks``: {vessel: (T, 2)} the positions after
    the steps of iterations 1..T. Returns ``classes`` {vessel: {class: count}} over
    iterations 1..until, ``series`` {vessel: (until,) class index in EFFORT_CLASSES per
    iteration}, ``share`` {class: share of all vessel-iterations}, and
    ``swept_per_vessel_iteration``: the columns newly swept per vessel-iteration in the
    thirds [0, u/3], (u/3, 2u/3], (2u/3, u] of u = ``until`` (integer bounds ``thirds``),
    and ``share_by_third``: the classes' shares in each third."""
    col_p = np.asarray(col_p, dtype=float)
    col_xy = np.asarray(col_xy, dtype=float)
    T = col_p.shape[0] - 1
    u = int(until)
    if not 1 <= u <= T:
        raise ValueError(f"sweep_effort: until {until!r} is not an iteration in 1..{T}")
    if col_xy.shape != (col_p.shape[1], 2):
        raise ValueError(f"sweep_effort: {col_xy.shape} column centres for {col_p.shape[1]} columns")
    swept = col_p <= swept_below * col_p[0][None, :]  # (T + 1, C)
    new = swept[1:u + 1] & ~swept[:u]  # (u, C): became swept at iterations 1..u
    open_before = ~swept[:u]  # unswept before each iteration's ping
    classes, series = {}, {}
    for vid, xy in tracks.items():
        xy = np.asarray(xy, dtype=float)
        if xy.ndim != 2 or xy.shape[0] < u or xy.shape[1] != 2:
            raise ValueError(f"sweep_effort: vessel {vid!r} has positions of shape {xy.shape}, needs ({u}, 2) "
                             "at least")
        d = np.hypot(xy[:u, None, 0] - col_xy[None, :, 0], xy[:u, None, 1] - col_xy[None, :, 1])  # (u, C)
        in_reach = d <= reach_m
        sweeping = np.any(new & in_reach, axis=1)
        reach_open = np.any(open_before & in_reach, axis=1)
        near_open = np.any(open_before & (d <= reach_m + fringe_m), axis=1)
        cls = np.where(sweeping, 0, np.where(reach_open, 1, np.where(near_open, 2, 3)))
        classes[vid] = {name: int(np.count_nonzero(cls == k)) for k, name in enumerate(EFFORT_CLASSES)}
        series[vid] = cls
    n = sum(sum(c.values()) for c in classes.values())
    share = {name: (sum(c[name] for c in classes.values()) / n if n else 0.0) for name in EFFORT_CLASSES}
    n_vessels = max(len(tracks), 1)
    n_swept = np.count_nonzero(swept, axis=1)
    bounds = [0, u // 3, (2 * u) // 3, u]
    rates = [float(n_swept[b] - n_swept[a]) / ((b - a) * n_vessels) if b > a else None
             for a, b in zip(bounds[:-1], bounds[1:])]
    by_third = []
    for a, b in zip(bounds[:-1], bounds[1:]):  # iterations a+1..b are series rows a..b-1
        m = (b - a) * len(series)
        by_third.append({name: (sum(int(np.count_nonzero(c[a:b] == j)) for c in series.values()) / m if m else 0.0)
                         for j, name in enumerate(EFFORT_CLASSES)})
    return {"until": u, "classes": classes, "share": share, "swept_per_vessel_iteration": rates,
            "thirds": bounds, "share_by_third": by_third, "series": series}
