"""``orgsearch bench --suite``: the suite file, the figures (medians, censoring, ratios,
geometric means) on known numbers, and a tiny suite end to end."""

import json
import math
from pathlib import Path

import pytest

from schemas.scenario import LONGTERM_RULE, SEED_LONGTERM_RULE, OrgSpec
from services.bench.suite import (Case, SuiteError, Variant, case_scenario, geomean, load_suite, moved_starts,
                                  run_suite, summarise)
from world.scenarios import load_scenario

#: the shipped instincts (tests/test_designer_rules.py states them)
SHIPPED_INSTINCTS = OrgSpec().instincts

TINY_SCENARIO = """
name = "tiny"
[grid]
size_m = [8000.0, 8000.0, 195.0]
[sensing]
t_physical_m = 3000.0
t_virtual_m = 16000.0
[speculation]
enabled = false
[run]
iterations = 40
[[vessels]]
id = "v0"
start_m = [1000.0, 1000.0, 0.0]
heading_deg = 45.0
"""


def _tiny_suite(tmp_path, planners=("org", "lawnmower")):
    (tmp_path / "tiny.toml").write_text(TINY_SCENARIO)
    f = tmp_path / "suite.toml"
    f.write_text(f"""
seeds = [0]
planners = {json.dumps(list(planners))}
marks = [10, 20]
[[cases]]
name = "tiny"
scenario = "tiny.toml"
""")
    return f


def test_a_tiny_suite_writes_suite_json_of_the_declared_shape(tmp_path, capsys):
    from services.cli import main

    f = _tiny_suite(tmp_path)
    assert main(["bench", "--suite", str(f), "--out", str(tmp_path / "out"), "--json", "--jobs", "2"]) == 0
    res = json.loads(capsys.readouterr().out)
    assert res == json.loads((tmp_path / "out" / "suite.json").read_text())
    assert (tmp_path / "out" / "suite.png").exists() and (tmp_path / "out" / "suite.txt").exists()
    (case,) = res["cases"]
    assert (case["name"], case["scenario"], case["agents"], case["seeds"]) == ("tiny", "tiny", 1, [0])
    assert set(case["t90"]) == {"org", "lawnmower"}
    runs = case["runs"]
    for p in ("org", "lawnmower"):
        (r,) = runs[p]
        t = r["t90"] if r["t90"] is not None else 41
        assert case["t90"][p] == t
        assert set(case["pos"][p]) == {10, 20} or set(case["pos"][p]) == {"10", "20"}
        assert 0 < case["mean_time_to_detection"][p] <= 41
        # where the vessel time went, up to t90 or to the end (40 iterations) without it
        assert r["effort"]["until"] == (r["t90"] if r["t90"] is not None else 40)
        assert sum(r["effort"]["share"].values()) == pytest.approx(1.0)
        assert case["sweeping_share"][p]["whole"] == r["effort"]["share"]["sweeping"]
    assert case["ratios"]["org/lawnmower"] == pytest.approx(case["t90"]["org"] / case["t90"]["lawnmower"])
    assert case["ratios"]["org/bound"] == pytest.approx(case["t90"]["org"] / case["bound"]["t90"])
    assert "org/hedac" not in case["ratios"]  # hedac did not run
    assert res["geomean"]["org/lawnmower"] == pytest.approx(case["ratios"]["org/lawnmower"])
    assert res["geomean_cases"]["org/lawnmower"] == 1
    assert not (tmp_path / "out" / "runs").exists()  # no run folders unless --keep-runs


def test_keep_runs_and_filters(tmp_path):
    f = _tiny_suite(tmp_path, planners=("lawnmower", "hedac", "greedy"))
    res = run_suite(load_suite(f), tmp_path / "out", jobs=1, progress=False, keep_runs=True,
                    planners=["hedac"], seeds=[4, 5])
    (case,) = res["cases"]
    assert list(case["t90"]) == ["hedac"] and case["seeds"] == [4, 5]
    # a baseline runs once and stands for every seed
    assert res["job_count"] == 2  # the bound and one hedac run
    assert [r["seed"] for r in case["runs"]["hedac"]] == [4, 5]
    assert (tmp_path / "out" / "runs" / "tiny" / "hedac-s4" / "summary.json").exists()
    with pytest.raises(SuiteError, match="--cases"):
        run_suite(load_suite(f), tmp_path / "o2", jobs=1, progress=False, cases=["nope"])


