"""The claims of a shared map (World._claimed): each vessel's predicted next ping
computed once per state and kept, the fleet's pings summed by cell once per fleet state
(world.claims, odds form). Against the straightforward computation (every other vessel's
filter_move + ping_pd + bisection and the Appendix B update one after the other, every
time): equal to rounding (1e-12), and bit for bit on every cell no other ping reaches,
over steps with moves, restores and a fleet on a scaled area (issue 11)."""

import numpy as np
import pytest

from services.bench.system import scaled_scenario
from world.bayes import bayes_no_detection
from world.claims import FleetPings
from world.physics import Move, coast, filter_move
from world.world import World


def _claimed_straight(w: World, vid: str, idx: np.ndarray, prob: np.ndarray) -> np.ndarray:
    """World._claimed as it was before the cache: no reuse, no skipping."""
    out = np.array(prob, dtype=float)
    if idx.size == 0:
        return out
    for oid in sorted(w.active):
        if oid == vid:
            continue
        st = w.vessels[oid]
        nxt = filter_move(st, coast(st), w.step_m, w.inertia, w.grid.size, w.table.sonar_depths)
        cells, pd = w.ping_pd(nxt)
        at = np.minimum(np.searchsorted(idx, cells), idx.size - 1)
        known = idx[at] == cells
        k = at[known]
        out[k] = bayes_no_detection(out[k], pd[known], w.pfa)
    return out


def _check(w: World, vid: str, stim) -> int:
    before = w.p_global[stim.idx]
    expect = _claimed_straight(w, vid, stim.idx, before.copy())
    assert stim.prob.dtype == expect.dtype
    np.testing.assert_allclose(stim.prob, expect, rtol=1e-12, atol=0)
    untouched = expect == before  # the cells no other ping reaches (or leaves as they were)
    assert stim.prob[untouched].tobytes() == before[untouched].tobytes()  # exactly, signs of zeros too
    return int((~untouched).sum())


def _check_all(w: World) -> int:
    return sum(_check(w, vid, w.sense(vid)) for vid in w.vessel_ids)


def _moves(w: World, rng) -> dict:
    out = {}
    for vid in w.vessel_ids:
        if rng.random() < 0.3:
            continue  # coasts
        a = rng.uniform(-np.pi, np.pi)
        out[vid] = Move((float(np.cos(a)) * 700.0, float(np.sin(a)) * 700.0),
                        float(rng.choice(w.table.sonar_depths)))
    return out


@pytest.mark.parametrize("k", [3, 16])
def test_claims_equal_the_straightforward_computation(k):
    sc = scaled_scenario("paper-fig15", k)
    assert sc.sensing.claims
    w = World(sc, sharing="map")
    rng = np.random.default_rng(11)
    touched = _check_all(w)
    snaps = []
    for _ in range(6):
        snaps.append(w.snapshot())
        w.step(_moves(w, rng))
        touched += _check_all(w)
        touched += _check_all(w)  # sensed again: from the kept predictions
    assert touched > 0  # the claims changed the sensed map somewhere
    w.restore(snaps[2])  # other states: predicted anew
    touched = _check_all(w)
    w.step(_moves(w, rng))
    _check_all(w)
    w.reset(5)
    _check_all(w)


def test_a_fleet_with_vessels_out_of_each_others_reach():
    """64 vessels on 64 km: some pairs are out of reach of each other, and what each
    senses is still the straightforward computation's."""
    sc = scaled_scenario("paper-fig15", 64)
    w = World(sc, sharing="map")
    for _ in range(2):
        w.step({})
    far = 0
    reach = w.t_physical + w.t_virtual
    for vid in w.vessel_ids[::9]:
        me = w.vessels[vid].position
        far += sum(1 for o in w.vessel_ids if np.hypot(w.vessels[o].position[0] - me[0],
                                                       w.vessels[o].position[1] - me[1]) > reach + 2000)
    assert far > 0
    touched = sum(_check(w, vid, w.sense(vid)) for vid in w.vessel_ids[::9])
    assert touched > 0


def _bayes(p, pd, pfa):
    return (1 - pd) * p / ((1 - pd) * p + (1 - pfa) * (1 - p))


