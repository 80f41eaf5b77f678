"""The paper's experiment (Nao right arm around a spherical obstacle) in SI units.

The prototype measured lengths in decimetres, so its slack weight delta = 1.5 per decimetre is
delta = 15 per metre here, with gamma = 1.1 per radian unchanged. Ratios gamma/delta quoted by the
paper (1.8) are in its units: ``ratio_paper = gamma / (delta_SI / 10)``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Optional

import numpy as np

from nao_reach_env.kinematics import HAND, point_derivatives, point_position
from nao_reach_env.paper import (
    DECIMETRES_PER_METRE,
    DELTA_PER_M,
    GAMMA_PER_RAD,
    PAPER_ITERATIONS,
    PAPER_N_KNOTS,
    PAPER_SPHERE_CENTER_M,
    PAPER_SPHERE_RADIUS_M,
    PAPER_SPHERE_SAFETY,
    PAPER_THETA_FINAL_RAD,
    PAPER_THETA_INIT_RAD,
    PAPER_TRUST_RADIUS_RAD,
)
from nao_reach_env.robot_spec import LOWER_RAD, UPPER_RAD

from .fastkin import split_hessian
from .optimizer import Planner
from .problem import KnotBoxes, ObjectiveWeights, ObstacleBox, PlannerSettings, PlanningProblem

__all__ = [
    "PaperObstacle",
    "PAPER_OBSTACLE",
    "PAPER_THETA_INIT_RAD",
    "PAPER_THETA_FINAL_RAD",
    "DELTA_PER_M",
    "GAMMA_PER_RAD",
    "DECIMETRES_PER_METRE",
    "paper_corridor",
    "paper_problem",
    "paper_settings",
    "paper_obstacle_problem",
    "approximation_error",
    "stall_sweep",
]



@dataclass(frozen=True)
class PaperObstacle:
    """A sphere treated in the y-z plane only (a cylinder along x), inflated by ``safety``."""

    center_m: tuple[float, float, float] = PAPER_SPHERE_CENTER_M
    radius_m: float = PAPER_SPHERE_RADIUS_M
    safety: float = PAPER_SPHERE_SAFETY

    @property
    def inflated_radius_m(self) -> float:
        return self.radius_m * self.safety

    def as_box(self) -> ObstacleBox:
        """The inflated obstacle as a box, infinite along x."""
        r = self.inflated_radius_m
        return ObstacleBox(np.array(self.center_m), np.array([np.inf, r, r]))


PAPER_OBSTACLE = PaperObstacle()


def paper_corridor(
    theta_init_rad: np.ndarray, n_knots: int, obstacle: PaperObstacle = PAPER_OBSTACLE
) -> KnotBoxes:
    """The paper's hand-made three-phase corridor of boxes around the obstacle (hand y and z only).

    For a hand that starts below the obstacle: first third z <= c_z - r and y <= y_init; second
    third y <= c_y - r; last third z >= c_z + r. Starting above mirrors phases one and three.
    """
    if n_knots < 3:
        raise ValueError(f"n_knots={n_knots} is below 3; the corridor has three phases")
    start = point_position(np.asarray(theta_init_rad, dtype=float), HAND)
    c = np.asarray(obstacle.center_m)
    r = obstacle.inflated_radius_m
    if np.hypot(start[1] - c[1], start[2] - c[2]) < r:
        raise ValueError(
            f"theta_init_rad puts the hand at (y, z)=({start[1]:.4f}, {start[2]:.4f}) m, inside the "
            f"inflated obstacle (radius {r:.4f} m about ({c[1]:.4f}, {c[2]:.4f}))"
        )
    below = start[2] < c[2]
    lo = np.full((n_knots, 3), -np.inf)
    hi = np.full((n_knots, 3), np.inf)
    phase = (np.arange(n_knots) * 3) // n_knots
    p1, p2, p3 = phase == 0, phase == 1, phase == 2
    hi[p1, 1] = start[1]
    if below:
        hi[p1, 2] = c[2] - r
        lo[p3, 2] = c[2] + r
    else:
        lo[p1, 2] = c[2] + r
        hi[p3, 2] = c[2] - r
    hi[p2, 1] = c[1] - r
    return KnotBoxes("hand", lo, hi)


def paper_problem(
    gamma_per_rad: float = GAMMA_PER_RAD, delta_per_m: float = DELTA_PER_M, n_knots: int = PAPER_N_KNOTS
) -> PlanningProblem:
    """The paper's problem: straight-line reference, fixed final configuration, the corridor."""
    return PlanningProblem(
        theta_init_rad=PAPER_THETA_INIT_RAD,
        theta_final_rad=PAPER_THETA_FINAL_RAD,
        n_knots=n_knots,
        corridors=(paper_corridor(PAPER_THETA_INIT_RAD, n_knots),),
        weights=ObjectiveWeights(l1_reference=gamma_per_rad, velocity=0.0, slack_per_m=delta_per_m),
    )