def test_baselines_do_not_depend_on_the_run_seed(tmp_path):
    """The premise of running a baseline once per case."""
    from services.runs.baseline import run_planned
    from world.fleet import with_vessels
    from world.scenarios import load_scenario

    for name in ("lawnmower", "hedac", "greedy"):
        out = []
        for seed in (0, 7):
            sc = with_vessels(load_scenario("paper-fig15"), 2)
            s = run_planned(sc, name, tmp_path / f"{name}{seed}", seed=seed, iterations=25, plots=False)
            out.append({k: v for k, v in s.items() if k not in ("seed", "wall_s", "speculation_wall_share")})
        assert out[0] == out[1], name


def _rec(seed, t90, iterations=100, mttd=30.0, sweeping=None):
    r = {"seed": seed, "t90": t90, "t80": None, "iterations": iterations,
         "t90_value": t90 if t90 is not None else iterations + 1, "censored": t90 is None,
         "mean_time_to_detection": mttd, "pos": {"50": 0.5}, "mean_p": {"50": 0.3}, "path_km": 1.0,
         "alternates_adopted": 0, "speculations": 0, "planner_params": None, "wall_s": 0.1}
    if sweeping is not None:  # (whole, last third)
        r["effort"] = {"share": {"sweeping": sweeping[0]}, "last_third": {"sweeping": sweeping[1]}}
    return r


def test_medians_ratios_censoring_and_geomean_on_known_numbers(tmp_path):
    from services.bench.suite import Suite

    cases = [Case("A", scenario="paper-fig15", seeds=[0, 1, 2]), Case("B", scenario="paper-fig13", seeds=[0, 1, 2]),
             Case("C", scenario="paper-fig16", seeds=[0, 1, 2]),
             Case("D", scenario="paper-fig16", seeds=[0, 1, 2], in_geomean=False)]
    variants = {"org": Variant("org", "org"), "lawnmower": Variant("lawnmower", "lawnmower")}
    suite = Suite("known", "", cases, variants, [50])
    results = []
    t_org = {"A": [60, 70, 50], "B": [90, 80, 100], "C": [None, None, 40], "D": [10, 10, 10]}
    t_lm = {"A": 80, "B": 60, "C": 50, "D": 90}
    bound = {"A": 30, "B": 45, "C": 25, "D": 5}
    for c in cases:
        cd = c.to_dict()
        results.append({"kind": "bound", "case": cd, "bound": {"t90": bound[c.name]}})
        results.append({"kind": "run", "case": cd, "planner": "lawnmower", "record": _rec(0, t_lm[c.name])})
        for s, t in enumerate(t_org[c.name]):
            sw = {"A": [(0.9, 0.2), (0.5, 0.6), (0.7, 0.4)]}.get(c.name)
            results.append({"kind": "run", "case": cd, "planner": "org",
                            "record": _rec(s, t, sweeping=sw[s] if sw else None)})
    res = summarise(suite, results)
    by = {c["name"]: c for c in res["cases"]}
    # the share of the vessel time sweeping: the medians of each, not of pairs; none without
    assert by["A"]["sweeping_share"] == {"org": {"whole": 0.7, "last_third": 0.4}}
    assert by["B"]["sweeping_share"] == {}
    # medians: A 60, B 90, C median of (101, 101, 40) = 101 (censored, counted as iterations + 1)
    assert [by[n]["t90"]["org"] for n in "ABC"] == [60, 90, 101]
    assert by["C"]["t90_censored"] == {"org": 2, "lawnmower": 0}
    assert by["A"]["t90"]["lawnmower"] == 80 and [r["seed"] for r in by["A"]["runs"]["lawnmower"]] == [0, 1, 2]
    assert by["A"]["ratios"]["org/lawnmower"] == pytest.approx(0.75)
    assert by["B"]["ratios"]["org/lawnmower"] == pytest.approx(1.5)
    assert by["C"]["ratios"]["org/lawnmower"] == pytest.approx(2.02)
    assert by["C"]["ratios_censored"] == ["org/lawnmower", "org/bound"] and by["A"]["ratios_censored"] == []
    assert by["B"]["ratios"]["org/bound"] == pytest.approx(2.0)
    # geometric means, worked out: (0.75 * 1.5 * 2.02)^(1/3); (2 * 2 * 4.04)^(1/3)
    assert res["geomean"]["org/lawnmower"] == pytest.approx((0.75 * 1.5 * 2.02) ** (1 / 3))
    assert res["geomean"]["org/lawnmower"] == pytest.approx(1.3147, abs=1e-4)
    assert res["geomean"]["org/bound"] == pytest.approx((60 / 30 * 90 / 45 * 101 / 25) ** (1 / 3))
    assert by["D"]["ratios"]["org/lawnmower"] == pytest.approx(1 / 9)  # reported, not in the geomean
    assert res["geomean_cases"]["org/lawnmower"] == 3 and res["geomean_censored_cases"]["org/lawnmower"] == 1
    assert "org/hedac" not in res["geomean"]
    assert geomean([2.0, 8.0]) == pytest.approx(4.0) and geomean([]) is None


