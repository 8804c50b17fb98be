"""Speculation and experimentation (section VII.C-D; SPEC section 9; Speculation.m).

Every SpeculationInterval iterations the ORG snapshots the environment and runs itself
unchanged and K alternates for N steps each on the snapshot, predicting sensory input
with the ``world`` library. An alternate differs by one experiment:

- ``param``: a random value of an active internal parameter (NUM_OBJECTS), kept only if
  REACT does not know it: Speculation.m presents the value to the core as an internal
  condition and discards it when a rule reacts (``mv > 0``), and the rule that reacts is
  the one learned when that value last won (below). Here "reacts" means a membership
  indicator of at least the row's expansion threshold, the same test as for rules, so
  only a value that already won (or one next to it) is discarded;
- ``rule``: a new random rule for external stimuli, two random condition properties of
  a virtual target with random values in range and a random DIST' effect in [-1, 1],
  kept only if REACT does not already know it (its best membership to the rules is
  below the expansion threshold, i.e. LEARN would make it a cluster of its own);
- ``depth``: another of the SE table's sonar depths (SNR_DEPTH, the state object's
  other internal parameter, which the seed's NextState clamps and snaps to a tabulated
  depth), never the vessel's and never one REACT knows; adopted, the ORG asks for it in
  its moves and learns the internal rule condition = the depth, effect PROB' = SMALL_NEG,
  as for a parameter. Which depth clears most depends on where in depth the P_ND is
  left, and that changes during a run (docs/notes-search.md section 29).

Score = the total P_ND reduction over the N steps on the map the vessel senses, new
cells included. An alternate is adopted only when it beats the unchanged ORG by a real
margin, ``score > base (1 + margin) + margin_abs`` (docs/notes-search.md: below a few
percent the difference is noise of the horizon, and adopting on it made the ORG drift;
below three cells' worth of P_ND it is noise of a vessel in searched water, section 26);
then the ORG takes its knowledge and parameters (never its position: speculation does
not move the real vessel) and, for a parameter or depth experiment, LEARNs the internal
rule condition = the value, effect PROB' = SMALL_NEG.

The horizon N defaults to the steps it takes to sail one sensor range,
max(ceil(cell / step), ceil(T_physical / step)): the seed's ceil(cell / step) (3 steps at
fig15) ends before the cells an alternate steers toward come within its sonar, so
alternates scored alike (docs/notes-search.md).

:func:`run_alternate` is a plain function of (ORG state, world snapshot, experiment,
steps) so that it can run in a worker process.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from org_agent.properties import EXTERNAL, INTERNAL, REACTIVE, SETS, P, PropertySpace
from world.seeding import SPECULATION, rng_for
from org_agent.sensing import STIMULUS_PROPS
from org_agent.symbols import MemoryObject, PropertyObject

__all__ = ["Experiment", "SpecJob", "SpecResult", "make_experiments", "param_known", "run_alternate", "speculate",
           "in_process_runner"]


@dataclass
class Experiment:
    kind: str  # "none" | "param" | "rule" | "modify" | "depth"
    value: float | None = None  # NUM_OBJECTS for "param", the sonar depth (m) for "depth"
    rule: dict | None = None  # MemoryObject state for "rule"

    def to_dict(self) -> dict:
        return {"kind": self.kind, "value": self.value, "rule": self.rule}

    @classmethod
    def from_dict(cls, d: dict) -> "Experiment":
        return cls(d["kind"], d.get("value"), d.get("rule"))


@dataclass
class SpecJob:
    org_state: dict
    snapshot: object  # world.WorldSnapshot
    experiment: Experiment
    steps: int
    vessel_id: str
    sharing: str


@dataclass
class SpecResult:
    score: float
    knowledge: dict
    experiment: Experiment
    wall_s: float = 0.0
    path: list = field(default_factory=list)
    #: CPU seconds of the alternate (in a worker: the worker process's whole life)
    cpu_s: float = 0.0


def _random_rule(space: PropertySpace, rng: np.random.Generator) -> MemoryObject:
    props = rng.choice(len(STIMULUS_PROPS), size=2, replace=False)
    cond = PropertyObject(EXTERNAL | REACTIVE)
    for k in sorted(int(i) for i in props):
        p = STIMULUS_PROPS[k]
        c = space.cols(p)
        cond.set(p, space.lo[c] + rng.random(c.stop - c.start) * (space.hi[c] - space.lo[c]))
    eff = PropertyObject(EXTERNAL | REACTIVE).set(P.DDIST, float(rng.uniform(-1.0, 1.0)))
    return MemoryObject(cond, eff, origin="speculation")


PARAM_TYPE = INTERNAL | REACTIVE


def _known(org, prop: P, value: float) -> bool:
    """Whether REACT knows the internal parameter ``prop`` = ``value`` (Speculation.m's
    "tried before": a membership indicator of at least the row's expansion threshold)."""
    cond = PropertyObject(PARAM_TYPE).set(prop, float(value))
    ind = org.core.react(cond.as_batch()).indicator
    return bool(ind.size) and float(ind[0]) >= org.core.rows["rt"].t_e


def param_known(org, value: float) -> bool:
    """Whether REACT knows NUM_OBJECTS = ``value``."""
    return _known(org, P.NUM_OBJECTS, value)


def depth_known(org, depth: float) -> bool:
    """Whether REACT knows SNR_DEPTH = ``depth`` (a sonar depth that won before)."""
    return _known(org, P.SNR_DEPTH, depth)


def make_experiments(org, iteration: int, tries: int = 8, depth_now: float | None = None) -> list[Experiment]:
    """The experiments of this speculation, drawn from the (seed, vessel, iteration) stream.
    ``depth_now``: the vessel's sonar depth, which a depth experiment does not draw."""
    from org_agent.memory import _mo_to_state

    spec = org.scenario.speculation
    rng = rng_for(org.seed, org.vessel_index, iteration, SPECULATION)
    kinds = [k for k, on in (("param", spec.param_experiments), ("rule", spec.new_rules),
                             ("modify", spec.modify_rules), ("depth", spec.depth_experiments)) if on]
    out: list[Experiment] = []
    if not kinds:
        return out
    lo = int(org.space.lo[org.space.cols(P.NUM_OBJECTS)][0])
    hi = int(org.space.hi[org.space.cols(P.NUM_OBJECTS)][0])
    # with fewer alternates than kinds, the kinds take turns from one speculation to the next
    turn = iteration // spec.interval if spec.alternates < len(kinds) else 0
    for a in range(spec.alternates):
        kind = kinds[(a + turn) % len(kinds)]
        if kind == "modify":
            exp = _modified_rule(org, rng, tries)
            if exp is not None:
                out.append(exp)
        elif kind == "depth":
            now = org.sonar_depth if org.sonar_depth is not None else depth_now
            depths = [float(d) for d in org.scenario.sonar.sonar_depths_m if now is None or float(d) != float(now)]
            for _ in range(tries if depths else 0):
                d = depths[int(rng.integers(len(depths)))]
                if not depth_known(org, d):
                    out.append(Experiment("depth", d))
                    break
        elif kind == "param":
            for _ in range(tries):
                v = int(rng.integers(lo, hi + 1))
                if v != org.num_objects and not param_known(org, v):
                    out.append(Experiment("param", float(v)))
                    break
        else:
            rt = org.core.rows["rt"]
            for _ in range(tries):
                mo = _random_rule(org.space, rng)
                known = org.core.react(mo.condition.as_batch()).indicator
                if known.size == 0 or known[0] < rt.t_e:
                    out.append(Experiment("rule", rule=_mo_to_state(mo)))
                    break
    return out


def _modified_rule(org, rng: np.random.Generator, tries: int) -> Experiment | None:
    """"Slightly modifying existing knowledge" (section VII.D): one condition value of a
    rule for external stimuli moved by up to a quarter of its property's range; kept only
    if the change is one REACT tells apart (its membership to the rule it came from is
    below the row's expansion threshold)."""
    from org_agent.memory import _mo_to_state

    row = org.core.rows["rt"]
    slots = [j for j, mo in enumerate(row.items)
             if mo.condition.type == EXTERNAL | REACTIVE and mo.effect is not None and mo.condition.props()]
    if not slots:
        return None
    space = org.space
    for _ in range(tries):
        j = slots[int(rng.integers(len(slots)))]
        mo = row.items[j]
        props = mo.condition.props()
        p = props[int(rng.integers(len(props)))]
        c = space.cols(p)
        lo, hi = space.lo[c], space.hi[c]
        new = mo.condition.copy()
        vals = new.values[c] + (rng.random(c.stop - c.start) - 0.5) * 0.5 * (hi - lo)
        new.values[c] = np.clip(vals, lo, hi)
        m = org.core.memberships(new.as_batch(), row, effect_only=False)[0][0, j]
        if m < row.t_e:
            changed = MemoryObject(new, mo.effect.copy(), mo.merge_count, mo.last_iter, mo.origin, mo.protected,
                                   (mo.label + " (modified by speculation)").strip(), mo.cell)
            return Experiment("modify", float(row.ids[j]), _mo_to_state(changed))
    return None


def run_alternate(job: SpecJob, scenario, table, own: bool = False) -> SpecResult:
    """Run one ORG (unchanged or with an experiment) for N steps on the snapshot.
    ``own``: the snapshot's arrays are this alternate's alone (a worker's decoded job or
    its copy-on-write map of the shared one): the world writes into them instead of into
    a copy. Without it the snapshot is left as it was, for the next alternate."""
    from org_agent.factory import org_from_state
    from org_agent.memory import _mo_from_state
    from world.world import World

    t0, c0 = time.perf_counter(), time.process_time()
    # the snapshot sets its state; the score reads the map alone, so no measures
    world = World(scenario, table, sharing=job.sharing, reset=False, measures=False)
    world.restore(job.snapshot, copy=not own)
    world.active = [job.vessel_id]
    org = org_from_state(scenario, world, job.org_state)
    exp = job.experiment
    if exp.kind == "param":
        org.num_objects = int(exp.value)
    elif exp.kind == "depth":
        org.sonar_depth = float(exp.value)
    elif exp.kind == "rule":
        # the experiment is held for the whole alternate: unprotected, LEARN's
        # replacement of the least relevant cluster took a fresh rule out of a full row
        # within a few of the alternate's constraint LEARNs, so the score was not the
        # experiment's (docs/notes-search.md section 28; speculate() releases it)
        mo = _mo_from_state(exp.rule)
        mo.protected = True
        org.core.learn(mo, world.iteration)
    elif exp.kind == "modify":
        row = org.core.rows["rt"]
        if int(exp.value) in row.ids:
            row.items[row.ids.index(int(exp.value))] = _mo_from_state(exp.rule)
            row.changed()
    p0 = world.view(job.vessel_id).copy()
    path = []
    for _ in range(job.steps):
        d = org.decide(world.sense(job.vessel_id))
        st = world.step({job.vessel_id: d.move})[job.vessel_id]
        org.observe(st)
        path.append(st.position[:2])
    score = float((p0 - world.view(job.vessel_id)).sum())
    return SpecResult(score, org.knowledge(), exp, time.perf_counter() - t0, path, time.process_time() - c0)


Runner = Callable[[list[SpecJob]], list[SpecResult]]


def in_process_runner(scenario, table) -> Runner:
    """A runner that plays every alternate in this process, one after the other."""
    def run(jobs: list[SpecJob]) -> list[SpecResult]:
        return [run_alternate(j, scenario, table) for j in jobs]

    return run


def speculate(org, snapshot, sharing: str, runner: Runner) -> dict:
    """One speculation: the unchanged ORG and its alternates on ``snapshot``; the ORG
    adopts the best alternate's knowledge if it beats the unchanged one. Returns a log
    entry."""
    iteration = snapshot.iteration
    own = snapshot.vessels.get(org.vessel_id)
    exps = make_experiments(org, iteration, depth_now=None if own is None else own.sonar_depth_m)
    entry = {"iteration": iteration, "vessel": org.vessel_id, "experiments": [e.to_dict() for e in exps],
             "scores": [], "adopted": None}
    if not exps:
        entry["skipped"] = "no new experiment"
        return entry
    state = org.to_state()
    steps = org.scenario.speculation_steps
    jobs = [SpecJob(state, snapshot, e, steps, org.vessel_id, sharing) for e in [Experiment("none")] + exps]
    results = runner(jobs)
    org.speculations += 1
    scores = [r.score for r in results]
    entry["scores"] = scores
    entry["alternates_cpu_s"] = [round(r.cpu_s, 6) for r in results]
    best = int(np.argmax(scores[1:])) + 1
    sp = org.scenario.speculation
    need = scores[0] * (1.0 + sp.margin) + sp.margin_abs
    entry["needed"] = need
    if scores[best] > need:
        win = results[best]
        before = {name: list(row.ids) for name, row in org.core.rows.items()}
        org.adopt(win.knowledge)
        for name, row in org.core.rows.items():
            for slot, cid in enumerate(row.ids):
                if slot >= len(before[name]) or before[name][slot] != cid:
                    org.core.history.append({"iteration": iteration, "row": name, "slot": slot, "cluster": cid,
                                             "event": "adopted", "origin": row.items[slot].origin, "m": 0.0,
                                             "t_e": round(row.t_e, 6)})
        org.alternates_adopted += 1
        entry["adopted"] = best
        # held for the alternate only: adopted, the rule is learned knowledge like any
        # other, which LEARN's replacement may take out of a full row. Held for good,
        # the runs lost 2.6 % over 51 cases (docs/notes-search.md section 28)
        for mo in org.core.rows["rt"].items:
            if mo.origin == "speculation" and mo.protected:
                mo.protected = False
        if win.experiment.kind in ("param", "depth"):
            # the value that won, as an internal rule REACT then knows (Speculation.m)
            if win.experiment.kind == "param":
                org.num_objects = int(win.experiment.value)
                prop = P.NUM_OBJECTS
            else:
                org.sonar_depth = float(win.experiment.value)
                prop = P.SNR_DEPTH
            cond = PropertyObject(PARAM_TYPE).set(prop, win.experiment.value)
            eff = PropertyObject(PARAM_TYPE).set(P.DPROB, SETS["small_neg"])
            org.core.learn(MemoryObject(cond, eff, origin="speculation"), iteration)
    return entry
