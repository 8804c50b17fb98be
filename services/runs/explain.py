"""``orgsearch explain``: the rule base as linguistic rules, and why a decision was made.

Rules are stored as rule text (:func:`org_agent.rules.rule_text`, numbers). Here each
condition value is mapped back to a linguistic set word the way the rule language maps
words to values (a set is its value times the property's upper range, SPEC section 6):

- magnitudes (P_ND, dTHETA, last ping, ...): value / range -> VERY SMALL (< 0.125),
  SMALL (< 0.375), MEDIUM (< 0.625), LARGE (< 0.875), VERY LARGE; so P_ND = 1
  (``large_pos``) is VERY LARGE and dTHETA = 1.8 deg (``zero``) is VERY SMALL;
- distance by the sensing ranges of Table 3: within T_physical/2 VERY SMALL, within
  T_physical SMALL (the cells a ping reaches; ``dist IS t_physical`` of instinct 3),
  up to halfway to T_virtual MEDIUM, up to T_virtual LARGE, beyond VERY LARGE;
- signal excess by what it means for detection, SE / sigma_TS (Pd = Phi(SE / sigma)):
  < -1.5 VERY SMALL, < -0.5 SMALL, < 0.5 MEDIUM, < 1.5 LARGE, else VERY LARGE;
- effects of derivative properties (normalised to [-1, 1]): |v| < 0.125 NO CHANGE,
  < 0.375 SMALL, < 0.75 MEDIUM, else LARGE, DECREASE or INCREASE; ``ddist`` -1 is
  "distance LARGE DECREASE"; effects that drive no motor function are intents.

Origins: instinct, constraint learning, speculation, shared (``map+rules``), long-term
goal (a remembered stimulus), designer rule, static goal.
"""

from __future__ import annotations

import json
import math
import re
from pathlib import Path

from services.runs.jsonl import read_jsonl

__all__ = ["RuleContext", "parse_rule_text", "linguistic", "explain_rulebase", "explain_iteration",
           "explain_decision", "rulebase_at", "rulebase_from_rows", "ORIGINS", "ExplainError"]

ORIGINS = {
    "instinct": "instinct",
    "constraint": "constraint learning",
    "speculation": "speculation",
    "shared": "shared by another vessel",
    "goal": "long-term goal (remembered stimulus)",
    "rule": "designer rule",
    "static_goal": "static goal",
    "user": "user rule",
    "learned": "learned",
}

#: property names as the rules say them, in the order conditions are read out
LABELS = {
    "prob": "P_ND", "dprob": "P_ND", "dtheta": "dTHETA", "theta": "heading", "dist": "distance",
    "ddist": "distance", "sir": "signal excess", "dsir": "signal excess", "iter": "last ping",
    "diter": "last ping", "pos": "position", "dpos": "velocity change", "rxss": "return signal",
    "drxss": "return signal", "num_objects": "attention width", "dnum_objects": "attention width",
    "snr_depth": "sonar depth", "speculate": "speculation", "dspeculate": "speculation",
}
ORDER = ["prob", "dtheta", "dist", "sir", "iter", "rxss", "pos", "theta", "num_objects", "snr_depth",
         "speculate", "dpos", "dprob"]
MOTOR = ("ddist", "dnum_objects", "dpos")

_MAG = ["VERY SMALL", "SMALL", "MEDIUM", "LARGE", "VERY LARGE"]


class ExplainError(ValueError):
    """A run folder that cannot be explained; the message says what is missing."""


class RuleContext:
    """The ranges the words are relative to, from a run's scenario.json."""

    def __init__(self, scenario: dict):
        sens = scenario.get("sensing", {})
        phys = scenario.get("physics", {})
        self.t_physical = float(sens.get("t_physical_m", 3000.0))
        self.t_virtual = float(sens.get("t_virtual_m", 16000.0))
        self.step_m = float(phys.get("speed_mps", 4.44)) * float(phys.get("dt_s", 90.0))
        self.iterations = float(scenario.get("run", {}).get("iterations", 150))
        self.ts_sigma = float(scenario.get("sonar", {}).get("ts_sigma_db", 6.0))
        #: a fleet's ORG attends to water columns (org.attend_columns), a lone one to cells
        self.by_column = bool(scenario.get("org", {}).get("attend_columns", False)) and \
            len(scenario.get("vessels", [])) > 1

    @classmethod
    def default(cls) -> "RuleContext":
        return cls({})


