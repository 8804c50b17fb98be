"""orgsearch scenario random: valid, varied, deterministic scenarios."""

import numpy as np
import pytest

from world.scenario_random import random_scenario, to_toml, write_scenario
from world.scenarios import load_scenario
from world.world import World

SEEDS = range(12)


@pytest.mark.parametrize("seed", SEEDS)
def test_random_scenario_meets_the_brief(seed):
    sc = random_scenario(seed)
    sx, sy, _ = sc.grid.size_m
    assert 8000 <= sx <= 40000 and 8000 <= sy <= 40000
    assert len(sc.grid.depths_m) in (4, 13)
    assert 1 <= len(sc.grid.hotspots) <= 4
    assert len(sc.grid.false_targets) >= 1
    assert 1 <= len(sc.vessels) <= 4
    for v in sc.vessels:
        assert 0 < v.start_m[0] < sx and 0 < v.start_m[1] < sy
    assert sc.run.seed == seed


def test_random_prior_is_not_uniform_and_the_world_builds():
    sc = random_scenario(2)
    w = World(sc)
    assert w.prior.max() > w.prior.min() + 0.2  # hot spots
    assert w.rxss.sum() == len(sc.grid.false_targets)
    assert w.prior.shape == (sc.grid.shape[0] * sc.grid.shape[1] * sc.grid.shape[2],)


def test_random_scenarios_are_deterministic_and_varied():
    assert random_scenario(5).model_dump() == random_scenario(5).model_dump()
    dumps = [random_scenario(s).model_dump() for s in range(30)]
    assert len({str(d) for d in dumps}) == 30
    assert {len(d["grid"]["depths_m"]) for d in dumps} == {4, 13}
    assert {len(d["vessels"]) for d in dumps} == {1, 2, 3, 4}


@pytest.mark.parametrize("suffix", [".toml", ".json"])
def test_written_file_loads_back(tmp_path, suffix):
    sc = random_scenario(3)
    p = write_scenario(sc, tmp_path / f"r3{suffix}")
    assert load_scenario(p).model_dump() == sc.model_dump()


def test_toml_writer_tables_and_arrays():
    import tomllib

    d = {"name": "x", "grid": {"size_m": [1.0, 2.0], "hotspots": [{"x_m": 1.0}, {"x_m": 2.0}]},
         "vessels": [{"id": "v0", "start_m": [1.0, 2.0, 0.0]}], "flag": True, "skip": None}
    assert tomllib.loads(to_toml(d)) == {k: v for k, v in d.items() if v is not None}


def test_cli_scenario_random(tmp_path, capsys):
    from services.cli import main

    out = tmp_path / "s.toml"
    assert main(["scenario", "random", "--seed", "7", "--out", str(out)]) == 0
    assert "random scenario (seed 7)" in capsys.readouterr().out
    assert load_scenario(out).name == "random-7"
