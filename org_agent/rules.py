"""A readable rule language for instincts and long-term goals (SPEC section 6).

    [external|internal] [reactive|longterm] [vessel]:
        IF <prop> IS <value> [AND <prop> IS <value>]...
        THEN <prop> IS <value> [AND ...]
        [INTENT <prop> IS <value> [AND ...]]

e.g. ``IF prob IS large_pos AND dtheta IS zero AND dist IS t_physical THEN ddist IS
large_neg INTENT dprob IS large_neg`` (instinct 3). Keywords are case-insensitive.

Properties are the names of :class:`org_agent.properties.P` (``prob``, ``dprob``,
``dist``, ``ddist``, ``dtheta``, ``sir``, ``iter``, ``pos`` ...). Values are a set name
(``large_neg`` ... ``large_pos``), a number, ``t_physical``/``t_virtual``/``sweep_width``
or a multiple of one (``0.5*t_physical``), ``sir_reach`` (the SE instinct 4 aims at, dB),
or ``x,y,z`` for ``pos``. In a condition a set name is the support of the membership function, the
set's value times the property's upper range (the note in Instinct.m): ``prob IS
large_pos`` is P_ND = 1, ``dtheta IS zero`` is 1.8 degrees. In an effect a derivative
property takes a normalised value in [-1, 1] that is scaled by its range when applied.
INTENT properties are effects that map to no motor function; they say what a rule is for.
``instinct1``, ``instinct2`` and ``instinct3`` stand for the seed's three instincts;
``instinct4`` is the designer's reduction instinct (not the seed's, docs/notes-search.md
section 10): P_ND very large where the sonar's signal excess is ``sir_reach``: 0 dB, the
Pd = 0.5 range where Pd(SE) is steepest, so a step toward the cell gains the most
detection probability; or, for a vessel searching alone with a sonar whose reach cuts it
off while it still detects well, the SE its favourable geometries keep at the reach
(section 37 there).
``edge`` is the designer's edge instinct (section 13 there): P_ND very large at the
area's edge (the EDGE property) half T_physical away.
"""

from __future__ import annotations

import re

import numpy as np

from org_agent.properties import (EXTERNAL, INTERNAL, LONGTERM, MOTOR, NAMES, REACTIVE, SETS, SIZES, VESSEL, P,
                                  PropertySpace, is_derivative, prop_by_name)
from org_agent.symbols import MemoryObject, PropertyObject

__all__ = ["RuleError", "parse_rule", "rule_text", "check_rules", "INSTINCTS", "instincts_for"]

INSTINCTS = {
    "instinct1": "IF prob IS large_pos THEN ddist IS large_neg INTENT dprob IS large_neg",
    "instinct2": "IF prob IS large_pos AND dtheta IS zero THEN ddist IS large_neg INTENT dprob IS large_neg",
    "instinct3": ("IF prob IS large_pos AND dtheta IS zero AND dist IS t_physical "
                  "THEN ddist IS large_neg INTENT dprob IS large_neg"),
    # the designer's (not the seed's): the expected reduction Pd x P_ND through the SIR
    # property. SE = 0 is where Pd(SE) = Phi((SE + TS mean) / sigma) is steepest at the
    # default TS mean 0: the cells whose detection a step toward them improves the most.
    # Where the favourable geometries' SE = 0 contour lies beyond T_physical (no ping
    # reaches it), the step that gains the most is the one that brings a cell inside the
    # reach, so a vessel searching alone aims at the SE there: sir_reach = max(0, that SE)
    # (org_agent.factory.sir_reach_for; a fleet's vessels keep 0 dB; docs/notes-search.md
    # section 37)
    "instinct4": "IF prob IS large_pos AND sir IS sir_reach THEN ddist IS large_neg INTENT dprob IS large_neg",
    # the designer's edge instinct: unsearched water at the area's edge about half
    # T_physical away draws the vessel in, so the strip along the edge is swept on the
    # way, not left for the end (instinct 4 keeps unsearched water at the sonar's fringe
    # and the boundary images keep the vessel half a sweep width inside;
    # docs/notes-search.md section 13)
    "edge": ("IF prob IS large_pos AND edge IS 0 AND dist IS 0.5*t_physical "
             "THEN ddist IS large_neg INTENT dprob IS large_neg"),
}