def _mag_word(frac: float) -> str:
    f = abs(frac)
    for t, w in zip((0.125, 0.375, 0.625, 0.875), _MAG):
        if f < t:
            return w
    return _MAG[-1]


def _change_word(v: float) -> str:
    a = abs(v)
    if a < 0.125:
        return "NO CHANGE"
    size = "SMALL" if a < 0.375 else "MEDIUM" if a < 0.75 else "LARGE"
    return f"{size} {'DECREASE' if v < 0 else 'INCREASE'}"


def parse_rule_text(text: str) -> dict:
    """rule_text -> {type, conditions [(prop, [values])], effects [...], intents [...]}."""
    head, sep, body = text.partition(":")
    if not sep:
        head, body = "", text
    body = body.strip()
    if not body.upper().startswith("IF "):
        raise ExplainError(f"not a rule: {text!r}")
    body = body[3:]
    parts = re.split(r"\s+(THEN|INTENT)\s+", body)
    sections = {"IF": parts[0]}
    for k in range(1, len(parts) - 1, 2):
        sections[parts[k]] = parts[k + 1]

    def clauses(s: str):
        out = []
        for c in re.split(r"\s+AND\s+", s.strip()):
            name, _, val = c.partition(" IS ")
            vals = [float(v) for v in val.split(",")] if val else []
            out.append((name.strip().lower(), vals))
        return out

    conds = clauses(sections["IF"])
    then = clauses(sections["THEN"]) if "THEN" in sections else []
    intents = clauses(sections["INTENT"]) if "INTENT" in sections else []
    effects = [c for c in then if c[0] in MOTOR]
    intents = [c for c in then if c[0] not in MOTOR] + intents
    return {"type": head.strip(), "conditions": conds, "effects": effects, "intents": intents}


def _vec(vals, unit="km", scale=1000.0) -> str:
    xs = [f"{v / scale:.1f}" for v in vals[:2]]
    s = f"({xs[0]} {unit}, {xs[1]} {unit}"
    if len(vals) > 2 and vals[2] != 0:
        s += f", {abs(vals[2]):.0f} m deep"
    return s + ")"


def _condition(name: str, vals: list, ctx: RuleContext) -> str:
    v = vals[0] if vals else float("nan")
    label = LABELS.get(name, name)
    if name == "prob":
        return f"{label} is {_mag_word(v)}"
    if name == "dtheta":
        return f"{label} is {_mag_word(v / 180.0)}"
    if name == "dist":
        if v <= 0.5 * ctx.t_physical * 1.0001:
            w = "VERY SMALL"
        elif v <= ctx.t_physical * 1.0001:
            w = "SMALL"
        elif v <= 0.5 * (ctx.t_physical + ctx.t_virtual):
            w = "MEDIUM"
        elif v <= ctx.t_virtual * 1.0001:
            w = "LARGE"
        else:
            w = "VERY LARGE"
        return f"{label} is {w}"
    if name == "sir":
        return f"{label} is {_mag_word_signed(v / ctx.ts_sigma)} ({v:+.1f} dB)"
    if name == "iter":
        return f"{label} is {_mag_word(v / max(ctx.iterations, 1.0))} (iteration {v:.0f})"
    if name == "rxss":
        return f"{label} is {'SET (false target)' if v >= 0.5 else 'CLEAR'}"
    if name == "pos":
        return f"{label} is {_vec(vals)}"
    if name == "theta":
        return f"{label} is {v:.0f} deg"
    if name == "num_objects":
        return f"{label} is {v:.0f} stimuli"
    if name == "snr_depth":
        return f"{label} is {v:.0f} m"
    if name == "dpos":
        mag = math.hypot(*vals[:2])
        return (f"intended {label} is {_mag_word(mag / (2 * ctx.step_m))} "
                f"({vals[0]:+.0f} m, {vals[1]:+.0f} m)")
    if name == "dprob":
        return f"{label} change is {_change_word(v)}"
    return f"{label} is {_mag_word(v)}"


