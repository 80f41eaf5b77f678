"""The planner's kinematics and convex models against the true kinematics."""

import numpy as np
import pytest

from nao_reach_env.kinematics import ARM_POINTS, point_derivatives, point_position
from nao_reach_env.robot_spec import LOWER_RAD, UPPER_RAD
from scp_baseline.fastkin import (
    arm_point_derivatives,
    arm_point_positions,
    arm_point_table,
    split_hessian,
)
from scp_baseline.paper import approximation_error, paper_problem
from scp_baseline.scp import psd_factor
from scp_baseline.terms import ObstacleRows, build_terms

RNG = np.random.default_rng(1)
POINTS = ("elbow", "hand", "wrist")
# Third derivatives of a point's coordinate are bounded by its distance from the joint axes
# (under 0.25 m), so the Taylor remainder at |phi|_inf <= r is at most 0.25 (4 r)^3 / 6.


def remainder_bound(r: float) -> float:
    return 0.25 * (4 * r) ** 3 / 6


def test_fast_kinematics_match_reference():
    theta = RNG.uniform(LOWER_RAD, UPPER_RAD, size=(15, 4))
    pos, jac, hess = arm_point_derivatives(theta, POINTS)
    only = arm_point_positions(theta, POINTS)
    for i, name in enumerate(POINTS):
        p, j, h = point_derivatives(theta, ARM_POINTS[name])
        np.testing.assert_allclose(pos[i], p, atol=1e-14)
        np.testing.assert_allclose(only[i], p, atol=1e-14)
        np.testing.assert_allclose(jac[i], j, atol=1e-14)
        np.testing.assert_allclose(hess[i], h, atol=1e-14)


def test_split_hessian_reassembles_and_is_semidefinite():
    _, _, hess = point_derivatives(RNG.uniform(LOWER_RAD, UPPER_RAD, size=(30, 4)))
    lp, ln = split_hessian(hess)
    both = 2 * np.swapaxes(lp, -1, -2) @ lp - 2 * np.swapaxes(ln, -1, -2) @ ln
    np.testing.assert_allclose(both, hess, atol=1e-12)
    # The two parts live on orthogonal eigenvectors: Lp Ln^T = 0.
    np.testing.assert_allclose(lp @ np.swapaxes(ln, -1, -2), 0, atol=1e-12)
    # The loop's factor of the PSD part is the same split.
    np.testing.assert_allclose(psd_factor(hess), lp, atol=0)


def test_point_table_holds_values_and_derivatives():
    from scp_baseline.fastkin import HESS_INDEX, JAC_INDEX

    theta = RNG.uniform(LOWER_RAD, UPPER_RAD, size=(7, 4))
    table = arm_point_table(theta, POINTS)
    pos, jac, hess = arm_point_derivatives(theta, POINTS)
    np.testing.assert_allclose(table[:, :, 0, :].transpose(0, 2, 1), pos, atol=1e-14)
    np.testing.assert_allclose(table[:, :, JAC_INDEX, :].transpose(0, 3, 1, 2), jac, atol=1e-14)
    np.testing.assert_allclose(table[:, :, HESS_INDEX, :].transpose(0, 4, 1, 2, 3), hess, atol=1e-14)


@pytest.mark.parametrize("r", [0.05, 0.075, 0.2])
def test_convex_model_over_and_concave_model_under_estimates(r):
    theta0 = RNG.uniform(LOWER_RAD + r, UPPER_RAD - r, size=(100, 4))
    phi = RNG.uniform(-r, r, size=(100, 50, 4))
    pos, jac, hess = point_derivatives(theta0)
    lp, ln = split_hessian(hess)
    lin = pos[:, None] + np.einsum("pcj,psj->psc", jac, phi)
    k_cvx = lin + (np.einsum("pcij,psj->psci", lp, phi) ** 2).sum(-1)
    k_ccv = lin - (np.einsum("pcij,psj->psci", ln, phi) ** 2).sum(-1)
    true = point_position(theta0[:, None] + phi)
    bound = remainder_bound(r)
    assert (k_cvx - true).min() >= -bound
    assert (k_ccv - true).max() <= bound
    assert (k_cvx >= k_ccv - 1e-15).all()
    # Most samples are strictly on the right side.
    assert (k_cvx >= true).mean() > 0.6 and (k_ccv <= true).mean() > 0.6


