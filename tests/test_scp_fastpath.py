"""The direct solvers (fixed sparsity, updated in place) against the CVXPY reference."""

import numpy as np
import pytest
from conftest import subproblem_at

from nao_reach_env.kinematics import hand_position
from scp_baseline import Clearance, ObjectiveWeights, Planner, PlanningProblem
from scp_baseline.arm import subproblem_shape
from scp_baseline.paper import (PAPER_OBSTACLE, PAPER_THETA_FINAL_RAD, PAPER_THETA_INIT_RAD, paper_problem,
                                paper_settings)
from scp_baseline.solvers.clarabel_direct import ClarabelSolver, problem_size
from scp_baseline.solvers.cvxpy_reference import CvxpySolver
from scp_baseline.solvers.base import inactive_rows
from scp_baseline.solvers.osqp_direct import OsqpSolver
from scp_baseline.solvers.piqp_direct import PiqpSolver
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


@pytest.mark.parametrize("solver", ["clarabel", "osqp", "piqp"])
def test_direct_first_order_matches_cvxpy(solver):
    problem = target_problem()
    shape, data, _ = subproblem(problem, "first_order", proximal=1e-2)
    direct = {
        "clarabel": lambda: ClarabelSolver(shape),
        "osqp": lambda: OsqpSolver(shape, tol=1e-8, max_iter=50000),
        "piqp": lambda: PiqpSolver(shape, tol=1e-8),
    }[solver]().solve(data)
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


@pytest.mark.parametrize("make", [target_problem, paper_problem])
def test_rows_screened_out_cannot_bind_and_the_rest_can(make):
    """A row called inactive keeps a negative model at every corner of the subproblem's box (a
    row at the paper problem's pinned final knot at that knot), so at every feasible theta; every
    other row reaches at least -margin at its worst corner. Both kinds occur."""
    problem = make()
    kinds = set()
    for radius in (0.02, 0.1, 0.4):
        shape, data, _ = subproblem(problem, "first_order", radius=radius)
        out = inactive_rows(shape, data)
        knots = np.asarray(shape.row_knots)
        lo, hi = data.lower[knots] - data.theta_bar[knots], data.upper[knots] - data.theta_bar[knots]
        if shape.fixed_final:
            last = knots == shape.n_knots - 1
            lo[last] = hi[last] = data.theta_final - data.theta_bar[-1]
        # The worst corner of each row's box, by brute force over all 16 corners.
        corners = np.array(np.meshgrid(*[[0, 1]] * lo.shape[1], indexing="ij")).reshape(lo.shape[1], -1).T
        at = np.where(corners[:, None, :] == 1, hi[None], lo[None])  # (16, R, n)
        worst = (data.row_value + np.einsum("rj,krj->kr", data.row_grad, at)).max(axis=0)
        np.testing.assert_array_equal(out, worst < -1e-9)
        kinds |= set(out.tolist())
        # Random feasible points never violate a screened row.
        d = RNG.uniform(lo[None], hi[None], size=(200, *lo.shape))
        values = data.row_value + np.einsum("rj,krj->kr", data.row_grad, d)
        assert (values[:, out] < 0).all()
    assert kinds == {True, False}
    with pytest.raises(ValueError, match="margin=-0.1 must be >= 0"):
        inactive_rows(shape, data, margin=-0.1)


def _assert_screened_optimum(problem, shape, data, screened, solver, sol, ref) -> None:
    """``sol``, solved without the ``screened`` rows, has the optimum of ``ref``, the whole
    subproblem's, with zero slacks on the rows left out."""
    assert sol.status == ref.status == "optimal"
    assert solver.last_rows_kept == (~screened).sum()
    assert (sol.slack[screened] == 0).all()
    assert model_objective(problem, shape, data, sol) == pytest.approx(
        model_objective(problem, shape, data, ref), rel=1e-6, abs=1e-7)
    # The velocity cost is flat along a few directions the active rows leave free: the minimisers
    # agree to about 1e-5 rad, the objectives to 1e-6.
    np.testing.assert_allclose(sol.theta, ref.theta, atol=1e-4)


@pytest.mark.parametrize("make", [lambda: target_problem(l1=0.0), target_problem, paper_problem])
def test_piqp_with_rows_screened_out_gives_the_full_qps_optimum(make):
    """PIQP solves the QP without the rows that cannot bind (with and without the l1 term, with a
    pinned final knot); its optimum is Clarabel's on the whole QP."""
    problem = make()
    shape, data, _ = subproblem(problem, "first_order", radius=0.05)
    screened = inactive_rows(shape, data)
    assert screened.any()
    piqp = PiqpSolver(shape, tol=1e-9)
    sol = piqp.solve(data)
    ref = ClarabelSolver(shape, tol=1e-9, screen=False).solve(data)
    _assert_screened_optimum(problem, shape, data, screened, piqp, sol, ref)
    assert (sol.theta >= data.lower - 1e-8).all() and (sol.theta <= data.upper + 1e-8).all()


