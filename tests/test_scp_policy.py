"""The SCP planner as a policy: reaching, the safety fallback, replanning, batches, SB3, demos."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import nao_reach_env  # noqa: F401
from nao_reach_env.dataset import load_dataset, record_episodes, save_dataset
from nao_reach_env.evaluation import run_episode
from nao_reach_env.kinematics import hand_position
from nao_reach_env.reference_policies import JointSpaceLinePolicy
from nao_reach_env.robot_spec import MAX_SPEED_RAD_S
from scp_baseline import PlannerSettings, SCPPolicy, SCPPolicyConfig

# A start and goal with a box across the straight joint-space path between them.
Q0 = np.array([0.3, -0.3, 0.2, 0.5])
Q1 = np.array([-0.4, -0.8, 0.6, 1.0])


def _blocking_box() -> dict:
    mid = hand_position(0.5 * (Q0 + Q1))
    return {"center": list(mid), "half_extents": [0.02, 0.02, 0.02]}


@pytest.mark.parametrize("seed", [100_003, 100_009])
def test_policy_goes_round_the_box_the_straight_line_hits(seed):
    """On seeded scenarios (a box across the straight joint-space path) the line collides; SCP does not."""
    env = gym.make("NaoReachBox-v0")
    line, _ = run_episode(env, JointSpaceLinePolicy(), seed=seed)
    assert line.collision  # avoidance is needed
    metrics, _ = run_episode(env, SCPPolicy(env), seed=seed)
    env.close()
    assert metrics.success and not metrics.collision, metrics
    assert max(metrics.decision_ms) > 10 * np.median(metrics.decision_ms)  # planning once, then tracking


def test_safety_fallback_holds_still_when_the_planner_fails():
    """With one iteration allowed the planner cannot clear the box from the straight line or the
    face hints (no via or RRT-Connect paths, which would start it clear): the policy must not move."""
    env = gym.make("NaoReachBox-v0")
    one = PlannerSettings(model="first_order", max_iterations=1)
    policy = SCPPolicy(env, SCPPolicyConfig(settings=one, replan_settings=one, max_ik_solutions=1, roadmap_nodes=0,
                                             via_plans=0, rrt_samples=0))
    obs, _ = env.reset(options={"start": Q0, "goal": hand_position(Q1), "obstacles": [_blocking_box()]})
    state = None
    for k in range(30):
        action, state = policy.predict(obs, state, episode_start=np.array([k == 0]))
        assert np.all(action == 0.0)
        obs, _, term, _, info = env.step(action)
        assert not info["collision"]
    assert state[0].holding and "holding still" in state[0].reason
    np.testing.assert_allclose(obs["observation"][:4], Q0, atol=2e-3)
    env.close()


def _moving_box_episode(box: dict, motion: dict, steps: int) -> tuple[list[str], dict, object]:
    env = gym.make("NaoReachMovingBox-v0")
    policy = SCPPolicy(env)
    obs, _ = env.reset(options={"start": Q0, "goal": hand_position(Q1), "obstacles": [box], "motion": [motion]})
    state, reasons = None, []
    for k in range(steps):
        action, state = policy.predict(obs, state, episode_start=np.array([k == 0]))
        reasons.append(state[0].reason)
        obs, _, term, trunc, info = env.step(action)
        assert not info["collision"], (k, reasons[-5:])
        if term or trunc:
            break
    env.close()
    return reasons, info, state[0]


def test_a_box_that_moves_clear_of_the_plan_does_not_force_a_replan():
    box = {"center": [0.02, -0.3, -0.2], "half_extents": [0.02, 0.02, 0.02]}
    reasons, info, state = _moving_box_episode(box, {"velocity_m_s": [0.0, 0.0, 0.05], "amplitude_m": 0.02}, 40)
    assert "box moved; the plan is still clear" in reasons
    assert info["is_success"]
    assert any(r.startswith("replanned") for r in reasons)  # the scheduled receding-horizon replans still happen


def test_a_moved_box_is_checked_against_the_next_knots_and_the_whole_plan_at_the_replan():
    """Unit test of the moved-box branch: a box moved clear of the plan's next knots keeps the
    plan (and the boxes the whole plan was checked against); one moved onto them forces a
    replan, which adopts the new boxes."""
    env = gym.make("NaoReachMovingBox-v0")
    far = {"center": [0.02, -0.3, -0.2], "half_extents": [0.02, 0.02, 0.02]}
    obs, _ = env.reset(options={"start": Q0, "goal": hand_position(Q1), "obstacles": [far],
                                "motion": [{"velocity_m_s": [0.0, 0.0, 0.01], "amplitude_m": 0.01}]})
    env.close()
    # A unit test of CHECK: no fresh plan once the motion is first seen.
    policy = SCPPolicy(env, SCPPolicyConfig(replan_on_motion=False))
    _, (state,) = policy.predict(obs, None, episode_start=np.array([True]))
    assert state.reason == "planned"
    planned_for = state.boxes.copy()
    slot = slice(2 * 4 + 3, 2 * 4 + 3 + 3)  # the first box's centre in the observation
    moved_clear = {k: v.copy() for k, v in obs.items()}
    moved_clear["observation"][slot] += np.array([0.0, 0.0, -0.01], dtype=np.float32)  # further away
    _, (state,) = policy.predict(moved_clear, (state,))
    assert state.reason == "box moved; the plan is still clear"
    np.testing.assert_array_equal(state.boxes, planned_for)  # the whole plan was checked against these
    np.testing.assert_allclose(state.seen_boxes[0, :3], moved_clear["observation"][slot])
    onto = {k: v.copy() for k, v in obs.items()}
    onto["observation"][slot] = hand_position(state.plan_rad[state.index + 4]).astype(np.float32)
    state.last_boxes = policy._parse(onto["observation"])[1]  # it came to rest there (no motion to predict)
    _, (state,) = policy.predict(onto, (state,))
    # The box now sits on the plan: the policy replans (here the window replan fails and the
    # rest of the plan is unsafe, so it goes back the way it came) and adopts the new boxes.
    assert state.reason.startswith(("replanned", "replan failed")), state.reason
    assert "last plan unsafe" in state.reason or "(box moved)" in state.reason, state.reason
    np.testing.assert_allclose(state.boxes[0, :3], onto["observation"][slot])
    assert state.seen_boxes is None
    with pytest.raises(ValueError, match="replan_knots=15 must be >= replan_every=20"):
        SCPPolicyConfig(replan_every=20)


def test_a_box_that_moves_into_the_plan_makes_the_policy_react():
    """A box moving across the arm's path (from 7 cm beside its middle): the planned motion
    becomes unsafe, and the policy replans, retreats or keeps a plan that is still safe."""
    mid = hand_position(0.5 * (Q0 + Q1))
    box = {"center": list(mid + [0.07, 0.0, 0.0]), "half_extents": [0.02, 0.02, 0.02]}
    reasons, info, state = _moving_box_episode(box, {"velocity_m_s": [-0.08, 0.0, 0.0], "amplitude_m": 0.035}, 100)
    assert any("last plan unsafe" in r or "(box moved)" in r for r in reasons), sorted(set(reasons))
    assert info["is_success"]


def test_batched_observations_and_sb3_evaluate_policy():
    from stable_baselines3.common.evaluation import evaluate_policy
    from stable_baselines3.common.vec_env import DummyVecEnv

    venv = DummyVecEnv([lambda: gym.make("NaoReachBox-v0") for _ in range(2)])
    venv.seed(100_003)
    policy = SCPPolicy(venv)
    obs = venv.reset()
    actions, states = policy.predict(obs, None, np.array([True, True]))
    assert actions.shape == (2, 4) and len(states) == 2 and np.all(np.abs(actions) <= 1)
    rewards, lengths = evaluate_policy(policy, venv, n_eval_episodes=2, return_episode_rewards=True)
    assert len(rewards) == 2 and all(1 <= n <= 100 for n in lengths)
    venv.close()


def test_policy_config_rejects_bad_values():
    with pytest.raises(ValueError, match="n_knots"):
        SCPPolicyConfig(n_knots=1)
    with pytest.raises(ValueError, match="planned_speed_fraction"):
        SCPPolicyConfig(planned_speed_fraction=1.5)
    with pytest.raises(ValueError, match="replan_every"):
        SCPPolicyConfig(replan_every=0)


def test_demo_dataset_round_trip(tmp_path):
    env = gym.make("NaoReachBox-v0")
    data = record_episodes(env, JointSpaceLinePolicy(), seeds=[3, 4], env_id="NaoReachBox-v0", policy_name="line")
    env.close()
    assert data.n_episodes == 2 and len(data) == data.arrays["observation"].shape[0]
    ends = data.arrays["terminated"] | data.arrays["truncated"]
    assert ends.sum() == 2 and ends[-1]
    # Each next observation is the following row's observation within an episode.
    same = data.arrays["episode"][1:] == data.arrays["episode"][:-1]
    np.testing.assert_array_equal(data.arrays["next_observation"][:-1][same], data.arrays["observation"][1:][same])
    path = save_dataset(tmp_path / "demos.npz", data)
    back = load_dataset(path)
    assert back.metadata == data.metadata
    for key, value in data.arrays.items():
        np.testing.assert_array_equal(back.arrays[key], value)
    (tmp_path / "bad.npz").write_bytes(b"not a zip file")
    with pytest.raises(ValueError, match="bad.npz"):
        load_dataset(tmp_path / "bad.npz")
    np.savez(tmp_path / "partial.npz", action=np.zeros((2, 4), np.float32))
    with pytest.raises(ValueError, match="metadata"):
        load_dataset(tmp_path / "partial.npz")


def test_window_replan_keeps_the_rest_of_the_plan_and_its_timing():
    """A receding-horizon replan re-optimises the next replan_knots knots from the shifted plan:
    it starts at the arm, ends on a knot of the previous plan, keeps the rest of it unchanged and
    keeps its pace (the arm does not slow down at each replan).

    Checked on every scenario of the first ten policy-run seeds whose fifth-step replan succeeds
    (which ones do depends on the float kernels of the CPU); at least three must.
    """
    env = gym.make("NaoReachBox-v0")
    policy = SCPPolicy(env)
    W = policy.config.replan_knots
    strays = []
    for seed in range(100_000, 100_010):
        obs, _ = env.reset(seed=seed)
        action, state = policy.predict(obs)
        old = state[0].plan_rad
        if old is None:
            continue
        old = old.copy()
        for _ in range(5):
            obs, _, terminated, truncated, _ = env.step(action)
            if terminated or truncated:
                break
            action, state = policy.predict(obs, state)
        st = state[0]
        if st.reason != "replanned" or st.index != 1:
            continue
        new = st.plan_rad
        np.testing.assert_allclose(new[0], obs["observation"][:4], atol=1e-6)  # starts where the arm was
        # The window ends on a knot of the previous plan, at most a few knots (the arm's lag) short
        # of W ahead, and beyond it the previous plan is kept as it was.
        tail = len(new) - (W + 1)
        assert tail > 0
        np.testing.assert_allclose(new[W + 1:], old[len(old) - tail:], atol=1e-12)
        end = len(old) - tail - 1
        np.testing.assert_allclose(new[W], old[end], atol=1e-9)
        assert 5 + W - 3 <= end <= 5 + W
        assert np.all(np.abs(np.diff(new, axis=0)) <= st.max_step_rad + 1e-6)  # the plan's own step limit
        strays.append(float(np.abs(new[1:W + 1] - old[6:6 + W]).max()))
    env.close()
    assert len(strays) >= 3, f"only {len(strays)} of 10 scenarios replanned at the fifth step"
    # Within the window the plan stays near the shifted previous plan: on the ten seeds the
    # largest deviation was 0.05-0.35 rad (median 0.14), where the window bends round a box.
    assert np.median(strays) < 0.2, strays


def test_single_threaded_blas_restores_the_thread_count():
    from scp_baseline import blas

    if blas._API is None:  # numpy without its bundled OpenBLAS: the context does nothing
        with blas.single_threaded():
            pass
        return
    get, set_ = blas._API
    before = get()
    with blas.single_threaded():
        assert get() == 1
    assert get() == before


def test_paper_scenario_is_solved_without_collision():
    """Its final configuration keeps the forearm 1.5 cm from the box: only the tight tier of
    margins (5 mm) plans it; the 1.5 cm and 1 cm tiers cannot."""
    env = gym.make("NaoReachBox-v0")
    policy = SCPPolicy(env)
    metrics, _ = run_episode(env, policy, options={"scenario": "paper"})
    env.close()
    assert metrics.success and not metrics.collision, metrics


def test_a_move_too_long_for_the_horizon_at_the_planned_speed_is_planned_faster():
    """Scenario 100,007 moves the shoulder pitch by 3.8 rad: at 35 % of the speed limit that takes
    more than the 50-knot horizon, so the plan used to end short of the target and the policy held
    still; the plan's step limit is now raised so that the move fits."""
    env = gym.make("NaoReachBox-v0")
    policy = SCPPolicy(env)
    obs, _ = env.reset(seed=100_007)
    _, state = policy.predict(obs)
    st = state[0]
    assert not st.holding, st.reason
    assert np.all(st.max_step_rad > policy.max_step_rad)
    assert np.all(st.max_step_rad <= policy.config.max_planned_speed_fraction * MAX_SPEED_RAD_S
                  * policy.control_dt_s + 1e-12)
    metrics, _ = run_episode(env, SCPPolicy(env), seed=100_007)
    env.close()
    assert metrics.success and not metrics.collision, metrics


