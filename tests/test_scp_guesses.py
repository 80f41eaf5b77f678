"""Initial guesses round the boxes: the planner-metric clearance, via paths, their knots, and the
scenarios they rescue."""

from __future__ import annotations

import itertools

import gymnasium as gym
import numpy as np
import pytest

import nao_reach_env  # noqa: F401
from nao_reach_env.evaluation import run_episode
from nao_reach_env.ik import hand_ik_solutions
from nao_reach_env.kinematics import hand_position
from nao_reach_env.robot_spec import LOWER_RAD, MAX_SPEED_RAD_S, UPPER_RAD
from scp_baseline import Clearance, ObstacleBox, PlanningProblem, SCPPolicy, SCPPolicyConfig
from scp_baseline.guesses import (path_knots, path_steps, planner_clearance, rrt_connect, rrt_connect_steps,
                                  segment_clearance_m, shortcut,
                                  via_paths)
from scp_baseline.policy import PolicyState

Q = np.array([0.3, -0.3, 0.2, 0.5])
STEP = MAX_SPEED_RAD_S * 0.02


def _problem(center, half=0.02, margin=0.01) -> PlanningProblem:
    return PlanningProblem(theta_init_rad=Q, n_knots=5, target_m=hand_position(Q),
                           obstacles=(ObstacleBox(np.array(center), np.full(3, half)),),
                           clearances=(Clearance("hand", margin),))


def test_problem_clearance_is_the_per_axis_distance_outside_the_inflated_box():
    hand = hand_position(Q)
    inside = _problem(hand)
    assert planner_clearance(inside)(Q) == pytest.approx(-0.03)  # at the centre: half + margin
    beside = _problem(hand + np.array([0.0, 0.05, 0.0]))  # 5 cm along y: 3 cm face, 1 cm margin
    assert planner_clearance(beside)(Q) == pytest.approx(0.02)
    assert planner_clearance(beside, extra_m=0.005)(Q) == pytest.approx(0.015)
    # Vectorised over leading axes.
    assert planner_clearance(beside)(np.stack([Q, Q])[None]).shape == (1, 2)


@pytest.mark.parametrize("rounded", [False, True])
def test_problem_clearance_is_the_least_of_the_obstacle_rows_true_values(rounded):
    # The vectorised clearance against its definition: the rows' own values, row by row, on
    # configurations inside, beside and far from the boxes and the torso (three boxes).
    from scp_baseline.fastkin import arm_point_positions
    from scp_baseline.terms import ObstacleRows, build_terms
    env = gym.make("NaoReachBox-v0", n_obstacles=3)
    policy = SCPPolicy(env)
    obs, _ = env.reset(seed=100_007)
    env.close()
    q, boxes = policy._parse(obs["observation"])
    problem = policy._problem(q, obs["desired_goal"], boxes, policy.margins, STEP, rounded=rounded)
    rows = [t for t in build_terms(problem).terms if isinstance(t, ObstacleRows)]
    assert len({r.point for r in rows}) > 1 and any(r.rounded for r in rows) == rounded
    theta = LOWER_RAD + np.random.default_rng(3).random((400, 4)) * (UPPER_RAD - LOWER_RAD)
    expected = np.full(len(theta), np.inf)
    for r in rows:
        pos = arm_point_positions(theta, (r.point,))[0]
        expected = np.minimum(expected, -r.values(pos))
    got = planner_clearance(problem, extra_m=0.002)(theta)
    assert (got < 0).any() and (got > 0).any()  # both sides of the rows are exercised
    np.testing.assert_allclose(got, expected - 0.002, rtol=0, atol=1e-12)


def _blocked_scenario(seed: int, rounded: bool = False):
    """A seeded scenario of the default env with its start, boxes and an IK goal configuration,
    and the policy's first-tier problem (``rounded``: its rows keep Euclidean margins)."""
    env = gym.make("NaoReachBox-v0")
    policy = SCPPolicy(env)
    obs, _ = env.reset(seed=seed)
    env.close()
    q, boxes = policy._parse(obs["observation"])
    goal = obs["desired_goal"]
    q_goal = hand_ik_solutions(goal, tolerance_m=1e-3, near_rad=q)[0]
    problem = policy._problem(q, goal, boxes, policy.margins, STEP, rounded=rounded)
    return q, q_goal, boxes, problem


