"""Arm-point kinematics for the planner: several points from one pass over the joint frames.

Same results as :mod:`nao_reach_env.kinematics` (a test holds them together), arranged for the
planner: positions, Jacobians and Hessians of several arm points stacked on a leading axis.
"""

from __future__ import annotations

import numpy as np

from nao_reach_env.kinematics import ARM_POINTS, joint_frames
from nao_reach_env.robot_spec import JOINTS, N_JOINTS

__all__ = ["arm_point_positions", "arm_point_derivatives", "split_hessian"]

_AXES = np.array([j.axis for j in JOINTS])  # (4, 3), each joint's axis in its own child frame
_UPPER = np.triu(np.ones((N_JOINTS, N_JOINTS), dtype=bool))


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    a0, a1, a2 = a[..., 0], a[..., 1], a[..., 2]
    b0, b1, b2 = b[..., 0], b[..., 1], b[..., 2]
    return np.stack((a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0), axis=-1)


def arm_point_positions(theta: np.ndarray, points: tuple[str, ...]) -> np.ndarray:
    """Positions (P, T, 3) of the named arm points at a trajectory theta (T, 4)."""
    rotation, origin = joint_frames(theta)
    out = np.empty((len(points),) + theta.shape[:-1] + (3,))
    for i, name in enumerate(points):
        pt = ARM_POINTS[name]
        out[i] = origin[..., pt.frame, :] + rotation[..., pt.frame, :, :] @ np.asarray(pt.offset_m)
    return out


def arm_point_derivatives(theta: np.ndarray, points: tuple[str, ...]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Positions (P, T, 3), Jacobians (P, T, 3, 4) and Hessians (P, T, 3, 4, 4) of arm points.

    dp/dq_k = w_k x (p - o_k) for joints k up to the point's frame; d2p/dq_j dq_k = w_j x dp/dq_k
    for j <= k (symmetric).
    """
    rotation, origin = joint_frames(theta)
    w = np.einsum("...kij,kj->...ki", rotation, _AXES)  # world axes (T, 4, 3)
    P = len(points)
    lead = theta.shape[:-1]
    pos = np.empty((P,) + lead + (3,))
    jac = np.zeros((P,) + lead + (3, N_JOINTS))
    hess = np.zeros((P,) + lead + (3, N_JOINTS, N_JOINTS))
    for i, name in enumerate(points):
        pt = ARM_POINTS[name]
        f = pt.frame
        p = origin[..., f, :] + rotation[..., f, :, :] @ np.asarray(pt.offset_m)
        pos[i] = p
        cols = np.zeros(lead + (N_JOINTS, 3))
        cols[..., : f + 1, :] = _cross(w[..., : f + 1, :], p[..., None, :] - origin[..., : f + 1, :])
        pair = _cross(w[..., :, None, :], cols[..., None, :, :])  # [j, k] = w_j x J_k
        h = np.where(_UPPER[..., None], pair, np.swapaxes(pair, -2, -3))
        jac[i] = np.swapaxes(cols, -1, -2)
        hess[i] = np.moveaxis(h, -1, -3)
    return pos, jac, hess


def split_hessian(hess: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Eigen-split symmetric matrices (..., n, n) into PSD and NSD factors.

    Returns (Lp, Ln) with hess = 2 Lp^T Lp - 2 Ln^T Ln, so 0.5 d^T hess d = |Lp d|^2 - |Ln d|^2;
    ``|Lp d|^2`` is the convex part of the quadratic term and ``-|Ln d|^2`` the concave part.
    """
    lam, vec = np.linalg.eigh(hess)
    vt = np.swapaxes(vec, -1, -2)
    lp = np.sqrt(np.maximum(lam, 0.0) * 0.5)[..., :, None] * vt
    ln = np.sqrt(np.maximum(-lam, 0.0) * 0.5)[..., :, None] * vt
    return lp, ln
