"""HEDAC (planners/hedac.py): the Neumann Helmholtz solve against worked-out cases, the
gradient's geometry, the heading toward a lone hot spot, and vessels that push apart; the
source, the footprint smoothing, the length cap, the predicted pings and the inertia
correction by hand (the survivors of docs/notes-mutation.md "Stop 43")."""

import json
import math

import numpy as np
import pytest

from planners import HedacPlanner, make_planner
from planners.hedac import Potential, dct_basis, solve_potential
from schemas.scenario import Scenario
from world.physics import Move, filter_move
from world.world import World


def _stencil(u, hx, hy):
    """The 5-point Laplacian with mirror (zero-flux) ghost cells, written out directly."""
    p = np.pad(u, 1, mode="edge")
    return ((p[2:, 1:-1] - 2 * u + p[:-2, 1:-1]) / hx ** 2 + (p[1:-1, 2:] - 2 * u + p[1:-1, :-2]) / hy ** 2)


def test_a_cosine_mode_is_an_eigenfunction():
    nx, ny, hx, hy, alpha, beta = 12, 8, 1000.0, 500.0, 3.0e6, 0.5
    k, l = 3, 2
    i, j = np.meshgrid(np.arange(nx), np.arange(ny), indexing="ij")
    s = np.cos(np.pi * k * (i + 0.5) / nx) * np.cos(np.pi * l * (j + 0.5) / ny)
    # the second difference of cos(pi k (i + 1/2) / n) is -(4 / h^2) sin^2(pi k / 2n) times it
    lam = 4 / hx ** 2 * math.sin(math.pi * k / (2 * nx)) ** 2 + 4 / hy ** 2 * math.sin(math.pi * l / (2 * ny)) ** 2
    u = solve_potential(s, hx, hy, alpha, beta).values()
    assert u == pytest.approx(s / (beta + alpha * lam), abs=1e-12)


def test_the_solution_satisfies_the_discrete_equation():
    rng = np.random.default_rng(7)
    nx, ny, hx, hy, alpha, beta = 16, 11, 1000.0, 1000.0, 1.0, 1 / 4000.0 ** 2
    s = rng.random((nx, ny)) ** 2
    u = solve_potential(s, hx, hy, alpha, beta).values()
    assert alpha * _stencil(u, hx, hy) - beta * u == pytest.approx(-s, abs=1e-9 * s.max())
    # a uniform source gives a uniform potential s / beta: no gradient anywhere
    pot = solve_potential(np.full((nx, ny), 2.0), hx, hy, alpha, beta)
    assert pot.values() == pytest.approx(np.full((nx, ny), 2.0 / beta))
    assert np.abs(pot.gradient(3300.0, 7100.0)).max() < 1e-9 * 2.0 / beta / 1000.0


def test_gradient_of_the_cosine_series():
    nx, ny, h = 10, 10, 1000.0
    L = nx * h
    # u = cos(pi x / L) cos(2 pi y / L): coefficient of mode (1, 2) from the orthonormal basis
    i = np.arange(nx)
    ux = np.cos(np.pi * (i + 0.5) / nx)
    uy = np.cos(2 * np.pi * (i + 0.5) / ny)
    coeffs = dct_basis(nx) @ np.outer(ux, uy) @ dct_basis(ny).T
    pot = Potential(coeffs, h, h)
    for x, y in [(1234.0, 8765.0), (5000.0, 2500.0), (0.0, 3000.0)]:
        gx = -(np.pi / L) * math.sin(np.pi * x / L) * math.cos(2 * np.pi * y / L)
        gy = -(2 * np.pi / L) * math.cos(np.pi * x / L) * math.sin(2 * np.pi * y / L)
        assert pot.gradient(x, y) == pytest.approx([gx, gy], abs=1e-12)