def _box_offsets(shape, data):
    """The smallest and largest offset d = theta - theta_bar of each row's knot (R, n)."""
    knots = np.asarray(shape.row_knots)
    lo, hi = data.lower[knots] - data.theta_bar[knots], data.upper[knots] - data.theta_bar[knots]
    if shape.fixed_final:
        last = knots == shape.n_knots - 1
        lo[last] = hi[last] = data.theta_final - data.theta_bar[-1]
    return lo, hi


@pytest.mark.parametrize("make", [target_problem, paper_problem])
def test_second_order_rows_screened_out_cannot_bind(make):
    """A second-order row called inactive is negative at every corner of its box, where its convex
    model is largest, and at random feasible points; the bound is conservative, so it screens out
    a subset of the rows the corners would, and some of them at a radius where rows bind."""
    problem = make()
    rng = np.random.default_rng(11)  # its own stream: the data do not depend on the tests run before
    n_out = []
    for radius in (0.02, 0.1, 0.4):
        shape, data, _ = subproblem_at(problem, "second_order", radius, 0.0, rng)
        out = inactive_rows(shape, data)
        lo, hi = _box_offsets(shape, data)
        L = data.row_sqrt_hess

        def model(d):  # (k, R, n) -> (k, R)
            return (data.row_value + np.einsum("rj,krj->kr", data.row_grad, d)
                    + (np.einsum("rij,krj->kri", L, d) ** 2).sum(axis=-1))

        corners = np.array(np.meshgrid(*[[0, 1]] * lo.shape[1], indexing="ij")).reshape(lo.shape[1], -1).T
        worst = model(np.where(corners[:, None, :] == 1, hi[None], lo[None])).max(axis=0)
        assert (worst[out] < -1e-9).all()
        assert (model(rng.uniform(lo[None], hi[None], size=(200, *lo.shape)))[:, out] < 0).all()
        n_out.append((out.sum(), (worst < -1e-9).sum(), out.size))
    assert any(0 < k for k, _, _ in n_out) and all(k <= exact for k, exact, _ in n_out)
    assert any(exact < size for _, exact, size in n_out)


@pytest.mark.parametrize("model", ["second_order", "first_order"])
@pytest.mark.parametrize("make", [target_problem, lambda: target_problem(l1=0.0), paper_problem])
def test_clarabel_with_rows_screened_out_gives_the_full_problems_optimum(make, model):
    """Clarabel solves without the rows that cannot bind; its optimum is that of the whole
    subproblem, the rows left out have zero slacks, and a solver reused on another subproblem
    (another set of kept rows) answers as a fresh one."""
    problem = make()
    rng = np.random.default_rng(13)  # its own stream: the data do not depend on the tests run before
    shape, data, _ = subproblem_at(problem, model, 0.05, 0.0, rng)
    screened = inactive_rows(shape, data)
    assert screened.any()
    solver = ClarabelSolver(shape, tol=1e-8)
    sol = solver.solve(data)
    ref = ClarabelSolver(shape, tol=1e-8, screen=False).solve(data)
    _assert_screened_optimum(problem, shape, data, screened, solver, sol, ref)
    _, other, _ = subproblem_at(problem, model, 0.3, 0.0, rng)
    assert (inactive_rows(shape, other) != screened).any()
    np.testing.assert_allclose(solver.solve(other).theta, ClarabelSolver(shape, tol=1e-8).solve(other).theta,
                               atol=1e-7)
    np.testing.assert_allclose(solver.solve(data).theta, sol.theta, atol=1e-7)


@pytest.mark.parametrize("model", ["second_order", "first_order"])
def test_a_certificate_with_rows_left_out_certifies_the_whole_subproblem(model):
    """2 rad of shoulder pitch in 5 steps of at most 0.1 rad cannot be done. Solved with rows
    left out, the certificate, zero on their rows, is one of the whole subproblem: A^T z = 0,
    b^T z < 0, and z in the dual cone (non-negative on the linear rows)."""
    problem = PlanningProblem(
        theta_init_rad=PAPER_THETA_INIT_RAD, theta_final_rad=PAPER_THETA_FINAL_RAD, n_knots=5, max_step_rad=0.1,
        obstacles=(PAPER_OBSTACLE.as_box(),), clearances=(Clearance("hand", 0.01), Clearance("elbow", 0.03)))
    shape, data, _ = subproblem_at(problem, model, 0.05, 0.0, np.random.default_rng(17))
    solver = ClarabelSolver(shape, tol=1e-8)
    sol = solver.solve(data)
    assert sol.status == "infeasible" and solver.last_rows_kept < shape.n_rows
    z = sol.certificate
    a_data, b, _ = solver._fill(data)
    A = solver.A.copy()
    A.data[:] = a_data
    assert z.shape == (A.shape[0],)
    assert np.abs(A.T @ z).max() <= 1e-6 * np.abs(z).max()
    assert b @ z < 0
    n_eq = shape.n_joints  # the pinned final knot's equalities come first
    linear = z[n_eq:solver._n_fixed_rows] if model == "second_order" else z[n_eq:]
    assert linear.min() >= -1e-9 * np.abs(z).max()
