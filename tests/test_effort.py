"""Where the vessel time goes (world.measures.sweep_effort, services.runs.effort): the
classes worked out by hand on a strip of columns, and a recorded run against a plain loop
over the definition."""

import json
import math

import numpy as np
import pytest

from world.measures import EFFORT_CLASSES, sweep_effort


def _strip(n):
    """(n, 2) centres of a row of 1 km columns along x at y 0.5 km."""
    return np.stack([(np.arange(n) + 0.5) * 1000.0, np.full(n, 500.0)], axis=1)


def test_each_class_on_a_strip_worked_by_hand():
    """Ten 1 km columns in a row; T_physical 1 km, the fringe 2 km beyond. Columns 6-9
    hold no water (P_ND 0 at iteration 0: swept from the start), 0-5 P_ND 0.5.
    - iteration 1, the vessel at x 0.5 km: columns 0 and 1 (0 and 1.0 km off) fall to 0.1,
      at most 0.3 x 0.5: swept now, so *sweeping*;
    - iteration 2 at x 1.5 km: column 2 (1.0 km) falls only to 0.2 (0.4 of its prior):
      unswept water in reach, none swept, *in reach*;
    - iteration 3 at x 0.5 km: the nearest unswept column, 2, lies 2.0 km off, beyond the
      reach and within 3 km: *fringe*;
    - iteration 4 at x 9.5 km: the nearest unswept column, 5, lies 4.0 km off: *transit*.
    Swept columns 4 (iteration 0), 6 (1 on); thirds of 4 iterations: bounds 0, 1, 2, 4, so
    2 / 1, 0 / 1 and 0 / 2 columns per vessel-iteration."""
    p0 = np.array([0.5] * 6 + [0.0] * 4)
    p1 = p0.copy()
    p1[[0, 1]] = 0.1
    p2 = p1.copy()
    p2[2] = 0.2
    col_p = np.array([p0, p1, p2, p2, p2])
    track = np.array([[500.0, 500.0], [1500.0, 500.0], [500.0, 500.0], [9500.0, 500.0]])
    e = sweep_effort(col_p, _strip(10), {"v0": track}, 1000.0, 4)
    assert e["classes"] == {"v0": {"sweeping": 1, "in reach": 1, "fringe": 1, "transit": 1}}
    assert list(e["series"]["v0"]) == [0, 1, 2, 3]
    assert e["share"] == {name: 0.25 for name in EFFORT_CLASSES}
    assert e["thirds"] == [0, 1, 2, 4]
    assert e["swept_per_vessel_iteration"] == [2.0, 0.0, 0.0]
    assert e["share_by_third"] == [{"sweeping": 1.0, "in reach": 0.0, "fringe": 0.0, "transit": 0.0},
                                   {"sweeping": 0.0, "in reach": 1.0, "fringe": 0.0, "transit": 0.0},
                                   {"sweeping": 0.0, "in reach": 0.0, "fringe": 0.5, "transit": 0.5}]
    # up to iteration 2 only: the first two classes, a third of one iteration each
    e2 = sweep_effort(col_p, _strip(10), {"v0": track}, 1000.0, 2)
    assert e2["classes"]["v0"] == {"sweeping": 1, "in reach": 1, "fringe": 0, "transit": 0}
    assert e2["thirds"] == [0, 0, 1, 2] and e2["swept_per_vessel_iteration"] == [None, 2.0, 0.0]
    # a column is swept at exactly 0.3 of its prior (0.15), not above it (0.1501)
    for v, swept in ((0.15, True), (0.1501, False)):
        q = col_p.copy()
        q[2:, 2] = v
        got = sweep_effort(q, _strip(10), {"v0": track}, 1000.0, 2)["series"]["v0"][1]
        assert got == (0 if swept else 1)