def _mag_word_signed(z: float) -> str:
    for t, w in zip((-1.5, -0.5, 0.5, 1.5), _MAG):
        if z < t:
            return w
    return _MAG[-1]


def _effect(name: str, vals: list, ctx: RuleContext) -> str:
    label = LABELS.get(name, name)
    if name == "dpos":
        mag = math.hypot(*vals[:2])
        return f"actual {label} {_mag_word(mag / (2 * ctx.step_m))} ({vals[0]:+.0f} m, {vals[1]:+.0f} m)"
    return f"{label} {_change_word(vals[0] if vals else 0.0)}"


def linguistic(rule: str, ctx: RuleContext | None = None) -> str:
    """One rule's text in words, e.g. instinct 3: ``IF P_ND is VERY LARGE AND dTHETA is
    VERY SMALL AND distance is SMALL THEN distance LARGE DECREASE, intent P_ND LARGE
    DECREASE``. A condition without effect (a remembered goal) reads ``REMEMBER ...``."""
    ctx = ctx or RuleContext.default()
    r = parse_rule_text(rule)
    conds = sorted(r["conditions"], key=lambda c: (ORDER.index(c[0]) if c[0] in ORDER else len(ORDER), c[0]))
    text = " AND ".join(_condition(n, v, ctx) for n, v in conds)
    effects = [_effect(n, v, ctx) for n, v in r["effects"]]
    intents = ["intent " + _effect(n, v, ctx) for n, v in r["intents"]]
    if not effects and not intents:
        return f"REMEMBER {text}"
    return f"IF {text} THEN " + ", ".join(effects + intents)


# -- run folders -----------------------------------------------------------------------
def _load(run: Path):
    if not (run / "summary.json").exists():
        raise ExplainError(f"{run} is not a run folder (no summary.json)")
    summary = json.loads((run / "summary.json").read_text())
    scenario = json.loads((run / "scenario.json").read_text()) if (run / "scenario.json").exists() else {}
    return summary, scenario


def _rule_line(r: dict, ctx: RuleContext) -> str:
    origin = ORIGINS.get(r.get("origin", ""), r.get("origin", "?"))
    if r.get("origin") == "shared" and r.get("label"):
        origin = r["label"]
    try:
        words = linguistic(r["rule"], ctx)
    except (ExplainError, ValueError):
        words = r["rule"]
    tag = f" [{r['label']}]" if r.get("label") and r.get("origin") == "instinct" else ""
    return (f"  #{r['cluster']:<4d} {words}\n"
            f"         origin {origin}{tag}; merges {r['merge_count']}; last updated iteration {r['last_iter']}"
            f"{'; protected' if r.get('protected') else ''}\n"
            f"         rule: {r['rule']}")


def rulebase_lines(rules: list[dict], ctx: RuleContext) -> list[str]:
    out = []
    for row, title in (("rt", "reactive rules"), ("lt", "long-term rules and goals")):
        rr = [r for r in rules if r.get("row") == row]
        if not rr:
            continue
        out.append(f" {title} ({len(rr)}):")
        out.extend(_rule_line(r, ctx) for r in sorted(rr, key=lambda r: r["slot"]))
    return out


