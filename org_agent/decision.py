"""Decision: self-reflection and learning from the environment filter (section VII.A-B).

Self-reflection (once per iteration): REACT to the intended change as an INTERNAL|RT
stimulus; when a reaction exists, the transition becomes (intended + predicted) / 2 +
current. The intended change and the filter's correction are both changes of the motor
property POS' (the velocity), the only one the filter alters here.

Learning from constraints: when the filtered transition differs from the intended one,
LEARN an INTERNAL|RT association, condition = the intended change, effect = the actual
change (learnenv in Decision.m).
"""

from __future__ import annotations

import numpy as np

from org_agent.memory import Core
from org_agent.properties import INTERNAL, LONGTERM, REACTIVE, P
from org_agent.symbols import MemoryObject, PropertyObject

__all__ = ["self_reflect", "internal_longterm", "constraint_rule", "CONSTRAINT_TYPE"]

CONSTRAINT_TYPE = INTERNAL | REACTIVE


def _dpos(v2) -> np.ndarray:
    return np.array([v2[0], v2[1], 0.0])


def self_reflect(core: Core, v_intended, v_prev):
    """(velocity to request (2,), predicted change (2,) or None)."""
    if not core.can_react(CONSTRAINT_TYPE):  # no constraint rule: nothing reacts
        return np.asarray(v_intended, dtype=float), None
    delta = np.asarray(v_intended, dtype=float) - np.asarray(v_prev, dtype=float)
    cond = PropertyObject(CONSTRAINT_TYPE).set(P.DPOS, _dpos(delta))
    r = core.react(cond.as_batch())
    pred, ok = r.effect(P.DPOS)
    if r.indicator.size == 0 or r.indicator[0] <= 0 or not ok[0]:
        return np.asarray(v_intended, dtype=float), None
    predicted = pred[0, :2]
    return np.asarray(v_prev, dtype=float) + (delta + predicted) / 2.0, predicted


def internal_longterm(core: Core, state: PropertyObject):
    """REACT to the ORG's current state as an INTERNAL|LT stimulus (internal instincts):
    the Reaction, or None when nothing reacts (the ORG calls it only when
    ``core.can_react(INTERNAL | LONGTERM)``, so that it builds the state only then)."""
    s = state.copy()
    s.type = INTERNAL | LONGTERM
    r = core.react(s.as_batch())
    if r.indicator.size == 0 or r.indicator[0] <= 0:
        return None
    return r


def constraint_rule(v_requested, v_prev, v_filtered, tol: float = 1e-6) -> MemoryObject | None:
    """The association the environment filter teaches, or None if it changed nothing."""
    di = np.asarray(v_requested, dtype=float) - np.asarray(v_prev, dtype=float)
    df = np.asarray(v_filtered, dtype=float) - np.asarray(v_prev, dtype=float)
    if np.maximum.reduce(np.abs(di - df), axis=None) <= tol:
        return None
    cond = PropertyObject(CONSTRAINT_TYPE).set(P.DPOS, _dpos(di))
    eff = PropertyObject(CONSTRAINT_TYPE).set(P.DPOS, _dpos(df))
    return MemoryObject(cond, eff, origin="constraint")
