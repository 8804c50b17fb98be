"""The sensor module (section IV) and the attention focus (section VI.B).

Every stimulus within T_virtual becomes a row of one StimulusBatch (the properties of
Table 1: SIR, P_ND, DIST, POS, THETA' and the iteration of the last ping; false targets
also carry RxSS). Given the area (the ORG knows it: its POS range), a stimulus also
carries EDGE, its distance from the nearest edge of the area (the designer's property).
In a fleet, PROB is scaled by a share where another sensed vessel lies nearer to the
cell (:func:`nearer_claims`: claims on regions by nearness). REACT gives each a reaction
and a membership indicator; the top N by indicator are the attention focus.
"""

from __future__ import annotations

import functools

import numpy as np

from org_agent.properties import EXTERNAL, N_PROPS, REACTIVE, VESSEL, P, PropertySpace
from org_agent.symbols import PropertyObject, StimulusBatch

__all__ = ["stimulus_batch", "SensedBatch", "area_of", "edge_distance", "nearer_claims", "claimants", "claim_weights",
           "attention_focus", "peer_batch", "boundary_images", "STIMULUS_PROPS", "PEER_TYPE"]

#: other searchers: vessels sensed nearby, and the ORG's images in the boundary
PEER_TYPE = EXTERNAL | REACTIVE | VESSEL

#: the properties of a virtual target (Initdata.m, VIRTUAL_TARGET.Index)
STIMULUS_PROPS = (P.DIST, P.POS, P.PROB, P.ITER, P.DTHETA, P.SIR)


def area_of(space: PropertySpace) -> tuple[float, float, float, float]:
    """(x0, y0, x1, y1) of the area: the x and y of the ORG's POS range."""
    c = PropertySpace.cols(P.POS)
    (x0, y0), (x1, y1) = space.lo[c][:2], space.hi[c][:2]
    return float(x0), float(y0), float(x1), float(y1)


def edge_distance(pos: np.ndarray, area) -> np.ndarray:
    """(S,) distance of each position (S, 3) from the nearest edge of ``area`` (x0, y0,
    x1, y1), m; 0 on the edge, negative outside."""
    x0, y0, x1, y1 = area
    x, y = pos[:, 0], pos[:, 1]
    return np.minimum(np.minimum(x - x0, x1 - x), np.minimum(y - y0, y1 - y))


def nearer_claims(pos: np.ndarray, dist: np.ndarray, others: np.ndarray) -> np.ndarray:
    """(S,) True where another sensed vessel lies nearer to the stimulus than this one:
    the horizontal distance from ``pos`` (S, 3) to the nearest of ``others`` (K, 3) is
    strictly less than the stimulus's own horizontal distance ``dist`` (S,). The cells
    so claimed are the other vessels' Voronoi cells; on a tie the cell stays this one's."""
    pos = np.asarray(pos, dtype=float)
    others = np.asarray(others, dtype=float).reshape(-1, 3)
    if not others.shape[0]:  # alone (the nearest of no vessel is undefined)
        return np.zeros(pos.shape[0], dtype=bool)
    d2 = (pos[:, None, 0] - others[None, :, 0]) ** 2 + (pos[:, None, 1] - others[None, :, 1]) ** 2
    return np.sqrt(np.minimum.reduce(d2, axis=1)) < np.asarray(dist, dtype=float)


def claimants(others, others_vel, ahead_steps: int) -> np.ndarray:
    """(K or 2K, 3) where the other vessels claim from: each vessel's position ``others``
    and, with ``ahead_steps`` > 0, also where its course takes it, its position plus
    ``ahead_steps`` times its last step ``others_vel`` (x and y; the depth kept)."""
    others = np.asarray(others, dtype=float).reshape(-1, 3)
    if ahead_steps <= 0 or not others.shape[0]:
        return others
    ahead = others.copy()
    ahead[:, :2] += float(ahead_steps) * np.asarray(others_vel, dtype=float).reshape(-1, 3)[:, :2]
    return np.concatenate([others, ahead])


