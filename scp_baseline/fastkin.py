"""Arm-point kinematics for the planner: several points, with derivatives, in a few array operations.

Same results as :mod:`nao_reach_env.kinematics` (a test holds them together), arranged for the
planner: positions, Jacobians and Hessians of several arm points stacked on a leading axis.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np

from nao_reach_env.kinematics import ARM_POINTS as _ENV_POINTS
from nao_reach_env.kinematics import ELBOW, WRIST, ArmPoint, point_position
from nao_reach_env.robot_spec import JOINTS, N_JOINTS

__all__ = [
    "ARM_POINTS",
    "arm_point_positions",
    "arm_point_derivatives",
    "arm_point_table",
    "split_hessian",
    "interpolation_bound_m",
    "bend_weights",
    "JAC_INDEX",
    "HESS_INDEX",
]

# The env's elbow, wrist and hand, and the middles of the upper arm and the forearm: a box corner
# can sit between two of the end points of a link and touch the link's capsule while both points
# clear it; a point in the middle keeps the capsule clear of such corners.
ARM_POINTS: dict[str, ArmPoint] = dict(_ENV_POINTS)
ARM_POINTS["upper_arm_mid"] = ArmPoint("upper_arm_mid", ELBOW.frame, tuple(0.5 * v for v in ELBOW.offset_m))
ARM_POINTS["forearm_mid"] = ArmPoint("forearm_mid", WRIST.frame, tuple(0.5 * v for v in WRIST.offset_m))

# Every coordinate of an arm point is multilinear in (1, cos q_k, sin q_k) of each joint (a chain
# of rotations), so it is exactly a combination of the 3^4 = 81 products
# phi_b(q) = prod_k f_{b_k}(q_k), f = (1, cos, sin). Its partial derivatives follow by
# differentiating the factors: f' = (0, -sin, cos), f'' = (0, -cos, -sin). The coefficients are
# fitted once from the reference kinematics at 81 configurations (an exact interpolation).
_GRID = np.array([0.0, 2.0 * np.pi / 3.0, 4.0 * np.pi / 3.0])
_UNIT = np.eye(N_JOINTS, dtype=int)
# Derivative multi-indices of total order <= 2: 0, e_k, e_j + e_k.
_ORDERS = (
    [tuple(np.zeros(N_JOINTS, dtype=int))]
    + [tuple(_UNIT[k]) for k in range(N_JOINTS)]
    + [tuple(_UNIT[j] + _UNIT[k]) for j in range(N_JOINTS) for k in range(j, N_JOINTS)]
)
_ORDER_INDEX = {o: i for i, o in enumerate(_ORDERS)}
_ORDER_TABLE = np.array(_ORDERS)  # (15, 4)
_JAC_IDX = np.array([_ORDER_INDEX[tuple(_UNIT[k])] for k in range(N_JOINTS)])
JAC_INDEX = _JAC_IDX
_HESS_IDX = np.array(
    [[_ORDER_INDEX[tuple(_UNIT[j] + _UNIT[k])] for k in range(N_JOINTS)] for j in range(N_JOINTS)]
)
HESS_INDEX = _HESS_IDX


# f^(o) = (0 or 1, cos(q + o pi/2), sin(q + o pi/2)), and sin(x) = cos(x - pi/2).
_SHIFT = np.array([[0.0, -0.5 * np.pi], [0.5 * np.pi, 0.0], [np.pi, 0.5 * np.pi]])  # (3 orders, 2)
_CONST = np.array([1.0, 0.0, 0.0])  # the constant factor and its derivatives


def _factors(q: np.ndarray) -> np.ndarray:
    """(4 joints, 3 basis, 3 orders, K) values of f, f', f'' at angles q (K, 4)."""
    f = np.empty((N_JOINTS, 3, 3, q.shape[0]))
    f[:, 0] = _CONST[:, None]
    f[:, 1:] = np.cos(q.T[:, None, None, :] + _SHIFT.T[None, :, :, None])
    return f


@lru_cache(maxsize=64)
def _coefficients(points: tuple[str, ...]) -> np.ndarray:
    """(81, 3 P) coefficients of the points' coordinates in the product basis."""
    grid = np.stack(np.meshgrid(*([_GRID] * N_JOINTS), indexing="ij"), -1).reshape(-1, N_JOINTS)
    basis = _basis(grid, max_order=0).T  # (81 configurations, 81 basis functions)
    values = np.concatenate([point_position(grid, ARM_POINTS[p]) for p in points], axis=-1)  # (81, 3P)
    coef = np.linalg.solve(basis, values)
    coef.setflags(write=False)
    return coef


_JOINT_ROWS = np.arange(N_JOINTS)[:, None]


def _basis(q: np.ndarray, max_order: int) -> np.ndarray:
    """(81, n_orders * K) product-basis values and partial derivatives at q (K, 4).

    The long axis is last so that every product runs over contiguous memory.
    """
    n_o = 1 if max_order == 0 else len(_ORDERS)
    if n_o == 1:
        c, s = np.cos(q.T), np.sin(q.T)  # underived factors only: (1, cos, sin) per joint
        g = np.stack([np.ones_like(c), c, s], axis=1)  # (4, 3, K)
    else:
        f = _factors(q)  # (4, 3 basis, 3 orders, K)
        g = f[_JOINT_ROWS, :, _ORDER_TABLE.T, :]  # (4, n_o, 3 basis, K)
        g = g.transpose(0, 2, 1, 3).reshape(N_JOINTS, 3, -1)  # (4, 3, n_o K)
    b = (g[0][:, None, :] * g[1][None, :, :]).reshape(9, -1)
    b = (b[:, None, :] * g[2][None, :, :]).reshape(27, -1)
    return (b[:, None, :] * g[3][None, :, :]).reshape(81, -1)


