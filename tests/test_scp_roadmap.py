"""The roadmap of the first plans: its precomputed positions, its clear paths, and the scenarios
its paths solve."""

from __future__ import annotations

import itertools

import gymnasium as gym
import numpy as np
import pytest

import nao_reach_env  # noqa: F401
from nao_reach_env.evaluation import run_episode
from nao_reach_env.ik import hand_ik_solutions
from nao_reach_env.robot_spec import LOWER_RAD, MAX_SPEED_RAD_S, UPPER_RAD
from scp_baseline import SCPPolicy, SCPPolicyConfig
from scp_baseline.guesses import planner_clearance, segment_clearance_m
from scp_baseline.policy import PolicyState
from scp_baseline.roadmap import build_roadmap, default_roadmap

STEP = MAX_SPEED_RAD_S * 0.02


def _scenario(seed: int, n_obstacles: int = 1):
    env = gym.make("NaoReachBox-v0", n_obstacles=n_obstacles)
    policy = SCPPolicy(env)
    obs, _ = env.reset(seed=seed)
    env.close()
    q, boxes = policy._parse(obs["observation"])
    goal = obs["desired_goal"]
    return policy, q, goal, boxes


def test_the_precomputed_positions_give_the_clearance_kinematics_gives():
    policy, q, goal, boxes = _scenario(100_007, n_obstacles=3)
    roadmap = build_roadmap(300, 6, seed=2)
    from scp_baseline.fastkin import arm_point_positions

    np.testing.assert_allclose(roadmap.positions, arm_point_positions(roadmap.samples, roadmap.points),
                               rtol=0, atol=1e-12)
    # The clearance from the values kept at a zero margin (a row's value is its margin more).
    problem = policy._problem(q, goal, boxes, policy.margins, STEP, torso_from_start=True)
    clearance = planner_clearance(problem, 0.003)
    by_positions = np.min([-(row.margin_m + roadmap._values_at_zero_margin(row)) for row in clearance.rows],
                          axis=0) - clearance.extra_m
    np.testing.assert_allclose(by_positions, clearance(roadmap.samples), rtol=0, atol=1e-12)
    assert (by_positions < 0).any() and (by_positions > 0).any()
    # Every sample lies on its edge, within the joint limits; the nodes come first.
    assert np.all(roadmap.samples >= LOWER_RAD) and np.all(roadmap.samples <= UPPER_RAD)
    np.testing.assert_array_equal(roadmap.samples[:roadmap.n_nodes], roadmap.nodes)
    inner = roadmap.sample_edge >= 0
    ends = roadmap.edges[roadmap.sample_edge[inner]]
    a, b = roadmap.nodes[ends[:, 0]], roadmap.nodes[ends[:, 1]]
    d = roadmap.samples[inner] - a
    frac = (d * (b - a)).sum(axis=1) / ((b - a) ** 2).sum(axis=1)
    np.testing.assert_allclose(d, frac[:, None] * (b - a), atol=1e-12)
    assert np.all((frac > 0) & (frac < 1))
    # Each edge's samples are evenly spaced, no further apart than the resolution.
    per_edge = np.bincount(roadmap.sample_edge[inner], minlength=len(roadmap.edges))
    span = np.abs(roadmap.nodes[roadmap.edges[:, 1]] - roadmap.nodes[roadmap.edges[:, 0]]).max(axis=1)
    assert np.all(span / (per_edge + 1) <= roadmap.resolution_rad + 1e-12)
    assert np.all(span / per_edge.clip(min=1) > roadmap.resolution_rad - 1e-12)  # and no closer than needed


def test_an_edge_is_clear_only_if_every_sample_and_both_nodes_are():
    policy, q, goal, boxes = _scenario(100_055)
    roadmap = build_roadmap(300, 6, seed=1)
    # Square and rounded rows, two tiers of margins, the second query of each box from the
    # values kept at a zero margin: each as kinematics measures it.
    for margins, rounded in itertools.product((policy.margins, policy.fallback_margins), (False, True)):
        problem = policy._problem(q, goal, boxes, margins, STEP, torso_from_start=True, rounded=rounded)
        clearance = planner_clearance(problem, 0.003)
        node_ok, edge_ok = roadmap.edge_clear(clearance)
        ok = clearance(roadmap.samples) >= 0
        np.testing.assert_array_equal(roadmap.sample_clear(clearance), ok)
        for e, (i, j) in enumerate(roadmap.edges):
            expected = ok[i] and ok[j] and ok[roadmap.sample_edge == e].all()
            assert edge_ok[e] == expected, e
        np.testing.assert_array_equal(node_ok, ok[:roadmap.n_nodes])
        assert edge_ok.any() and not edge_ok.all()


def test_a_roadmap_path_goes_round_the_box_the_straight_line_goes_through():
    # Seed 100,055: the straight line to the goal passes through the box; the start is short of
    # the torso rows kept along one axis, so its first segment need only get no closer.
    policy, q, goal, boxes = _scenario(100_055)
    q_goals = hand_ik_solutions(goal, tolerance_m=1e-3, near_rad=q)
    problem = policy._problem(q, goal, boxes, policy.margins, STEP, torso_from_start=True)
    clearance = planner_clearance(problem, 0.003)
    assert segment_clearance_m(clearance, q, q_goals[0]) < -0.01
    path = default_roadmap().search(q, q_goals, clearance, STEP).path
    assert path is not None
    np.testing.assert_array_equal(path[0], q)
    assert any(np.array_equal(path[-1], g) for g in q_goals)
    floor = min(float(clearance(q)), 0.0) - 1e-9
    for k, (a, b) in enumerate(itertools.pairwise(path)):
        assert segment_clearance_m(clearance, a, b) >= (floor if k == 0 else 0.0), k
    # Deterministic.
    np.testing.assert_array_equal(default_roadmap().search(q, q_goals, clearance, STEP).path, path)


