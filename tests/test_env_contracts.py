"""The env's contracts: bit-identical rewards, real observation bounds, refusal of bad input, the spec, packaging."""

from __future__ import annotations

import inspect
import math
import re
import subprocess
import sys
from pathlib import Path

import gymnasium as gym
import numpy as np
import pybullet
import pytest
from stable_baselines3.common.env_checker import check_env as sb3_check_env

import nao_reach_env  # noqa: F401  (registers the envs)
from nao_reach_env import NaoReachEnv, NaoReachMovingEnv
from nao_reach_env.env import DEFAULT_EPISODE_STEPS, JOINT_LIMIT_EXCURSION_RAD, JOINT_SPEED_BOUND_RAD_S
from nao_reach_env.features import ArmFeatures, arm_features, feature_size
from nao_reach_env.observation import MAX_BOX_HALF_EXTENT_M, WORKSPACE_HIGH_M, WORKSPACE_LOW_M, ObservationLayout
from nao_reach_env.reference_policies import JointSpaceLinePolicy, RandomPolicy
from nao_reach_env.robot_spec import LOWER_RAD, N_JOINTS, UPPER_RAD

try:
    import tomllib
except ModuleNotFoundError:  # Python 3.10
    import tomli as tomllib

ROOT = Path(__file__).resolve().parents[1]


# ---------------------------------------------------------------------- the reward
def _random_transitions(rng: np.random.Generator, n: int, dtype) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Goal pairs around the success threshold and infos like step's."""
    achieved = rng.uniform(WORKSPACE_LOW_M, WORKSPACE_HIGH_M, size=(n, 3)).astype(dtype)
    desired = (achieved + rng.normal(scale=0.02, size=(n, 3))).astype(dtype)
    infos = np.array([{"collision": bool(rng.uniform() < 0.2), "action_cost": float(rng.uniform(0.0, 0.01)),
                       "proximity_cost": float(rng.uniform(0.0, 0.3)) * (rng.uniform() < 0.5),
                       "is_success": False, "distance_m": 0.0, "collision_pairs": []} for _ in range(n)])
    return achieved, desired, infos


def test_the_test_pairs_tell_math_dist_from_numpy_norm():
    """The pairs below are ones where the two old code paths disagreed in the last bit."""
    achieved, desired, _ = _random_transitions(np.random.default_rng(0), 2000, np.float32)
    a, d = achieved.astype(np.float64), desired.astype(np.float64)
    norms = np.linalg.norm(a - d, axis=-1)
    dists = np.array([math.dist(x.tolist(), y.tolist()) for x, y in zip(a, d)])
    assert (norms != dists).sum() >= 5


@pytest.mark.parametrize("kwargs", [
    {},
    {"reward_type": "sparse"},
    {"success_bonus": 1.5, "proximity_penalty": 0.3},
    {"reward_type": "sparse", "proximity_penalty": 0.3, "collision_penalty": 5.0},
])
def test_one_transition_and_batch_rewards_are_bit_identical(kwargs):
    env = NaoReachEnv(**kwargs)
    rng = np.random.default_rng(1)
    for dtype in (np.float32, np.float64):
        achieved, desired, infos = _random_transitions(rng, 3000, dtype)
        singles = np.array([env.compute_reward(a, d, i) for a, d, i in zip(achieved, desired, infos)])
        assert all(type(env.compute_reward(a, d, i)) is float for a, d, i in zip(achieved[:5], desired[:5], infos[:5]))
        batch = env.compute_reward(achieved, desired, infos)
        assert batch.shape == (3000,) and batch.dtype == np.float64
        np.testing.assert_array_equal(batch.view(np.int64), singles.view(np.int64))  # bit for bit
        # A list of dicts, a (n_envs, batch) layout, and one dict shared by the batch.
        np.testing.assert_array_equal(env.compute_reward(achieved, desired, list(infos)).view(np.int64),
                                      singles.view(np.int64))
        grid = env.compute_reward(achieved.reshape(1500, 2, 3), desired.reshape(1500, 2, 3), infos.reshape(1500, 2))
        np.testing.assert_array_equal(grid.ravel().view(np.int64), singles.view(np.int64))
        shared = env.compute_reward(achieved, desired, infos[0])
        one_info = np.array([env.compute_reward(a, d, infos[0]) for a, d in zip(achieved, desired)])
        np.testing.assert_array_equal(shared.view(np.int64), one_info.view(np.int64))
        # NumPy numbers in some infos (the entry-by-entry path) give the same rewards.
        mixed = infos.copy()
        mixed[::7] = [{**i, "collision": np.bool_(i["collision"]), "action_cost": np.float64(i["action_cost"])}
                      for i in infos[::7]]
        np.testing.assert_array_equal(env.compute_reward(achieved, desired, mixed).view(np.int64),
                                      singles.view(np.int64))
        # Lists of floats are goals too.
        assert env.compute_reward(achieved[0].tolist(), desired[0].tolist(), infos[0]) == singles[0]
    env.close()


