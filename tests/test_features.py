"""Arm features for learning agents, and the env's proximity penalty."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env as gym_check_env

import nao_reach_env  # noqa: F401
from nao_reach_env.features import ARM_FEATURE_POINTS, ArmFeatures, arm_features, feature_size
from nao_reach_env.geometry import CAPSULE_RADII_M, arm_box_clearance, box_signed_distance
from nao_reach_env.kinematics import elbow_position, hand_position, wrist_position
from nao_reach_env.reference_policies import JointSpaceLinePolicy

N_ARM = 11  # q, qd, hand


def test_features_are_the_kinematics_and_box_distances_of_the_observation():
    env = gym.make("NaoReachBox-v0", n_obstacles=2)
    for seed in range(5):
        obs, _ = env.reset(seed=seed)
        raw = obs["observation"]
        out = arm_features(raw)
        assert out.shape == (raw.size + feature_size(2),) and out.dtype == np.float32
        np.testing.assert_array_equal(out[:raw.size], raw)
        q = raw[:4].astype(np.float64)
        points = out[raw.size:raw.size + 21].reshape(7, 3)
        named = dict(zip(ARM_FEATURE_POINTS, points))
        np.testing.assert_allclose(named["elbow"], elbow_position(q), atol=1e-6)
        np.testing.assert_allclose(named["wrist"], wrist_position(q), atol=1e-6)
        np.testing.assert_allclose(named["hand"], hand_position(q), atol=1e-6)
        np.testing.assert_allclose(named["hand"], obs["achieved_goal"], atol=1e-5)
        rows = out[raw.size + 21:].reshape(2, 7, 4)
        boxes = raw[N_ARM:].reshape(2, 6).astype(np.float64)
        radii = np.array([CAPSULE_RADII_M[i] for i in (0, 0, 1, 1, 2, 2, 2)])
        for b, (c, h) in enumerate(zip(boxes[:, :3], boxes[:, 3:])):
            if not (h > 0).all():
                continue  # an unused slot
            signed = box_signed_distance(points.astype(np.float64), c, h) - radii
            np.testing.assert_allclose(rows[b, :, 3], signed, atol=1e-5)
            # The vector from the box to each point outside it has the point's distance as its length.
            outside = box_signed_distance(points.astype(np.float64), c, h) > 0
            np.testing.assert_allclose(np.linalg.norm(rows[b, outside, :3], axis=-1), (signed + radii)[outside],
                                       atol=1e-5)
            # Points on the capsule axes: never closer than the exact capsule clearance.
            assert rows[b, :, 3].min() >= arm_box_clearance(q, c[None], h[None])[0] - 1e-6
    env.close()


def test_a_point_inside_a_box_has_a_zero_vector_and_a_negative_distance():
    obs = np.zeros(N_ARM + 6, dtype=np.float32)
    hand = hand_position(np.zeros(4))
    obs[8:11] = hand
    obs[11:14], obs[14:] = hand, (0.05, 0.05, 0.05)  # a box around the hand
    rows = arm_features(obs)[N_ARM + 6 + 21:].reshape(7, 4)
    np.testing.assert_array_equal(rows[-1, :3], 0.0)
    assert rows[-1, 3] == pytest.approx(-0.05 - CAPSULE_RADII_M[2], abs=1e-6)


def test_batches_match_single_observations_and_goals_do_not_enter():
    env = gym.make("NaoReachBox-v0")
    obs = [env.reset(seed=s)[0] for s in range(4)]
    batch = {k: np.stack([o[k] for o in obs]) for k in obs[0]}
    out = ArmFeatures.transform_observation(batch)
    for i, o in enumerate(obs):
        np.testing.assert_array_equal(out["observation"][i], ArmFeatures.transform_observation(o)["observation"])
    # HER relabels desired goals: the features must not change with them.
    moved = {**obs[0], "desired_goal": obs[0]["desired_goal"] + 0.1}
    np.testing.assert_array_equal(ArmFeatures.transform_observation(moved)["observation"],
                                  ArmFeatures.transform_observation(obs[0])["observation"])
    env.close()


def test_wrapper_passes_the_checker_and_rejects_other_layouts():
    env = ArmFeatures(gym.make("NaoReachBox-v0"))
    gym_check_env(env, skip_render_check=True)
    obs, _ = env.reset(seed=2)
    assert env.observation_space.contains(obs)
    obs, *_ = env.step(env.action_space.sample())
    assert env.observation_space.contains(obs)
    # compute_reward still reaches the env through the wrapper (HER calls it so).
    assert callable(env.get_wrapper_attr("compute_reward"))
    env.close()
    with pytest.raises(ValueError, match="observation has 12 values"):
        arm_features(np.zeros(12))
    with pytest.raises(ValueError, match="dict observation"):
        ArmFeatures(gym.make("CartPole-v1"))


def _line_episode(env: gym.Env, seed: int) -> list[tuple[float, dict]]:
    obs, _ = env.reset(seed=seed)
    policy = JointSpaceLinePolicy()
    steps = []
    for _ in range(100):
        action, _ = policy.predict(obs)
        obs, reward, term, trunc, info = env.step(action)
        steps.append((reward, info, obs))
        if term or trunc:
            break
    return steps


def test_proximity_penalty_is_the_only_difference_in_the_reward():
    """The line policy drives into the box: the same episode with and without the penalty."""
    plain = gym.make("NaoReachBox-v0")
    shaped = gym.make("NaoReachBox-v0", proximity_penalty=0.3, proximity_distance_m=0.03)
    base, pen = _line_episode(plain, 1), _line_episode(shaped, 1)
    assert len(base) == len(pen) and pen[-1][1]["collision"]
    costs = []
    for (r0, i0, _), (r1, i1, obs) in zip(base, pen):
        assert i0["proximity_cost"] == 0.0
        q, box = obs["observation"][:4].astype(float), obs["observation"][11:17].astype(float)
        clearance = float(arm_box_clearance(q, box[None, :3], box[None, 3:])[0])
        expected = 0.3 * min(max(1.0 - clearance / 0.03, 0.0), 1.0)
        assert i1["proximity_cost"] == pytest.approx(expected, abs=1e-9)
        assert r1 == pytest.approx(r0 - expected, abs=1e-9)
        costs.append(expected)
    assert costs[-1] > 0.0 and max(costs) <= 0.3
    # Batched and relabelled: the penalty stays, as the collision penalty does.
    infos = np.array([i for _, i, _ in pen])
    ag = np.array([o["achieved_goal"] for *_, o in pen])
    relabelled = shaped.unwrapped.compute_reward(ag, ag, infos)
    expected = -np.array([i["action_cost"] + i["proximity_cost"] for i in infos]) \
        - shaped.unwrapped.collision_penalty * np.array([i["collision"] for i in infos], dtype=float)
    np.testing.assert_allclose(relabelled, expected, atol=1e-12)
    plain.close(), shaped.close()


@pytest.mark.parametrize("kwargs,message", [
    ({"proximity_penalty": -1.0}, "proximity_penalty=-1.0"),
    ({"proximity_penalty": float("nan")}, "proximity_penalty=nan"),
    ({"proximity_distance_m": 0.0}, "proximity_distance_m=0.0"),
    ({"success_bonus": -0.5}, "success_bonus=-0.5"),
])
def test_bad_proximity_settings_name_the_field(kwargs, message):
    with pytest.raises(ValueError, match=message):
        gym.make("NaoReachBox-v0", **kwargs)


def _elbow_reach(env: gym.Env) -> list[tuple[float, dict, dict]]:
    """An elbow move of 3.4 cm onto the target, past no box."""
    q0 = np.array([0.2, -0.4, 0.3, 0.6])
    goal = hand_position(q0 + np.array([0.0, 0.0, 0.0, 0.3]))
    env.reset(options={"start": q0, "goal": goal,
                       "obstacles": [{"center": [0.0, -0.35, -0.25], "half_extents": [0.02, 0.02, 0.02]}]})
    steps = []
    for _ in range(60):
        obs, reward, term, _, info = env.step(np.array([0.0, 0.0, 0.0, 0.1]))
        steps.append((reward, info, obs))
        if term:
            break
    return steps


def test_success_bonus_is_paid_at_the_successful_step_and_to_relabelled_goals():
    plain, bonus = gym.make("NaoReachBox-v0"), gym.make("NaoReachBox-v0", success_bonus=1.5)
    base, paid = _elbow_reach(plain), _elbow_reach(bonus)
    assert len(base) == len(paid) and paid[-1][1]["is_success"]
    for (r0, *_), (r1, *_) in zip(base[:-1], paid[:-1]):
        assert r1 == r0
    assert paid[-1][0] == pytest.approx(base[-1][0] + 1.5, abs=1e-12)
    # Relabelled to the achieved goal every step is a success, barring collisions.
    infos = np.array([i for _, i, _ in paid])
    ag = np.array([o["achieved_goal"] for *_, o in paid])
    relabelled = bonus.unwrapped.compute_reward(ag, ag, infos)
    np.testing.assert_allclose(relabelled, 1.5 - np.array([i["action_cost"] for i in infos]), atol=1e-12)
    collided = [{**i, "collision": True} for i in infos]
    assert np.all(bonus.unwrapped.compute_reward(ag, ag, np.array(collided)) < -bonus.unwrapped.collision_penalty + 1e-9)
    plain.close(), bonus.close()
