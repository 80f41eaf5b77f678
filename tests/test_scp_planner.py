"""The SCP planner: the paper's problem, statuses, histories, limits, reuse."""

import numpy as np
import pytest

from nao_reach_env.kinematics import hand_position
from nao_reach_env.robot_spec import LOWER_RAD, UPPER_RAD
from scp_baseline import (
    Clearance,
    KnotBoxes,
    ObjectiveWeights,
    ObstacleBox,
    Planner,
    PlannerSettings,
    PlanningProblem,
    PlanStatus,
    plan,
)
from scp_baseline.paper import (
    PAPER_THETA_FINAL_RAD,
    PAPER_THETA_INIT_RAD,
    paper_obstacle_problem,
    paper_problem,
    paper_settings,
)


@pytest.fixture(scope="module")
def paper_run():
    return Planner(paper_settings()).plan(paper_problem())


def test_paper_problem_is_feasible_from_iteration_8(paper_run):
    res = paper_run
    assert res.status == PlanStatus.ITERATION_LIMIT
    assert res.n_iterations == 12
    assert res.feasible and res.success
    assert res.first_feasible_iteration() == 8
    infeas = [h.true_infeasibility for h in res.history]
    assert infeas[6] > 1e-3 and max(infeas[7:]) <= 1e-5
    # The paper: the true infeasibility falls monotonically; after iteration 8 the objective falls.
    assert all(b <= a + 1e-9 for a, b in zip(infeas, infeas[1:]))
    obj = [h.true_objective for h in res.history]
    assert all(b <= a + 1e-9 for a, b in zip(obj[7:], obj[8:]))
    for h in res.history:
        assert h.solver_status == "Solved" and h.trust_radius_rad == 0.075
        assert h.solve_s > 0 and h.convexify_s > 0
        assert h.model_objective <= res.history[0].true_objective + 1.0


def test_paper_trajectory_respects_limits_and_boundary(paper_run):
    traj = paper_run.full_trajectory()
    np.testing.assert_array_equal(traj[0], PAPER_THETA_INIT_RAD)
    np.testing.assert_allclose(traj[-1], PAPER_THETA_FINAL_RAD, atol=1e-12)
    assert (traj >= LOWER_RAD).all() and (traj <= UPPER_RAD).all()
    assert paper_run.limit_violation_rad == 0.0


def test_paper_problem_converges_with_the_convergence_test():
    res = plan(paper_problem(), paper_settings(stop_on_convergence=True, max_iterations=40))
    assert res.status == PlanStatus.CONVERGED and res.success
    assert 12 <= res.n_iterations < 40


def test_adaptive_trust_region_reaches_the_same_optimum(paper_run):
    fixed = plan(paper_problem(), paper_settings(stop_on_convergence=True, max_iterations=40))
    res = plan(paper_problem(), PlannerSettings(trust_region="adaptive", max_iterations=40))
    assert res.status == PlanStatus.CONVERGED and res.feasible
    assert res.true_objective == pytest.approx(fixed.true_objective, rel=1e-3)
    radii = [h.trust_radius_rad for h in res.history]
    assert max(radii) > 0.075  # it grew on good steps
    assert res.n_iterations < fixed.n_iterations


def test_adaptive_trust_region_rejects_and_shrinks():
    # A huge first radius makes the linearised model poor far from the iterate: some step is rejected.
    target = hand_position(np.array([-1.0, -1.0, 1.5, 1.4]))
    problem = PlanningProblem(
        theta_init_rad=PAPER_THETA_INIT_RAD,
        target_m=target,
        n_knots=10,
        weights=ObjectiveWeights(l1_reference=0.0, velocity=1.0, slack_per_m=100.0),
    )
    settings = PlannerSettings(
        trust_region="adaptive",
        model="first_order",
        trust_radius_rad=2.0,
        max_trust_radius_rad=3.0,
        max_iterations=40,
    )
    res = plan(problem, settings)
    idx = [i for i, h in enumerate(res.history) if not h.accepted]
    assert idx
    i = idx[0]
    assert res.history[i].actual_improvement < settings.accept_ratio * res.history[i].predicted_improvement
    assert res.history[i + 1].trust_radius_rad == pytest.approx(0.5 * res.history[i].trust_radius_rad)
    # A rejected step leaves the iterate (and its merit) unchanged.
    assert res.history[i].true_objective == res.history[i - 1].true_objective