def explain_rulebase(run_dir) -> str:
    """The rule base of each vessel at the end of the run, as linguistic rules."""
    run = Path(run_dir)
    summary, scenario = _load(run)
    ctx = RuleContext(scenario)
    path = run / "rulebase.json"
    rulebases = json.loads(path.read_text()) if path.exists() else {}
    lines = [f"{summary['scenario']} ({summary.get('planner', 'org')}): rule base at the end of the run "
             f"(iteration {summary['iterations']})"]
    if not rulebases:
        lines.append(f" planner {summary.get('planner')!r} has no rule base: only an ORG learns rules")
        return "\n".join(lines)
    for vid, rules in rulebases.items():
        lines.append("")
        lines.append(f"vessel {vid}:")
        lines.extend(rulebase_lines(rules, ctx))
    return "\n".join(lines)


def rulebase_from_rows(rows, vessel: str, iteration: int) -> dict[int, dict]:
    """{cluster id: rule base entry} of ``vessel`` as of the world clock ``iteration``,
    from rulebase.jsonl rows (in file order)."""
    state: dict[int, dict] = {}
    for row in rows:
        if row["vessel"] != vessel:
            continue
        if row["iteration"] > iteration:
            break
        for r in row["changed"]:
            state[int(r["cluster"])] = r
        for cid in row["gone"]:
            state.pop(int(cid), None)
    return state


def rulebase_at(run_dir, vessel: str, iteration: int) -> dict[int, dict]:
    """{cluster id: rule base entry} of ``vessel`` as of the world clock ``iteration``
    (rulebase.jsonl replayed); empty if the run did not record it."""
    return rulebase_from_rows(read_jsonl(Path(run_dir) / "rulebase.jsonl", error=ExplainError), vessel, iteration)


def explain_decision(d: dict, ctx: RuleContext, rules_at: dict[int, dict], final: list[dict] | None = None,
                     before: dict | None = None, after: dict | None = None) -> list[str]:
    """The lines that explain one decision: ``d`` a decisions.jsonl row, ``rules_at`` the
    vessel's rule base as of the clock after it (:func:`rulebase_from_rows`; the
    vessel's ``final`` rule base stands in when the run recorded none), ``before`` and
    ``after`` its trajectory.jsonl rows at the decision's iteration and the next. The
    live view (:mod:`services.view`) prints decisions with this too."""
    iteration, vid = d["iteration"], d["vessel"]
    rules = rules_at or {int(r["cluster"]): r for r in (final or [])}
    where = ""
    if before is not None:
        p = before["position"]
        where = f" at ({p[0] / 1000:.2f} km, {p[1] / 1000:.2f} km) heading {before['heading_deg']:.0f} deg"
        if before.get("sonar_depth_m") is not None:
            where += f", sonar at {before['sonar_depth_m']:.0f} m"
        if after is not None and after.get("sonar_depth_m") not in (None, before.get("sonar_depth_m")):
            where += f" (to {after['sonar_depth_m']:.0f} m)"
    out = [f"iteration {iteration}, vessel {vid}{where}: {d.get('n_sensed', '?')} stimuli sensed, "
           f"{d.get('n_reacting', '?')} reacting, attention width {d.get('attention', '?')}"
           + (" water columns" if ctx.by_column else "")]
    ids = d.get("rules", [])
    strengths = d.get("strengths", [])
    stimuli = d.get("stimuli") or []
    out.append(f" winning stimuli, best first ({len(d['winners'])}):")
    for k, cell in enumerate(d["winners"]):
        s = stimuli[k] if k < len(stimuli) else None
        desc = f"cell {cell}"
        if s is not None:
            x, y, z = s["pos"]
            desc = (f"cell {cell} at ({x / 1000:.1f} km, {y / 1000:.1f} km, {abs(z):.0f} m): P_ND {s['prob']:.3f}"
                    + (f" (sensed as {s['prob_sensed']:.3f} of the most probable"
                       + (", claimed: another vessel is nearer" if s.get("claimed") else "") + ")"
                       if "prob_sensed" in s and abs(s["prob_sensed"] - s["prob"]) > 5e-7 else "") + ", "
                    f"distance {s['dist'] / 1000:.2f} km, dTHETA {s['dtheta']:.0f} deg, SE {s['se']:+.1f} dB"
                    + (f", {s['edge'] / 1000:.1f} km from the edge" if "edge" in s else "")
                    + (", false target" if s.get("rxss") else ""))
        fired = [(ids[j], strengths[k][j]) for j in range(len(ids)) if k < len(strengths) and strengths[k][j] > 0]
        fired.sort(key=lambda t: -t[1])
        firing = ", ".join(f"#{cid} {m:.3g}" for cid, m in fired) or "none"
        out.append(f"  {k + 1:2d}. {desc}; indicator {d['indicator'][k]:.3f}; rules firing: {firing}")
    out.append(" rules behind the decision (firing strength over the winners):")
    any_rule = False
    for j, cid in enumerate(ids):
        col = [strengths[k][j] for k in range(len(strengths))]
        if not col or max(col) <= 0:
            continue
        any_rule = True
        r = rules.get(int(cid))
        text = linguistic(r["rule"], ctx) if r else "(rule text not recorded)"
        origin = ORIGINS.get(r["origin"], r["origin"]) if r else "?"
        n_fired = sum(1 for m in col if m > 0)
        out.append(f"  #{cid} ({origin}{'; merges ' + str(r['merge_count']) if r else ''}): fired for {n_fired} of "
                   f"{len(col)} winners, max {max(col):.3g}, mean {sum(col) / len(col):.3g}")
        out.append(f"       {text}")
    if not any_rule:
        out.append("  none fired: the move came from the long-term goals or the previous velocity")
    lt = d.get("lt") or []
    if lt:
        goals = []
        for cid, m in lt:
            r = rules_at.get(int(cid))
            goals.append(f"#{cid} m={m:.3f}" + (f" ({linguistic(r['rule'], ctx)})" if r else ""))
        out.append(f" long-term goals attracting ({len(lt)}):")
        out.extend(f"  {g}" for g in goals)
    if after is not None:
        iv = after.get("requested")
        out.append(f" move: intended {_fmt_v(d, after)}, requested {_v2(iv)}, after the filter {_v2(after['velocity'])}"
                   f" (correction {after['correction_m']:.0f} m)" if after.get("correction_m") is not None else
                   f" move: after the filter {_v2(after['velocity'])}")
    return out


