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

__all__ = ["membership", "reaction", "MembershipPlan", "ReactionPlan", "react_blocks", "react_small", "reaction_blocks",
           "blocks", "block_size", "BLOCK", "SMALL"]

_TINY = 1e-12

#: rows of inputs per block in :func:`react_blocks` (at most): the (rows, clusters)
#: temporaries of a block stay in cache
BLOCK = 2048
#: at most this many inputs are evaluated in one go, without blocks or scratch arrays
SMALL = 64
#: a last block shorter than this joins the one before it
_TAIL = 16
#: OpenBLAS runs an (m, k) @ (k, n) product with m n k at most this on one thread
#: (interface/gemm.c: SMP_THRESHOLD_MIN 65536 x GEMM_MULTITHREAD_THRESHOLD 4); threads
#: are what made the whole-batch product slow on two busy cores
_ONE_THREAD = 262144


def block_size(n: int, k: int) -> int:
    """Rows per block for products (rows, k) @ (k, n): BLOCK, halved (down to 256) until
    each product stays on one thread."""
    b = BLOCK
    while b > 256 and b * n * k > _ONE_THREAD:
        b //= 2
    return b


def blocks(S: int, B: int = BLOCK) -> list:
    """[(start, stop)] blocks of at most about ``B`` rows for S inputs.

    A matrix product over a block of rows gives the bits the product over all rows gives
    for those rows (BLAS splits the rows the same way) when the block starts at a
    multiple of the kernel's row unroll and is a multiple of it long, or ends at S; but
    a block of one row goes to a matrix-vector kernel that rounds differently. So blocks
    start at multiples of B (a multiple of 256), and a short last block joins the
    previous one."""
    starts = list(range(0, S, B))
    if len(starts) > 1 and S - starts[-1] < _TAIL:
        starts.pop()
    return [(s, starts[i + 1] if i + 1 < len(starts) else S) for i, s in enumerate(starts)]


def block_rows(S: int, B: int = BLOCK) -> int:
    """The most rows a block of :func:`blocks` (S, B) has."""
    return max((e - s for s, e in blocks(S, B)), default=0)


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
    # C-contiguous, as the fast path's inputs are: a gather over columns may come out in
    # another layout, and with one cluster the matrix-vector product then sums in another
    # order (the last bit differs)
    U = np.ascontiguousarray(u_vals[:, cols])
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
        bad = oor.any(axis=0).nonzero()[0]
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


class PlanStructure:
    """The part of a :class:`MembershipPlan` that does not depend on the clusters' values:
    which clusters can match (type, shared properties), the compared columns, the mask W,
    the ranges, the Gaussian columns, the partial-information multiplier p_j x alive_j.
    A row whose values change while its active sets and types stay (a cluster merged, a
    goal's DIST refreshed) builds its next plan on the same structure: the same arrays,
    so the same bits."""

    def __init__(self, space: PropertySpace, u_active, u_type: int, v_active, v_type):
        u_active = np.asarray(u_active, dtype=bool)
        v_active = np.asarray(v_active, dtype=bool)
        self.J = J = len(v_active)
        type_ok = np.asarray(v_type) == u_type
        common = v_active & u_active[None, :]
        N = common.sum(axis=1).astype(float)
        M = v_active.sum(axis=1).astype(float)
        alive = type_ok & (N > 0)
        self.live = J > 0 and bool(np.count_nonzero(alive))
        if not self.live:
            return
        wcol = space.col_mask(common)
        cols = np.flatnonzero(wcol[alive].any(axis=0))
        self.cols = cols
        self.W = wcol[:, cols] & alive[:, None]
        self.lo, self.hi = space.lo[cols], space.hi[cols]
        self.gcols = gcols = space.mf[cols] == GAUSSIAN
        self.sigma = space.sigma[cols]
        self.all_gauss = bool(np.count_nonzero(gcols) == gcols.size)
        if not self.all_gauss:
            self.other = other = ~gcols
            self.o_W = self.W[:, other][None].astype(float)
        p = np.exp(-(M - N) / np.maximum(M, 1.0))  # partial-information multiplier
        # p_j m_j, then x alive_j: with alive 0 or 1 and m_j in [0, 1] that is m_j (p_j alive_j)
        self.pa = p * alive
        for a in (self.cols, self.W, self.lo, self.hi, self.gcols, self.sigma, self.pa):
            a.setflags(write=False)