def test_geomeans_by_sonar_split_the_cases_by_the_swath_a_pass_clears():
    """swath_share = W / (2 T_physical), from the bound's W and the scenario's T_physical:
    at or above 0.98 the "full swath" group, below it "partial swath"; each group's
    geometric means over its cases in the geomean, by hand."""
    from services.bench.suite import FULL_SWATH, Suite, format_tables

    # T_physical: paper-fig13 3 km, paper-fig15 and paper-fig16 6 km
    cases = [Case("A", scenario="paper-fig15", seeds=[0]), Case("B", scenario="paper-fig13", seeds=[0]),
             Case("C", scenario="paper-fig16", seeds=[0]),
             Case("D", scenario="paper-fig13", seeds=[0], in_geomean=False),
             Case("E", scenario="paper-fig16", seeds=[0]), Case("F", scenario="paper-fig16", seeds=[0])]
    width = {"A": 10764.0, "B": 5980.0, "C": 11880.0, "D": 5990.0, "E": None, "F": 11760.0}
    t_org = {"A": 60, "B": 90, "C": 40, "D": 10, "E": 50, "F": 30}
    t_lm = {"A": 80, "B": 60, "C": 50, "D": 90, "E": 100, "F": 40}
    variants = {"org": Variant("org", "org"), "lawnmower": Variant("lawnmower", "lawnmower")}
    results = []
    for c in cases:
        cd = c.to_dict()
        results.append({"kind": "bound", "case": cd,
                        "bound": {"t90": 20} if width[c.name] is None else {"t90": 20, "sweep_width_m": width[c.name]}})
        results.append({"kind": "run", "case": cd, "planner": "lawnmower", "record": _rec(0, t_lm[c.name])})
        results.append({"kind": "run", "case": cd, "planner": "org", "record": _rec(0, t_org[c.name])})
    res = summarise(Suite("sonar", "", cases, variants, [50]), results)
    by = {c["name"]: c for c in res["cases"]}
    assert by["A"]["swath_share"] == pytest.approx(10764 / 12000) and by["A"]["sonar"] == "partial swath"
    assert by["B"]["swath_share"] == pytest.approx(5980 / 6000) and by["B"]["sonar"] == "full swath"
    assert by["C"]["swath_share"] == pytest.approx(0.99) and by["C"]["sonar"] == "full swath"
    assert by["E"]["swath_share"] is None and by["E"]["sonar"] is None  # no W: in no group
    assert by["F"]["sonar"] == "full swath" and FULL_SWATH == 0.98  # 11760 / 12000: on the line, in the group
    g = res["geomean_by_sonar"]
    assert g["full swath"]["cases"] == 3 and g["partial swath"]["cases"] == 1  # D is left out, as in the geomean
    assert g["full swath"]["geomean"]["org/lawnmower"] == pytest.approx((90 / 60 * 40 / 50 * 30 / 40) ** (1 / 3))
    assert g["partial swath"]["geomean"]["org/lawnmower"] == pytest.approx(60 / 80)
    assert g["full swath"]["geomean"]["org/bound"] == pytest.approx((90 / 20 * 40 / 20 * 30 / 20) ** (1 / 3))
    text = format_tables(res)
    # (0.9)^(1/3) = 0.965; (13.5)^(1/3) = 2.381
    assert "geomean, full swath (W / 2 T_physical >= 0.98; 3 cases): org/lawnmower 0.97, org/bound 2.38" in text
    assert "geomean, partial swath (W / 2 T_physical < 0.98; 1 case): org/lawnmower 0.75, org/bound 3.00" in text


