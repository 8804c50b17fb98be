"""Claims on regions by nearness (``org.claim_nearer``, docs/notes-search.md section 36): a
sensed cell that another sensed vessel lies nearer to than this one is that vessel's
water first, and its PROB is scaled by the share. Geometry and PROB by hand; then the
decision of a vessel that sees a patch another vessel is nearer to."""

import math

import numpy as np
import pytest

from org_agent.factory import make_org
from org_agent.properties import P, PropertySpace
from org_agent.sensing import SensedBatch, claimants, nearer_claims, stimulus_batch
from schemas.messages import StimuliMsg
from schemas.scenario import OrgSpec, Scenario
from world.world import Stimuli, VesselState, World

#: cells sensed by a vessel at the origin, and whether another vessel at (10, 0) km or
#: (0, -8) km lies strictly nearer (worked out by hand, horizontal distances in km)
_CELLS = [
    ((2.0, 0.0, -30.0), False),    # own 2, other 8
    ((6.0, 0.0, -30.0), True),     # own 6, other 4
    ((5.0, 0.0, -150.0), False),   # own 5, other 5: a tie stays this vessel's; the depth plays no part
    ((5.0, 5.0, -70.0), False),    # own 7.071, other 7.071: a tie
    ((9.0, 3.0, -30.0), True),     # own 9.487, other 3.162
    ((0.0, -5.0, -30.0), True),    # own 5, the second other 3 (the first 11.18)
    ((-4.0, 1.0, -30.0), False),   # own 4.123, others 14.04 and 9.849
]
_OTHERS = np.array([[10000.0, 0.0, 0.0], [0.0, -8000.0, 0.0]])


def _stimuli(prob, others=_OTHERS, others_vel=None):
    pos = np.array([c for c, _ in _CELLS]) * np.array([1000.0, 1000.0, 1.0])
    n = len(pos)
    dist = np.hypot(pos[:, 0], pos[:, 1])
    vessel = VesselState(position=(0.0, 0.0, 0.0), velocity=(0.0, 399.6, 0.0), heading_deg=90.0, sonar_depth_m=30.0)
    return Stimuli(0, vessel, np.arange(n), pos, dist, np.zeros(n), np.zeros(n), np.zeros(n), np.asarray(prob, float),
                   np.zeros(n, dtype=int), np.zeros(n, dtype=bool), np.asarray(others, float).reshape(-1, 3),
                   [f"v{k + 1}" for k in range(len(others))],
                   np.zeros((len(others), 3)) if others_vel is None else np.asarray(others_vel, float))


def test_a_cell_is_claimed_where_another_vessel_is_strictly_nearer():
    stim = _stimuli(np.full(len(_CELLS), 0.5))
    np.testing.assert_array_equal(nearer_claims(stim.pos, stim.dist, stim.others), [c for _, c in _CELLS])
    alone = nearer_claims(stim.pos, stim.dist, np.zeros((0, 3)))  # alone: nothing is claimed
    np.testing.assert_array_equal(alone, np.zeros(len(_CELLS), dtype=bool), strict=True)
    assert nearer_claims(stim.pos[:0], stim.dist[:0], stim.others).shape == (0,)  # nothing sensed


@pytest.mark.parametrize("share", [0.5, 0.0, 0.25])
def test_prob_of_a_claimed_cell_is_scaled_by_the_share(share):
    """PROB = min(P_ND x scale, 1) x share on a claimed cell, min(P_ND x scale, 1)
    elsewhere; the fast batch, the full batch, a row and a goal's values agree."""
    p = np.array([0.1, 0.3, 0.45, 0.2, 0.6, 0.05, 0.4])
    scale = 2.0
    base = np.array([0.2, 0.6, 0.9, 0.4, 1.0, 0.1, 0.8])  # min(p x 2, 1) by hand
    expect = np.where([c for _, c in _CELLS], base * share, base)
    stim = _stimuli(p)
    c = PropertySpace.cols(P.PROB).start
    fast = SensedBatch(stim, scale, None, share)
    np.testing.assert_allclose(fast.source(c), expect, rtol=1e-15, atol=0)
    np.testing.assert_allclose(stimulus_batch(stim, scale, None, share).values[:, c], expect, rtol=1e-15, atol=0)
    np.testing.assert_allclose(fast.values[:, c], expect, rtol=1e-15, atol=0)  # the full batch behind it
    for i in range(stim.n):
        assert fast.row(i).values[c] == pytest.approx(expect[i], rel=1e-15, abs=0)
        assert fast.goal_values(i)[1] == pytest.approx(expect[i], rel=1e-15, abs=0)