def test_step_reward_is_compute_reward_bit_for_bit():
    for kwargs in ({}, {"reward_type": "sparse"}, {"success_bonus": 1.0, "proximity_penalty": 0.5}):
        env = gym.make("NaoReachBox-v0", terminate_on_collision=False, **kwargs)
        rng = np.random.default_rng(2)
        rewards, achieved, desired, infos = [], [], [], []
        env.reset(seed=3)
        for k in range(300):
            obs, reward, term, trunc, info = env.step(rng.uniform(-1, 1, 4))
            assert type(reward) is float
            assert reward == env.unwrapped.compute_reward(obs["achieved_goal"], obs["desired_goal"], info)
            rewards.append(reward), achieved.append(obs["achieved_goal"]), desired.append(obs["desired_goal"])
            infos.append(info)
            if term or trunc:
                env.reset()
        batch = env.unwrapped.compute_reward(np.array(achieved), np.array(desired), np.array(infos))
        np.testing.assert_array_equal(batch.view(np.int64), np.array(rewards).view(np.int64))
        env.close()


@pytest.mark.parametrize("cls, kwargs", [(NaoReachEnv, {}), (NaoReachEnv, {"reward_type": "sparse"}),
                                         (NaoReachMovingEnv, {})])
def test_sb3_check_env_passes_on_100_seeds(cls, kwargs):
    env = cls(**kwargs)
    for seed in range(100):
        env.reset(seed=seed)
        sb3_check_env(env, warn=False)
    env.close()


# ---------------------------------------------------------------------- the observation space
def test_observation_space_is_built_from_the_workspace_and_the_joint_limits():
    env = NaoReachEnv(n_obstacles=3)
    space = env.observation_space
    layout = ObservationLayout(3)
    assert space["observation"].shape == (layout.size,) and space["observation"].dtype == np.float32
    low, high = layout.unpack(space["observation"].low), layout.unpack(space["observation"].high)
    np.testing.assert_array_equal(low.q_rad, (LOWER_RAD - JOINT_LIMIT_EXCURSION_RAD).astype(np.float32))
    np.testing.assert_array_equal(high.q_rad, (UPPER_RAD + JOINT_LIMIT_EXCURSION_RAD).astype(np.float32))
    np.testing.assert_array_equal(low.qd_rad_s, -JOINT_SPEED_BOUND_RAD_S)
    np.testing.assert_array_equal(high.qd_rad_s, JOINT_SPEED_BOUND_RAD_S)
    for part in (low.hand_m, low.box_block[:, :3], space["achieved_goal"].low, space["desired_goal"].low):
        np.testing.assert_array_equal(part, np.broadcast_to(np.float32(WORKSPACE_LOW_M), np.shape(part)))
    for part in (high.hand_m, high.box_block[:, :3], space["achieved_goal"].high, space["desired_goal"].high):
        np.testing.assert_array_equal(part, np.broadcast_to(np.float32(WORKSPACE_HIGH_M), np.shape(part)))
    np.testing.assert_array_equal(low.box_block[:, 3:], 0.0)
    np.testing.assert_array_equal(high.box_block[:, 3:], np.float32(MAX_BOX_HALF_EXTENT_M))
    assert JOINT_LIMIT_EXCURSION_RAD < 1.0 and JOINT_SPEED_BOUND_RAD_S <= 100.0
    env.close()


def test_pybullet_clamps_joint_speeds_at_the_declared_bound():
    """The speed bound is PyBullet's joint speed clamp: a joint set spinning at 300 rad/s is slowed to it."""
    env = NaoReachEnv(terminate_on_collision=False)
    env.reset(seed=0)
    sim = env.sim
    q, _ = sim.joint_state()
    for i, qi in enumerate(q):
        pybullet.resetJointState(sim.robot, i, qi, 300.0 * (-1) ** i, physicsClientId=sim.client)
    obs, *_ = env.step(np.zeros(N_JOINTS))
    qd = ObservationLayout(1).unpack(obs["observation"]).qd_rad_s
    assert np.abs(qd).max() <= JOINT_SPEED_BOUND_RAD_S
    assert np.abs(qd).max() > 20.0  # the clamp, not the motors, bounded the first step
    assert env.observation_space.contains(obs)
    env.close()


