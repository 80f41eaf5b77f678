"""The demo run, the reference policies and the env benchmark, through their library functions."""

from __future__ import annotations

import json

import gymnasium as gym
import matplotlib.image as mpimg
import numpy as np

import nao_reach_env  # noqa: F401
from nao_reach_env.benchmark import env_benchmark, hold_drift, limits_stress
from nao_reach_env.controller import SOLVER_GUARD_BAND
from nao_reach_env.demo import run_demo
from nao_reach_env.evaluation import run_episode, summarise
from nao_reach_env.kinematics import hand_position
from nao_reach_env.reference_policies import JointSpaceLinePolicy, RandomPolicy


def test_line_policy_reaches_an_unobstructed_target():
    env = gym.make("NaoReachBox-v0")
    q0, q1 = np.array([0.3, -0.3, 0.2, 0.5]), np.array([-0.4, -0.8, 0.6, 1.0])
    options = {"start": q0, "goal": hand_position(q1),
               "obstacles": [{"center": [-0.1, -0.35, -0.25], "half_extents": [0.02, 0.02, 0.02]}]}
    summary, _ = run_episode(env, JointSpaceLinePolicy(), options=options)
    env.close()
    assert summary.success and not summary.collision and summary.steps < 100
    assert summary.hand_path_m >= np.linalg.norm(hand_position(q1) - hand_position(q0)) - 0.02
    assert summary.joint_path_rad > 0.5 and len(summary.decision_ms) == summary.steps
    stats = summarise([summary])
    assert stats["success_rate"] == 1.0 and stats["collision_rate"] == 0.0


def test_line_policy_hits_the_box_of_a_sampled_scenario():
    """Sampled scenarios put a box across the straight joint-space path: avoidance is needed."""
    env = gym.make("NaoReachBox-v0")
    collisions = sum(run_episode(env, JointSpaceLinePolicy(), seed=s)[0].collision for s in range(5))
    env.close()
    assert collisions >= 3


def test_policies_accept_batched_observations():
    venv = gym.make_vec("NaoReachBox-v0", num_envs=2, vectorization_mode="sync")
    obs, _ = venv.reset(seed=[0, 1])
    for policy in (JointSpaceLinePolicy(), RandomPolicy(venv.single_action_space, seed=0)):
        actions, _ = policy.predict(obs)
        assert actions.shape == (2, 4) and np.all(np.abs(actions) <= 1.0)
    venv.close()


def test_run_demo_writes_picture_and_summary(tmp_path):
    result = run_demo(tmp_path, seed=0)
    image = mpimg.imread(tmp_path / "scene.png")
    assert image.shape[0] == 360 and image.shape[1] == 3 * 480
    saved = json.loads((tmp_path / "demo.json").read_text())
    assert saved == json.loads(json.dumps(result))
    assert saved["steps"] >= 1 and isinstance(saved["collision"], bool)
    assert not list(tmp_path.glob("*.tmp"))


def test_env_benchmark_reports_rates():
    result = env_benchmark(steps=200, repeats=1)
    assert result["steps_per_s"] > 0 and result["steps_per_s_without_resets"] > 0
    assert result["simulated_s_per_wall_s"] == result["steps_per_s"] * 0.02
    assert len(result["runs_steps_per_s"]) == 1


def test_limits_stress_reports_measured_extremes():
    result = limits_stress(steps=300, seeds=(0,))
    assert result["steps"] == 300
    assert 0.0 < result["max_speed_ratio"] < 1.05
    assert result["max_command_ratio"] <= SOLVER_GUARD_BAND + 1e-12
    assert result["max_excursion_rad"] < 0.01


def test_hold_drift_measures_the_servos_holding_still():
    """The position servos hold every start; the old velocity motors creep, and the report counts them."""
    held = hold_drift(seeds=tuple(range(30)))
    assert held["starts"] == 30 and held["drifting"] == 0
    assert held["max_speed_rad_s"] <= held["threshold_rad_s"] and held["max_drift_rad"] <= held["threshold_rad"]
    creeping = hold_drift(seeds=tuple(range(30)), sim_options={"control": "velocity"})
    assert creeping["drifting"] > 0 and creeping["drifting"] == len(creeping["drifting_seeds"])
    assert all(0 <= s < 30 for s in creeping["drifting_seeds"])
    assert creeping["max_speed_rad_s"] > held["max_speed_rad_s"]


def test_policy_benchmark_reports_decision_times():
    from scp_baseline.benchmark import policy_benchmark

    result = policy_benchmark(episodes=1, seed_start=100_003)
    assert result["episodes"] == 1 and 0.0 <= result["success_rate"] <= 1.0
    assert result["decision_ms_median"] <= result["decision_ms_p95"] <= result["decision_ms_max"]
    # The episode's first decision is its first plan, the slowest; replans come every 5 steps.
    first, replans = result["first_plan_ms"], result["replan_ms"]
    assert first["count"] == 1 and first["median"] == first["max"] <= result["decision_ms_max"]
    assert replans["count"] >= result["steps_mean"] // 5 - 2 and replans["p95"] <= replans["max"]


def test_decision_log_records_every_decision_by_stage():
    import gymnasium as gym

    from nao_reach_env.evaluation import run_episode
    from scp_baseline import SCPPolicy, Stage
    from scp_baseline.benchmark import DecisionLog

    env = gym.make("NaoReachBox-v0")
    log = DecisionLog(SCPPolicy(env))
    metrics = [run_episode(env, log, seed=s)[0] for s in (100_001, 100_003)]
    env.close()
    assert [len(e) for e in log.episodes] == [m.steps for m in metrics]
    assert all(e[0][0] == Stage.PLAN.value for e in log.episodes)
    assert {stage for e in log.episodes for stage, _ in e} <= {s.value for s in Stage}
    # Timed inside the policy, within run_episode's own timing of the same call.
    assert np.all(log.first_plan_ms() <= np.array([m.decision_ms[0] for m in metrics]))
