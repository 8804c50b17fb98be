"""The planner interface.

A planner sees the world as a vessel's planner would: each iteration it is asked for one
intended :class:`world.Move` per live vessel, in vessel-id order, and the world applies
the environment filter (constant speed, inertia, stay inside) to it exactly as it does
to an ORG's move. A planner may read the world model (the P_ND map the vessel senses,
the SE table, the physics) and predict with it, but never changes it.
"""

from __future__ import annotations

from abc import ABC, abstractmethod

from world.physics import Move

__all__ = ["Planner", "sonar_choice"]


def sonar_choice(world, sonar_depth_m):
    """(the depth a baseline sails at, None for each vessel's own; the sweep width W there,
    None for the vessels' own depth, left to the planner). ``sonar_depth_m``: None (each
    vessel's depth, as the scenario starts it), ``"widest"`` (the table's depth where W is
    widest: what a human picking one depth for the whole search would choose) or a depth
    in metres (snapped to the table's)."""
    from world.physics import snap_sonar_depth
    from world.sweep import sweep_width, widest_sweep

    if sonar_depth_m is None:
        return None, None
    if sonar_depth_m == "widest":
        sw = widest_sweep(world)
        return sw.sonar_depth_m, sw.width_m
    if isinstance(sonar_depth_m, str):
        raise ValueError(f"sonar_depth_m {sonar_depth_m!r}: a depth in metres, 'widest' or none")
    d = snap_sonar_depth(float(sonar_depth_m), world.table.sonar_depths)
    return d, sweep_width(world, d).width_m


class Planner(ABC):
    name: str = "planner"
    #: the sonar depth the planner sails at (:func:`sonar_choice`); None: each vessel's own
    depth: float | None = None

    def sonar_depth(self, st) -> float:
        """The sonar depth to ask for from vessel state ``st``."""
        return st.sonar_depth_m if self.depth is None else self.depth

    def reset(self, world) -> None:
        """Called once after ``world.reset``, before the first iteration."""

    @abstractmethod
    def decide(self, vid: str, stim, world) -> Move:
        """The intended move of vessel ``vid`` given what it senses (``world.sense(vid)``)."""

    def moves(self, world) -> dict[str, Move]:
        """Intended moves of every live vessel this iteration, decided in id order."""
        return {vid: self.decide(vid, world.sense(vid), world) for vid in sorted(world.active)}

    def params(self) -> dict:
        """What the run summary records about the planner's set-up."""
        return {}