def test_via_paths_go_round_a_box_the_straight_line_goes_through():
    # Seed 100,055: the straight joint-space line to the goal passes through the box.
    q, q_goal, boxes, problem = _blocked_scenario(100_055)
    clearance = planner_clearance(problem, 0.003)
    assert segment_clearance_m(clearance, q, q_goal) < -0.01
    paths = via_paths(q, q_goal, clearance, boxes, STEP)
    assert 1 <= len(paths) <= 3
    for path in paths:
        np.testing.assert_array_equal(path[0], q)
        np.testing.assert_array_equal(path[-1], q_goal)
        assert np.all(path >= LOWER_RAD) and np.all(path <= UPPER_RAD)
        # Checked five times more finely than the search sampled, without the 3 mm of room:
        # every segment is clear in the planner's own metric (the start segment no worse than
        # the start, which begins close to the torso).
        exact = planner_clearance(problem)
        floor = min(exact(q), 0.0) - 1e-9
        for k, (a, b) in enumerate(itertools.pairwise(path)):
            fine = segment_clearance_m(exact, a, b, resolution_rad=0.01)
            assert fine >= (floor if k == 0 else 0.0), (k, fine)
    # Different ways round, shortest first.
    lengths = [path_steps(p, STEP) for p in paths]
    assert lengths == sorted(lengths)
    # Deterministic: the same seed gives the same paths.
    again = via_paths(q, q_goal, clearance, boxes, STEP)
    assert len(again) == len(paths)
    assert all(np.array_equal(a, b) for a, b in zip(paths, again))


def _wall_with_a_gap(theta: np.ndarray) -> np.ndarray:
    """A clearance in joint space: a wall across joint 0 (|theta_0| <= 0.1) with a gap where
    theta_2 > 0.5; a path from theta_0 = -1 to +1 must go through the gap."""
    theta = np.asarray(theta, dtype=float)
    return np.maximum(np.abs(theta[..., 0]) - 0.1, theta[..., 2] - 0.5)


A_WALL = np.array([-1.0, -0.5, 0.0, 0.5])
B_WALL = np.array([1.0, -0.5, 0.0, 0.5])


def _assert_clear_path(path: np.ndarray, clearance, q_start: np.ndarray, room_m: float = 0.0) -> None:
    """Every segment keeps the clearance (sampled five times finer than the search), each one from
    a configuration short of it no closer than that less the search's ``room_m``; within the
    joint limits."""
    assert np.all(path >= LOWER_RAD) and np.all(path <= UPPER_RAD)
    np.testing.assert_array_equal(path[0], q_start)
    for a, b in itertools.pairwise(path):
        fine = segment_clearance_m(clearance, a, b, resolution_rad=0.01)
        start = float(clearance(a))
        assert fine >= (0.0 if start >= 0 else start - room_m) - 1e-9, (a, b, fine)


def test_rrt_connect_finds_the_gap_in_a_wall():
    assert segment_clearance_m(_wall_with_a_gap, A_WALL, B_WALL) < 0  # the straight line is blocked
    goals = np.array([B_WALL, [1.5, -0.5, 0.0, 0.5]])
    path = rrt_connect(A_WALL, goals, _wall_with_a_gap, STEP, seed=3)
    assert path is not None
    _assert_clear_path(path, _wall_with_a_gap, A_WALL)
    assert any(np.array_equal(path[-1], g) for g in goals)
    through = path[np.abs(path[:, 0]) <= 0.1]  # a vertex in the wall, or a segment crossing it, is in the gap
    assert np.all(through[:, 2] > 0.5)
    # Seeded: the same inputs give the same path; another seed may give another.
    np.testing.assert_array_equal(rrt_connect(A_WALL, goals, _wall_with_a_gap, STEP, seed=3), path)


def test_rrt_connect_paused_between_samples_grows_the_same_path():
    """``rrt_connect_steps`` pauses every ``pause_every`` samples (a deadline's points to stop at)
    and returns the path ``rrt_connect`` gives; its inputs are checked when it is called, before
    any sample."""
    goals = np.array([B_WALL, [1.5, -0.5, 0.0, 0.5]])
    steps = rrt_connect_steps(A_WALL, goals, _wall_with_a_gap, STEP, seed=3, pause_every=1)
    pauses = 0
    while True:
        try:
            assert next(steps) is None
            pauses += 1
        except StopIteration as stop:
            path = stop.value
            break
    assert pauses >= 1
    np.testing.assert_array_equal(path, rrt_connect(A_WALL, goals, _wall_with_a_gap, STEP, seed=3))
    for bad in (0, -1, 2.5, True):
        with pytest.raises(ValueError, match="pause_every="):
            rrt_connect_steps(A_WALL, goals, _wall_with_a_gap, STEP, pause_every=bad)
    with pytest.raises(ValueError, match="max_samples="):
        rrt_connect_steps(A_WALL, goals, _wall_with_a_gap, STEP, max_samples=-1)