def test_a_symmetric_field_has_a_mirrored_gradient():
    rng = np.random.default_rng(3)
    s = rng.random((14, 9))
    s = s + s[::-1]  # symmetric about x = L / 2
    pot = solve_potential(s, 1000.0, 1000.0, 1.0, 1 / 3000.0 ** 2)
    L = 14000.0
    for x, y in [(2100.0, 4400.0), (6500.0, 800.0), (400.0, 8700.0)]:
        g, m = pot.gradient(x, y), pot.gradient(L - x, y)
        assert m[0] == pytest.approx(-g[0], abs=1e-12 * np.abs(g).max())
        assert m[1] == pytest.approx(g[1], abs=1e-12 * np.abs(g).max())
    assert np.abs(pot.gradient(L / 2, 3000.0)[0]) < 1e-12 * np.abs(pot.gradient(L / 2, 3000.0)).max() + 1e-18


#: one hot spot in the 40 km square of _world
HOT = {"x_m": 26500.0, "y_m": 26500.0, "radius_m": 1500.0, "p": 0.95}


def _world(vessels, size=40000.0, hot=None, prior=0.05, t_phys=3000.0, sharing="map"):
    """A World of ``size`` (a square's side, or (x, y)) m; ``hot`` one hot spot."""
    sx, sy = (size, size) if np.isscalar(size) else size
    sc = Scenario.model_validate({
        "name": "hedac", "grid": {"size_m": [sx, sy, 195.0], "prior": prior,
                                  "hotspots": [hot] if hot else []},
        "sensing": {"t_physical_m": t_phys, "t_virtual_m": 16000.0},
        "speculation": {"enabled": False}, "run": {"iterations": 10}, "vessels": vessels})
    return World(sc, sharing=sharing)


def _leaving_together(sharing="map"):
    """Two vessels 600 m apart heading north on a uniform prior (16 km square, 6 km reach)."""
    starts = [{"id": "v0", "start_m": [8000.0, 3000.0, 0.0], "heading_deg": 90.0},
              {"id": "v1", "start_m": [8600.0, 3000.0, 0.0], "heading_deg": 90.0}]
    return _world(starts, size=16000.0, prior=0.7, t_phys=6000.0, sharing=sharing)


@pytest.mark.parametrize("footprint", [0.0, 0.5])
def test_the_first_heading_points_at_a_lone_hot_spot(footprint):
    # 40 km square, symmetric about the diagonal x = y; vessel on the diagonal heading 45,
    # hot spot on it further out: by symmetry the gradient points exactly along it
    w = _world([{"id": "v0", "start_m": [16500.0, 16500.0, 0.0], "heading_deg": 45.0}], hot=HOT)
    hp = HedacPlanner(footprint_factor=footprint)
    hp.reset(w)
    states = w.step(hp.moves(w))
    assert hp.last["v0"]["heading_deg"] == pytest.approx(45.0, abs=1e-6)
    assert states["v0"].heading_deg == pytest.approx(45.0, abs=1e-6)
    # off the diagonal: the hot spot's bearing, to within the pull of the mirror images
    w = _world([{"id": "v0", "start_m": [12500.0, 22500.0, 0.0], "heading_deg": 0.0}], hot=HOT)
    hp.reset(w)
    hp.moves(w)
    bearing = math.degrees(math.atan2(26500.0 - 22500.0, 26500.0 - 12500.0))  # 15.9 deg
    assert hp.last["v0"]["heading_deg"] == pytest.approx(bearing, abs=3.0)


def test_two_vessels_leaving_together_are_pushed_apart():
    # a uniform prior: the field is flat, so v0 (first in id order) holds its heading;
    # v1 sees the source lowered where v0's next ping will clear it and turns away from v0
    w = _leaving_together()
    hp = HedacPlanner()
    hp.reset(w)
    hp.moves(w)
    assert hp.last["v0"]["heading_deg"] == pytest.approx(90.0, abs=1e-6)
    g = hp.last["v1"]["gradient"]
    assert g[0] > 0 and hp.last["v1"]["heading_deg"] < 80.0
    # without the prediction both would sail north in formation
    solo = HedacPlanner(predict_others=False)
    solo.reset(w)
    solo.moves(w)
    assert solo.last["v1"]["heading_deg"] == pytest.approx(90.0, abs=1e-6)


