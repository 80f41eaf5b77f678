"""Numerical inverse kinematics of the hand position: damped least squares, batched over seeds."""

from __future__ import annotations

import itertools

import numpy as np

from .kinematics import point_derivatives
from .robot_spec import LOWER_RAD, UPPER_RAD

__all__ = ["solve_hand_ik", "default_seeds"]


def default_seeds() -> np.ndarray:
    """A fixed grid of 16 seeds inside the joint limits (deterministic), shape (16, 4)."""
    grid = np.array(list(itertools.product((0.25, 0.75), repeat=4)))
    return LOWER_RAD + grid * (UPPER_RAD - LOWER_RAD)


def solve_hand_ik(target_m: np.ndarray, seeds: np.ndarray | None = None, iterations: int = 60,
                  damping: float = 1e-4) -> tuple[np.ndarray, float]:
    """Joint angles within the limits that put the hand nearest ``target_m``, and that distance (m).

    Runs projected damped-least-squares (Levenberg-Marquardt) steps from every seed at once
    (default: `default_seeds`) and returns the best result.
    """
    target = np.asarray(target_m, dtype=float)
    q = np.clip(np.atleast_2d(default_seeds() if seeds is None else seeds).astype(float), LOWER_RAD, UPPER_RAD)
    eye = np.eye(4)
    lam = np.full(len(q), damping)
    pos, jac, _ = point_derivatives(q)
    err = np.linalg.norm(pos - target, axis=-1)
    for _ in range(iterations):
        residual = target - pos
        jt = np.swapaxes(jac, -1, -2)
        step = np.linalg.solve(jt @ jac + lam[:, None, None] * eye, (jt @ residual[..., None]))[..., 0]
        trial = np.clip(q + step, LOWER_RAD, UPPER_RAD)
        pos_t, jac_t, _ = point_derivatives(trial)
        err_t = np.linalg.norm(pos_t - target, axis=-1)
        better = err_t < err
        q = np.where(better[:, None], trial, q)
        pos = np.where(better[:, None], pos_t, pos)
        jac = np.where(better[:, None, None], jac_t, jac)
        err = np.where(better, err_t, err)
        lam = np.where(better, lam * 0.3, lam * 10.0).clip(1e-9, 1e3)
        if err.min() < 1e-10:
            break
    best = int(np.argmin(err))
    return q[best], float(err[best])
