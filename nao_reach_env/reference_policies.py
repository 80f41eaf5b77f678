"""Reference policies that speak stable-baselines3's ``predict`` convention.

`JointSpaceLinePolicy` drives the joints along the straight joint-space line to an inverse-
kinematics solution of the target, ignoring obstacles: the paper's theta_lin, as a policy.
`RandomPolicy` samples the action space.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np

from .controller import SOLVER_GUARD_BAND
from .ik import solve_hand_ik
from .robot_spec import MAX_SPEED_RAD_S, N_JOINTS

__all__ = ["JointSpaceLinePolicy", "RandomPolicy"]


class JointSpaceLinePolicy:
    """Straight joint-space motion to an IK solution of ``desired_goal``; blind to obstacles.

    Args:
        control_dt_s: the env's control period.
        gain_per_s: proportional gain on the joint error (1/s); the action is the joint
            velocity it asks for, as a fraction of each joint's speed limit, all joints scaled
            together so the motion stays on the line.
    """

    def __init__(self, control_dt_s: float = 0.02, gain_per_s: float = 10.0) -> None:
        self.control_dt_s = control_dt_s
        self.gain_per_s = gain_per_s
        self._goal_key: bytes | None = None
        self._goal_q = np.zeros(N_JOINTS)

    def _goal_configuration(self, goal: np.ndarray) -> np.ndarray:
        key = np.asarray(goal, dtype=np.float32).tobytes()
        if key != self._goal_key:
            self._goal_q, _ = solve_hand_ik(np.asarray(goal, dtype=float))
            self._goal_key = key
        return self._goal_q

    def _act(self, q: np.ndarray, goal: np.ndarray) -> np.ndarray:
        velocity = self.gain_per_s * (self._goal_configuration(goal) - q)
        fraction = velocity / (SOLVER_GUARD_BAND * MAX_SPEED_RAD_S)
        peak = np.abs(fraction).max()
        return (fraction / max(peak, 1.0)).astype(np.float32)

    def predict(self, observation: dict[str, np.ndarray], state: Any = None, episode_start: Any = None,
                deterministic: bool = True) -> tuple[np.ndarray, Any]:
        """Actions for one observation or a batch (SB3's convention)."""
        q = np.asarray(observation["observation"], dtype=float)[..., :N_JOINTS]
        goal = np.asarray(observation["desired_goal"], dtype=float)
        if q.ndim == 1:
            return self._act(q, goal), state
        return np.stack([self._act(qi, gi) for qi, gi in zip(q, goal)]), state


class RandomPolicy:
    """Uniformly random actions from an action space (seeded)."""

    def __init__(self, action_space: gym.spaces.Box, seed: int | None = None) -> None:
        self.action_space = action_space
        self.rng = np.random.default_rng(seed)

    def predict(self, observation: dict[str, np.ndarray], state: Any = None, episode_start: Any = None,
                deterministic: bool = True) -> tuple[np.ndarray, Any]:
        """Random actions for one observation or a batch."""
        batch = np.shape(observation["desired_goal"])[:-1]
        low, high = self.action_space.low, self.action_space.high
        return self.rng.uniform(low, high, size=batch + low.shape).astype(np.float32), state