def test_rrt_connect_gives_up_when_no_goal_is_clear_or_the_samples_run_out():
    walled_in = lambda theta: 0.2 - np.abs(np.asarray(theta)[..., 0] - B_WALL[0])  # noqa: E731  (clear only near B)
    assert rrt_connect(A_WALL, A_WALL[None], walled_in, STEP) is None  # the goal itself is not clear
    closed = lambda theta: np.abs(np.asarray(theta)[..., 0]) - 0.1  # noqa: E731  (a wall with no gap)
    assert rrt_connect(A_WALL, B_WALL[None], closed, STEP, max_samples=200) is None


def test_rrt_connect_goes_round_a_box_from_a_start_short_of_the_clearance():
    """Seed 100,055: the straight line to the goal passes through the box, and the start is inside
    the planner's torso rows when they keep their margins along one axis (not rounded);
    RRT-Connect's path, searched with 3 mm of room, keeps the
    planner's clearance, its first segments no closer than the start (less that room between
    the search's samples)."""
    q, q_goal, boxes, problem = _blocked_scenario(100_055, rounded=False)
    exact = planner_clearance(problem)
    assert exact(q) < 0
    path = rrt_connect(q, q_goal[None], planner_clearance(problem, 0.003), STEP)
    assert path is not None
    _assert_clear_path(path, exact, q, room_m=0.003)
    np.testing.assert_array_equal(path[-1], q_goal)


def test_shortcut_cuts_corners_but_keeps_the_path_clear():
    # A zig-zag round the wall's gap: the corners before and after the gap can be cut.
    zigzag = np.array([A_WALL, [-0.8, -0.5, 0.3, 0.5], [-0.6, -0.5, 0.0, 0.5], [-0.3, -0.5, 0.9, 0.5],
                       [0.0, -0.5, 0.9, 0.5], [0.3, -0.5, 0.9, 0.5], [0.6, -0.5, 0.2, 0.5], B_WALL])
    _assert_clear_path(zigzag, _wall_with_a_gap, A_WALL)
    cut = shortcut(zigzag, _wall_with_a_gap)
    assert len(cut) < len(zigzag)
    np.testing.assert_array_equal(cut[[0, -1]], zigzag[[0, -1]])
    assert path_steps(cut, STEP) < path_steps(zigzag, STEP)
    _assert_clear_path(cut, _wall_with_a_gap, A_WALL)
    # Nothing to cut on a straight line.
    np.testing.assert_array_equal(shortcut(np.array([A_WALL, B_WALL]), lambda t: np.ones(np.shape(t)[:-1])),
                                  [A_WALL, B_WALL])


def test_path_knots_follow_the_path_at_the_step_limit():
    path = np.array([Q, Q + [0.5, 0.0, 0.0, 0.0], Q + [0.5, -0.3, 0.0, 0.2]])
    step = np.full(4, 0.1)
    knots = path_knots(path, step, 20)
    assert knots.shape == (20, 4)
    steps = np.diff(np.vstack([Q, knots]), axis=0)
    assert np.abs(steps).max() <= 0.1 + 1e-12
    np.testing.assert_allclose(knots[4], path[1])  # 5 steps to the via
    np.testing.assert_allclose(knots[7:], np.repeat(path[-1:], 13, axis=0))  # 3 more, then held
    assert path_knots(path, step, 7) is None  # 8 steps do not fit in 7 knots
    assert path_steps(path, step) == pytest.approx(8.0)


def test_a_scenario_only_a_path_round_the_box_solves():
    """Seed 100,013 (on the batched scenario stream): neither the straight lines nor the face hints
    give a safe first plan (in any tier of margins); without the roadmap, a path through a via configuration does, and
    the episode succeeds."""
    env = gym.make("NaoReachBox-v0")
    obs, _ = env.reset(seed=100_013)
    without = SCPPolicy(env, SCPPolicyConfig(roadmap_nodes=0, via_plans=0, rrt_samples=0))
    q, boxes = without._parse(obs["observation"])
    assert without._full_plan(q, obs["desired_goal"], boxes, PolicyState()) is None
    metrics, _ = run_episode(env, SCPPolicy(env), seed=100_013)
    env.close()
    assert metrics.success and not metrics.collision, metrics


@pytest.mark.parametrize("seed", [100_055, 100_102])
def test_scenarios_near_the_torso_and_near_the_joint_limits(seed):
    """Seed 100,055 starts with the upper arm inside the planner's coarse torso rows (its capsule
    is 7 mm clear); seed 100,102's target is near the joint limits, where the IK stops short by
    half a millimetre. Both are reached without collision."""
    env = gym.make("NaoReachBox-v0")
    metrics, _ = run_episode(env, SCPPolicy(env), seed=seed)
    env.close()
    assert metrics.success and not metrics.collision, metrics


