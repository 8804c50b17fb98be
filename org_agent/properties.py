"""The property space of the ORG symbol system (SPEC section 3; Initdata.m).

Every property has an index, a size (POS and POS' hold 3 elements, the rest 1), a range
[lo, hi] per element, a membership-function type and a sigma. A symbol's values are one
flat float vector over *columns* (one column per element, 24 in all), so a batch of
stimuli is a (S, 24) matrix and the fuzzy core works on whole matrices.

The seed's properties (Table 1) and one of the designer's: EDGE, a sensed cell's distance
from the nearest edge of the area, [0, half the shorter side] (docs/notes-search.md
section 13: the ORG left the strip along the edge for last).

Ranges follow the SPEC defaults, with three deliberate choices documented here:
- PROB' is [-1, 1]: the ORG's own PROB' is a signed change of its mean P_ND;
- POS is [0, size] in x and y and [-depth, 0] in z (cells lie below the surface);
- POS' (velocity, and the velocity changes learned from the environment filter) is
  [-2 s, 2 s] per component: a reversal changes a component by up to 2 s.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import IntEnum

import numpy as np

__all__ = [
    "P", "NAMES", "SIZES", "EXTERNAL", "INTERNAL", "LONGTERM", "REACTIVE", "VESSEL", "SETS",
    "GAUSSIAN", "TRIANGULAR", "STEP", "MOTOR", "N_PROPS", "PropertySpace", "type_name", "prop_by_name",
    "is_derivative",
]


class P(IntEnum):
    SIR = 0
    DSIR = 1
    PROB = 2
    DPROB = 3
    SPECULATE = 4
    DSPECULATE = 5
    POS = 6
    DPOS = 7
    DIST = 8
    DDIST = 9
    THETA = 10
    DTHETA = 11
    ITER = 12
    DITER = 13
    RXSS = 14
    DRXSS = 15
    NUM_OBJECTS = 16
    DNUM_OBJECTS = 17
    SNR_DEPTH = 18
    #: the designer's (not the seed's Table 1): a sensed cell's distance from the nearest
    #: edge of the area, m (org_agent.sensing)
    EDGE = 19


NAMES = {p: p.name.lower() for p in P}
SIZES = {p: (3 if p in (P.POS, P.DPOS) else 1) for p in P}
N_PROPS = len(P)

#: ObjectType bit flags (Table 2; Initdata.m)
EXTERNAL = 1
INTERNAL = 2
LONGTERM = 4
REACTIVE = 8
#: an external stimulus that is another searcher: a vessel sensed nearby, or the ORG's own
#: mirror image in the area's boundary (the boundary sensed as a searcher beyond it)
VESSEL = 16

#: linguistic sets (Initdata.m, SET_*)
SETS = {
    "large_neg": -1.0,
    "medium_neg": -0.5,
    "small_neg": -0.25,
    "zero": 0.01,
    "small_pos": 0.25,
    "medium_pos": 0.5,
    "large_pos": 1.0,
}

GAUSSIAN, TRIANGULAR, STEP = 0, 1, 2

#: derivative properties whose effect is a motor action (section VIII); other derivative
#: effects are intents
MOTOR = (P.DDIST, P.DNUM_OBJECTS, P.DPOS)


def type_name(t: int) -> str:
    parts = ["external" if t & EXTERNAL else "internal" if t & INTERNAL else "?"]
    parts.append("longterm" if t & LONGTERM else "reactive" if t & REACTIVE else "?")
    if t & VESSEL:
        parts.append("vessel")
    return " ".join(parts)


def prop_by_name(name: str) -> P:
    key = name.strip().lower()
    for p, n in NAMES.items():
        if n == key:
            return p
    raise KeyError(key)


def is_derivative(p: P) -> bool:
    return p.name.startswith("D") and p not in (P.DIST,)


@dataclass
class PropertySpace:
    """Columns, ranges and membership parameters of every property."""

    lo: np.ndarray  # (C,)
    hi: np.ndarray  # (C,)
    sigma: np.ndarray  # (C,)
    mf: np.ndarray  # (C,) membership function type
    step_m: float
    t_physical: float
    t_virtual: float
    #: the sonar's sweep width W (world.sweep), the rule language's ``sweep_width``
    sweep_width: float = 0.0
    #: the SE instinct 4 aims at (world.sweep.se_at_reach, floored at 0 dB), the rule
    #: language's ``sir_reach``: 0 where the sonar's SE falls below 0 inside its reach
    sir_reach: float = 0.0

    start = np.cumsum([0] + [SIZES[p] for p in P])[:-1]
    prop_of_col = np.repeat(np.arange(N_PROPS), [SIZES[p] for p in P])
    n_cols = int(sum(SIZES.values()))

    @classmethod
    def from_scenario(cls, scenario, se_min: float, se_max: float,
                      sweep_width: float | None = None, sir_reach: float = 0.0) -> "PropertySpace":
        """Ranges from the scenario; ``org.variant = "listing"`` gives THETA' the
        listing's missing range (lo = hi = 0, so its membership is 0 off dead-ahead).
        ``sweep_width``: the sonar's W (default 2 T_physical, a cookie cutter's);
        ``sir_reach``: the SE instinct 4 aims at (dB, default 0)."""
        sx, sy, sz = scenario.grid.size_m
        s = scenario.physics.step_m
        gain = scenario.sonar.directional_gain_db
        ranges = {
            P.SIR: [(se_min + min(gain), se_max + max(gain))],
            P.DSIR: [(-1.0, 1.0)],
            P.PROB: [(0.0, 1.0)],
            P.DPROB: [(-1.0, 1.0)],
            P.SPECULATE: [(0.0, 1.0)],
            P.DSPECULATE: [(-1.0, 1.0)],
            P.POS: [(0.0, sx), (0.0, sy), (-sz, 0.0)],
            P.DPOS: [(-2 * s, 2 * s)] * 3,
            P.DIST: [(0.0, scenario.sensing.t_virtual_m)],
            P.DDIST: [(s, s)],
            P.THETA: [(-180.0, 180.0)],
            P.DTHETA: [(0.0, 0.0)] if scenario.org.variant == "listing" else [(0.0, 180.0)],
            P.ITER: [(0.0, float(scenario.run.iterations))],
            P.DITER: [(0.0, 1.0)],
            P.RXSS: [(0.0, 1.0)],
            P.DRXSS: [(-1.0, 1.0)],
            P.NUM_OBJECTS: [(1.0, max(15.0, float(scenario.org.num_objects)))],
            P.DNUM_OBJECTS: [(0.0, 5.0)],
            P.SNR_DEPTH: [(min(scenario.sonar.sonar_depths_m), max(scenario.sonar.sonar_depths_m))],
            P.EDGE: [(0.0, min(sx, sy) / 2.0)],
        }
        lo = np.array([r[0] for p in P for r in ranges[p]], dtype=float)
        hi = np.array([r[1] for p in P for r in ranges[p]], dtype=float)
        sigma = np.full(cls.n_cols, 20.0)
        sigma[cls.cols(P.PROB)] = 5.0
        mf = np.full(cls.n_cols, GAUSSIAN)
        tp = scenario.sensing.t_physical_m
        return cls(lo, hi, sigma, mf, s, tp, scenario.sensing.t_virtual_m,
                   float(sweep_width) if sweep_width else 2.0 * tp, float(sir_reach))

    @classmethod
    def cols(cls, p: P) -> slice:
        return _COL_SLICES[p]

    @classmethod
    def col_mask(cls, active: np.ndarray) -> np.ndarray:
        """Property mask (..., P) -> column mask (..., C)."""
        return np.asarray(active, dtype=bool)[..., cls.prop_of_col]

    def range_hi(self, p: P) -> float:
        return float(self.hi[self.cols(p)][0])


_COL_SLICES = tuple(slice(int(PropertySpace.start[p]), int(PropertySpace.start[p]) + SIZES[p]) for p in P)