def test_the_shipped_suite_declares_the_issue_cases():
    s = load_suite()
    names = [c.name for c in s.cases]
    assert {"paper-fig13", "paper-fig15", "paper-fig16", "paper-fig15-x3", "harbour-x3"} <= set(names)
    assert sum(c.random_seed is not None for c in s.cases) == 6
    assert all(c.seeds == [0, 1, 2] for c in s.cases)
    assert list(s.variants) == ["org", "org-nospec", "org-nolearn", "org-nodepth", "lawnmower", "hedac", "greedy",
                                "lawnmower-widest", "hedac-widest"]
    org, nospec, nolearn, nodepth = (s.variants[k] for k in ("org", "org-nospec", "org-nolearn", "org-nodepth"))
    case = s.cases[names.index("harbour-x3")]
    assert case_scenario(case, org).speculation.enabled and case_scenario(case, org).speculation.depth_experiments
    assert not case_scenario(case, nospec).speculation.enabled
    only = case_scenario(case, nodepth).speculation
    assert only.enabled and not only.depth_experiments and only.param_experiments and only.new_rules
    for name, cls in (("lawnmower-widest", "lawnmower"), ("hedac-widest", "hedac")):
        assert s.variants[name].planner == cls and s.variants[name].params == {"sonar_depth_m": "widest"}
    sc = case_scenario(case, nolearn)
    assert not sc.org.learn_constraints and not sc.org.self_reflect and sc.speculation.enabled
    starts = [v.start_m[:2] for v in sc.vessels]
    # one harbour: every vessel starts within 600 m of the first (500 m east, 500 m north)
    assert len(starts) == 3 and max(math.dist(starts[0], b) for b in starts) <= 600.0
    assert case_scenario(s.cases[names.index("paper-fig15-x3")]).vessels.__len__() == 3
    # the ORG as shipped on the paper's worlds, whose files pin the seed's rules
    fig15 = case_scenario(s.cases[names.index("paper-fig15")], org)
    assert fig15.org.instincts == SHIPPED_INSTINCTS and fig15.org.longterm_rules == [LONGTERM_RULE]
    assert fig15.org.goal_by_prob_below == 0.2 and load_scenario("paper-fig15").org.goal_by_prob_below == 0.0
    assert fig15.sensing.t_physical_m == 6000.0 and fig15.vessels[0].start_m[:2] == (8000.0, 800.0)
    # paper-fig13's file switches learning and speculation off (the seed's Fig. 13); the
    # bench's ORG has them on, and its variants take each away
    f13 = s.cases[names.index("paper-fig13")]
    pinned = load_scenario("paper-fig13")
    assert not pinned.org.learn_constraints and not pinned.speculation.enabled
    sc = case_scenario(f13, org)
    assert sc.org.learn_constraints and sc.org.self_reflect and sc.speculation.enabled
    assert sc.sensing.t_physical_m == 3000.0
    assert not case_scenario(f13, nospec).speculation.enabled and case_scenario(f13, nospec).org.learn_constraints
    assert not case_scenario(f13, nolearn).org.learn_constraints and case_scenario(f13, nolearn).speculation.enabled