class MembershipPlan:
    """Eq. 2 (text variant) prepared for one set of clusters and one input active set and
    type: everything that does not depend on the input values, computed once per row
    version (the row's ``changed()`` drops it). :meth:`membership` then gives the same
    bits as :func:`membership` for inputs with that active set: the same operands in
    the same layout go through the same matrix products and element-wise operations, in
    the same order; only rows are split into blocks, which changes no element."""

    def __init__(self, space: PropertySpace, u_active, u_type: int, v_vals, v_active, v_type, structure=None):
        """``structure``: :class:`PlanStructure` of the same space, input active set and
        type, and clusters' active sets and types (what does not depend on the clusters'
        values), if known; else computed here."""
        st = structure if structure is not None else PlanStructure(space, u_active, u_type, v_active, v_type)
        self.J = st.J
        self._ws: dict = {}
        self.live = st.live
        if not self.live:
            return
        self.cols, self.lo, self.hi, self.W = st.cols, st.lo, st.hi, st.W
        self.all_gauss = st.all_gauss
        if not self.all_gauss:
            self.other, self.o_space, self.o_cols, self.o_W = st.other, space, st.cols[st.other], st.o_W
        self.pa = st.pa
        self.structure = st
        self._set_values(np.asarray(v_vals, dtype=float)[:, st.cols])

    def _set_values(self, V) -> None:
        """What depends on the clusters' values V (J, C') over the plan's columns."""
        st = self.structure
        r = np.maximum(np.maximum(np.abs(st.hi - V), np.abs(st.lo - V)), _TINY)
        A = np.where(st.gcols, st.sigma / (r * r), 0.0) * st.W  # (J, C')
        self.V, self.A, self.AV = V, A, A * V
        # 2 A V: U (2 A V)^T is (2 U) (A V)^T bit for bit, since doubling is exact (each
        # term's product is the same real number, so it rounds the same), one pass less
        self.AV2 = 2.0 * self.AV
        self.c = (A * V * V).sum(axis=1)[None, :]
        _freeze(V, A, self.AV, self.AV2, self.c)  # a plan is shared by content: read-only, built or patched
        if not self.all_gauss:
            self.o_V = V[:, st.other]
            _freeze(self.o_V)

    def patched(self, k: int, v_row) -> "MembershipPlan":
        """This plan with cluster ``k``'s condition values replaced by ``v_row`` (C,), its
        active set and type as they were (a rule merged into a rule on the properties it
        has), and nothing built again but what depends on the values: the values in the
        layout a plan built anew has them (``copy("K")``), through the same operations,
        so the same bits."""
        new = _clone(self)
        V = self.V.copy("K")
        V[k] = np.asarray(v_row, dtype=float)[self.cols]
        new._set_values(V)
        new._ws = {}  # the tiles of c
        return new

    def workspace(self, B: int, C: int) -> dict:
        """Arrays for blocks of up to ``B`` inputs: c and p alive tiled to (B, J), so their
        element-wise operations are not broadcasts (read-only, kept with the plan), and
        scratch (new on each call, so REACTs never share it)."""
        tiles = self._ws.get(B)
        if tiles is None:
            tiles = (np.ascontiguousarray(np.broadcast_to(self.c, (B, self.J))),
                     np.ascontiguousarray(np.broadcast_to(self.pa, (B, self.J))))
            for t in tiles:
                t.setflags(write=False)
            self._ws = {B: tiles}  # one block size at a time
        return {"U": np.empty((B, C)), "tmp": np.empty((B, C)), "second": np.empty((B, self.J)),
                "c": tiles[0], "pa": tiles[1]}

    def m_block(self, U, out, ws: dict, check_range: bool = True):
        """m (B, J) of a block of inputs ``U`` (B, C') into ``out`` (B, J).

        log m = -((U U) A^T - (2 U) (A V)^T + c), computed as (2 U)(A V)^T - (U U) A^T - c,
        which is the same number (x - y = -(y - x) and (-x) - c = -(x + c) exactly; only
        the sign of a zero may differ, and exp(min(+-0, 0)) = 1 either way)."""
        n = U.shape[0]
        tmp, second = ws["tmp"][:n], ws["second"][:n]
        np.multiply(U, U, out=tmp)
        np.matmul(tmp, self.A.T, out=out)
        np.matmul(U, self.AV2.T, out=second)  # = (2 U) @ (A V)^T in membership()
        np.subtract(second, out, out=out)
        np.subtract(out, ws["c"][:n], out=out)
        if not self.all_gauss:
            logc = _per_column_log(self.o_space, U[:, self.other], self.o_V, self.o_cols)
            np.add(out, (logc * self.o_W).sum(axis=2), out=out)
        np.minimum(out, 0.0, out=out)
        np.exp(out, out=out)
        np.multiply(out, ws["pa"][:n], out=out)
        if check_range:  # m_k = 0 for an input outside its property's range
            oor = (U > self.hi) | (U < self.lo)
            bad = oor.any(axis=0).nonzero()[0]
            if bad.size:
                zero = oor[:, bad].astype(float) @ self.W[:, bad].T.astype(float) > 0
                out[zero] = 0.0
        return out

    def m_small(self, U) -> np.ndarray:
        """m (S, J) of a few inputs in one go: :meth:`m_block`'s operations without the
        scratch arrays and tiles (broadcasts cost nothing at this size)."""
        out = (U * U) @ self.A.T
        out = np.subtract(U @ self.AV2.T, out, out=out)  # (2 U) (A V)^T, as in m_block
        np.subtract(out, self.c, out=out)
        if not self.all_gauss:
            logc = _per_column_log(self.o_space, U[:, self.other], self.o_V, self.o_cols)
            np.add(out, (logc * self.o_W).sum(axis=2), out=out)
        np.minimum(out, 0.0, out=out)
        np.exp(out, out=out)
        np.multiply(out, self.pa, out=out)
        oor = (U > self.hi) | (U < self.lo)
        if np.count_nonzero(oor):  # m_k = 0 for an input outside its property's range
            bad = oor.any(axis=0).nonzero()[0]
            out[oor[:, bad].astype(float) @ self.W[:, bad].T.astype(float) > 0] = 0.0
        return out

    def out_of_range(self, lo, hi) -> bool:
        """Whether inputs with these per-column minima / maxima (NaN ignored) can lie
        outside a property's range (then blocks are checked row by row)."""
        return bool(np.count_nonzero(lo < self.lo) or np.count_nonzero(hi > self.hi))

    def membership(self, U) -> np.ndarray:
        """(S, J) memberships of inputs ``U`` (S, C') over ``self.cols``."""
        U = np.ascontiguousarray(U, dtype=float)
        S = U.shape[0]
        if not self.live or S == 0:
            return np.zeros((S, self.J))
        if S <= SMALL:
            return self.m_small(U)
        out = np.empty((S, self.J))
        bs = block_size(self.J, U.shape[1])
        check = S <= bs or self.out_of_range(*column_bounds(U))
        ws = self.workspace(block_rows(S, bs), U.shape[1])
        for s, e in blocks(S, bs):
            self.m_block(U[s:e], out[s:e], ws, check)
        return out


