"""The world's windowed geometry (issue 11): only the columns near a vessel are measured,
and every result equals the whole-grid computation on the same cells, bit for bit.

The references here are worked out over every cell of the grid with numpy (hypot over all
positions and the same radius test), the way the world did before the window."""

from dataclasses import replace

import numpy as np
import pytest

from schemas.scenario import Scenario
from world.bayes import bayes_no_detection
from world.physics import Move, VesselState, coast, filter_move
from world.world import World


def _scenario(size_xy, cell=(1000.0, 1000.0), depths=(30.0, 70.0, 110.0, 150.0), vessels=None,
              t_physical=6000.0, t_virtual=16000.0, false_targets=(), sharing_claims=True) -> Scenario:
    vessels = vessels or [((size_xy[0] / 2, size_xy[1] / 2), 30.0)]
    return Scenario.model_validate({
        "name": "window",
        "grid": {"size_m": [size_xy[0], size_xy[1], 195.0], "cell_m": list(cell), "depths_m": list(depths),
                 "false_targets": [list(f) for f in false_targets]},
        "sensing": {"t_physical_m": t_physical, "t_virtual_m": t_virtual, "claims": sharing_claims},
        "vessels": [{"id": f"v{i}", "start_m": [x, y, 0.0], "heading_deg": h} for i, ((x, y), h) in enumerate(vessels)],
    })


# -- the whole-grid references --------------------------------------------------------
def ref_geometry(world: World, st: VesselState, radius: float, inclusive: bool):
    P = world.positions
    rx = P[:, 0] - st.position[0]
    ry = P[:, 1] - st.position[1]
    dist = np.hypot(rx, ry)
    idx = np.flatnonzero(dist <= radius if inclusive else dist < radius)
    bearing = np.degrees(np.arctan2(ry[idx], rx[idx]))
    dtheta = np.abs(np.mod(bearing - st.heading_deg + 180.0, 360.0) - 180.0)
    return idx, dist[idx], bearing, dtheta


def ref_ping_pd(world: World, st: VesselState):
    idx, dist, bearing, dtheta = ref_geometry(world, st, world.t_physical, inclusive=False)
    pd = world.pd_model(world._se(st, bearing, dist, dtheta, idx))
    pd[world.rxss[idx]] = 0.0
    return idx, pd


def ref_sensed(world: World) -> np.ndarray:
    mask = np.zeros(world.grid.n, dtype=bool)
    P = world.positions
    for vid in world.active:
        p = world.vessels[vid].position
        mask |= np.hypot(P[:, 0] - p[0], P[:, 1] - p[1]) <= world.t_virtual
    return mask


def ref_prob(world: World, vid: str, idx: np.ndarray) -> np.ndarray:
    """The P_ND a vessel senses over ``idx``, with the other vessels' claims, over a
    grid-wide array as before."""
    prob = world.view(vid)[idx].copy()
    if not (world.claims and world.sharing != "none"):
        return prob
    full = np.full(world.grid.n, np.nan)
    full[idx] = prob
    for oid in sorted(world.active):
        if oid == vid:
            continue
        st = world.vessels[oid]
        nxt = filter_move(st, coast(st), world.step_m, world.inertia, world.grid.size, world.table.sonar_depths)
        cells, pd = ref_ping_pd(world, nxt)
        known = np.isfinite(full[cells])
        c = cells[known]
        full[c] = bayes_no_detection(full[c], pd[known], world.pfa)
    return full[idx]


class WholeGridWorld(World):
    """The world as it was: every cell measured for every vessel."""

    def _geometry(self, st, radius, inclusive):
        return ref_geometry(self, st, radius, inclusive)

    def _claimed(self, vid, idx, prob):
        return ref_prob(self, vid, idx)

    def _mark_sensed(self):
        self.sensed |= ref_sensed(self)

    def _ping_cells(self, vid):
        """A ping as it was: its own cells within T_physical, not those of the sense."""
        return ref_ping_pd(self, self.vessels[vid])

    def _prepare_pings(self, order):
        """No SE for the whole fleet in one lookup: each sense computes its own, vessel by
        vessel (World._se), against which the windowed world's single lookup is checked."""


def _same(a, b):
    a, b = np.asarray(a), np.asarray(b)
    assert a.dtype == b.dtype and a.shape == b.shape
    assert np.array_equal(a, b, equal_nan=a.dtype.kind == "f")


