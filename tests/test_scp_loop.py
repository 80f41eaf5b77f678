"""The SCP loop (scp_baseline/scp.py) knows nothing of robots: it solves a point-and-balls problem
with the planner's own subproblem solvers, and loads with numpy alone."""

import ast
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from scp_baseline import scp
from scp_baseline.arm import ArmProblem
from scp_baseline.optimizer import Planner
from scp_baseline.paper import paper_obstacle_problem, paper_settings
from scp_baseline.problem import PlannerSettings
from scp_baseline.scp import ConvexifiableProblem, Evaluation, PlanStatus, RowModel, psd_factor, run_scp
from scp_baseline.solvers import SubproblemData, SubproblemShape, make_solver

SCP_PATH = Path(scp.__file__)


class PointAndBalls:
    """A point x in R^n nearest to ``p``, outside the ball (c_out, r_out) and inside the ball
    (c_in, r_in), within the box [lo, hi]. Rows: r_out - |x - c_out| (concave) and
    |x - c_in|^2 - r_in^2 (convex). Posed in the planner's subproblem as the middle of three
    knots (p, x, p), the last one fixed: its velocity term is 2 |x - p|^2, and the iterate is
    two blocks, x and the fixed p."""

    def __init__(self, p, start, c_out, r_out, c_in, r_in, lo=-5.0, hi=5.0, weight=10.0,
                 second_order=False) -> None:
        self.p = np.asarray(p, dtype=float)
        n = self.p.size
        self.x0 = np.vstack([np.asarray(start, dtype=float), self.p])
        self.c_out, self.r_out = np.asarray(c_out, dtype=float), float(r_out)
        self.c_in, self.r_in = np.asarray(c_in, dtype=float), float(r_in)
        self.lo, self.hi = np.full(n, lo), np.full(n, hi)
        self.w = np.full(2, weight)
        self.shape = SubproblemShape(n_knots=2, n_joints=n, row_knots=(0, 0), fixed_final=True,
                                     has_step_limit=False, use_l1=False, velocity_weight=1.0,
                                     second_order=second_order)
        self.unique_step = True  # the velocity term 2 |x - p|^2 is strictly convex

    def rows(self, x):
        return np.array([self.r_out - np.linalg.norm(x[0] - self.c_out),
                         float(np.sum((x[0] - self.c_in) ** 2)) - self.r_in ** 2])

    def cost(self, x):
        d = np.diff(np.vstack([self.p, x]), axis=0)
        return float(np.sum(d * d))

    def start(self):
        return self.x0

    def project(self, x):
        new = np.clip(x, self.lo, self.hi)
        new[-1] = self.p
        return new

    def evaluate(self, x):
        g = np.maximum(self.rows(x), 0)
        limit = float(np.maximum(x - self.hi, 0).sum() + np.maximum(self.lo - x, 0).sum())
        limit += float(np.abs(x[-1] - self.p).sum())
        return Evaluation(self.cost(x) + float(self.w @ g), self.cost(x), float(g.sum()), limit)

    def model_merit(self, x, row_values):
        return self.cost(x) + float(self.w @ np.maximum(row_values, 0))

    def local_model(self, x):
        n = self.p.size
        dist = np.linalg.norm(x[0] - self.c_out)
        u = (x[0] - self.c_out) / dist
        grad = np.stack([-u, 2.0 * (x[0] - self.c_in)])
        hess = np.stack([-(np.eye(n) - np.outer(u, u)) / dist, 2.0 * np.eye(n)])
        return RowModel(self.rows(x), grad, hess, np.array([0, 0]))

    def subproblem_key(self):
        return self.shape

    def subproblem_data(self, x, radius, model, factor):
        return SubproblemData(theta_bar=x, lower=np.maximum(x - radius, self.lo),
                              upper=np.minimum(x + radius, self.hi), theta_init=self.p, theta_final=self.p,
                              max_step=None, reference=np.zeros_like(x), l1_weight=0.0, slack_weight=self.w,
                              row_value=model.value, row_grad=model.grad, row_sqrt_hess=factor)


def _solve(problem: PointAndBalls, interface: str, solver: str, model: str, **kw):
    # Tolerances tight enough to pin the point down: along the circle the loop converges linearly.
    kw = dict(dict(improvement_abs_tol=1e-10, improvement_rel_tol=0.0, step_tol_rad=1e-9), **kw)
    settings = PlannerSettings(model=model, interface=interface, solver=solver, trust_region="adaptive",
                               stop_on_convergence=True, max_iterations=80, **kw)
    backend = make_solver(problem.subproblem_key(), interface, solver, tol=settings.solver_tol,
                          max_iter=settings.solver_max_iter)
    return run_scp(problem, backend, settings)


