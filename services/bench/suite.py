"""``orgsearch bench --suite [FILE]``: every planner on a declared list of cases, in
parallel, with the figures search planners compare (issue 9).

The suite file (TOML; the default one is ``services/bench/suite.toml``, whose comments
describe the format) declares the run seeds, the planners (the ORG, the baselines and
variants: a planner with scenario overrides or planner parameters), the POS marks and
the cases (scenario, vessels, seeds, sharing, overrides).

Jobs. One job per (case, planner, run seed), plus one per case for the bound
(:func:`world.sweep.bound_t90` from the sweep width). The baselines (lawnmower, HEDAC,
greedy) draw no random numbers and the world draws none either, so the run seed cannot
change their run: they run once per case and that run stands for every seed
(``runs`` says how many ran; tests/test_suite.py checks the premise). Jobs run in a
``ProcessPoolExecutor`` (``--jobs``, default the number of cores), longest first, with a
progress bar. Run folders are written to a temporary directory and dropped, unless
``--keep-runs`` (then OUT/runs/<case>/<planner>-s<seed>).

Figures. A run's t90 is the first iteration with mean P_ND <= 0.1 of the initial. A run
that never gets there is *censored*: it counts as its iteration count + 1 (a lower bound
on its real t90, so a ratio with a censored numerator is optimistic for that planner,
with a censored denominator pessimistic), and is flagged in ``t90_censored`` (how many
seeds) and shown as ``>N`` in the table; it is never dropped. Per case: the median over
seeds of t90, of POS at the marks and of the mean time to detection
(:mod:`world.measures`); the ratios of median t90 (``org/lawnmower``, ``org/hedac``,
``org/greedy``, ``org/bound``, ``org/org-nospec``, ``org/org-nolearn``,
``hedac/lawnmower``, ...) where both sides ran. Over the suite: the geometric mean of
each ratio over the cases that have it (``geomean``; a case with ``in_geomean = false``
is reported but left out), with the count of cases and of cases whose ratio involves a
censored median. ``comparisons`` are ratios across cases
(e.g. the harbour fleet with ``map`` against ``none``).

By sonar (``geomean_by_sonar``): the same geometric means over two groups of cases, by
how much of its reach one pass clears, ``swath_share`` = W / (2 T_physical) with the
bound's sweep width W. At 1 every ping in reach detects well (a cookie cutter): one pass
clears its swath, and passes W apart are close to the best plan. Below it, Pd falls off
inside the reach and water searched once is worth coming back to. The line is
``FULL_SWATH`` (0.98): the scenarios here give 0.997 at T_physical 3 km, 0.95 at 5 km and
0.90 at 6 km (docs/notes-search.md section 34).

Outputs in OUT (default ``bench-suite``): ``suite.json`` (printed by ``--json``),
``suite.txt`` (the tables as printed), ``suite.png`` (t90 and mean time to detection of
every planner relative to the lawnmower, per case) and ``curves.json`` (mean P_ND and
POS by iteration of every run, for plots). Each run's record also holds its ``effort``,
where its vessel time went up to t90 (:mod:`services.runs.effort`: the shares sweeping,
with unswept water in reach, at the fringe, in transit, over the whole and over the last
third), and each case its ``sweeping_share``, the median shares sweeping per planner.

Moved starts (``starts = N`` in the file or a case, or ``--starts N``, 1-5). One run of a
case is a single sample of a chaotic system: moving a start by a metre can move t90 by
tens of per cent (docs/notes-search.md section 18). With N > 1 every (planner, seed) also
runs with every vessel's start moved by 1 m east, north, west, then south (the first N of
the unmoved start and those four, :data:`START_OFFSETS_M`), and the medians are over seeds
x starts. ``paired`` then compares each planner with the ORG run by run (same case, seed
and start): the geometric mean of the t90 ratios and the standard error of their mean
log, so a difference between variants can be told from the spread.
"""

from __future__ import annotations

import json
import math
import os
import statistics
import sys
import tempfile
import time
import tomllib
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path

__all__ = ["Suite", "Case", "Variant", "SuiteError", "load_suite", "default_suite_path", "case_scenario",
           "run_suite", "summarise", "geomean", "format_tables", "suite_cli", "RATIOS"]

#: the ratios of median t90 reported per case, numerator / denominator
RATIOS = ("org/lawnmower", "org/hedac", "org/greedy", "org/bound", "org/org-nospec", "org/org-nolearn",
          "org/org-nodepth", "org/lawnmower-widest", "org/hedac-widest", "hedac/lawnmower", "lawnmower/bound",
          "lawnmower-widest/bound")
BASELINES = ("lawnmower", "hedac", "greedy")
#: a case whose swath_share (W / 2 T_physical) is at least this is of the "full swath"
#: group of ``geomean_by_sonar`` (module docstring)
FULL_SWATH = 0.98
SONAR_GROUPS = ("full swath", "partial swath")
#: the moved starts, in order: unmoved, then 1 m east, north, west, south (metres)
START_OFFSETS_M = ((0.0, 0.0), (1.0, 0.0), (0.0, 1.0), (-1.0, 0.0), (0.0, -1.0))


class SuiteError(ValueError):
    """A suite file that cannot be used; the message names the file and the entry."""