def _same_claimed(got, want, base):
    """The sensed P_ND against the reference's claims, updated one ping after the other:
    the world sums the fleet's pings in odds form (world.claims), equal to rounding;
    cells no other ping reaches are the map's own values, exactly."""
    got, want, base = np.asarray(got), np.asarray(want), np.asarray(base)
    assert got.dtype == want.dtype and got.shape == want.shape
    np.testing.assert_allclose(got, want, rtol=1e-12, atol=0)
    same = want == base
    assert got[same].tobytes() == base[same].tobytes()


def _check_state(world: World, st: VesselState, radii):
    for radius in radii:
        for inclusive in (True, False):
            got, want = world._geometry(st, radius, inclusive), ref_geometry(world, st, radius, inclusive)
            for g, w in zip(got, want):
                _same(g, w)
            assert np.all(np.diff(got[0]) > 0)  # ascending flat index
    for g, w in zip(world.ping_pd(st), ref_ping_pd(world, st)):
        _same(g, w)


def _check_sense(world: World, vid: str):
    stim = world.sense(vid)
    idx, dist, bearing, dtheta = ref_geometry(world, world.vessels[vid], world.t_virtual, inclusive=True)
    _same(stim.idx, idx)
    _same(stim.dist, dist)
    _same(stim.bearing, bearing)
    _same(stim.dtheta, dtheta)
    _same(stim.pos, world.positions[idx])
    _same(stim.se, world._se(world.vessels[vid], bearing, dist, dtheta, idx))
    _same_claimed(stim.prob, ref_prob(world, vid, idx), world.view(vid)[idx])
    _same(stim.rxss, world.rxss[idx])


# -- a large grid: 256 x 256 columns of 1 km ------------------------------------------
@pytest.fixture(scope="module")
def big():
    sc = _scenario((256000.0, 256000.0),
                   vessels=[((128000.0, 128000.0), 30.0), ((131500.0, 126000.0), 200.0), ((500.0, 500.0), 45.0)],
                   false_targets=[(128, 128, 0), (130, 127, 2), (0, 1, 3)])
    return World(sc)


BIG_POSITIONS = [
    (128000.0, 128000.0),  # a column centre
    (128437.3, 127012.9),  # anywhere
    (500.0, 500.0),  # the first column's centre, a corner
    (0.0, 0.0),  # the area's corner
    (256000.0, 131000.0),  # on the east edge
    (255999.9, 255999.9),  # the far corner
    (-3000.0, 130000.0),  # outside the area, west
    (262000.5, -7000.0),  # outside, south-east: only a corner of the radius in the area
]


@pytest.mark.parametrize("xy", BIG_POSITIONS)
def test_big_grid_geometry_and_ping_equal_whole_grid(big, xy):
    st = VesselState((xy[0], xy[1], 0.0), (0.0, 0.0, 0.0), 77.0, big.vessels["v0"].sonar_depth_m)
    # the radii of the run, a cell's distance exactly (inclusive and exclusive differ),
    # zero, and one larger than the grid
    _check_state(big, st, [big.t_physical, big.t_virtual, 1000.0, 0.0, 400000.0])


def test_big_grid_radius_larger_than_grid_takes_every_cell(big):
    st = VesselState((-1000.0, -1000.0, 0.0), (0.0, 0.0, 0.0), 0.0, big.vessels["v0"].sonar_depth_m)
    idx = big._geometry(st, 1e9, True)[0]
    _same(idx, np.arange(big.grid.n))
    assert big._geometry(st, 500.0, True)[0].size == 0  # nothing within 500 m outside the corner


def test_big_grid_sense_and_sensed_mask_equal_whole_grid(big):
    big.reset()
    for vid in big.vessel_ids:
        _check_sense(big, vid)
    _same(big.sensed, ref_sensed(big))
    # a window holds a few thousand cells of the 851,968 the 13-level grid would have
    assert big.sense("v0").n < 1000 * big.grid.nz