# The planner's back ends, on blocks of 2 variables (the direct Clarabel SOCP's cones are of
# dimension n + 2, so it serves any block size).
BACKENDS_2D = [("direct", "clarabel", "first_order"), ("direct", "clarabel", "second_order"),
               ("direct", "osqp", "first_order"), ("direct", "piqp", "first_order"),
               ("cvxpy", "clarabel", "second_order"), ("cvxpy", "clarabel", "first_order")]


@pytest.mark.parametrize("interface,solver,model", BACKENDS_2D)
def test_loop_pushes_a_point_out_of_a_disc(interface, solver, model):
    """From inside the unit disc, the nearest point outside it is p / |p|: on the circle, along p."""
    p = np.array([0.3, 0.1])
    prob = PointAndBalls(p, start=p, c_out=[0.0, 0.0], r_out=1.0, c_in=[0.0, 0.0], r_in=3.0,
                         second_order=model == "second_order")
    assert isinstance(prob, ConvexifiableProblem)
    res = _solve(prob, interface, solver, model)
    assert res.status == PlanStatus.CONVERGED, res.message
    np.testing.assert_allclose(res.x[0], p / np.linalg.norm(p), atol=1e-4)
    assert res.evaluation.hard_violation <= 1e-5 and res.evaluation.limit_violation == 0.0
    assert res.initial_evaluation.hard_violation == pytest.approx(1 - np.linalg.norm(p))
    # Each accepted step lowered the true merit, and the kept merit is the final evaluation's.
    accepted = [h for h in res.history if h.accepted]
    assert len(accepted) >= 2 and all(h.actual_improvement > 0 for h in accepted)
    assert res.history[-1].true_objective == res.evaluation.merit
    # 1 - |p| = 0.68 from a trust radius of 0.075: the region grew on the way out.
    assert max(h.trust_radius_rad for h in res.history) > 0.075


def test_loop_with_the_direct_socp_in_four_dimensions():
    """The direct Clarabel SOCP on a 4-D point out of the unit ball (the arm's block size)."""
    p = np.array([0.2, -0.1, 0.3, 0.1])
    prob = PointAndBalls(p, start=p, c_out=np.zeros(4), r_out=1.0, c_in=np.zeros(4), r_in=3.0,
                         second_order=True)
    res = _solve(prob, "direct", "clarabel", "second_order")
    assert res.status == PlanStatus.CONVERGED, res.message
    np.testing.assert_allclose(res.x[0], p / np.linalg.norm(p), atol=1e-4)


def test_loop_rejects_overshooting_steps_and_shrinks_the_trust_region():
    """Linearised, the convex row (inside a ball of radius 2) underestimates itself: long steps
    along the circle overshoot it, and the loop shrinks the region; it ends at 2 p / |p|."""
    p = np.array([4.0, 3.0])
    prob = PointAndBalls(p, start=[0.0, 1.0], c_out=[0.0, 0.0], r_out=0.5, c_in=[0.0, 0.0], r_in=2.0)
    res = _solve(prob, "direct", "clarabel", "first_order", trust_radius_rad=0.5)
    assert res.status == PlanStatus.CONVERGED, res.message
    # The optimum: 2 |x - p|^2 = 2 * 3^2 at x = 2 p / |p|; the linear model crawls along the
    # curved boundary at the end, where the merit is flat to second order.
    assert res.evaluation.merit == pytest.approx(18.0, abs=1e-6)
    np.testing.assert_allclose(res.x[0], 2.0 * p / 5.0, atol=5e-4)
    hist = res.history
    rejected = [i for i, h in enumerate(hist[:-1]) if not h.accepted]
    assert rejected, [h.accepted for h in hist]
    for i in rejected:  # each rejection halves the radius until the rejected step no longer fits
        radius, step, k = hist[i].trust_radius_rad, hist[i].step_rad, 1
        while step < radius * 0.5 ** k * (1 - scp._FITS_REL) - scp._FITS_ABS_RAD:
            k += 1
        assert hist[i + 1].trust_radius_rad == radius * 0.5 ** k
    # A problem that does not promise one optimum per subproblem is solved again at every cut.
    prob.unique_step = False
    hist = _solve(prob, "direct", "clarabel", "first_order", trust_radius_rad=0.5).history
    rejected = [i for i, h in enumerate(hist[:-1]) if not h.accepted]
    assert rejected and all(hist[i + 1].trust_radius_rad == 0.5 * hist[i].trust_radius_rad for i in rejected)
    assert any(hist[i].step_rad < hist[i + 1].trust_radius_rad for i in rejected)  # re-solves the skip saves


