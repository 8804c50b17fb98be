"""The dynamic goal of an ORG whose attention is weak (``org.goal_by_prob_below``, 0.2 by
default; docs/notes-search.md section 23).

VI.C.1's dynamic long-term goal is the best-ranked stimulus beyond T_physical. In the tail
of a search the best-ranked stimuli are poor cells at the sonar's fringe, which the
instincts prefer (SE near 0), and they fire weakly. While the best winner fires below the
threshold, the goal is the most probable stimulus beyond T_physical instead. The cells are
worked out from the world's map by that definition, not from the ORG."""

import numpy as np

from schemas.scenario import Scenario

from goal_helpers import first_goal

T_PHYS = 3000.0


def _scenario(base=0.05, **org):
    """A vessel at (4, 8) km in water at ``base`` P_ND, a hot spot of 0.9 at (18, 8) km,
    14 km off: within T_virtual (16 km), far beyond T_physical (3 km)."""
    return Scenario.model_validate({
        "grid": {"size_m": [24000.0, 16000.0, 195.0], "prior": base,
                 "hotspots": [{"x_m": 18000.0, "y_m": 8000.0, "radius_m": 1500.0, "p": 0.9}]},
        "sensing": {"t_physical_m": T_PHYS, "t_virtual_m": 16000.0},
        "org": dict(org), "speculation": {"enabled": False},
        "vessels": [{"id": "v0", "start_m": [4000.0, 8000.0, 0.0], "heading_deg": 0.0}]})


def _most_probable_far(stim):
    """The stimulus beyond T_physical with the highest P_ND, the lowest index among equals."""
    far = np.where(stim.dist > T_PHYS, stim.prob, -1.0)
    return int(stim.idx[int(np.argmax(far))])


def test_weak_attention_takes_the_most_probable_far_water_as_its_goal():
    _, stim, d, cell = first_goal(_scenario())
    assert 0 < d.winner_indicator[0] < 0.2  # the set-up: the best winner fires weakly
    hot = _most_probable_far(stim)
    i = int(np.flatnonzero(stim.idx == hot)[0])
    assert np.hypot(stim.pos[i, 0] - 18000.0, stim.pos[i, 1] - 8000.0) <= 1500.0  # in the hot spot
    assert stim.prob[i] > 0.5
    assert cell == hot


def test_without_the_option_the_goal_is_the_best_ranked_far_stimulus():
    """Threshold 0 is the seed's rule: the goal is the far stimulus the instincts rank best,
    here low water just beyond T_physical, not the hot spot 14 km off."""
    _, stim, d, cell = first_goal(_scenario(goal_by_prob_below=0.0))
    i = int(np.flatnonzero(stim.idx == cell)[0])
    assert T_PHYS < stim.dist[i] < 8000.0 and stim.prob[i] < 0.1
    assert cell != _most_probable_far(stim)


def test_strong_attention_keeps_the_best_ranked_goal():
    """Uniform P_ND 0.5 (every cell as probable as the best, PROB 1): the best winner fires
    strongly, and the goal is the one the threshold 0 gives."""
    _, _, d, cell = first_goal(_scenario(base=0.5))
    assert d.winner_indicator[0] >= 0.2
    _, _, _, cell_off = first_goal(_scenario(base=0.5, goal_by_prob_below=0.0))
    assert cell == cell_off


def test_the_default_threshold():
    assert _scenario().org.goal_by_prob_below == 0.2