@pytest.mark.parametrize("env_id, terminate", [
    ("NaoReachBox-v0", True), ("NaoReachBox-v0", False),
    ("NaoReachMovingBox-v0", True), ("NaoReachMovingBox-v0", False),
])
def test_every_observation_is_in_the_space(env_id, terminate):
    env = gym.make(env_id, terminate_on_collision=terminate, n_obstacles=2)
    rng = np.random.default_rng([len(env_id), int(terminate)])
    space = env.observation_space
    obs, _ = env.reset(seed=int(rng.integers(2**31)))
    assert space.contains(obs)
    for k in range(2500):
        # Random actions, then bang-bang ones held for 20 steps: into the boxes and the torso.
        action = rng.uniform(-1, 1, 4) if (k // 20) % 2 else np.sign(rng.uniform(-1, 1, 4))
        obs, _, term, trunc, _ = env.step(action)
        assert space.contains(obs), (k, obs)
        if term or trunc:
            obs, _ = env.reset(seed=int(rng.integers(2**31)) if k % 3 == 0 else None)
            assert space.contains(obs)
    env.close()


def test_arm_features_stay_in_the_wrapper_space():
    env = ArmFeatures(gym.make("NaoReachMovingBox-v0", terminate_on_collision=False, n_obstacles=2))
    rng = np.random.default_rng(5)
    obs, _ = env.reset(seed=5)
    assert env.observation_space.contains(obs)
    for k in range(600):
        obs, _, term, trunc, _ = env.step(np.sign(rng.uniform(-1, 1, 4)) if (k // 20) % 2 else rng.uniform(-1, 1, 4))
        assert env.observation_space.contains(obs)
        if term or trunc:
            obs, _ = env.reset()
    env.close()


def test_boxes_and_targets_outside_the_workspace_are_refused():
    env = gym.make("NaoReachBox-v0")
    env.reset(seed=0)
    given = {"start": [0.3, -0.3, 0.2, 0.5], "goal": [0.15, -0.12, 0.05]}
    with pytest.raises(ValueError, match=r"options\['obstacles'\]\[0\]\['center'\]=\[0.0, -0.7, 0.0\] lies outside the workspace"):
        env.reset(options={**given, "obstacles": [{"center": [0.0, -0.7, 0.0], "half_extents": [0.02] * 3}]})
    with pytest.raises(ValueError, match=r"options\['obstacles'\]\[0\]\['half_extents'\]=\[0.26, 0.26, 0.26\] exceeds the largest half extent 0.25 m"):
        env.reset(options={**given, "obstacles": [{"center": [0.0, -0.1, 0.6], "half_extents": [0.26] * 3}]})
    env.reset(options={**given, "obstacles": [{"center": [0.0, -0.1, 0.6], "half_extents": [0.25] * 3}]})
    env.close()
    moving = gym.make("NaoReachMovingBox-v0")
    box = {"center": [0.25, -0.3, -0.2], "half_extents": [0.02, 0.02, 0.02]}
    base = {"start": [0.3, -0.3, 0.2, 0.5], "goal": [0.15, -0.12, 0.05], "obstacles": [box]}
    moving.reset(options={**base, "motion": [{"velocity_m_s": [0.0, 0.0, -0.05], "amplitude_m": 0.1}]})
    with pytest.raises(ValueError, match=r"options\['motion'\]\[0\].*moving 0.3 m either way .* leaves the workspace"):
        moving.reset(options={**base, "motion": [{"velocity_m_s": [0.0, 0.0, -0.05], "amplitude_m": 0.3}]})
    moving.close()


# ---------------------------------------------------------------------- the constructor
BAD_ARGUMENTS = [
    ("control_dt_s", 0), ("control_dt_s", 0.0), ("control_dt_s", float("nan")), ("control_dt_s", 1e-310),
    ("control_dt_s", -0.02), ("control_dt_s", float("inf")), ("control_dt_s", "0.02"), ("control_dt_s", True),
    ("control_dt_s", 1.0),
    ("n_obstacles", float("inf")), ("n_obstacles", float("nan")), ("n_obstacles", True), ("n_obstacles", "2"),
    ("n_obstacles", 2.0), ("n_obstacles", 0), ("n_obstacles", -1), ("n_obstacles", 100),
    ("render_width", float("nan")), ("render_width", "480"), ("render_width", 480.5), ("render_width", 8),
    ("render_height", True), ("render_height", 10**6),
    ("substeps", 0), ("substeps", 2.0), ("substeps", "2"), ("substeps", False), ("substeps", 1000),
    ("speed_fraction", 0.0), ("speed_fraction", 1.5), ("speed_fraction", "1"), ("speed_fraction", float("nan")),
    ("max_acceleration_rad_s2", 0.0), ("max_acceleration_rad_s2", float("inf")), ("max_acceleration_rad_s2", "50"),
    ("success_threshold_m", 0.0), ("success_threshold_m", -0.02), ("success_threshold_m", "0.02"),
    ("collision_penalty", -1.0), ("collision_penalty", float("nan")), ("collision_penalty", "20"),
    ("action_cost", -0.01), ("action_cost", True),
    ("proximity_penalty", float("inf")), ("proximity_distance_m", 0.0), ("success_bonus", -1.0),
    ("clearance_m", -0.01), ("clearance_m", float("nan")), ("clearance_m", "0.02"), ("clearance_m", 5.0),
    ("terminate_on_collision", 1), ("terminate_on_collision", "yes"), ("terminate_on_collision", None),
    ("reward_type", "Dense"), ("reward_type", 1), ("reward_type", None),
    ("render_mode", "rgb"), ("render_mode", 1), ("render_mode", ["rgb_array"]),
    ("obstacle_half_extent_range_m", (0.04, 0.02)), ("obstacle_half_extent_range_m", (0.0, 0.02)),
    ("obstacle_half_extent_range_m", (0.02, 0.5)), ("obstacle_half_extent_range_m", 0.02),
    ("obstacle_half_extent_range_m", "ab"), ("obstacle_half_extent_range_m", (0.02, float("nan"))),
    ("obstacle_half_extent_range_m", (0.02, 0.03, 0.04)),
]


@pytest.fixture
def pybullet_connects(monkeypatch):
    """Counts PyBullet clients created (the real connect runs)."""
    calls = []
    real = pybullet.connect

    def counting_connect(*args, **kwargs):
        calls.append(args)
        return real(*args, **kwargs)

    monkeypatch.setattr(pybullet, "connect", counting_connect)
    return calls


@pytest.mark.parametrize("name, value", BAD_ARGUMENTS)
def test_bad_constructor_arguments_are_refused_before_pybullet_starts(name, value, pybullet_connects):
    with pytest.raises(ValueError) as refused:
        NaoReachEnv(**{name: value})
    message = str(refused.value)
    assert re.match(re.escape(name) + r"(\[\d\])?=", message), message
    shown = [value] if not isinstance(value, tuple) else [value, *value]
    assert any(repr(v) in message for v in shown), message
    assert pybullet_connects == []
    if name != "render_mode":  # gym.make itself trips over a non-string render_mode
        with pytest.raises(ValueError, match=re.escape(name)):
            gym.make("NaoReachBox-v0", **{name: value})
        assert pybullet_connects == []


def test_sampler_options_that_leave_no_room_are_refused_before_pybullet_starts(pybullet_connects, monkeypatch):
    # Eight boxes of 0.5 m with 0.1 m of clearance: no start and goal keep clear of them.
    with pytest.raises(ValueError, match=r"n_obstacles=8, obstacle_half_extent_range_m=\(0.25, 0.25\), "
                                         r"clearance_m=0.1: the scenario sampler finds no scenario"):
        gym.make("NaoReachBox-v0", n_obstacles=8, obstacle_half_extent_range_m=(0.25, 0.25), clearance_m=0.1)
    assert pybullet_connects == []
    # Options with room: the probe draws from its own generator, so episodes are those of the plain env.
    import nao_reach_env.env as env_module

    roomy = gym.make("NaoReachBox-v0", n_obstacles=2, clearance_m=0.03)
    monkeypatch.setattr(env_module, "check_sampler", lambda config: None)
    plain = gym.make("NaoReachBox-v0", n_obstacles=2, clearance_m=0.03)
    for seed in (3, 4):
        a, _ = roomy.reset(seed=seed)
        b, _ = plain.reset(seed=seed)
        assert all(np.array_equal(a[k], b[k]) for k in a)
    roomy.close()
    plain.close()


def test_a_good_constructor_creates_one_client(pybullet_connects):
    env = NaoReachEnv(control_dt_s=0.01, substeps=1, n_obstacles=2, render_width=64, render_height=48)
    assert len(pybullet_connects) == 1 and env.metadata["render_fps"] == 100
    env.close()


@pytest.mark.parametrize("margin", [1e-6, 0.001, 0.005, 0.02, 0.05])
def test_collision_margins_in_the_accepted_range_work(margin):
    env = gym.make("NaoReachBox-v0", collision_margin_m=margin)
    env.reset(seed=1)
    obs, *_ = env.step(np.zeros(4))
    assert env.unwrapped.collision_margin_m == margin and env.observation_space.contains(obs)
    env.close()


@pytest.mark.parametrize("margin", [0, 0.0, -0.001, 0.0500001, 0.1, float("nan"), float("inf"), True, "0.01"])
def test_collision_margins_outside_the_range_are_refused_naming_the_value(margin):
    with pytest.raises(ValueError, match=re.escape(f"collision_margin_m={margin!r}")):
        NaoReachEnv(collision_margin_m=margin)


# ---------------------------------------------------------------------- the moving env's horizon
def test_moving_env_horizon_follows_the_time_limit():
    made = gym.make("NaoReachMovingBox-v0", motion="constant")
    made.reset(seed=4)
    u = made.unwrapped
    assert u.episode_s == pytest.approx(DEFAULT_EPISODE_STEPS * u.control_dt_s)
    made.close()
    direct = NaoReachMovingEnv(motion="constant")
    direct.reset(seed=4)
    assert direct.episode_s == pytest.approx(DEFAULT_EPISODE_STEPS * direct.control_dt_s)
    direct.close()
    gym.register("NaoReachMovingBoxShort-v0", entry_point="nao_reach_env.env:NaoReachMovingEnv",
                 max_episode_steps=40, kwargs={"motion": "constant"})
    try:
        short = gym.make("NaoReachMovingBoxShort-v0")
        short.reset(seed=4)
        u = short.unwrapped
        assert u.episode_s == pytest.approx(40 * u.control_dt_s)
        moving = [m for m in u.motions if m.speed_m_s > 0]
        assert moving
        for m in moving:  # a constant-velocity box travels the whole 40 steps before it would turn
            assert m.amplitude_m == pytest.approx(m.speed_m_s * 40 * u.control_dt_s / 2.0)
        short.close()
    finally:
        del gym.registry["NaoReachMovingBoxShort-v0"]
    given = NaoReachMovingEnv(episode_steps=50)
    assert given.episode_s == pytest.approx(50 * given.control_dt_s)
    given.close()


@pytest.mark.parametrize("steps", [0, -5, float("nan"), True, "100", 1.5, 10**9])
def test_bad_episode_steps_are_refused(steps, pybullet_connects):
    with pytest.raises(ValueError, match=re.escape(f"episode_steps={steps!r}")):
        NaoReachMovingEnv(episode_steps=steps)
    assert pybullet_connects == []


@pytest.mark.parametrize("kwargs, message", [
    ({"obstacle_speed_range_m_s": (0.08, 0.02)}, "obstacle_speed_range_m_s"),
    ({"obstacle_speed_range_m_s": (-0.1, 0.02)}, r"obstacle_speed_range_m_s\[0\]=-0.1"),
    ({"obstacle_speed_range_m_s": ("0", "1")}, r"obstacle_speed_range_m_s\[0\]='0'"),
    ({"motion": "wobble"}, "motion='wobble'"),
    ({"motion": None}, "motion=None"),
])
def test_bad_moving_arguments_are_refused(kwargs, message, pybullet_connects):
    with pytest.raises(ValueError, match=message):
        NaoReachMovingEnv(**kwargs)
    assert pybullet_connects == []


# ---------------------------------------------------------------------- reset and step
def _twin_after(seed: int, steps: int) -> gym.Env:
    twin = gym.make("NaoReachBox-v0")
    twin.reset(seed=seed)
    for _ in range(steps):
        twin.step(np.zeros(4))
    return twin


@pytest.mark.parametrize("kwargs, message", [
    ({"options": [1, 2]}, r"options=\[1, 2\] must be None or a dict"),
    ({"options": "paper"}, r"options='paper' must be None or a dict"),
    ({"options": 3}, "options=3"),
    ({"options": (("scenario", "paper"),)}, "options="),
    ({"options": {1: "paper", "scenario": "paper"}}, "options has keys"),
    ({"seed": -1}, "seed=-1"),
    ({"seed": 1.5}, "seed=1.5"),
    ({"seed": "3"}, "seed='3'"),
    ({"seed": True}, "seed=True"),
    ({"seed": 5, "options": {"scenario": "hard"}}, r"options\['scenario'\]='hard'"),
    ({"seed": 5, "options": {"start": [0.0, 0.0, 0.0]}}, r"options\['start'\] has shape"),
    ({"options": {"start": [True, False, True, True]}}, r"options\['start'\] has dtype bool"),
    ({"options": {"start": ["0.3", "0.1", "0.0", "0.5"]}}, r"options\['start'\] has dtype <U3"),
    ({"options": {"goal": ["0.15", "-0.1", "0.05"]}}, r"options\['goal'\] has dtype"),
    ({"options": {"scenario": None, "start": [0.3, 0.1, 0.0, 0.5]}}, r"options\['scenario'\]=None"),
])
def test_rejected_resets_leave_the_episode_and_the_random_stream_as_they_were(kwargs, message):
    env = gym.make("NaoReachBox-v0")
    first, _ = env.reset(seed=2)
    env.step(np.zeros(4))
    with pytest.raises(ValueError, match=message):
        env.reset(**kwargs)
    obs, *_ = env.step(np.zeros(4))  # the episode goes on
    np.testing.assert_array_equal(obs["desired_goal"], first["desired_goal"])
    twin = _twin_after(2, 2)
    np.testing.assert_array_equal(env.reset()[0]["observation"], twin.reset()[0]["observation"])
    twin.close(), env.close()


@pytest.mark.parametrize("env_id", ["NaoReachBox-v0", "NaoReachMovingBox-v0"])
def test_the_random_scenario_option_is_the_same_as_no_options(env_id):
    env, twin = gym.make(env_id), gym.make(env_id)
    for seed in (5, None, None):
        a, _ = env.reset(seed=seed, options={"scenario": "random"})
        b, _ = twin.reset(seed=seed)
        for key in a:
            np.testing.assert_array_equal(a[key], b[key])
    env.close(), twin.close()


def test_moving_box_options_refuse_strings_for_numbers():
    env = gym.make("NaoReachMovingBox-v0")
    env.reset(seed=1)
    for entry, message in (({"velocity_m_s": ["0.1", "0", "0"], "amplitude_m": 0.03}, r"\['velocity_m_s'\] has dtype"),
                           ({"velocity_m_s": [0.1, 0.0, 0.0], "amplitude_m": "0.03"}, r"\['amplitude_m'\]='0.03'"),
                           ({"velocity_m_s": [0.1, 0.0, 0.0], "amplitude_m": True}, r"\['amplitude_m'\]")):
        with pytest.raises(ValueError, match=message):
            env.reset(seed=1, options={"motion": [entry]})
    env.close()


def test_a_rejected_first_reset_leaves_the_env_unseeded_and_usable():
    env = NaoReachEnv()
    with pytest.raises(ValueError):
        env.reset(seed=3, options="paper")
    with pytest.raises(RuntimeError, match="reset"):
        env.step(np.zeros(4))
    obs, _ = env.reset(seed=3)
    fresh = NaoReachEnv()
    np.testing.assert_array_equal(obs["observation"], fresh.reset(seed=3)[0]["observation"])
    env.close(), fresh.close()


@pytest.mark.parametrize("action", [
    np.array([0.1, 0.2, 0.3, 0.4j]),
    np.zeros(4, dtype=np.complex64),
    np.array([True, False, True, False]),
    np.array([0.1, None, 0.2, 0.3], dtype=object),
    np.array(["0.1", "0.2", "0.3", "0.4"]),
    [0.1, 0.2, 0.3, 1j],
    [0.1, None, 0.2, 0.3],
    [[0.1, 0.2], [0.3]],
    None,
    {"a": 1},
    b"\x00\x00\x00\x00",
    np.ma.masked_array(np.zeros(4), mask=[True, False, False, False]),
])
def test_non_real_actions_are_refused_and_change_nothing(action):
    for env_id in ("NaoReachBox-v0", "NaoReachMovingBox-v0"):
        env, twin = gym.make(env_id), gym.make(env_id)
        env.reset(seed=6), twin.reset(seed=6)
        env.step(np.full(4, 0.5)), twin.step(np.full(4, 0.5))
        with pytest.raises(ValueError, match="action"):
            env.step(action)
        a, *_ = env.step(np.full(4, -0.3))
        b, *_ = twin.step(np.full(4, -0.3))
        np.testing.assert_array_equal(a["observation"], b["observation"])
        env.close(), twin.close()


def test_integer_actions_are_accepted():
    env = gym.make("NaoReachBox-v0")
    env.reset(seed=1)
    obs, *_ = env.step(np.array([1, 0, -1, 0]))
    assert env.observation_space.contains(obs)
    env.close()


@pytest.mark.parametrize("cls", [NaoReachEnv, NaoReachMovingEnv])
def test_a_closed_env_says_so(cls):
    env = cls(render_mode="rgb_array")
    env.reset(seed=0)
    env.close()
    for call in (lambda: env.step(np.zeros(4)), lambda: env.reset(seed=1), env.render):
        with pytest.raises(RuntimeError, match="closed"):
            call()
    env.close()  # idempotent
    made = gym.make({NaoReachEnv: "NaoReachBox-v0", NaoReachMovingEnv: "NaoReachMovingBox-v0"}[cls])
    made.reset(seed=0)
    made.close()
    with pytest.raises(RuntimeError, match="closed"):
        made.unwrapped.step(np.zeros(4))
    made.close()


# ---------------------------------------------------------------------- the other entry points
@pytest.fixture(scope="module")
def plain_env():
    env = NaoReachEnv(proximity_penalty=0.3)
    yield env
    env.close()


INFO = {"collision": False, "action_cost": 0.001, "proximity_cost": 0.0}


@pytest.mark.parametrize("achieved, desired, info, message", [
    (np.zeros(2), np.zeros(2), INFO, r"achieved_goal has shape \(2,\)"),
    (np.zeros(3), np.zeros((2, 3)), INFO, "same shape"),
    (np.zeros((4, 3)), np.zeros((5, 3)), np.array([INFO] * 4), "same shape"),
    (np.zeros((4, 3)), np.zeros((4, 3)), np.array([INFO] * 3), r"info has shape \(3,\)"),
    (np.zeros((4, 3)), np.zeros((4, 3)), [INFO, INFO, INFO, 1], r"info\[3\]=1 is not a dict"),
    (np.zeros((2, 3)), np.zeros((2, 3)), None, "info=None"),
    (np.zeros(3), np.zeros(3), None, "info=None"),
    (np.zeros(3), np.zeros(3), [INFO], "must be a dict for one transition"),
    (np.zeros(3), np.zeros(3), {**INFO, "collision": "no"}, r"info\['collision'\]='no'"),
    (np.zeros(3), np.zeros(3), {**INFO, "action_cost": None}, r"info\['action_cost'\]=None"),
    (np.zeros(3), np.zeros(3), {**INFO, "proximity_cost": float("nan")}, "NaN or infinity"),
    (np.zeros((2, 3)), np.zeros((2, 3)), np.array([INFO, {**INFO, "action_cost": float("inf")}]), "NaN or infinity"),
    (np.array([0.0, np.nan, 0.0]), np.zeros(3), INFO, "NaN or infinity"),
    (np.zeros(3, dtype=complex), np.zeros(3), INFO, "achieved_goal has dtype complex"),
    (np.zeros(3), np.array(["a", "b", "c"]), INFO, "desired_goal has dtype"),
    ("abc", np.zeros(3), INFO, "achieved_goal='abc'"),
    (np.float64(0.5), np.zeros(3), INFO, r"achieved_goal has shape \(\)"),
    ([[0.0, 0.0, 0.0], [0.0]], np.zeros(3), INFO, "achieved_goal"),
])
def test_compute_reward_refuses_bad_input(plain_env, achieved, desired, info, message):
    with pytest.raises(ValueError, match=message):
        plain_env.compute_reward(achieved, desired, info)


def test_compute_reward_counts_missing_info_keys_as_zero(plain_env):
    """SB3's HerReplayBuffer passes empty dicts unless copy_info_dict=True."""
    goals = np.zeros((2, 3))
    np.testing.assert_array_equal(plain_env.compute_reward(goals, goals + 0.1, np.array([{}, {}])),
                                  -np.linalg.norm([0.1, 0.1, 0.1]))


@pytest.mark.parametrize("observation, message", [
    (np.zeros(12), r"observation has shape \(12,\)"),
    (np.zeros((2, 17)), r"observation has shape \(2, 17\)"),
    (np.full(17, np.nan), "NaN or infinity"),
    (np.zeros(17, dtype=complex), "dtype complex"),
    ("x" * 17, "must be real numbers"),
    (None, "must be real numbers"),
])
def test_proximity_cost_refuses_bad_observations(plain_env, observation, message):
    with pytest.raises(ValueError, match=message):
        plain_env.proximity_cost(observation)


def test_proximity_cost_checks_its_input_when_the_penalty_is_off():
    env = NaoReachEnv()
    with pytest.raises(ValueError, match="observation has shape"):
        env.proximity_cost(np.zeros(5))
    assert env.proximity_cost(np.zeros(17)) == 0.0
    env.close()


@pytest.mark.parametrize("observation, message", [
    (np.zeros(12), "observation has 12 values"),
    (np.full(17, np.inf), "NaN or infinity"),
    (np.zeros(17, dtype=complex), "dtype complex"),
    (np.array(["a"] * 17), "dtype <U1"),
    (np.float64(1.0), "scalar"),
    ("abc", "observation='abc'"),
    ({"observation": np.zeros(17)}, "observation="),
])
def test_arm_features_refuse_bad_observations(observation, message):
    with pytest.raises(ValueError, match=message):
        arm_features(observation)


def test_arm_features_wrapper_refuses_other_envs_and_observations():
    with pytest.raises(ValueError, match="must be a gymnasium.Env"):
        ArmFeatures("NaoReachBox-v0")
    with pytest.raises(ValueError, match="dict observation"):
        ArmFeatures(gym.make("CartPole-v1"))
    with pytest.raises(ValueError, match="must be a dict with an 'observation' entry"):
        ArmFeatures.transform_observation(np.zeros(17))
    with pytest.raises(ValueError, match="n_boxes=-1"):
        feature_size(-1)


def test_arm_features_wrapper_space_is_the_env_space_plus_the_feature_bounds():
    env = ArmFeatures(gym.make("NaoReachBox-v0", n_obstacles=2))
    base = env.env.observation_space["observation"]
    space = env.observation_space["observation"]
    assert space.shape == (base.shape[0] + feature_size(2),)
    np.testing.assert_array_equal(space.low[:base.shape[0]], base.low)
    np.testing.assert_array_equal(space.high[:base.shape[0]], base.high)
    assert np.isfinite(space.low).all() and np.isfinite(space.high).all() and np.abs(space.high).max() <= 100
    env.close()


@pytest.mark.parametrize("kwargs", [{"gain_per_s": 0.0}, {"gain_per_s": -1.0}, {"gain_per_s": float("nan")},
                                    {"gain_per_s": "10"}, {"control_dt_s": True}, {"control_dt_s": 0}])
def test_line_policy_refuses_bad_settings(kwargs):
    (name, value), = kwargs.items()
    with pytest.raises(ValueError, match=re.escape(f"{name}={value!r}")):
        JointSpaceLinePolicy(**kwargs)


GOOD_OBS = {"observation": np.zeros(17, np.float32), "achieved_goal": np.zeros(3, np.float32),
            "desired_goal": np.array([0.15, -0.12, 0.05], np.float32)}


@pytest.mark.parametrize("observation, message", [
    (np.zeros(17), "must be a dict"),
    ({"observation": np.zeros(17)}, "expected 'observation' and 'desired_goal'"),
    ({**GOOD_OBS, "observation": np.zeros(12)}, "has 12 values"),
    ({**GOOD_OBS, "desired_goal": np.zeros(2)}, r"desired_goal'\] has shape \(2,\)"),
    ({**GOOD_OBS, "desired_goal": np.array([np.nan, 0.0, 0.0])}, "NaN or infinity"),
    ({**GOOD_OBS, "observation": np.zeros((2, 17))}, "expected"),
    ({**GOOD_OBS, "observation": np.array(["a"] * 17)}, "dtype"),
])
def test_line_policy_predict_refuses_bad_observations(observation, message):
    with pytest.raises(ValueError, match=message):
        JointSpaceLinePolicy().predict(observation)


def test_policies_accept_raw_featured_and_batched_observations():
    policy = JointSpaceLinePolicy()
    action, _ = policy.predict(GOOD_OBS)
    assert action.shape == (4,)
    featured = ArmFeatures.transform_observation(GOOD_OBS)
    np.testing.assert_array_equal(policy.predict(featured)[0], action)
    batch = {k: np.stack([v, v]) for k, v in GOOD_OBS.items()}
    assert policy.predict(batch)[0].shape == (2, 4)
    random = RandomPolicy(gym.spaces.Box(-1.0, 1.0, (4,), np.float32), seed=0)
    assert random.predict(batch)[0].shape == (2, 4)


@pytest.mark.parametrize("args, message", [
    ((gym.spaces.Discrete(3),), "must be a gymnasium.spaces.Box"),
    ((gym.spaces.Box(-np.inf, np.inf, (4,)),), "must be bounded"),
    ((gym.spaces.Box(-1.0, 1.0, (4,)), -1), "seed=-1"),
    ((gym.spaces.Box(-1.0, 1.0, (4,)), "0"), "seed='0'"),
])
def test_random_policy_refuses_bad_arguments(args, message):
    with pytest.raises(ValueError, match=message):
        RandomPolicy(*args)
    with pytest.raises(ValueError, match="must be a dict"):
        RandomPolicy(gym.spaces.Box(-1.0, 1.0, (4,))).predict([0.0] * 3)


@pytest.mark.parametrize("kwargs, message", [({"seed": -1}, "seed=-1"), ({"seed": "0"}, "seed='0'"),
                                             ({"scenario": "hard"}, "scenario='hard'"),
                                             ({"seed": True}, "seed=True")])
def test_demo_refuses_bad_arguments_before_writing(tmp_path, kwargs, message):
    from nao_reach_env.demo import run_demo

    out = tmp_path / "demo"
    with pytest.raises(ValueError, match=message):
        run_demo(out, **kwargs)
    assert not out.exists()


# ---------------------------------------------------------------------- the spec and the packaging
SECTIONS = ("## Description", "## Action Space", "## Observation Space", "## Rewards", "## Starting State",
            "## Episode End", "### Termination", "### Truncation", "## Arguments", "## Version History")


def test_the_class_docstring_is_the_spec():
    doc = NaoReachEnv.__doc__
    positions = [doc.index(section) for section in SECTIONS]
    assert positions == sorted(positions)
    assert "README" not in doc and "v0" in doc[doc.index("## Version History"):]
    arguments = doc[doc.index("## Arguments"):doc.index("## Version History")]
    for name, parameter in inspect.signature(NaoReachEnv.__init__).parameters.items():
        if name == "self":
            continue
        row = next((line for line in arguments.splitlines() if f"`{name}`" in line), None)
        assert row is not None, f"{name} is not in the Arguments table"
        assert f"`{parameter.default!r}`".replace("'", '"') in row, (name, parameter.default, row)
    observation = doc[doc.index("## Observation Space"):doc.index("## Rewards")]
    assert f"- {JOINT_LIMIT_EXCURSION_RAD:g}" in observation and f"{JOINT_SPEED_BOUND_RAD_S:g}" in observation
    moving = NaoReachMovingEnv.__doc__
    for name in ("obstacle_speed_range_m_s", "motion", "episode_steps"):
        assert f"`{name}`" in moving


def test_importing_and_running_the_env_imports_no_heavy_package():
    modules = ("benchmark box cli controller dataset demo env features fileio geometry ik kinematics motion "
               "observation paper reference_policies robot_spec scenarios seeds simulation urdf")
    code = ("import importlib, sys, gymnasium as gym, nao_reach_env\n"
            f"for name in {modules!r}.split(): importlib.import_module('nao_reach_env.' + name)\n"
            "env = gym.make('NaoReachBox-v0'); env.reset(seed=0); env.step(env.action_space.sample()); env.close()\n"
            "heavy = ('torch', 'cvxpy', 'matplotlib', 'tqdm', 'stable_baselines3', 'rich', 'ray', 'yaml',\n"
            "         'osqp', 'piqp')\n"
            "print(sorted(m for m in heavy if m in sys.modules))\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT, check=True)
    assert out.stdout.strip() == "[]", out.stdout + out.stderr


def _names(requirements: list[str]) -> set[str]:
    return {re.split(r"[<>=\[ ;]", r, maxsplit=1)[0].lower().replace("_", "-") for r in requirements}


def test_the_core_install_is_the_env_and_the_extras_hold_the_rest():
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    assert _names(project["dependencies"]) == {"gymnasium", "pybullet", "numpy", "scipy"}
    extras = project["optional-dependencies"]
    assert _names(extras["planner"]) >= {"cvxpy", "osqp", "clarabel", "piqp", "ecos", "scs"}
    assert _names(extras["agents"]) >= {"torch", "stable-baselines3", "sb3-contrib", "rl-zoo3", "tensorboard",
                                        "pyyaml", "tqdm"}
    assert "torch==2.13.0" in extras["agents"]
    assert _names(extras["compare"]) >= {"matplotlib", "rich", "ray", "tqdm"}
    assert extras["all"] == ["naoreach[planner,agents,compare]"]
    assert "naoreach[all,minari]" in extras["dev"] and _names(extras["dev"]) >= {"pytest", "hypothesis", "pytest-timeout"}
    assert _names(extras["minari"]) == {"minari"}
    assert "ray" in _names(extras["ray"])


# ---------------------------------------------------------------------- the scenario stream
def _scenarios(env: gym.Env, n: int, seed: int | None = None) -> list:
    """The scenarios of the next ``n`` resets (the first with ``seed``)."""
    out = []
    for k in range(n):
        env.reset(seed=seed if k == 0 else None)
        out.append(env.unwrapped.scenario)
    return out


@pytest.mark.parametrize("env_id", ["NaoReachBox-v0", "NaoReachMovingBox-v0"])
def test_a_seed_fixes_the_scenarios_of_the_next_50_resets(env_id):
    """Across the sampler's batches (16, 32, ...), and after a reseed of a used env."""
    a, b, c = gym.make(env_id), gym.make(env_id), gym.make(env_id)
    try:
        first = _scenarios(a, 50, seed=11)
        assert _scenarios(b, 50, seed=11) == first
        assert len({s.start_rad for s in first}) == 50
        _scenarios(c, 7, seed=3)  # part of another stream drawn, then reseeded
        assert _scenarios(c, 50, seed=11) == first
        assert _scenarios(c, 5, seed=12)[0] != first[0]
    finally:
        a.close(), b.close(), c.close()


@pytest.mark.parametrize("kwargs", [{"options": {"scenario": "hard"}}, {"seed": 5, "options": {"scenario": "hard"}},
                                    {"seed": 5, "options": {"start": [0.0, 0.0, 0.0]}}])
def test_a_rejected_reset_leaves_the_next_scenarios_unchanged(kwargs):
    env, twin = gym.make("NaoReachBox-v0"), gym.make("NaoReachBox-v0")
    try:
        expected = _scenarios(twin, 40, seed=2)
        assert _scenarios(env, 15, seed=2) == expected[:15]  # mid-stream
        with pytest.raises(ValueError):
            env.reset(**kwargs)
        assert _scenarios(env, 25) == expected[15:]
    finally:
        env.close(), twin.close()
