"""NaoReachBox-v0: registration, spaces, checkers, scenarios, bad input, physics, rendering, resources."""

from __future__ import annotations

import os
import resource

import gymnasium as gym
import numpy as np
import pybullet as p
import pytest
from gymnasium.utils.env_checker import check_env as gym_check_env
from stable_baselines3.common.env_checker import check_env as sb3_check_env

import nao_reach_env  # noqa: F401  (registers the envs)
from nao_reach_env import NaoReachEnv
from nao_reach_env.controller import SOLVER_GUARD_BAND
from nao_reach_env.ik import solve_hand_ik, solve_hand_ik_batch
from nao_reach_env.kinematics import hand_position
from nao_reach_env.robot_spec import LOWER_RAD, MAX_SPEED_RAD_S, UPPER_RAD
from nao_reach_env.scenarios import PAPER_THETA_FINAL_RAD, PAPER_THETA_INIT_RAD


@pytest.fixture
def env():
    e = gym.make("NaoReachBox-v0")
    yield e
    e.close()


def test_both_ids_make_the_env():
    for env_id in ("NaoReachBox-v0", "nao_reach_env:NaoReachBox-v0"):
        e = gym.make(env_id)
        assert isinstance(e.unwrapped, NaoReachEnv)
        assert e.spec.max_episode_steps == 100
        e.close()


def test_spaces_and_observation_layout(env):
    obs, info = env.reset(seed=3)
    assert env.action_space == gym.spaces.Box(-1.0, 1.0, (4,), np.float32)
    assert set(obs) == {"observation", "achieved_goal", "desired_goal"}
    assert obs["observation"].shape == (4 + 4 + 3 + 6,)
    scenario = env.unwrapped.scenario
    np.testing.assert_allclose(obs["observation"][:4], scenario.start_rad, atol=1e-6)
    np.testing.assert_allclose(obs["observation"][4:8], 0.0, atol=1e-6)
    np.testing.assert_allclose(obs["observation"][8:11], obs["achieved_goal"])
    np.testing.assert_allclose(obs["achieved_goal"], hand_position(np.array(scenario.start_rad)), atol=1e-6)
    np.testing.assert_allclose(obs["desired_goal"], scenario.goal_m, atol=1e-6)
    box = scenario.obstacles[0]
    np.testing.assert_allclose(obs["observation"][11:14], box.center_m, atol=1e-6)
    np.testing.assert_allclose(obs["observation"][14:17], box.half_extents_m, atol=1e-6)
    assert info["is_success"] is False and info["collision"] is False
    for _ in range(5):
        obs, *_ = env.step(env.action_space.sample())
        assert env.observation_space.contains(obs)


def test_gymnasium_and_sb3_checkers():
    # The direct instance has no spec, so gymnasium checks its rgb_array rendering but does not
    # try to open the GUI ("human" needs a display, see test_human_mode_needs_a_display).
    direct = NaoReachEnv(render_mode="rgb_array")
    gym_check_env(direct)
    direct.close()
    made = gym.make("NaoReachBox-v0")
    gym_check_env(made.unwrapped, skip_render_check=True)
    sb3_check_env(made.unwrapped)
    made.close()


def test_human_mode_needs_a_display(monkeypatch):
    monkeypatch.delenv("DISPLAY", raising=False)
    with pytest.raises(RuntimeError, match="display"):
        NaoReachEnv(render_mode="human")