@pytest.mark.parametrize("share, others", [(1.0, _OTHERS), (0.5, np.zeros((0, 3)))])
def test_no_share_or_no_other_vessel_leaves_prob_as_sensed(share, others):
    p = np.array([0.1, 0.3, 0.45, 0.2, 0.6, 0.05, 0.4])
    stim = _stimuli(p, others)
    c = PropertySpace.cols(P.PROB).start
    np.testing.assert_array_equal(SensedBatch(stim, 1.5, None, share).source(c), np.minimum(p * 1.5, 1.0))


def test_the_default_is_a_half_share_and_five_steps_ahead():
    assert OrgSpec().claim_nearer == 0.5 and OrgSpec().claim_ahead_steps == 5
    with pytest.raises(ValueError, match="claim_nearer"):
        OrgSpec(claim_nearer=1.5)
    with pytest.raises(ValueError, match="claim_ahead_steps"):
        OrgSpec(claim_ahead_steps=-1)


def test_another_vessel_claims_from_where_its_course_takes_it():
    """The vessel at (10, 0) km sails west 0.4 km a step: five steps ahead it is at
    (8, 0) km (the depth kept). The cell at (4.5, 0) km is 4.5 km from this vessel, 5.5
    from the other and 3.5 from where the other will be: claimed with the look-ahead, not
    without; the cell at (2, 0) (own 2, ahead 6) stays this vessel's either way."""
    others, vel = np.array([[10000.0, 0.0, -5.0]]), np.array([[-400.0, 0.0, 0.0]])
    np.testing.assert_array_equal(claimants(others, vel, 0), others)
    np.testing.assert_allclose(claimants(others, vel, 5), [[10000.0, 0.0, -5.0], [8000.0, 0.0, -5.0]], rtol=0, atol=1e-9)
    np.testing.assert_allclose(claimants(others, vel, 1), [[10000.0, 0.0, -5.0], [9600.0, 0.0, -5.0]], rtol=0, atol=1e-9)
    pos = np.array([[4500.0, 0.0, -30.0], [2000.0, 0.0, -30.0]])
    dist = np.array([4500.0, 2000.0])
    np.testing.assert_array_equal(nearer_claims(pos, dist, claimants(others, vel, 0)), [False, False])
    np.testing.assert_array_equal(nearer_claims(pos, dist, claimants(others, vel, 5)), [True, False])
    assert claimants(np.zeros((0, 3)), np.zeros((0, 3)), 5).shape == (0, 3)


def test_prob_claimed_ahead_in_the_batch():
    """The same in the sensed batch: share 0.5, the other's last step (0.4 km west) five
    times ahead; the first cell of the hand-worked set, (2, 0) km, is 2 km from this
    vessel and 6 km from (8, 0): unclaimed; (6, 0) was claimed already; (5, 0), a tie with
    the other where it is, is 3 km from where it will be, and (5, 5), a tie too, 5.831
    (own 7.071): both claimed now; (-4, 1) is 12.04 from (8, 0): still this vessel's."""
    p = np.full(len(_CELLS), 0.4)
    stim = _stimuli(p, _OTHERS, [[-400.0, 0.0, 0.0], [0.0, 0.0, 0.0]])
    c = PropertySpace.cols(P.PROB).start
    got = SensedBatch(stim, 1.0, None, 0.5, 5).source(c)
    expect = np.where([c for _, c in _CELLS], 0.2, 0.4)
    expect[[2, 3]] = 0.2  # (5, 0) and (5, 5): claimed ahead
    np.testing.assert_allclose(got, expect, rtol=1e-15, atol=0)
    np.testing.assert_allclose(stimulus_batch(stim, 1.0, None, 0.5, 5).values[:, c], expect, rtol=1e-15, atol=0)


def test_a_stimuli_message_with_velocities_that_do_not_match_the_vessels_is_refused():
    stim = _stimuli(np.full(len(_CELLS), 0.4))
    StimuliMsg.of("r1", stim)  # one velocity per other vessel: taken
    stim.others_vel = np.zeros((1, 3))
    with pytest.raises(ValueError, match="others_vel has shape"):
        StimuliMsg.of("r1", stim)


