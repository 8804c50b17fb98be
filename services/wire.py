"""Wire messages (:mod:`schemas.messages`) back into the libraries' objects: what the world
and agent services hand to ``world`` and ``org_agent`` after a message passed its schema."""

from __future__ import annotations

from org_agent.org import Decision
from schemas.messages import DecisionModel, MoveMsg, StimuliMsg, VesselStateModel
from world.physics import Move, VesselState
from world.world import Stimuli

__all__ = ["vessel_state", "stimuli", "move", "decision"]


def vessel_state(m: VesselStateModel) -> VesselState:
    return VesselState(m.position, m.velocity, m.heading_deg, m.sonar_depth_m, m.iteration)


def stimuli(m: StimuliMsg) -> Stimuli:
    return Stimuli(m.iteration, vessel_state(m.vessel), m.idx, m.pos, m.dist, m.bearing, m.dtheta, m.se, m.prob,
                   m.last_iter, m.rxss, m.others, list(m.other_ids), m.others_vel)


def move(m: MoveMsg) -> Move:
    return Move(velocity=m.velocity, sonar_depth_m=m.sonar_depth_m, attention=m.attention)


def decision(m: DecisionModel, mv: Move, iteration: int) -> Decision:
    return Decision(mv, iteration, m.n_sensed, m.n_reacting, m.winners, m.winner_indicator, m.winner_strengths,
                    m.rule_ids, m.centroid, m.intended, m.requested, m.lt_goals, [tuple(t) for t in m.lt_trace],
                    m.predicted_change, m.prob_scale)