def test_a_first_plan_on_coarse_knots_is_followed_one_knot_per_step():
    """A first plan is optimised with a knot every ``first_plan_knot_steps`` control steps, then
    followed one knot per step, linearly between them, within the plan's step limits."""
    env = gym.make("NaoReachBox-v0")
    obs, _ = env.reset(seed=100_001)
    for k in (1, 2, 3):
        policy = SCPPolicy(env, SCPPolicyConfig(first_plan_knot_steps=k))
        _, state = policy.predict(obs)
        st = state[0]
        plan = st.plan_rad
        assert plan is not None, st.reason
        T = (len(plan) - 1) // k  # knots: at least the horizon's; more for a path round the box
        assert plan.shape == (1 + k * T, 4) and T >= -(-policy.config.n_knots // k)
        np.testing.assert_allclose(plan[0], obs["observation"][:4], atol=1e-9)
        assert np.all(np.abs(np.diff(plan, axis=0)) <= st.max_step_rad + 1e-9)
        knots = plan[::k]  # the optimised knots, the start first
        for j in range(1, k):
            np.testing.assert_allclose(plan[j::k][:T], knots[:-1] + j / k * np.diff(knots, axis=0), atol=1e-12)
    env.close()


def test_the_plan_check_decides_as_the_exact_capsule_clearance():
    """``SCPPolicy._safe`` decides from distance bounds (``geometry.segments_clear``); its answers
    are those of the exact clearance (``geometry.arm_box_clearance``) on seeded paths."""
    from nao_reach_env.geometry import arm_box_clearance

    env = gym.make("NaoReachBox-v0")
    policy = SCPPolicy(env)
    c = policy.config
    rng = np.random.default_rng(3)
    answers = []
    for seed in range(100_000, 100_040):
        obs, _ = env.reset(seed=seed)
        q, boxes = policy._parse(obs["observation"])
        for allowance in (0.0, 0.003, 0.01):
            q_to = q + rng.uniform(-0.8, 0.8, 4)
            full = np.vstack([q, policy._guess(q, q_to, policy.max_step_rad)])
            a = np.arange(c.check_samples) / c.check_samples
            dense = np.vstack([(full[:-1, None] * (1 - a)[:, None] + full[1:, None] * a[:, None]).reshape(-1, 4),
                               full[-1:]])
            torso = policy._torso
            clearance = arm_box_clearance(dense, np.vstack([boxes[:, :3], torso.center]),
                                          np.vstack([boxes[:, 3:], torso.half_extents]))
            exact = bool(clearance[:, -1].min() > c.collision_margin_m
                         and clearance[:, :-1].min() > c.collision_margin_m + allowance)
            answers.append(exact)
            assert policy._safe(full, boxes, allowance) == exact, (seed, allowance)
    env.close()
    assert 0 < sum(answers) < len(answers)  # both answers occur
