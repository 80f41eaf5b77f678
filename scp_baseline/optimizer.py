"""The sequential convex programming loop, in the manner of TrajOpt.

The loop knows nothing about arms. It asks the terms (``terms.py``) for the true value of every
row and for a local model (value, gradient, Hessian); it builds the convex model (the Hessian
eigen-split, its PSD part kept: the paper's convex upper model of an upper bound and concave
lower model of a lower bound), solves the subproblem, compares the true merit improvement with
the model's, and keeps or changes the trust region. The merit is the exact l1 penalty
``cost(theta) + slack_weight * sum_r weight_r max(g_r(theta), 0)``, which is also the paper's "true
objective".
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from enum import Enum
from typing import Optional

import numpy as np

from nao_reach_env.robot_spec import LOWER_RAD, N_JOINTS, UPPER_RAD

from .blas import single_threaded
from .fastkin import convex_factor
from .problem import PlannerSettings, PlanningProblem
from .solvers import SubproblemData, SubproblemShape, make_solver
from .terms import ArmTerms, build_terms

__all__ = ["PlanStatus", "IterationRecord", "PlanResult", "Planner", "plan", "subproblem_shape"]


class PlanStatus(str, Enum):
    """How a plan ended."""

    CONVERGED = "converged"  # converged, and feasible under the true kinematics
    CONVERGED_INFEASIBLE = "converged_infeasible"  # converged with residual violation (obstacle not cleared)
    SUBPROBLEM_INFEASIBLE = "subproblem_infeasible"  # the solver certified a subproblem infeasible
    SUBPROBLEM_UNBOUNDED = "subproblem_unbounded"  # the solver certified a subproblem unbounded
    ITERATION_LIMIT = "iteration_limit"  # max_iterations reached without convergence
    NUMERICAL_FAILURE = "numerical_failure"  # the solver failed, or the result breaks a hard limit


@dataclass(frozen=True)
class IterationRecord:
    """One subproblem solve. Values after the step are those of the trajectory the loop keeps."""

    iteration: int
    accepted: bool
    solver_status: str
    trust_radius_rad: float
    true_infeasibility: (
        float  # sum of every violation under the true kinematics (m for positions, rad for limits)
    )
    true_objective: float  # merit: cost + slack weight * position violation
    true_cost: float
    model_objective: float
    predicted_improvement: float
    actual_improvement: float
    step_rad: float  # largest change of any joint at any knot
    convexify_s: float
    solve_s: float


@dataclass(frozen=True, eq=False)
class PlanResult:
    """The planner's answer: a status, the trajectory theta_1..theta_T and the per-iteration history."""

    status: PlanStatus
    message: str
    trajectory_rad: np.ndarray  # (T, 4), knots 1..T (theta_0 is the problem's theta_init_rad)
    theta_init_rad: np.ndarray
    feasible: bool
    true_infeasibility: float
    true_objective: float
    true_cost: float
    position_violation_m: float  # hard rows only
    limit_violation_rad: float
    history: tuple[IterationRecord, ...]
    initial_infeasibility: float
    initial_objective: float
    certificate: Optional[np.ndarray] = None
    wall_s: float = 0.0
    row_labels: tuple[str, ...] = field(default=())
    face_hints: Optional[tuple] = None
    between_knots_violation_m: float = 0.0  # obstacle penetration between knots (diagnostic)
    violation_by_term: dict = field(default_factory=dict)  # true violation (m) per term label, soft ones too

    @property
    def success(self) -> bool:
        """A feasible trajectory that respects every hard limit, from a loop that ended normally."""
        return self.feasible and self.status in (PlanStatus.CONVERGED, PlanStatus.ITERATION_LIMIT)

    @property
    def n_iterations(self) -> int:
        return len(self.history)

    def full_trajectory(self) -> np.ndarray:
        """theta_0..theta_T, shape (T + 1, 4)."""
        return np.vstack([self.theta_init_rad, self.trajectory_rad])

    def first_feasible_iteration(self, tol: float = 1e-5) -> Optional[int]:
        """The first accepted iteration (1-based) from which every later iterate is feasible."""
        first = None
        for rec in self.history:
            if not rec.accepted:
                continue
            if rec.true_infeasibility <= tol:
                first = rec.iteration if first is None else first
            else:
                first = None
        return first


def subproblem_shape(problem: PlanningProblem, settings: PlannerSettings, terms: ArmTerms) -> SubproblemShape:
    """The structure (solver cache key) of a problem's subproblems."""
    w = problem.weights
    return SubproblemShape(
        n_knots=problem.n_knots,
        n_joints=N_JOINTS,
        row_knots=tuple(int(k) for k in terms.knots),
        fixed_final=problem.fixed_final,
        has_step_limit=problem.max_step_rad is not None,
        use_l1=w.l1_reference > 0,
        velocity_weight=float(w.velocity),
        second_order=settings.model == "second_order",
        proximal_weight=float(settings.proximal_weight),
    )