@dataclass
class Variant:
    name: str
    planner: str  # "org" or a baseline name
    overrides: dict = field(default_factory=dict)  # scenario fields by dotted path
    params: dict = field(default_factory=dict)  # baseline constructor arguments

    @property
    def uses_seed(self) -> bool:
        """Only the ORG draws random numbers (speculation); a baseline's run is the same
        for every run seed."""
        return self.planner == "org"

    def to_dict(self) -> dict:
        return {"name": self.name, "planner": self.planner, "overrides": self.overrides, "params": self.params}


@dataclass
class Case:
    name: str
    scenario: str | None = None
    random_seed: int | None = None
    agents: int | None = None
    seeds: list = field(default_factory=list)
    sharing: str = "map"
    planners: list = field(default_factory=list)
    overrides: dict = field(default_factory=dict)
    in_geomean: bool = True
    base_dir: str = "."
    #: scenario fields (dotted) that take the shipped defaults whatever the scenario file
    #: says, before ``overrides`` (the suite's ``org_defaults``)
    defaults: list = field(default_factory=list)
    #: runs per (planner, seed): the unmoved start and then starts moved 1 m (START_OFFSETS_M)
    starts: int = 1

    def to_dict(self) -> dict:
        return {k: getattr(self, k) for k in ("name", "scenario", "random_seed", "agents", "seeds", "sharing",
                                              "planners", "overrides", "in_geomean", "base_dir", "defaults",
                                              "starts")}


@dataclass
class Suite:
    path: str
    description: str
    cases: list
    variants: dict  # name -> Variant, in the suite's planner order
    marks: list
    comparisons: list = field(default_factory=list)
    #: the suite's top-level run seeds, ``org_defaults`` and ``starts``: what a case that
    #: does not say otherwise takes (cases built later, e.g. :func:`random_cases`, too)
    seeds: list = field(default_factory=lambda: [0])
    org_defaults: list = field(default_factory=list)
    starts: int = 1

    def planners_of(self, case: Case) -> list:
        return [p for p in self.variants if not case.planners or p in case.planners]


def default_suite_path() -> Path:
    return Path(str(resources.files("services.bench").joinpath("suite.toml")))


def _flatten(d: dict, prefix: str = "") -> dict:
    out = {}
    for k, v in d.items():
        key = f"{prefix}.{k}" if prefix else str(k)
        if isinstance(v, dict):
            out.update(_flatten(v, key))
        else:
            out[key] = v
    return out


def load_suite(path=None) -> Suite:
    """Read a suite file (default: the shipped one) and check every entry."""
    from world.world import SHARING_MODES

    path = Path(path) if path is not None else default_suite_path()
    where = str(path)
    try:
        data = tomllib.loads(path.read_text())
    except FileNotFoundError:
        raise SuiteError(f"{where}: no such suite file") from None
    except (OSError, UnicodeDecodeError) as e:
        raise SuiteError(f"{where}: cannot read: {e}") from None
    except tomllib.TOMLDecodeError as e:
        raise SuiteError(f"{where}: not valid TOML: {e}") from None
    known = {"description", "seeds", "planners", "marks", "variants", "cases", "comparisons", "org_defaults",
             "starts"}
    extra = set(data) - known
    if extra:
        raise SuiteError(f"{where}: unknown top-level key(s) {sorted(extra)}; known: {sorted(known)}")
    seeds = data.get("seeds", [0])
    if not isinstance(seeds, list) or not seeds or not all(isinstance(s, int) and s >= 0 for s in seeds):
        raise SuiteError(f"{where}: seeds must be a non-empty list of non-negative integers, got {seeds!r}")
    raw_variants = data.get("variants", {})
    variants = {}
    for name in data.get("planners", ["org", *BASELINES]):
        if name in raw_variants:
            v = raw_variants[name]
            bad = set(v) - {"planner", "overrides", "params"}
            if bad or "planner" not in v:
                raise SuiteError(f"{where}: variants.{name} needs `planner` and may have `overrides`, `params`"
                                 f"{f'; unknown {sorted(bad)}' if bad else ''}")
            variants[name] = Variant(name, v["planner"], _flatten(v.get("overrides", {})), dict(v.get("params", {})))
        else:
            variants[name] = Variant(name, name)
        if variants[name].planner not in ("org", *BASELINES):
            raise SuiteError(f"{where}: planner {name!r} is not org, a baseline ({', '.join(BASELINES)}) "
                             "or a variant declared under [variants]")
        if variants[name].params and variants[name].planner == "org":
            raise SuiteError(f"{where}: variants.{name}: the ORG takes scenario `overrides`, not `params`")
    defaults = data.get("org_defaults", [])
    if not isinstance(defaults, list) or not all(isinstance(k, str) for k in defaults):
        raise SuiteError(f"{where}: org_defaults must be a list of dotted scenario fields, got {defaults!r}")
    starts = _check_starts(data.get("starts", 1), where)
    marks = data.get("marks", [25, 50, 100])
    if not all(isinstance(m, int) and m >= 0 for m in marks):
        raise SuiteError(f"{where}: marks must be iteration numbers, got {marks!r}")
    cases, names = [], set()
    for i, c in enumerate(data.get("cases", [])):
        here = f"{where}: cases[{i}]" + (f" ({c['name']})" if "name" in c else "")
        bad = set(c) - {"name", "scenario", "random_seed", "agents", "seeds", "sharing", "planners", "overrides",
                        "in_geomean", "starts"}
        if bad:
            raise SuiteError(f"{here}: unknown key(s) {sorted(bad)}")
        if "name" not in c:
            raise SuiteError(f"{here}: a case needs a name")
        if c["name"] in names:
            raise SuiteError(f"{here}: the name {c['name']!r} is used twice")
        names.add(c["name"])
        if ("scenario" in c) == ("random_seed" in c):
            raise SuiteError(f"{here}: give either `scenario` or `random_seed`")
        if c.get("sharing", "map") not in SHARING_MODES:
            raise SuiteError(f"{here}: sharing must be one of {SHARING_MODES}")
        unknown = [p for p in c.get("planners", []) if p not in variants]
        if unknown:
            raise SuiteError(f"{here}: planners {unknown} are not among the suite's {list(variants)}")
        case = Case(c["name"], c.get("scenario"), c.get("random_seed"), c.get("agents"),
                    list(c.get("seeds", seeds)), c.get("sharing", "map"), list(c.get("planners", [])),
                    _flatten(c.get("overrides", {})), bool(c.get("in_geomean", True)), str(path.parent),
                    list(defaults), _check_starts(c.get("starts", starts), here))
        try:
            case_scenario(case)
        except Exception as e:  # noqa: BLE001 - report any reason with the case's name
            raise SuiteError(f"{here}: {e}") from None
        cases.append(case)
    if not cases:
        raise SuiteError(f"{where}: no [[cases]]")
    comparisons = []
    for j, cmp in enumerate(data.get("comparisons", [])):
        for side in ("numerator", "denominator"):
            cn, _, pn = str(cmp.get(side, "")).partition(":")
            if cn not in names or pn not in variants:
                raise SuiteError(f"{where}: comparisons[{j}].{side} must be CASE:PLANNER of this suite, "
                                 f"got {cmp.get(side)!r}")
        comparisons.append({"name": cmp.get("name", f"{cmp['numerator']} / {cmp['denominator']}"),
                            "numerator": cmp["numerator"], "denominator": cmp["denominator"]})
    return Suite(where, data.get("description", ""), cases, variants, list(marks), comparisons, list(seeds),
                 list(defaults), starts)


