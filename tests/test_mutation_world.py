"""World equations at the edges the mutation run found untested (docs/notes-mutation.md).

Every expected number is worked out by hand from SPEC section 2 and Appendix B.
"""

import math
import warnings

import numpy as np
import pytest

from world.bayes import bayes_no_detection
from world.detection import PdModel, directional_gain, fold_relative_angle
from world.physics import Move, VesselState, filter_move, heading_deg

TABLE = [-9.3, -5.2, -2.8, -1.3, -0.2, 0.5, 0.9, 1.2, 1.5, 1.7]


def test_bayes_certain_detection_that_did_not_happen_rules_the_target_out():
    """Pd = 1: P' = 0 / (0 + (1 - Pfa)(1 - P)) = 0 for every P < 1, so P' = 0 also at
    P = 1 (its limit) rather than 0/0; the other entries of the same vector are the
    plain update, 0.7 * 0.5 / (0.35 + 0.99999 * 0.3)."""
    out = bayes_no_detection(np.array([1.0, 0.4, 0.7]), np.array([1.0, 1.0, 0.5]))
    assert out[0] == 0.0 and out[1] == 0.0
    assert out[2] == pytest.approx(0.35 / (0.35 + 0.99999 * 0.3), rel=1e-12)
    assert np.isfinite(out).all()
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no 0/0 is ever evaluated, nor uninitialised output
        bayes_no_detection(np.array([1.0, 0.7]), np.array([1.0, 0.5]))


def test_fold_just_past_abeam():
    """The gain table is symmetric fore/aft: 90.5 degrees folds to 180 - 90.5 = 89.5, and
    its gain is 1.7 + (1.5 - 1.7) * 0.05 = 1.69 dB (linear between 80 and 90)."""
    assert fold_relative_angle(90.5) == pytest.approx(89.5)
    assert fold_relative_angle(90.0) == pytest.approx(90.0)
    assert directional_gain(90.5, TABLE) == pytest.approx(1.69)


def test_pd_model_defaults_are_the_spec_gaussian():
    """Defaults: mean 0 dB, sigma 6 dB, cap 0.99 (SPEC section 2): Pd(0) = Phi(0) = 0.5,
    Pd(6) = Phi(1) = 0.841345, Pd(-12) = Phi(-2) = 0.022750, Pd(40) = 0.99."""
    pd = PdModel()
    assert pd(0.0) == pytest.approx(0.5, abs=1e-4)
    assert pd(6.0) == pytest.approx(0.841345, abs=1e-4)
    assert pd(-12.0) == pytest.approx(0.022750, abs=1e-4)
    assert pd(40.0) == pytest.approx(0.99, abs=1e-12)


@pytest.mark.parametrize("mean", [30.0, -30.0])
def test_pd_model_with_a_large_mean_target_strength(mean):
    """Pd(SE) = Phi((SE + mean) / sigma): with a mean TS of +-30 dB the curve is shifted by
    30 dB, so SE = -mean -+ 6 gives Phi(-+1) = 0.158655 / 0.841345 (uncapped below 0.99)."""
    pd = PdModel(mean, 6.0, 0.99)
    assert pd(-mean - 6.0) == pytest.approx(0.158655, abs=1e-4)
    assert pd(-mean + 6.0) == pytest.approx(0.841345, abs=1e-4)
    assert pd(-mean) == pytest.approx(0.5, abs=1e-4)


def test_heading_is_the_math_angle_of_the_velocity():
    """atan2(vy, vx) in degrees, counter-clockwise from east; a zero velocity keeps the
    given default."""
    assert heading_deg(5.0, 0.0, default=45.0) == 0.0
    assert heading_deg(1.0, 0.0, default=45.0) == 0.0
    assert heading_deg(-3.0, 0.0) == pytest.approx(180.0)
    assert heading_deg(0.0, 2.0, default=45.0) == pytest.approx(90.0)
    assert heading_deg(0.0, 1.0, default=45.0) == pytest.approx(90.0)
    assert heading_deg(0.0, -2.0) == pytest.approx(-90.0)
    assert heading_deg(0.0, 0.0, 33.0) == 33.0
    assert heading_deg(0.0, 0.0) == 0.0


