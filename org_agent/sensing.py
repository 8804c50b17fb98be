"""The sensor module (section IV) and the attention focus (section VI.B).

Every stimulus within T_virtual becomes a row of one StimulusBatch (the properties of
Table 1: SIR, P_ND, DIST, POS, THETA' and the iteration of the last ping; false targets
also carry RxSS). REACT gives each a reaction and a membership indicator; the top N by
indicator are the attention focus.
"""

from __future__ import annotations

import numpy as np

from org_agent.properties import EXTERNAL, N_PROPS, REACTIVE, P, PropertySpace
from org_agent.symbols import StimulusBatch

__all__ = ["stimulus_batch", "attention_focus", "STIMULUS_PROPS"]

#: the properties of a virtual target (Initdata.m, VIRTUAL_TARGET.Index)
STIMULUS_PROPS = (P.DIST, P.POS, P.PROB, P.ITER, P.DTHETA, P.SIR)


def stimulus_batch(stim) -> StimulusBatch:
    """A :class:`world.Stimuli` as one batch of EXTERNAL|REACTIVE symbols."""
    S = stim.n
    cols = PropertySpace.cols
    vals = np.zeros((S, PropertySpace.n_cols))
    vals[:, cols(P.DIST)] = stim.dist[:, None]
    vals[:, cols(P.POS)] = stim.pos
    vals[:, cols(P.PROB)] = stim.prob[:, None]
    vals[:, cols(P.ITER)] = stim.last_iter[:, None]
    vals[:, cols(P.DTHETA)] = stim.dtheta[:, None]
    vals[:, cols(P.SIR)] = stim.se[:, None]
    vals[:, cols(P.RXSS)] = stim.rxss[:, None]
    active = np.zeros((S, N_PROPS), dtype=bool)
    active[:, list(STIMULUS_PROPS)] = True
    active[:, P.RXSS] = stim.rxss
    return StimulusBatch(EXTERNAL | REACTIVE, active, vals)


def attention_focus(indicator: np.ndarray, n: int) -> np.ndarray:
    """Indices of the top ``n`` stimuli by membership indicator (> 0), best first; ties
    go to the lower index so the choice is deterministic."""
    ind = np.asarray(indicator)
    cand = np.flatnonzero(ind > 0)
    if cand.size > n:
        kth = np.partition(ind[cand], cand.size - n)[cand.size - n]
        cand = cand[ind[cand] >= kth]
    order = np.lexsort((cand, -ind[cand]))
    return cand[order][:n]