class _Evaluator:
    """True cost, violations and merit of trajectories of one problem."""

    def __init__(self, problem: PlanningProblem, terms: ArmTerms) -> None:
        self.p = problem
        self.terms = terms
        self.w = problem.weights
        self.row_slack_weights = problem.weights.slack_per_m * terms.row_weights

    def cost(self, theta: np.ndarray) -> float:
        p, w = self.p, self.w
        c = 0.0
        if w.l1_reference > 0:
            c += w.l1_reference * float(np.abs(theta - p.reference_rad).sum())
        if w.velocity > 0:
            d = np.diff(np.vstack([p.theta_init_rad, theta]), axis=0)
            c += w.velocity * float((d * d).sum())
        return c

    def limit_violation(self, theta: np.ndarray) -> float:
        """Sum of joint-limit, step-limit and terminal-configuration violations (rad)."""
        p = self.p
        v = float(np.maximum(theta - UPPER_RAD, 0).sum() + np.maximum(LOWER_RAD - theta, 0).sum())
        if p.max_step_rad is not None:
            d = np.abs(np.diff(np.vstack([p.theta_init_rad, theta]), axis=0))
            v += float(np.maximum(d - p.max_step_rad, 0).sum())
        if p.fixed_final:
            v += float(np.abs(theta[-1] - p.theta_final_rad).sum())
        return v

    def evaluate(self, theta: np.ndarray) -> tuple[float, float, float, float]:
        """(merit, cost, position violation, limit violation)."""
        g = self.terms.values(theta)
        pos_viol = float(np.maximum(g[self.terms.row_hard], 0).sum())
        cost = self.cost(theta)
        merit = cost + float(self.row_slack_weights @ np.maximum(g, 0))
        return merit, cost, pos_viol, self.limit_violation(theta)