def test_a_cut_region_that_holds_the_rejected_step_is_not_solved_again(monkeypatch):
    """After a rejection the loop cuts the trust region past every radius the rejected step fits
    in, without solving there: on the SCP policy's first plans of two one-box scenarios, where it
    did so, solving at each skipped radius gives the rejected step back."""
    import dataclasses

    import gymnasium as gym

    import nao_reach_env  # noqa: F401  (registers the envs)
    from scp_baseline import SCPPolicy
    from scp_baseline import optimizer
    from scp_baseline.solvers import piqp_direct

    solves, plans = [], []
    solve, plan_steps = piqp_direct.PiqpSolver.solve, optimizer.Planner.plan_steps

    def recording_solve(self, data):
        sol = solve(self, data)
        solves.append((self, data, sol))
        return sol

    def recording_plan_steps(self, *args, **kwargs):
        start = len(solves)
        res = yield from plan_steps(self, *args, **kwargs)
        plans.append((res, solves[start:]))
        return res

    monkeypatch.setattr(piqp_direct.PiqpSolver, "solve", recording_solve)
    monkeypatch.setattr(optimizer.Planner, "plan_steps", recording_plan_steps)
    env = gym.make("NaoReachBox-v0")
    policy = SCPPolicy(env)
    for seed in (100000, 100002):
        policy.predict(env.reset(seed=seed)[0])
    checked = 0
    for res, calls in plans:
        assert len(calls) == len(res.history)  # one record per solve
        for (a, (solver, data, sol)), b in zip(zip(res.history, calls), res.history[1:]):
            if a.accepted or b.iteration != a.iteration:
                continue
            radius = 0.5 * a.trust_radius_rad
            assert a.step_rad < radius * (1 - scp._FITS_REL) - scp._FITS_ABS_RAD or b.trust_radius_rad == radius
            while radius > b.trust_radius_rad:  # each radius skipped: the same step again
                again = solver.solve(dataclasses.replace(
                    data, lower=np.maximum(data.lower, data.theta_bar - radius),
                    upper=np.minimum(data.upper, data.theta_bar + radius)))
                # The same step to the solver's accuracy: PIQP's tolerances leave up to about
                # 1e-4 rad between two solves of one optimum, against steps of 0.04-0.25 rad.
                assert np.abs(again.theta - sol.theta).max() <= max(2e-4, 0.01 * a.step_rad)
                radius *= 0.5
                checked += 1
    assert checked > 0


def test_stop_when_ends_the_loop_at_the_first_iterate_it_takes():
    """Anytime use: ``stop_when`` is asked after each accepted step, and the first iterate it takes
    ends the loop (status ACCEPTED), before the optimum."""
    p = np.array([4.0, 3.0])
    prob = PointAndBalls(p, start=[0.0, 1.0], c_out=[0.0, 0.0], r_out=0.5, c_in=[0.0, 0.0], r_in=2.0)
    full = _solve(prob, "direct", "clarabel", "first_order", trust_radius_rad=0.5)
    asked = []

    def inside_by_a_tenth(x, evaluation):  # inside the ball of radius 2, 0.1 from its edge
        asked.append((x.copy(), evaluation))
        return np.linalg.norm(x[0]) <= 1.9

    settings = PlannerSettings(model="first_order", trust_region="adaptive", trust_radius_rad=0.5,
                               improvement_abs_tol=1e-10, improvement_rel_tol=0.0, step_tol_rad=1e-9,
                               max_iterations=80)
    backend = make_solver(prob.subproblem_key(), "direct", "clarabel", tol=settings.solver_tol,
                          max_iter=settings.solver_max_iter)
    res = run_scp(prob, backend, settings, stop_when=inside_by_a_tenth)
    assert res.status == PlanStatus.ACCEPTED, res.message
    assert np.linalg.norm(res.x[0]) <= 1.9 and all(np.linalg.norm(x[0]) > 1.9 for x, _ in asked[:-1])
    # Asked once per accepted step, with the true evaluation of the iterate it is asked about.
    assert len(asked) == sum(h.accepted for h in res.history)
    x_last, ev_last = asked[-1]
    np.testing.assert_array_equal(x_last, res.x)
    assert ev_last == res.evaluation == prob.evaluate(res.x)
    assert len(res.history) < len(full.history) and res.evaluation.merit > full.evaluation.merit


def test_a_failed_subproblem_ends_the_loop_with_its_status():
    """An iteration cap of one solver iteration makes the direct Clarabel solve fail."""
    p = np.array([0.3, 0.1])
    prob = PointAndBalls(p, start=p, c_out=[0.0, 0.0], r_out=1.0, c_in=[0.0, 0.0], r_in=3.0)
    res = _solve(prob, "direct", "clarabel", "first_order", solver_max_iter=1)
    assert res.status == PlanStatus.NUMERICAL_FAILURE
    assert len(res.history) == 1 and not res.history[0].accepted
    assert "subproblem" in res.message
    np.testing.assert_array_equal(res.x, prob.start())