def instincts_for(texts, space: PropertySpace) -> list[str]:
    """The instincts an ORG learns from ``org.instincts``: every one, except the edge
    instinct beside instinct 4 when instinct 4 aims at the reach (``sir_reach`` > 0). The
    edge instinct sweeps the strip along the edge that instinct 4's 0 dB aim leaves at the
    sonar's fringe; aimed at the reach, instinct 4 sweeps that strip itself, and the edge
    instinct would only draw the vessel to half T_physical off the edge, its swath half
    outside the area (docs/notes-search.md section 37)."""
    names = [t.strip().lower() for t in texts]
    if space.sir_reach > 0 and "instinct4" in names:
        return [t for t, n in zip(texts, names) if n != "edge"]
    return list(texts)


class RuleError(ValueError):
    """A rule that cannot be parsed; the message quotes the rule and names the problem."""


_TOKEN = re.compile(r"\s+")


def _type_of(words: list[str], default: int, rule: str) -> int:
    t = default
    for w in words:
        if w == "external":
            t = (t & ~INTERNAL) | EXTERNAL
        elif w == "internal":
            t = (t & ~EXTERNAL) | INTERNAL
        elif w in ("reactive", "rt"):
            t = (t & ~LONGTERM) | REACTIVE
        elif w in ("longterm", "lt"):
            t = (t & ~REACTIVE) | LONGTERM
        elif w == "vessel":
            t = (t & ~INTERNAL) | EXTERNAL | VESSEL
        else:
            raise RuleError(f"rule {rule!r}: unknown type word {w!r} (use external|internal, reactive|longterm "
                            "and vessel)")
    return t


#: the ranges of the scenario and the sonar a value may name, alone or as a multiple
#: ("0.5*t_physical"); ``sir_reach`` is a signal excess (dB), instinct 4's aim
_RANGES = {"t_physical": lambda s: s.t_physical, "t_virtual": lambda s: s.t_virtual,
           "sweep_width": lambda s: s.sweep_width, "sir_reach": lambda s: s.sir_reach}


def _value(p: P, text: str, space: PropertySpace, in_condition: bool, rule: str):
    key = text.lower()
    size = SIZES[p]
    if key in SETS:
        v = SETS[key]
        if in_condition:
            return np.full(size, v * float(np.max(np.abs(np.r_[space.lo[space.cols(p)], space.hi[space.cols(p)]]))))
        return np.full(size, v)
    factor, star, name = key.rpartition("*")
    if star and name in _RANGES:  # "0.5*t_physical": a multiple of a range of the scenario
        try:
            f = float(factor)
        except ValueError:
            raise RuleError(f"rule {rule!r}: {text!r}: the factor {factor!r} is not a number") from None
        if not np.isfinite(f) or f < 0:
            raise RuleError(f"rule {rule!r}: {text!r}: the factor must be a finite number >= 0")
        return np.full(size, f * _RANGES[name](space))
    if key in _RANGES:
        return np.full(size, _RANGES[key](space))
    parts = key.split(",")
    try:
        nums = [float(x) for x in parts]
    except ValueError:
        raise RuleError(f"rule {rule!r}: {text!r} is not a set ({', '.join(SETS)}), a number, "
                        f"t_physical, t_virtual, sweep_width or sir_reach (or a multiple: 0.5*t_physical)") from None
    if len(nums) == 1:
        nums = nums * size
    if len(nums) != size:
        raise RuleError(f"rule {rule!r}: property {NAMES[p]} takes {size} numbers, got {len(parts)}")
    if not in_condition and is_derivative(p) and any(abs(x) > 1 for x in nums):
        raise RuleError(f"rule {rule!r}: the effect on {NAMES[p]} is normalised to [-1, 1], got {text}")
    return np.asarray(nums, dtype=float)


def _clauses(words: list[str], rule: str, where: str):
    """Split 'a IS b AND c IS d' into [(a, b), (c, d)]."""
    out, i = [], 0
    while i < len(words):
        if i + 2 >= len(words) or words[i + 1].lower() != "is":
            raise RuleError(f"rule {rule!r}: expected '<property> IS <value>' in the {where} part near "
                            f"{' '.join(words[i:i + 3])!r}")
        out.append((words[i], words[i + 2]))
        i += 3
        if i < len(words):
            if words[i].lower() != "and":
                raise RuleError(f"rule {rule!r}: expected AND in the {where} part, got {words[i]!r}")
            i += 1
    if not out:
        raise RuleError(f"rule {rule!r}: the {where} part is empty")
    return out


def _prop(name: str, rule: str) -> P:
    try:
        return prop_by_name(name)
    except KeyError:
        raise RuleError(f"rule {rule!r}: unknown property {name!r}; known: {', '.join(NAMES.values())}") from None


