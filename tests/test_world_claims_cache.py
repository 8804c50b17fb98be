"""The claims of a shared map (World._claimed) with each vessel's predicted next ping
computed once per state and kept, and vessels out of reach skipped: bit for bit the
straightforward computation (every other vessel's filter_move + ping_pd + bisection,
every time), over steps with moves, restores and a fleet on a scaled area (issue 11)."""

import numpy as np
import pytest

from services.bench.system import scaled_scenario
from world.bayes import bayes_no_detection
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


def _check_all(w: World) -> int:
    touched = 0
    for vid in w.vessel_ids:
        stim = w.sense(vid)
        expect = _claimed_straight(w, vid, stim.idx, w.p_global[stim.idx].copy())
        assert stim.prob.dtype == expect.dtype
        np.testing.assert_array_equal(stim.prob, expect)
        assert stim.prob.tobytes() == expect.tobytes()  # bit for bit, signs of zeros too
        touched += int((stim.prob != w.p_global[stim.idx]).sum())
    return touched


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


def test_a_far_vessel_is_skipped_only_when_its_ping_reaches_nothing_sensed():
    """64 vessels on 64 km: some pairs are out of reach of each other; with or without
    the skip, the same map (the straightforward computation never skips)."""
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
    for vid in w.vessel_ids[::9]:
        stim = w.sense(vid)
        expect = _claimed_straight(w, vid, stim.idx, w.p_global[stim.idx].copy())
        assert stim.prob.tobytes() == expect.tobytes()


def test_pd_table_built_once_equals_a_fresh_one():
    import math

    from world.detection import PdModel

    a, b = PdModel(0.0, 6.0, 0.99), PdModel(0.0, 6.0, 0.99)
    assert a._pd is b._pd and not a._pd.flags.writeable
    lim = 60.0
    se = np.arange(-lim, lim + 0.01, 0.01)
    pd = np.minimum(0.99, 0.5 * (1.0 + np.array([math.erf(v) for v in se / (6.0 * math.sqrt(2.0))])))
    assert a._se.tobytes() == se.tobytes() and a._pd.tobytes() == pd.tobytes()
    c = PdModel(1.0, 5.0, 0.9)
    assert c._pd is not a._pd and c.cap == 0.9 and c._pd.max() == 0.9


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