def test_fleet_pings_by_hand():
    """Three pings, worked out with Appendix B one update after the other: a vessel's own
    ping is left out, a cell only it reaches keeps its value exactly, the order of the
    vessels does not matter, and a Pd of 1 clears a cell (P_ND 0)."""
    pfa = 1e-5
    pings = {"a": (np.array([2, 3, 5]), np.array([0.5, 0.9, 1.0])),
             "b": (np.array([3, 5, 7]), np.array([0.2, 0.4, 0.6])),
             "c": (np.array([5]), np.array([0.3]))}
    idx = np.array([1, 2, 3, 5, 7, 9])
    prob = np.array([0.5, 0.6, 0.7, 0.8, 0.4, 0.3])
    fp = FleetPings(list(pings), list(pings.values()), pfa)
    back = FleetPings(["c", "b", "a"], [pings[v] for v in "cba"], pfa)
    # a senses b's and c's pings: cell 3 (b 0.2), 5 (b 0.4 then c 0.3), 7 (b 0.6)
    want_a = prob.copy()
    want_a[2] = _bayes(0.7, 0.2, pfa)
    want_a[3] = _bayes(_bayes(0.8, 0.4, pfa), 0.3, pfa)
    want_a[4] = _bayes(0.4, 0.6, pfa)
    for f in (fp, back):
        got = f.claimed("a", idx, prob)
        np.testing.assert_allclose(got, want_a, rtol=1e-12, atol=0)
        assert got[[0, 1, 5]].tobytes() == prob[[0, 1, 5]].tobytes()  # 2 is a's alone; 1 and 9 nobody's
    # c senses a's and b's: cell 2 (a 0.5), 3 (a 0.9, b 0.2), 5 (a 1.0: cleared), 7 (b 0.6)
    want_c = prob.copy()
    want_c[1] = _bayes(0.6, 0.5, pfa)
    want_c[2] = _bayes(_bayes(0.7, 0.9, pfa), 0.2, pfa)
    want_c[3] = 0.0
    want_c[4] = _bayes(0.4, 0.6, pfa)
    got_c = fp.claimed("c", idx, prob)
    np.testing.assert_allclose(got_c, want_c, rtol=1e-12, atol=0)
    assert got_c[3] == 0.0  # exactly
    # a vessel without a ping of its own (not active) senses all three
    want_z = want_c.copy()
    got_z = fp.claimed("z", idx, prob)
    np.testing.assert_allclose(got_z, want_z, rtol=1e-12, atol=0)
    assert got_z[3] == 0.0
    assert fp.claimed("a", idx[:0], prob[:0]).size == 0
    assert prob.tolist() == [0.5, 0.6, 0.7, 0.8, 0.4, 0.3]  # the input is not written
    # b senses fewer cells than its ping reaches (7 lies beyond them): a's and c's pings only
    few = np.array([2, 3, 5])
    got_b = fp.claimed("b", few, prob[1:4])
    np.testing.assert_allclose(got_b, [_bayes(0.6, 0.5, pfa), _bayes(0.7, 0.9, pfa), 0.0], rtol=1e-12, atol=0)
    # b senses cells 2 and 3 only, its own 5 and 7 beyond them: a's pings on 2 and 3
    np.testing.assert_allclose(fp.claimed("b", few[:2], prob[1:3]), [_bayes(0.6, 0.5, pfa), _bayes(0.7, 0.9, pfa)],
                               rtol=1e-12, atol=0)
    # a cell certain to hold a target (P_ND 1) stays 1 under pings with Pd < 1
    assert fp.claimed("c", np.array([3, 7]), np.array([1.0, 1.0])).tolist() == [1.0, 1.0]


def test_fleet_pings_strong_and_certain():
    """200 pings of Pd 0.99 on one cell (odds x 1e-400, below the smallest double):
    P_ND 1 stays 1 and 0.5 goes to 0, as update by update; two vessels' pings of Pd 1
    on a cell clear it for each of them (the other's is left)."""
    pfa = 1e-5
    ids = [f"v{i}" for i in range(200)]
    many = FleetPings(ids, [(np.array([0, 1]), np.array([0.99, 0.99]))] * 200, pfa)
    p = np.array([1.0, 0.5])
    for _ in range(199):
        p = _bayes(p, 0.99, pfa)
    got = many.claimed("v7", np.array([0, 1]), np.array([1.0, 0.5]))
    assert got[0] == 1.0 and p[0] == 1.0
    np.testing.assert_allclose(got[1], p[1], rtol=0, atol=1e-300)
    two = FleetPings(["a", "b", "c"], [(np.array([5, 6]), np.array([1.0, 0.2])), (np.array([5]), np.array([1.0])),
                                       (np.array([6]), np.array([0.5]))], pfa)
    for vid in ("a", "b", "c", "z"):
        assert two.claimed(vid, np.array([5]), np.array([0.4])).tolist() == [0.0]
    np.testing.assert_allclose(two.claimed("b", np.array([6]), np.array([0.4])),
                               [_bayes(_bayes(0.4, 0.2, pfa), 0.5, pfa)], rtol=1e-12)


def test_fleet_pings_of_one_cell_and_of_none():
    pfa = 1e-5
    one = FleetPings(["a", "b"], [(np.array([4]), np.array([0.25])), (np.zeros(0, dtype=np.int64), np.zeros(0))],
                     pfa)
    got = one.claimed("b", np.array([3, 4, 6]), np.array([0.3, 0.6, 0.9]))
    np.testing.assert_allclose(got, [0.3, _bayes(0.6, 0.25, pfa), 0.9], rtol=1e-12, atol=0)
    assert one.claimed("a", np.array([4]), np.array([0.6])).tolist() == [0.6]  # its own ping
    none = FleetPings(["a"], [(np.zeros(0, dtype=np.int64), np.zeros(0))], pfa)
    assert none.claimed("b", np.array([1, 2]), np.array([0.2, 0.4])).tolist() == [0.2, 0.4]


