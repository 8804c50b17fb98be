"""From signal excess to a detection probability (SPEC section 2, Appendix B).

- The hydrophone array's directional gain by the angle between heading and bearing.
- Pd = 1 - F_TS(-SE) for a Gaussian target-strength distribution, capped.
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["fold_relative_angle", "directional_gain", "PdModel"]

_GAIN_ANGLES = np.arange(0.0, 91.0, 10.0)


def fold_relative_angle(rel_deg):
    """Fold an angle in [0, 180] between heading and bearing to [0, 90] (Mbr of the
    array is symmetric fore/aft: GenerateStimulus.m, ``th = 180 - th``)."""
    rel = np.abs(np.asarray(rel_deg, dtype=float))
    return np.where(rel > 90.0, 180.0 - rel, rel)


def directional_gain(rel_deg, table_db) -> np.ndarray:
    """Gain (dB) added to SE: the 10-degree table, linear in between."""
    return np.interp(fold_relative_angle(rel_deg), _GAIN_ANGLES, np.asarray(table_db, dtype=float))


#: (mean, sigma, cap) -> the tabulated (SE, Pd), read-only
_TABLES: dict[tuple[float, float, float], tuple[np.ndarray, np.ndarray]] = {}


class PdModel:
    """Pd(SE) = P(TS + SE > 0) = Phi((SE + mean) / sigma), capped at ``cap``.

    Like the seed's TsTable, the cumulative distribution is tabulated once (here every
    0.01 dB) and interpolated, so a vector of SE costs one ``np.interp``.
    """

    def __init__(self, ts_mean_db: float = 0.0, ts_sigma_db: float = 6.0, cap: float = 0.99):
        self.mean = float(ts_mean_db)
        self.sigma = float(ts_sigma_db)
        self.cap = float(cap)
        key = (self.mean, self.sigma, self.cap)
        if key not in _TABLES:  # the same three numbers give the same table: built once per process
            lim = 10.0 * self.sigma
            se = np.arange(-lim - abs(self.mean), lim + abs(self.mean) + 0.01, 0.01)
            z = (se + self.mean) / (self.sigma * math.sqrt(2.0))
            pd = np.minimum(self.cap, 0.5 * (1.0 + np.array([math.erf(v) for v in z])))
            se.flags.writeable = pd.flags.writeable = False  # shared by every model of these numbers
            _TABLES[key] = (se, pd)
        self._se, self._pd = _TABLES[key]

    def __call__(self, se) -> np.ndarray:
        return np.interp(np.asarray(se, dtype=float), self._se, self._pd)