def test_iteration_cap_status():
    res = plan(paper_problem(), paper_settings(max_iterations=3))
    assert res.status == PlanStatus.ITERATION_LIMIT
    assert not res.feasible and not res.success
    assert res.position_violation_m > 0.1


def test_residual_infeasibility_is_told_apart():
    # The fixed final configuration puts the hand inside the obstacle: it cannot be cleared.
    box = ObstacleBox(hand_position(PAPER_THETA_FINAL_RAD), np.array([0.03, 0.03, 0.03]))
    problem = PlanningProblem(
        theta_init_rad=PAPER_THETA_INIT_RAD,
        theta_final_rad=PAPER_THETA_FINAL_RAD,
        n_knots=15,
        obstacles=(box,),
        clear_between_knots=False,  # the knots' rows only: the violation left is the last knot's
    )
    res = plan(problem, PlannerSettings(max_iterations=40))
    assert res.status == PlanStatus.CONVERGED_INFEASIBLE
    assert not res.success and not res.feasible
    assert res.position_violation_m == pytest.approx(0.03, abs=2e-3)  # the last knot's depth


def test_paper_obstacle_as_a_box_is_not_cleared_by_local_face_choice():
    res = plan(paper_obstacle_problem(), PlannerSettings(max_iterations=40, trust_region="adaptive"))
    assert res.status in (PlanStatus.CONVERGED_INFEASIBLE, PlanStatus.ITERATION_LIMIT)
    assert not res.success and res.position_violation_m > 1e-3


def test_face_hints_and_multistart_clear_the_paper_obstacle():
    planner = Planner(PlannerSettings(max_iterations=60))
    below = planner.plan(paper_obstacle_problem(), face_hints=("-y",))  # the paper's corridor side
    assert below.success
    pts = hand_position(below.trajectory_rad)
    assert (pts[:, 1] <= -0.156 + 1e-4).any()  # it went round the -y side
    best = planner.plan_multistart(paper_obstacle_problem())
    assert best.success and best.face_hints == ("-y",)
    # Passing over in one step (+z) is feasible at the knots but cuts through between them.
    over = planner.plan(paper_obstacle_problem(), face_hints=("+z",))
    assert over.success and over.between_knots_violation_m > best.between_knots_violation_m
    with pytest.raises(ValueError, match=r"face hint '\+x' names a face at infinity"):
        planner.plan(paper_obstacle_problem(), face_hints=("+x",))
    with pytest.raises(ValueError, match=r"face_hints has 2 entries; expected one per obstacle \(1\)"):
        planner.plan(paper_obstacle_problem(), face_hints=("-y", "+z"))


def test_multistart_tries_every_finite_face_of_each_box_in_turn():
    from scp_baseline.arm import face_hint_starts

    # The paper's obstacle is a prism along x: its x faces are at infinity.
    assert face_hint_starts(paper_obstacle_problem()) == [None, ("-y",), ("-z",), ("+y",), ("+z",)]
    two = PlanningProblem(
        theta_init_rad=PAPER_THETA_INIT_RAD, theta_final_rad=PAPER_THETA_FINAL_RAD, n_knots=5,
        obstacles=(ObstacleBox(np.array([0.1, -0.1, 0.1]), np.array([0.02, 0.02, 0.02])),
                   ObstacleBox(np.array([0.1, 0.1, 0.1]), np.array([np.inf, 0.02, np.inf]))))
    starts = face_hint_starts(two)
    assert starts[0] is None and len(starts) == 1 + 6 + 2
    assert starts[1:7] == [(f, None) for f in ("-x", "-y", "-z", "+x", "+y", "+z")]
    assert starts[7:] == [(None, "-y"), (None, "+y")]
    assert face_hint_starts(two, hinted=1) == starts[:7] and face_hint_starts(two, hinted=0) == [None]
    with pytest.raises(ValueError, match="hinted=3 is not a count of the problem's 2 obstacles"):
        face_hint_starts(two, hinted=3)