def test_two_vessels_reaching_one_column_both_sweep_and_the_rate_is_per_vessel():
    """Two vessels at x 0.5 and 1.5 km in iteration 1, T_physical 1 km: column 1 (1.0 km
    from both) becomes swept, and column 0 (0 and 1.0 km) too, so both are sweeping; two
    columns over two vessel-iterations is 1.0 a vessel-iteration."""
    p0 = np.full(4, 0.5)
    p1 = p0.copy()
    p1[[0, 1]] = 0.0
    e = sweep_effort(np.array([p0, p1]), _strip(4), {"a": [[500.0, 500.0]], "b": [[1500.0, 500.0]]}, 1000.0, 1)
    assert e["classes"]["a"]["sweeping"] == 1 and e["classes"]["b"]["sweeping"] == 1
    assert e["thirds"] == [0, 0, 0, 1] and e["swept_per_vessel_iteration"] == [None, None, 1.0]


def test_bad_inputs_are_named():
    col_p = np.full((3, 4), 0.5)
    with pytest.raises(ValueError, match="until 5"):
        sweep_effort(col_p, _strip(4), {"v0": np.zeros((2, 2))}, 1000.0, 5)
    with pytest.raises(ValueError, match="until 0"):
        sweep_effort(col_p, _strip(4), {"v0": np.zeros((2, 2))}, 1000.0, 0)
    with pytest.raises(ValueError, match="until 3 is not an iteration in 1..2"):  # 3 maps: iterations 0-2
        sweep_effort(col_p, _strip(4), {"v0": np.zeros((3, 2))}, 1000.0, 3)
    with pytest.raises(ValueError, match=r"vessel 'v0' has positions of shape \(1, 2\), needs \(2, 2\) at least"):
        sweep_effort(col_p, _strip(4), {"v0": np.zeros((1, 2))}, 1000.0, 2)
    with pytest.raises(ValueError, match=r"shape \(2, 3\)"):
        sweep_effort(col_p, _strip(4), {"v0": np.zeros((2, 3))}, 1000.0, 2)
    with pytest.raises(ValueError, match=r"shape \(2,\)"):
        sweep_effort(col_p, _strip(4), {"v0": np.zeros(2)}, 1000.0, 2)
    with pytest.raises(ValueError, match="column centres for 4 columns"):
        sweep_effort(col_p, _strip(3), {"v0": np.zeros((2, 2))}, 1000.0, 2)


def test_a_recorded_run_against_a_loop_over_the_definition(replay_run, capsys):
    """The three-vessel paper-fig15 run folder: every vessel-iteration up to t90 classed by
    a plain loop over the columns from view.npz, trajectory.jsonl and the scenario, as the
    module defines the classes; `orgsearch replay` prints the shares and draws the bands."""
    from services.cli.main import main
    from services.runs.effort import run_effort

    summary = json.loads((replay_run / "summary.json").read_text())
    scenario = json.loads((replay_run / "scenario.json").read_text())
    view = np.load(replay_run / "view.npz")
    nx, ny, nz = (int(v) for v in view["shape"])
    p = view["p"].astype(float) / 255.0
    cx, cy = scenario["grid"]["cell_m"][:2]
    reach = scenario["sensing"]["t_physical_m"]
    T90 = summary["t90"]
    assert T90 is not None
    col = [[sum(p[t][(ix * ny + iy) * nz + iz] for iz in range(nz)) / nz for ix in range(nx) for iy in range(ny)]
           for t in range(T90 + 1)]
    swept = [[col[t][c] <= 0.3 * col[0][c] for c in range(nx * ny)] for t in range(T90 + 1)]
    rows = [json.loads(line) for line in (replay_run / "trajectory.jsonl").read_text().splitlines()]
    want = {v: [] for v in summary["vessels"]}
    for r in sorted(rows, key=lambda r: r["iteration"]):
        t = r["iteration"]
        if not 1 <= t <= T90:
            continue
        x, y = r["position"][:2]
        cls = 3
        for c in range(nx * ny):
            ix, iy = divmod(c, ny)
            d = math.hypot(x - (ix + 0.5) * cx, y - (iy + 0.5) * cy)
            if d <= reach and swept[t][c] and not swept[t - 1][c]:
                cls = 0
                break
            if not swept[t - 1][c]:
                cls = min(cls, 1 if d <= reach else 2 if d <= reach + 2000.0 else 3)
        want[r["vessel"]].append(cls)
    e = run_effort(replay_run)
    assert e["until"] == T90
    assert {v: list(s) for v, s in e["series"].items()} == want
    assert sum(sum(c.values()) for c in e["classes"].values()) == 3 * T90
    assert main(["replay", str(replay_run)]) == 0
    out = capsys.readouterr().out
    share = ", ".join(f"{n} {e['share'][n]:.2f}" for n in EFFORT_CLASSES)
    assert f"vessel time up to t90 ({T90}): {share}" in out
    assert (replay_run / "plots" / "effort.png").stat().st_size > 0