def claim_weights(stim, share: float, ahead_steps: int = 0) -> np.ndarray | None:
    """(S,) the factor on each stimulus's PROB: ``share`` where another sensed vessel, or
    its position ``ahead_steps`` ahead on its course, is nearer (:func:`nearer_claims`,
    :func:`claimants`), 1 elsewhere; None when nothing is claimed."""
    others = getattr(stim, "others", None)
    if share >= 1.0 or others is None:  # a share of 1 scales nothing: spare the distances
        return None
    claimed = nearer_claims(stim.pos, stim.dist, claimants(others, stim.others_vel, ahead_steps))
    return np.where(claimed, share, 1.0) if np.count_nonzero(claimed) else None


def _prob(stim, prob_scale: float, w: np.ndarray | None) -> np.ndarray:
    """(S,) PROB: the sensed P_ND times ``prob_scale`` (at most 1), times the claim weights."""
    p = np.minimum(stim.prob * prob_scale, 1.0)
    return p if w is None else p * w


#: with ``searched_sir``: a stimulus whose PROB is below this is water already searched ...
SEARCHED_PROB = 0.02
#: ... and its SIR is its SE less this (dB), far from any aim of instinct 4
SEARCHED_SIR_DROP_DB = 60.0


def _sir(stim, prob: np.ndarray, searched_sir: bool) -> np.ndarray:
    """(S,) SIR: the sensed SE; with ``searched_sir``, SEARCHED_SIR_DROP_DB lower where PROB
    (``prob``) is below SEARCHED_PROB. Instinct 4's membership is PROB's times SIR's, and
    the Gaussian's floor leaves searched water (PROB 0: exp(-5) = 0.0067) at an aim above
    far rich water whose SE lies 20-30 dB off it (about 0.003 with a claim's half PROB):
    aimed at the reach, a fleet's vessel would circle in its searched water
    (docs/notes-search.md sections 37 and 42). Searched water carries no signal excess."""
    if not searched_sir:
        return stim.se
    se = np.asarray(stim.se, dtype=float)
    return np.where(np.asarray(prob) < SEARCHED_PROB, se - SEARCHED_SIR_DROP_DB, se)


def stimulus_batch(stim, prob_scale: float = 1.0, area=None, claim_share: float = 1.0,
                   claim_ahead: int = 0, searched_sir: bool = False) -> StimulusBatch:
    """A :class:`world.Stimuli` as one batch of EXTERNAL|REACTIVE symbols; PROB is the
    sensed P_ND times ``prob_scale`` (at most 1), times ``claim_share`` where another
    sensed vessel, or its position ``claim_ahead`` steps ahead, is nearer
    (:func:`nearer_claims`; 1: no claims); with ``area`` (:func:`area_of`) also EDGE; SIR
    is the SE, with ``searched_sir`` far below it for searched water (:func:`_sir`)."""
    S = stim.n
    cols = PropertySpace.cols
    vals = np.zeros((S, PropertySpace.n_cols))
    vals[:, cols(P.DIST)] = stim.dist[:, None]
    vals[:, cols(P.POS)] = stim.pos
    prob = _prob(stim, prob_scale, claim_weights(stim, claim_share, claim_ahead))
    vals[:, cols(P.PROB)] = prob[:, None]
    vals[:, cols(P.ITER)] = stim.last_iter[:, None]
    vals[:, cols(P.DTHETA)] = stim.dtheta[:, None]
    vals[:, cols(P.SIR)] = _sir(stim, prob, searched_sir)[:, None]
    vals[:, cols(P.RXSS)] = stim.rxss[:, None]
    active = np.zeros((S, N_PROPS), dtype=bool)
    active[:, list(STIMULUS_PROPS)] = True
    active[:, P.RXSS] = stim.rxss
    if area is not None:
        vals[:, cols(P.EDGE)] = edge_distance(stim.pos, area)[:, None]
        active[:, P.EDGE] = True
    return StimulusBatch(EXTERNAL | REACTIVE, active, vals)