def test_compute_reward_is_vectorised_and_matches_step():
    for reward_type in ("dense", "sparse"):
        e = gym.make("NaoReachBox-v0", reward_type=reward_type)
        e.reset(seed=1)
        rewards, goals, infos = [], [], []
        for _ in range(10):
            obs, r, term, trunc, info = e.step(e.action_space.sample())
            assert r == e.unwrapped.compute_reward(obs["achieved_goal"], obs["desired_goal"], info)
            rewards.append(r), goals.append((obs["achieved_goal"], obs["desired_goal"])), infos.append(info)
            if term:
                break
        ag = np.array([g[0] for g in goals])
        dg = np.array([g[1] for g in goals])
        batch = e.unwrapped.compute_reward(ag, dg, np.array(infos))
        assert batch.shape == (len(rewards),)
        np.testing.assert_allclose(batch, rewards, rtol=0, atol=1e-12)
        # Relabelled with the achieved goal: sparse reward 0 (success), dense reward minus the
        # costs only, barring collisions.
        relabelled = e.unwrapped.compute_reward(ag, ag, np.array(infos))
        penalty = e.unwrapped.collision_penalty * np.array([i["collision"] for i in infos], dtype=float)
        if reward_type == "sparse":
            np.testing.assert_array_equal(relabelled, -penalty)
        else:
            costs = np.array([i["action_cost"] for i in infos])
            np.testing.assert_allclose(relabelled, -costs - penalty, atol=1e-12)
        # Lists are accepted as well as arrays.
        assert e.unwrapped.compute_reward(list(ag[0]), list(dg[0]), infos[0]) == rewards[0]
        e.close()


def _rollout(e, seed, n=40):
    obs, _ = e.reset(seed=seed)
    rng = np.random.default_rng(11)
    trace = [obs["observation"]]
    for _ in range(n):
        obs, r, term, trunc, _ = e.step(rng.uniform(-1, 1, 4))
        trace.append(np.append(obs["observation"], r))
        if term or trunc:
            break
    return trace


def test_same_seed_same_actions_same_episode(env):
    a, b = _rollout(env, 5), _rollout(env, 5)
    other = gym.make("NaoReachBox-v0")
    c = _rollout(other, 5)
    other.close()
    assert len(a) == len(b) == len(c)
    for x, y, z in zip(a, b, c):
        np.testing.assert_array_equal(x, y)
        np.testing.assert_array_equal(x, z)
    d = _rollout(env, 6)
    assert not np.array_equal(a[0], d[0])


def test_explicit_scenario_through_options(env):
    q0 = np.array([0.3, -0.3, 0.2, 0.5])
    goal = hand_position(np.array([-0.2, -0.5, 0.1, 0.8]))
    boxes = [{"center": [0.25, -0.3, -0.2], "half_extents": [0.02, 0.03, 0.04]}]
    obs, _ = env.reset(seed=0, options={"start": q0, "goal": goal, "obstacles": boxes})
    np.testing.assert_allclose(obs["observation"][:4], q0, atol=1e-6)
    np.testing.assert_allclose(obs["desired_goal"], goal, atol=1e-6)
    np.testing.assert_allclose(obs["observation"][11:17], [0.25, -0.3, -0.2, 0.02, 0.03, 0.04], atol=1e-6)


def test_partial_options_place_boxes_across_the_given_path(env):
    from nao_reach_env.geometry import arm_box_clearance

    q0 = np.array([0.3, -0.3, 0.2, 0.5])
    q1 = np.array([-0.4, -0.8, 0.6, 1.0])
    obs, info = env.reset(seed=1, options={"start": q0, "goal": hand_position(q1)})
    scenario = env.unwrapped.scenario
    assert not info["collision"] and len(scenario.obstacles) == 1
    box = scenario.obstacles[0]
    assert arm_box_clearance(q0, box.center_m, box.half_extents_m)[0] >= 0.02
    obs, _ = env.reset(seed=1, options={"goal": hand_position(q1)})
    np.testing.assert_allclose(obs["desired_goal"], hand_position(q1), atol=1e-6)


def test_paper_scenario_option(env):
    obs, info = env.reset(options={"scenario": "paper"})
    np.testing.assert_allclose(obs["observation"][:4], PAPER_THETA_INIT_RAD, atol=1e-6)
    np.testing.assert_allclose(obs["desired_goal"], hand_position(np.array(PAPER_THETA_FINAL_RAD)), atol=1e-6)
    assert not info["collision"]


def test_fewer_boxes_than_slots_are_zero_padded():
    e = gym.make("NaoReachBox-v0", n_obstacles=2)
    obs, _ = e.reset(options={"scenario": "paper"})
    assert obs["observation"].shape == (4 + 4 + 3 + 12,)
    np.testing.assert_array_equal(obs["observation"][17:], 0.0)
    e.close()


