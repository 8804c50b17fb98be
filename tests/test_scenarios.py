"""Scenario files: the shipped ones load; broken ones name the file and the field."""

import pytest

from world.scenarios import ScenarioError, list_scenarios, load_scenario

PAPER = ["paper-fig8", "paper-fig10", "paper-fig11", "paper-fig13", "paper-fig14", "paper-fig15", "paper-fig16"]


def test_paper_scenarios_are_shipped_with_the_seed_parameters():
    assert set(PAPER) <= set(list_scenarios())
    f8 = load_scenario("paper-fig8")
    assert (f8.sensing.t_physical_m, f8.sensing.t_virtual_m, f8.physics.dt_s) == (5000, 8000, 30)
    assert f8.org.instincts == ["instinct1"]
    f10, f11 = load_scenario("paper-fig10"), load_scenario("paper-fig11")
    assert f10.sensing.t_virtual_m == f11.sensing.t_virtual_m == 14000
    assert (f10.org.instincts, f11.org.instincts, f11.sensing.t_physical_m) == (["instinct2"], ["instinct3"], 3000)
    f13, f14 = load_scenario("paper-fig13"), load_scenario("paper-fig14")
    assert not f13.org.learn_constraints and f14.org.learn_constraints
    f15, f16 = load_scenario("paper-fig15"), load_scenario("paper-fig16")
    assert f15.sensing.t_physical_m == 6000 and f15.vessels[0].start_m == (8000, 800, 0)
    assert f16.vessels[0].start_m == (1000, 1000, 0)


def test_broken_toml_names_the_file(tmp_path):
    p = tmp_path / "bad.toml"
    p.write_text("[grid\nsize_m = 3")
    with pytest.raises(ScenarioError, match="bad.toml: not valid TOML"):
        load_scenario(p)


def test_invalid_field_names_field_and_file(tmp_path):
    p = tmp_path / "area.toml"
    p.write_text("[sensing]\nt_physical_m = -5\n[grid]\nprior = 1.5\n")
    with pytest.raises(ScenarioError) as e:
        load_scenario(p)
    msg = str(e.value)
    assert "area.toml" in msg and "sensing.t_physical_m" in msg and "grid.prior" in msg


def test_unknown_key_and_vessel_outside(tmp_path):
    p = tmp_path / "s.json"
    p.write_text('{"sonar": {"colour": "red"}}')
    with pytest.raises(ScenarioError, match=r"s.json(.|\n)*sonar.colour"):
        load_scenario(p)
    p.write_text('{"vessels": [{"id": "a", "start_m": [99999, 0, 0]}]}')
    with pytest.raises(ScenarioError, match="vessel a starts at .* outside"):
        load_scenario(p)


def test_unknown_name_lists_shipped():
    with pytest.raises(ScenarioError, match="paper-fig15"):
        load_scenario("no-such-scenario")


def test_thirteen_depth_levels_work():
    from world.world import World

    sc = load_scenario("paper-fig15")
    sc.grid.depths_m = [15.0 * k for k in range(1, 14)]
    w = World(sc)
    assert w.grid.n == 16 * 16 * 13 and w.sense("v0").n > 0


def test_cli_names_a_bad_rule_and_its_file(tmp_path, capsys):
    from services.cli import main

    p = tmp_path / "rules.toml"
    p.write_text('[org]\ninstincts = ["instinct3", "IF prob IS large_pos THEN ddist IS enormous"]\n')
    assert main(["run", "--local", "--scenario", str(p), "--out", str(tmp_path / "out"), "--quiet"]) == 2
    err = capsys.readouterr().err
    assert "rules.toml: org.instincts[1]" in err and "'enormous' is not a set" in err
    assert not (tmp_path / "out" / "summary.json").exists()
    assert main(["run", "--local", "--scenario", "paper-fig15", "--agents", "0", "--out", str(tmp_path / "o2")]) == 2


def test_the_readme_example_scenario_is_valid(tmp_path):
    from pathlib import Path

    text = (Path(__file__).resolve().parents[1] / "README.md").read_text()
    start = text.index("```toml") + len("```toml")
    p = tmp_path / "example.toml"
    p.write_text(text[start:text.index("```", start)])
    sc = load_scenario(p)
    assert [v.id for v in sc.vessels] == ["alpha", "bravo"] and sc.grid.hotspots[0].p == 0.95
    assert sc.grid.false_targets == [(3, 4, 0)]
