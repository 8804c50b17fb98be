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

from org_agent.properties import GAUSSIAN, TRIANGULAR, PropertySpace

__all__ = ["membership", "reaction"]

_TINY = 1e-12


def _per_column_log(space: PropertySpace, U, V, cols):
    """log m for every (input, cluster, column): (S, J, C') by broadcasting."""
    lo, hi, sig, mf = space.lo[cols], space.hi[cols], space.sigma[cols], space.mf[cols]
    r = np.maximum(np.maximum(np.abs(hi - V), np.abs(lo - V)), _TINY)  # (J, C')
    d = (U[:, None, :] - V[None, :, :]) / r[None]
    gauss = -sig * d * d
    lin = np.log(np.maximum(1.0 - np.abs(d), _TINY))
    return np.where(mf == GAUSSIAN, gauss, np.where(mf == TRIANGULAR, lin, lin))


def membership(space: PropertySpace, u_vals, u_active, u_type: int, v_vals, v_active, v_type,
               variant: str = "text") -> np.ndarray:
    """(S, J) membership of S inputs to J cluster conditions.

    u_vals (S, C), u_active (S, P) or (P,), v_vals (J, C), v_active (J, P), v_type (J,).
    """
    u_vals = np.atleast_2d(np.asarray(u_vals, dtype=float))
    S, J = u_vals.shape[0], len(v_vals)
    if J == 0 or S == 0:
        return np.zeros((S, J))
    u_active = np.broadcast_to(np.asarray(u_active, dtype=bool), (S, u_active.shape[-1]))
    v_active = np.asarray(v_active, dtype=bool)
    vcol = space.col_mask(v_active)  # (J, C)
    cols = np.flatnonzero(vcol.any(axis=0))
    ucol = space.col_mask(u_active)[:, cols].astype(float)  # (S, C')
    U = u_vals[:, cols]
    V = np.asarray(v_vals, dtype=float)[:, cols]
    W = vcol[:, cols].astype(float)  # (J, C')
    lo, hi = space.lo[cols], space.hi[cols]

    N = u_active.astype(float) @ v_active.T.astype(float)  # (S, J) common properties
    M = v_active.sum(axis=1).astype(float)  # (J,)
    out_of_range = (((U > hi) | (U < lo)) * ucol) @ W.T > 0  # (S, J)

    if variant == "listing":
        logc = _per_column_log(space, U, V, cols) * (ucol[:, None, :] * W[None])  # (S, J, C')
        # per property: product of its elements -> membership per property, then mean * N/M
        props = space.prop_of_col[cols]
        uniq = np.unique(props)
        G = (props[:, None] == uniq[None, :]).astype(float)  # (C', P')
        mk = np.exp(logc @ G)  # (S, J, P')
        common = (u_active[:, uniq][:, None, :] & v_active[:, uniq][None, :, :])
        # a property out of range has membership 0
        oor_k = ((((U > hi) | (U < lo)) * ucol)[:, None, :] * W[None]) @ G > 0
        mk = np.where(oor_k, 0.0, mk)
        m = (mk * common).sum(axis=2) / np.maximum(M, 1.0)[None, :]
    else:
        gcols = space.mf[cols] == GAUSSIAN
        r = np.maximum(np.maximum(np.abs(hi - V), np.abs(lo - V)), _TINY)
        A = np.where(gcols, space.sigma[cols] / (r * r), 0.0) * W  # (J, C')
        logm = -((ucol * U * U) @ A.T - 2.0 * (ucol * U) @ (A * V).T + ucol @ (A * V * V).T)
        if not gcols.all():
            other = ~gcols
            logc = _per_column_log(space, U[:, other], V[:, other], cols[other])
            logm = logm + (logc * (ucol[:, other][:, None, :] * W[:, other][None])).sum(axis=2)
        logm = np.minimum(logm, 0.0)
        p = np.exp(-(M[None, :] - N) / np.maximum(M, 1.0)[None, :])
        m = p * np.exp(logm)

    m = np.where(out_of_range | (N == 0), 0.0, m)
    type_ok = np.asarray(v_type) == u_type
    return m * type_ok[None, :]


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
