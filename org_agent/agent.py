"""One vessel's ORG with its speculation, as both the local loop and the agent service
drive it: ``act`` on what the vessel senses, ``learn`` from the filtered state."""

from __future__ import annotations

import time
from typing import Callable

from org_agent.factory import make_org
from org_agent.speculation import Runner, speculate

__all__ = ["VesselAgent"]


class VesselAgent:
    def __init__(self, scenario, world, vessel_id: str, runner: Runner, sharing: str = "map",
                 seed: int | None = None):
        self.scenario = scenario
        self.vessel_id = vessel_id
        self.sharing = sharing
        self.org = make_org(scenario, world, vessel_id, seed)
        self.runner = runner
        self.spec_wall_s = 0.0

    def speculation_due(self, iteration: int) -> bool:
        s = self.scenario.speculation
        return s.enabled and iteration > 0 and iteration % s.interval == 0

    def act(self, stim, snapshot: Callable[[], object]):
        """(Decision, speculation log entry or None). ``snapshot`` is called only when a
        speculation is due, so a remote world is asked only then."""
        entry = None
        if self.speculation_due(stim.iteration):
            t0 = time.perf_counter()
            entry = speculate(self.org, snapshot(), self.sharing, self.runner)
            dt = time.perf_counter() - t0
            entry["wall_s"] = dt
            self.spec_wall_s += dt
        return self.org.decide(stim), entry

    def learn(self, filtered):
        return self.org.observe(filtered)
