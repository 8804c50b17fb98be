"""What sharing buys a fleet whose vessels cannot see each other (issue 9's harbour
target, docs/notes-search.md section 38).

The harbour fleet (harbour-x3: three vessels leaving within 600 m of each other,
T_physical 6 km). Under sharing `none` the shipped ORG senses the other vessels within
T_physical, so its separation instincts and claims by nearness spread the fleet without a
link. With `sensing.sense_other_vessels` off a vessel's sensors detect no other vessel:
under `none` each ORG then knows only the map its own pings left. With a shared map the
fleet's positions come over the link whatever the option says.
"""

import dataclasses
import itertools
import json
import math

import numpy as np

from world.scenarios import load_scenario


def _run(tmp_path, tag: str, sharing: str, see: bool = True, rules: bool = True, predicted_pings: bool = True,
         iterations: int = 150):
    from services.runs.local import run_local

    sc = load_scenario("harbour-x3")
    sc.speculation.enabled = False  # the rules alone: speculation is measured in the bench
    sc.sensing.sense_other_vessels = see
    if not rules:  # nothing of the others reaches the rules: no separation, no claims
        sc.org.separation = False
        sc.org.claim_nearer = 1.0
    sc.sensing.claims = predicted_pings
    summary = run_local(sc, tmp_path / tag, iterations=iterations, sharing=sharing, plots=False)
    rows = [json.loads(x) for x in (tmp_path / tag / "trajectory.jsonl").read_text().splitlines()]
    return summary, rows


def _mean_pair_at(rows, iteration: int) -> float:
    pos = {r["vessel"]: r["position"][:2] for r in rows if r["iteration"] == iteration}
    pairs = [math.dist(pos[a], pos[b]) for a, b in itertools.combinations(sorted(pos), 2)]
    return sum(pairs) / len(pairs)


def _place(w, xy: dict) -> None:
    """Put the world's vessels at these (x, y), each keeping its velocity and depth."""
    for vid, (x, y) in xy.items():
        w.vessels[vid] = dataclasses.replace(w.vessels[vid], position=(x, y, 0.0), iteration=w.iteration)


def test_a_vessel_that_cannot_see_the_others_senses_none_of_them_without_a_link():
    """Positions by hand: v0 at (9, 3) km, v1 2 km east of it (inside T_physical, 6 km),
    v2 10 km north (beyond it, inside T_virtual, 16 km)."""
    from world.world import World

    sc = load_scenario("harbour-x3")
    sensed = {}
    x, y = 9000.0, 3000.0
    for sharing in ("none", "map"):
        for see in (True, False):
            sc.sensing.sense_other_vessels = see
            w = World(sc, sharing=sharing)
            _place(w, {"v0": (x, y), "v1": (x + 2000.0, y), "v2": (x, y + 10000.0)})
            st = w.sense("v0")
            sensed[sharing, see] = list(st.other_ids)
            assert st.others.shape == (len(st.other_ids), 3) and st.others_vel.shape == st.others.shape
            if st.other_ids:
                assert np.allclose(st.others[0][:2], (x + 2000.0, y))
    assert sensed["none", True] == ["v1"]  # its own sensors: within T_physical
    assert sensed["none", False] == []  # no link, no sensor: nothing
    assert sensed["map", True] == sensed["map", False] == ["v1", "v2"]  # over the link, within T_virtual


def test_without_a_link_a_vessel_senses_its_own_last_pings_only():
    """v0 at (3, 9) km and v1 10 km east of it; after one step (at most 400 m each) each
    has pinged the cells within T_physical (6 km) of it. The cells within 3 km of v1 then
    lie at least 10 - 0.8 - 3 = 6.2 km from v0: beyond its reach, inside its T_virtual
    (16 km). Under `none` v0 senses them as never pinged, at the prior (its own map and
    last pings); with a shared map as pinged at iteration 1, below the prior."""
    from world.physics import coast
    from world.world import World

    sc = load_scenario("harbour-x3")
    seen = {}
    for sharing in ("none", "map"):
        w = World(sc, sharing=sharing)
        _place(w, {"v0": (3000.0, 9000.0), "v1": (13000.0, 9000.0), "v2": (3000.0, 1000.0)})
        w.step({vid: coast(w.vessels[vid]) for vid in w.vessel_ids})
        st = w.sense("v0")
        v1 = w.vessels["v1"].position
        near_v1 = np.hypot(st.pos[:, 0] - v1[0], st.pos[:, 1] - v1[1]) < 3000.0
        assert np.count_nonzero(near_v1) > 0 and np.all(st.dist[near_v1] > 6000.0)
        seen[sharing] = (st.last_iter[near_v1], st.prob[near_v1], w.prior.take(st.idx[near_v1]))
    last, prob, prior = seen["none"]
    assert np.all(last == 0) and np.allclose(prob, prior)  # v1's pings are not v0's
    last, prob, prior = seen["map"]
    assert np.all(last == 1) and np.all(prob < prior)


def test_sharing_the_map_pays_where_the_vessels_cannot_see_each_other(tmp_path):
    """Issue 9's ratio, t90 with `map` at most 0.8 of t90 with `none`, holds for vessels
    that cannot see each other. The mechanism shows after 30 iterations (12 km sailed
    each): the vessels that share are farther apart than the sonar's reach T_physical on
    average, and those that do not stay within half of it (they left within 600 m of each
    other, and the same rules on nearly the same map give nearly the same moves)."""
    alone, rows_alone = _run(tmp_path, "none-blind", "none", see=False)
    shared, rows_shared = _run(tmp_path, "map", "map", see=False)
    t_phys = load_scenario("harbour-x3").sensing.t_physical_m
    assert alone["t90"] is not None and shared["t90"] is not None
    assert shared["t90"] <= 0.8 * alone["t90"], (shared["t90"], alone["t90"])
    assert _mean_pair_at(rows_alone, 30) < 0.5 * t_phys
    assert _mean_pair_at(rows_shared, 30) > t_phys


def test_the_shared_map_alone_spreads_the_fleet(tmp_path):
    """The same ratio with nothing of the other vessels in the rules (no separation
    instincts, no claims by nearness, no predicted pings): what is left under `map` is the
    shared map itself, in which water another vessel cleared ranks low. A vessel that
    sensed its own pings' map under `map` would sail as under `none`."""
    alone, _ = _run(tmp_path, "none-norules", "none", see=False, rules=False, predicted_pings=False)
    shared, _ = _run(tmp_path, "map-norules", "map", see=False, rules=False, predicted_pings=False)
    assert alone["t90"] is not None and shared["t90"] is not None
    assert shared["t90"] <= 0.8 * alone["t90"], (shared["t90"], alone["t90"])