def test_planner_clearance_refuses_moving_obstacles():
    """The guesses' clearance has no time: a problem whose obstacles move is refused, by name."""
    from scp_baseline import ObstacleBox, PlanningProblem
    from scp_baseline.guesses import planner_clearance

    box = ObstacleBox([0.1, -0.2, 0.0], [0.02, 0.02, 0.02])
    problem = PlanningProblem(theta_init_rad=[1.0, 0.1, -0.4, 0.6], theta_final_rad=[0.5, -0.2, -0.5, 0.9],
                              n_knots=5, obstacles=(box,), obstacle_shifts_m=np.zeros((1, 5, 3)))
    with pytest.raises(ValueError, match="obstacle_shifts_m=None"):
        planner_clearance(problem)


def test_a_scenario_only_a_path_grown_by_rrt_connect_solves():
    """Seed 100,044: with the first tier of margins alone and no roadmap, neither the straight
    lines, the via paths nor the face hints give a safe first plan; the path RRT-Connect grows does, and with
    the default settings the episode succeeds without collision."""
    env = gym.make("NaoReachBox-v0")
    obs, _ = env.reset(seed=100_044)
    one_tier = dict(fallback_safety_margin_m=None, tight_safety_margin_m=None)
    without = SCPPolicy(env, SCPPolicyConfig(roadmap_nodes=0, rrt_samples=0, **one_tier))
    q, boxes = without._parse(obs["observation"])
    goal = obs["desired_goal"]
    assert without._full_plan(q, goal, boxes, PolicyState()) is None
    st = PolicyState()
    plan = SCPPolicy(env, SCPPolicyConfig(roadmap_nodes=0, **one_tier))._full_plan(q, goal, boxes, st)
    assert plan is not None and st.plan_sources == ["rrt"] and not st.limits.rounded
    metrics, _ = run_episode(env, SCPPolicy(env), seed=100_044)
    env.close()
    assert metrics.success and not metrics.collision, metrics


def test_a_target_whose_ik_solutions_only_rounded_margins_keep_is_reached():
    """Seed 100,133: the target lies so near the box's edge that no IK solution keeps the planner's
    margins along one axis, even in the tightest tier; kept as Euclidean distances (the rounded
    tiers, tried once every tier has failed) they are kept, and the episode succeeds without
    collision. (With the clearance rows over the steps between knots, the tight tier's first safe
    iterate is taken before the rounded tiers are tried, and the replans reach the target.)"""
    env = gym.make("NaoReachBox-v0")
    policy = SCPPolicy(env)
    obs, _ = env.reset(seed=100_133)
    q, boxes = policy._parse(obs["observation"])
    goal = obs["desired_goal"]
    solutions = hand_ik_solutions(goal, tolerance_m=1e-3, distinct_rad=0.05, near_rad=q, random_seeds=64)
    assert len(solutions) >= 5

    def best(rounded: bool) -> float:
        problem = policy._problem(q, goal, boxes, policy.tight_margins, STEP, rounded=rounded)
        return float(planner_clearance(problem)(solutions).max())

    assert best(rounded=False) < 0 < best(rounded=True)
    state, done, collided, k = None, False, False, 0
    while not done:
        action, state = policy.predict(obs, state, episode_start=np.array([k == 0]))
        if k == 0:
            assert state[0].plan_rad is not None
        obs, _, terminated, truncated, info = env.step(action)
        done, collided, k = terminated or truncated, collided or info["collision"], k + 1
    env.close()
    assert info["is_success"] and not collided, info


def test_bad_search_settings_are_refused_by_name():
    for kwargs, name in (({"max_samples": -1}, "max_samples"), ({"max_samples": 2.5}, "max_samples"),
                         ({"extend_steps": 0.0}, "extend_steps"), ({"resolution_rad": float("nan")}, "resolution_rad")):
        with pytest.raises(ValueError, match=name):
            rrt_connect(A_WALL, B_WALL[None], _wall_with_a_gap, STEP, **kwargs)
    with pytest.raises(ValueError, match="step_rad"):
        rrt_connect(A_WALL, B_WALL[None], _wall_with_a_gap, np.zeros(4))
    with pytest.raises(ValueError, match="path has shape"):
        shortcut(np.zeros((0, 4)), _wall_with_a_gap)
    with pytest.raises(ValueError, match="random_seeds"):
        hand_ik_solutions(hand_position(Q), random_seeds=-1)
    for bad in (10.0, -1, True):
        with pytest.raises(ValueError, match="rrt_samples"):
            SCPPolicyConfig(rrt_samples=bad)