#: the sonar reaches (T_physical, m) world.scenario_random draws from
RANDOM_REACHES_M = (3000.0, 5000.0, 6000.0)
#: how far :func:`random_cases` looks for scenarios with a given reach before giving up
RANDOM_SCAN = 100_000


def parse_random(spec: str) -> tuple[int, int]:
    """``FROM:N`` (``--random``) as (first seed, number of scenarios)."""
    first, _, n = str(spec).partition(":")
    try:
        first_i, n_i = int(first), int(n)  # no ":" leaves n empty, which is no number
    except ValueError:
        first_i = n_i = -1
    if first_i < 0 or n_i < 1:
        raise SuiteError(f"--random {spec!r}: give FROM:N, the first random-scenario seed (>= 0) and how many "
                         "scenarios (>= 1), e.g. 175:32")
    return first_i, n_i


def parse_agents(spec: str) -> set[int]:
    """``K,K,...`` (``--random-agents``) as a set of fleet sizes."""
    try:
        ks = {int(x) for x in str(spec).split(",") if x.strip()}
    except ValueError:
        ks = set()
    if not ks or min(ks) < 1:
        raise SuiteError(f"--random-agents {spec!r}: give fleet sizes >= 1, comma-separated, e.g. 1 or 2,3,4")
    return ks


def random_cases(suite: Suite, first: int, n: int, reach_m: float | None = None,
                 agents: set[int] | None = None) -> list:
    """The suite's cases replaced by ``n`` random hot-spot scenarios
    (:func:`world.scenario_random.random_scenario`): the seeds from ``first`` on, or with
    ``reach_m`` the first ``n`` of them whose T_physical is ``reach_m``, with ``agents``
    the first whose fleet size is one of those. Each takes the suite's run seeds,
    ``org_defaults``, ``starts`` and every planner: scenarios no choice has seen, for
    judging a change beside the declared sets."""
    from world.scenario_random import random_scenario

    if reach_m is not None and float(reach_m) not in RANDOM_REACHES_M:
        raise SuiteError(f"--random-reach {reach_m:g}: random scenarios have T_physical "
                         f"{', '.join(f'{r:g}' for r in RANDOM_REACHES_M)} m")
    picked = " and ".join(x for x in (f"T_physical {reach_m:g} m" if reach_m is not None else "",
                                      f"fleet sizes {sorted(agents)}" if agents else "") if x)
    seeds, s = [], int(first)
    while len(seeds) < n:
        if picked and s - first >= RANDOM_SCAN:
            raise SuiteError(f"--random {first}:{n}: only {len(seeds)} of {n} scenarios with {picked} "
                             f"among seeds {first}-{s - 1}")
        sc = random_scenario(s) if picked else None
        if sc is None or ((reach_m is None or sc.sensing.t_physical_m == float(reach_m))
                          and (not agents or len(sc.vessels) in agents)):
            seeds.append(s)
        s += 1
    return [Case(f"random-{s}", random_seed=s, seeds=list(suite.seeds), base_dir=str(Path(suite.path).parent),
                 defaults=list(suite.org_defaults), starts=suite.starts) for s in seeds]


def _check_starts(n, where: str) -> int:
    if isinstance(n, bool) or not isinstance(n, int) or not 1 <= n <= len(START_OFFSETS_M):
        raise SuiteError(f"{where}: starts must be an integer from 1 to {len(START_OFFSETS_M)} (the unmoved start "
                         f"and up to four moved by 1 m), got {n!r}")
    return n