def test_org_defaults_replace_what_the_scenario_pins(tmp_path):
    body = '[[cases]]\nname = "a"\nscenario = "paper-fig13"\n'
    f = tmp_path / "s.toml"
    f.write_text(body)
    sc = case_scenario(load_suite(f).cases[0])
    assert sc.org.instincts == ["instinct3"] and sc.org.longterm_rules == [SEED_LONGTERM_RULE]
    f.write_text('org_defaults = ["org.instincts"]\n' + body)
    sc = case_scenario(load_suite(f).cases[0])
    assert sc.org.instincts == SHIPPED_INSTINCTS and sc.org.longterm_rules == [SEED_LONGTERM_RULE]
    assert not sc.org.learn_constraints  # the rest of the file stands
    f.write_text('org_defaults = ["org.instincts"]\n' + body + 'overrides = { "org.instincts" = ["instinct2"] }\n')
    assert case_scenario(load_suite(f).cases[0]).org.instincts == ["instinct2"]  # overrides come after


def test_the_held_out_suite_shares_no_case_with_the_shipped_one():
    """services/bench/heldout.toml: eight random scenarios, none of them in suite.toml."""
    from importlib import resources

    shipped = load_suite()
    held = load_suite(Path(str(resources.files("services.bench").joinpath("heldout.toml"))))
    seeds = [c.random_seed for c in held.cases]
    assert len(seeds) == 8 and None not in seeds
    assert not set(seeds) & {c.random_seed for c in shipped.cases}
    assert {"org", "lawnmower", "hedac"} <= set(held.variants)
    held2 = load_suite(Path(str(resources.files("services.bench").joinpath("heldout2.toml"))))
    seeds2 = [c.random_seed for c in held2.cases]
    assert len(seeds2) == 8 and None not in seeds2
    assert not set(seeds2) & (set(seeds) | {c.random_seed for c in shipped.cases})
    held3 = load_suite(Path(str(resources.files("services.bench").joinpath("heldout3.toml"))))
    seeds3 = [c.random_seed for c in held3.cases]
    assert seeds3 == list(range(47, 71))  # and so none of the others, nor the sweeps' 31-46
    assert not set(seeds3) & (set(seeds) | set(seeds2) | {c.random_seed for c in shipped.cases})
    held4 = load_suite(Path(str(resources.files("services.bench").joinpath("heldout4.toml"))))
    assert [c.random_seed for c in held4.cases] == list(range(71, 95))
    full = load_suite(Path(str(resources.files("services.bench").joinpath("fullswath.toml"))))
    seeds_f = [c.random_seed for c in full.cases]
    assert len(seeds_f) == 22 and min(seeds_f) >= 95 and {"org", "lawnmower"} <= set(full.variants)


def test_the_full_swath_set_holds_the_random_scenarios_with_a_3_km_reach_in_order():
    """fullswath.toml: the first 22 random scenarios from seed 95 on whose T_physical is
    3 km (the generator's full-swath sonars), found here from the generator itself."""
    from importlib import resources

    from world.scenario_random import random_scenario

    full = load_suite(Path(str(resources.files("services.bench").joinpath("fullswath.toml"))))
    want, s = [], 95
    while len(want) < 22:
        if random_scenario(s).sensing.t_physical_m == 3000.0:
            want.append(s)
        s += 1
    assert [c.random_seed for c in full.cases] == want