def test_taylor_error_is_third_order():
    theta0 = RNG.uniform(LOWER_RAD + 0.1, UPPER_RAD - 0.1, size=(50, 4))
    direction = RNG.uniform(-1, 1, size=(50, 4))
    pos, jac, hess = point_derivatives(theta0)
    errs = []
    for r in (0.04, 0.02):
        phi = r * direction
        taylor = pos + np.einsum("pcj,pj->pc", jac, phi) + 0.5 * np.einsum("pi,pcij,pj->pc", phi, hess, phi)
        errs.append(np.abs(taylor - point_position(theta0 + phi)).max())
    assert 6.0 < errs[0] / errs[1] < 10.0


def test_row_models_bound_the_true_rows_within_the_trust_region():
    problem = paper_problem()
    terms = build_terms(problem)
    r = 0.075
    theta = problem.initial_guess()
    model = terms.model(theta)
    lp, _ = split_hessian(model.hess)
    for _ in range(20):
        new = theta + RNG.uniform(-r, r, size=theta.shape)
        d = new[terms.knots] - theta[terms.knots]
        g_model = (
            model.value + np.einsum("rj,rj->r", model.grad, d) + (np.einsum("rij,rj->ri", lp, d) ** 2).sum(1)
        )
        assert (g_model - terms.values(new)).min() >= -remainder_bound(r)


def test_approximation_study_measures_the_real_error():
    a = approximation_error(0.05, n_points=40, n_samples=40)
    assert a["mean_convex_m"] < 1e-3 and a["mean_concave_m"] < 1e-3
    assert a["max_m"] < remainder_bound(0.05) * 10
    # The prototype's measure (expansion against K at the expansion point) is far larger.
    assert a["prototype_measure_mean_m"] > 10 * a["mean_convex_m"]
    big = approximation_error(0.2, n_points=40, n_samples=40)
    assert big["mean_convex_m"] > a["mean_convex_m"] * 5


def test_link_middle_points_are_the_middles_of_the_capsule_axes():
    """The planner's upper_arm_mid and forearm_mid points lie halfway along the upper-arm and
    forearm capsules of the env's collision model, at any configuration."""
    from nao_reach_env.geometry import capsule_segments
    from scp_baseline.fastkin import arm_point_positions

    rng = np.random.default_rng(0)
    from nao_reach_env.robot_spec import LOWER_RAD, UPPER_RAD

    q = rng.uniform(LOWER_RAD, UPPER_RAD, size=(20, 4))
    start, end = capsule_segments(q)  # (20, 3 capsules, 3): upper arm, forearm, hand
    pos = arm_point_positions(q, ("upper_arm_mid", "forearm_mid"))
    np.testing.assert_allclose(pos[0], 0.5 * (start[:, 0] + end[:, 0]), atol=1e-12)
    np.testing.assert_allclose(pos[1], 0.5 * (start[:, 1] + end[:, 1]), atol=1e-12)


def _rounded_rows(margin: float = 0.03) -> ObstacleRows:
    return ObstacleRows("hand", np.array([0.1, -0.2, 0.0]), np.array([0.16, -0.14, 0.06]), margin, 1, "box.hand",
                        rounded=True)


def test_rounded_rows_keep_the_margin_as_a_euclidean_distance():
    """Off an edge or a corner, a point keeps its margin from the box itself (its true value is
    the margin less the Euclidean distance), where the square rows ask for it along one axis;
    off a face and inside, the two agree."""
    from scp_baseline.terms import ObstacleRows

    rows = _rounded_rows()
    square = ObstacleRows("hand", rows.box_lower[0], rows.box_upper[0], 0.03, 1, "box.hand")
    pts = RNG.uniform([0.0, -0.3, -0.1], [0.26, -0.04, 0.16], size=(4000, 3))
    nearest = np.clip(pts, rows.box_lower, rows.box_upper)
    dist = np.linalg.norm(pts - nearest, axis=1)
    out = dist > 0
    np.testing.assert_allclose(rows.values(pts[out, None])[:, 0], 0.03 - dist[out], atol=1e-15)
    axes_out = (np.abs(pts - nearest) > 0).sum(axis=1)
    face = axes_out <= 1  # inside, or off a face
    np.testing.assert_allclose(rows.values(pts[face, None]), square.values(pts[face, None]), rtol=0, atol=1e-15)
    edge = axes_out >= 2
    assert np.all(rows.values(pts[edge, None]) <= square.values(pts[edge, None]) + 1e-15)
    # A point 2.5 cm off an edge along the diagonal: clear of the rounded margin of 2.5 cm,
    # inside the square one (1.8 cm along either axis).
    p = np.array([0.16, -0.14, 0.03]) + 0.025 * np.array([1.0, 1.0, 0.0]) / np.sqrt(2)
    rows25 = _rounded_rows(0.025)
    assert rows25.values(p[None])[0] == pytest.approx(0.0, abs=1e-12)
    assert ObstacleRows("hand", rows.box_lower[0], rows.box_upper[0], 0.025, 1, "b").values(p[None])[0] > 0.006