@functools.cache
def _active_set(rxss: bool, edge: bool) -> np.ndarray:
    """The active set of a sensed stimulus, with RxSS (a registered return) or not and
    with EDGE or not: one read-only array per set, shared (a row's PropertyObject copies it)."""
    a = np.zeros(N_PROPS, dtype=bool)
    a[list(STIMULUS_PROPS)] = True
    a[P.RXSS] = rxss
    a[P.EDGE] = edge
    a.setflags(write=False)
    return a


_PROB_COL = int(PropertySpace.start[P.PROB])
_SIR_COL = int(PropertySpace.start[P.SIR])


class SensedBatch:
    """The batch :func:`stimulus_batch` gives, without building its (S, C) values and
    (S, P) active matrices: the fuzzy core takes only the columns its rules use
    (:meth:`take`), built from the sensed arrays with the same values; ``values`` and
    ``active`` are built on first use."""

    type = EXTERNAL | REACTIVE

    def __init__(self, stim, prob_scale: float = 1.0, area=None, claim_share: float = 1.0, claim_ahead: int = 0,
                 searched_sir: bool = False):
        self._stim = stim
        self._searched = bool(searched_sir)
        self._scale = prob_scale
        self._area = area
        self._share, self._ahead = claim_share, claim_ahead
        self._w = claim_weights(stim, claim_share, claim_ahead)
        self.n = stim.n
        self._src: dict = {}
        self._bounds: dict = {}
        self._groups = None
        self._full: StimulusBatch | None = None
        self._rx = np.asarray(stim.rxss, dtype=bool)
        self._rx_any = bool(np.count_nonzero(self._rx))

    def source(self, c: int) -> np.ndarray:
        """(S,) the sensed values behind column ``c`` as stimulus_batch() computes them
        before storing them as floats (a view where possible: read it, never write)."""
        src = self._src.get(c)
        if src is None:
            stim = self._stim
            p = int(PropertySpace.prop_of_col[c])
            if p == P.DIST:
                src = stim.dist
            elif p == P.POS:
                src = stim.pos[:, c - int(PropertySpace.start[P.POS])]
            elif p == P.PROB:
                src = _prob(stim, self._scale, self._w)
            elif p == P.ITER:
                src = stim.last_iter
            elif p == P.DTHETA:
                src = stim.dtheta
            elif p == P.SIR:
                src = _sir(stim, self.source(_PROB_COL), self._searched)
            elif p == P.RXSS:
                src = self._rx
            elif p == P.EDGE and self._area is not None:
                src = edge_distance(stim.pos, self._area)
            else:
                src = np.zeros(self.n)
            self._src[c] = src = np.asarray(src)
        return src

    def sources(self, cols: np.ndarray) -> list:
        """The source columns of ``cols`` (see :meth:`source`): the fuzzy core copies
        them block by block into its (rows, columns) scratch matrix, as floats."""
        return [self.source(int(c)) for c in cols]

    def take(self, cols: np.ndarray, rows: np.ndarray | None = None) -> np.ndarray:
        n = self.n if rows is None else len(rows)
        out = np.empty((n, len(cols)))
        for k, c in enumerate(cols):
            src = self.source(int(c))
            out[:, k] = src if rows is None else src[rows]
        return out

    def matrix(self, cols: np.ndarray):
        """(take(cols), its per-column minima, maxima (NaN ignored)): the columns copied
        once into a (C', S) matrix, whose rows reduce in one call each, then transposed
        into the C-contiguous (S, C') input. The bounds are those of the float values,
        which compare with the ranges as bounds() (stored as floats) do."""
        X = np.empty((len(cols), self.n))
        for k, c in enumerate(cols):
            X[k] = self.source(int(c))
        lo, hi = np.minimum.reduce(X, axis=1), np.maximum.reduce(X, axis=1)
        if np.count_nonzero(np.isnan(lo)) or np.count_nonzero(np.isnan(hi)):
            lo, hi = np.fmin.reduce(X, axis=1), np.fmax.reduce(X, axis=1)
        U = np.empty((self.n, len(cols)))
        np.copyto(U, X.T)
        return U, lo, hi

    def bounds(self, cols: np.ndarray, rows: np.ndarray | None = None):
        """Per-column minima and maxima (NaN ignored) of take(cols, rows)."""
        lo, hi = np.empty(len(cols)), np.empty(len(cols))
        for k, c in enumerate(cols):
            b = self._bounds.get(int(c)) if rows is None else None
            if b is None:
                src = self.source(int(c))
                if rows is not None:
                    src = src[rows]
                b = _bounds(src)
                if rows is None:
                    self._bounds[int(c)] = b
            lo[k], hi[k] = b
        return lo, hi

    def _active_row(self, rxss: bool) -> np.ndarray:
        return _active_set(bool(rxss), self._area is not None)

    def groups(self) -> list:
        g = self._groups
        if g is None:
            if not self._rx_any:
                g = [(None, self._active_row(False))]
            elif np.count_nonzero(self._rx) == self.n:
                g = [(None, self._active_row(True))]
            else:
                g = [(np.flatnonzero(~self._rx), self._active_row(False)),
                     (np.flatnonzero(self._rx), self._active_row(True))]
            self._groups = g
        return g

    def batch(self) -> StimulusBatch:
        if self._full is None:
            self._full = stimulus_batch(self._stim, self._scale, self._area, self._share, self._ahead, self._searched)
        return self._full

    @property
    def values(self) -> np.ndarray:
        return self.batch().values

    @property
    def active(self) -> np.ndarray:
        return self.batch().active

    def goal_values(self, i: int) -> tuple:
        """(POS (3,), PROB, DIST) of stimulus ``i`` as row(i) holds them."""
        stim = self._stim
        return np.asarray(stim.pos[i], dtype=float), self._prob_at(i), float(stim.dist[i])

    def _prob_at(self, i: int) -> float:
        """PROB of stimulus ``i``: the PROB column's source (:func:`_prob`, computed once)."""
        return float(self.source(_PROB_COL)[i])

    def row(self, i: int) -> PropertyObject:
        """Stimulus ``i`` as stimulus_batch(...).row(i) gives it (element by element, the
        same operations on the same values)."""
        stim, cols, values = self._stim, PropertySpace.cols, np.zeros(PropertySpace.n_cols)
        values[cols(P.DIST)] = stim.dist[i]
        values[cols(P.POS)] = stim.pos[i]
        values[cols(P.PROB)] = self._prob_at(i)
        values[cols(P.ITER)] = stim.last_iter[i]
        values[cols(P.DTHETA)] = stim.dtheta[i]
        values[cols(P.SIR)] = self.source(_SIR_COL)[i]  # the SE, or searched water's drop (_sir)
        values[cols(P.RXSS)] = self._rx[i]
        if self._area is not None:
            values[cols(P.EDGE)] = edge_distance(stim.pos[i:i + 1], self._area)[0]
        return PropertyObject(self.type, self._active_row(self._rx[i]).copy(), values)