def _filter(pos, v_prev, request, size=(16000.0, 8000.0, 195.0), iteration=0):
    st = VesselState((*pos, 0.0), (*v_prev, 0.0), heading_deg(*v_prev), 10.0, iteration)
    return filter_move(st, Move(request, 10.0), 400.0, 0.6, size, np.array([10.0, 30.0]))


def test_filter_clips_at_the_west_and_south_edges_to_zero():
    """100 m from the west edge heading west at 400 m/step: 100 - 400 < 0, clipped to
    x = 0; the velocity is the displacement actually made, (-100, 0), heading 180."""
    out = _filter((100.0, 5000.0), (-400.0, 0.0), (-400.0, 0.0))
    assert out.position == (0.0, 5000.0, 0.0)
    assert out.velocity[:2] == pytest.approx((-100.0, 0.0))
    assert out.heading_deg == pytest.approx(180.0)
    out = _filter((5000.0, 100.0), (0.0, -400.0), (0.0, -400.0))
    assert out.position == (5000.0, 0.0, 0.0)
    assert out.velocity[:2] == pytest.approx((0.0, -100.0))


def test_a_vessel_stopped_by_the_edge_keeps_its_heading():
    """Already at x = 0 and pushed west: the displacement is (0, 0), so the heading is
    the previous one (180), not the default of a zero vector."""
    st = VesselState((0.0, 5000.0, 0.0), (-400.0, 0.0, 0.0), 180.0, 10.0)
    out = filter_move(st, Move((-400.0, 0.0), 10.0), 400.0, 0.6, (16000.0, 8000.0, 195.0), np.array([10.0]))
    assert out.velocity == (0.0, 0.0, 0.0) and out.position == (0.0, 5000.0, 0.0)
    assert out.heading_deg == 180.0


def test_filter_clips_each_axis_to_its_own_size():
    """A 16 x 8 km area: east edge at x = 16000, north edge at y = 8000."""
    out = _filter((15900.0, 4000.0), (400.0, 0.0), (400.0, 0.0))
    assert out.position == (16000.0, 4000.0, 0.0)
    out = _filter((4000.0, 7900.0), (0.0, 400.0), (0.0, 400.0))
    assert out.position == (4000.0, 8000.0, 0.0)


def test_filter_counts_iterations():
    """The filtered state is one iteration on: 7 -> 8."""
    assert _filter((5000.0, 5000.0), (0.0, 400.0), (400.0, 0.0), iteration=7).iteration == 8


def test_vessel_state_round_trips_through_a_dict():
    """to_dict gives the named fields; from_dict restores them, an absent iteration
    meaning 0."""
    st = VesselState((1.0, 2.0, 0.0), (3.0, -4.0, 0.0), -53.13, 30.0, 12)
    d = st.to_dict()
    assert d == {"position": [1.0, 2.0, 0.0], "velocity": [3.0, -4.0, 0.0], "heading_deg": -53.13,
                 "sonar_depth_m": 30.0, "iteration": 12}
    assert VesselState.from_dict(d) == st
    del d["iteration"]
    assert VesselState.from_dict(d).iteration == 0
    back = VesselState.from_dict({"position": [1, 2, 0], "velocity": [3, -4, 0], "heading_deg": 10,
                                  "sonar_depth_m": 30})
    assert isinstance(back.position[0], float) and isinstance(back.heading_deg, float)
    assert isinstance(back.sonar_depth_m, float)
    assert back.position == (1.0, 2.0, 0.0) and back.velocity == (3.0, -4.0, 0.0)


