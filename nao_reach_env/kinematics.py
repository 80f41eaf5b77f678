"""Analytic forward kinematics of the Nao right arm, with Jacobians and Hessians.

Pure, vectorised numpy: every function takes joint angles ``q`` of shape ``(..., 4)`` in the
order RShoulderPitch, RShoulderRoll, RElbowYaw, RElbowRoll (radians) and returns arrays with the
same leading batch dimensions. Positions are in the torso frame, in metres.

The chain is serial and revolute, so the derivatives have closed forms: with ``w_k`` the world
axis and ``o_k`` the world origin of joint ``k``, a point ``p`` carried by the frame of joint
``f`` has ``dp/dq_k = w_k x (p - o_k)`` for ``k <= f`` (zero otherwise) and
``d2p/dq_j dq_k = w_j x dp/dq_k`` for ``j <= k``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .robot_spec import HAND_OFFSET_M, JOINTS, N_JOINTS, WRIST_ORIGIN_M

__all__ = [
    "ArmPoint",
    "ELBOW",
    "WRIST",
    "HAND",
    "ARM_POINTS",
    "joint_frames",
    "point_position",
    "point_jacobian",
    "point_position_and_jacobian",
    "point_hessian",
    "point_derivatives",
    "hand_position",
    "hand_jacobian",
    "hand_hessian",
    "elbow_position",
    "wrist_position",
]


@dataclass(frozen=True)
class ArmPoint:
    """A point fixed in the frame of joint ``frame`` (0..3), at ``offset_m`` in that frame."""

    name: str
    frame: int
    offset_m: tuple[float, float, float]

    def __post_init__(self) -> None:
        if not 0 <= self.frame < N_JOINTS:
            raise ValueError(f"frame={self.frame} is not a joint index in [0, {N_JOINTS - 1}]")


# The elbow is the origin of RElbowYaw, carried by RShoulderRoll's frame (RBicep).
ELBOW = ArmPoint("elbow", 1, JOINTS[2].origin_m)
# Wrist and hand are carried by RElbowRoll's frame (RForeArm); the wrist yaw is fixed at 0.
WRIST = ArmPoint("wrist", 3, WRIST_ORIGIN_M)
HAND = ArmPoint(
    "hand", 3, tuple(float(a + b) for a, b in zip(WRIST_ORIGIN_M, HAND_OFFSET_M))  # type: ignore[arg-type]
)
ARM_POINTS: dict[str, ArmPoint] = {p.name: p for p in (ELBOW, WRIST, HAND)}

_SHOULDER_M = np.array(JOINTS[0].origin_m)
_ELBOW_OFFSET_M = np.array(JOINTS[2].origin_m)


def _check_q(q: np.ndarray) -> np.ndarray:
    q = np.asarray(q, dtype=float)
    if q.shape[-1:] != (N_JOINTS,):
        raise ValueError(f"q has shape {q.shape}; expected (..., {N_JOINTS})")
    return q


def _rotation_templates() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Constant (4, 3, 3) arrays with R_k(q_k) = cos(q_k) C[k] + sin(q_k) S[k] + K[k]."""
    cos_t, sin_t, const_t = (np.zeros((N_JOINTS, 3, 3)) for _ in range(3))
    for k, joint in enumerate(JOINTS):
        a = np.asarray(joint.axis)
        skew = np.array([[0.0, -a[2], a[1]], [a[2], 0.0, -a[0]], [-a[1], a[0], 0.0]])
        # Rodrigues: R = cos I + sin [a]x + (1 - cos) a a^T.
        cos_t[k] = np.eye(3) - np.outer(a, a)
        sin_t[k] = skew
        const_t[k] = np.outer(a, a)
    return cos_t, sin_t, const_t


_COS_T, _SIN_T, _CONST_T = _rotation_templates()
_AXES = np.array([j.axis for j in JOINTS])[:, :, None]  # (4, 3, 1)


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Cross product over the last axis (faster than np.cross on small arrays)."""
    a0, a1, a2 = a[..., 0], a[..., 1], a[..., 2]
    b0, b1, b2 = b[..., 0], b[..., 1], b[..., 2]
    return np.stack((a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0), axis=-1)


def joint_frames(q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """World rotation (..., 4, 3, 3) and origin (..., 4, 3) of each joint's child frame."""
    q = _check_q(q)
    local = np.cos(q)[..., None, None] * _COS_T + np.sin(q)[..., None, None] * _SIN_T + _CONST_T
    rotation = np.empty_like(local)
    rotation[..., 0, :, :] = local[..., 0, :, :]
    for k in range(1, N_JOINTS):
        np.matmul(rotation[..., k - 1, :, :], local[..., k, :, :], out=rotation[..., k, :, :])
    elbow = _SHOULDER_M + rotation[..., 1, :, :] @ _ELBOW_OFFSET_M
    origin = np.empty(q.shape[:-1] + (N_JOINTS, 3))
    origin[..., :2, :] = _SHOULDER_M
    origin[..., 2:, :] = elbow[..., None, :]
    return rotation, origin