def _patch_world(share: float, sharing: str, attend_columns: bool = True):
    """A patch of high P_ND 2.5 km from v0 and 5.5 km from v1 (x = 14 km splits their
    Voronoi cells), a prior of 0.2 elsewhere; T_physical 3 km; instinct 4 aimed at 0 dB."""
    sc = Scenario.model_validate({
        "name": "patch", "grid": {"size_m": [24000.0, 24000.0, 195.0], "prior": 0.2,
                                  "hotspots": [{"x_m": 15500.0, "y_m": 12500.0, "radius_m": 1500.0, "p": 0.9}]},
        "sensing": {"t_physical_m": 3000.0},
        # instinct 4 at 0 dB (the winners are the rich water, not the cells at the 3 km
        # reach, where org.fleet_reach_aim would aim a fleet's instinct 4)
        "org": {"claim_nearer": share, "claim_ahead_steps": 0, "attend_columns": attend_columns,
                "fleet_reach_aim": False},
        "speculation": {"enabled": False},
        "vessels": [{"id": "v0", "start_m": [18000.0, 12000.0, 0.0], "heading_deg": 90.0},
                    {"id": "v1", "start_m": [10000.0, 12000.0, 0.0], "heading_deg": 90.0}]})
    w = World(sc, sharing=sharing)
    return w, make_org(sc, w, "v1")


@pytest.mark.parametrize("attend_columns", [False, True])
@pytest.mark.parametrize("sharing", ["map", "map+rules", "none"])
def test_a_vessel_leaves_the_patch_another_is_nearer_to(sharing, attend_columns):
    """With a shared map v1 senses v0 (within T_virtual). Without claims its attention
    is on the patch in v0's cell (x = 14.5 km: the richest water it senses): its best
    winner, and most of its ten winning cells; with the shipped half share the patch's
    tail on v1's side of x = 14 km is worth more than half the patch, so none of the ten
    cells is in v0's cell. Over ten columns (org.attend_columns, a fleet's default) the
    tail's columns are fewer than ten and the claimed patch, at half, is still richer
    than the prior (0.45 against 0.2), so some claimed columns stay among the ten: the
    best winner is the tail's, and fewer are claimed. With sharing none v1 senses only
    what lies within T_physical (3 km; v0 is 8 km off), so nothing is claimed and it
    attends to the patch."""
    attended = {}
    for share in (1.0, 0.5):
        w, org = _patch_world(share, sharing, attend_columns)
        stim = w.sense("v1")
        assert stim.others.shape == ((0, 3) if sharing == "none" else (1, 3))
        d = org.decide(stim)
        at = {int(c): k for k, c in enumerate(stim.idx)}
        k = np.array([at[int(c)] for c in d.winners])
        attended[share] = nearer_claims(stim.pos[k], stim.dist[k], np.array([w.vessels["v0"].position]))
    assert attended[1.0][0] and attended[1.0].sum() >= 5
    if sharing == "none":
        assert (attended[0.5] == attended[1.0]).all()
    elif attend_columns:
        assert not attended[0.5][0] and attended[0.5].sum() < attended[1.0].sum()
    else:
        assert attended[0.5].sum() == 0


def _rich_patch(ahead: int = 5, x_m: float = 15500.0, radius_m: float = 1500.0) -> Scenario:
    """A patch far richer than the prior (0.95 against 0.05) at (``x_m``, 12.5 km); v0
    heads west, toward v1 (0.3996 km a step: five steps ahead it is at (16.002, 12) km).
    The ORGs attend to the top ten cells: claimed at half, the patch is still far richer
    than the prior, so over ten columns (org.attend_columns) its claimed columns would
    still be among the winners, and the count of claimed winners would say little."""
    return Scenario.model_validate({
        "name": "patch", "grid": {"size_m": [24000.0, 24000.0, 195.0], "prior": 0.05,
                                  "hotspots": [{"x_m": x_m, "y_m": 12500.0, "radius_m": radius_m, "p": 0.95}]},
        "sensing": {"t_physical_m": 3000.0}, "speculation": {"enabled": False}, "run": {"iterations": 2},
        "org": {"claim_ahead_steps": ahead, "attend_columns": False, "fleet_reach_aim": False},  # 0 dB, as above
        "vessels": [{"id": "v0", "start_m": [18000.0, 12000.0, 0.0], "heading_deg": 180.0},
                    {"id": "v1", "start_m": [10000.0, 12000.0, 0.0], "heading_deg": 90.0}]})


