"""The subproblem back ends: every discovered one meets the protocol on the paper's subproblem."""

import subprocess
import sys

import numpy as np
import pytest
from conftest import subproblem_at

from scp_baseline import PlannerSettings, PlanningProblem
from scp_baseline.paper import PAPER_THETA_FINAL_RAD, PAPER_THETA_INIT_RAD, paper_problem
from scp_baseline.solvers import (
    SubproblemData,
    SubproblemSolution,
    SubproblemSolver,
    available_solvers,
    backends,
    make_solver,
)

# The first-order model gets a small proximal term: without it the paper's subproblem is an LP
# with a non-unique minimiser, on which OSQP's ADMM stalls (a property of OSQP, not of the protocol).
PROXIMAL = {"second_order": 0.0, "first_order": 1e-2}


def paper_subproblem(problem: PlanningProblem, model: str, radius_rad: float, seed: int):
    """The shape and data of one subproblem round a perturbed initial guess."""
    shape, data, _ = subproblem_at(problem, model, radius_rad, PROXIMAL[model], np.random.default_rng(seed))
    return shape, data


def objective(problem: PlanningProblem, shape, data: SubproblemData, sol: SubproblemSolution) -> float:
    """The subproblem's objective at a solution, evaluated the same way for every back end."""
    th, s = sol.theta, sol.slack
    d = np.diff(np.vstack([data.theta_init, th]), axis=0)
    return float(
        problem.weights.l1_reference * np.abs(th - data.reference).sum()
        + problem.weights.velocity * (d**2).sum()
        + (data.slack_weight * s).sum()
        + shape.proximal_weight * ((th - data.theta_bar) ** 2).sum()
    )


def all_models():
    return [(key, model) for key, backend in sorted(backends().items()) for model in backend.models]


def backend_id(value) -> str:
    return "-".join(value) if isinstance(value, tuple) else value


@pytest.mark.parametrize("key, model", all_models(), ids=backend_id)
def test_every_backend_meets_the_protocol(key, model):
    problem = paper_problem()
    shape, data1 = paper_subproblem(problem, model, 0.075, seed=1)
    _, data2 = paper_subproblem(problem, model, 0.05, seed=2)
    solver = make_solver(shape, *key, tol=1e-6, max_iter=50000)
    assert isinstance(solver, SubproblemSolver)
    assert solver.shape == shape and isinstance(solver.name, str)
    # The same solver twice (structures kept between calls), each answer against a fresh tight solve.
    for data in (data1, data2):
        sol = solver.solve(data)
        ref = make_solver(shape, "direct", "clarabel", tol=1e-9).solve(data)
        assert isinstance(sol, SubproblemSolution)
        assert sol.status == ref.status == "optimal", sol.solver_status
        assert sol.theta.shape == (shape.n_knots, shape.n_joints) and sol.slack.shape == (shape.n_rows,)
        assert np.all(sol.theta >= data.lower - 1e-6) and np.all(sol.theta <= data.upper + 1e-6)
        np.testing.assert_allclose(sol.theta[-1], PAPER_THETA_FINAL_RAD, atol=1e-6)
        assert np.all(sol.slack >= -1e-6)
        assert sol.solve_s >= 0 and sol.certificate is None
        assert objective(problem, shape, data, sol) == pytest.approx(
            objective(problem, shape, data, ref), rel=1e-4
        )


@pytest.mark.parametrize("key, model", all_models(), ids=backend_id)
def test_every_backend_reports_an_infeasible_subproblem(key, model):
    # 2 rad of shoulder pitch in 5 steps of at most 0.1 rad cannot be done.
    problem = PlanningProblem(
        theta_init_rad=PAPER_THETA_INIT_RAD,
        theta_final_rad=PAPER_THETA_FINAL_RAD,
        n_knots=5,
        max_step_rad=0.1,
    )
    shape, data = paper_subproblem(problem, model, 1.0, seed=3)
    sol = make_solver(shape, *key, tol=1e-6, max_iter=50000).solve(data)
    assert sol.status == "infeasible", sol.solver_status
    assert sol.theta is None and sol.slack is None
    assert sol.certificate is None or np.isfinite(sol.certificate).all()


def test_discovered_backends_are_what_planner_settings_accept():
    every = {s for names in available_solvers().values() for s in names}
    for model in ("second_order", "first_order"):
        for interface in available_solvers():
            served = available_solvers(model).get(interface, ())
            for solver in every:
                if solver in served:
                    assert PlannerSettings(model=model, interface=interface, solver=solver).solver == solver
                else:
                    with pytest.raises(ValueError, match=f"solver={solver!r} cannot solve the {model} model"):
                        PlannerSettings(model=model, interface=interface, solver=solver)
    with pytest.raises(ValueError, match=r"interface='julia' is not one of \('cvxpy', 'cvxpy_rebuild', 'direct'\)"):
        PlannerSettings(interface="julia")
    assert available_solvers() == {
        "cvxpy": ("clarabel", "ecos", "osqp", "scs"),
        "cvxpy_rebuild": ("clarabel", "ecos", "osqp", "scs"),
        "direct": ("clarabel", "osqp", "piqp"),
    }


def test_unknown_names_are_refused_naming_them():
    shape, _ = paper_subproblem(paper_problem(), "second_order", 0.075, seed=1)
    refusals = {
        ("julia", "clarabel"): r"interface='julia' is not one of \('cvxpy', 'cvxpy_rebuild', 'direct'\)",
        ("direct", "gurobi"): r"solver='gurobi' is not available through interface='direct'.*'osqp'",
        ("cvxpy", "ecos_bb"): r"solver='ecos_bb' is not available through interface='cvxpy'.*'scs'",
        ("direct", "osqp"): r"solver='osqp' through interface='direct' cannot solve the second_order model",
    }
    for (interface, solver), message in refusals.items():
        with pytest.raises(ValueError, match=message):
            make_solver(shape, interface, solver)
    with pytest.raises(ValueError, match=r"model='third_order' is not one of"):
        available_solvers("third_order")


def test_discovery_imports_no_solver_package():
    # Finding the back ends and building a direct solver must not import CVXPY (slow to import).
    code = (
        "import sys\n"
        "from scp_baseline.solvers import backends, make_solver\n"
        "from scp_baseline.solvers.base import SubproblemShape\n"
        "assert len(backends()) == 11\n"
        "assert not {'cvxpy', 'clarabel', 'osqp', 'piqp'} & set(sys.modules), 'imported on discovery'\n"
        "make_solver(SubproblemShape(3, 4, (1,), False, False, False, 1.0, True), 'direct', 'clarabel')\n"
        "assert 'clarabel' in sys.modules and 'cvxpy' not in sys.modules\n"
    )
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert done.returncode == 0, done.stderr


def test_only_back_ends_that_warm_start_say_so():
    """The SCP policy skips an attempt made before only on back ends whose answer does not depend
    on what they solved before (``Backend.warm_started`` False)."""
    warm = {key for key, backend in backends().items() if backend.warm_started}
    assert warm == {("direct", "osqp"), ("cvxpy", "clarabel"), ("cvxpy", "ecos"), ("cvxpy", "osqp"),
                    ("cvxpy", "scs")}