def test_random_cases_replace_the_files_cases_with_fresh_scenarios(tmp_path):
    """--random FROM:N: the seeds from FROM on, each with the suite's run seeds,
    org_defaults and starts; with a reach, only the scenarios the generator gives that
    T_physical (fullswath.toml's list, and the 3 km seeds from 175: 175, 178, 179, 180, 182)."""
    from importlib import resources

    from services.bench.suite import parse_agents, parse_random, random_cases
    from world.scenario_random import random_scenario

    (tmp_path / "tiny.toml").write_text(TINY_SCENARIO)
    f = tmp_path / "suite.toml"
    f.write_text('seeds = [4, 7]\nstarts = 2\norg_defaults = ["org.instincts"]\nplanners = ["org", "lawnmower"]\n'
                 '[[cases]]\nname = "tiny"\nscenario = "tiny.toml"\nseeds = [9]\n')
    suite = load_suite(f)
    cases = random_cases(suite, 40, 3)
    assert [(c.name, c.random_seed) for c in cases] == [("random-40", 40), ("random-41", 41), ("random-42", 42)]
    for c in cases:
        assert (c.seeds, c.starts, c.defaults, c.planners, c.in_geomean) == ([4, 7], 2, ["org.instincts"], [], True)
        assert suite.planners_of(c) == ["org", "lawnmower"]
    assert [c.random_seed for c in random_cases(suite, 175, 5, 3000.0)] == [175, 178, 179, 180, 182]
    full = load_suite(Path(str(resources.files("services.bench").joinpath("fullswath.toml"))))
    assert [c.random_seed for c in random_cases(suite, 95, 22, 3000)] == [c.random_seed for c in full.cases]
    assert parse_random("175:32") == (175, 32) and parse_random("0:1") == (0, 1)
    for bad in ("5", "1:0", "x:3", "-1:2", "3:", ":3", "2:1.5"):
        with pytest.raises(SuiteError, match="FROM:N"):
            parse_random(bad)
    with pytest.raises(SuiteError, match="3000, 5000, 6000"):
        random_cases(suite, 0, 1, 4000.0)
    # fleet sizes: seeds 541-559 hold K = 2 3 3 1 2 3 2 2 2 4 3 1 3 4 3 1 2 4 4 with T_physical
    # 5 3 3 6 6 3 6 6 5 5 6 3 5 5 5 3 6 5 5 km, so the lone vessels are 544, 552, 556 and the
    # lone ones with a 3 km sonar 552 and 556; fleets of 4 with a 5 km sonar 550, 554, 558
    assert [len(random_scenario(s).vessels) for s in range(541, 560)] == [2, 3, 3, 1, 2, 3, 2, 2, 2, 4, 3, 1, 3, 4, 3,
                                                                          1, 2, 4, 4]
    assert [c.random_seed for c in random_cases(suite, 541, 3, agents={1})] == [544, 552, 556]
    assert [c.random_seed for c in random_cases(suite, 541, 2, 3000.0, {1})] == [552, 556]
    assert [c.random_seed for c in random_cases(suite, 541, 3, 5000.0, {4})] == [550, 554, 558]
    assert [c.random_seed for c in random_cases(suite, 541, 4, agents={1, 4})] == [544, 550, 552, 554]
    assert parse_agents("1") == {1} and parse_agents("2, 3,4") == {2, 3, 4}
    for bad in ("", "0", "x", "1,-2", "1.5"):
        with pytest.raises(SuiteError, match="fleet sizes"):
            parse_agents(bad)


