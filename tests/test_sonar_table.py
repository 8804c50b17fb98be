"""The CASS table layout: export and import, the listing's indexing, broken files."""

from __future__ import annotations

import json

import numpy as np
import pytest

from schemas.scenario import Scenario
from world.sonar import SETable, build_sonar
from world.sonar.analytic import AnalyticSonar
from world.sonar.cass import TableError, read_table, write_table

AXES = ("platform_x", "platform_y", "sonar_depths", "azimuths_deg", "ranges", "depths", "se")


def _equal(a: SETable, b: SETable) -> bool:
    return all(np.array_equal(getattr(a, k), getattr(b, k)) for k in AXES)


@pytest.mark.parametrize("spacing", [4000.0, 5000.0, 3000.0])
def test_export_import_of_the_analytic_table_is_exact(tmp_path, spacing):
    sc = Scenario.model_validate({"sonar": {"platform_spacing_m": spacing}})
    table = AnalyticSonar().table(sc)
    path = write_table(table, tmp_path / "se.cass")
    back = read_table(path)  # the header carries the grid: no scenario needed
    assert _equal(table, back)
    assert back.source == "table"


def test_export_has_the_seeds_row_layout(tmp_path):
    table = AnalyticSonar().table(Scenario())
    lines = write_table(table, tmp_path / "se.cass").read_text().splitlines()
    rows = [ln.split() for ln in lines if not ln.startswith("#")]
    # Appendix C: 448 lines of 395 numbers for 4 x 4 positions, 7 depths, 4 azimuths; ours has 8 depths
    assert len(rows) == 4 * 4 * 8 * 4 and {len(r) for r in rows} == {5 + 30 * 13}
    keys = [tuple(float(v) for v in r[1:5]) for r in rows]
    assert keys == sorted(keys)  # sorted by x, y, source depth, azimuth
    assert keys[0] == (2.0, 2.0, 10.0, 0.0) and keys[-1] == (14.0, 14.0, 150.0, 270.0)
    assert {r[0] for r in rows} == {"0"}


def test_values_are_depth_major_as_the_listing_indexes_them(tmp_path):
    # value number (depth - 1) * n_ranges + range after the 5 keys; here SE = 10 * depth + range
    nr, nd = 3, 2
    values = [10 * d + r for d in (1, 2) for r in (1, 2, 3)]
    text = ["# ranges_m: 500 1000 1500", "# depths_m: 20 40"]
    for az in (0, 90, 180, 270):
        text.append(" ".join(str(v) for v in [0, 2, 6, 50, az] + values))
    path = tmp_path / "t.cass"
    path.write_text("\n".join(text) + "\n")
    t = read_table(path)
    assert t.se.shape == (1, 1, 1, 4, nr, nd)
    assert t.platform_x.tolist() == [2000.0] and t.platform_y.tolist() == [6000.0]
    for r in range(nr):
        for d in range(nd):
            assert t.se[0, 0, 0, 1, r, d] == 10 * (d + 1) + (r + 1)
    assert t.ranges.tolist() == [500.0, 1000.0, 1500.0] and t.depths.tolist() == [20.0, 40.0]


def test_rows_in_any_order_and_no_header_takes_the_scenarios_grid(tmp_path):
    sc = Scenario.model_validate({"sonar": {"range_step_m": 1000.0, "n_ranges": 2, "depth_step_m": 50.0,
                                            "n_depths": 1}})
    rows = [f"0 {x} 2 30 {az} {x + az / 1000} {x + az / 1000 + 0.5}" for x in (6, 2) for az in (270, 0, 180, 90)]
    path = tmp_path / "t.cass"
    path.write_text("\n".join(rows) + "\n")
    t = read_table(path, sc)
    assert t.ranges.tolist() == [500.0, 1500.0] and t.depths.tolist() == [50.0]
    assert t.platform_x.tolist() == [2000.0, 6000.0]
    assert t.se[1, 0, 0, 3, :, 0].tolist() == [6.27, 6.77]
    with pytest.raises(TableError, match="no '# ranges_m:' header"):
        read_table(path)


