"""The arm's trajectory problem as the SCP loop (``scp.py``) sees it.

:class:`ArmProblem` holds a :class:`~scp_baseline.problem.PlanningProblem` with its rows
(``terms.py``: corridor boxes, the terminal hand target, obstacle clearances): the iterate is the
trajectory theta_1..theta_T (T, 4), one block per knot; the simple bounds are the joint limits and
the fixed final configuration; the cost is the l1 distance to the reference path and the velocity
term; the hard violation is that of the rows that are not soft, the limit violation that of the
joint, step and terminal limits. It also answers the questions a plan's result asks (cut between
knots, row labels, violation per term), and :func:`face_hint_starts` and :func:`multistart_key`
give the multistart over the faces of the boxes; its subproblems are posed in the solvers' types
(``solvers``).
"""

from __future__ import annotations

from typing import Optional

import numpy as np

from nao_reach_env.robot_spec import LOWER_RAD, N_JOINTS, UPPER_RAD

from .problem import PlannerSettings, PlanningProblem
from .scp import Evaluation, RowModel
from .solvers import SubproblemData, SubproblemShape
from .terms import FACES, ArmTerms, build_terms

__all__ = ["ArmProblem", "face_hint_starts", "multistart_key", "subproblem_shape"]


def _steps(theta_init: np.ndarray, theta: np.ndarray) -> np.ndarray:
    """The knots' steps (T, 4): theta_t - theta_{t-1}, from theta_init."""
    d = np.empty(np.shape(theta))  # float64, as np.diff(np.vstack(...)) of float64 theta_init gave
    d[0] = theta[0] - theta_init
    d[1:] = theta[1:] - theta[:-1]
    return d


class ArmProblem:
    """A planning problem, a starting trajectory and face hints, with the problem's rows, posed
    for the planner's ``settings`` (their model and proximal weight fix the subproblem's shape).

    ``initial_guess`` (T, 4) defaults to the problem's (the paper's straight line);
    ``face_hints`` has one entry per obstacle, None or a face name ("-x", ..., "+z") by which to
    pass that obstacle (see ``terms.build_terms``).
    """

    def __init__(
        self,
        problem: PlanningProblem,
        settings: PlannerSettings,
        initial_guess: Optional[np.ndarray] = None,
        face_hints: Optional[tuple] = None,
    ) -> None:
        if not isinstance(problem, PlanningProblem):
            raise ValueError(f"problem is a {type(problem).__name__}, not a PlanningProblem")
        T = problem.n_knots
        if initial_guess is None:
            guess = problem.initial_guess()
        else:
            guess = np.array(initial_guess, dtype=float)
            if guess.shape != (T, N_JOINTS):
                raise ValueError(f"initial_guess has shape {guess.shape}; expected ({T}, {N_JOINTS})")
            if not np.isfinite(guess).all():
                raise ValueError("initial_guess contains NaN or inf")
        self.problem = problem
        self.face_hints = face_hints
        self.terms: ArmTerms = build_terms(problem, face_hints)
        self.row_slack_weights = problem.weights.slack_per_m * self.terms.row_weights
        self._guess = guess
        self._shape = subproblem_shape(problem, settings, self.terms)

    def start(self) -> np.ndarray:
        """The initial guess (T, 4), before projection."""
        return self._guess

    @property
    def unique_step(self) -> bool:
        """True when the subproblems' objective is strictly convex in theta: a velocity or a
        proximal term (the velocity term's Hessian, a path's Laplacian with its start fixed, is
        positive definite). The l1 term and the slacks alone leave optima that are not unique."""
        return self._shape.velocity_weight > 0 or self._shape.proximal_weight > 0

    def project(self, theta: np.ndarray) -> np.ndarray:
        """theta clipped to the joint limits, with the fixed final configuration (if any) set."""
        new = np.clip(theta, LOWER_RAD, UPPER_RAD)
        if self.problem.fixed_final:
            new[-1] = self.problem.theta_final_rad
        return new

    def trust_box(self, theta: np.ndarray, radius_rad: float) -> tuple[np.ndarray, np.ndarray]:
        """The joint limits intersected with the box theta +- radius: (lower, upper), each (T, 4)."""
        return np.maximum(theta - radius_rad, LOWER_RAD), np.minimum(theta + radius_rad, UPPER_RAD)

    def cost(self, theta: np.ndarray) -> float:
        """l1 distance to the reference path plus the velocity term."""
        p, w = self.problem, self.problem.weights
        c = 0.0
        if w.l1_reference > 0:
            c += w.l1_reference * float(np.abs(theta - p.reference_rad).sum())
        if w.velocity > 0:
            d = _steps(p.theta_init_rad, theta)
            c += w.velocity * float((d * d).sum())
        return c

    def limit_violation(self, theta: np.ndarray) -> float:
        """Sum of joint-limit, step-limit and terminal-configuration violations (rad)."""
        p = self.problem
        v = float(np.maximum(theta - UPPER_RAD, 0).sum() + np.maximum(LOWER_RAD - theta, 0).sum())
        if p.max_step_rad is not None:
            d = np.abs(_steps(p.theta_init_rad, theta))
            v += float(np.maximum(d - p.max_step_rad, 0).sum())
        if p.fixed_final:
            v += float(np.abs(theta[-1] - p.theta_final_rad).sum())
        return v

    def evaluate(self, theta: np.ndarray) -> Evaluation:
        """(merit, cost, position violation of the hard rows in m, limit violation in rad)."""
        g = self.terms.values(theta)
        pos_viol = float(np.maximum(g[self.terms.row_hard], 0).sum())
        cost = self.cost(theta)
        merit = cost + float(self.row_slack_weights @ np.maximum(g, 0))
        return Evaluation(merit, cost, pos_viol, self.limit_violation(theta))

    def model_merit(self, theta: np.ndarray, row_values: np.ndarray) -> float:
        """The merit at theta with the rows' values given (the model's)."""
        return self.cost(theta) + float(self.row_slack_weights @ np.maximum(row_values, 0))

    def local_model(self, theta: np.ndarray) -> RowModel:
        """Value, gradient and Hessian of every row at theta; a row's block is its knot."""
        return self.terms.model(theta)

    def between_knots_violation_m(self, theta: np.ndarray) -> float:
        """Obstacle penetration of the arm points between consecutive knots (theta_0 included)."""
        return self.terms.obstacle_violation_between_knots(self.problem.theta_init_rad, theta)

    def row_labels(self) -> tuple[str, ...]:
        """The term label of every row."""
        return tuple(self.terms.labels())

    def violation_by_term(self, theta: np.ndarray) -> dict[str, float]:
        """True violation (m) summed per term label, soft terms too."""
        return self.terms.violation_by_term(theta)

    def subproblem_key(self) -> SubproblemShape:
        """The subproblems' structure: the solver cache key."""
        return self._shape

    def subproblem_data(self, theta: np.ndarray, radius_rad: float, model: RowModel,
                        factor: Optional[np.ndarray]) -> SubproblemData:
        """The convex subproblem at theta within the trust radius, in the solvers' types."""
        p = self.problem
        lower, upper = self.trust_box(theta, radius_rad)
        return SubproblemData(
            theta_bar=theta,
            lower=lower,
            upper=upper,
            theta_init=p.theta_init_rad,
            theta_final=p.theta_final_rad,
            max_step=p.max_step_rad,
            reference=p.reference_rad,
            l1_weight=p.weights.l1_reference,
            slack_weight=self.row_slack_weights,
            row_value=model.value,
            row_grad=model.grad,
            row_sqrt_hess=factor,
        )


