"""explain (linguistic rules, per-iteration firing strengths) and the HTML report."""

import json
import math

import numpy as np
import pytest

from org_agent.factory import space_for
from org_agent.properties import EXTERNAL, REACTIVE
from org_agent.rules import INSTINCTS, parse_rule, rule_text
from schemas.scenario import Scenario
from services.runs.explain import RuleContext, explain_iteration, explain_rulebase, linguistic, parse_rule_text
from world.world import World

INSTINCT3_WORDS = ("IF P_ND is VERY LARGE AND dTHETA is VERY SMALL AND distance is SMALL "
                   "THEN distance LARGE DECREASE, intent P_ND LARGE DECREASE")


def _scenario(t_phys=3000.0, iterations=6, **extra):
    return Scenario.model_validate({
        "name": "tiny", "grid": {"size_m": [8000.0, 8000.0, 195.0]},
        "sensing": {"t_physical_m": t_phys, "t_virtual_m": 16000.0},
        "run": {"iterations": iterations}, "org": {"instincts": ["instinct3"]},
        "vessels": [{"id": "v0", "start_m": [1000.0, 1000.0, 0.0], "heading_deg": 45.0}], **extra,
    })


@pytest.mark.parametrize("t_phys", [3000.0, 5000.0, 6000.0])
def test_instinct3_reads_as_the_seeds_text(t_phys):
    sc = _scenario(t_phys)
    w = World(sc)
    mo = parse_rule(INSTINCTS["instinct3"], space_for(sc, w.table), EXTERNAL | REACTIVE, origin="instinct")
    text = rule_text(mo)
    assert linguistic(text, RuleContext(json.loads(sc.model_dump_json()))) == INSTINCT3_WORDS


def test_instincts_1_and_2_and_other_words():
    ctx = RuleContext.default()
    assert linguistic("external reactive: IF prob IS 1 THEN ddist IS -1 INTENT dprob IS -1", ctx) == \
        "IF P_ND is VERY LARGE THEN distance LARGE DECREASE, intent P_ND LARGE DECREASE"
    assert linguistic("external reactive: IF prob IS 1 AND dtheta IS 1.8 THEN ddist IS -1 INTENT dprob IS -1",
                      ctx).startswith("IF P_ND is VERY LARGE AND dTHETA is VERY SMALL THEN")
    # speculation's parameter rule: an effect that drives no motor function is an intent
    assert linguistic("internal reactive: IF num_objects IS 7 THEN dprob IS -0.25", ctx) == \
        "IF attention width is 7 stimuli THEN intent P_ND SMALL DECREASE"
    assert linguistic("external reactive: IF prob IS 0.5 AND dist IS 12000 THEN ddist IS 0.5", ctx) == \
        "IF P_ND is MEDIUM AND distance is LARGE THEN distance MEDIUM INCREASE"
    r = parse_rule_text("external longterm: IF prob IS 0.7 AND pos IS 7500,7500,-30 AND dist IS 6718.63")
    assert r["effects"] == [] and r["intents"] == []
    assert linguistic("external longterm: IF prob IS 0.7 AND pos IS 7500,7500,-30", ctx).startswith("REMEMBER")


@pytest.fixture(scope="module")
def org_run(tmp_path_factory):
    from services.runs.local import run_local

    out = tmp_path_factory.mktemp("run") / "org"
    run_local(_scenario(3000.0, iterations=8), out, plots=True)
    return out


def test_explain_rulebase_shows_the_instinct_with_origin_and_merges(org_run):
    text = explain_rulebase(org_run)
    assert INSTINCT3_WORDS in text
    block = text[text.index(INSTINCT3_WORDS):]
    assert "origin instinct [instinct3]; merges 0" in block
    rb = json.loads((org_run / "rulebase.json").read_text())["v0"]
    assert any(r["origin"] == "constraint" for r in rb) == ("constraint learning" in text)


def _instinct3_strength(prob, dist, dtheta, t_phys, t_virt):
    # Appendix A, Eq. 2 by hand: condition prob = 1, dist = T_physical, dtheta = 1.8 deg;
    # sigma 5 for PROB, 20 otherwise; r = max(|hi - v|, |lo - v|); all three properties
    # are common, so p_j = 1.
    r_p, r_d, r_t = 1.0, max(t_virt - t_phys, t_phys), max(180.0 - 1.8, 1.8)
    return (math.exp(-5 * ((prob - 1.0) / r_p) ** 2) * math.exp(-20 * ((dist - t_phys) / r_d) ** 2)
            * math.exp(-20 * ((dtheta - 1.8) / r_t) ** 2))


