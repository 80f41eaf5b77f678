"""From a normalised action to the joint velocity command sent to the servos.

The arm's joints are torque-limited position servos that track the integrated velocity command
(`simulation.ArmSimulation`). A command that asks a torque-limited joint to change speed
instantly saturates its motor, and the reaction of one saturated joint on the others can then
drive them past their speed limits. The command is therefore shaped before it reaches the motors:

1. the action in [-1, 1] scales each joint's speed limit (times a safety fraction, and a 5 %
   guard band: under bang-bang commands the joints' reactions on each other still push a joint
   up to about 3 % past its command);
2. its change per control period is bounded by an acceleration limit;
3. near a position limit it is bounded so the joint can brake (at ``brake_rad_s2``) and stop
   ``limit_margin_rad`` inside the limit, and so it cannot reach that point within one period.

This runs every control step, on four numbers, so it is written in plain Python floats: numpy's
per-call overhead would dominate.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass
from typing import Sequence

import numpy as np

from .robot_spec import LOWER_RAD, MAX_SPEED_RAD_S, UPPER_RAD

__all__ = ["ServoLimits", "shape_velocity_command", "SOLVER_GUARD_BAND"]

SOLVER_GUARD_BAND = 0.95
_LOWER = [float(v) for v in LOWER_RAD]
_UPPER = [float(v) for v in UPPER_RAD]


@dataclass(frozen=True)
class ServoLimits:
    """Limits of the joint velocity command."""

    speed_fraction: float = 1.0
    max_acceleration_rad_s2: float = 50.0
    brake_rad_s2: float = 25.0
    limit_margin_rad: float = 0.03

    def __post_init__(self) -> None:
        if not 0.0 < self.speed_fraction <= 1.0:
            raise ValueError(f"speed_fraction={self.speed_fraction} must be in (0, 1]")
        for name in ("max_acceleration_rad_s2", "brake_rad_s2"):
            value = getattr(self, name)
            if not (np.isfinite(value) and value > 0):
                raise ValueError(f"{name}={value} must be positive and finite")
        if not 0.0 <= self.limit_margin_rad < 0.1:
            raise ValueError(f"limit_margin_rad={self.limit_margin_rad} must be in [0, 0.1)")

    @property
    def speed_limit_rad_s(self) -> tuple[float, ...]:
        """The largest speed ever commanded, per joint (rad/s)."""
        return tuple(float(self.speed_fraction * SOLVER_GUARD_BAND * v) for v in MAX_SPEED_RAD_S)


@functools.lru_cache(maxsize=32)
def _prepared(limits: ServoLimits) -> tuple[tuple[float, float, float], ...]:
    """Per joint: the lowest and highest angle the command may approach (limits less the margin), the speed limit."""
    m = limits.limit_margin_rad
    return tuple((lo + m, hi - m, v) for lo, hi, v in zip(_LOWER, _UPPER, limits.speed_limit_rad_s))


def shape_velocity_command(action: Sequence[float], previous_rad_s: Sequence[float], q_rad: Sequence[float],
                           dt_s: float, limits: ServoLimits) -> list[float]:
    """The velocity command (rad/s, one per joint) for ``action`` in [-1, 1]^4, given the previous command and q."""
    step = limits.max_acceleration_rad_s2 * dt_s
    brake = 2.0 * limits.brake_rad_s2
    out = []
    if isinstance(action, np.ndarray):
        action = action.tolist()
    for a, v_prev, q, (low, high, v_max) in zip(action, previous_rad_s, q_rad, _prepared(limits)):
        a = -1.0 if a < -1.0 else (1.0 if a > 1.0 else a)
        v = a * v_max
        if v < v_prev - step:
            v = v_prev - step
        elif v > v_prev + step:
            v = v_prev + step
        if v > 0.0:  # room to brake before the upper limit, and not past it within a period
            room = high - q if high > q else 0.0
            cap = min(math.sqrt(brake * room), room / dt_s)
            if v > cap:
                v = cap
        elif v < 0.0:
            room = q - low if q > low else 0.0
            cap = min(math.sqrt(brake * room), room / dt_s)
            if v < -cap:
                v = -cap
        out.append(v)
    return out