def test_big_grid_steps_equal_whole_grid_world():
    sc = _scenario((256000.0, 256000.0),
                   vessels=[((128000.0, 128000.0), 30.0), ((133000.0, 128000.0), 150.0), ((1500.0, 800.0), 90.0)])
    a, b = World(sc), WholeGridWorld(sc, table=None)
    moves = [{"v0": Move((300.0, 200.0), 10.0), "v2": Move((-400.0, 100.0), 30.0)}, {}, {"v1": Move((0.0, -500.0), 50.0)}]
    for it in range(6):
        for vid in a.vessel_ids:
            sa, sb = a.sense(vid), b.sense(vid)
            for f in ("idx", "dist", "bearing", "dtheta", "se", "last_iter", "rxss", "others"):
                _same(getattr(sa, f), getattr(sb, f))
            _same_claimed(sa.prob, sb.prob, a.p_global[sa.idx])
        a.step(moves[it % 3])
        b.step(moves[it % 3])
        for f in ("p_global", "sensed", "miss", "pings", "last_ping_global"):
            _same(getattr(a, f), getattr(b, f))


# -- small grids, vessels near the edges and corners ----------------------------------
SMALL = [
    # (size, cell, depths)
    ((5000.0, 3000.0), (1000.0, 1000.0), (30.0, 70.0, 110.0, 150.0)),
    ((5000.0, 2100.0), (1000.0, 700.0), (50.0,)),  # unequal cells, one level
    ((1000.0, 1000.0), (1000.0, 1000.0), (30.0, 70.0)),  # one column
    ((16000.0, 16000.0), (1000.0, 1000.0), tuple(15.0 * k for k in range(13))),  # the text's 13 levels
    ((7300.0, 4100.0), (1000.0, 1000.0), (30.0, 150.0)),  # the size not a multiple of the cell
]


def _edge_positions(sx, sy):
    return [(0.0, 0.0), (sx, sy), (sx, 0.0), (0.0, sy), (sx / 2, 0.0), (0.0, sy / 3), (sx - 10.0, sy - 10.0),
            (-2500.0, sy / 2), (sx + 1200.0, sy + 900.0), (sx / 2 + 0.25, sy / 2 - 0.25)]


@pytest.mark.parametrize("size,cell,depths", SMALL)
def test_small_grid_edges_and_corners_equal_whole_grid(size, cell, depths):
    sx, sy = size
    sc = _scenario(size, cell, depths, vessels=[((sx / 2, sy / 2), 0.0)], t_physical=1500.0, t_virtual=3000.0)
    world = World(sc)
    for x, y in _edge_positions(sx, sy):
        for h in (0.0, 135.0, 270.0):
            st = VesselState((x, y, 0.0), (0.0, 0.0, 0.0), h, world.vessels["v0"].sonar_depth_m)
            _check_state(world, st, [1500.0, 3000.0, cell[0], cell[1], 0.0, 1e6])