def moved_starts(sc, k: int):
    """``sc`` with every vessel's start moved by START_OFFSETS_M[k] (kept inside the area);
    headings and the other fields as they were. ``k`` 0 is ``sc`` itself."""
    from world.world import default_starts

    if k == 0:
        return sc
    dx, dy = START_OFFSETS_M[k]
    sx, sy, _ = sc.grid.size_m
    out = sc.model_copy(deep=True)
    for v, ((x, y, z), heading) in zip(out.vessels, default_starts(sc)):
        v.start_m = (min(max(x + dx, 0.0), sx), min(max(y + dy, 0.0), sy), z)
        v.heading_deg = heading
    return type(sc).model_validate(out.model_dump(mode="json"))


def _apply_overrides(sc, overrides: dict):
    from schemas.scenario import Scenario

    if not overrides:
        return sc
    data = sc.model_dump(mode="json")
    for key, value in overrides.items():
        node = data
        parts = key.split(".")
        for p in parts[:-1]:
            if not isinstance(node.get(p), dict):
                raise ValueError(f"override {key!r}: {p!r} is not a section of the scenario")
            node = node[p]
        if parts[-1] not in node:
            raise ValueError(f"override {key!r}: no field {parts[-1]!r} there")
        node[parts[-1]] = value
    return Scenario.model_validate(data)


def _apply_defaults(sc, keys: list):
    """``sc`` with the fields ``keys`` (dotted paths, e.g. ``org.instincts``) set to the
    shipped defaults of their models."""
    if not keys:
        return sc
    sc = sc.model_copy(deep=True)
    for key in keys:
        *path, name = key.split(".")
        node = sc
        for p in path:
            node = getattr(node, p, None)
            if node is None or not hasattr(type(node), "model_fields"):
                raise ValueError(f"org_defaults {key!r}: {p!r} is not a section of the scenario")
        fields = type(node).model_fields  # the scenario or a section checked above
        if not path or name not in fields:
            raise ValueError(f"org_defaults {key!r}: no field {name!r} there")
        setattr(node, name, fields[name].get_default(call_default_factory=True))
    return type(sc).model_validate(sc.model_dump(mode="json"))


def case_scenario(case: Case, variant: Variant | None = None):
    """The scenario a case runs (with the variant's overrides on top)."""
    from world.fleet import with_vessels
    from world.scenario_random import random_scenario
    from world.scenarios import list_scenarios, load_scenario

    if case.random_seed is not None:
        sc = random_scenario(int(case.random_seed))
    else:
        name = case.scenario
        if name not in list_scenarios() and not Path(name).is_absolute():
            local = Path(case.base_dir) / name
            name = str(local) if local.exists() else name
        sc = load_scenario(name)
    if case.agents:
        sc = with_vessels(sc, int(case.agents))
    sc = _apply_defaults(sc, case.defaults)
    sc = _apply_overrides(sc, case.overrides)
    if variant is not None:
        sc = _apply_overrides(sc, variant.overrides)
    return sc


# -- jobs -------------------------------------------------------------------------------

def _at(series, i):
    return series[i] if 0 <= i < len(series) else series[-1]


def _effort(run_dir: Path) -> dict | None:
    """Where the run's vessel time went up to t90 (:mod:`services.runs.effort`): the
    classes' shares over the whole of it and over its last third; None for a run folder
    without every iteration's map."""
    from services.runs.effort import run_effort

    e = run_effort(run_dir)
    if e is None:
        return None
    return {"until": e["until"], "share": e["share"], "last_third": e["share_by_third"][-1],
            "swept_per_vessel_iteration": e["swept_per_vessel_iteration"]}


def _run_job(job: dict) -> dict:
    """One (case, planner, seed) run, or the bound of a case; in a worker process."""
    t0 = time.perf_counter()
    case = Case(**job["case"])
    if job["kind"] == "bound":
        from world.sweep import bound_t90, widest_sweep
        from world.world import World

        world = World(case_scenario(case))
        sw = widest_sweep(world)  # a vessel may change its sonar depth (speculation does)
        b = {**bound_t90(world, sw.width_m), "sonar_depth_m": sw.sonar_depth_m}
        return {**job, "bound": b, "wall_s": time.perf_counter() - t0}
    variant = Variant(**job["variant"])
    start = int(job.get("start", 0))
    sc = moved_starts(case_scenario(case, variant), start)
    seed = int(job["seed"])
    keep = job.get("keep_dir")
    with tempfile.TemporaryDirectory(prefix="orgsearch-suite-") as tmp:
        out = Path(keep) if keep else Path(tmp) / "run"
        if variant.planner == "org":
            from services.runs.local import run_local

            s = run_local(sc, out, seed=seed, sharing=case.sharing, plots=False)
        else:
            from planners import make_planner
            from services.runs.baseline import run_planned

            s = run_planned(sc, make_planner(variant.planner, **variant.params), out, seed=seed,
                            sharing=case.sharing, plots=False)
        effort = _effort(out)
    it = s["iterations"]
    rec = {"seed": seed, "start": start, "t90": s["t90"], "t80": s["t80"], "iterations": it,
           "t90_value": s["t90"] if s["t90"] is not None else it + 1, "censored": s["t90"] is None,
           "mean_time_to_detection": s["mean_time_to_detection"],
           "pos": {str(m): _at(s["pos_by_iteration"], m) for m in job["marks"]},
           "mean_p": {str(m): _at(s["mean_p_by_iteration"], m) for m in job["marks"]},
           "path_km": sum(s["path_length_m"].values()) / len(s["path_length_m"]) / 1000.0,
           "alternates_adopted": s["alternates_adopted"], "speculations": s["speculations"],
           "planner_params": s.get("planner_params"), "wall_s": s["wall_s"], "effort": effort}
    curves = {"mean_p": s["mean_p_by_iteration"], "pos": s["pos_by_iteration"]}
    return {**job, "record": rec, "curves": curves, "wall_s": time.perf_counter() - t0}