def test_bench_random_runs_the_fresh_scenarios_and_not_the_files(tmp_path, capsys):
    from services.cli import main

    f = _tiny_suite(tmp_path, planners=("lawnmower",))
    # a comparison names the file's cases, which --random replaces
    f.write_text(f.read_text() + '[[comparisons]]\nnumerator = "tiny:lawnmower"\ndenominator = "tiny:lawnmower"\n')
    out = tmp_path / "out"
    assert main(["bench", "--suite", str(f), "--random", "181:2", "--random-reach", "6000", "--out", str(out),
                 "--json"]) == 0
    res = json.loads(capsys.readouterr().out)
    assert [(c["name"], c["random_seed"], c["seeds"]) for c in res["cases"]] == [("random-181", 181, [0]),
                                                                                ("random-185", 185, [0])]
    assert all(c["t90"]["lawnmower"] is not None for c in res["cases"])
    assert res["comparisons"] == []
    assert res["description"].endswith("[cases: --random 181:2 --random-reach 6000, seeds 181, 185]")
    assert main(["bench", "--suite", str(f), "--random-reach", "3000", "--out", str(tmp_path / "o2")]) == 2
    assert "give --random too" in capsys.readouterr().err
    assert main(["bench", "--suite", str(f), "--random", "541:1", "--random-agents", "1", "--out",
                 str(tmp_path / "o6"), "--json"]) == 0
    res = json.loads(capsys.readouterr().out)
    assert [(c["name"], c["agents"]) for c in res["cases"]] == [("random-544", 1)]
    assert res["description"].endswith("[cases: --random 541:1 --random-agents 1, seeds 544]")
    assert main(["bench", "--suite", str(f), "--random-agents", "1", "--out", str(tmp_path / "o4")]) == 2
    assert "give --random too" in capsys.readouterr().err
    assert main(["bench", "--suite", str(f), "--random", "541:1", "--random-agents", "one", "--out",
                 str(tmp_path / "o5")]) == 2
    assert "fleet sizes" in capsys.readouterr().err
    assert main(["bench", "--suite", str(f), "--random", "12", "--out", str(tmp_path / "o3")]) == 2
    assert "FROM:N" in capsys.readouterr().err


@pytest.mark.parametrize("body, match", [
    ('planners = ["org", "nobody"]\n[[cases]]\nname = "a"\nscenario = "paper-fig15"\n', "nobody"),
    ('[[cases]]\nname = "a"\n', "either `scenario` or `random_seed`"),
    ('[[cases]]\nname = "a"\nscenario = "paper-fig15"\noverrides = { "sensing.t_nothing" = 1 }\n', "t_nothing"),
    ('[[cases]]\nname = "a"\nscenario = "paper-fig15"\n[[cases]]\nname = "a"\nrandom_seed = 3\n', "twice"),
    ('seeds = []\n[[cases]]\nname = "a"\nscenario = "paper-fig15"\n', "seeds"),
    ('org_defaults = ["org.nothing"]\n[[cases]]\nname = "a"\nscenario = "paper-fig15"\n', "org.nothing"),
    ('org_defaults = ["nowhere.instincts"]\n[[cases]]\nname = "a"\nscenario = "paper-fig15"\n', "nowhere"),
    ('org_defaults = "org.instincts"\n[[cases]]\nname = "a"\nscenario = "paper-fig15"\n', "org_defaults"),
    ('starts = 6\n[[cases]]\nname = "a"\nscenario = "paper-fig15"\n', "starts must be an integer from 1 to 5"),
    ('starts = 0\n[[cases]]\nname = "a"\nscenario = "paper-fig15"\n', "starts"),
    ('[[cases]]\nname = "a"\nscenario = "paper-fig15"\nstarts = "two"\n', r"cases\[0\] \(a\): starts"),
])
def test_a_broken_suite_names_the_file_and_the_entry(tmp_path, body, match):
    f = tmp_path / "broken.toml"
    f.write_text(body)
    with pytest.raises(SuiteError, match=match) as e:
        load_suite(f)
    assert "broken.toml" in str(e.value)


