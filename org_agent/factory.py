"""Building ORGs for a world: the property space from the scenario, the SE table and the
sonar's sweep width."""

from __future__ import annotations

from org_agent.org import Org
from org_agent.properties import PropertySpace

__all__ = ["space_for", "make_org", "org_from_state"]


def space_for(scenario, table, sweep_width: float | None = None) -> PropertySpace:
    return PropertySpace.from_scenario(scenario, table.se_min, table.se_max, sweep_width)


def make_org(scenario, world, vessel_id: str, seed: int | None = None, sweep_width: float | None = None,
             designer_rules: bool = True) -> Org:
    """An ORG for ``vessel_id``; ``sweep_width`` (m) is estimated from the world's sonar
    (:func:`world.sweep.sweep_width_estimate`) unless given. ``designer_rules`` False:
    its memory starts empty (:class:`Org`), for a state to be loaded into it."""
    from world.sweep import sweep_width_estimate

    idx = world.vessel_ids.index(vessel_id)
    if sweep_width is None:
        sweep_width = sweep_width_estimate(world, vessel_id)
    return Org(scenario, vessel_id, idx, space_for(scenario, world.table, sweep_width), world.grid.n, seed,
               designer_rules)


def org_from_state(scenario, world, state: dict) -> Org:
    """The ORG whose state is ``state``: its memory is the state's alone (the designer's
    rules are not learned first only to be replaced)."""
    org = make_org(scenario, world, state["vessel_id"], state["seed"], state.get("sweep_width_m"),
                   designer_rules=False)
    org.load_state(state)
    return org