BAD_OPTIONS = [
    ({"start": [0.0, 0.5, 0.0, 0.5]}, r"options\['start'\]\[1\]=0.5 is above RShoulderRoll"),
    ({"start": [0.0, 0.0, 0.0, 0.0]}, r"options\['start'\]\[3\]=0.0 is below RElbowRoll"),
    ({"start": [0.0, 0.0, np.nan, 0.5]}, r"options\['start'\].*NaN"),
    ({"start": [0.0, 0.0, 0.5]}, r"options\['start'\] has shape"),
    ({"start": [1.5, 0.31, 0.0, 0.1]}, r"options\['start'\].*inside the torso"),
    ({"goal": [0.5, 0.0, 0.0]}, r"options\['goal'\].*unreachable"),
    ({"goal": [0.1, np.inf, 0.0]}, r"options\['goal'\].*NaN or infinity"),
    ({"start": [1.0, 0.1, -0.4, 0.6], "obstacles": [{"center": [0.07, -0.07, -0.03], "half_extents": [0.02, 0.02, 0.02]}]},
     r"options\['obstacles'\]\[0\].*from the arm at the start configuration"),
    # 1 mm from the forearm: inside the 5 mm collision margin, a collision at once.
    ({"start": [1.0, 0.1, -0.4, 0.6], "obstacles": [{"center": [0.25, -0.02, -0.05], "half_extents": [0.02, 0.02, 0.02]}]},
     None),
    ({"start": [1.5, 0.25, 0.0, 0.1]}, r"options\['start'\].*from the torso"),
    ({"obstacles": [{"center": [0.0, 0.0, 0.05], "half_extents": [0.02, 0.02, 0.02]}]},
     r"options\['obstacles'\]\[0\].*overlaps the torso"),
    ({"obstacles": [{"center": [0.3, 0.0, 0.0], "half_extents": [0.02, 0.0, 0.02]}]},
     r"options\['obstacles'\]\[0\]\['half_extents'\].*positive"),
    ({"obstacles": [{"center": [0.3, 0.0, 0.0], "half_extents": [0.02, -0.01, 0.02]}]},
     r"options\['obstacles'\]\[0\]\['half_extents'\]"),
    ({"obstacles": [{"center": [0.3, np.nan, 0.0], "half_extents": [0.02, 0.02, 0.02]}]},
     r"options\['obstacles'\]\[0\]\['center'\].*NaN"),
    ({"obstacles": [{"centre": [0.3, 0.0, 0.0]}]}, r"options\['obstacles'\]\[0\].*keys center, half_extents"),
    ({"scenario": "hard"}, r"options\['scenario'\]='hard'"),
    ({"goal_config": [0, 0, 0, 0]}, r"unknown keys \['goal_config'\]"),
]


def _near_box_options() -> dict:
    """A box 1 mm from the arm at the paper's start (computed, so it is exactly 1 mm)."""
    from nao_reach_env.geometry import arm_box_clearance

    q = np.array([1.0, 0.1, -0.4, 0.6])
    half = np.array([0.02, 0.02, 0.02])
    hand = hand_position(q)
    direction = np.array([0.0, 0.0, -1.0])  # below the hand
    for shift in np.linspace(0.02, 0.2, 2000):
        center = hand + shift * direction
        if arm_box_clearance(q, center, half)[0] >= 0.001:
            return {"start": q, "obstacles": [{"center": center, "half_extents": half}]}
    raise AssertionError("no placement found")


BAD_OPTIONS = [(o, m) if m is not None else (_near_box_options(), r"within the collision margin") for o, m in BAD_OPTIONS]


@pytest.mark.parametrize("options, message", BAD_OPTIONS)
def test_bad_reset_options_are_rejected_and_env_stays_usable(env, options, message):
    obs0, _ = env.reset(seed=2)
    obs1, *_ = env.step(np.zeros(4))
    with pytest.raises(ValueError, match=message):
        env.reset(options=options)
    # The running episode is untouched and the env keeps working.
    obs2, *_ = env.step(np.zeros(4))
    np.testing.assert_allclose(obs2["desired_goal"], obs0["desired_goal"])
    # The random stream is untouched: the next unseeded reset is the one a fresh env makes.
    twin = gym.make("NaoReachBox-v0")
    twin.reset(seed=2)
    twin.step(np.zeros(4))
    twin.step(np.zeros(4))
    nxt, _ = env.reset()
    expected, _ = twin.reset()
    np.testing.assert_array_equal(nxt["observation"], expected["observation"])
    twin.close()
    obs3, _ = env.reset(seed=2)
    np.testing.assert_array_equal(obs3["observation"], obs0["observation"])