def _jobs(suite: Suite, keep_dir: Path | None) -> list[dict]:
    jobs = []
    for case in suite.cases:
        cd = case.to_dict()
        sc = case_scenario(case)
        # a rough cost, to start the longest jobs first
        cost = sc.run.iterations * len(sc.vessels) * math.sqrt(sc.grid.shape[0] * sc.grid.shape[1] * sc.grid.shape[2])
        jobs.append({"kind": "bound", "case": cd, "cost": 1.0})
        for pname in suite.planners_of(case):
            v = suite.variants[pname]
            seeds = case.seeds if v.uses_seed else case.seeds[:1]
            for seed in seeds:
                for k in range(case.starts):
                    kd = str(keep_dir / case.name / f"{pname}-s{seed}{f'-m{k}' if k else ''}") if keep_dir else None
                    jobs.append({"kind": "run", "case": cd, "variant": v.to_dict(), "planner": pname, "seed": seed,
                                 "start": k, "marks": suite.marks, "keep_dir": kd,
                                 "cost": cost * (5.0 if v.uses_seed else 1.0)})
    jobs.sort(key=lambda j: -j["cost"])
    return jobs


# -- figures ----------------------------------------------------------------------------

def geomean(values) -> float | None:
    """Geometric mean of positive numbers; None for none."""
    vals = [float(v) for v in values if v is not None]
    if not vals:
        return None
    if any(v <= 0 for v in vals):
        raise ValueError(f"geometric mean of non-positive values {vals}")
    return math.exp(sum(math.log(v) for v in vals) / len(vals))


def _median(xs):
    xs = [x for x in xs if x is not None]
    return statistics.median(xs) if xs else None


def summarise(suite: Suite, results: list[dict]) -> dict:
    """suite.json from the finished jobs."""
    by_case = {c.name: {"runs": {}, "bound": None, "errors": []} for c in suite.cases}
    for r in results:
        slot = by_case[r["case"]["name"]]
        if "error" in r:
            slot["errors"].append({"planner": r.get("planner", "bound"), "seed": r.get("seed"), "error": r["error"]})
        elif r["kind"] == "bound":
            slot["bound"] = r["bound"]
        else:
            slot["runs"].setdefault(r["planner"], []).append(r["record"])
    cases = []
    for case in suite.cases:
        slot = by_case[case.name]
        sc = case_scenario(case)
        t90, cens, pos, mttd, runs, t80, path, sweeping = {}, {}, {}, {}, {}, {}, {}, {}
        for pname in suite.planners_of(case):
            recs = sorted(slot["runs"].get(pname, []), key=_replicate)
            if not recs:
                continue
            if not suite.variants[pname].uses_seed:
                # one run (per start) stands for every seed (module docstring)
                recs = sorted((dict(r, seed=s) for s in case.seeds for r in recs), key=_replicate)
            t90[pname] = _median([r["t90_value"] for r in recs])
            cens[pname] = sum(r["censored"] for r in recs)
            t80[pname] = _median([r["t80"] for r in recs])
            pos[pname] = {m: _median([r["pos"][str(m)] for r in recs]) for m in suite.marks}
            mttd[pname] = _median([r["mean_time_to_detection"] for r in recs])
            path[pname] = _median([r["path_km"] for r in recs])
            eff = [r["effort"] for r in recs if r.get("effort")]
            if eff:
                sweeping[pname] = {"whole": _median([e["share"]["sweeping"] for e in eff]),
                                   "last_third": _median([e["last_third"]["sweeping"] for e in eff])}
            runs[pname] = recs
        bound = slot["bound"] or {}
        t_all = dict(t90)
        if bound.get("t90") is not None:
            t_all["bound"] = bound["t90"]
        ratios, censored_ratios = {}, []
        for name in RATIOS:
            a, b = name.split("/")
            if a in t_all and b in t_all and t_all[b]:
                ratios[name] = t_all[a] / t_all[b]
                # a median that is a censored value makes the ratio a bound, not a figure
                if any(p in runs and _median_is_censored(runs[p]) for p in (a, b)):
                    censored_ratios.append(name)
        w = bound.get("sweep_width_m")
        share = w / (2.0 * sc.sensing.t_physical_m) if w else None
        cases.append({
            "name": case.name, "scenario": sc.name, "random_seed": case.random_seed, "in_geomean": case.in_geomean,
            "agents": len(sc.vessels), "sharing": case.sharing, "seeds": case.seeds, "starts": case.starts,
            "iterations": sc.run.iterations, "swath_share": share,
            "sonar": None if share is None else SONAR_GROUPS[0] if share >= FULL_SWATH else SONAR_GROUPS[1],
            "t90": t90, "t90_censored": cens, "t80": t80, "ratios": ratios, "ratios_censored": censored_ratios,
            "bound": bound, "pos": pos, "mean_time_to_detection": mttd, "path_km_per_vessel": path,
            "sweeping_share": sweeping,
            "runs": {p: [{k: v for k, v in r.items() if k != "planner_params"} for r in rs] for p, rs in runs.items()},
            "planner_params": {p: rs[0].get("planner_params") for p, rs in runs.items() if rs[0].get("planner_params")},
            "errors": slot["errors"],
        })
    gm, gm_n, gm_cens = {}, {}, {}
    for name in RATIOS:
        inside = [c for c in cases if name in c["ratios"] and c["in_geomean"]]
        if inside:
            gm[name] = geomean(c["ratios"][name] for c in inside)
            gm_n[name] = len(inside)
            gm_cens[name] = sum(name in c["ratios_censored"] for c in inside)
    by_sonar = {}
    for group in SONAR_GROUPS:
        inside = [c for c in cases if c["sonar"] == group and c["in_geomean"]]
        means = {name: geomean(c["ratios"][name] for c in inside if name in c["ratios"]) for name in RATIOS
                 if any(name in c["ratios"] for c in inside)}
        if inside:
            by_sonar[group] = {"cases": len(inside), "geomean": means}
    comps = []
    t_of = {(c["name"], p): v for c in cases for p, v in c["t90"].items()}
    for cmp in suite.comparisons:
        num, den = (tuple(cmp[s].split(":", 1)) for s in ("numerator", "denominator"))
        a, b = t_of.get(num), t_of.get(den)
        comps.append({**cmp, "t90": [a, b], "ratio": (a / b) if a is not None and b else None})
    return {"suite": suite.path, "description": suite.description, "planners": list(suite.variants),
            "variants": {k: v.to_dict() for k, v in suite.variants.items()}, "marks": suite.marks,
            "cases": cases, "geomean": gm, "geomean_cases": gm_n, "geomean_censored_cases": gm_cens,
            "geomean_by_sonar": by_sonar, "comparisons": comps, "paired": paired(cases),
            "censoring": "a run that never reaches t90 counts as its iterations + 1 (flagged, never dropped)"}


