"""Numerical inverse kinematics of the hand position: damped least squares, batched over seeds."""

from __future__ import annotations

import itertools

import numpy as np

from .kinematics import point_position_and_jacobian
from .robot_spec import LOWER_RAD, UPPER_RAD

__all__ = ["solve_hand_ik", "solve_hand_ik_batch", "hand_ik_solutions", "default_seeds"]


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
    q, err = _solve_all(target_m, seeds, iterations, damping)
    best = int(np.argmin(err))
    return q[best], float(err[best])


def solve_hand_ik_batch(targets_m: np.ndarray, seeds: np.ndarray, iterations: int = 60,
                        damping: float = 1e-4) -> tuple[np.ndarray, np.ndarray]:
    """`solve_hand_ik` for each of ``targets_m`` (m, 3) from the same ``seeds`` (s, 4), in one batch:
    the joint angles (m, 4) and distances (m,), each the same as `solve_hand_ik` gives for that
    target alone (each target's seeds stop once they have all converged, as they would alone)."""
    q, err = _solve_batch(np.asarray(targets_m, dtype=float).reshape(-1, 3), seeds, iterations, damping)
    best = err.argmin(axis=1)
    return q[np.arange(len(q)), best].reshape(-1, 4), err[np.arange(len(err)), best]


def hand_ik_solutions(target_m: np.ndarray, tolerance_m: float = 1e-4, distinct_rad: float = 0.1,
                      near_rad: np.ndarray | None = None, random_seeds: int = 0) -> np.ndarray:
    """Distinct IK solutions (k, 4) reaching ``target_m`` within ``tolerance_m``, nearest ``near_rad`` first.

    The hand position has a one-parameter family of solutions (elbow yaw and shoulder trade off);
    the 16 seeds (and ``random_seeds`` more, drawn uniformly within the limits from a fixed
    generator) find several members, which a planner can try as different ways to the goal.
    """
    if isinstance(random_seeds, bool) or not isinstance(random_seeds, (int, np.integer)) or random_seeds < 0:
        raise ValueError(f"random_seeds={random_seeds!r} must be a non-negative integer")
    seeds = default_seeds() if near_rad is None else np.vstack([near_rad, default_seeds()])
    if random_seeds > 0:
        rng = np.random.default_rng(0)
        seeds = np.vstack([seeds, LOWER_RAD + rng.random((int(random_seeds), 4)) * (UPPER_RAD - LOWER_RAD)])
    q, err = _solve_all(target_m, seeds, 60, 1e-4)
    good = q[err < tolerance_m]
    if near_rad is not None and len(good):
        good = good[np.argsort(np.abs(good - near_rad).sum(axis=1))]
    kept: list[np.ndarray] = []
    for candidate in good:
        if all(np.abs(candidate - k).max() > distinct_rad for k in kept):
            kept.append(candidate)
    return np.array(kept).reshape(-1, 4)


def _solve_all(target_m: np.ndarray, seeds: np.ndarray | None, iterations: int,
               damping: float) -> tuple[np.ndarray, np.ndarray]:
    q, err = _solve_batch(np.asarray(target_m, dtype=float).reshape(1, 3),
                          default_seeds() if seeds is None else seeds, iterations, damping)
    return q[0], err[0]


def _solve_batch(targets: np.ndarray, seeds: np.ndarray, iterations: int,
                 damping: float) -> tuple[np.ndarray, np.ndarray]:
    """Projected damped least squares from every seed (s, 4) to every target (m, 3) at once: the
    angles (m, s, 4) and distances (m, s). A target's seeds stop once all of them are within
    1e-10 m (the others' steps do not change theirs)."""
    seeds = np.clip(np.atleast_2d(np.asarray(seeds, dtype=float)), LOWER_RAD, UPPER_RAD)
    m, n = len(targets), len(seeds)
    if m == 0:
        return np.zeros((0, n, 4)), np.zeros((0, n))
    target = np.repeat(targets, n, axis=0)  # (m n, 3): target i's seeds are rows i n ... i n + n - 1
    q = np.tile(seeds, (m, 1))
    eye = np.eye(4)
    lam = np.full(m * n, damping)
    pos, jac = point_position_and_jacobian(q)
    err = np.linalg.norm(pos - target, axis=-1)
    running = np.ones(m, dtype=bool)
    for _ in range(iterations):
        if running.all():  # every target still iterating (always, for one): whole arrays, no copies
            q, pos, jac, err, lam = _lm_step(target, q, pos, jac, err, lam, eye)
        else:
            rows = np.repeat(running, n)
            q[rows], pos[rows], jac[rows], err[rows], lam[rows] = _lm_step(
                target[rows], q[rows], pos[rows], jac[rows], err[rows], lam[rows], eye)
        running &= ~(err.reshape(m, n).max(axis=1) < 1e-10)
        if not running.any():
            break
    return q.reshape(m, n, 4), err.reshape(m, n)


def _lm_step(target, q, pos, jac, err, lam, eye):
    """One projected damped-least-squares step of every row: each row moves only if it gets nearer,
    and its damping falls (it did) or rises (it did not)."""
    residual = target - pos
    jt = np.swapaxes(jac, -1, -2)
    step = np.linalg.solve(jt @ jac + lam[:, None, None] * eye, (jt @ residual[..., None]))[..., 0]
    trial = np.clip(q + step, LOWER_RAD, UPPER_RAD)
    pos_t, jac_t = point_position_and_jacobian(trial)
    err_t = np.linalg.norm(pos_t - target, axis=-1)
    better = err_t < err
    return (np.where(better[:, None], trial, q), np.where(better[:, None], pos_t, pos),
            np.where(better[:, None, None], jac_t, jac), np.where(better, err_t, err),
            np.where(better, lam * 0.3, lam * 10.0).clip(1e-9, 1e3))