def test_the_between_knots_check_can_be_left_to_the_caller():
    over = dict(face_hints=("+z",))
    checked = Planner(PlannerSettings(max_iterations=60)).plan(paper_obstacle_problem(), **over)
    unchecked = Planner(PlannerSettings(max_iterations=60, check_between_knots=False)).plan(
        paper_obstacle_problem(), **over)
    assert checked.between_knots_violation_m > 1e-3 and np.isnan(unchecked.between_knots_violation_m)
    np.testing.assert_allclose(unchecked.trajectory_rad, checked.trajectory_rad)  # nothing else changes


def test_obstacle_box_is_cleared_by_face_selection():
    init = PAPER_THETA_INIT_RAD
    final = np.array([0.4, -0.2, -0.5, 0.9])
    mid = hand_position(0.5 * (init + final))
    box = ObstacleBox(mid, np.array([0.02, 0.02, 0.02]))
    problem = PlanningProblem(
        theta_init_rad=init,
        theta_final_rad=final,
        n_knots=15,
        obstacles=(box,),
        clearances=(Clearance("hand", 0.01), Clearance("wrist", 0.0)),
        weights=ObjectiveWeights(l1_reference=0.0, velocity=1.0, slack_per_m=100.0),
    )
    straight = plan(problem, PlannerSettings(max_iterations=1))
    assert straight.initial_infeasibility > 0.01
    res = plan(problem, PlannerSettings(max_iterations=40))
    assert res.status == PlanStatus.CONVERGED and res.success
    pts = hand_position(res.trajectory_rad)
    outside = ((pts < box.lower_m - 0.01 + 1e-6) | (pts > box.upper_m + 0.01 - 1e-6)).any(axis=1)
    assert outside.all()


def test_a_moving_obstacle_is_cleared_where_it_is_at_each_knot():
    """``obstacle_shifts_m``: the rows of knot t keep clear of the box moved by its shift at t. A
    box that sweeps down across the straight line's middle knots is cleared at every knot where
    it is then; planned as if it stayed, the plan runs into it."""
    init = PAPER_THETA_INIT_RAD
    final = np.array([0.4, -0.2, -0.5, 0.9])
    T = 15
    mid = hand_position(0.5 * (init + final))
    box = ObstacleBox(mid + np.array([0.0, 0.0, 0.06]), np.array([0.02, 0.02, 0.02]))
    shifts = np.linspace(0.0, -0.12, T)[None, :, None] * np.array([0.0, 0.0, 1.0])  # 12 cm down over the plan
    common = dict(theta_init_rad=init, theta_final_rad=final, n_knots=T, obstacles=(box,),
                  clearances=(Clearance("hand", 0.01),),
                  weights=ObjectiveWeights(l1_reference=0.0, velocity=1.0, slack_per_m=100.0))
    moving = plan(PlanningProblem(**common, obstacle_shifts_m=shifts), PlannerSettings(max_iterations=40))
    assert moving.status == PlanStatus.CONVERGED and moving.success
    lower = box.lower_m[None] + shifts[0] - 0.01
    upper = box.upper_m[None] + shifts[0] + 0.01

    def inside(theta):
        pts = hand_position(theta)
        return ((pts > lower + 1e-6) & (pts < upper - 1e-6)).all(axis=1)

    assert not inside(moving.trajectory_rad).any()
    still = plan(PlanningProblem(**common), PlannerSettings(max_iterations=40))
    assert still.success and inside(still.trajectory_rad).any()


def test_terminal_workspace_target_with_step_limit():
    target = hand_position(np.array([0.2, -0.4, 0.3, 1.0]))
    problem = PlanningProblem(
        theta_init_rad=PAPER_THETA_INIT_RAD,
        target_m=target,
        target_tolerance_m=0.002,
        n_knots=20,
        max_step_rad=0.08,
        weights=ObjectiveWeights(l1_reference=0.0, velocity=1.0, slack_per_m=100.0),
    )
    for settings in (
        PlannerSettings(max_iterations=60),
        PlannerSettings(model="first_order", solver="clarabel", max_iterations=60),
        PlannerSettings(model="first_order", solver="osqp", max_iterations=60, solver_tol=1e-5),
    ):
        res = plan(problem, settings)
        assert res.status == PlanStatus.CONVERGED and res.success, res.message
        assert np.abs(hand_position(res.trajectory_rad[-1]) - target).max() <= 0.002 + 1e-5
        steps = np.abs(np.diff(res.full_trajectory(), axis=0))
        assert steps.max() <= 0.08 + 1e-6


