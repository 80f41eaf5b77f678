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
from .observation import MAX_BOX_HALF_EXTENT_M, WORKSPACE_HIGH_M, WORKSPACE_LOW_M, ObservationLayout

__all__ = ["ARM_FEATURE_POINTS", "ArmFeatures", "arm_features", "feature_size"]

# Points along the three capsule axes: each start, each middle, and the last end.
ARM_FEATURE_POINTS = ("shoulder", "upper_arm_mid", "elbow", "forearm_mid", "wrist", "hand_mid", "hand")
_RADII_M = np.array([CAPSULE_RADII_M[0], CAPSULE_RADII_M[0], CAPSULE_RADII_M[1], CAPSULE_RADII_M[1],
                     CAPSULE_RADII_M[2], CAPSULE_RADII_M[2], CAPSULE_RADII_M[2]])
_N_POINTS = len(ARM_FEATURE_POINTS)


def feature_size(n_obstacles: int) -> int:
    """Number of values ``arm_features`` appends for ``n_obstacles`` boxes."""
    n = ObservationLayout(n_obstacles).n_boxes  # validates
    return 3 * _N_POINTS + 4 * _N_POINTS * n


def _arm_points(q: np.ndarray) -> np.ndarray:
    start, end = capsule_segments(q)  # (..., 3 capsules, 3)
    mid = 0.5 * (start + end)
    return np.stack([start[..., 0, :], mid[..., 0, :], start[..., 1, :], mid[..., 1, :], start[..., 2, :],
                     mid[..., 2, :], end[..., 2, :]], axis=-2)  # (..., 7, 3)


def _observation_array(observation: Any) -> np.ndarray:
    if isinstance(observation, (str, bytes, dict)):
        raise ValueError(f"observation={observation!r} must be an array of real numbers (..., 11 + 6 n_boxes)")
    try:
        obs = np.asarray(observation)
    except (TypeError, ValueError):
        raise ValueError("observation is not an array of real numbers (..., 11 + 6 n_boxes)") from None
    if obs.dtype.kind not in "fiu":
        raise ValueError(f"observation has dtype {obs.dtype}; expected real numbers")
    if obs.ndim == 0:
        raise ValueError("observation is a scalar; expected shape (..., 11 + 6 n_boxes)")
    if not np.isfinite(obs).all():
        raise ValueError("observation contains NaN or infinity")
    return obs.astype(np.float64, copy=False)


def arm_features(observation: np.ndarray) -> np.ndarray:
    """The env's ``observation`` vector(s) (..., 11 + 6 n_boxes) with the arm features appended."""
    obs = _observation_array(observation)
    parts = ObservationLayout.for_size(obs.shape[-1]).unpack(obs)
    lead = obs.shape[:-1]
    points = _arm_points(parts.q_rad)  # (..., P, 3)
    center = parts.box_block[..., None, :3]  # (..., B, 1, 3)
    half = parts.box_block[..., None, 3:]
    rel = points[..., None, :, :] - center  # (..., B, P, 3)
    outside = rel - np.clip(rel, -half, half)  # vector from the box's nearest point; zero inside
    d = np.abs(rel) - half
    signed = np.linalg.norm(np.maximum(d, 0.0), axis=-1) + np.minimum(d.max(axis=-1), 0.0)
    per_box = np.concatenate([outside, (signed - _RADII_M)[..., None]], axis=-1)  # (..., B, P, 4)
    extra = np.concatenate([points.reshape(lead + (-1,)), per_box.reshape(lead + (-1,))], axis=-1)
    return np.concatenate([obs, extra], axis=-1).astype(np.float32)


def _feature_bounds(n_boxes: int) -> tuple[np.ndarray, np.ndarray]:
    """Bounds of the appended values, for arm points in the workspace and boxes as the env observes them.

    Each arm point lies within the arm's reach of the shoulder, inside the workspace. A box
    centre lies in the workspace and its half extents in [0, MAX_BOX_HALF_EXTENT_M] (an unused
    slot is a zero box at the origin, also in the workspace), so each component of the vector
    from the box to a point is at most the workspace's width along that axis, and the signed
    distance minus the radius lies between -(MAX_BOX_HALF_EXTENT_M + the largest radius) and
    the workspace's diagonal.
    """
    low_w, high_w = np.asarray(WORKSPACE_LOW_M), np.asarray(WORKSPACE_HIGH_M)
    width = high_w - low_w
    diagonal = float(np.linalg.norm(width))
    deepest = -(MAX_BOX_HALF_EXTENT_M + float(_RADII_M.max()))
    per_point_low = np.concatenate([-width, [deepest]])
    per_point_high = np.concatenate([width, [diagonal]])
    low = np.concatenate([np.tile(low_w, _N_POINTS), np.tile(per_point_low, _N_POINTS * n_boxes)])
    high = np.concatenate([np.tile(high_w, _N_POINTS), np.tile(per_point_high, _N_POINTS * n_boxes)])
    return low, high


class ArmFeatures(gym.ObservationWrapper, gym.utils.RecordConstructorArgs):
    """Appends ``arm_features`` to the ``observation`` entry of a NaoReach env's dict observation."""

    def __init__(self, env: gym.Env) -> None:
        if not isinstance(env, gym.Env):
            raise ValueError(f"env={env!r} must be a gymnasium.Env (a NaoReach env), not {type(env).__name__}")
        space = env.observation_space
        if not isinstance(space, spaces.Dict) or "observation" not in space.spaces:
            raise ValueError(f"ArmFeatures needs a NaoReach dict observation space, not {space}")
        base = space["observation"]
        if not isinstance(base, spaces.Box) or len(base.shape) != 1:
            raise ValueError(f"observation space {base} is not a NaoReach env's (a 1-D Box)")
        try:
            layout = ObservationLayout.for_size(base.shape[0])
        except ValueError:
            raise ValueError(f"observation space of shape {base.shape} is not a NaoReach env's") from None
        gym.utils.RecordConstructorArgs.__init__(self)
        gym.ObservationWrapper.__init__(self, env)
        low, high = _feature_bounds(layout.n_boxes)
        self.observation_space = spaces.Dict({**space.spaces, "observation": spaces.Box(
            np.concatenate([base.low, low]).astype(np.float32),
            np.concatenate([base.high, high]).astype(np.float32), dtype=np.float32)})

    @staticmethod
    def transform_observation(observation: dict[str, Any]) -> dict[str, Any]:
        """The wrapper's transformation of a raw (single or batched) dict observation."""
        if not isinstance(observation, dict) or "observation" not in observation:
            raise ValueError("observation must be a dict with an 'observation' entry, not "
                             f"{type(observation).__name__}")
        return {**observation, "observation": arm_features(observation["observation"])}

    def observation(self, observation: dict[str, Any]) -> dict[str, Any]:
        """Gymnasium's hook: the transformed observation."""
        return self.transform_observation(observation)
