"""A registered return is not a long-term goal (``org.goals_skip_returns``, on by default).

A false target (SPEC section 2) keeps its P_ND at the prior whatever the pings: Pd is 0
where a return is registered. VI.C.1's dynamic goal is the best-ranked stimulus beyond
T_physical, and a remembered goal stops attracting only when its P_ND has been reduced;
so a goal learned at a false target would draw the vessel for the rest of the run. With
the option such a stimulus is passed over when the goal is chosen (and only then: it
still ranks and reacts like any cell)."""

import numpy as np

from org_agent.factory import make_org
from schemas.scenario import Scenario
from world.world import World

from goal_helpers import first_goal, goal_cells

T_PHYS = 3000.0


def _scenario(false_targets=(), **org):
    return Scenario.model_validate({
        "grid": {"size_m": [24000.0, 16000.0, 195.0], "prior": 0.5, "false_targets": [list(f) for f in false_targets]},
        "sensing": {"t_physical_m": T_PHYS, "t_virtual_m": 16000.0},
        "org": dict(org), "speculation": {"enabled": False},
        "vessels": [{"id": "v0", "start_m": [4000.0, 8000.0, 0.0], "heading_deg": 0.0}]})


def test_a_false_target_where_the_goal_would_be_is_passed_over():
    # the goal the ORG picks in open water: the best-ranked stimulus beyond T_physical
    w0, stim0, _, c0 = first_goal(_scenario())
    i0 = int(np.flatnonzero(stim0.idx == c0)[0])
    assert stim0.dist[i0] > T_PHYS
    ft = tuple(int(v) for v in w0.grid.unflat(c0))
    # the same cell holds a false target: at the prior it ranks as before (no instinct
    # names RXSS), so without the option it is still the goal
    _, _, _, c_off = first_goal(_scenario([ft], goals_skip_returns=False))
    assert c_off == c0
    # with the option the goal is another cell: no return there, beyond T_physical
    _, stim, _, c_on = first_goal(_scenario([ft], goals_skip_returns=True))
    assert c_on != c0
    j = int(np.flatnonzero(stim.idx == c_on)[0])
    assert not stim.rxss[j] and stim.dist[j] > T_PHYS


def test_the_default_passes_returns_over():
    assert _scenario().org.goals_skip_returns is True


def test_when_every_far_stimulus_is_a_return_no_goal_is_learned():
    """A 1 x 1 km column 4.5 km away as the only far water: mark its four cells as false
    targets and nothing beyond T_physical is left to remember."""
    sc = Scenario.model_validate({
        "grid": {"size_m": [6000.0, 1000.0, 195.0], "prior": 0.5,
                 "false_targets": [[5, 0, k] for k in range(4)]},
        "sensing": {"t_physical_m": 4000.0, "t_virtual_m": 16000.0},
        "speculation": {"enabled": False},
        "vessels": [{"id": "v0", "start_m": [500.0, 500.0, 0.0], "heading_deg": 0.0}]})
    w = World(sc)
    stim = w.sense("v0")
    far = stim.dist > 4000.0
    assert far.any() and stim.rxss[far].all()  # the set-up: every far stimulus is a return
    org = make_org(sc, w, "v0")
    org.decide(stim)
    assert goal_cells(org) == []
    sc_off = sc.model_copy(update={"org": sc.org.model_copy(update={"goals_skip_returns": False})})
    org_off = make_org(sc_off, World(sc_off), "v0")
    org_off.decide(World(sc_off).sense("v0"))
    assert len(goal_cells(org_off)) == 1 and w.rxss[goal_cells(org_off)[0]]


def test_no_false_target_is_ever_learned_as_a_goal_over_a_run():
    """The random scenario of seed 1 (one vessel, three false targets, T_physical 6 km),
    80 iterations; every goal handed to LEARN is recorded (LEARN itself runs as always).
    Without the option some are false targets (a return keeps the prior, so it ranks
    high once the water around it is searched), with it none is."""
    from world.scenario_random import random_scenario

    base = random_scenario(1)
    learned = {}
    for skip in (False, True):
        sc = base.model_copy(deep=True)
        sc.org.goals_skip_returns = skip
        sc.speculation.enabled = False
        w = World(sc)
        orgs = {v.id: make_org(sc, w, v.id) for v in sc.vessels}
        cells = []
        for org in orgs.values():
            def recording(mo, iteration, _learn=org.core.learn):
                if mo.origin == "goal":
                    cells.append(mo.cell)
                return _learn(mo, iteration)
            org.core.learn = recording
        for _ in range(80):
            moves = {vid: org.decide(w.sense(vid)).move for vid, org in orgs.items()}
            for vid, state in w.step(moves).items():
                orgs[vid].observe(state)
        learned[skip] = cells
    assert len(learned[True]) >= 40  # goals are learned all along
    assert any(w.rxss[c] for c in learned[False])
    assert not any(w.rxss[c] for c in learned[True])