def test_infeasible_subproblem_is_a_status_with_certificate():
    # 2 rad of shoulder pitch in 5 steps of at most 0.1 rad cannot be done.
    problem = PlanningProblem(
        theta_init_rad=PAPER_THETA_INIT_RAD,
        theta_final_rad=PAPER_THETA_FINAL_RAD,
        n_knots=5,
        max_step_rad=0.1,
    )
    for settings in (
        PlannerSettings(),
        PlannerSettings(model="first_order", solver="osqp"),
        PlannerSettings(interface="cvxpy", solver="ecos"),
    ):
        res = plan(problem, settings)
        assert res.status == PlanStatus.SUBPROBLEM_INFEASIBLE, settings
        assert res.certificate is not None and np.isfinite(res.certificate).all()
        assert not res.success and not res.feasible


def test_solver_failure_is_a_status():
    res = plan(paper_problem(), paper_settings(solver_max_iter=1))
    assert res.status == PlanStatus.NUMERICAL_FAILURE
    assert not res.success


def test_planner_reuses_solver_and_is_repeatable():
    planner = Planner(paper_settings())
    a = planner.plan(paper_problem())
    b = planner.plan(paper_problem(gamma_per_rad=0.9))
    c = planner.plan(paper_problem())
    assert len(planner._solvers) == 1
    np.testing.assert_allclose(a.trajectory_rad, c.trajectory_rad, atol=1e-6)
    assert not np.allclose(a.trajectory_rad, b.trajectory_rad, atol=1e-4)


def test_warm_start_from_a_previous_plan():
    planner = Planner(PlannerSettings(max_iterations=40))
    first = planner.plan(paper_problem())
    again = planner.plan(paper_problem(), initial_guess=first.trajectory_rad)
    assert again.status == PlanStatus.CONVERGED and again.n_iterations <= 2
    assert again.true_objective == pytest.approx(first.true_objective, abs=1e-4)


def test_velocity_objective_is_smoother_than_l1():
    l1 = plan(paper_problem(), paper_settings(stop_on_convergence=True, max_iterations=40))
    problem = PlanningProblem(
        theta_init_rad=PAPER_THETA_INIT_RAD,
        theta_final_rad=PAPER_THETA_FINAL_RAD,
        n_knots=15,
        corridors=paper_problem().corridors,
        weights=ObjectiveWeights(l1_reference=0.0, velocity=1.0, slack_per_m=15.0),
    )
    smooth = plan(problem, PlannerSettings(max_iterations=60))
    assert smooth.success
    energy = lambda r: (np.diff(r.full_trajectory(), axis=0) ** 2).sum()  # noqa: E731
    assert energy(smooth) < energy(l1)


def test_row_weights_make_a_soft_attraction():
    target = hand_position(np.array([0.2, -0.4, 0.3, 1.0]))
    base = dict(
        theta_init_rad=PAPER_THETA_INIT_RAD,
        target_m=target,
        n_knots=15,
        max_step_rad=0.1,
        weights=ObjectiveWeights(l1_reference=0.0, velocity=1.0, slack_per_m=100.0),
    )
    plain = plan(PlanningProblem(**base), PlannerSettings(max_iterations=60))
    lo = np.tile(target - 0.005, (15, 1))
    hi = np.tile(target + 0.005, (15, 1))
    pulled = plan(
        PlanningProblem(**base, corridors=(KnotBoxes("hand", lo, hi, weight=0.05),)),
        PlannerSettings(max_iterations=60),
    )
    assert plain.success
    assert pulled.status in (PlanStatus.CONVERGED, PlanStatus.CONVERGED_INFEASIBLE)
    d_plain = np.abs(hand_position(plain.trajectory_rad) - target).max(axis=1)
    d_pulled = np.abs(hand_position(pulled.trajectory_rad) - target).max(axis=1)
    assert d_pulled[4] < d_plain[4] - 0.01  # closer to the target early on
    assert d_pulled[-1] <= 0.005 + 1e-5
    # The merit weighs each row's violation by its weight.
    from scp_baseline.terms import build_terms

    prob = PlanningProblem(**base, corridors=(KnotBoxes("hand", lo, hi, weight=0.05),))
    g = build_terms(prob).values(pulled.trajectory_rad)
    w = build_terms(prob).row_weights
    assert pulled.true_objective == pytest.approx(
        pulled.true_cost + 100.0 * float(w @ np.maximum(g, 0)), rel=1e-9
    )