def test_coast_keeps_the_last_velocity_and_depth():
    """A vessel that did not answer keeps going: the move is its last displacement."""
    from world.physics import coast

    mv = coast(VesselState((1.0, 2.0, 0.0), (160.0, 240.0, 0.0), 56.3, 50.0))
    assert mv.velocity == (160.0, 240.0) and mv.sonar_depth_m == 50.0


def test_heading_after_a_filtered_move_by_hand():
    """Request (0, 400) after (400, 0): v = 0.4 (0, 400) + 0.6 (400, 0) = (240, 160),
    heading atan2(160, 240) = 33.69 degrees."""
    out = _filter((5000.0, 5000.0), (400.0, 0.0), (0.0, 400.0))
    assert out.heading_deg == pytest.approx(math.degrees(math.atan2(160.0, 240.0)))


def test_the_filter_is_the_vector_equation_bit_for_bit():
    """SPEC section 2's filter written as vectors (numpy, 2-vectors as the listing has
    them): v_req scaled to the step s (a zero request along the heading), v = (1 - w)
    v_req + w v_prev, the position clipped to the area and the velocity the displacement
    made, the sonar depth clamped and snapped. The filter computes it component by
    component in Python floats; every result is the vector form's, bit for bit: over
    random states, zero and tiny requests, requests of exactly the step, starts on the
    edges and positions that cross them (a -0.0 clipped at 0 is +0.0, as np.clip gives)."""
    rng = np.random.default_rng(11)
    sd = np.array([10.0, 30.0, 50.0, 70.0, 90.0, 110.0])
    size, step, w = (16000.0, 8000.0, 195.0), 399.6, 0.6
    for k in range(3000):
        pos = (float(rng.uniform(-10, 16010)), float(rng.uniform(-10, 8010)), 0.0)
        if k % 7 == 0:
            pos = (0.0, 8000.0, 0.0)
        vel = (*(float(v) for v in rng.normal(0, 300, 2)), 0.0)
        req = [(0.0, 0.0), (step, 0.0), (-1e-300, 0.0), (0.0, -0.0)][k % 4] if k % 3 == 0 else \
            tuple(float(v) for v in rng.normal(0, 400, 2))
        depth = float(rng.uniform(-20, 200)) if k % 5 else 40.0  # 40: between 30 and 50, the first wins
        st = VesselState(pos, vel, float(rng.uniform(-180, 180)), 30.0, k)
        got = filter_move(st, Move(req, depth), step, w, size, sd)
        vreq = np.asarray(req, dtype=float)
        mag = float(np.hypot(*vreq))
        if mag == 0.0:
            h = math.radians(st.heading_deg)
            vreq = np.array([math.cos(h), math.sin(h)]) * step
        elif mag != step:
            vreq = vreq / mag * step
        v = (1.0 - w) * vreq + w * np.asarray(vel[:2])
        clipped = np.clip(np.asarray(pos[:2]) + v, [0.0, 0.0], [size[0], size[1]])
        v = clipped - np.asarray(pos[:2])
        assert np.array(got.position[:2]).tobytes() == clipped.tobytes()
        assert np.array(got.velocity[:2]).tobytes() == v.tobytes()
        assert got.heading_deg == heading_deg(float(v[0]), float(v[1]), st.heading_deg)
        assert got.sonar_depth_m == float(sd[np.abs(sd - min(max(depth, 10.0), 110.0)).argmin()])
    # a start at x = -0.0 going due north: -0.0 + -0.0 is -0.0, which np.clip makes +0.0
    st = VesselState((-0.0, 4000.0, 0.0), (-0.0, 400.0, 0.0), 90.0, 30.0)
    got = filter_move(st, Move((-0.0, 400.0), 30.0), 400.0, w, size, sd)
    assert np.array(got.position[:2]).tobytes() == np.clip(np.array([-0.0, 4400.0]), [0.0, 0.0],
                                                           [size[0], size[1]]).tobytes()
    assert math.copysign(1.0, got.position[0]) == 1.0
