"""The search loop in one process: every vessel's ORG against the world, lockstep.

Per iteration, for each vessel in id order: speculate when due, sense, decide; then the
world applies all moves and pings at once; then each ORG learns from its filtered state.
The world service runs the same order over Zenoh, so both write the same summary.
"""

from __future__ import annotations

import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

from org_agent.agent import VesselAgent
from org_agent.speculation import in_process_runner
from services.runs.progress import iteration_bar
from services.runs.run_folder import Recorder, scenario_area, winner_properties
from services.worker import pool_runner
from world.sonar import build_sonar
from world.world import World

__all__ = ["run_local", "share_rules"]


def share_rules(agents: dict, iteration: int) -> None:
    """``map+rules``: after each iteration every ORG offers the rules it found by
    speculation and not shared yet; the others LEARN them, senders and receivers in
    vessel-id order."""
    offers = [(vid, agents[vid].org.fresh_rules()) for vid in sorted(agents)]
    for vid in sorted(agents):
        for sender, rules in offers:
            if sender != vid and rules:
                agents[vid].org.learn_shared(rules, sender, iteration)


def run_local(scenario, out_dir: str | Path, seed: int | None = None, iterations: int | None = None,
              sharing: str = "map", progress: bool = False, plots: bool = True) -> dict:
    """Run the search in this process and write the run folder; returns summary.json."""
    t0 = time.perf_counter()
    if seed is not None:
        scenario.run.seed = seed
    if iterations is not None:
        scenario.run.iterations = iterations
    table = build_sonar(scenario, progress=progress)
    world = World(scenario, table, sharing=sharing)
    world.reset(scenario.run.seed)
    pool = ProcessPoolExecutor(max_workers=2) if scenario.speculation.processes else None
    runner = pool_runner(scenario, pool) if pool else in_process_runner(scenario, table)
    agents = {vid: VesselAgent(scenario, world, vid, runner, sharing) for vid in world.vessel_ids}
    rec = Recorder(scenario, world, out_dir, planner="org", sharing=sharing)
    bar = iteration_bar(scenario.run.iterations, f"{scenario.name} x{len(agents)}", progress)
    area = scenario_area(scenario)  # what each winner's EDGE is measured from
    try:
        while rec.stop_reason() is None:  # the horizon, or run.until_p / run.until_iteration
            decisions, moves, sensed = {}, {}, {}
            for vid in world.vessel_ids:
                ag = agents[vid]
                stim = world.sense(vid)
                d, entry = ag.act(stim, world.snapshot)
                if entry is not None:
                    rec.speculation(entry)
                decisions[vid], moves[vid] = d, d.move
                sensed[vid] = winner_properties(stim, d.winners, d.prob_scale, area, scenario.org.claim_nearer,
                                                scenario.org.claim_ahead_steps)
            states = world.step(moves)
            for vid, ag in agents.items():
                ag.learn(states[vid])
            if sharing == "map+rules":
                share_rules(agents, world.iteration)
            for vid, ag in agents.items():
                rec.rule_events(vid, ag.org.core.take_events())
                rec.rulebase(vid, world.iteration, ag.org.rule_base())
            rec.iteration(world.iteration, states, moves, decisions, sensed=sensed)
            bar.update(1)
            bar.set_postfix(mean_p=f"{world.mean_p():.3f}")
    finally:
        bar.close()
        if pool:
            pool.shutdown()
    rulebases = {vid: ag.org.rule_base() for vid, ag in agents.items()}
    return rec.finish(time.perf_counter() - t0, rulebases, plots=plots)