def _evaluate(theta: np.ndarray, points: tuple[str, ...], max_order: int):
    theta = np.asarray(theta, dtype=float)
    lead = theta.shape[:-1]
    flat = theta.reshape(-1, N_JOINTS)
    K, P = flat.shape[0], len(points)
    vals = (_coefficients(points).T @ _basis(flat, max_order)).reshape(P, 3, -1, K)  # (P, 3, n_orders, K)
    pos = np.moveaxis(vals[:, :, 0], 1, -1).reshape((P,) + lead + (3,))
    if max_order == 0:
        return pos
    jac = vals[:, :, _JAC_IDX].transpose(0, 3, 1, 2).reshape((P,) + lead + (3, N_JOINTS))
    hess = vals[:, :, _HESS_IDX].transpose(0, 4, 1, 2, 3).reshape((P,) + lead + (3, N_JOINTS, N_JOINTS))
    return pos, jac, hess


def arm_point_table(theta: np.ndarray, points: tuple[str, ...]) -> np.ndarray:
    """Every coordinate and partial derivative up to order 2: (P, 3, 15, T) for theta (T, 4).

    Axis 2 holds the value (0), the first derivatives (``JAC_INDEX``) and the second ones
    (``HESS_INDEX``, a (4, 4) index array, symmetric).
    """
    theta = np.asarray(theta, dtype=float)
    P, K = len(points), theta.shape[0]
    return (_coefficients(tuple(points)).T @ _basis(theta, 2)).reshape(P, 3, -1, K)


def arm_point_positions(theta: np.ndarray, points: tuple[str, ...]) -> np.ndarray:
    """Positions (P, T, 3) of the named arm points at a trajectory theta (T, 4)."""
    return _evaluate(theta, tuple(points), 0)


def arm_point_derivatives(
    theta: np.ndarray, points: tuple[str, ...]
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Positions (P, T, 3), Jacobians (P, T, 3, 4) and Hessians (P, T, 3, 4, 4) of arm points.

    Exact, in a handful of array operations for all points and knots: each coordinate is a fixed
    combination of products of (1, cos, sin) of the joint angles (see ``_coefficients``);
    ``nao_reach_env.kinematics`` is the reference a test holds it to.
    """
    return _evaluate(theta, tuple(points), 2)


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


@lru_cache(maxsize=None)
def _bend_weights(point: str) -> np.ndarray:
    arm_point = ARM_POINTS[point]
    # reach[k]: an upper bound on |p - o_k| over all configurations (0 for joints that do not move p).
    reach = np.zeros(N_JOINTS)
    for k in range(arm_point.frame + 1):
        links = sum(float(np.linalg.norm(JOINTS[i].origin_m)) for i in range(k + 1, arm_point.frame + 1))
        reach[k] = links + float(np.linalg.norm(arm_point.offset_m))
    later = np.maximum.outer(np.arange(N_JOINTS), np.arange(N_JOINTS))
    weights = reach[later].sum(axis=1) / 8.0  # |d_j| |d_k| <= (d_j^2 + d_k^2) / 2, summed by rows
    weights.setflags(write=False)
    return weights


def bend_weights(point: str) -> np.ndarray:
    """The weights w (4,) (m/rad^2) with which the arm point strays at most sum_j w_j d_j^2 from
    the straight segment between its positions at two configurations d apart, moving on the
    straight line in joint space between them (``interpolation_bound_m``): smooth in d."""
    if point not in ARM_POINTS:
        raise ValueError(f"point={point!r} is not one of {tuple(ARM_POINTS)}")
    return _bend_weights(point)


def interpolation_bound_m(point: str, step_rad) -> float:
    """How far the arm point can stray from the straight segment between its positions at two
    configurations whose joint angles differ by at most ``step_rad`` (scalar or (4,)), moving
    on the straight line in joint space between them.

    Along theta(s) = theta_a + s d, each coordinate of the point bends by at most
    |d^2 p / ds^2| <= sum_jk |d_j| |d_k| |d2p/dq_j dq_k|, and for a revolute chain
    d2p/dq_j dq_k = w_j x (w_k x (p - o_k)) (j <= k), so its norm is at most |p - o_k|: the
    distance from joint k's origin to the point, bounded by the link offsets between them.
    A function with |f''| <= M lies within M / 8 of its chord, so a plane that both end
    positions clear by this much, the positions in between clear too. With |d_j| |d_k| <=
    (d_j^2 + d_k^2) / 2 the bound is sum_j w_j d_j^2 (``bend_weights``).
    """
    step = np.broadcast_to(np.abs(np.asarray(step_rad, dtype=float)), (N_JOINTS,))
    if not np.isfinite(step).all():
        raise ValueError(f"step_rad={step_rad!r} is not finite")
    return float(bend_weights(point) @ (step * step))