def _replicate(rec: dict) -> tuple:
    """(seed, start) of a run record: which runs of two planners pair up."""
    return rec["seed"], rec.get("start", 0)


def paired(cases: list) -> dict:
    """Each planner against the ORG run by run, over the cases in the geometric means:
    {"P/org": {"runs": n, "cases": m, "geomean": exp(mean log ratio), "se_log": SE of that
    mean (None for one run)}}, pairing the runs of the same case, seed and start."""
    out = {}
    names = {p for c in cases for p in c["runs"]} - {"org"}
    for p in sorted(names):
        logs, n_cases = [], 0
        for c in cases:
            if not c["in_geomean"] or "org" not in c["runs"] or p not in c["runs"]:
                continue
            ref = {_replicate(r): r["t90_value"] for r in c["runs"]["org"]}
            pairs = [(r["t90_value"], ref[_replicate(r)]) for r in c["runs"][p] if _replicate(r) in ref]
            logs += [math.log(a / b) for a, b in pairs]
            n_cases += bool(pairs)
        if logs:
            se = statistics.stdev(logs) / math.sqrt(len(logs)) if len(logs) > 1 else None
            out[f"{p}/org"] = {"runs": len(logs), "cases": n_cases, "geomean": math.exp(statistics.fmean(logs)),
                               "se_log": se}
    return out


def _median_is_censored(recs) -> bool:
    vals = sorted(r["t90_value"] for r in recs)
    med = statistics.median(vals)
    return any(r["censored"] and r["t90_value"] <= med for r in recs)


def _fmt_t(case: dict, p: str) -> str:
    if p not in case["t90"]:
        return "-"
    v = case["t90"][p]
    s = f"{v:g}"
    runs = case["runs"].get(p, [])
    return (">" + f"{case['iterations']}") if runs and _median_is_censored(runs) else s


def _table(head, rows) -> list[str]:
    widths = [max(len(head[i]), *(len(r[i]) for r in rows)) for i in range(len(head))]
    line = lambda cells: "  ".join(c.ljust(w) if i == 0 else c.rjust(w) for i, (c, w) in enumerate(zip(cells, widths)))
    return [line(head), line(["-" * w for w in widths])] + [line(r) for r in rows]


