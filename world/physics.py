"""Vessel physics: the environment filter (Decision.m, envFilter; SPEC section 2).

- constant speed: a requested velocity of any other magnitude is set to the step
  s = speed * dt, keeping its direction (a zero request keeps the previous direction);
- inertia: v = (1 - w) v_requested + w v_previous, w = 0.6;
- the vessel stays at the surface (z = 0) and inside the area;
- the sonar depth is clamped to the supported range and snapped to a tabulated depth.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

__all__ = ["VesselState", "Move", "InvalidMove", "filter_move", "coast", "snap_sonar_depth", "heading_deg"]


class InvalidMove(ValueError):
    """A move that no vessel can make (non-finite numbers)."""


@dataclass(frozen=True)
class VesselState:
    """A vessel's physical state; velocity is the displacement of the last step (m)."""

    position: tuple[float, float, float]
    velocity: tuple[float, float, float]
    heading_deg: float
    sonar_depth_m: float
    iteration: int = 0

    def to_dict(self) -> dict:
        return {"position": list(self.position), "velocity": list(self.velocity),
                "heading_deg": self.heading_deg, "sonar_depth_m": self.sonar_depth_m,
                "iteration": self.iteration}

    @classmethod
    def from_dict(cls, d: dict) -> "VesselState":
        return cls(tuple(float(v) for v in d["position"]), tuple(float(v) for v in d["velocity"]),
                   float(d["heading_deg"]), float(d["sonar_depth_m"]), int(d.get("iteration", 0)))


@dataclass(frozen=True)
class Move:
    """What an ORG asks of its vessel for one iteration."""

    velocity: tuple[float, float]  # requested displacement per step (m), any magnitude
    sonar_depth_m: float
    attention: int = 10
    extra: dict = field(default_factory=dict, compare=False)

    def validate(self) -> "Move":
        vals = [*self.velocity, self.sonar_depth_m]
        if len(self.velocity) != 2 or not all(isinstance(v, (int, float)) and math.isfinite(v) for v in vals):
            raise InvalidMove(f"move has non-finite or malformed values: velocity={self.velocity}, "
                              f"sonar_depth_m={self.sonar_depth_m}")
        return self


def heading_deg(vx: float, vy: float, default: float = 0.0) -> float:
    """Heading as a math angle (counter-clockwise from east, degrees, (-180, 180])."""
    if vx == 0 and vy == 0:
        return default
    return math.degrees(math.atan2(vy, vx))


def snap_sonar_depth(depth_m: float, supported) -> float:
    s = np.asarray(supported, dtype=float).ravel().tolist()
    d = min(max(depth_m, min(s)), max(s))
    best = min(range(len(s)), key=lambda k: abs(s[k] - d))  # the first of equals, as argmin
    return s[best]


def _clip(x: float, lo: float, hi: float) -> float:
    """np.clip of one float: NaN stays NaN, -0.0 at a bound of 0.0 becomes the bound."""
    if x != x:
        return x
    x = x if x > lo else lo
    return x if x < hi else hi


def filter_move(state: VesselState, move: Move, step_m: float, inertia: float,
                size: tuple[float, float, float], sonar_depths: np.ndarray) -> VesselState:
    """The filtered state transition of one vessel. Component by component in Python
    floats: the operations numpy applies element by element to the 2-vectors, so the same
    bits (the magnitude through numpy's hypot, the zero request's direction through
    numpy's cos and sin)."""
    move.validate()
    rx, ry = float(move.velocity[0]), float(move.velocity[1])
    px, py = float(state.velocity[0]), float(state.velocity[1])
    mag = float(np.hypot(rx, ry))
    if mag == 0.0:
        h = math.radians(state.heading_deg)
        vreq = np.array([math.cos(h), math.sin(h)]) * step_m
        rx, ry = float(vreq[0]), float(vreq[1])
    elif mag != step_m:
        rx, ry = rx / mag * step_m, ry / mag * step_m
    w = 1.0 - inertia
    vx, vy = w * rx + inertia * px, w * ry + inertia * py
    x0, y0 = float(state.position[0]), float(state.position[1])
    cx, cy = _clip(x0 + vx, 0.0, float(size[0])), _clip(y0 + vy, 0.0, float(size[1]))
    vx, vy = cx - x0, cy - y0
    return VesselState(
        position=(cx, cy, 0.0),
        velocity=(vx, vy, 0.0),
        heading_deg=heading_deg(vx, vy, state.heading_deg),
        sonar_depth_m=snap_sonar_depth(move.sonar_depth_m, sonar_depths),
        iteration=state.iteration + 1,
    )


def coast(state: VesselState) -> Move:
    """The move of a vessel that did not answer: keep going as it was."""
    return Move(velocity=(state.velocity[0], state.velocity[1]), sonar_depth_m=state.sonar_depth_m)

