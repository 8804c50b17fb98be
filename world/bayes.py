"""The Bayesian update of P_ND after a ping with no detection (Appendix B).

P' = (1 - Pd) P / ((1 - Pd) P + (1 - Pfa) (1 - P))
"""

from __future__ import annotations

import numpy as np

__all__ = ["bayes_no_detection"]


def bayes_no_detection(p, pd, pfa: float = 1e-5) -> np.ndarray:
    """Posterior probability that a target is present given no detection."""
    p = np.asarray(p, dtype=float)
    pd = np.asarray(pd, dtype=float)
    num = (1.0 - pd) * p
    den = num + (1.0 - pfa) * (1.0 - p)
    return np.divide(num, den, out=np.zeros_like(num), where=den > 0)