@pytest.mark.parametrize("sharing", ["none", "map", "map+rules"])
@pytest.mark.parametrize("size,cell,depths", SMALL[:2] + SMALL[3:])
def test_small_grid_fleet_sense_sensed_and_steps(size, cell, depths, sharing):
    sx, sy = size
    vessels = [((0.0, 0.0), 45.0), ((sx, sy / 2), 180.0), ((sx / 2, sy), 270.0), ((sx, 0.0), 135.0)]
    sc = _scenario(size, cell, depths, vessels=vessels, t_physical=1800.0, t_virtual=3500.0,
                   false_targets=[(0, 0, 0), (size[0] // cell[0] - 1, 1, len(depths) - 1)])
    a, b = World(sc, sharing=sharing), WholeGridWorld(sc, sharing=sharing)
    # v3 put outside the area (the filter brings it back with its first move)
    for w in (a, b):
        w.vessels["v3"] = replace(w.vessels["v3"], position=(sx + 900.0, -800.0, 0.0))
        w.sensed[:] = False
        w._mark_sensed()
    for it in range(5):
        for vid in a.vessel_ids:
            _check_sense(a, vid)
            sa, sb = a.sense(vid), b.sense(vid)
            for f in ("idx", "se", "last_iter", "others"):
                _same(getattr(sa, f), getattr(sb, f))
            _same_claimed(sa.prob, sb.prob, a.view(vid)[sa.idx])
        kept = a.sensed.copy()
        a.sensed[:] = False
        a._mark_sensed()
        _same(a.sensed, ref_sensed(a))
        a.sensed[:] = kept
        moves = {"v0": Move((200.0, 300.0), 20.0), "v3": Move((-300.0, 300.0), 0.0)}
        a.step(moves)
        b.step(moves)
        for f in ("p_global", "sensed", "miss", "pings", "last_ping_global"):
            _same(getattr(a, f), getattr(b, f))
        for vid in a.vessel_ids:
            _same(a.p_view[vid], b.p_view[vid])


def test_a_ping_and_the_sense_of_its_state_share_one_geometry_and_it_is_read_only():
    """After a step the vessel's ping and its next sense read one computation of the cells
    within T_virtual of its new state, and the sense reuses the ping's SE over the cells it
    reached: the ping took only the cells within T_physical (the map is the reference
    ping's), the sense holds the whole-grid reference's values, the shared arrays cannot
    be written, and a restored state computes anew."""
    sc = _scenario((40000.0, 30000.0), vessels=[((20000.0, 15000.0), 30.0)], t_physical=6000.0, t_virtual=16000.0,
                   false_targets=[(21, 15, 1)])
    w = World(sc)
    snap = w.snapshot()
    p0, miss0 = w.p_global.copy(), w.miss.copy()
    w.step({"v0": Move((300.0, 200.0), 10.0)})
    st = w.vessels["v0"]
    idx, pd = ref_ping_pd(w, st)
    want = p0.copy()
    want[idx] = bayes_no_detection(p0[idx], pd, w.pfa)
    _same(w.p_global, want)
    m = miss0.copy()
    m[idx] *= 1.0 - pd
    _same(w.miss, m)
    _check_sense(w, "v0")
    stim = w.sense("v0")
    assert stim.n > idx.size  # the sense reaches farther than the ping
    for f in ("idx", "dist", "bearing", "dtheta", "se"):
        with pytest.raises(ValueError):
            getattr(stim, f)[0] = 0
    w.restore(snap)  # a new state object: its own geometry, from the snapshot's position
    _check_sense(w, "v0")


@pytest.mark.parametrize("sharing", ["map", "none"])
def test_the_other_vessels_a_vessel_senses(sharing):
    """The others a vessel senses: every other active vessel within T_virtual (shared map)
    or T_physical (sharing none) of it, inclusive, in vessel-id order, never itself; an
    inactive vessel (a speculation alternate's world, a vessel gone) is not sensed, and a
    world holding its own vessel alone senses none. Distances by hand from the starts."""
    starts = [((30000.0, 30000.0), 0.0),   # v0, the sensing vessel
              ((36000.0, 30000.0), 0.0),   # v1: 6 km east, exactly T_physical
              ((30000.0, 44000.0), 0.0),   # v2: 14 km north
              ((30000.0, 16000.0), 0.0),   # v3: 14 km south
              ((46001.0, 30000.0), 0.0),   # v4: 16.001 km east, beyond T_virtual
              ((30000.0, 33000.0), 0.0)]   # v5: 3 km north
    w = World(_scenario((64000.0, 64000.0), vessels=starts), sharing=sharing)
    w.reset(0)
    near = ["v1", "v2", "v3", "v5"] if sharing == "map" else ["v1", "v5"]
    s = w.sense("v0")
    assert s.other_ids == near
    assert s.others.tolist() == [list(w.vessels[v].position) for v in near]
    w.active = ["v0", "v3", "v2", "v4"]  # order of the list does not matter; v1, v5 out
    s = w.sense("v0")
    assert s.other_ids == (["v2", "v3"] if sharing == "map" else [])
    w.active = ["v0"]
    s = w.sense("v0")
    assert s.other_ids == [] and s.others.shape == (0, 3)
    w.active = ["v5"]  # a vessel not in the world's active set still senses the active ones
    assert w.sense("v0").other_ids == ["v5"]


def test_a_world_without_measures_steps_and_senses_as_one_with_them():
    """measures=False (a speculation alternate's world): restored from the same snapshot
    and given the same moves, the map, the last pings, the vessels and every sense are the
    same bits as the measuring world's; it holds no misses, pings or POS (a clear error)
    and leaves the snapshot's sensed marks as they were. The cells' centres are one
    read-only array shared by the worlds of a grid."""
    sc = _scenario((30000.0, 20000.0), vessels=[((9000.0, 8000.0), 30.0), ((15000.0, 9000.0), 150.0)])
    src = World(sc)
    src.step({"v0": Move((300.0, 200.0), 10.0)})
    snap = src.speculation_snapshot()
    a, b = World(sc, reset=False), World(sc, reset=False, measures=False)
    a.restore(snap)
    b.restore(snap)
    sensed0 = snap.sensed.copy()
    moves = [{"v0": Move((300.0, 200.0), 10.0), "v1": Move((-400.0, 100.0), 30.0)}, {"v1": Move((0.0, -500.0), 50.0)}]
    for it in range(5):
        for vid in a.vessel_ids:
            sa, sb = a.sense(vid), b.sense(vid)
            for f in ("idx", "pos", "dist", "bearing", "dtheta", "se", "prob", "last_iter", "rxss", "others"):
                _same(getattr(sa, f), getattr(sb, f))
        assert a.step(moves[it % 2]) == b.step(moves[it % 2])
        _same(a.p_global, b.p_global)
        _same(a.last_ping_global, b.last_ping_global)
    assert a.pings.sum() > 0 and a.miss.min() < 1.0  # the measuring world measured
    assert b.miss is None and b.pings is None
    _same(b.sensed, sensed0)
    with pytest.raises(ValueError, match="no measures"):
        b.pos()
    with pytest.raises(ValueError, match="no measures"):  # its marks are the snapshot's, never updated
        b.mean_p_sensed()
    assert a.positions is b.positions and not a.positions.flags.writeable
    _same(a.positions, a.grid.positions())
    fresh = World(sc, measures=False)  # a reset of such a world starts no measures either
    assert fresh.miss is None and fresh.pings is None
    fresh.step({"v0": Move((300.0, 200.0), 10.0)})
    _same(fresh.p_global, src.p_global)


def test_a_step_gathers_se_only_where_it_pings_and_the_first_sense_the_rest_for_the_fleet():
    """Issue 11: the step's SE follows the pings, not T_virtual. The step gathers SE from
    the table for the columns each vessel pings (d < T_physical, counted here over the
    whole grid), one gather for the fleet; the first sense after it gathers once for
    every column within T_virtual of every vessel; later senses gather nothing; and
    every sense and the map hold the whole-grid references' values. (Without claims,
    whose predicted pings have lookups of their own.)"""
    sc = _scenario((60000.0, 50000.0), vessels=[((15000.0, 15000.0), 30.0), ((30000.0, 25000.0), 120.0),
                                                  ((45000.0, 35000.0), 250.0)], sharing_claims=False)
    w = World(sc)
    for vid in w.vessel_ids:
        w.sense(vid)
    p0 = w.p_global.copy()
    calls = []
    real = w.table.gather_columns

    def spy(flat, *a, **k):
        calls.append(flat.size)
        return real(flat, *a, **k)

    w.table.gather_columns = spy
    w.step({"v0": Move((300.0, 200.0), 10.0), "v2": Move((-300.0, 100.0), 10.0)})
    nz = w.grid.nz
    ping = sum(ref_ping_pd(w, w.vessels[v])[0].size for v in w.vessel_ids) // nz
    sensed = sum(ref_geometry(w, w.vessels[v], w.t_virtual, True)[0].size for v in w.vessel_ids) // nz
    assert calls == [ping]
    want = p0.copy()
    for vid in w.vessel_ids:  # the pings in id order
        idx, pd = ref_ping_pd(w, w.vessels[vid])
        want[idx] = bayes_no_detection(want[idx], pd, w.pfa)
    _same(w.p_global, want)
    for vid in ("v1", "v0", "v2", "v1"):
        _check_sense(w, vid)
    assert calls == [ping, sensed]


def test_the_sensed_mark_by_columns_also_on_a_strided_mask():
    """Each step marks every cell within T_virtual of every vessel sensed (the whole-grid
    reference, accumulated over the steps), through the mask's (column, depth) view, also
    for a strided mask (whose reshape must be a view, not a copy the marks are lost in)."""
    sc = _scenario((40000.0, 30000.0), vessels=[((10000.0, 10000.0), 30.0), ((30000.0, 20000.0), 200.0)],
                   t_virtual=8000.0)
    moves = {"v0": Move((300.0, 200.0), 10.0), "v1": Move((-300.0, 0.0), 0.0)}
    for strided in (False, True):
        w = World(sc)
        want = w.sensed.copy()
        if strided:
            w.sensed = np.zeros(2 * w.grid.n, dtype=bool)[::2]
            w.sensed[:] = want
            assert not w.sensed.flags.c_contiguous
        for _ in range(3):
            w.step(moves)
            want |= ref_sensed(w)
            _same(np.ascontiguousarray(w.sensed), want)
        assert 0 < want.sum() < want.size
