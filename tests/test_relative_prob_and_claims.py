"""Two ways the ORG senses differently from the seed (docs/notes-search.md sections 2-3):
PROB relative to the most probable P_ND the ORG knows of, and, with a shared map, the map
as the other vessels' next pings will leave it (their claims). Known answers by hand."""

import numpy as np
import pytest

from org_agent.factory import make_org
from org_agent.properties import PropertySpace, P
from org_agent.sensing import SensedBatch
from world.fleet import with_vessels
from world.scenarios import load_scenario
from world.world import World


@pytest.mark.parametrize("relative, scale, prob", [(True, 1 / 0.35, 1.0), (False, 1.0, 0.35)])
def test_prob_is_relative_to_the_most_probable_known(relative, scale, prob):
    """A uniform prior of 0.35: with relative_prob every sensed cell is as probable as
    anything left to find (PROB 1, "P_ND is VERY LARGE"); without, PROB is P_ND, 0.35."""
    sc = load_scenario("paper-fig15").model_copy(deep=True)
    assert sc.org.relative_prob and sc.sensing.claims  # both on by default
    sc.grid.prior = 0.35
    sc.org.relative_prob = relative
    w = World(sc)
    org = make_org(sc, w, "v0")
    stim = w.sense("v0")
    d = org.decide(stim)
    assert d.prob_scale == pytest.approx(scale, rel=1e-12)
    c = PropertySpace.cols(P.PROB).start
    np.testing.assert_allclose(SensedBatch(stim, d.prob_scale).source(c), prob, rtol=1e-12)


def _two_vessels(sharing="map", claims=True):
    sc = with_vessels(load_scenario("paper-fig15"), 2).model_copy(deep=True)
    sc.sensing.claims = claims
    w = World(sc, sharing=sharing)
    for _ in range(3):  # under way, so that each vessel has a course to keep
        w.step({})
    return w


def test_a_shared_map_is_sensed_as_the_other_vessels_next_pings_leave_it():
    """v0 senses v1's next ping already applied: on the cells v1 reaches from where its
    course takes it next, P' = (1 - Pd) P / ((1 - Pd) P + (1 - Pfa) (1 - P)) (Appendix B,
    by hand); everywhere else the map as it is."""
    w = _two_vessels()
    stim = w.sense("v0")
    p = w.p_global[stim.idx]
    st = w.vessels["v1"]
    nxt_xy = np.asarray(st.position[:2]) + np.asarray(st.velocity[:2])  # keeps its course (inertia: same v)
    cells, pd = w.ping_pd(w.vessels["v1"].__class__(position=(*nxt_xy, 0.0), velocity=st.velocity,
                                                     heading_deg=st.heading_deg, sonar_depth_m=st.sonar_depth_m,
                                                     iteration=st.iteration + 1))
    assert cells.size > 0
    expect = p.copy()
    pos = {int(c): k for k, c in enumerate(stim.idx)}
    for c, d in zip(cells, pd):
        if int(c) in pos:
            k = pos[int(c)]
            q = expect[k]
            expect[k] = (1 - d) * q / ((1 - d) * q + (1 - w.pfa) * (1 - q))
    np.testing.assert_allclose(stim.prob, expect, rtol=1e-9, atol=1e-15)
    assert (stim.prob < p - 1e-6).sum() >= 10  # the claims lower the sensed P_ND somewhere


@pytest.mark.parametrize("sharing, claims", [("map", False), ("none", True)])
def test_without_claims_or_sharing_the_map_is_sensed_as_it_is(sharing, claims):
    w = _two_vessels(sharing, claims)
    stim = w.sense("v0")
    np.testing.assert_array_equal(stim.prob, w.view("v0")[stim.idx])


def test_claims_over_several_steps_hold_each_other_vessels_next_pings():
    """``sensing.claims_steps`` 3: v0 senses v1's next three pings applied, v1 keeping its
    course (the world's filter from each predicted state to the next), Appendix B update
    by update, by hand; v0's own pings are left out, and a cell two of v1's pings reach
    is updated twice."""
    from world.physics import coast, filter_move

    sc = with_vessels(load_scenario("paper-fig15"), 2).model_copy(deep=True)
    sc.sensing.claims_steps = 3
    w = World(sc, sharing="map")
    for _ in range(3):
        w.step({})
    stim = w.sense("v0")
    expect = w.p_global[stim.idx].copy()
    pos = {int(c): k for k, c in enumerate(stim.idx)}
    st, twice = w.vessels["v1"], 0
    seen = set()
    for _ in range(3):
        st = filter_move(st, coast(st), w.step_m, w.inertia, w.grid.size, w.table.sonar_depths)
        cells, pd = w.ping_pd(st)
        for c, d in zip(cells, pd):
            if int(c) in pos:
                k = pos[int(c)]
                q = expect[k]
                expect[k] = (1 - d) * q / ((1 - d) * q + (1 - w.pfa) * (1 - q))
                twice += int(c) in seen
                seen.add(int(c))
    assert twice > 0
    np.testing.assert_allclose(stim.prob, expect, rtol=1e-12, atol=0)
    one = World(with_vessels(load_scenario("paper-fig15"), 2), sharing="map")
    for _ in range(3):
        one.step({})
    assert (stim.prob < one.sense("v0").prob - 1e-9).sum() >= 10  # three steps claim more than one