def _bounds(src: np.ndarray) -> tuple:
    """(minimum, maximum) of a column, NaN ignored (min/max are the fast reductions;
    they give NaN only when a NaN is present, then fmin/fmax skip it)."""
    if not src.size:
        return np.nan, np.nan
    lo, hi = np.minimum.reduce(src), np.maximum.reduce(src)  # src.min() / max() without their wrappers
    if lo != lo or hi != hi:
        lo, hi = np.fmin.reduce(src), np.fmax.reduce(src)
    return lo, hi


def attention_focus(indicator: np.ndarray, n: int, finite: bool = False, groups: np.ndarray | None = None,
                    group_size: int = 0) -> np.ndarray:
    """Indices of the top ``n`` stimuli by membership indicator (> 0), best first; ties
    go to the lower index so the choice is deterministic. ``finite``: the caller knows
    ``indicator`` holds no NaN, so the n-th largest value can be found without first
    gathering the positive ones (the same choice).

    ``groups`` (S,): a group per stimulus (a fleet's ORG passes each cell's water
    column): at most one winner per group, its best stimulus, so the focus is the top
    ``n`` groups ranked by their best. With ``group_size`` (no group holds more stimuli)
    only the top ``n x group_size`` stimuli are looked at: the n-th group's best has at
    most n - 1 groups' stimuli above it."""
    if groups is None:
        return _top(indicator, n, finite)
    ind = np.asarray(indicator)
    m = ind.size if group_size <= 0 else min(ind.size, n * int(group_size))
    cand = _top(ind, m, finite) if n > 0 else np.zeros(0, dtype=np.intp)
    _, first = np.unique(np.asarray(groups)[cand], return_index=True)  # each group's first, i.e. best
    return cand[np.sort(first)[:n]]