def test_no_path_when_no_goal_is_clear():
    policy, q, goal, boxes = _scenario(100_055)
    roadmap = build_roadmap(200, 4, seed=0)
    clearance = planner_clearance(policy._problem(q, goal, boxes, policy.margins, STEP, torso_from_start=True))
    assert roadmap.search(q, np.empty((0, 4)), clearance, STEP).path is None
    swallowing = np.array([[*boxes[0, :3], 0.5, 0.5, 0.5]])  # a box over the arm's whole reach
    inside = planner_clearance(policy._problem(q, goal, swallowing, policy.margins, STEP, torso_from_start=True))
    assert roadmap.search(q, hand_ik_solutions(goal, tolerance_m=1e-3, near_rad=q), inside, STEP).path is None


@pytest.mark.parametrize("kwargs, field", [({"n_nodes": 1}, "n_nodes"), ({"k_neighbours": 1.5}, "k_neighbours"),
                                           ({"resolution_rad": 0.0}, "resolution_rad"),
                                           ({"n_nodes": True}, "n_nodes")])
def test_bad_roadmap_settings_are_refused_by_name(kwargs, field):
    with pytest.raises(ValueError, match=field):
        build_roadmap(**kwargs)


@pytest.mark.parametrize("kwargs, field", [({"roadmap_nodes": 1}, "roadmap_nodes=1"),
                                           ({"roadmap_nodes": -5}, "roadmap_nodes=-5"),
                                           ({"roadmap_nodes": True}, "roadmap_nodes=True"),
                                           ({"roadmap_nodes": 1.0}, "roadmap_nodes=1.0"),
                                           ({"roadmap_neighbours": 1}, "roadmap_neighbours=1"),
                                           ({"roadmap_neighbours": None}, "roadmap_neighbours=None")])
def test_bad_roadmap_policy_settings_are_refused_by_name(kwargs, field):
    with pytest.raises(ValueError, match=field):
        SCPPolicyConfig(**kwargs)


def test_the_paper_configuration_plans_without_the_roadmap():
    """The comparison's ``scp_paper`` leaves out the project's additions, the roadmap among them."""
    from nao_reach_compare.policies import paper_scp_config

    assert paper_scp_config().roadmap_nodes == 0
    assert SCPPolicy(gym.make("NaoReachBox-v0"), paper_scp_config()).roadmap is None


def test_the_roadmap_and_its_kept_values_are_read_only():
    policy, q, goal, boxes = _scenario(100_055)
    roadmap = build_roadmap(100, 4, seed=0)
    roadmap.edge_clear(planner_clearance(policy._problem(q, goal, boxes, policy.margins, STEP)))
    for array in (roadmap.nodes, roadmap.samples, roadmap.positions, *roadmap._zero_margin.values()):
        with pytest.raises(ValueError):
            array[0] = 0.0


def test_a_scenario_the_roadmap_solves_without_the_via_paths_and_rrt_connect():
    """Seed 100,013: neither the straight lines nor the face hints give a safe first plan, in any
    tier of margins (``test_scp_guesses``); with no via paths and no RRT-Connect the roadmap's
    path does, and the episode succeeds."""
    env = gym.make("NaoReachBox-v0")
    policy, q, goal, boxes = _scenario(100_013)
    without = SCPPolicy(env, SCPPolicyConfig(roadmap_nodes=0, via_plans=0, rrt_samples=0))
    assert without._full_plan(q, goal, boxes, PolicyState()) is None
    roadmap_only = SCPPolicy(env, SCPPolicyConfig(via_plans=0, rrt_samples=0))
    st = PolicyState()
    assert roadmap_only._full_plan(q, goal, boxes, st) is not None
    assert st.plan_sources == ["roadmap"]
    metrics, _ = run_episode(env, roadmap_only, seed=100_013)
    env.close()
    assert metrics.success and not metrics.collision, metrics


def test_rrt_connect_is_skipped_where_the_roadmap_joins_start_and_goal_but_has_no_way(monkeypatch):
    """Seed 100,002: in every square tier the roadmap joins the start and a goal to its clear
    nodes yet has no path between them, and the searches for paths find none; RRT-Connect is not
    grown there (it is without a roadmap), and the search ends with the same outcome: a plan."""
    import scp_baseline.policy as policy_module

    grown = []
    rrt = policy_module.rrt_connect_steps

    def counted(*args, **kwargs):
        grown.append(1)
        return rrt(*args, **kwargs)

    monkeypatch.setattr(policy_module, "rrt_connect_steps", counted)
    policy, q, goal, boxes = _scenario(100_002)
    clearance = planner_clearance(policy._problem(q, goal, boxes, policy.margins, STEP, torso_from_start=True),
                                  policy.config.via_clearance_m)
    found = policy.roadmap.search(q, policy._rrt_goals(q, goal), clearance, STEP)
    assert found.path is None and found.start_joined and found.goal_joined
    rounded_off = dict(rounded_tiers=False)
    assert SCPPolicy(gym.make("NaoReachBox-v0"), SCPPolicyConfig(**rounded_off))._full_plan(
        q, goal, boxes, PolicyState()) is not None
    assert not grown
    SCPPolicy(gym.make("NaoReachBox-v0"), SCPPolicyConfig(roadmap_nodes=0, **rounded_off))._full_plan(
        q, goal, boxes, PolicyState())
    assert grown