def _clone(obj):
    """A shallow copy of a plan: its attributes, the same objects (``copy.copy`` without
    the pickle protocol's round trip, which costs more than the patch it precedes)."""
    new = object.__new__(type(obj))
    new.__dict__.update(obj.__dict__)
    return new


def _freeze(*arrays) -> None:
    for a in arrays:
        a.setflags(write=False)


def column_bounds(U):
    """Per-column minimum and maximum of ``U`` (S, C'), NaN ignored."""
    return np.fmin.reduce(U, axis=0), np.fmax.reduce(U, axis=0)


class ReactionPlan:
    """Eq. 3 (text variant) prepared for one set of clusters with effects: the effect
    columns, the effect matrix and the column mask as :func:`reaction` builds them."""

    def __init__(self, space: PropertySpace, e_vals, e_active):
        ecol = space.col_mask(np.asarray(e_active, dtype=bool))
        self.cols = cols = np.flatnonzero(ecol.any(axis=0))
        self.index = {int(c): k for k, c in enumerate(cols)}
        self.E = np.asarray(e_vals, dtype=float)[:, cols] * ecol[:, cols]
        self.D = ecol[:, cols].astype(float)
        _freeze(self.cols, self.E, self.D)  # shared by content: read-only, built or patched

    def patched(self, k: int, e_row) -> "ReactionPlan":
        """This plan with cluster ``k``'s effect values replaced by ``e_row`` (C,), its
        active set as it was: row k of E computed as :meth:`__init__` computes it."""
        new = _clone(self)
        new.E = self.E.copy("K")
        new.E[k] = np.asarray(e_row, dtype=float)[self.cols] * self.D[k].astype(bool)
        new.E.setflags(write=False)
        return new