def parse_rule(text: str, space: PropertySpace, default_type: int = EXTERNAL | REACTIVE,
               origin: str = "rule") -> MemoryObject:
    """Parse one rule into a MemoryObject (condition + effect)."""
    rule = text.strip()
    if rule.lower() in INSTINCTS:
        mo = parse_rule(INSTINCTS[rule.lower()], space, default_type, origin)
        mo.label = rule.lower()
        return mo
    head, sep, body = rule.partition(":")
    if sep and not head.strip().lower().startswith("if"):
        obj_type = _type_of(head.lower().split(), default_type, rule)
    else:
        obj_type, body = default_type, rule
    words = _TOKEN.split(body.strip())
    if not words or words[0].lower() != "if":
        raise RuleError(f"rule {rule!r}: a rule starts with IF")
    low = [w.lower() for w in words]
    if "then" not in low:
        raise RuleError(f"rule {rule!r}: a rule needs THEN")
    t = low.index("then")
    k = low.index("intent") if "intent" in low else len(words)
    if k < t:
        raise RuleError(f"rule {rule!r}: INTENT comes after THEN")
    cond = PropertyObject(obj_type)
    for name, val in _clauses(words[1:t], rule, "IF"):
        p = _prop(name, rule)
        cond.set(p, _value(p, val, space, True, rule))
    effect = PropertyObject(obj_type)
    for name, val in _clauses(words[t + 1:k], rule, "THEN"):
        p = _prop(name, rule)
        effect.set(p, _value(p, val, space, False, rule))
    if k < len(words):
        for name, val in _clauses(words[k + 1:], rule, "INTENT"):
            p = _prop(name, rule)
            if p in MOTOR:
                raise RuleError(f"rule {rule!r}: {name} maps to a motor function and cannot be an intent")
            effect.set(p, _value(p, val, space, False, rule))
    return MemoryObject(cond, effect, origin=origin, label=rule)


def _fmt(v: np.ndarray) -> str:
    return ",".join([f"{x:.6g}" for x in v.tolist()])  # Python floats format faster, to the same text


#: rule texts by content: a rule base is written out every iteration (rulebase.jsonl, the
#: learned message) and most of its rules have not changed since the last one
_TEXTS: dict[tuple, str] = {}
_TEXTS_MAX = 4096


def rule_text(mo: MemoryObject) -> str:
    """A MemoryObject back in the rule language (numbers, not set names)."""
    c, e = mo.condition, mo.effect
    key = (c.type, c.values.tobytes(), c.active.tobytes(), None if e is None else (e.values.tobytes(),
                                                                                   e.active.tobytes()))
    text = _TEXTS.get(key)
    if text is None:
        if len(_TEXTS) >= _TEXTS_MAX:
            _TEXTS.clear()  # refills within an iteration; no order to keep, safe from any thread
        _TEXTS[key] = text = _rule_text(mo)
    return text


def _rule_text(mo: MemoryObject) -> str:
    t = mo.condition.type
    head = ("internal" if t & INTERNAL else "external") + " " + ("longterm" if t & LONGTERM else "reactive") \
        + (" vessel" if t & VESSEL else "")
    conds = [f"{NAMES[p]} IS {_fmt(mo.condition.values[PropertySpace.cols(p)])}" for p in mo.condition.props()]
    text = f"{head}: IF " + " AND ".join(conds)
    if mo.effect is not None and mo.effect.active.any():
        props = mo.effect.props()
        motor = [p for p in props if p in MOTOR]
        intent = [p for p in props if p not in MOTOR]
        if motor:
            text += " THEN " + " AND ".join(f"{NAMES[p]} IS {_fmt(mo.effect.values[PropertySpace.cols(p)])}" for p in motor)
        if intent:
            text += (" INTENT " if motor else " THEN ") + " AND ".join(
                f"{NAMES[p]} IS {_fmt(mo.effect.values[PropertySpace.cols(p)])}" for p in intent)
    return text


def check_rules(scenario, space: PropertySpace, where: str | None = None) -> None:
    """Parse every rule of a scenario; a bad one raises RuleError naming its field (and
    ``where``, the file, if given)."""
    for field, default in (("instincts", EXTERNAL | REACTIVE), ("longterm_rules", EXTERNAL | LONGTERM),
                           ("idle_longterm_rules", EXTERNAL | LONGTERM),
                           ("separation_rules", EXTERNAL | REACTIVE | VESSEL)):
        for i, text in enumerate(getattr(scenario.org, field)):
            try:
                parse_rule(text, space, default)
            except RuleError as e:
                raise RuleError(f"{where or 'scenario ' + scenario.name}: org.{field}[{i}]: {e}") from None
