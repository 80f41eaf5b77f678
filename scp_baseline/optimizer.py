"""The SCP planner for the arm: :class:`Planner`, :func:`plan`, :class:`PlanResult`.

A thin layer over the loop (``scp.py``, which knows nothing of robots): it hands the loop the arm's
problem (``arm.py``), keeps one solver per subproblem shape, runs the
loop, and judges the result (feasible under the true kinematics, within every hard limit). The
merit is the exact l1 penalty ``cost(theta) + slack_weight * sum_r weight_r max(g_r(theta), 0)``,
which is also the paper's "true objective".
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from functools import cached_property, partial
from typing import Callable, Generator, Optional

import numpy as np

from .arm import ArmProblem, face_hint_starts, multistart_key
from .blas import single_threaded
from .problem import PlannerSettings, PlanningProblem
from .scp import IterationRecord, LoopResult, PlanStatus, run_to_end, scp_iterations
from .solvers import SubproblemShape, make_solver

__all__ = [
    "PlanStatus",
    "IterationRecord",
    "PlanResult",
    "Planner",
    "plan",
]


# The loop's endings that leave a usable trajectory (a success, if it is also feasible).
ENDED_NORMALLY = (PlanStatus.CONVERGED, PlanStatus.ITERATION_LIMIT, PlanStatus.ACCEPTED)


@dataclass(frozen=True, eq=False)
class PlanResult:
    """The planner's answer: a status, the trajectory theta_1..theta_T and the per-iteration history."""

    status: PlanStatus
    message: str
    trajectory_rad: np.ndarray  # (T, 4), knots 1..T (theta_0 is the problem's theta_init_rad)
    theta_init_rad: np.ndarray
    feasible: bool
    true_infeasibility: float  # every violation under the true kinematics (m for positions, rad for limits)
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
    # The true violation per term label, computed when first read (a diagnostic that costs a
    # tenth of a receding-horizon replan): a callable returning the dict, or None for none. It
    # holds the result's ArmProblem, so a result keeps its problem alive and pickles with it.
    violation_of: Optional[Callable[[], dict]] = field(default=None, repr=False)

    @cached_property
    def violation_by_term(self) -> dict:
        """True violation (m) summed per term label, soft terms too."""
        return {} if self.violation_of is None else self.violation_of()

    @property
    def success(self) -> bool:
        """A feasible trajectory that respects every hard limit, from a loop that ended normally
        (converged, at its iteration limit, or stopped at an iterate the caller accepted)."""
        return self.feasible and self.status in ENDED_NORMALLY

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
        accept: Optional[Callable[[np.ndarray], bool]] = None,
    ) -> PlanResult:
        """Plan with face selection free, then once per finite face of each obstacle as a hint.

        Local face choice can leave the arm pressed against a face it cannot get round (a local
        optimum of the penalty); hinting each face in turn tries each way round every obstacle.
        Returns the successful plan of least merit among those that also keep clear between the
        knots (``between_knots_violation_m``), else the successful one that cuts least between
        knots, else the one of least violation (``arm.multistart_key``). ``accept``: as in ``plan``.
        """
        if not self.settings.check_between_knots:
            raise ValueError("plan_multistart ranks plans by their cut between knots: "
                             "check_between_knots=False leaves it unmeasured")
        best = None
        for hints in face_hint_starts(problem):
            res = self.plan(problem, initial_guess, face_hints=hints, accept=accept)
            key = multistart_key(res, self.settings.feasibility_tol_m)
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
        accept: Optional[Callable[[np.ndarray], bool]] = None,
    ) -> PlanResult:
        """Plan a trajectory for ``problem``, starting from ``initial_guess`` (T, 4) or the paper's.

        ``face_hints``: one entry per obstacle, None or a face name ("-x", ..., "+z") by which to
        pass that obstacle (see ``terms.build_terms``). ``accept(trajectory_rad)``: anytime use;
        the loop stops at the first accepted iterate that is feasible (within the settings'
        tolerances) and that ``accept`` takes (status ``accepted``), rather than at the optimum.
        """
        with single_threaded():
            return run_to_end(self.plan_steps(problem, initial_guess, face_hints, accept))

    def plan_steps(
        self,
        problem: PlanningProblem,
        initial_guess: Optional[np.ndarray] = None,
        face_hints: Optional[tuple] = None,
        accept: Optional[Callable[[np.ndarray], bool]] = None,
    ) -> Generator[IterationRecord, None, PlanResult]:
        """:meth:`plan`, paused between subproblem solves (``scp.scp_iterations``): it yields the
        last solve's record before each further solve and returns the ``PlanResult``; its
        ``wall_s`` counts the time spent in it, not the pauses. Run it where BLAS is single-threaded
        (``blas.single_threaded``), as :meth:`plan` does."""
        s = self.settings
        active_s, t = 0.0, time.perf_counter()
        arm = ArmProblem(problem, s, initial_guess, face_hints)
        stop_when = None
        if accept is not None:
            def stop_when(x: np.ndarray, ev) -> bool:
                return ev.hard_violation <= s.feasibility_tol_m and ev.limit_violation <= s.limit_tol_rad and accept(x)
        steps = scp_iterations(arm, self.solver_for(arm.subproblem_key()), s, stop_when)
        while True:
            try:
                record = next(steps)
            except StopIteration as stop:
                loop = stop.value
                break
            active_s += time.perf_counter() - t
            yield record
            t = time.perf_counter()
        return self._result(problem, arm, loop, face_hints, active_s + time.perf_counter() - t)

    def _result(self, problem: PlanningProblem, arm: ArmProblem, loop: LoopResult,
                face_hints: Optional[tuple], wall_s: float) -> PlanResult:
        """The plan of a finished loop that took ``wall_s``, pauses left out."""
        s = self.settings
        theta, status, message = loop.x, loop.status, loop.message
        merit, cost, pos_viol, lim_viol = loop.evaluation
        feasible = bool(pos_viol <= s.feasibility_tol_m and lim_viol <= s.limit_tol_rad)
        if lim_viol > s.limit_tol_rad and status in ENDED_NORMALLY:
            status = PlanStatus.NUMERICAL_FAILURE
            message += f"; the trajectory breaks a joint, step or terminal limit by {lim_viol:.3g} rad in all"
        if status == PlanStatus.CONVERGED and not feasible:
            status = PlanStatus.CONVERGED_INFEASIBLE
            message += f"; residual position violation {pos_viol:.3g} m"
        init = loop.initial_evaluation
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
            history=loop.history,
            initial_infeasibility=init.hard_violation + init.limit_violation,
            initial_objective=init.merit,
            certificate=loop.certificate,
            wall_s=wall_s,
            row_labels=arm.row_labels(),
            face_hints=face_hints,
            between_knots_violation_m=(arm.between_knots_violation_m(theta)
                                       if s.check_between_knots else float("nan")),
            violation_of=partial(arm.violation_by_term, theta),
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