def _axes(rotation: np.ndarray) -> np.ndarray:
    """World axes (..., 4, 3) of the joints (a joint's axis is fixed in its child frame)."""
    return (rotation @ _AXES)[..., 0]


def _position_and_columns(q: np.ndarray, point: ArmPoint) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Position (..., 3), the Jacobian's columns (..., 4, 3) and the joint axes (..., 4, 3)."""
    rotation, origin = joint_frames(q)
    f = point.frame
    p = origin[..., f, :] + rotation[..., f, :, :] @ np.asarray(point.offset_m)
    w = _axes(rotation)
    # dp/dq_k = w_k x (p - o_k), columns k > f are zero.
    jac_cols = np.zeros(p.shape[:-1] + (N_JOINTS, 3))
    jac_cols[..., : f + 1, :] = _cross(w[..., : f + 1, :], p[..., None, :] - origin[..., : f + 1, :])
    return p, jac_cols, w


def point_position_and_jacobian(q: np.ndarray, point: ArmPoint = HAND) -> tuple[np.ndarray, np.ndarray]:
    """Position (..., 3) and Jacobian (..., 3, 4) of an arm point (those of ``point_derivatives``,
    without the Hessian's cost)."""
    p, jac_cols, _ = _position_and_columns(q, point)
    return p, np.swapaxes(jac_cols, -1, -2)


def point_derivatives(
    q: np.ndarray, point: ArmPoint = HAND
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Position (..., 3), Jacobian (..., 3, 4) and Hessian (..., 3, 4, 4) of an arm point."""
    p, jac_cols, w = _position_and_columns(q, point)
    # d2p/dq_j dq_k = w_min(j,k) x dp/dq_max(j,k).
    pair = _cross(w[..., :, None, :], jac_cols[..., None, :, :])  # [j, k] = w_j x J_k
    upper = np.triu(np.ones((N_JOINTS, N_JOINTS), dtype=bool))
    hess = np.where(upper[..., None], pair, np.swapaxes(pair, -2, -3))
    return p, np.swapaxes(jac_cols, -1, -2), np.moveaxis(hess, -1, -3)


def point_position(q: np.ndarray, point: ArmPoint = HAND) -> np.ndarray:
    """Torso-frame position (..., 3) in metres of an arm point."""
    rotation, origin = joint_frames(q)
    f = point.frame
    return origin[..., f, :] + rotation[..., f, :, :] @ np.asarray(point.offset_m)


def point_jacobian(q: np.ndarray, point: ArmPoint = HAND) -> np.ndarray:
    """Jacobian (..., 3, 4) of an arm point's position with respect to q, in m/rad."""
    return point_position_and_jacobian(q, point)[1]


def point_hessian(q: np.ndarray, point: ArmPoint = HAND) -> np.ndarray:
    """Hessian (..., 3, 4, 4) of an arm point's position with respect to q, in m/rad^2."""
    return point_derivatives(q, point)[2]


def hand_position(q: np.ndarray) -> np.ndarray:
    """Hand (end effector) position (..., 3) in the torso frame, metres."""
    return point_position(q, HAND)


def hand_jacobian(q: np.ndarray) -> np.ndarray:
    """Hand position Jacobian (..., 3, 4)."""
    return point_derivatives(q, HAND)[1]


def hand_hessian(q: np.ndarray) -> np.ndarray:
    """Hand position Hessian (..., 3, 4, 4)."""
    return point_derivatives(q, HAND)[2]


def elbow_position(q: np.ndarray) -> np.ndarray:
    """Elbow position (..., 3) in the torso frame, metres."""
    return point_position(q, ELBOW)


def wrist_position(q: np.ndarray) -> np.ndarray:
    """Wrist position (..., 3) in the torso frame, metres."""
    return point_position(q, WRIST)