def test_the_water_around_a_vessel_is_what_was_unswept_before_the_iteration():
    """Six columns, water (0.5) in column 3 only. In iteration 1 vessel b, on column 3,
    sweeps it; vessel a, at x 0.5 km, has it 3.0 km off: beyond T_physical (1 km) and
    exactly at T_physical + 2 km, so a was at the fringe of unswept water in that
    iteration (after it, nothing is left: judged on the map after the ping, a would be in
    transit)."""
    p0 = np.array([0.0, 0.0, 0.0, 0.5, 0.0, 0.0])
    p1 = np.zeros(6)
    e = sweep_effort(np.array([p0, p1]), _strip(6), {"a": [[500.0, 500.0]], "b": [[3500.0, 500.0]]}, 1000.0, 1)
    assert list(e["series"]["a"]) == [2] and list(e["series"]["b"]) == [0]
    far = sweep_effort(np.array([p0, p1]), _strip(6), {"a": [[499.0, 500.0]], "b": [[3500.0, 500.0]]}, 1000.0, 1)
    assert list(far["series"]["a"]) == [3]  # 3.001 km: transit


def test_the_thirds_of_six_iterations_and_no_vessel():
    """Six iterations: thirds 0-2, 2-4, 4-6. One vessel on column 0 of a 1 km strip of
    eight, T_physical 1 km: it sweeps columns 0-1 at iteration 1 and, moved to x 4.5 km,
    columns 3-5 at iteration 3, then nothing (columns 2, 6 and 7 still hold water, 2 km
    and more off). Swept columns by iteration 0, 2, 2, 5, 5, 5, 5, so 2 / 2, 3 / 2 and
    0 / 2 columns per vessel-iteration in the thirds. With no vessel every share is 0."""
    p = np.full((7, 8), 0.5)
    p[1:, [0, 1]] = 0.0
    p[3:, [3, 4, 5]] = 0.0
    track = np.array([[500.0, 500.0], [500.0, 500.0], [4500.0, 500.0], [4500.0, 500.0], [4500.0, 500.0],
                      [4500.0, 500.0]])
    e = sweep_effort(p, _strip(8), {"v0": track}, 1000.0, 6)
    assert e["thirds"] == [0, 2, 4, 6]
    assert e["swept_per_vessel_iteration"] == [1.0, 1.5, 0.0]
    # 1: columns 0, 1 swept (sweeping); 2: at x 0.5 km column 2 (2 km) unswept: fringe;
    # 3: at x 4.5 km columns 3-5 swept (sweeping); 4-6: columns 2 and 6 lie 2 km off: fringe
    assert list(e["series"]["v0"]) == [0, 2, 0, 2, 2, 2]
    assert e["share_by_third"][1] == {"sweeping": 0.5, "in reach": 0.0, "fringe": 0.5, "transit": 0.0}
    none = sweep_effort(p, _strip(8), {}, 1000.0, 6)
    assert none["share"] == {n: 0.0 for n in EFFORT_CLASSES}
    assert none["share_by_third"] == [{n: 0.0 for n in EFFORT_CLASSES}] * 3