def test_hedac_sweeps_a_small_area(tmp_path):
    from services.runs.baseline import run_planned

    sc = Scenario.model_validate({
        "name": "small", "grid": {"size_m": [8000.0, 8000.0, 195.0]},
        "sensing": {"t_physical_m": 3000.0, "t_virtual_m": 16000.0}, "speculation": {"enabled": False},
        "run": {"iterations": 60},
        "vessels": [{"id": "v0", "start_m": [1000.0, 1000.0, 0.0], "heading_deg": 45.0}]})
    s = run_planned(sc, make_planner("hedac"), tmp_path / "h", plots=False)
    assert s["planner"] == "hedac"
    assert s["t90"] is not None and s["t90"] < 60
    p = s["planner_params"]
    assert p["beta"] == pytest.approx(1 / p["length_m"] ** 2) and p["alpha"] == 1.0
    assert p["length_m"] == pytest.approx(0.7 * p["sweep_width_m"])
    on_disk = json.loads((tmp_path / "h" / "summary.json").read_text())
    assert on_disk["planner_params"]["length_m"] == p["length_m"]


def _bayes(p, pd, pfa):
    """No-detection update written out: p (1 - Pd) / (p (1 - Pd) + (1 - pfa)(1 - p))."""
    return p * (1 - pd) / (p * (1 - pd) + (1 - pfa) * (1 - p))


def test_the_source_is_the_column_mean_squared_and_normalised_to_mean_one():
    w = _world([{"id": "v0", "start_m": [1000.0, 1000.0, 0.0]}], size=(12000.0, 8000.0), prior=0.3)
    g = w.grid
    nx, ny, nz = g.shape
    col = np.arange(nx * ny, dtype=float).reshape(nx, ny) / (nx * ny)  # 0 .. < 1
    col[0, 0] = -1e-3  # a rounding below 0 is no water to find
    p_map = np.repeat(col[:, :, None], nz, axis=2).ravel()
    want = np.clip(col, 0, None) ** 2
    assert HedacPlanner().source(w, p_map) == pytest.approx(want / want.mean())
    assert HedacPlanner(exponent=3.0).source(w, p_map) == pytest.approx(want ** 1.5 / (want ** 1.5).mean())
    # nothing left anywhere: a zero source, not 0 / 0
    assert (HedacPlanner().source(w, np.zeros(g.n)) == 0).all()


def test_the_footprint_smoothing_and_the_length_by_hand():
    w = _world([{"id": "v0", "start_m": [1000.0, 1000.0, 0.0]}], size=(12000.0, 8000.0), prior=0.3)
    g = w.grid
    hp = HedacPlanner()
    hp.reset(w)
    W = hp.sweep_width_m
    assert W > 0
    sigma = 0.5 * W / 2.0  # footprint_factor x W / 2
    assert hp.footprint_m == pytest.approx(sigma)
    assert hp.length_m == pytest.approx(0.7 * W)
    # a Gaussian of sigma in the cosine basis: mode (k, l) scaled by exp(-sigma^2 |w|^2 / 2),
    # w = (pi k / Lx, pi l / Ly)
    for k, l in [(1, 0), (0, 2), (3, 1)]:
        wk, wl = math.pi * k / (g.nx * g.cell_x), math.pi * l / (g.ny * g.cell_y)
        assert hp._smooth[k, l] == pytest.approx(math.exp(-0.5 * sigma ** 2 * (wk ** 2 + wl ** 2)))
    assert hp._smooth[0, 0] == 1.0
    # the smoothed potential is the plain one, mode by mode
    p_map = np.linspace(0.1, 0.9, g.n)
    plain = HedacPlanner(footprint_factor=0.0)
    plain.reset(w)
    assert plain._smooth is None
    assert hp.potential(w, p_map).coeffs == pytest.approx(plain.potential(w, p_map).coeffs * hp._smooth)
    # a length longer than the area is capped at its diagonal (12 x 8 km: 14.42 km)
    far = HedacPlanner(length_factor=100.0)
    far.reset(w)
    assert far.length_m == pytest.approx(math.hypot(12000.0, 8000.0))
    assert far.beta == pytest.approx(1.0 / math.hypot(12000.0, 8000.0) ** 2)