def subproblem_shape(problem: PlanningProblem, settings: PlannerSettings, terms: ArmTerms) -> SubproblemShape:
    """The structure (solver cache key) of a problem's subproblems."""
    w = problem.weights
    return SubproblemShape(
        n_knots=problem.n_knots,
        n_joints=problem.theta_init_rad.size,
        row_knots=tuple(terms.knots.tolist()),
        fixed_final=problem.fixed_final,
        has_step_limit=problem.max_step_rad is not None,
        use_l1=w.l1_reference > 0,
        velocity_weight=float(w.velocity),
        second_order=settings.model == "second_order",
        proximal_weight=float(settings.proximal_weight),
    )


def face_hint_starts(problem: PlanningProblem, hinted: Optional[int] = None) -> list[Optional[tuple]]:
    """The face hints of a multistart: None (faces chosen freely), then one finite face of one
    obstacle at a time, of the first ``hinted`` obstacles (all: None)."""
    n = len(problem.obstacles) if hinted is None else hinted
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or not 0 <= n <= len(problem.obstacles):
        raise ValueError(f"hinted={hinted!r} is not a count of the problem's {len(problem.obstacles)} obstacles")
    starts: list = [None]
    for j, obs in enumerate(problem.obstacles[:n]):
        for f, name in enumerate(FACES):
            bound = (obs.lower_m if f < 3 else obs.upper_m)[f % 3]
            if np.isfinite(bound):
                hints = [None] * len(problem.obstacles)
                hints[j] = name
                starts.append(tuple(hints))
    return starts


def multistart_key(result, feasibility_tol_m: float) -> tuple:
    """The rank of a plan among a multistart's (least first): successful plans before the rest,
    then those that keep clear between the knots, then least cut between knots, then least merit
    (successful plans) or least violation (the rest). ``result`` is a ``PlanResult``."""
    tunnels = result.between_knots_violation_m > feasibility_tol_m
    return (
        not result.success,
        tunnels,
        result.between_knots_violation_m if tunnels else 0.0,
        result.true_objective if result.success else result.true_infeasibility,
    )
