"""Fleets: a scenario with K vessels. If the file gives at least K vessels, the first K
are used as given; otherwise K vessels are spread over the area (see
:func:`world.world.default_starts`)."""

from __future__ import annotations

from schemas.scenario import Scenario, VesselSpec

__all__ = ["with_vessels"]


def with_vessels(scenario: Scenario, k: int) -> Scenario:
    if k < 1:
        raise ValueError(f"a search needs at least one vessel, got {k}")
    sc = scenario.model_copy(deep=True)
    if len(sc.vessels) >= k:
        sc.vessels = sc.vessels[:k]
    else:
        depth = sc.vessels[0].sonar_depth_m if sc.vessels else None
        sc.vessels = [VesselSpec(id=f"v{i}", sonar_depth_m=depth) for i in range(k)]
    return sc
