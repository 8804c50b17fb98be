"""Pure array functions of the core fuzzy system (Appendix A, Eq. 2 and 3).

Membership of an input condition U to a cluster condition V over the N properties active
in both, M the number active in the cluster (text, SPEC section 4):

    m_k = prod_l exp(-sigma_k ((u_k(l) - v_k(l)) / r_k(l))^2),
    r_k(l) = max(|hi_k(l) - v_k(l)|, |lo_k(l) - v_k(l)|),  m_k = 0 if u is outside [lo, hi]
    m_j = p_j prod_k m_k,  p_j = exp(-(M - N) / M)

computed for S inputs and J clusters in one go: for Gaussian columns the exponent is a
quadratic form, so it is three matrix products, (S, C') @ (C', J), over the C' columns
the clusters use. Conditions of different type do not match.

Reaction (Eq. 3): O = sum_j m_j Effect_j / sum_j m_j over clusters with an effect, per
effect property (a property is averaged over the clusters that have it).

``variant="listing"`` gives the MATLAB listing's forms instead (SPEC section 12): the
property memberships averaged and scaled by N/M (clusterMbr), and the weighted effects
divided by the number of clusters with an effect (bestMatch).
"""

from __future__ import annotations

import numpy as np

from org_agent.properties import GAUSSIAN, PropertySpace

__all__ = ["membership", "reaction"]

_TINY = 1e-12


def _per_column_log(space: PropertySpace, U, V, cols):
    """log m for every (input, cluster, column): (S, J, C') by broadcasting."""
    lo, hi, sig, mf = space.lo[cols], space.hi[cols], space.sigma[cols], space.mf[cols]
    r = np.maximum(np.maximum(np.abs(hi - V), np.abs(lo - V)), _TINY)  # (J, C')
    d = (U[:, None, :] - V[None, :, :]) / r[None]
    gauss = -sig * d * d
    # triangular, and step, which Mbr.m computes the same way: 1 - |d|
    lin = np.log(np.maximum(1.0 - np.abs(d), _TINY))
    return np.where(mf == GAUSSIAN, gauss, lin)


def membership(space: PropertySpace, u_vals, u_active, u_type: int, v_vals, v_active, v_type,
               variant: str = "text") -> np.ndarray:
    """(S, J) membership of S inputs to J cluster conditions.

    u_vals (S, C), u_active (P,) for a uniform batch or (S, P), v_vals (J, C),
    v_active (J, P), v_type (J,). A non-uniform batch is evaluated per group of rows that
    share an active set (false targets carry RxSS), each group in one go.
    """
    u_vals = np.atleast_2d(np.asarray(u_vals, dtype=float))
    S, J = u_vals.shape[0], len(v_vals)
    if J == 0 or S == 0:
        return np.zeros((S, J))
    u_active = np.asarray(u_active, dtype=bool)
    if u_active.ndim == 2:
        if (u_active == u_active[0]).all():
            u_active = u_active[0]
        else:
            keys = u_active.astype(np.int64) @ (np.int64(1) << np.arange(u_active.shape[1], dtype=np.int64))
            uniq, inv = np.unique(keys, return_inverse=True)
            out = np.empty((S, J))
            for g in range(len(uniq)):
                rows = np.flatnonzero(inv == g)
                out[rows] = membership(space, u_vals[rows], u_active[rows[0]], u_type, v_vals, v_active, v_type,
                                       variant)
            return out
    v_active = np.asarray(v_active, dtype=bool)
    type_ok = np.asarray(v_type) == u_type
    common = v_active & u_active[None, :]  # (J, P)
    N = common.sum(axis=1).astype(float)  # (J,)
    M = v_active.sum(axis=1).astype(float)
    alive = type_ok & (N > 0)
    if not alive.any():
        return np.zeros((S, J))
    wcol = space.col_mask(common)  # (J, C): columns compared for each cluster
    cols = np.flatnonzero(wcol[alive].any(axis=0))
    U = u_vals[:, cols]
    V = np.asarray(v_vals, dtype=float)[:, cols]
    W = wcol[:, cols] & alive[:, None]
    lo, hi = space.lo[cols], space.hi[cols]

    if variant == "listing":
        logc = _per_column_log(space, U, V, cols) * W[None].astype(float)  # (S, J, C')
        props = space.prop_of_col[cols]
        uniq = np.unique(props)
        G = (props[:, None] == uniq[None, :]).astype(float)  # (C', P')
        mk = np.exp(logc @ G)  # (S, J, P') membership per property
        oor = ((U > hi) | (U < lo)).astype(float)
        mk = np.where((oor[:, None, :] * W[None]) @ G > 0, 0.0, mk)
        m = (mk * common[:, uniq][None]).sum(axis=2) / np.maximum(M, 1.0)[None, :]
    else:
        gcols = space.mf[cols] == GAUSSIAN
        r = np.maximum(np.maximum(np.abs(hi - V), np.abs(lo - V)), _TINY)
        A = np.where(gcols, space.sigma[cols] / (r * r), 0.0) * W  # (J, C')
        logm = -((U * U) @ A.T - 2.0 * U @ (A * V).T + (A * V * V).sum(axis=1)[None, :])
        if not gcols.all():
            other = ~gcols
            logc = _per_column_log(space, U[:, other], V[:, other], cols[other])
            logm = logm + (logc * W[:, other][None].astype(float)).sum(axis=2)
        p = np.exp(-(M - N) / np.maximum(M, 1.0))  # partial-information multiplier
        m = p[None, :] * np.exp(np.minimum(logm, 0.0))
        oor = (U > hi) | (U < lo)
        bad = np.flatnonzero(oor.any(axis=0))
        if bad.size:  # m_k = 0 for an input outside its property's range
            m = np.where(oor[:, bad].astype(float) @ W[:, bad].T.astype(float) > 0, 0.0, m)
    return m * alive[None, :]


def reaction(space: PropertySpace, m, e_vals, e_active, variant: str = "text"):
    """Reaction of S inputs from their (S, J) memberships to clusters with effects.

    Returns (cols, values (S, C'), valid (S, C')) over the columns any effect uses; a
    column is valid where some cluster having it matched (m > 0).
    """
    m = np.asarray(m, dtype=float)
    ecol = space.col_mask(np.asarray(e_active, dtype=bool))  # (J, C)
    cols = np.flatnonzero(ecol.any(axis=0))
    E = np.asarray(e_vals, dtype=float)[:, cols] * ecol[:, cols]
    num = m @ E
    den = m @ ecol[:, cols].astype(float)
    valid = den > 0
    if variant == "listing":
        n_used = max(1, int(np.asarray(e_active).any(axis=1).sum()))
        values = num / n_used
    else:
        values = np.divide(num, den, out=np.zeros_like(num), where=valid)
    return cols, values, valid