def format_tables(result: dict) -> str:
    planners = result["planners"]
    ratio_cols = [r for r in RATIOS if r in result["geomean"]]
    fmt = lambda v: "-" if v is None else f"{v:.2f}"
    moved = any(c.get("starts", 1) > 1 for c in result["cases"])
    out = [f"suite {result['suite']}: {len(result['cases'])} cases; t90 = median over run seeds"
           f"{' x starts' if moved else ''} "
           f"(>N: the median run never reached t90 in N iterations, counted as N + 1)"]
    head = ["case", "K", "seeds"] + (["starts"] if moved else []) + planners + ["bound"] + ratio_cols
    rows = []
    for c in result["cases"]:
        rows.append([c["name"] + ("" if c["sharing"] == "map" else f" [{c['sharing']}]"), str(c["agents"]),
                     ",".join(map(str, c["seeds"]))] + ([str(c.get("starts", 1))] if moved else [])
                    + [_fmt_t(c, p) for p in planners]
                    + [str(c["bound"].get("t90", "-"))]
                    + [fmt(c["ratios"].get(r)) + ("*" if r in c["ratios_censored"] else "") for r in ratio_cols])
    rows.append(["geomean", "", ""] + ([""] if moved else []) + [""] * len(planners) + [""]
                + [fmt(result["geomean"].get(r)) for r in ratio_cols])
    out += _table(head, rows)
    out.append("* a censored median on one side: the ratio is a bound, not a figure")
    for group, g in result.get("geomean_by_sonar", {}).items():
        rel = ">=" if group == SONAR_GROUPS[0] else "<"
        figs = ", ".join(f"{r} {g['geomean'][r]:.2f}" for r in ratio_cols if g["geomean"].get(r) is not None)
        n = g["cases"]
        out.append(f"geomean, {group} (W / 2 T_physical {rel} {FULL_SWATH}; {n} case{'' if n == 1 else 's'}): {figs}")
    out.append("")
    over = "median over seeds" + (" x starts" if moved else "")
    out.append(f"mean time to detection (iterations; sum over t of 1 - POS(t) up to the horizon), {over}")
    head = ["case"] + planners
    rows = [[c["name"]] + [f"{c['mean_time_to_detection'][p]:.1f}" if c["mean_time_to_detection"].get(p) is not None
                           else "-" for p in planners] for c in result["cases"]]
    out += _table(head, rows)
    if any(c.get("sweeping_share") for c in result["cases"]):
        out.append("")
        out.append("share of the vessel time up to t90 that swept new water, whole / last third "
                   f"(orgsearch replay: where the vessel time went), {over}")
        rows = [[c["name"]] + [f"{c['sweeping_share'][p]['whole']:.2f} / {c['sweeping_share'][p]['last_third']:.2f}"
                               if p in c.get("sweeping_share", {}) else "-" for p in planners]
                for c in result["cases"]]
        out += _table(head, rows)
    for m in result["marks"]:
        out.append("")
        out.append(f"POS at iteration {m} (probability a target present at the start is detected), {over}")
        rows = [[c["name"]] + [f"{c['pos'][p][m]:.3f}" if p in c["pos"] else "-" for p in planners]
                for c in result["cases"]]
        out += _table(head, rows)
    if result["comparisons"]:
        out.append("")
        for cmp in result["comparisons"]:
            a, b = cmp["t90"]
            out.append(f"{cmp['name']}: t90 {a} / {b} = {fmt(cmp['ratio'])}")
    if result.get("paired"):
        out.append("")
        out.append("run by run against the ORG (same case, seed and start; cases in the geometric means): "
                   "geometric mean of the t90 ratios, standard error of the mean log ratio")
        for name, pr in result["paired"].items():
            se = "-" if pr["se_log"] is None else f"{pr['se_log']:.3f}"
            out.append(f"  {name}: {pr['geomean']:.3f} (SE {se}; {pr['runs']} runs over {pr['cases']} cases)")
    errs = [(c["name"], e) for c in result["cases"] for e in c["errors"]]
    for name, e in errs:
        out.append(f"ERROR {name} {e['planner']} seed {e['seed']}: {e['error']}")
    return "\n".join(out)