def test_pd_table_built_once_equals_a_fresh_one():
    """The table of each (mean, sigma, cap) is built on first use, by hand: SE every
    0.01 dB over +-(10 sigma + |mean|), Pd = min(cap, Phi((SE + mean) / sigma)); later
    models share it. The cache is emptied for the keys first, so the table is built
    here (other tests of this process may have built it already)."""
    import math

    from world import detection
    from world.detection import PdModel

    for key in ((0.0, 6.0, 0.99), (1.0, 5.0, 0.9)):
        detection._TABLES.pop(key, None)
    a, b = PdModel(0.0, 6.0, 0.99), PdModel(0.0, 6.0, 0.99)
    assert a._pd is b._pd and not a._pd.flags.writeable and not a._se.flags.writeable
    lim = 60.0
    se = np.arange(-lim, lim + 0.01, 0.01)
    pd = np.minimum(0.99, 0.5 * (1.0 + np.array([math.erf(v) for v in se / (6.0 * math.sqrt(2.0))])))
    assert a._se.tobytes() == se.tobytes() and a._pd.tobytes() == pd.tobytes()
    c = PdModel(1.0, 5.0, 0.9)
    assert c._pd is not a._pd and c.cap == 0.9 and c._pd.max() == 0.9
    se = np.arange(-51.0, 51.0 + 0.01, 0.01)  # 10 sigma + |mean| either side
    pd = np.minimum(0.9, 0.5 * (1.0 + np.array([math.erf(v) for v in (se + 1.0) / (5.0 * math.sqrt(2.0))])))
    assert c._se.tobytes() == se.tobytes() and c._pd.tobytes() == pd.tobytes()
    # by hand: Pd(-1) = Phi(0) = 0.5, Pd(4) = Phi(1) = 0.841345 (under the cap); far out, the cap and 0
    assert c(-1.0) == pytest.approx(0.5, abs=1e-12) and c(4.0) == pytest.approx(0.841345, abs=1e-6)
    assert c(100.0) == 0.9 and c(-100.0) == pytest.approx(0.0, abs=1e-20)


def test_a_world_built_without_reset_then_restored_is_the_reset_one_restored():
    sc = scaled_scenario("paper-fig15", 8)
    w = World(sc, sharing="map")
    for _ in range(3):
        w.step({})
    snap = w.snapshot()
    a, b = World(sc, w.table, sharing="map"), World(sc, w.table, sharing="map", reset=False)
    assert b.seed == a.seed
    for x in (a, b):
        x.restore(snap)
    for name in ("p_global", "last_ping_global", "sensed", "miss", "pings"):
        assert getattr(a, name).tobytes() == getattr(b, name).tobytes(), name
    assert a.p_view.keys() == b.p_view.keys() and a.vessels == b.vessels and a.active == b.active
    for x in (a, b):
        x.step({})
    for vid in sc.vessels:
        sa, sb = a.sense(vid.id), b.sense(vid.id)
        assert sa.prob.tobytes() == sb.prob.tobytes() and sa.se.tobytes() == sb.se.tobytes()
    assert a.p_global.tobytes() == b.p_global.tobytes()


def test_a_vessel_whose_pings_reach_a_cell_twice_takes_both_out_of_its_claims():
    # pfa 0: a ping of Pd q multiplies a cell's odds by 1 - q. Vessel a's pings of two steps
    # reach cell 5 twice (Pd 0.5 each), b's reach cells 3 and 5 (0.2, 0.4); P_ND 0.5 (odds 1)
    fp = FleetPings(["a", "b"], [(np.array([5, 5]), np.array([0.5, 0.5])),
                                 (np.array([3, 5]), np.array([0.2, 0.4]))], 0.0)
    idx, p = np.array([3, 5]), np.array([0.5, 0.5])
    # b senses a's two pings of cell 5: odds 0.25, P' = 0.2; cell 3 only its own: 0.5
    assert fp.claimed("b", idx, p) == pytest.approx([0.5, 0.2], abs=1e-12)
    # a senses b's: cell 3 odds 0.8 (P' 0.8 / 1.8), cell 5 odds 0.6 (0.6 / 1.6), its own two
    # pings of cell 5 both taken out
    assert fp.claimed("a", idx, p) == pytest.approx([0.8 / 1.8, 0.6 / 1.6], abs=1e-12)
    # the same with the repeat after another cell: a reaches 1, 3, 3 (0.1, 0.5, 0.5), b reaches 3
    fp = FleetPings(["a", "b"], [(np.array([1, 3, 3]), np.array([0.1, 0.5, 0.5])),
                                 (np.array([3]), np.array([0.4]))], 0.0)
    idx = np.array([1, 3])
    assert fp.claimed("a", idx, p) == pytest.approx([0.5, 0.6 / 1.6], abs=1e-12)
    assert fp.claimed("b", idx, p) == pytest.approx([0.9 / 1.9, 0.2], abs=1e-12)