def test_corner_rows_are_tangent_and_conservative():
    """The row off an edge or a corner is the distance linearised at the point: equal to the true
    value there, and, the distance to a box being convex, never below it anywhere else."""
    rows = _rounded_rows()
    for _ in range(200):
        p0 = RNG.uniform([0.0, -0.3, -0.1], [0.26, -0.04, 0.16])
        knots, n, bound = rows.corner_rows(p0[None], np.zeros(1, dtype=int))
        nearest = np.clip(p0, rows.box_lower[0], rows.box_upper[0])
        if (np.abs(p0 - nearest) > 0).sum() < 2:
            assert len(knots) == 0
            continue
        assert len(knots) == 1
        g_row = lambda p: bound[0] - p @ n[0]  # noqa: E731  (the row, as g <= 0 in position space)
        assert g_row(p0) == pytest.approx(rows.values(p0[None])[0], abs=1e-12)
        others = RNG.uniform([0.0, -0.3, -0.1], [0.26, -0.04, 0.16], size=(500, 3))
        assert np.all(g_row(others) >= rows.values(others[:, None])[:, 0] - 1e-12)


def test_rounded_row_models_are_the_true_rows_value_and_gradient():
    """In the convexification, a knot whose hand is off a box's edge gets the tangent row: its value
    is the true row's and its gradient matches finite differences of it."""
    from scp_baseline.problem import Clearance, ObstacleBox, PlanningProblem

    theta0 = np.array([0.3, -0.3, 0.2, 0.5])
    hand = point_position(theta0)  # put the box so that the hand is off one of its edges
    center = hand - np.array([0.03, 0.03, 0.0])
    theta = np.vstack([theta0, theta0 + 0.01, theta0 - 0.01])
    # Rows of a target and of a second point before and among the box's, and a box that moves
    # (knot 2 off a corner, knot 3 off a face), so that the tangent rows sit at offsets.
    shifts = np.array([[[0.0, 0.0, 0.0], [0.0, 0.0, 0.035], [0.0, 0.02, 0.0]]])
    problem = PlanningProblem(theta_init_rad=theta0, n_knots=3, target_m=hand,
                              obstacles=(ObstacleBox(center, np.full(3, 0.02)),),
                              clearances=(Clearance("elbow", 0.01), Clearance("hand", 0.02)),
                              rounded_obstacles=True, obstacle_shifts_m=shifts)
    terms = build_terms(problem)
    model = terms.model(theta)
    true = terms.values(theta)
    np.testing.assert_allclose(model.value, true, atol=1e-12)
    hand_rows = [i for i, label in enumerate(terms.labels()) if label == "obstacle[0].hand"]
    # Two rows per knot: the steps ending at knots 1..3, then those starting at the start and at 1..2.
    assert len(hand_rows) == 6 and hand_rows[0] > 0
    np.testing.assert_array_equal(terms.knots[hand_rows], [0, 1, 2, 0, 0, 1])
    assert true[hand_rows[0]] > 0  # knot 1: the hand within its margin of the edge
    # A row's gradient is with respect to its own knot (the plane it keeps beyond, fixed by the
    # step's other end, does not move with it): finite differences one knot at a time.
    eps = 1e-6
    for t in range(3):
        own = terms.knots == t
        for j in range(4):
            step = np.zeros_like(theta)
            step[t, j] = eps
            fd = (terms.values(theta + step) - terms.values(theta - step)) / (2 * eps)
            np.testing.assert_allclose(model.grad[own, j], fd[own], atol=1e-6)
    with pytest.raises(ValueError, match="rounded_obstacles"):
        PlanningProblem(theta_init_rad=theta0, n_knots=2, theta_final_rad=theta0, rounded_obstacles="yes")