def _claimed_by_hand(x, y, ahead=True) -> bool:
    """Nearer v0's start (18, 12) km, or (with ``ahead``) where five steps west take it,
    (16.002, 12) km, than v1's start (10, 12) km."""
    theirs = math.hypot(x - 18000.0, y - 12000.0)
    if ahead:
        theirs = min(theirs, math.hypot(x - (18000.0 - 5 * 399.6), y - 12000.0))
    return theirs < math.hypot(x - 10000.0, y - 12000.0)


def test_the_vessel_leaves_the_water_anothers_course_takes_it_to():
    """v1 at iteration 0, v0 heading for it. Without the look-ahead most of v1's winners
    lie where only v0's course claims (x = 13.5 km: nearer (16.002, 12) km than v1, not
    nearer v0 now); with five steps ahead none do, and v1's sensing of v0's course is v0's
    last step, (-399.6, 0) m."""
    only_ahead = {}
    for ahead in (0, 5):
        sc = _rich_patch(ahead)
        w = World(sc, sharing="map")
        stim = w.sense("v1")
        np.testing.assert_allclose(stim.others_vel, [[-399.6, 0.0, 0.0]], rtol=0, atol=1e-9)
        d = make_org(sc, w, "v1").decide(stim)
        at = {int(c): k for k, c in enumerate(stim.idx)}
        xy = [stim.pos[at[int(c)], :2] for c in d.winners]
        only_ahead[ahead] = sum(_claimed_by_hand(x, y) and not _claimed_by_hand(x, y, ahead=False) for x, y in xy)
    assert only_ahead[0] >= 5
    assert only_ahead[5] == 0


def _record_patch() -> Scenario:
    """A narrow patch at (13.6, 12.5) km, in the water only v0's course claims: rich
    enough to win v1's attention although claimed."""
    return _rich_patch(5, 13600.0, 600.0)


def _check_claimed_record(run):
    """v1's winners at iteration 0: marked claimed exactly as :func:`_claimed_by_hand`
    says, with PROB min(P_ND x scale, 1) x 0.5 then; at least one is claimed only by v0's
    course."""
    import json

    rows = [json.loads(line) for line in (run / "decisions.jsonl").read_text().splitlines()]
    d = next(r for r in rows if r["iteration"] == 0 and r["vessel"] == "v1")
    only_ahead = 0
    for s in d["stimuli"]:
        x, y, _ = s["pos"]
        mine = _claimed_by_hand(x, y)
        assert s.get("claimed", False) == mine
        share = 0.5 if mine else 1.0
        assert s["prob_sensed"] == pytest.approx(min(s["prob"] * d["prob_scale"], 1.0) * share, abs=2e-6)
        only_ahead += mine and not _claimed_by_hand(x, y, ahead=False)
    assert only_ahead >= 1


def test_a_run_records_a_claimed_winner_with_the_prob_its_rules_saw(tmp_path):
    """decisions.jsonl and explain: the narrow patch still draws v1 although v0's course
    claims it, and the record says which winners were claimed and the PROB the rules saw."""
    from services.runs.explain import explain_iteration
    from services.runs.local import run_local

    run_local(_record_patch(), tmp_path / "run", plots=False)
    _check_claimed_record(tmp_path / "run")
    assert "claimed: another vessel is nearer" in explain_iteration(tmp_path / "run", 0, "v1")


@pytest.mark.service
def test_over_zenoh_the_claims_decide_and_are_recorded_as_in_process(tmp_path):
    """The same run through a real router, world service and agent processes: the same
    decisions and trajectories as in process, claimed winners recorded the same way."""
    from services.launcher import run_distributed
    from services.runs.local import run_local

    run_local(_record_patch(), tmp_path / "local", plots=False)
    run_distributed(_record_patch(), tmp_path / "zenoh", plots=False)
    _check_claimed_record(tmp_path / "zenoh")
    for f in ("trajectory.jsonl", "decisions.jsonl"):
        assert (tmp_path / "zenoh" / f).read_text() == (tmp_path / "local" / f).read_text(), f
