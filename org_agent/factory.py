"""Building ORGs for a world: the property space from the scenario, the SE table and the
sonar's sweep width."""

from __future__ import annotations

import math

from org_agent.org import Org
from org_agent.properties import PropertySpace

__all__ = ["space_for", "sir_reach_for", "make_org", "org_from_state"]


def space_for(scenario, table, sweep_width: float | None = None, sir_reach: float = 0.0) -> PropertySpace:
    return PropertySpace.from_scenario(scenario, table.se_min, table.se_max, sweep_width, sir_reach)


def sir_reach_for(scenario, world, vessel_id: str) -> float:
    """The SE instinct 4 aims at: the ``org.sir_reach_quantile`` of the SE at the reach
    (:func:`world.sweep.se_at_reach`; +6.3 dB for the 3 km sonars at 0.95), floored at
    0 dB (the SE where Pd(SE) is steepest), so a sonar whose SE falls below 0 inside its
    reach keeps the instinct's 0 dB. A fleet's vessels keep 0 dB without
    ``org.fleet_reach_aim``; with it, water they have searched carries no signal excess
    (:class:`org_agent.sensing.SensedBatch`'s ``searched_sir``), since aimed at the reach,
    far water another vessel claims would rank below searched water at the aim
    (docs/notes-search.md sections 37 and 42)."""
    from world.sweep import se_at_reach

    if len(scenario.vessels) > 1 and not scenario.org.fleet_reach_aim:
        return 0.0
    return max(0.0, se_at_reach(world, vessel_id, scenario.org.sir_reach_quantile))


def make_org(scenario, world, vessel_id: str, seed: int | None = None, sweep_width: float | None = None,
             designer_rules: bool = True, sir_reach: float | None = None) -> Org:
    """An ORG for ``vessel_id``; ``sweep_width`` (m) is estimated from the world's sonar
    (:func:`world.sweep.sweep_width_estimate`) and ``sir_reach`` (dB) from its SE table
    (:func:`sir_reach_for`) unless given. ``designer_rules`` False: its memory starts
    empty (:class:`Org`), for a state to be loaded into it."""
    from world.sweep import sweep_width_estimate

    idx = world.vessel_ids.index(vessel_id)
    if sweep_width is None:
        sweep_width = sweep_width_estimate(world, vessel_id)
    if sir_reach is None:
        sir_reach = sir_reach_for(scenario, world, vessel_id)
    return Org(scenario, vessel_id, idx, space_for(scenario, world.table, sweep_width, sir_reach), world.grid.n,
               seed, designer_rules)


def org_from_state(scenario, world, state: dict) -> Org:
    """The ORG whose state is ``state``: its memory is the state's alone (the designer's
    rules are not learned first only to be replaced)."""
    for key in ("sweep_width_m", "sir_reach_db"):  # what the ORG knows of its sonar
        v = state.get(key)
        if v is not None and (isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v)
                              or v < 0):
            raise ValueError(f"ORG state: {key} {v!r} is not a finite number >= 0")
    org = make_org(scenario, world, state["vessel_id"], state["seed"], state.get("sweep_width_m"),
                   designer_rules=False, sir_reach=state.get("sir_reach_db"))
    org.load_state(state)
    return org