@pytest.mark.parametrize("rounded", [False, True])
@pytest.mark.parametrize("moving", [False, True])
def test_obstacle_rows_batched_equal_each_row_on_its_own(rounded, moving):
    # ArmTerms evaluates and convexifies all its obstacle rows as one ObstacleBatch; each term on
    # its own must give the same rows: three boxes, face hints on two of them, points inside and
    # outside, square and rounded rows, boxes that stay and boxes that move.
    from scp_baseline import Clearance, ObstacleBox, PlanningProblem
    from scp_baseline.terms import ArmTerms, ObstacleRows
    rng = np.random.default_rng(7)
    theta = rng.uniform(LOWER_RAD, UPPER_RAD, size=(12, 4))
    hand = point_position(theta, ARM_POINTS["hand"])
    boxes = tuple(ObstacleBox(hand[k] + rng.normal(0, 0.01, 3), np.full(3, 0.04)) for k in (2, 6, 9))
    shifts = rng.normal(0, 0.02, (3, 12, 3)) if moving else None
    problem = PlanningProblem(theta_init_rad=theta[0], n_knots=12, target_m=hand[-1], obstacles=boxes,
                              clearances=(Clearance("hand", 0.01), Clearance("elbow", 0.02), Clearance("wrist", 0.015)),
                              obstacle_shifts_m=shifts, rounded_obstacles=rounded)
    terms = build_terms(problem, face_hints=("+z", None, "-y"))
    assert sum(isinstance(t, ObstacleRows) for t in terms.terms) == 9
    alone = [ArmTerms([t]) for t in terms.terms]
    together = terms.model(theta)
    values = np.concatenate([a.values(theta) for a in alone])
    assert (values > 0).any() and (values < 0).any()  # inside some boxes, outside others
    # (Each alone evaluates the kinematics of its own point set: equal to rounding.)
    np.testing.assert_allclose(terms.values(theta), values, rtol=0, atol=1e-12)
    for field in ("value", "grad", "hess"):
        np.testing.assert_allclose(getattr(together, field),
                                   np.concatenate([getattr(a.model(theta), field) for a in alone]), rtol=0, atol=1e-12)
    expected = sum(a.obstacle_violation_between_knots(theta[0], theta) for a in alone)
    assert terms.obstacle_violation_between_knots(theta[0], theta) == pytest.approx(expected, rel=1e-12, abs=1e-15)


def test_an_obstacle_batch_of_a_staying_and_a_moving_box_by_hand():
    # Two rows in one ObstacleBatch, the unit box [0, 1]^3 with a 0.1 margin: one staying, one
    # moved +1 m along x at the second knot. Values are the margin less the distance outside
    # along the most separating axis (or plus the depth inside); a point inside leaves by the
    # face nearest in joint space (here the Jacobian is the identity on the first three joints).
    from scp_baseline.terms import ObstacleBatch, ObstacleRows
    lo, hi = np.zeros(3), np.ones(3)
    staying = ObstacleRows("hand", lo, hi, 0.1, 2, "staying")
    moving = ObstacleRows("hand", lo, hi, 0.1, 2, "moving", shifts_m=np.array([[0.0, 0, 0], [1.0, 0, 0]]))
    batch = ObstacleBatch([staying, moving])
    pos = np.array([[[2.0, 0.5, 0.5], [0.5, 0.5, 0.5]],    # beside it, then at its centre
                    [[2.0, 0.5, 0.5], [2.0, 0.5, 0.5]]])   # beside it, then inside the moved box
    np.testing.assert_allclose(batch.values(pos), [[-0.9, 0.6], [-0.9, 0.1]], atol=1e-12)
    jac = np.broadcast_to(np.eye(3, 4), (2, 2, 3, 4))
    coord, sign, bound, tangents = batch.select(pos, jac, np.zeros((2, 4)))
    assert tangents is None
    # +x (K_x >= 1.1) beside; at the centre every face is 0.6 away: the first, -x (K_x <= -0.1);
    # inside the moved box, 0.1 from its +x face (K_x >= 2.1).
    np.testing.assert_array_equal(coord, [[0, 0], [0, 0]])
    np.testing.assert_array_equal(sign, [[-1, 1], [-1, -1]])
    np.testing.assert_allclose(bound, [[1.1, -0.1], [1.1, 2.1]], atol=1e-12)
