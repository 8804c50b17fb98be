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

_BY_INDEX = tuple(sorted(P))  # P(i) is _BY_INDEX[i]: the members without the enum's lookup
assert all(int(p) == i for i, p in enumerate(_BY_INDEX)), "P must number its members 0, 1, 2, ..."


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
        return [_BY_INDEX[i] for i, on in enumerate(self.active.tolist()) if on]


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

    def groups(self) -> list:
        """[(rows, active (P,))]: the batch split by active set, in the order the fuzzy
        core evaluates them (by the active set's bit key); rows is None for all."""
        return active_groups(self.active)

    def take(self, cols: np.ndarray, rows: np.ndarray | None = None) -> np.ndarray:
        """(S', C') C-contiguous float values of ``cols`` (of ``rows``, or all)."""
        v = self.values if rows is None else self.values[rows]
        return np.ascontiguousarray(np.asarray(v, dtype=float)[:, cols])


def active_groups(active) -> list:
    """Group the rows of an (S, P) active mask (or one (P,) mask for all) by active set,
    ordered by the set's bit key (membership()'s order)."""
    active = np.asarray(active, dtype=bool)
    if active.ndim == 1:
        return [(None, active)]
    if active.shape[0] == 1:
        return [(None, active[0])]
    if active.shape[0] == 0 or np.count_nonzero(active != active[0]) == 0:
        return [(None, active[0] if active.shape[0] else np.zeros(active.shape[1], dtype=bool))]
    keys = active.astype(np.int64) @ (np.int64(1) << np.arange(active.shape[1], dtype=np.int64))
    uniq, inv = np.unique(keys, return_inverse=True)
    out = []
    for g in range(len(uniq)):
        rows = np.flatnonzero(inv == g)
        out.append((rows, active[rows[0]]))
    return out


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