def _plot(result: dict, path: Path) -> None:
    """Per case, every planner's t90 and mean time to detection over the lawnmower's (log
    scale, stems from 1: below the line is faster than the lawnmower); open markers are
    censored medians (lower bounds)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    cases = [c for c in result["cases"] if "lawnmower" in c["t90"]]
    if not cases:
        return
    planners = [p for p in result["planners"] if p != "lawnmower"] + ["bound"]
    fig, axes = plt.subplots(2, 1, figsize=(max(8.0, 0.9 * len(cases) + 3), 8.5), constrained_layout=True)
    x = np.arange(len(cases))
    w = 0.8 / len(planners)
    colours = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    gm = result["geomean"]
    head = ", ".join(f"{k} {gm[k]:.2f}" for k in ("org/lawnmower", "org/hedac", "org/bound", "hedac/lawnmower") if k in gm)
    for ax, key, title in ((axes[0], "t90", f"t90 / lawnmower's (median over seeds; open: censored)\ngeomean {head}"),
                           (axes[1], "mean_time_to_detection", "mean time to detection / lawnmower's")):
        for j, p in enumerate(planners):
            if key != "t90" and p == "bound":
                continue
            xs, vals, cens = [], [], []
            for i, c in enumerate(cases):
                if key == "t90":
                    num = c["bound"].get("t90") if p == "bound" else c["t90"].get(p)
                    den = c["t90"]["lawnmower"]
                else:
                    num, den = c["mean_time_to_detection"].get(p), c["mean_time_to_detection"]["lawnmower"]
                if num is None or not den:
                    continue
                xs.append(i + (j - (len(planners) - 1) / 2) * w)
                vals.append(num / den)
                cens.append(key == "t90" and p in c["runs"] and _median_is_censored(c["runs"][p]))
            col = "k" if p == "bound" else colours[j % len(colours)]
            ax.vlines(xs, 1.0, vals, color=col, lw=1.5)
            face = [("none" if cz else col) for cz in cens]
            if p == "bound":
                ax.scatter(xs, vals, marker="s", s=30, color=col, label=p, zorder=3)
            else:
                ax.scatter(xs, vals, marker="o", s=50, facecolors=face, edgecolors=col, label=p, zorder=3)
        ax.axhline(1.0, color="grey", lw=0.8)
        ax.set_yscale("log")
        ax.set_xticks(x, [c["name"] for c in cases], rotation=30, ha="right")
        ax.set_title(title, fontsize=9)
        ax.grid(axis="y", which="both", lw=0.3)
    axes[0].legend(ncol=len(planners), fontsize=8, loc="best")
    fig.savefig(path, dpi=90)
    plt.close(fig)


def run_suite(suite: Suite, out_dir, jobs: int | None = None, progress: bool = True, keep_runs: bool = False,
              cases: list | None = None, planners: list | None = None, seeds: list | None = None,
              starts: int | None = None) -> dict:
    """Run the suite (optionally only some cases, planners, seeds; ``starts`` for every
    case); write OUT; return suite.json."""
    from services.runs.progress import iteration_bar

    t0 = time.perf_counter()
    if cases:
        unknown = set(cases) - {c.name for c in suite.cases}
        if unknown:
            raise SuiteError(f"--cases: {sorted(unknown)} not in {suite.path} ({', '.join(c.name for c in suite.cases)})")
        suite.cases = [c for c in suite.cases if c.name in cases]
    if planners:
        unknown = set(planners) - set(suite.variants)
        if unknown:
            raise SuiteError(f"--planners: {sorted(unknown)} not in the suite's {list(suite.variants)}")
        suite.variants = {k: v for k, v in suite.variants.items() if k in planners}
    if seeds:
        for c in suite.cases:
            c.seeds = list(seeds)
    if starts is not None:
        n_starts = _check_starts(starts, "--starts")
        for c in suite.cases:
            c.starts = n_starts
    names = {c.name for c in suite.cases}
    suite.comparisons = [c for c in suite.comparisons
                         if all(c[s].split(":")[0] in names and c[s].split(":")[1] in suite.variants
                                for s in ("numerator", "denominator"))]
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    job_list = _jobs(suite, out / "runs" if keep_runs else None)
    n = max(1, int(jobs or os.cpu_count() or 1))
    bar = iteration_bar(len(job_list), f"suite x{n}", progress)
    results = []

    def done(r):
        results.append(r)
        bar.update(1)
        if r["kind"] == "run" and "record" in r:
            t = r["record"]["t90"]
            bar.set_postfix(last=f"{_run_key(r)} t90={t if t is not None else '-'}")

    try:
        if n == 1:
            for j in job_list:
                try:
                    done(_run_job(j))
                except Exception as e:  # noqa: BLE001 - recorded, the suite goes on
                    done({**j, "error": f"{type(e).__name__}: {e}"})
        else:
            with ProcessPoolExecutor(max_workers=n) as ex:
                futs = {ex.submit(_run_job, j): j for j in job_list}
                for f in as_completed(futs):
                    try:
                        done(f.result())
                    except Exception as e:  # noqa: BLE001
                        done({**futs[f], "error": f"{type(e).__name__}: {e}"})
    finally:
        bar.close()
    result = summarise(suite, results)
    result["jobs"] = n
    result["job_count"] = len(job_list)
    result["wall_s"] = time.perf_counter() - t0
    try:
        result["load_average"] = list(os.getloadavg())
    except OSError:
        pass
    (out / "suite.json").write_text(json.dumps(result, indent=1))
    (out / "suite.txt").write_text(format_tables(result) + "\n")
    curves = {_run_key(r): r["curves"] for r in results if "curves" in r}
    (out / "curves.json").write_text(json.dumps(curves))
    _plot(result, out / "suite.png")
    return result


def _run_key(r: dict) -> str:
    """CASE:PLANNER:sSEED, with :mK for a moved start K."""
    k = r.get("start", 0)
    return f"{r['case']['name']}:{r['planner']}:s{r['seed']}" + (f":m{k}" if k else "")


def suite_cli(args) -> int:
    """``orgsearch bench --suite [FILE] [--out DIR] [--json] [--jobs N] [--keep-runs]
    [--cases A,B] [--planners P,Q] [--seeds 0,1] [--starts N] [--random FROM:N
    [--random-reach M] [--random-agents K,K]]``."""
    split = lambda s: [x.strip() for x in s.split(",") if x.strip()] if s else None
    path = None if args.suite in (None, "default") else args.suite
    suite = load_suite(path)
    if getattr(args, "random", None):
        # the file's cases give way (run_suite then drops its comparisons, which name them)
        first, n = parse_random(args.random)
        reach = getattr(args, "random_reach", None)
        agents_spec = getattr(args, "random_agents", None)
        agents = parse_agents(agents_spec) if agents_spec is not None else None
        suite.cases = random_cases(suite, first, n, reach, agents)
        suite.description = (f"{suite.description} [cases: --random {first}:{n}"
                             f"{f' --random-reach {reach:g}' if reach is not None else ''}"
                             f"{f' --random-agents {agents_spec}' if agents else ''}, seeds "
                             f"{', '.join(str(c.random_seed) for c in suite.cases)}]").strip()
    elif getattr(args, "random_reach", None) is not None:
        raise SuiteError("--random-reach picks among the scenarios of --random FROM:N; give --random too")
    elif getattr(args, "random_agents", None) is not None:
        raise SuiteError("--random-agents picks among the scenarios of --random FROM:N; give --random too")
    out = Path(args.out) if args.out else Path("bench-suite")
    seeds = [int(s) for s in split(args.seeds)] if getattr(args, "seeds", None) else None
    result = run_suite(suite, out, jobs=args.jobs, progress=not args.json, keep_runs=args.keep_runs,
                       cases=split(args.cases), planners=split(args.planners), seeds=seeds,
                       starts=getattr(args, "starts", None))
    if args.json:
        print(json.dumps(result, indent=1))
    else:
        print(format_tables(result))
        print(f"suite folder: {out}  (suite.json, suite.txt, suite.png, curves.json"
              f"{', runs/' if args.keep_runs else ''}); {result['job_count']} jobs on {result['jobs']} "
              f"process(es) in {result['wall_s']:.0f} s")
    errors = sum(len(c["errors"]) for c in result["cases"])
    if errors:
        print(f"{errors} job(s) failed; see the ERROR lines", file=sys.stderr)
        return 1
    return 0