def _top(indicator: np.ndarray, n: int, finite: bool) -> np.ndarray:
    """The top ``n`` of :func:`attention_focus` without groups."""
    ind = np.asarray(indicator)
    if n <= 0:  # no attention (NUM_OBJECTS is at least 1 in the ORG; a caller may ask)
        return np.zeros(0, dtype=np.intp)
    if finite and n < ind.size:
        part = ind.copy()
        part.partition(ind.size - n)
        kth = part[ind.size - n]  # the n-th largest of all
        if kth > 0:  # then it is the n-th largest positive one too
            cand = (ind >= kth).nonzero()[0]
            order = np.lexsort((cand, -ind[cand]))
            return cand[order][:n]
    cand = (ind > 0).nonzero()[0]
    if cand.size > n:
        vals = ind[cand]  # a gather is a copy: partitioned in place
        vals.partition(cand.size - n)
        kth = vals[cand.size - n]
        cand = cand[ind[cand] >= kth]
    order = np.lexsort((cand, -ind[cand]))
    return cand[order][:n]


def boundary_images(space: PropertySpace, org_xy, area=None) -> np.ndarray:
    """(4, 3) the ORG's mirror images in the four edges of the area (the POS range;
    ``area``: :func:`area_of` it, if the caller keeps it).

    The boundary sensed as a searcher on its far side (the method of images): a vessel
    at distance d from an edge sees its image at 2d, so the separation instincts keep it
    about half a sweep width inside, where its swath is not wasted beyond the edge."""
    x0, y0, x1, y1 = area_of(space) if area is None else area  # Python floats: the range's float64s' sums
    x, y = float(org_xy[0]), float(org_xy[1])
    return np.array([[2 * x0 - x, y, 0.0], [2 * x1 - x, y, 0.0], [x, 2 * y0 - y, 0.0], [x, 2 * y1 - y, 0.0]])


def peer_batch(space: PropertySpace, org_xy, others, images: bool = True, area=None) -> StimulusBatch:
    """Other searchers within T_virtual as one batch of ``vessel`` stimuli (POS, DIST):
    the other vessels ``others`` (K, 3) and, with ``images``, the ORG's boundary images
    (in the edges of ``area``, :func:`area_of` the space unless given)."""
    pos = np.asarray(others, dtype=float).reshape(-1, 3)
    if images:  # (the images alone when no other vessel is near: the rows vstack gives)
        im = boundary_images(space, org_xy, area)
        pos = np.vstack([pos, im]) if len(pos) else im
    dist = np.hypot(pos[:, 0] - org_xy[0], pos[:, 1] - org_xy[1])
    near = dist <= space.t_virtual
    if np.count_nonzero(near) < near.size:
        pos, dist = pos[near], dist[near]
    cols = PropertySpace.cols
    vals = np.zeros((len(pos), PropertySpace.n_cols))
    vals[:, cols(P.POS)] = pos
    vals[:, cols(P.DIST)] = dist[:, None]
    active = np.zeros((len(pos), N_PROPS), dtype=bool)
    active[:, P.POS] = True
    active[:, P.DIST] = True
    return StimulusBatch(PEER_TYPE, active, vals)
