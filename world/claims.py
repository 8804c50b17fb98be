"""The fleet's predicted next pings, summed by cell: the claims of a shared map.

With a shared map a vessel senses P_ND as the other vessels' next pings will leave it
(each keeping its course; ``World._claimed``). A ping without a detection multiplies a
cell's odds by a likelihood ratio (Appendix B):

    P' = (1 - Pd) P / ((1 - Pd) P + (1 - Pfa) (1 - P))
    <=>  P' / (1 - P') = lr P / (1 - P),   lr = (1 - Pd) / (1 - Pfa)

so K pings of a cell multiply its odds by the product of their ratios, whatever their
order. :class:`FleetPings` sums every active vessel's log ratios by cell once per state
of the fleet; a sensing vessel takes the sums of the cells it senses less its own ping's
terms, and applies them in one step: P' = P e^L / (P e^L + 1 - P). That is the fleet's
ping pairs once per iteration instead of every other vessel's ping per sensing vessel
(K^2 pings for a fleet of K). The result equals the updates one after the other up to
rounding (the last bits; tests/test_world_claims_cache.py checks 1e-12); a ping with Pd 1
(a ``pd_cap`` of 1) clears the cell, P' = 0, as the formula does for P < 1 (and the
one-after-the-other updates for P = 1, where it reads 0 / 0).
"""

from __future__ import annotations

import numpy as np

__all__ = ["FleetPings"]


def _terms(pd: np.ndarray, lb: float) -> tuple[np.ndarray, np.ndarray]:
    """(log likelihood ratios, certain): a ping with Pd 1 clears a cell (P' = 0 whatever
    else reaches it), so it is counted apart and adds 0 to the sum."""
    pd = np.asarray(pd, dtype=float)
    certain = pd >= 1.0
    with np.errstate(divide="ignore"):
        lr = np.where(certain, 0.0, np.log1p(-pd) - lb)
    return lr, certain


def _sum_by_cell(cells: np.ndarray, *terms: np.ndarray):
    """(the distinct cells ascending, each of ``terms`` summed over each cell's entries)."""
    o = np.argsort(cells, kind="stable")
    cs = cells[o]
    first = np.ones(cs.size, dtype=bool)
    first[1:] = cs[1:] != cs[:-1]
    start = np.flatnonzero(first)
    return (cs[start], *(np.add.reduceat(t[o], start) for t in terms))


def _by_cell(cells: np.ndarray, lr: np.ndarray, certain: np.ndarray):
    """One vessel's terms summed by cell (a vessel's pings of several steps reach a cell
    more than once): (distinct cells ascending, their sums, their certain counts)."""
    certain = certain.astype(np.int64)
    if cells.size < 2 or bool((cells[1:] > cells[:-1]).all()):
        return cells, lr, certain
    return _sum_by_cell(cells, lr, certain)


class FleetPings:
    """Every active vessel's predicted ping(s) (cells, Pd): per distinct cell
    (``cells``, ascending) the sum of the pings' log likelihood ratios (``total``) and
    how many of them have Pd 1 (``certain``); each vessel's own cells and terms kept to
    be taken out again."""

    def __init__(self, order: list[str], pings: list[tuple[np.ndarray, np.ndarray]], pfa: float):
        self.slot = {vid: i for i, vid in enumerate(order)}
        lb = np.log1p(-pfa)
        self.own = [_by_cell(np.asarray(c), *_terms(p, lb)) for c, p in pings]
        if not any(c.size for c, _ in pings):
            self.cells = np.zeros(0, dtype=np.int64)
            return
        self.cells, self.total, self.certain = _sum_by_cell(*(np.concatenate(col) for col in zip(*self.own)))

    def claimed(self, vid: str, idx: np.ndarray, prob: np.ndarray) -> np.ndarray:
        """``prob`` of the ascending cells ``idx`` after every other vessel's ping (a new
        array); a cell no other ping reaches keeps its value exactly (its sum is 0, and
        p / (p + (1 - p)) is p in floating point)."""
        out = np.array(prob, dtype=float)
        if idx.size == 0 or self.cells.size == 0:
            return out
        at = np.minimum(np.searchsorted(self.cells, idx), self.cells.size - 1)
        hit = self.cells[at] == idx
        L = np.where(hit, self.total[at], 0.0)
        z = np.where(hit, self.certain[at], 0)
        me = self.slot.get(vid)
        if me is not None:  # its own ping is not a claim
            c, t, certain = self.own[me]
            if c.size:
                k = np.minimum(np.searchsorted(idx, c), idx.size - 1)
                known = idx[k] == c
                k = k[known]
                L[k] -= t[known]
                z[k] -= certain[known]
        # a P_ND of 1 stays 1 (infinite odds), as it does update by update for Pd < 1; below
        # it the denominator is at least 1 - p > 0
        on = np.flatnonzero((L != 0.0) & (out < 1.0))
        if on.size:
            p = out[on]
            num = p * np.exp(L[on])
            out[on] = num / (num + (1.0 - p))
        out[z > 0] = 0.0
        return out