def test_the_predicted_ping_of_the_vessel_before_is_the_bayes_update():
    w = _leaving_together()
    hp = HedacPlanner()
    hp.reset(w)
    moves = hp.moves(w)
    # v1 steers by the map v0's next ping leaves, the update written out by hand
    st0 = filter_move(w.vessels["v0"], moves["v0"], w.step_m, w.inertia, w.grid.size, w.table.sonar_depths)
    idx, pd = w.ping_pd(st0)
    assert idx.size
    scratch = w.p_global.copy()
    scratch[idx] = _bayes(scratch[idx], pd, w.pfa)
    x, y = w.vessels["v1"].position[:2]
    want = hp.potential(w, scratch).gradient(x, y)
    assert hp.last["v1"]["gradient"] == pytest.approx(want, rel=1e-9)
    # without a shared map a vessel cannot know where the other will ping: each steers by
    # its own view, and v1 holds its heading on the flat field as v0 does
    w_none = _leaving_together(sharing="none")
    hp.reset(w_none)
    hp.moves(w_none)
    assert hp.last["v0"]["heading_deg"] == pytest.approx(90.0, abs=1e-6)
    assert hp.last["v1"]["heading_deg"] == pytest.approx(90.0, abs=1e-6)


def test_own_ping_steers_by_the_map_its_next_ping_leaves():
    w = _world([{"id": "v0", "start_m": [12500.0, 22500.0, 0.0], "heading_deg": 0.0}], hot=HOT)
    hp = HedacPlanner(own_ping=True)
    hp.reset(w)
    hp.moves(w)
    st = w.vessels["v0"]
    ahead = filter_move(st, Move(st.velocity[:2], st.sonar_depth_m), w.step_m, w.inertia, w.grid.size,
                        w.table.sonar_depths)
    idx, pd = w.ping_pd(ahead)
    assert idx.size
    p = w.p_global.copy()
    p[idx] = _bayes(p[idx], pd, w.pfa)
    want = hp.potential(w, p).gradient(st.position[0], st.position[1])
    assert hp.last["v0"]["gradient"] == pytest.approx(want, rel=1e-9)
    plain = HedacPlanner()
    plain.reset(w)
    plain.moves(w)
    assert not np.allclose(plain.last["v0"]["gradient"], want, rtol=1e-6)


def test_the_request_is_corrected_for_the_inertia():
    # heading east, the hot spot 15.9 deg to the north of east: one step can turn that far
    # (inertia 0.6: the reachable headings span more than 16 deg), so with the correction the
    # filtered heading is the gradient's; without it the vessel turns by only
    # atan(0.4 sin h / (0.4 cos h + 0.6)), about 6.4 deg
    vessels = [{"id": "v0", "start_m": [12500.0, 22500.0, 0.0], "heading_deg": 0.0}]
    w = _world(vessels, hot=HOT)
    assert w.inertia == pytest.approx(0.6)
    hp = HedacPlanner()
    hp.reset(w)
    st = w.step(hp.moves(w))["v0"]
    h = hp.last["v0"]["heading_deg"]
    assert 10.0 < h < 20.0
    assert st.heading_deg == pytest.approx(h, abs=1e-6)
    w = _world(vessels, hot=HOT)
    raw = HedacPlanner(compensate_inertia=False)
    raw.reset(w)
    st = w.step(raw.moves(w))["v0"]
    hr = math.radians(raw.last["v0"]["heading_deg"])
    assert st.heading_deg == pytest.approx(math.degrees(math.atan2(0.4 * math.sin(hr), 0.4 * math.cos(hr) + 0.6)),
                                           abs=1e-6)
