"""`orgsearch bench --system --vessels ... [--grid N]`: the areas scaled to the fleet,
worked out by hand, and the refusals of bad fleet lists (no run is started)."""

import subprocess
import sys

import pytest

from services.bench.system import scaled_scenario, scaled_side_km


@pytest.mark.parametrize("k, side", [(1, 16.0), (4, 16.0), (8, 23.0), (32, 46.0), (64, 64.0)])
def test_the_area_grows_with_the_fleet(k, side):
    # 16 sqrt(k / 4) km, rounded up to whole 1 km cells, never below the paper's 16 km:
    # 8 -> 22.63 -> 23, 32 -> 45.25 -> 46, 64 -> 64
    assert scaled_side_km(k) == side
    sc = scaled_scenario("paper-fig15", k)
    assert sc.grid.size_m[:2] == (side * 1000.0, side * 1000.0) and len(sc.vessels) == k
    assert sc.grid.cell_m == (1000.0, 1000.0)


def test_a_grid_of_n_columns_for_every_fleet():
    sc = scaled_scenario("paper-fig15", 3, grid=256)
    assert sc.grid.size_m[:2] == (256000.0, 256000.0) and len(sc.vessels) == 3
    with pytest.raises(ValueError, match="--grid"):
        scaled_side_km(3, grid=0)


@pytest.mark.parametrize("arg", ["8,x", "0,8", "8,,32"])
def test_a_bad_fleet_list_is_refused_naming_it(arg):
    p = subprocess.run([sys.executable, "-c", "from services.cli import main; raise SystemExit(main())",
                        "bench", "--system", "--vessels", arg], capture_output=True, text=True, timeout=60)
    assert p.returncode == 2 and "--vessels" in p.stderr and repr(arg) in p.stderr


def test_the_alternates_cpu_is_summed_from_the_speculation_log(tmp_path):
    import json

    from services.bench.system import alternates_cpu

    log = tmp_path / "speculation.jsonl"
    rows = [{"iteration": 5, "alternates_cpu_s": [0.25, 0.5, 0.125]}, {"iteration": 5, "skipped": "no new experiment"},
            {"iteration": 10, "alternates_cpu_s": [1.0]}]
    log.write_text("".join(json.dumps(r) + "\n" for r in rows))
    assert alternates_cpu(log) == {"alternates": 4, "cpu_s": 1.875}
    assert alternates_cpu(tmp_path / "none.jsonl") == {"alternates": 0, "cpu_s": 0.0}


def test_a_speculation_logs_each_alternates_cpu():
    """speculate's entry: one CPU figure per alternate (the unchanged ORG first), each the
    alternate's own process time, so positive and at most its wall time on every core
    (not a running total)."""
    import os

    from org_agent.factory import make_org
    from org_agent.speculation import in_process_runner, speculate
    from world.scenarios import load_scenario
    from world.sonar import build_sonar
    from world.world import World

    sc = load_scenario("paper-fig15")
    table = build_sonar(sc)
    w = World(sc, table)
    org = make_org(sc, w, "v0")
    for _ in range(5):
        st = w.step({"v0": org.decide(w.sense("v0")).move})
        org.observe(st["v0"])
    runs = []

    def runner(jobs):
        runs.extend(in_process_runner(sc, table)(jobs))
        return runs[-len(jobs):]

    entry = speculate(org, w.snapshot(), "map", runner)
    cpu = entry["alternates_cpu_s"]
    assert len(cpu) == len(entry["scores"]) == len(runs) == 3
    assert all(0.0 < c <= (os.cpu_count() or 1) * r.wall_s + 0.01 for c, r in zip(cpu, runs))
