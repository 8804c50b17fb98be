"""Building ORGs for a world: the property space from the scenario and the SE table."""

from __future__ import annotations

from org_agent.org import Org
from org_agent.properties import PropertySpace

__all__ = ["space_for", "make_org", "org_from_state"]


def space_for(scenario, table) -> PropertySpace:
    return PropertySpace.from_scenario(scenario, table.se_min, table.se_max)


def make_org(scenario, world, vessel_id: str, seed: int | None = None) -> Org:
    idx = world.vessel_ids.index(vessel_id)
    return Org(scenario, vessel_id, idx, space_for(scenario, world.table), world.grid.n, seed)


def org_from_state(scenario, world, state: dict) -> Org:
    org = make_org(scenario, world, state["vessel_id"], state["seed"])
    org.load_state(state)
    return org
