"""The sequential convex programming loop, in the manner of TrajOpt. It knows nothing of robots.

The loop works on an iterate ``x`` of shape (B, n): B blocks of n variables each. A problem
(:class:`ConvexifiableProblem`) has simple bounds (a projection), a true evaluation, and rows
``g_r(x_{block_r}) <= 0`` that are nonconvex; it offers, at an iterate, a local model of every row
(value, gradient and Hessian with respect to the row's block) and the data of the convex
subproblem. The loop keeps the PSD part of each row's Hessian (its factor ``L_r`` with
``0.5 d^T H_r+ d = |L_r d|^2``: a convex upper model of an upper bound), has the problem pose the
subproblem within a trust region, solves it, compares the true merit improvement with the
model's, and keeps or changes the trust region.

The merit is an exact l1 penalty, ``cost(x) + sum_r w_r max(g_r(x), 0)``; the problem evaluates
it, with the true rows (:meth:`ConvexifiableProblem.evaluate`) or with the model's
(:meth:`ConvexifiableProblem.model_merit`).

The settings' names (``trust_radius_rad``, ``step_tol_rad``) carry the unit of the arm's
variables, radians; for another problem they are in the units of its ``x``.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from enum import Enum
from typing import Any, Callable, Generator, Hashable, NamedTuple, Optional, Protocol, TypeVar, runtime_checkable

import numpy as np

__all__ = [
    "PlanStatus",
    "IterationRecord",
    "RowModel",
    "Evaluation",
    "ConvexifiableProblem",
    "ConvexSolver",
    "LoopSettings",
    "LoopResult",
    "psd_factor",
    "run_scp",
    "run_to_end",
    "scp_iterations",
]

# A rejected step "fits" a cut trust region, so that solving there would give it back, when it is
# inside the region by a margin well above the solvers' accuracy on their bounds (about 1e-6):
# relative, and absolute in the units of x (rad for the arm).
_FITS_REL = 1e-3
_FITS_ABS_RAD = 1e-6

_R = TypeVar("_R")


class PlanStatus(str, Enum):
    """How a plan ended."""

    CONVERGED = "converged"  # converged, and feasible
    CONVERGED_INFEASIBLE = "converged_infeasible"  # converged with residual violation (set by the caller)
    SUBPROBLEM_INFEASIBLE = "subproblem_infeasible"  # the solver certified a subproblem infeasible
    SUBPROBLEM_UNBOUNDED = "subproblem_unbounded"  # the solver certified a subproblem unbounded
    ITERATION_LIMIT = "iteration_limit"  # max_iterations reached without convergence
    ACCEPTED = "accepted"  # the caller's ``stop_when`` took an iterate before convergence (anytime use)
    NUMERICAL_FAILURE = "numerical_failure"  # the solver failed, or the result breaks a hard limit


@dataclass(frozen=True)
class IterationRecord:
    """One subproblem solve. Values after the step are those of the iterate the loop keeps."""

    iteration: int
    accepted: bool
    solver_status: str
    trust_radius_rad: float
    true_infeasibility: float  # hard row violation + limit violation, under the true evaluation
    true_objective: float  # merit: cost + penalty of the row violations
    true_cost: float
    model_objective: float
    predicted_improvement: float
    actual_improvement: float
    step_rad: float  # largest change of any variable
    convexify_s: float
    solve_s: float


@dataclass(frozen=True, eq=False)
class RowModel:
    """Rows g_r(x_{block_r}) <= 0 at an iterate: value (R,), gradient (R, n), Hessian (R, n, n),
    and the block (R,) of x (its index along x's first axis) each row depends on."""

    value: np.ndarray
    grad: np.ndarray
    hess: np.ndarray
    block: np.ndarray


class Evaluation(NamedTuple):
    """The true values at an iterate."""

    merit: float  # cost + penalty of the row violations
    cost: float
    hard_violation: float  # sum of the violations of the rows that decide feasibility
    limit_violation: float  # violation of the limits the subproblem holds as hard constraints


@runtime_checkable
class ConvexifiableProblem(Protocol):
    """What the loop needs of a problem."""

    def start(self) -> np.ndarray:
        """The first iterate (B, n), before projection."""

    def project(self, x: np.ndarray) -> np.ndarray:
        """``x`` moved onto its simple bounds (a new array)."""

    def evaluate(self, x: np.ndarray) -> Evaluation:
        """The true merit, cost, hard violation and limit violation at ``x``."""

    def model_merit(self, x: np.ndarray, row_values: np.ndarray) -> float:
        """The merit at ``x`` with the rows' values replaced by ``row_values`` (R,)."""

    def local_model(self, x: np.ndarray) -> RowModel:
        """Value, gradient, Hessian and block of every nonconvex row at ``x``."""

    def subproblem_key(self) -> Hashable:
        """The structure of this problem's subproblems (the solver cache key)."""

    @property
    def unique_step(self) -> bool:
        """Whether every subproblem has one optimum in ``x`` (its objective strictly convex in
        ``x``, and the trust region its only bound that depends on the radius): then a region cut
        to a size that still holds a rejected step would give that step again, and the loop cuts
        past it without solving."""

    def subproblem_data(
        self, x: np.ndarray, radius: float, model: RowModel, factor: Optional[np.ndarray]
    ) -> Any:
        """The convex subproblem at ``x`` within the trust region ``|x' - x|_inf <= radius`` (the box
        the loop measures steps by), with the rows' model and the PSD factors (R, n, n) of their
        Hessians (None for the first-order model)."""


@runtime_checkable
class ConvexSolver(Protocol):
    """What the loop asks of a solver of the subproblems of one structure (the planner's back ends
    refine it as ``scp_baseline.solvers.SubproblemSolver``).

    ``solve(data)`` returns an object with ``status`` (optimal, inaccurate, infeasible,
    unbounded or failed), ``solver_status``, ``theta`` (the new iterate, if solved),
    ``certificate`` and ``solve_s``.
    """

    def solve(self, data: Any) -> Any: ...


class LoopSettings(Protocol):
    """The settings the loop reads (``scp_baseline.problem.PlannerSettings`` has them)."""

    model: str  # "second_order" or "first_order"
    max_iterations: int
    stop_on_convergence: bool
    trust_region: str  # "fixed" or "adaptive"
    trust_radius_rad: float
    min_trust_radius_rad: float
    max_trust_radius_rad: float
    trust_shrink: float
    trust_expand: float
    accept_ratio: float
    expand_ratio: float
    max_rejections: int
    improvement_abs_tol: float
    improvement_rel_tol: float
    step_tol_rad: float


@dataclass(frozen=True, eq=False)
class LoopResult:
    """The loop's answer: the kept iterate, how the loop ended, and the per-solve history."""

    x: np.ndarray
    status: PlanStatus  # never CONVERGED_INFEASIBLE: feasibility is the caller's judgement
    message: str
    history: tuple[IterationRecord, ...]
    evaluation: Evaluation  # at x
    initial_evaluation: Evaluation  # at the projected start
    certificate: Optional[np.ndarray] = None


def psd_factor(hess: np.ndarray) -> np.ndarray:
    """The factor L (..., n, n) of the PSD part H+ of symmetric matrices: 0.5 d^T H+ d = |L d|^2."""
    lam, vec = np.linalg.eigh(hess)
    return np.sqrt(np.maximum(lam, 0.0) * 0.5)[..., :, None] * np.swapaxes(vec, -1, -2)


def run_scp(problem: ConvexifiableProblem, solver: ConvexSolver, settings: LoopSettings,
            stop_when: Optional[Callable[[np.ndarray, Evaluation], bool]] = None) -> LoopResult:
    """Convexify, solve, accept or reject by the ratio of true to predicted merit improvement, and
    move the trust region, until converged, stopped, or the solver fails.

    ``stop_when(x, evaluation)``, if given, is asked after every accepted step; when it answers
    True the loop ends there with status ``ACCEPTED`` (an anytime caller that wants the first
    iterate good enough for it, not the optimum). The loop is :func:`scp_iterations` run to its end.
    """
    return run_to_end(scp_iterations(problem, solver, settings, stop_when))


def run_to_end(steps: Generator[Any, None, _R]) -> _R:
    """What a generator of steps (such as :func:`scp_iterations`) returns, once run to its end."""
    while True:
        try:
            next(steps)
        except StopIteration as stop:
            return stop.value


def scp_iterations(problem: ConvexifiableProblem, solver: ConvexSolver, settings: LoopSettings,
                   stop_when: Optional[Callable[[np.ndarray, Evaluation], bool]] = None
                   ) -> Generator[IterationRecord, None, LoopResult]:
    """:func:`run_scp`'s loop, paused between subproblem solves: before every solve but the first
    it yields the last solve's record, and at the end it returns the ``LoopResult``. A caller that
    does not ask for the next step at once pauses the loop there; asked later, the loop goes on
    exactly as if it had not paused (so a deadline can stop a plan between two solves and resume it
    at the next decision)."""
    s = settings
    second = s.model == "second_order"
    skip_fitting = bool(problem.unique_step)
    x = problem.project(problem.start())
    merit, cost, hard, limit = initial = problem.evaluate(x)
    radius = s.trust_radius_rad
    history: list[IterationRecord] = []
    status: Optional[PlanStatus] = None
    message = ""
    certificate = None
    it = 0

    def record(accepted: bool, model_obj: float, predicted: float, actual: float,
               step: float) -> IterationRecord:
        """This solve's record, with the kept iterate's true values (read when called)."""
        return IterationRecord(it, accepted, sol.solver_status, radius, hard + limit, merit, cost,
                               model_obj, predicted, actual, step, convexify_s, sol.solve_s)

    while it < s.max_iterations and status is None:
        if history:
            yield history[-1]  # between two solves: the caller may pause here
        it += 1
        t0 = time.perf_counter()
        model = problem.local_model(x)
        L = psd_factor(model.hess) if second else None
        convexify_s = time.perf_counter() - t0
        block = model.block
        # The model's merit at the iterate; it equals the true merit unless a row's model is not
        # exact there (e.g. a disjunctive row whose model bounds another branch).
        model_at_bar = problem.model_merit(x, model.value)
        rejections = 0
        while True:
            if rejections:
                yield history[-1]  # a solve again in a cut region
            sol = solver.solve(problem.subproblem_data(x, radius, model, L))
            if sol.status not in ("optimal", "inaccurate"):
                history.append(record(False, float("nan"), float("nan"), float("nan"), 0.0))
                certificate = sol.certificate
                status = {
                    "infeasible": PlanStatus.SUBPROBLEM_INFEASIBLE,
                    "unbounded": PlanStatus.SUBPROBLEM_UNBOUNDED,
                }.get(sol.status, PlanStatus.NUMERICAL_FAILURE)
                message = f"iteration {it}: subproblem {sol.status} ({sol.solver_status})"
                break
            x_new = problem.project(sol.theta)
            d = x_new[block] - x[block]
            g_model = model.value + np.einsum("rj,rj->r", model.grad, d)
            if second:
                g_model = g_model + (np.einsum("rij,rj->ri", L, d) ** 2).sum(axis=1)
            model_obj = problem.model_merit(x_new, g_model)
            predicted = model_at_bar - model_obj
            n_merit, n_cost, n_hard, n_limit = problem.evaluate(x_new)
            actual = merit - n_merit
            step = float(np.abs(x_new - x).max())
            if s.trust_region == "fixed":
                accepted = True
            else:
                small = predicted <= s.improvement_abs_tol + s.improvement_rel_tol * abs(merit)
                accepted = actual > 0 and (small or actual >= s.accept_ratio * predicted)
                if not accepted and model_at_bar > merit + 1e-12 and predicted > 0:
                    # The model changed (a new branch): judge the step by the true merit alone.
                    accepted = actual > 0
                if small and not accepted:
                    # Nothing left to gain in the model: converged here, keep the iterate.
                    history.append(record(False, model_obj, predicted, actual, step))
                    status = PlanStatus.CONVERGED
                    message = f"iteration {it}: predicted merit improvement {predicted:.3g} below tolerance"
                    break
            if accepted:
                x = x_new
                merit, cost, hard, limit = n_merit, n_cost, n_hard, n_limit
            history.append(record(accepted, model_obj, predicted, actual, step))
            if accepted and stop_when is not None and stop_when(x, Evaluation(merit, cost, hard, limit)):
                status = PlanStatus.ACCEPTED
                message = f"iteration {it}: the caller accepted the iterate"
                break
            if s.trust_region == "adaptive":
                if accepted:
                    if predicted > 0 and actual >= s.expand_ratio * predicted:
                        radius = min(radius * s.trust_expand, s.max_trust_radius_rad)
                else:
                    # Cut the region; while the rejected step still fits in it, the convex
                    # subproblem's optimum is that step again (a smaller box that holds an
                    # optimum keeps it, if it is the only one), so cut again without solving.
                    radius *= s.trust_shrink
                    rejections += 1
                    while (skip_fitting and sol.status == "optimal"
                           and step < radius * (1.0 - _FITS_REL) - _FITS_ABS_RAD
                           and radius >= s.min_trust_radius_rad and rejections <= s.max_rejections):
                        radius *= s.trust_shrink
                        rejections += 1
                    if radius < s.min_trust_radius_rad:
                        radius = s.min_trust_radius_rad
                        status = PlanStatus.CONVERGED
                        message = f"iteration {it}: trust region shrank below {s.min_trust_radius_rad} rad"
                        break
                    if rejections > s.max_rejections:
                        status = PlanStatus.CONVERGED
                        message = f"iteration {it}: no improving step after {rejections} trust-region cuts"
                        break
                    continue
            if s.stop_on_convergence:
                if predicted <= s.improvement_abs_tol + s.improvement_rel_tol * abs(merit):
                    status = PlanStatus.CONVERGED
                    message = f"iteration {it}: predicted merit improvement {predicted:.3g} below tolerance"
                elif step <= s.step_tol_rad:
                    status = PlanStatus.CONVERGED
                    message = f"iteration {it}: step {step:.3g} rad below tolerance"
            break
    if status is None:
        status = PlanStatus.ITERATION_LIMIT
        message = f"stopped after max_iterations={s.max_iterations}"
    return LoopResult(
        x=x,
        status=status,
        message=message,
        history=tuple(history),
        evaluation=Evaluation(merit, cost, hard, limit),
        initial_evaluation=initial,
        certificate=certificate,
    )
