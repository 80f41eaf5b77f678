"""Arm-to-box features for learning agents: where each part of the arm is, and where the boxes are from it.

The env's observation holds the joint angles and the boxes, but not where the elbow and wrist
are: a network would have to learn the forward kinematics to keep them off a box.
``arm_features`` appends, computed from the observation alone by the analytic kinematics,

- the torso-frame positions of seven points along the arm's capsule axes (shoulder, upper-arm
  middle, elbow, forearm middle, wrist, hand middle, hand): 21 values;
- for each box and each point, the vector from the nearest point of the box (the box inflated by
  the capsule's radius at that point) to the arm point, zero inside, and the signed distance
  minus that radius (negative inside): 4 values per point and box.

Nothing depends on the goal, so HER's relabelled goals stay consistent with the features.
``ArmFeatures`` is the Gymnasium wrapper (usable as the Zoo's ``env_wrapper``); its
``transform_observation`` is the same function, for acting on raw observations.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from .geometry import CAPSULE_RADII_M, capsule_segments
from .robot_spec import N_JOINTS

__all__ = ["ARM_FEATURE_POINTS", "ArmFeatures", "arm_features", "feature_size"]

_OBS_ARM = 2 * N_JOINTS + 3  # q, qd, hand position (the env's layout)
_OBS_PER_BOX = 6
# Points along the three capsule axes: each start, each middle, and the last end.
ARM_FEATURE_POINTS = ("shoulder", "upper_arm_mid", "elbow", "forearm_mid", "wrist", "hand_mid", "hand")
_RADII_M = np.array([CAPSULE_RADII_M[0], CAPSULE_RADII_M[0], CAPSULE_RADII_M[1], CAPSULE_RADII_M[1],
                     CAPSULE_RADII_M[2], CAPSULE_RADII_M[2], CAPSULE_RADII_M[2]])
_N_POINTS = len(ARM_FEATURE_POINTS)


def feature_size(n_obstacles: int) -> int:
    """Number of values ``arm_features`` appends for ``n_obstacles`` boxes."""
    return 3 * _N_POINTS + 4 * _N_POINTS * n_obstacles


def _arm_points(q: np.ndarray) -> np.ndarray:
    start, end = capsule_segments(q)  # (..., 3 capsules, 3)
    mid = 0.5 * (start + end)
    return np.stack([start[..., 0, :], mid[..., 0, :], start[..., 1, :], mid[..., 1, :], start[..., 2, :],
                     mid[..., 2, :], end[..., 2, :]], axis=-2)  # (..., 7, 3)


def arm_features(observation: np.ndarray) -> np.ndarray:
    """The env's ``observation`` vector(s) (..., 11 + 6 n_boxes) with the arm features appended."""
    obs = np.asarray(observation, dtype=np.float64)
    n_boxes, rest = divmod(obs.shape[-1] - _OBS_ARM, _OBS_PER_BOX)
    if rest or n_boxes < 0:
        raise ValueError(f"observation has {obs.shape[-1]} values; expected {_OBS_ARM} + {_OBS_PER_BOX} per box")
    points = _arm_points(obs[..., :N_JOINTS])  # (..., P, 3)
    boxes = obs[..., _OBS_ARM:].reshape(obs.shape[:-1] + (n_boxes, _OBS_PER_BOX))
    center = boxes[..., None, :3]  # (..., B, 1, 3)
    half = boxes[..., None, 3:]
    rel = points[..., None, :, :] - center  # (..., B, P, 3)
    outside = rel - np.clip(rel, -half, half)  # vector from the box's nearest point; zero inside
    d = np.abs(rel) - half
    signed = np.linalg.norm(np.maximum(d, 0.0), axis=-1) + np.minimum(d.max(axis=-1), 0.0)
    per_box = np.concatenate([outside, (signed - _RADII_M)[..., None]], axis=-1)  # (..., B, P, 4)
    extra = np.concatenate([points.reshape(obs.shape[:-1] + (-1,)), per_box.reshape(obs.shape[:-1] + (-1,))],
                           axis=-1)
    return np.concatenate([obs, extra], axis=-1).astype(np.float32)


class ArmFeatures(gym.ObservationWrapper, gym.utils.RecordConstructorArgs):
    """Appends ``arm_features`` to the ``observation`` entry of a NaoReach env's dict observation."""

    def __init__(self, env: gym.Env) -> None:
        gym.utils.RecordConstructorArgs.__init__(self)
        gym.ObservationWrapper.__init__(self, env)
        space = env.observation_space
        if not isinstance(space, spaces.Dict) or "observation" not in space.spaces:
            raise ValueError(f"ArmFeatures needs a NaoReach dict observation space, not {space}")
        base = space["observation"]
        n_boxes, rest = divmod(base.shape[0] - _OBS_ARM, _OBS_PER_BOX)
        if rest or n_boxes < 0:
            raise ValueError(f"observation space of shape {base.shape} is not a NaoReach env's")
        size = base.shape[0] + feature_size(n_boxes)
        self.observation_space = spaces.Dict({**space.spaces, "observation": spaces.Box(
            -20.0, 20.0, shape=(size,), dtype=np.float32)})

    @staticmethod
    def transform_observation(observation: dict[str, Any]) -> dict[str, Any]:
        """The wrapper's transformation of a raw (single or batched) dict observation."""
        return {**observation, "observation": arm_features(observation["observation"])}

    def observation(self, observation: dict[str, Any]) -> dict[str, Any]:
        """Gymnasium's hook: the transformed observation."""
        return self.transform_observation(observation)