def test_explain_iteration_reports_the_winners_and_the_firing_strengths(org_run):
    rows = [json.loads(l) for l in (org_run / "decisions.jsonl").read_text().splitlines()]
    d = next(r for r in rows if r["iteration"] == 3)
    rb = json.loads((org_run / "rulebase.json").read_text())["v0"]
    inst = next(r for r in rb if r["origin"] == "instinct")
    j = d["rules"].index(inst["cluster"])
    for k, s in enumerate(d["stimuli"]):
        assert s["cell"] == d["winners"][k]
        # PROB as the ORG sensed it: P_ND relative to the most probable it knows (relative_prob)
        assert s["prob_sensed"] == pytest.approx(min(s["prob"] * d["prob_scale"], 1.0), abs=2e-6)
        x, y, _ = s["pos"]  # EDGE: the distance from the nearest edge of the 8 x 8 km area
        assert s["edge"] == pytest.approx(min(x, 8000.0 - x, y, 8000.0 - y), abs=1e-3)
        assert d["strengths"][k][j] == pytest.approx(_instinct3_strength(s["prob_sensed"], s["dist"], s["dtheta"], 3000.0,
                                                                         16000.0), abs=2e-6)
    text = explain_iteration(org_run, 3, "v0")
    assert "iteration 3, vessel v0" in text
    assert f"#{inst['cluster']} (instinct" in text
    assert INSTINCT3_WORDS in text
    col = [d["strengths"][k][j] for k in range(len(d["winners"]))]
    assert f"max {max(col):.3g}" in text
    assert text.count("rules firing:") == len(d["winners"])
    assert f"{d['stimuli'][0]['edge'] / 1000:.1f} km from the edge" in text
    traj = [json.loads(l) for l in (org_run / "trajectory.jsonl").read_text().splitlines()]
    depth = next(r for r in traj if r["iteration"] == 3 and r["vessel"] == "v0")["sonar_depth_m"]
    assert f"sonar at {depth:.0f} m" in text.splitlines()[0]


def test_explain_cli(org_run, capsys):
    from services.cli import main

    assert main(["explain", str(org_run)]) == 0
    assert INSTINCT3_WORDS in capsys.readouterr().out
    assert main(["explain", str(org_run), "--iteration", "2", "--vessel", "v0"]) == 0
    assert "winning stimuli" in capsys.readouterr().out
    assert main(["explain", str(org_run), "--iteration", "999"]) == 2
    assert main(["explain", str(org_run), "--iteration", "1", "--vessel", "nope"]) == 2


def test_report_is_one_self_contained_page(org_run, capsys):
    from services.cli import main

    assert main(["report", str(org_run)]) == 0
    page = (org_run / "report.html").read_text()
    assert page.startswith("<!DOCTYPE html>")
    assert page.count("data:image/png;base64,") == len(list((org_run / "plots").glob("*.png"))) >= 4
    for bad in ("http://", "https://", "<script", "<link", "src=\"/", "src='/"):
        assert bad not in page
    assert INSTINCT3_WORDS in page
    assert "t90" in page and "mean_p_final" in page


def test_a_decision_that_changes_the_sonar_depth_says_so(org_run):
    from services.runs.explain import explain_decision

    d = next(json.loads(l) for l in (org_run / "decisions.jsonl").read_text().splitlines()
             if json.loads(l)["iteration"] == 3)
    traj = {r["iteration"]: r for r in map(json.loads, (org_run / "trajectory.jsonl").read_text().splitlines())}
    before = {**traj[3], "position": [7440.0, 2680.0, 0.0], "heading_deg": 111.0, "sonar_depth_m": 10.0}
    ctx = RuleContext({})
    head = explain_decision(d, ctx, {}, before=before, after={**traj[4], "sonar_depth_m": 90.0})[0]
    assert head.startswith("iteration 3, vessel v0 at (7.44 km, 2.68 km) heading 111 deg, sonar at 10 m (to 90 m):")
    same = explain_decision(d, ctx, {}, before=before, after={**traj[4], "sonar_depth_m": 10.0})[0]
    assert "sonar at 10 m:" in same and "(to" not in same
