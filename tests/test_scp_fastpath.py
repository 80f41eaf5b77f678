"""The direct solvers (fixed sparsity, updated in place) against the CVXPY reference."""

import numpy as np
import pytest
from conftest import subproblem_at

from nao_reach_env.kinematics import hand_position
from scp_baseline import Clearance, ObjectiveWeights, Planner, PlanningProblem
from scp_baseline.arm import subproblem_shape
from scp_baseline.paper import PAPER_OBSTACLE, PAPER_THETA_INIT_RAD, paper_problem, paper_settings
from scp_baseline.solvers.clarabel_direct import ClarabelSolver, problem_size
from scp_baseline.solvers.cvxpy_reference import CvxpySolver
from scp_baseline.solvers.osqp_direct import OsqpSolver
from scp_baseline.terms import build_terms

RNG = np.random.default_rng(7)


def target_problem(velocity: float = 1.0, l1: float = 0.3) -> PlanningProblem:
    return PlanningProblem(
        theta_init_rad=PAPER_THETA_INIT_RAD,
        target_m=hand_position(np.array([0.3, -0.3, 0.2, 1.0])),
        n_knots=12,
        max_step_rad=0.15,
        obstacles=(PAPER_OBSTACLE.as_box(),),
        clearances=(Clearance("hand", 0.01), Clearance("elbow", 0.03)),
        weights=ObjectiveWeights(l1_reference=l1, velocity=velocity, slack_per_m=50.0),
    )


def subproblem(problem, model: str, radius: float = 0.1, proximal: float = 0.0):
    return subproblem_at(problem, model, radius, proximal, RNG)


def model_objective(problem, shape, data, sol):
    """The subproblem's objective at a solution, evaluated the same way for every solver."""
    th, s = sol.theta, sol.slack
    w = problem.weights
    d = np.diff(np.vstack([data.theta_init, th]), axis=0)
    return (
        w.l1_reference * np.abs(th - data.reference).sum()
        + w.velocity * (d**2).sum()
        + w.slack_per_m * s.sum()
        + shape.proximal_weight * ((th - data.theta_bar) ** 2).sum()
    )


@pytest.mark.parametrize("make", [paper_problem, target_problem])
def test_direct_clarabel_socp_matches_cvxpy(make):
    problem = make()
    shape, data, _ = subproblem(problem, "second_order")
    direct = ClarabelSolver(shape).solve(data)
    for name in ("clarabel", "ecos"):
        ref = CvxpySolver(shape, solver=name).solve(data)
        assert direct.status == ref.status == "optimal"
        assert model_objective(problem, shape, data, direct) == pytest.approx(
            model_objective(problem, shape, data, ref), rel=1e-5, abs=1e-6
        )
        if problem.weights.velocity > 0:  # strictly convex in theta: the same minimiser
            np.testing.assert_allclose(direct.theta, ref.theta, atol=2e-4)


@pytest.mark.parametrize("solver", ["clarabel", "osqp"])
def test_direct_first_order_matches_cvxpy(solver):
    problem = target_problem()
    shape, data, _ = subproblem(problem, "first_order", proximal=1e-2)
    direct = (
        ClarabelSolver(shape) if solver == "clarabel" else OsqpSolver(shape, tol=1e-8, max_iter=50000)
    ).solve(data)
    ref = CvxpySolver(shape, solver="clarabel").solve(data)
    assert direct.status == ref.status == "optimal"
    assert model_objective(problem, shape, data, direct) == pytest.approx(
        model_objective(problem, shape, data, ref), rel=1e-4, abs=1e-5
    )
    np.testing.assert_allclose(direct.theta, ref.theta, atol=2e-3)


def test_in_place_updates_equal_fresh_solvers():
    problem = target_problem()
    shape, data1, _ = subproblem(problem, "second_order")
    _, data2, _ = subproblem(problem, "second_order", radius=0.05)
    reused = ClarabelSolver(shape)
    reused.solve(data1)
    a = reused.solve(data2)
    b = ClarabelSolver(shape).solve(data2)
    np.testing.assert_allclose(a.theta, b.theta, atol=1e-6)


def test_whole_plan_direct_equals_cvxpy():
    direct = Planner(paper_settings(solver_tol=1e-8)).plan(paper_problem())
    ref = Planner(paper_settings(interface="cvxpy", solver="clarabel", solver_tol=1e-8)).plan(paper_problem())
    assert direct.first_feasible_iteration() == ref.first_feasible_iteration() == 8
    np.testing.assert_allclose(direct.trajectory_rad, ref.trajectory_rad, atol=1e-4)
    for a, b in zip(direct.history, ref.history):
        assert a.true_infeasibility == pytest.approx(b.true_infeasibility, abs=1e-5)
        assert a.true_objective == pytest.approx(b.true_objective, abs=1e-4)


def test_rebuild_interface_gives_the_same_plan():
    settings = paper_settings(interface="cvxpy_rebuild", solver="clarabel", max_iterations=3, solver_tol=1e-8)
    a = Planner(settings).plan(paper_problem())
    b = Planner(paper_settings(max_iterations=3, solver_tol=1e-8)).plan(paper_problem())
    np.testing.assert_allclose(a.trajectory_rad, b.trajectory_rad, atol=1e-4)


def test_problem_size_of_the_paper_subproblem():
    problem = paper_problem()
    terms = build_terms(problem)
    size = problem_size(subproblem_shape(problem, paper_settings(), terms))
    T, n = 15, 4
    R = terms.n_rows
    assert R == 5 * 2 + 5 + 5  # corridor: y and z, then y, then z
    assert size["variables"] == 2 * n * T + R
    assert size["soc_constraints"] == R
    assert size["equalities"] == n
    assert size["linear_inequalities"] == 2 * n * (T - 1) + R + 2 * n * T