def test_table_model_reads_through_build_sonar(tmp_path):
    table = AnalyticSonar().table(Scenario())
    path = write_table(table, tmp_path / "se.cass")
    sc = Scenario.model_validate({"sonar": {"model": "table", "table_path": str(path)}})
    assert _equal(build_sonar(sc), table)


GOOD = ["# ranges_m: 500 1000", "# depths_m: 30"] + [f"0 2 2 50 {az} 1.5 -2.5" for az in (0, 90, 180, 270)]


@pytest.mark.parametrize("line,replacement,reason", [
    (4, "0 2 2 50 90 1.5", "row has 6 numbers, expected 7"),
    (5, "0 2 2 50 180 1.5 -2.5 7", "row has 8 numbers, expected 7"),
    (6, "0 2 2 50 270 1.5 abc", "'abc' (number 7) is not a number"),
    (3, "0 2 2 50 0 nan -2.5", "'nan' (number 6) is not finite"),
    (4, "0 2 2 50 90 1.5 inf", "'inf' (number 7) is not finite"),
    (5, "0 2 2 50 0 1.5 -2.5", "duplicate row for x 2 km, y 2 km, source depth 50 m, azimuth 0 deg (first on line 3)"),
    (4, "1 2 2 50 90 1.5 -2.5", "simulation version is 1"),
    (6, "0 2 2 50 300 1.5 -2.5", "not evenly spaced"),
    (1, "# ranges_m: 500 1000 x", "'x' (number 3) is not a number"),
    (1, "# ranges_m: 500 1000 2000", "evenly spaced"),
    (2, "# depths_m: 30 20", "strictly increasing"),
])
def test_a_broken_table_names_file_line_and_reason(tmp_path, line, replacement, reason):
    text = list(GOOD)
    text[line - 1] = replacement
    path = tmp_path / "broken.cass"
    path.write_text("\n".join(text) + "\n")
    with pytest.raises(TableError) as err:
        read_table(path)
    assert isinstance(err.value, ValueError)
    assert str(err.value).startswith(f"{path}:{line}: ")
    assert reason in str(err.value)
    assert err.value.line == line


def test_a_missing_combination_is_named_where_it_belongs(tmp_path):
    # two positions x 4 azimuths; the row for x 6 km, azimuth 90 is missing
    rows = GOOD[:2] + [f"0 {x} 2 50 {az} 1.5 -2.5" for x in (2, 6) for az in (0, 90, 180, 270)]
    del rows[2 + 5]
    path = tmp_path / "gap.cass"
    path.write_text("\n".join(rows) + "\n")
    with pytest.raises(TableError) as err:
        read_table(path)
    msg = str(err.value)
    assert msg.startswith(f"{path}:8: missing row for x 6 km, y 2 km, source depth 50 m, azimuth 90 deg")
    assert "7 of 8 combinations" in msg


def test_an_empty_or_unreadable_table(tmp_path):
    path = tmp_path / "empty.cass"
    path.write_text("# ranges_m: 500 1000\n\n")
    with pytest.raises(TableError, match=r"empty\.cass:2: no data rows"):
        read_table(path)
    with pytest.raises(TableError, match="cannot read"):
        read_table(tmp_path / "absent.cass")


def test_cli_export_writes_a_readable_table(tmp_path, capsys):
    from services.cli.sonar import main

    out = tmp_path / "fig15.cass"
    assert main(["sonar", "export", "--scenario", "paper-fig15", "--out", str(out)]) == 0
    assert "512 rows of 5 + 30 x 13 numbers" in capsys.readouterr().out
    assert _equal(read_table(out), AnalyticSonar().table(Scenario()))


