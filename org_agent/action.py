"""Action selection: effects to motor functions (section VIII; ApplyToOrg.m).

An effect on DIST' becomes a velocity: the direction from the vessel to the stimulus,
magnitude -DIST' x hi(DIST'), so LARGE_NEG moves a full step toward it and a positive
DIST' moves away. An effect on NUM_OBJECTS' changes the attention width in its range.
"""

from __future__ import annotations

import numpy as np

from org_agent.properties import P, PropertySpace

__all__ = ["dist_effect_to_velocity", "attention_change", "mean"]


def dist_effect_to_velocity(space: PropertySpace, org_xy, stim_pos, ddist) -> np.ndarray:
    """(W, 2) velocities for W stimuli with DIST' effects ``ddist`` (normalised)."""
    d = np.asarray(stim_pos, dtype=float)[:, :2] - np.asarray(org_xy, dtype=float)[None, :2]
    n = np.hypot(d[:, 0], d[:, 1])
    # the usual case: every quotient is taken, as the masked divide takes it (NaN and
    # 0 go the masked way; count_nonzero for all(), whose Python-level wrapper costs more)
    if np.count_nonzero(n > 0) == n.size:
        u = d / n[:, None]
    else:
        u = np.divide(d, n[:, None], out=np.zeros(d.shape), where=n[:, None] > 0)
    # the magnitude -DIST' x hi: the sign on the scalar (negation is exact, so the same bits)
    return u * (np.asarray(ddist, dtype=float).reshape(-1) * -space.range_hi(P.DDIST))[:, None]


def attention_change(space: PropertySpace, current: int, dnum: float) -> int:
    lo = space.lo[space.cols(P.NUM_OBJECTS)][0]
    hi = space.hi[space.cols(P.NUM_OBJECTS)][0]
    return int(np.clip(round(current + dnum * space.range_hi(P.DNUM_OBJECTS)), lo, hi))


def mean(a: np.ndarray, axis=None):
    """``a.mean(axis)`` for float64 arrays without its Python-level wrapper: the same sum
    (np.add.reduce) divided by the same count, so the same bits."""
    a = np.asarray(a)
    if a.dtype != np.float64:
        return a.mean(axis=axis)
    n = a.size if axis is None else a.shape[axis]
    return np.add.reduce(a, axis=axis) / n