@pytest.mark.parametrize("action, message", [
    (np.zeros(3), r"action has shape \(3,\)"),
    (np.zeros((1, 4)), r"action has shape \(1, 4\)"),
    (np.array([0.0, np.nan, 0.0, 0.0]), "NaN or infinity"),
    (np.array([0.0, 0.0, np.inf, 0.0]), "NaN or infinity"),
    ("fast", "not numeric"),
])
def test_bad_actions_are_rejected_and_env_stays_usable(env, action, message):
    env.reset(seed=4)
    with pytest.raises(ValueError, match=message):
        env.step(action)
    obs, *_ = env.step(np.zeros(4))
    assert env.observation_space.contains(obs)


def test_out_of_range_actions_are_clipped():
    a, b = gym.make("NaoReachBox-v0"), gym.make("NaoReachBox-v0")
    a.reset(seed=8), b.reset(seed=8)
    for _ in range(5):
        oa, *_ = a.step(np.array([5.0, -7.0, 1.0, -1.0]))
        ob, *_ = b.step(np.array([1.0, -1.0, 1.0, -1.0]))
        np.testing.assert_array_equal(oa["observation"], ob["observation"])
    a.close(), b.close()


@pytest.mark.parametrize("speed_fraction", [1.0, 0.5])
def test_speed_and_position_limits_under_bang_bang_actions(speed_fraction):
    """Whatever the policy sends, the motor commands respect the limits exactly; the arm nearly so.

    The arm is simulated with torque-limited motors: under adversarial bang-bang commands the
    reaction of one joint on another can drag a joint slightly past its command, and PyBullet's
    joint-limit constraint is stiff but not rigid. Over 100,000 such steps the worst measured
    speed was 1.012 x the limit and the deepest excursion 0.0034 rad (README, "Limits"); the
    bounds below leave room for that and nothing more.
    """
    e = gym.make("NaoReachBox-v0", speed_fraction=speed_fraction, terminate_on_collision=False)
    limit = speed_fraction * MAX_SPEED_RAD_S
    rng = np.random.default_rng(0)
    e.reset(seed=0)
    worst_speed, worst_excursion = 0.0, -np.inf
    for k in range(3000):
        action = np.sign(rng.uniform(-1, 1, 4)) * 3.0 if (k // 20) % 2 else rng.uniform(-1, 1, 4)
        obs, _, _, _, info = e.step(action)
        command = np.asarray(e.unwrapped.command_rad_s)
        assert np.all(np.abs(command) <= SOLVER_GUARD_BAND * limit + 1e-12)
        q, qd = obs["observation"][:4].astype(float), obs["observation"][4:8].astype(float)
        if not info["collision"]:  # an impact is not the motors' doing
            worst_speed = max(worst_speed, float(np.max(np.abs(qd) / limit)))
            worst_excursion = max(worst_excursion, float(np.max(np.maximum(q - UPPER_RAD, LOWER_RAD - q))))
        if k % 100 == 99:
            e.reset()
    e.close()
    assert worst_speed <= 1.02, worst_speed
    assert worst_excursion <= 0.01, worst_excursion


def test_batched_ik_gives_each_target_what_it_gets_alone():
    rng = np.random.default_rng(7)
    q = LOWER_RAD + rng.random((40, 4)) * (UPPER_RAD - LOWER_RAD)
    # Reachable targets, and targets up to a few centimetres off the arm's reach.
    targets = hand_position(q) + rng.normal(0.0, 0.03, (40, 3)) * (rng.random((40, 1)) < 0.5)
    seeds = LOWER_RAD + rng.random((3, 4)) * (UPPER_RAD - LOWER_RAD)
    q_batch, err_batch = solve_hand_ik_batch(targets, seeds, iterations=40)
    for i, target in enumerate(targets):
        q_one, err_one = solve_hand_ik(target, seeds=seeds, iterations=40)
        assert np.array_equal(q_batch[i], q_one) and err_batch[i] == err_one, i
    assert (err_batch < 1e-6).sum() >= 15 and (err_batch > 1e-3).sum() >= 5  # both kinds were there
    assert solve_hand_ik_batch(np.zeros((0, 3)), seeds)[0].shape == (0, 4)


def _ik(target):
    q, err = solve_hand_ik(np.asarray(target))
    assert err < 1e-6
    return q


def test_collision_with_a_box_ends_the_episode_with_a_penalty():
    e = gym.make("NaoReachBox-v0")
    q0 = np.array([0.0, -0.3, 0.0, 0.3])
    hand = hand_position(q0)
    # A box 4 cm below the hand: pitching the shoulder down (+q0) drives the hand into it.
    box = {"center": [hand[0], hand[1], hand[2] - 0.08], "half_extents": [0.05, 0.05, 0.02]}
    e.reset(options={"start": q0, "goal": hand_position(np.array([0.0, -0.8, 0.0, 0.3])), "obstacles": [box]})
    for _ in range(60):
        obs, r, term, trunc, info = e.step(np.array([1.0, 0.0, 0.0, 0.0]))
        if term:
            break
    assert term and info["collision"] and not info["is_success"]
    assert any(pair.endswith("-box0") for pair in info["collision_pairs"])
    assert r <= -e.unwrapped.collision_penalty
    e.close()


def test_collision_with_the_torso_is_reported():
    e = gym.make("NaoReachBox-v0", terminate_on_collision=False)
    # Arm hanging down, then rolled inwards (+RShoulderRoll) into the torso.
    e.reset(options={"start": [1.5, -0.2, 0.0, 0.1], "goal": hand_position(np.array([1.0, -0.6, 0.0, 0.3])),
                     "obstacles": [{"center": [0.25, -0.3, 0.25], "half_extents": [0.02, 0.02, 0.02]}]})
    seen = False
    for _ in range(40):
        _, _, term, _, info = e.step(np.array([0.0, 1.0, 0.0, 0.0]))
        seen |= info["collision"] and any(pair.endswith("-torso") for pair in info["collision_pairs"])
    assert seen and not term
    e.close()


def test_reaching_the_target_succeeds_and_terminates():
    e = gym.make("NaoReachBox-v0")
    q0 = np.array([0.2, -0.4, 0.3, 0.6])
    goal = hand_position(q0 + np.array([0.0, 0.0, 0.0, 0.3]))  # an elbow move of 3.4 cm
    e.reset(options={"start": q0, "goal": goal,
                     "obstacles": [{"center": [0.0, -0.35, -0.25], "half_extents": [0.02, 0.02, 0.02]}]})
    obs, r, term, trunc, info = e.step(np.zeros(4))
    assert not term and info["distance_m"] >= 0.03
    for _ in range(60):
        obs, r, term, trunc, info = e.step(np.array([0.0, 0.0, 0.0, 0.1]))
        if term:
            break
    assert term and info["is_success"] and not info["collision"]
    assert info["distance_m"] < e.unwrapped.success_threshold_m
    e.close()


def test_time_limit_truncates_at_100_steps():
    e = gym.make("NaoReachBox-v0")
    e.reset(seed=12)
    for k in range(100):
        _, _, term, trunc, _ = e.step(np.zeros(4))
        assert not term
    assert trunc
    e.close()


def test_rgb_array_rendering_is_headless_and_frames_the_scene():
    e = gym.make("NaoReachBox-v0", render_mode="rgb_array")
    e.reset(options={"scenario": "paper"})
    frame = e.render()
    assert frame.shape == (360, 480, 3) and frame.dtype == np.uint8
    pixels = frame.reshape(-1, 3).astype(int)
    red = (pixels[:, 0] > 150) & (pixels[:, 1] < 110) & (pixels[:, 2] < 110)  # the box
    green = (pixels[:, 1] > 130) & (pixels[:, 0] < 100) & (pixels[:, 2] < 120)  # the target
    assert red.mean() > 0.003 and green.sum() > 20
    e.close()


def _rss_mb() -> float:
    with open("/proc/self/statm") as f:
        return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE") / 1e6


def test_close_releases_the_client_and_200_envs_leak_nothing():
    e = gym.make("NaoReachBox-v0")
    client = e.unwrapped.sim.client
    e.close()
    assert not p.isConnected(physicsClientId=client)
    e.close()  # idempotent
    for _ in range(20):  # warm up allocators
        gym.make("NaoReachBox-v0").close()
    before = _rss_mb()
    clients = []
    for _ in range(200):
        e = gym.make("NaoReachBox-v0")
        e.reset(seed=0)
        clients.append(e.unwrapped.sim.client)
        e.close()
    after = _rss_mb()
    assert not any(p.isConnected(physicsClientId=c) for c in clients)
    # One open env costs several MB; 200 leaked envs would cost hundreds.
    assert after - before < 20.0, (before, after)
    assert resource.getrlimit(resource.RLIMIT_NOFILE)  # sanity: the process is still healthy


def test_async_vector_env_and_sb3_subproc():
    from stable_baselines3.common.env_util import make_vec_env
    from stable_baselines3.common.vec_env import SubprocVecEnv

    venv = gym.make_vec("NaoReachBox-v0", num_envs=2, vectorization_mode="async")
    obs, _ = venv.reset(seed=[1, 2])
    assert obs["observation"].shape == (2, 17)
    for _ in range(5):
        obs, r, term, trunc, info = venv.step(venv.action_space.sample())
    assert r.shape == (2,)
    venv.close()
    # SB3 starts its workers with forkserver: the module-qualified id imports the package there.
    sb3 = make_vec_env("nao_reach_env:NaoReachBox-v0", n_envs=2, seed=0, vec_env_cls=SubprocVecEnv)
    obs = sb3.reset()
    for _ in range(5):
        obs, r, done, infos = sb3.step(np.zeros((2, 4)))
    assert obs["desired_goal"].shape == (2, 3) and len(infos) == 2
    sb3.close()


def test_her_replay_buffer_trains_on_the_env():
    from stable_baselines3 import SAC, HerReplayBuffer

    e = gym.make("NaoReachBox-v0", reward_type="sparse")
    model = SAC("MultiInputPolicy", e, replay_buffer_class=HerReplayBuffer,
                replay_buffer_kwargs={"n_sampled_goal": 4, "goal_selection_strategy": "future"},
                learning_starts=100, batch_size=64, policy_kwargs={"net_arch": [32, 32]}, seed=0)
    model.learn(250)
    sample = model.replay_buffer.sample(32)
    assert sample.rewards.shape == (32, 1)
    # Relabelled rewards are computed by the env's compute_reward: 0 or -1, minus the collision penalty.
    allowed = {0.0, -1.0, -e.unwrapped.collision_penalty, -1.0 - e.unwrapped.collision_penalty}
    assert set(np.unique(sample.rewards.numpy()).tolist()) <= allowed
    e.close()


def test_box_shapes_are_bounded_by_rebuilding_the_world(monkeypatch):
    """PyBullet keeps every collision shape a body used; the scene is rebuilt before they pile up."""
    import nao_reach_env.simulation as simulation

    monkeypatch.setattr(simulation, "_MAX_SHAPES", 20)
    e = gym.make("NaoReachBox-v0").unwrapped
    for seed in range(60):
        e.reset(seed=seed)
        assert e.sim._shapes_created <= 20
        assert p.getNumBodies(physicsClientId=e.sim.client) == 3  # arm, target marker, one box
    obs, _ = e.reset(seed=5)
    trace = [e.step(np.full(4, 0.3))[0]["observation"] for _ in range(5)]
    fresh = gym.make("NaoReachBox-v0").unwrapped
    obs_fresh, _ = fresh.reset(seed=5)
    np.testing.assert_array_equal(obs["observation"], obs_fresh["observation"])
    for a in trace:
        np.testing.assert_array_equal(a, fresh.step(np.full(4, 0.3))[0]["observation"])
    e.close(), fresh.close()
