"""Reference policies that speak stable-baselines3's ``predict`` convention.

`JointSpaceLinePolicy` drives the joints along the straight joint-space line to an inverse-
kinematics solution of the target, ignoring obstacles: the paper's theta_lin, as a policy.
`RandomPolicy` samples the action space.
"""

from __future__ import annotations

import math
from typing import Any

import gymnasium as gym
import numpy as np

from .checks import real_array
from .controller import SOLVER_GUARD_BAND
from .ik import solve_hand_ik
from .features import feature_size
from .observation import ARM_SIZE, BOX_SIZE, ObservationLayout
from .robot_spec import MAX_SPEED_RAD_S, N_JOINTS

__all__ = ["JointSpaceLinePolicy", "RandomPolicy"]


def _positive(name: str, value: Any) -> float:
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise ValueError(f"{name}={value!r} must be a positive real number, not {type(value).__name__}")
    if not (math.isfinite(value) and value > 0):
        raise ValueError(f"{name}={value!r} must be positive and finite")
    return float(value)


def _check_observation(observation: Any, need_vector: bool) -> tuple[np.ndarray | None, np.ndarray]:
    """The ``observation`` vector(s) (..., size) and ``desired_goal`` (..., 3) of a (batched) dict observation."""
    if not isinstance(observation, dict):
        raise ValueError(f"observation must be a dict with 'observation' and 'desired_goal', not "
                         f"{type(observation).__name__}")
    if "desired_goal" not in observation or (need_vector and "observation" not in observation):
        raise ValueError(f"observation has keys {sorted(observation)}; expected 'observation' and 'desired_goal'")
    goal = real_array("observation['desired_goal']", observation["desired_goal"], finite=True)
    if goal.ndim not in (1, 2) or goal.shape[-1] != 3:
        raise ValueError(f"observation['desired_goal'] has shape {goal.shape}; expected (3,) or (n, 3)")
    if not need_vector:
        return None, goal
    vector = real_array("observation['observation']", observation["observation"], finite=True)
    if vector.ndim != goal.ndim or vector.shape[:-1] != goal.shape[:-1]:
        raise ValueError(f"observation['observation'] has shape {vector.shape} and observation['desired_goal'] "
                         f"{goal.shape}; expected (size,) and (3,), or (n, size) and (n, 3)")
    _check_size(vector.shape[-1])
    return vector, goal


def _check_size(size: int) -> None:
    """ValueError unless ``size`` is a NaoReach observation's, raw or with the arm features appended."""
    for n in range(0, max(size, 0) // BOX_SIZE + 1):
        layout = ObservationLayout(n)
        if size in (layout.size, layout.size + feature_size(n)):
            return
    raise ValueError(f"observation['observation'] has {size} values; expected a NaoReach observation "
                     f"({ARM_SIZE} + {BOX_SIZE} per box slot, or that with the arm features appended)")


class JointSpaceLinePolicy:
    """Straight joint-space motion to an IK solution of ``desired_goal``; blind to obstacles.

    Args:
        control_dt_s: the env's control period.
        gain_per_s: proportional gain on the joint error (1/s); the action is the joint
            velocity it asks for, as a fraction of each joint's speed limit, all joints scaled
            together so the motion stays on the line.
    """

    def __init__(self, control_dt_s: float = 0.02, gain_per_s: float = 10.0) -> None:
        self.control_dt_s = _positive("control_dt_s", control_dt_s)
        self.gain_per_s = _positive("gain_per_s", gain_per_s)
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
        """Actions for one observation or a batch (SB3's convention); ``ValueError`` on a malformed observation."""
        vector, goal = _check_observation(observation, need_vector=True)
        q = vector[..., :N_JOINTS]
        if q.ndim == 1:
            return self._act(q, goal), state
        return np.stack([self._act(qi, gi) for qi, gi in zip(q, goal)]), state


class RandomPolicy:
    """Uniformly random actions from a bounded ``Box`` action space (seeded)."""

    def __init__(self, action_space: gym.spaces.Box, seed: int | None = None) -> None:
        if not isinstance(action_space, gym.spaces.Box):
            raise ValueError(f"action_space={action_space!r} must be a gymnasium.spaces.Box")
        if not (np.isfinite(action_space.low).all() and np.isfinite(action_space.high).all()):
            raise ValueError(f"action_space={action_space} must be bounded to sample uniformly")
        if seed is not None and (isinstance(seed, (bool, np.bool_)) or not isinstance(seed, (int, np.integer))
                                 or seed < 0):
            raise ValueError(f"seed={seed!r} must be None or a non-negative int")
        self.action_space = action_space
        self.rng = np.random.default_rng(seed)

    def predict(self, observation: dict[str, np.ndarray], state: Any = None, episode_start: Any = None,
                deterministic: bool = True) -> tuple[np.ndarray, Any]:
        """Random actions for one observation or a batch; ``ValueError`` on a malformed observation."""
        _, goal = _check_observation(observation, need_vector=False)
        batch = goal.shape[:-1]
        low, high = self.action_space.low, self.action_space.high
        return self.rng.uniform(low, high, size=batch + low.shape).astype(np.float32), state