def test_solver_cache_is_bounded():
    planner = Planner(paper_settings(max_iterations=1), max_cached_solvers=2)
    for T in (6, 9, 12):
        planner.plan(paper_problem(n_knots=T))
    assert len(planner._solvers) == 2
    assert planner.plan(paper_problem(n_knots=6)).n_iterations == 1


@pytest.mark.parametrize("model", ["first_order", "second_order"])
def test_receding_horizon_with_shifted_warm_starts(model):
    from nao_reach_env.kinematics import ARM_POINTS, point_position
    from nao_reach_env.robot_spec import MAX_SPEED_RAD_S

    theta = np.array(PAPER_THETA_INIT_RAD)
    q_goal = np.array([0.3, -0.3, -0.2, 1.0])
    target = hand_position(q_goal)
    box = ObstacleBox(
        hand_position(0.5 * (theta + q_goal)) + np.array([0.0, 0.04, 0.0]), np.array([0.03, 0.02, 0.03])
    )
    clear = (Clearance("hand", 0.03), Clearance("wrist", 0.025), Clearance("elbow", 0.03))
    T, dt, tol = 15, 0.02, 0.01
    step_limit = MAX_SPEED_RAD_S * dt
    pull = KnotBoxes(
        "hand", np.tile(target - tol, (T, 1)), np.tile(target + tol, (T, 1)), weight=0.05, soft=True
    )
    planner = Planner(PlannerSettings(model=model, max_iterations=3))
    guess = None
    for _ in range(40):
        problem = PlanningProblem(
            theta_init_rad=theta,
            target_m=target,
            target_tolerance_m=tol,
            n_knots=T,
            max_step_rad=step_limit,
            obstacles=(box,),
            clearances=clear,
            corridors=(pull,),
            weights=ObjectiveWeights(l1_reference=0.0, velocity=1.0, slack_per_m=100.0),
            # The knots' rows: steps at the full speed limit (0.165 rad) would ask the rows over
            # the steps for up to 7 mm more clearance, more than three iterations a step reach.
            clear_between_knots=False,
        )
        res = planner.plan(problem, initial_guess=guess)
        assert res.status != PlanStatus.NUMERICAL_FAILURE, res.message
        assert res.limit_violation_rad <= 1e-6
        assert "corridor[0].hand.upper" in res.violation_by_term
        step = res.trajectory_rad[0] - theta
        assert (np.abs(step) <= step_limit + 1e-6).all()
        theta = res.trajectory_rad[0]
        guess = np.vstack([res.trajectory_rad[1:], res.trajectory_rad[-1:]])
        for c in clear:
            p = point_position(theta, ARM_POINTS[c.point])
            assert ((p <= box.lower_m - c.margin_m + 1e-4) | (p >= box.upper_m + c.margin_m - 1e-4)).any()
    assert np.abs(hand_position(theta) - target).max() <= tol + 1e-4
    assert res.success and len(planner._solvers) == 1


def test_accept_stops_at_the_first_feasible_iterate_it_takes():
    """Anytime planning: ``accept`` sees only feasible iterates, and the first it takes is the plan
    (status ``accepted``, a success); one that takes nothing leaves the plan as it was."""
    settings = paper_settings(stop_on_convergence=True, max_iterations=40)
    problem = paper_problem()
    full = Planner(settings).plan(problem)
    seen = []

    def anything(theta):
        seen.append(theta.copy())
        return True

    early = Planner(settings).plan(problem, accept=anything)
    assert early.status == PlanStatus.ACCEPTED and early.success and early.feasible
    assert len(seen) == 1 and early.first_feasible_iteration() == early.n_iterations
    np.testing.assert_array_equal(seen[0], early.trajectory_rad)
    assert early.n_iterations < full.n_iterations and early.true_objective > full.true_objective
    never = Planner(settings).plan(problem, accept=lambda theta: False)
    assert never.status == full.status and never.n_iterations == full.n_iterations
    np.testing.assert_array_equal(never.trajectory_rad, full.trajectory_rad)