def explain_iteration(run_dir, iteration: int, vessel: str | None = None) -> str:
    """The winning stimuli of one decision and the firing strength of each rule behind it."""
    run = Path(run_dir)
    summary, scenario = _load(run)
    ctx = RuleContext(scenario)
    vessels = summary["vessels"]
    if vessel is not None and vessel not in vessels:
        raise ExplainError(f"no vessel {vessel!r} in this run; vessels: {', '.join(vessels)}")
    rows = [r for r in read_jsonl(run / "decisions.jsonl", error=ExplainError) if r["iteration"] == iteration
            and (vessel is None or r["vessel"] == vessel)]
    if not rows:
        if not (run / "decisions.jsonl").exists() or summary.get("planner", "org") != "org":
            raise ExplainError(f"{run}: planner {summary.get('planner')!r} records no decisions to explain")
        raise ExplainError(f"{run}: no decision recorded at iteration {iteration} "
                           f"(decisions run from 0 to {summary['iterations'] - 1})")
    traj = {(r["vessel"], r["iteration"]): r for r in read_jsonl(run / "trajectory.jsonl", error=ExplainError)}
    final = json.loads((run / "rulebase.json").read_text()) if (run / "rulebase.json").exists() else {}
    rb_rows = read_jsonl(run / "rulebase.jsonl", error=ExplainError)
    out = []
    for d in rows:
        vid = d["vessel"]
        out.extend(explain_decision(d, ctx, rulebase_from_rows(rb_rows, vid, iteration + 1), final.get(vid, []),
                                    traj.get((vid, iteration)), traj.get((vid, iteration + 1))))
        out.append("")
    return "\n".join(out).rstrip()


def _v2(v) -> str:
    return "-" if v is None else f"({v[0]:+.0f} m, {v[1]:+.0f} m)"


def _fmt_v(d, after) -> str:
    return _v2(after.get("intended"))