def test_psd_factor_keeps_the_convex_part_only():
    rng = np.random.default_rng(3)
    a = rng.normal(size=(5, 3, 3))
    hess = a + np.swapaxes(a, -1, -2)
    L = psd_factor(hess)
    lam, vec = np.linalg.eigh(hess)
    plus = (vec * np.maximum(lam, 0)[..., None, :]) @ np.swapaxes(vec, -1, -2)
    np.testing.assert_allclose(2 * np.swapaxes(L, -1, -2) @ L, plus, atol=1e-12)
    np.testing.assert_array_equal(psd_factor(-np.eye(3)[None]), 0.0)


def test_the_loop_module_imports_numpy_and_the_standard_library_only():
    tree = ast.parse(SCP_PATH.read_text())
    imported = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            imported |= {a.name.split(".")[0] for a in node.names}
        elif isinstance(node, ast.ImportFrom):
            assert node.level == 0, f"relative import from .{node.module}"
            imported.add(node.module.split(".")[0])
    assert imported <= {"__future__", "time", "dataclasses", "enum", "typing", "numpy"}, imported
    # Loaded on its own, it brings in neither the env nor any other planner module.
    code = (
        "import importlib.util, sys\n"
        f"spec = importlib.util.spec_from_file_location('scp_alone', {str(SCP_PATH)!r})\n"
        "m = sys.modules['scp_alone'] = importlib.util.module_from_spec(spec)\n"
        "spec.loader.exec_module(m)\n"
        "ours = ('nao_reach_env', 'scp_baseline', 'pybullet')\n"
        "bad = sorted(k for k in sys.modules if k.split('.')[0] in ours)\n"
        "assert callable(m.run_scp) and not bad, bad\n"
    )
    subprocess.run([sys.executable, "-c", code], check=True)


def test_the_arm_problem_meets_the_protocol_and_the_planner_adds_nothing_to_the_iterate():
    problem = paper_obstacle_problem()
    settings = paper_settings(trust_region="adaptive", stop_on_convergence=True)
    planner = Planner(settings)
    arm = ArmProblem(problem, settings)
    assert isinstance(arm, ConvexifiableProblem)
    loop = run_scp(arm, planner.solver_for(arm.subproblem_key()), settings)
    res = planner.plan(problem)
    np.testing.assert_array_equal(loop.x, res.trajectory_rad)
    assert [h.trust_radius_rad for h in loop.history] == [h.trust_radius_rad for h in res.history]
    assert loop.evaluation.merit == res.true_objective


def test_a_loop_paused_between_solves_goes_on_as_if_it_had_not():
    """``scp_iterations`` yields before every solve but the first; two loops on one solver, run a
    solve at a time in turn (what a deadline does to a paused plan and the plans made meanwhile),
    end with the iterates, statuses and histories that ``run_scp`` gives each alone."""
    settings = PlannerSettings(model="second_order", interface="direct", solver="clarabel", trust_region="adaptive",
                               stop_on_convergence=True, max_iterations=80, improvement_abs_tol=1e-10,
                               improvement_rel_tol=0.0, step_tol_rad=1e-9)
    problems = [PointAndBalls(np.array([0.3, 0.1]), start=[0.3, 0.1], c_out=[0.0, 0.0], r_out=1.0,
                              c_in=[0.0, 0.0], r_in=3.0, second_order=True),
                PointAndBalls(np.array([4.0, 3.0]), start=[0.0, 1.0], c_out=[0.0, 0.0], r_out=0.5,
                              c_in=[0.0, 0.0], r_in=2.0, second_order=True)]
    backend = make_solver(problems[0].subproblem_key(), "direct", "clarabel", tol=settings.solver_tol,
                          max_iter=settings.solver_max_iter)
    alone = [run_scp(p, backend, settings) for p in problems]
    loops = [scp.scp_iterations(p, backend, settings) for p in problems]
    ended: dict[int, scp.LoopResult] = {}
    yields = [0, 0]
    while len(ended) < len(loops):
        for i, loop in enumerate(loops):
            if i in ended:
                continue
            try:
                record = next(loop)
                yields[i] += 1
                assert isinstance(record, scp.IterationRecord)
            except StopIteration as stop:
                ended[i] = stop.value
    for i, a in enumerate(alone):
        b = ended[i]
        assert len(a.history) >= 3 and yields[i] == len(b.history) - 1  # one pause between each two solves
        np.testing.assert_array_equal(a.x, b.x)
        assert a.status == b.status and a.evaluation == b.evaluation
        assert [(r.accepted, r.trust_radius_rad, r.true_objective) for r in a.history] == \
            [(r.accepted, r.trust_radius_rad, r.true_objective) for r in b.history]