class Planner:
    """An SCP planner with fixed settings; keeps one solver per subproblem shape for reuse.

    Repeated calls on problems of the same shape (knots, rows, terminal kind, weights) re-value
    the solver's data in place and warm-start it, which is what receding-horizon use needs.
    """

    def __init__(self, settings: Optional[PlannerSettings] = None, max_cached_solvers: int = 16) -> None:
        self.settings = settings if settings is not None else PlannerSettings()
        if max_cached_solvers < 1:
            raise ValueError(f"max_cached_solvers={max_cached_solvers} is below 1")
        self.max_cached_solvers = max_cached_solvers
        self._solvers: dict = {}

    def solver_for(self, shape: SubproblemShape):
        """The cached subproblem solver for a shape, built on first use (least recently used evicted)."""
        s = self.settings
        key = (shape, s.interface, s.solver, s.solver_tol, s.solver_max_iter)
        solver = self._solvers.pop(key, None)
        if solver is None:
            solver = make_solver(shape, s.interface, s.solver, tol=s.solver_tol, max_iter=s.solver_max_iter)
            while len(self._solvers) >= self.max_cached_solvers:
                self._solvers.pop(next(iter(self._solvers)))
        self._solvers[key] = solver
        return solver

    def plan_multistart(
        self,
        problem: PlanningProblem,
        initial_guess: Optional[np.ndarray] = None,
        stop_at_first_success: bool = False,
    ) -> PlanResult:
        """Plan with face selection free, then once per finite face of each obstacle as a hint.

        Local face choice can leave the arm pressed against a face it cannot get round (a local
        optimum of the penalty); hinting each face in turn tries each way round every obstacle.
        Returns the successful plan of least merit among those that also keep clear between the
        knots (``between_knots_violation_m``), else the successful one that cuts least between
        knots, else the one of least violation.
        """
        from .terms import FACES

        if not self.settings.check_between_knots:
            raise ValueError("plan_multistart ranks plans by their cut between knots: "
                             "check_between_knots=False leaves it unmeasured")
        starts: list = [None]
        for j, obs in enumerate(problem.obstacles):
            for f, name in enumerate(FACES):
                bound = (obs.lower_m if f < 3 else obs.upper_m)[f % 3]
                if np.isfinite(bound):
                    hints = [None] * len(problem.obstacles)
                    hints[j] = name
                    starts.append(tuple(hints))
        best = None
        for hints in starts:
            res = self.plan(problem, initial_guess, face_hints=hints)
            tunnels = res.between_knots_violation_m > self.settings.feasibility_tol_m
            key = (
                not res.success,
                tunnels,
                res.between_knots_violation_m if tunnels else 0.0,
                res.true_objective if res.success else res.true_infeasibility,
            )
            if best is None or key < best[0]:
                best = (key, res)
            if stop_at_first_success and res.success:
                break
        return best[1]

    def plan(
        self,
        problem: PlanningProblem,
        initial_guess: Optional[np.ndarray] = None,
        face_hints: Optional[tuple] = None,
    ) -> PlanResult:
        """Plan a trajectory for ``problem``, starting from ``initial_guess`` (T, 4) or the paper's.

        ``face_hints``: one entry per obstacle, None or a face name ("-x", ..., "+z") by which to
        pass that obstacle (see ``terms.build_terms``).
        """
        with single_threaded():
            return self._plan(problem, initial_guess, face_hints)

    def _plan(self, problem: PlanningProblem, initial_guess: Optional[np.ndarray],
              face_hints: Optional[tuple]) -> PlanResult:
        t_start = time.perf_counter()
        if not isinstance(problem, PlanningProblem):
            raise ValueError(f"problem is a {type(problem).__name__}, not a PlanningProblem")
        s = self.settings
        T = problem.n_knots
        if initial_guess is None:
            theta = problem.initial_guess()
        else:
            theta = np.array(initial_guess, dtype=float)
            if theta.shape != (T, N_JOINTS):
                raise ValueError(f"initial_guess has shape {theta.shape}; expected ({T}, {N_JOINTS})")
            if not np.isfinite(theta).all():
                raise ValueError("initial_guess contains NaN or inf")
        theta = np.clip(theta, LOWER_RAD, UPPER_RAD)
        if problem.fixed_final:
            theta[-1] = problem.theta_final_rad
        terms = build_terms(problem, face_hints)
        shape = subproblem_shape(problem, s, terms)
        solver = self.solver_for(shape)
        ev = _Evaluator(problem, terms)
        second = s.model == "second_order"
        w = problem.weights
        knots = terms.knots
        row_w = ev.row_slack_weights

        merit, cost, pos_viol, lim_viol = ev.evaluate(theta)
        init_infeas, init_merit = pos_viol + lim_viol, merit
        radius = s.trust_radius_rad
        history: list[IterationRecord] = []
        status: Optional[PlanStatus] = None
        message = ""
        certificate = None
        it = 0

        def record(accepted: bool, model_obj: float, predicted: float, actual: float, step: float) -> IterationRecord:
            """This solve's record, with the kept trajectory's true values (read when called)."""
            return IterationRecord(it, accepted, sol.solver_status, radius, pos_viol + lim_viol, merit, cost,
                                   model_obj, predicted, actual, step, convexify_s, sol.solve_s)

        while it < s.max_iterations and status is None:
            it += 1
            t0 = time.perf_counter()
            model = terms.model(theta)
            L = convex_factor(model.hess) if second else None
            convexify_s = time.perf_counter() - t0
            # The model's merit at the iterate; it equals the true merit unless a term's model is
            # not exact there (an obstacle row bounding a face other than the shallowest).
            model_at_bar = cost + float(row_w @ np.maximum(model.value, 0))
            rejections = 0
            while True:
                data = SubproblemData(
                    theta_bar=theta,
                    lower=np.maximum(theta - radius, LOWER_RAD),
                    upper=np.minimum(theta + radius, UPPER_RAD),
                    theta_init=problem.theta_init_rad,
                    theta_final=problem.theta_final_rad,
                    max_step=problem.max_step_rad,
                    reference=problem.reference_rad,
                    l1_weight=w.l1_reference,
                    slack_weight=row_w,
                    row_value=model.value,
                    row_grad=model.grad,
                    row_sqrt_hess=L,
                )
                sol = solver.solve(data)
                if sol.status not in ("optimal", "inaccurate"):
                    history.append(record(False, float("nan"), float("nan"), float("nan"), 0.0))
                    certificate = sol.certificate
                    status = {
                        "infeasible": PlanStatus.SUBPROBLEM_INFEASIBLE,
                        "unbounded": PlanStatus.SUBPROBLEM_UNBOUNDED,
                    }.get(sol.status, PlanStatus.NUMERICAL_FAILURE)
                    message = f"iteration {it}: subproblem {sol.status} ({sol.solver_status})"
                    break
                new = np.clip(sol.theta, LOWER_RAD, UPPER_RAD)
                if problem.fixed_final:
                    new[-1] = problem.theta_final_rad
                d = new[knots] - theta[knots]
                g_model = model.value + np.einsum("rj,rj->r", model.grad, d)
                if second:
                    g_model = g_model + np.einsum("rij,rj->ri", L, d).__pow__(2).sum(axis=1)
                model_obj = ev.cost(new) + float(row_w @ np.maximum(g_model, 0))
                predicted = model_at_bar - model_obj
                n_merit, n_cost, n_pos, n_lim = ev.evaluate(new)
                actual = merit - n_merit
                step = float(np.abs(new - theta).max())
                if s.trust_region == "fixed":
                    accepted = True
                else:
                    small = predicted <= s.improvement_abs_tol + s.improvement_rel_tol * abs(merit)
                    accepted = actual > 0 and (small or actual >= s.accept_ratio * predicted)
                    if not accepted and model_at_bar > merit + 1e-12 and predicted > 0:
                        # The model changed (a new face): judge the step by the true merit alone.
                        accepted = actual > 0
                    if small and not accepted:
                        # Nothing left to gain in the model: converged here, keep the iterate.
                        history.append(record(False, model_obj, predicted, actual, step))
                        status = PlanStatus.CONVERGED
                        message = (
                            f"iteration {it}: predicted merit improvement {predicted:.3g} below tolerance"
                        )
                        break
                if accepted:
                    theta = new
                    merit, cost, pos_viol, lim_viol = n_merit, n_cost, n_pos, n_lim
                history.append(record(accepted, model_obj, predicted, actual, step))
                if s.trust_region == "adaptive":
                    if accepted:
                        if predicted > 0 and actual >= s.expand_ratio * predicted:
                            radius = min(radius * s.trust_expand, s.max_trust_radius_rad)
                    else:
                        radius *= s.trust_shrink
                        rejections += 1
                        if radius < s.min_trust_radius_rad:
                            radius = s.min_trust_radius_rad
                            status = PlanStatus.CONVERGED
                            message = (
                                f"iteration {it}: trust region shrank below {s.min_trust_radius_rad} rad"
                            )
                            break
                        if rejections > s.max_rejections:
                            status = PlanStatus.CONVERGED
                            message = (
                                f"iteration {it}: no improving step after {rejections} trust-region cuts"
                            )
                            break
                        continue
                if s.stop_on_convergence:
                    if predicted <= s.improvement_abs_tol + s.improvement_rel_tol * abs(merit):
                        status = PlanStatus.CONVERGED
                        message = (
                            f"iteration {it}: predicted merit improvement {predicted:.3g} below tolerance"
                        )
                    elif step <= s.step_tol_rad:
                        status = PlanStatus.CONVERGED
                        message = f"iteration {it}: step {step:.3g} rad below tolerance"
                break
        if status is None:
            status = PlanStatus.ITERATION_LIMIT
            message = f"stopped after max_iterations={s.max_iterations}"
        feasible = bool(pos_viol <= s.feasibility_tol_m and lim_viol <= s.limit_tol_rad)
        if lim_viol > s.limit_tol_rad and status in (PlanStatus.CONVERGED, PlanStatus.ITERATION_LIMIT):
            status = PlanStatus.NUMERICAL_FAILURE
            message += f"; the trajectory breaks a joint, step or terminal limit by {lim_viol:.3g} rad in all"
        if status == PlanStatus.CONVERGED and not feasible:
            status = PlanStatus.CONVERGED_INFEASIBLE
            message += f"; residual position violation {pos_viol:.3g} m"
        return PlanResult(
            status=status,
            message=message,
            trajectory_rad=theta,
            theta_init_rad=problem.theta_init_rad,
            feasible=feasible,
            true_infeasibility=pos_viol + lim_viol,
            true_objective=merit,
            true_cost=cost,
            position_violation_m=pos_viol,
            limit_violation_rad=lim_viol,
            history=tuple(history),
            initial_infeasibility=init_infeas,
            initial_objective=init_merit,
            certificate=certificate,
            wall_s=time.perf_counter() - t_start,
            row_labels=tuple(terms.labels()),
            face_hints=face_hints,
            between_knots_violation_m=(terms.obstacle_violation_between_knots(problem.theta_init_rad, theta)
                                       if s.check_between_knots else float("nan")),
            violation_by_term=terms.violation_by_term(theta),
        )


def plan(
    problem: PlanningProblem,
    settings: Optional[PlannerSettings] = None,
    initial_guess: Optional[np.ndarray] = None,
    planner: Optional[Planner] = None,
) -> PlanResult:
    """Plan once. For repeated calls keep a :class:`Planner` (it reuses solver structures)."""
    if planner is None:
        planner = Planner(settings)
    elif settings is not None and settings != planner.settings:
        raise ValueError("settings differ from planner.settings; build a Planner with these settings")
    return planner.plan(problem, initial_guess)