def test_moved_starts_move_every_vessel_one_metre_in_turn():
    from schemas.scenario import Scenario
    from world.world import default_starts

    sc = Scenario.model_validate({
        "grid": {"size_m": [8000.0, 8000.0, 195.0]},
        "vessels": [{"id": "v0", "start_m": [1000.0, 1000.0, 0.0], "heading_deg": 45.0},
                    {"id": "v1", "start_m": [0.0, 8000.0, 0.0], "heading_deg": 10.0},
                    {"id": "v2"}]})  # no start: the fleet's default, moved like the others
    d2, h2 = default_starts(sc)[2]
    assert moved_starts(sc, 0) is sc
    expect = {1: (1.0, 0.0), 2: (0.0, 1.0), 3: (-1.0, 0.0), 4: (0.0, -1.0)}
    for k, (dx, dy) in expect.items():
        m = moved_starts(sc, k)
        assert m.vessels[0].start_m == (1000.0 + dx, 1000.0 + dy, 0.0) and m.vessels[0].heading_deg == 45.0
        # on the area's corner (0, 8000): a move outside is held at the edge
        assert m.vessels[1].start_m == (max(0.0 + dx, 0.0), min(8000.0 + dy, 8000.0), 0.0)
        assert m.vessels[2].start_m == pytest.approx((d2[0] + dx, d2[1] + dy, d2[2]))
        assert m.vessels[2].heading_deg == pytest.approx(h2)
    assert sc.vessels[0].start_m == (1000.0, 1000.0, 0.0)  # the original is left as it was


def test_paired_ratios_and_medians_over_seeds_and_starts_on_known_numbers():
    from services.bench.suite import Suite

    case = Case("A", scenario="paper-fig15", seeds=[0], starts=3)
    variants = {"org": Variant("org", "org"), "x": Variant("x", "org", {"org.num_objects": 5}),
                "lawnmower": Variant("lawnmower", "lawnmower")}
    suite = Suite("known", "", [case], variants, [50])
    cd = case.to_dict()
    results = [{"kind": "bound", "case": cd, "bound": {"t90": 50}}]
    for planner, ts in (("org", [100, 110, 120]), ("x", [90, 110, 132]), ("lawnmower", [80, 80, 100])):
        for k, t in enumerate(ts):
            results.append({"kind": "run", "case": cd, "planner": planner, "record": dict(_rec(0, t), start=k)})
    res = summarise(suite, results)
    c = res["cases"][0]
    assert c["t90"] == {"org": 110, "x": 110, "lawnmower": 80} and c["starts"] == 3
    # run by run: x/org = 0.9, 1.0, 1.1; lawnmower/org = 0.8, 80/110, 100/120
    for name, ratios in (("x/org", [0.9, 1.0, 1.1]), ("lawnmower/org", [0.8, 80 / 110, 100 / 120])):
        logs = [math.log(r) for r in ratios]
        mean = sum(logs) / 3
        sd = math.sqrt(sum((v - mean) ** 2 for v in logs) / 2)
        pr = res["paired"][name]
        assert pr["runs"] == 3 and pr["cases"] == 1
        assert pr["geomean"] == pytest.approx(math.exp(mean)) and pr["se_log"] == pytest.approx(sd / math.sqrt(3))
    assert res["paired"]["x/org"]["geomean"] == pytest.approx((0.9 * 1.0 * 1.1) ** (1 / 3))
    assert "org/org" not in res["paired"]


def test_a_tiny_suite_with_moved_starts_runs_each_start(tmp_path):
    f = _tiny_suite(tmp_path)
    f.write_text(f.read_text().replace("seeds = [0]", "seeds = [0, 1]\nstarts = 3"))
    res = run_suite(load_suite(f), tmp_path / "out", jobs=2, progress=False, keep_runs=True)
    assert res["job_count"] == 1 + 2 * 3 + 3  # the bound, the ORG per seed and start, the lawnmower per start
    runs = res["cases"][0]["runs"]
    assert sorted((r["seed"], r["start"]) for r in runs["org"]) == [(s, k) for s in (0, 1) for k in range(3)]
    assert len(runs["lawnmower"]) == 6  # one run per start stands for both seeds
    sc = json.loads((tmp_path / "out" / "runs" / "tiny" / "org-s1-m2" / "scenario.json").read_text())
    assert sc["vessels"][0]["start_m"] == [1000.0, 1001.0, 0.0]
    assert res["paired"]["lawnmower/org"]["runs"] == 6
    assert "x starts" in (tmp_path / "out" / "suite.txt").read_text()
