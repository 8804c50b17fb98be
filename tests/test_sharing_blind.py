"""What sharing the map buys a fleet whose vessels cannot see each other (issue 9's
harbour target, docs/notes-search.md section 38).

The harbour fleet (harbour-x3: three vessels leaving within 600 m of each other, T_physical
6 km) with the separation instincts off and no claims by nearness (`org.claim_nearer` 1):
- under `none` each ORG senses only the map its own pings left, and nothing tells it
  where the others are (`Stimuli.others` feeds only those two mechanisms). Three ORGs on
  the same rules from nearly the same start then make nearly the same decisions, and
  their swaths overlap;
- under `map` each senses the fleet's map: water another vessel has cleared ranks low, and
  so does water its next ping will clear (`sensing.claims`), and the three turn apart.
"""

import itertools
import json
import math

from world.scenarios import load_scenario


def _run(tmp_path, sharing: str, predicted_pings: bool = True, iterations: int = 150):
    from services.runs.local import run_local

    sc = load_scenario("harbour-x3")
    sc.speculation.enabled = False  # the rules alone: speculation is measured in the bench
    sc.org.separation = False
    sc.org.claim_nearer = 1.0
    sc.sensing.claims = predicted_pings
    out = tmp_path / f"{sharing}-{'claims' if predicted_pings else 'map-only'}"
    summary = run_local(sc, out, iterations=iterations, sharing=sharing, plots=False)
    rows = [json.loads(x) for x in (out / "trajectory.jsonl").read_text().splitlines()]
    return summary, rows


def _mean_pair_at(rows, iteration: int) -> float:
    pos = {r["vessel"]: r["position"][:2] for r in rows if r["iteration"] == iteration}
    pairs = [math.dist(pos[a], pos[b]) for a, b in itertools.combinations(sorted(pos), 2)]
    return sum(pairs) / len(pairs)


def test_sharing_the_map_pays_where_the_vessels_cannot_see_each_other(tmp_path):
    """Issue 9's ratio, t90 with `map` at most 0.8 of t90 with `none`, holds for vessels
    that neither sense nor claim each other. The mechanism shows after 30 iterations
    (12 km sailed each): the vessels that share are farther apart than the sonar's reach
    T_physical on average, and those that do not stay within half of it (they left within
    600 m of each other, and the same rules on nearly the same map give nearly the same
    moves)."""
    alone, rows_alone = _run(tmp_path, "none")
    shared, rows_shared = _run(tmp_path, "map")
    t_phys = load_scenario("harbour-x3").sensing.t_physical_m
    assert alone["t90"] is not None and shared["t90"] is not None
    assert shared["t90"] <= 0.8 * alone["t90"], (shared["t90"], alone["t90"])
    # the shared map alone, without the others' predicted next pings, holds it too: a
    # vessel that sensed its own pings' map under `map` would sail as under `none`
    map_only, _ = _run(tmp_path, "map", predicted_pings=False)
    assert map_only["t90"] is not None and map_only["t90"] <= 0.8 * alone["t90"], (map_only["t90"], alone["t90"])
    assert _mean_pair_at(rows_alone, 30) < 0.5 * t_phys
    assert _mean_pair_at(rows_shared, 30) > t_phys
