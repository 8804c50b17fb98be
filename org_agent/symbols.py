"""PropertyObject, StimulusBatch and MemoryObject (SPEC section 3; Figure 3).

One symbol represents stimuli, the ORG's own state and rule conditions and effects
alike: a type (bit flags), an active mask over properties and a flat values vector over
the property space's columns. A StimulusBatch is many PropertyObjects of one type at
once, as matrices, which is what the fuzzy core evaluates.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from org_agent.properties import N_PROPS, P, PropertySpace

__all__ = ["PropertyObject", "StimulusBatch", "MemoryObject"]


@dataclass
class PropertyObject:
    type: int
    active: np.ndarray = field(default_factory=lambda: np.zeros(N_PROPS, dtype=bool))
    values: np.ndarray = field(default_factory=lambda: np.zeros(PropertySpace.n_cols))

    def set(self, p: P, value) -> "PropertyObject":
        self.active[p] = True
        self.values[PropertySpace.cols(p)] = value
        return self

    def get(self, p: P):
        v = self.values[PropertySpace.cols(p)]
        return float(v[0]) if v.size == 1 else v.copy()

    def has(self, p: P) -> bool:
        return bool(self.active[p])

    def copy(self) -> "PropertyObject":
        return PropertyObject(self.type, self.active.copy(), self.values.copy())

    def as_batch(self) -> "StimulusBatch":
        return StimulusBatch(self.type, self.active[None, :].copy(), self.values[None, :].copy())

    def props(self) -> list[P]:
        return [P(i) for i in np.flatnonzero(self.active)]


@dataclass
class StimulusBatch:
    """S symbols of one type; ``active`` is (S, P) so false targets can carry RxSS."""

    type: int
    active: np.ndarray  # (S, P) bool
    values: np.ndarray  # (S, C)

    @property
    def n(self) -> int:
        return int(self.values.shape[0])

    def row(self, i: int) -> PropertyObject:
        return PropertyObject(self.type, self.active[i].copy(), self.values[i].copy())


@dataclass
class MemoryObject:
    """A rule, an instinct, a learned association or a remembered stimulus."""

    condition: PropertyObject
    effect: PropertyObject | None = None
    merge_count: int = 0
    last_iter: int = 0
    origin: str = "learned"  # instinct | constraint | speculation | goal | rule | user
    protected: bool = False  # instincts are never replaced (Fig. 12)
    label: str = ""
    cell: int = -1  # grid cell a remembered stimulus stands for, -1 if none