def react_small(mplan: MembershipPlan, rplan: ReactionPlan, U):
    """(m, values, valid, indicator) of a few inputs (see :func:`react_blocks`)."""
    m = mplan.m_small(U)
    num, den = m @ rplan.E, m @ rplan.D
    valid = den > 0
    values = np.divide(num, den, out=np.zeros(num.shape), where=valid)  # zeros_like without its wrapper
    return m, values, valid, np.maximum.reduce(m, axis=1)  # m.max(axis=1) without its wrapper


def _indicator(mb, ind):
    """The largest m_j of each row (max(axis=1) is slow on short rows): from four clusters
    on, over a transposed copy, whose reduction runs along contiguous rows; below, column
    by column. A maximum is exact, so both give the same bits."""
    J = mb.shape[1]
    if J == 1:
        ind[:] = mb[:, 0]
    elif J >= 4:
        t = np.empty((J, mb.shape[0]))
        np.copyto(t, mb.T)
        np.maximum.reduce(t, axis=0, out=ind)
    else:
        np.maximum(mb[:, 0], mb[:, 1], out=ind)
        for j in range(2, J):
            np.maximum(ind, mb[:, j], out=ind)


def react_blocks(mplan: MembershipPlan, rplan: ReactionPlan, U, m, values, valid, indicator, bounds=None):
    """Eq. 2 and Eq. 3 fused, block by block, for S inputs over ``mplan.cols``: writes
    m (S, J), the reaction values and valid (S, E') and the indicator (S,) into the given
    arrays (``values`` zero on entry). Same bits as :func:`membership` then
    :func:`reaction`. ``U``: the inputs (S, C'), or a list of C' source columns (S,)
    each, copied block by block into a scratch matrix (as floats, so with the values
    ``U`` would hold). ``bounds``: the inputs' per-column minima and maxima, if known."""
    S, J = m.shape
    E, D = rplan.E, rplan.D
    columns = isinstance(U, list)
    C = len(U) if columns else U.shape[1]
    bs = block_size(J, max(C, E.shape[1]))
    B = block_rows(S, bs)
    ws = mplan.workspace(B, C)
    # range test: rows are checked in each block, unless the per-column bounds show
    # that no input lies outside a range
    check = True if bounds is None else mplan.out_of_range(*bounds)
    num = np.empty((B, E.shape[1]))
    den = np.empty((B, E.shape[1]))
    Ub = ws["U"]
    for s, e in blocks(S, bs):
        n = e - s
        if columns:
            for k, src in enumerate(U):
                Ub[:n, k] = src[s:e]
            block = Ub[:n]
        else:
            block = U[s:e]
        mb = mplan.m_block(block, m[s:e], ws, check)
        np.matmul(mb, E, out=num[:n])
        np.matmul(mb, D, out=den[:n])
        vb = np.greater(den[:n], 0, out=valid[s:e])
        np.divide(num[:n], den[:n], out=values[s:e], where=vb)
        _indicator(mb, indicator[s:e])


def reaction_blocks(rplan: ReactionPlan, m, values, valid, indicator):
    """Eq. 3 and the indicator from memberships m (S, J) already computed, block by block
    (the same bits as :func:`reaction` over all of m); ``values`` zero on entry."""
    S = m.shape[0]
    if S <= SMALL:
        num, den = m @ rplan.E, m @ rplan.D
        np.greater(den, 0, out=valid)
        np.divide(num, den, out=values, where=valid)
        np.maximum.reduce(m, axis=1, out=indicator)
        return
    bs = block_size(m.shape[1], rplan.E.shape[1])
    B = block_rows(S, bs)
    num = np.empty((B, rplan.E.shape[1]))
    den = np.empty((B, rplan.E.shape[1]))
    for s, e in blocks(S, bs):
        n, mb = e - s, m[s:e]
        np.matmul(mb, rplan.E, out=num[:n])
        np.matmul(mb, rplan.D, out=den[:n])
        vb = np.greater(den[:n], 0, out=valid[s:e])
        np.divide(num[:n], den[:n], out=values[s:e], where=vb)
        _indicator(mb, indicator[s:e])