def test_cli_generate_summary_and_errors(tmp_path, capsys):
    from services.cli.sonar import main

    assert main(["sonar", "generate", "--scenario", "paper-fig15", "--no-plots", "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["model"] == "analytic" and summary["shape"] == [4, 4, 8, 4, 30, 13]
    # analytic SE at 3 km (between the 2750 and 3250 m cells, linear in range):
    # SL 220 - 2 TL - (NL 80 - DI 20) - DT 12, TL = 20 log r + Thorp; at most 2 x 4 dB less
    # across the layer and 2 x 1.5 dB less in the shallowest water
    f2 = 3.5 ** 2
    thorp = 0.11 * f2 / (1 + f2) + 44 * f2 / (4100 + f2) + 2.75e-4 * f2 + 0.003
    best = 220 - 20 * np.log10(2750 * 3250) - 2 * thorp * 3.0 - 72
    se3 = summary["se"]["3km"]
    assert best - 3.0 <= se3["max"] <= best + 1e-9
    assert best - 3.0 - 8.0 <= se3["min"] < se3["mean"] < se3["max"]
    assert main(["sonar", "generate", "--scenario", "no-such-scenario"]) == 2
    assert "no scenario named" in capsys.readouterr().err


def _analytic_se_by_hand(sc: Scenario, x: float, y: float, zs: float, az_deg: float, r: float, zt: float) -> float:
    """The analytic model's SE at one table entry, from its docstring's equations."""
    s, (sx, sy, _) = sc.sonar, sc.grid.size_m
    f2 = (s.frequency_hz / 1000.0) ** 2
    thorp = 0.11 * f2 / (1 + f2) + 44 * f2 / (4100 + f2) + 2.75e-4 * f2 + 0.003
    a = np.deg2rad(az_deg)  # counter-clockwise from north: (east, north) = (-sin, cos)
    mx, my = min(max(x - np.sin(a) * r / 2, 0), sx), min(max(y + np.cos(a) * r / 2, 0), sy)
    mld = s.mixed_layer_m + s.mixed_layer_variation_m * np.sin(2 * np.pi * mx / sx) * np.cos(np.pi * my / sy)
    tl = 20 * np.log10(r) + thorp * r / 1000.0
    if (zs < mld) != (zt < mld):
        tl += 4.0 * min(1.0, r / 2000.0)
    wd = s.water_depth_m + s.water_depth_variation_m * np.cos(np.pi * mx / sx + 0.7) * np.sin(np.pi * my / sy + 0.3)
    deepest = s.water_depth_m + s.water_depth_variation_m
    tl += 0.5 * min(max((deepest - wd) / (2 * s.water_depth_variation_m), 0.0), 1.0) * r / 1000.0
    nl = s.noise_spectrum_level_db + 10 * np.log10(s.bandwidth_hz)
    return s.source_level_db - 2 * tl - (nl - s.directivity_index_db) - s.detection_threshold_db


def test_the_analytic_table_built_slice_by_slice_holds_the_equations_everywhere(monkeypatch):
    """The table is computed a few platform rows at a time (its temporaries stay small on a
    big area): with one row per slice, entries in the first, a middle and the last slice,
    above and below the layer, equal the sonar equation worked out at that entry."""
    import world.sonar.analytic as analytic

    sc = Scenario.model_validate({"grid": {"size_m": [24000.0, 20000.0, 195.0]}})
    monkeypatch.setattr(analytic, "_SLICE_VALUES", 1)  # every platform row its own slice
    t = AnalyticSonar().table(sc)
    assert t.se.shape[:2] == (6, 5)
    rng = np.random.default_rng(3)
    for i in (0, 2, 5):
        for _ in range(6):
            j, k, a, m, d = (int(rng.integers(n)) for n in t.se.shape[1:])
            want = _analytic_se_by_hand(sc, t.platform_x[i], t.platform_y[j], t.sonar_depths[k],
                                        t.azimuths_deg[a], t.ranges[m], t.depths[d])
            assert t.se[i, j, k, a, m, d] == pytest.approx(want, abs=1e-9), (i, j, k, a, m, d)
    monkeypatch.setattr(analytic, "_SLICE_VALUES", 10**9)  # the whole table in one slice
    assert np.array_equal(AnalyticSonar().table(sc).se, t.se)
    # the axes the entries stand for: range cells of 500 m by their centres (250 ... 14,750 m),
    # the text's 13 target depths every 15 m (15 ... 195 m), platforms every 4 km centred
    assert t.ranges[0] == 250.0 and t.ranges[-1] == 14750.0 and np.all(np.diff(t.ranges) == 500.0)
    assert t.depths[0] == 15.0 and t.depths[-1] == 195.0 and len(t.depths) == 13
    assert list(t.platform_x) == [2000.0, 6000.0, 10000.0, 14000.0, 18000.0, 22000.0]
    assert list(t.platform_y) == [2000.0, 6000.0, 10000.0, 14000.0, 18000.0]


@pytest.mark.parametrize("contiguous", [True, False])
def test_column_gather_is_each_platform_s_lookup(contiguous):
    """Several platforms' water columns in one go: the bins found once per column
    (``column_bins``), then any subset of the columns gathered at the target depths
    (``gather_columns``) gives, element by element, each platform's own lookup of those
    targets. Over a table whose every entry differs, columns at arbitrary bearings and
    ranges (also beyond the table's, clipped), a platform with no columns; also when the
    SE array has no flat view (a transposed copy read back)."""
    rng = np.random.default_rng(3)
    shape = (3, 4, 2, 36, 12, 5)
    se = rng.normal(0.0, 20.0, shape)
    if not contiguous:
        se = np.ascontiguousarray(se.transpose(5, 4, 3, 2, 1, 0)).transpose(5, 4, 3, 2, 1, 0)
        assert not se.flags.c_contiguous
    table = SETable(platform_x=np.array([1000.0, 3000.0, 5000.0]), platform_y=np.array([500.0, 1500.0, 2500.0, 3500.0]),
                    sonar_depths=np.array([10.0, 60.0]), azimuths_deg=np.arange(0.0, 360.0, 10.0),
                    ranges=np.linspace(0.0, 11000.0, 12), depths=np.array([15.0, 45.0, 75.0, 105.0, 135.0]), se=se)
    platforms = [(900.0, 3600.0, 0.0), (4100.0, 1400.0, 55.0), (2999.0, 2001.0, 34.0), (5000.0, 0.0, 200.0)]
    runs = [7, 0, 11, 5]
    n = sum(runs)
    cb, cd = rng.uniform(-180.0, 180.0, n), rng.uniform(-100.0, 13000.0, n)
    levels = np.array([4, 0, 2])
    flat, w1, w = table.column_bins([p[0] for p in platforms], [p[1] for p in platforms], [p[2] for p in platforms],
                                    runs, cb, cd)
    assert flat.shape == w1.shape == w.shape == (n,)
    platform_of = np.repeat(np.arange(len(platforms)), runs)
    for keep in (np.ones(n, dtype=bool), rng.random(n) < 0.6):
        got = table.gather_columns(flat[keep], w1[keep], w[keep], levels)
        want = np.array([table.lookup(*platforms[k], np.full(3, b), np.full(3, r), levels)
                         for k, b, r in zip(platform_of[keep], cb[keep], cd[keep])]).reshape(-1, 3)
        assert got.shape == (int(keep.sum()), 3) and got.tobytes() == want.tobytes()
    # one platform alone (a speculation alternate's world)
    f1, a1, b1 = table.column_bins([platforms[2][0]], [platforms[2][1]], [platforms[2][2]], [4], cb[:4], cd[:4])
    want = np.array([table.lookup(*platforms[2], np.full(3, b), np.full(3, r), levels) for b, r in zip(cb[:4], cd[:4])])
    assert table.gather_columns(f1, a1, b1, levels).tobytes() == want.tobytes()
