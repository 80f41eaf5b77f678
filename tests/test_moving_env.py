"""NaoReachMovingBox-v0: boxes that move during the episode."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import nao_reach_env  # noqa: F401
from nao_reach_env.geometry import arm_box_clearance
from nao_reach_env.motion import BoxMotion, _triangle, box_center_at, swept_box
from nao_reach_env.box import Box


def test_triangle_wave_bounces_between_the_ends():
    assert _triangle(0.0, 0.5, 1.0) == pytest.approx(0.5)
    assert _triangle(0.0, 1.5, 1.0) == pytest.approx(0.5)  # reached +1, came back 0.5
    assert _triangle(0.0, 3.5, 1.0) == pytest.approx(-0.5)  # +1, down to -1, up 0.5
    assert _triangle(-1.0, 4.0, 1.0) == pytest.approx(-1.0)  # one full period
    s = [_triangle(0.3, d, 0.7) for d in np.linspace(0, 10, 500)]
    assert max(s) <= 0.7 + 1e-12 and min(s) >= -0.7 - 1e-12


def test_boxes_move_as_their_motion_says_and_are_observed():
    env = gym.make("NaoReachMovingBox-v0")
    obs, _ = env.reset(seed=3)
    u = env.unwrapped
    box, motion = u.scenario.obstacles[0], u.motions[0]
    assert motion.speed_m_s > 0
    for k in range(1, 40):
        obs, _, term, trunc, _ = env.step(np.zeros(4))
        expected = box_center_at(box, motion, k * u.control_dt_s)
        np.testing.assert_allclose(obs["observation"][11:14], expected, atol=1e-6)
        np.testing.assert_allclose(u.sim.obstacles[0].center_m, expected, atol=1e-12)
        if term:
            break
    env.close()


@pytest.mark.parametrize("seed", range(8))
def test_swept_volume_is_clear_of_start_and_goal_and_waiting_is_safe(seed):
    env = gym.make("NaoReachMovingBox-v0")
    env.reset(seed=seed)
    u = env.unwrapped
    ends = np.array([u.scenario.start_rad, u.scenario.goal_rad])
    for box, motion in zip(u.scenario.obstacles, u.motions):
        c, h = swept_box(box, motion)
        assert arm_box_clearance(ends, c, h).min() >= u.sampler.clearance_m
    # The arm holding still at the start is never hit over a whole episode (real physics).
    for _ in range(100):
        _, _, term, trunc, info = env.step(np.zeros(4))
        assert not info["collision"]
        if trunc:
            break
    env.close()


def test_moving_env_is_seeded_and_passes_checkers():
    from gymnasium.utils.env_checker import check_env
    from stable_baselines3.common.env_checker import check_env as sb3_check_env

    a, b = gym.make("NaoReachMovingBox-v0"), gym.make("NaoReachMovingBox-v0")
    a.reset(seed=5), b.reset(seed=5)
    assert a.unwrapped.motions == b.unwrapped.motions
    for _ in range(10):
        oa, *_ = a.step(np.full(4, 0.3))
        ob, *_ = b.step(np.full(4, 0.3))
        np.testing.assert_array_equal(oa["observation"], ob["observation"])
    check_env(a.unwrapped, skip_render_check=True)
    sb3_check_env(b.unwrapped)
    a.close(), b.close()


def test_explicit_motion_and_bad_motion_options():
    env = gym.make("NaoReachMovingBox-v0")
    box = {"center": [0.25, -0.3, -0.2], "half_extents": [0.02, 0.02, 0.02]}
    base = {"start": [0.3, -0.3, 0.2, 0.5], "goal": [0.15, -0.12, 0.05], "obstacles": [box]}
    obs, _ = env.reset(options={**base, "motion": [{"velocity_m_s": [0.0, 0.05, 0.0], "amplitude_m": 0.03}]})
    for _ in range(10):
        obs, *_ = env.step(np.zeros(4))
    np.testing.assert_allclose(obs["observation"][11:14], [0.25, -0.29, -0.2], atol=1e-6)  # 10 x 20 ms x 5 cm/s
    before = env.unwrapped.scenario
    # A motion that sweeps the box through the hand's start position.
    from nao_reach_env.kinematics import hand_position
    towards = hand_position(np.array(base["start"])) - np.array(box["center"])
    sweep = {"velocity_m_s": list(0.05 * towards / np.linalg.norm(towards)), "amplitude_m": float(np.linalg.norm(towards))}
    bad = [
        ([{"velocity_m_s": [0.0, 0.05], "amplitude_m": 0.03}], r"options\['motion'\]\[0\]\['velocity_m_s'\]"),
        ([{"velocity_m_s": [0.0, 0.05, 0.0], "amplitude_m": -1.0}], r"options\['motion'\]\[0\]\['amplitude_m'\]"),
        ([{"velocity_m_s": [0.0, 0.05, 0.0], "amplitude_m": 0.01, "phase_m": 0.5}], r"phase_m"),
        ([], r"options\['motion'\] must be a list of 1"),
        ([sweep], "sweeps through the arm"),
    ]
    for motion, message in bad:
        with pytest.raises(ValueError, match=message):
            env.reset(options={**base, "motion": motion})
        assert env.unwrapped.scenario is before  # the running episode is untouched
        env.step(np.zeros(4))
    env.close()


def test_motion_from_a_still_box():
    box = Box((0.1, 0.0, 0.0), (0.02, 0.02, 0.02))
    still = BoxMotion((1.0, 0.0, 0.0), 0.0, 0.0, 0.0)
    np.testing.assert_array_equal(box_center_at(box, still, 3.0), box.center_m)