def paper_obstacle_problem(n_knots: int = PAPER_N_KNOTS, margin_m: float = 0.0) -> PlanningProblem:
    """The same motion with the obstacle as a box and faces picked each iteration (no corridor)."""
    from .problem import Clearance

    return PlanningProblem(
        theta_init_rad=PAPER_THETA_INIT_RAD,
        theta_final_rad=PAPER_THETA_FINAL_RAD,
        n_knots=n_knots,
        obstacles=(PAPER_OBSTACLE.as_box(),),
        clearances=(Clearance("hand", margin_m),),
        weights=ObjectiveWeights(l1_reference=GAMMA_PER_RAD, velocity=0.0, slack_per_m=DELTA_PER_M),
        clear_between_knots=False,  # the paper's rows, at the knots
    )


def paper_settings(**overrides) -> PlannerSettings:
    """The paper's loop: second-order model, fixed trust box 0.075 rad, 12 iterations, no convergence test."""
    kw = dict(
        model="second_order",
        interface="direct",
        solver="clarabel",
        max_iterations=PAPER_ITERATIONS,
        stop_on_convergence=False,
        trust_region="fixed",
        trust_radius_rad=PAPER_TRUST_RADIUS_RAD,
    )
    kw.update(overrides)
    return PlannerSettings(**kw)


def approximation_error(radius_rad: float, n_points: int = 200, n_samples: int = 200, seed: int = 0) -> dict:
    """Real error of the convex and concave second-order models of the hand position.

    ``n_points`` expansion points theta_0 uniform in the joint limits, ``n_samples`` offsets phi
    uniform in the box |phi|_inf <= r (kept within the limits); the error of each model is
    |k(theta_0 + phi) - K(theta_0 + phi)| for each of x, y, z, compared at the sample point (the
    prototype compared with K at theta_0). Returns the errors and their summary in metres.
    """
    rng = np.random.default_rng(seed)
    theta0 = rng.uniform(LOWER_RAD, UPPER_RAD, size=(n_points, 4))
    phi = rng.uniform(-radius_rad, radius_rad, size=(n_points, n_samples, 4))
    sample = np.clip(theta0[:, None, :] + phi, LOWER_RAD, UPPER_RAD)
    phi = sample - theta0[:, None, :]
    pos0, jac, hess = point_derivatives(theta0, HAND)  # (P,3), (P,3,4), (P,3,4,4)
    true = point_position(sample, HAND)  # (P,S,3)
    lp, ln = split_hessian(hess)  # (P,3,4,4)
    lin = pos0[:, None, :] + np.einsum("pcj,psj->psc", jac, phi)
    quad_p = (np.einsum("pcij,psj->psci", lp, phi) ** 2).sum(-1)
    quad_n = (np.einsum("pcij,psj->psci", ln, phi) ** 2).sum(-1)
    k_cvx = lin + quad_p
    k_ccv = lin - quad_n
    err_cvx = np.abs(k_cvx - true)
    err_ccv = np.abs(k_ccv - true)
    # The prototype's measure: the expansion at the sample against K at the expansion point.
    proto = np.abs(k_ccv - pos0[:, None, :])
    return {
        "radius_rad": float(radius_rad),
        "mean_convex_m": float(err_cvx.mean()),
        "mean_concave_m": float(err_ccv.mean()),
        "max_m": float(max(err_cvx.max(), err_ccv.max())),
        "max_convex_m": float(err_cvx.max()),
        "max_concave_m": float(err_ccv.max()),
        "mean_second_order_taylor_m": float(np.abs(lin + quad_p - quad_n - true).mean()),
        "mean_first_order_m": float(np.abs(lin - true).mean()),
        "convex_over_fraction": float((k_cvx >= true).mean()),
        "concave_under_fraction": float((k_ccv <= true).mean()),
        "prototype_measure_mean_m": float(proto.mean()),
        "prototype_measure_max_m": float(proto.max()),
        "errors_convex_m": err_cvx.mean(axis=-1).ravel(),
        "errors_concave_m": err_ccv.mean(axis=-1).ravel(),
    }


def stall_sweep(
    ratios_paper_units: np.ndarray,
    iterations: int = 30,
    settings: Optional[PlannerSettings] = None,
    feasibility_tol_m: float = 1e-5,
) -> dict:
    """Plan the paper problem for each gamma/delta ratio (paper units, delta in per decimetre).

    delta stays 15 per metre; gamma = ratio * delta / 10. Returns per-ratio final infeasibility and
    the smallest ratio at which the obstacle is not avoided (the corridor not met).
    """
    settings = settings or paper_settings(max_iterations=iterations)
    planner = Planner(settings)
    rows = []
    stall = None
    for ratio in np.asarray(ratios_paper_units, dtype=float):
        gamma = float(ratio) * DELTA_PER_M / DECIMETRES_PER_METRE
        res = planner.plan(paper_problem(gamma_per_rad=gamma))
        avoided = res.position_violation_m <= feasibility_tol_m
        rows.append(
            {
                "ratio_paper_units": float(ratio),
                "ratio_si": gamma / DELTA_PER_M,
                "gamma_per_rad": gamma,
                "initial_infeasibility_m": res.initial_infeasibility,
                "final_infeasibility_m": res.position_violation_m,
                "avoided": bool(avoided),
                "slacks_never_move": bool(res.position_violation_m >= 0.99 * res.initial_infeasibility),
                "status": res.status.value,
            }
        )
        if not avoided and stall is None:
            stall = float(ratio)
    return {"rows": rows, "stall_ratio": stall, "iterations": iterations}
