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
from scp_baseline.guesses import path_knots, path_steps, planner_clearance, segment_clearance_m, via_paths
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


def _blocked_scenario(seed: int):
    """A seeded scenario of the default env with its start, boxes and an IK goal configuration."""
    env = gym.make("NaoReachBox-v0")
    policy = SCPPolicy(env)
    obs, _ = env.reset(seed=seed)
    env.close()
    q, boxes = policy._parse(obs["observation"])
    goal = obs["desired_goal"]
    q_goal = hand_ik_solutions(goal, tolerance_m=1e-3, near_rad=q)[0]
    problem = policy._problem(q, goal, boxes, policy.margins, STEP)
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
    give a safe first plan (in any tier of margins); a path through a via configuration does, and
    the episode succeeds."""
    env = gym.make("NaoReachBox-v0")
    obs, _ = env.reset(seed=100_013)
    without = SCPPolicy(env, SCPPolicyConfig(via_plans=0))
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
