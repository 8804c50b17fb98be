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
rounding (the last bits; tests/test_world_claims_cache.py checks 1e-12).
"""

from __future__ import annotations

import numpy as np

__all__ = ["FleetPings", "LOG_FLOOR"]

#: the smallest log likelihood ratio a ping contributes: Pd = 1 (a ``pd_cap`` of 1) would
#: give -inf, and a vessel's own -inf could not be taken back out of a sum; e^-700 is
#: ~1e-304, a P_ND of 0 for every purpose
LOG_FLOOR = -700.0


class FleetPings:
    """Every active vessel's predicted ping (cells ascending, Pd): per distinct cell
    (``cells``, ascending) the sum of the pings' log likelihood ratios (``total``) and
    how many pings reach it (``count``); each vessel's own cells and terms kept to be
    taken out again."""

    def __init__(self, order: list[str], pings: list[tuple[np.ndarray, np.ndarray]], pfa: float):
        self.slot = {vid: i for i, vid in enumerate(order)}
        lb = np.log1p(-pfa)
        with np.errstate(divide="ignore"):  # log(0) = -inf for Pd 1, floored
            self.own = [(c, np.maximum(np.log1p(-np.asarray(p, dtype=float)), LOG_FLOOR) - lb) for c, p in pings]
        if not any(c.size for c, _ in pings):
            self.cells = np.zeros(0, dtype=np.int64)
            return
        cells = np.concatenate([c for c, _ in pings])
        lr = np.concatenate([t for _, t in self.own])
        o = np.argsort(cells, kind="stable")
        cs = cells[o]
        first = np.ones(cs.size, dtype=bool)
        first[1:] = cs[1:] != cs[:-1]
        start = np.flatnonzero(first)
        self.cells = cs[start]
        self.total = np.add.reduceat(lr[o], start)
        self.count = np.diff(np.append(start, cs.size))

    def claimed(self, vid: str, idx: np.ndarray, prob: np.ndarray) -> np.ndarray:
        """``prob`` of the ascending cells ``idx`` after every other vessel's ping (a new
        array); cells no other ping reaches keep their value exactly."""
        out = np.array(prob, dtype=float)
        if idx.size == 0 or self.cells.size == 0:
            return out
        at = np.minimum(np.searchsorted(self.cells, idx), self.cells.size - 1)
        hit = self.cells[at] == idx
        L = np.where(hit, self.total[at], 0.0)
        n = np.where(hit, self.count[at], 0)
        me = self.slot.get(vid)
        if me is not None:  # its own ping is not a claim
            c, t = self.own[me]
            if c.size:
                k = np.minimum(np.searchsorted(idx, c), idx.size - 1)
                known = idx[k] == c
                k = k[known]
                L[k] -= t[known]
                n[k] -= 1
        on = np.flatnonzero(n > 0)
        if on.size:
            p = out[on]
            num = p * np.exp(L[on])
            den = num + (1.0 - p)
            out[on] = np.divide(num, den, out=np.zeros_like(num), where=den > 0)
        return out
