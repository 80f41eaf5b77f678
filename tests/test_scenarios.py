"""Geometry of the arm's capsules, the scenario sampler and the paper's scenario."""

from __future__ import annotations

import numpy as np
import pytest

from nao_reach_env.box import Box
from nao_reach_env.geometry import (CAPSULE_RADII_M, arm_box_clearance, arm_torso_clearance, box_signed_distance,
                                    capsule_segments, least_clearance_m, segment_box_distance, segments_clear)
from nao_reach_env.ik import solve_hand_ik
from nao_reach_env.kinematics import hand_position
from nao_reach_env.robot_spec import LOWER_RAD, UPPER_RAD
from nao_reach_env.scenarios import (
    PAPER_THETA_FINAL_RAD,
    PAPER_THETA_INIT_RAD,
    SamplerConfig,
    paper_scenario,
    sample_scenario,
)


def _brute_force(a, b, c, h, n=20001):
    t = np.linspace(0.0, 1.0, n)
    return box_signed_distance(a[:, None] + t[None, :, None] * (b - a)[:, None], c, h).min(axis=1)


@pytest.mark.parametrize("seed", range(3))
def test_segment_box_distance_is_exact(seed):
    rng = np.random.default_rng(seed)
    a, b = rng.uniform(-0.1, 0.1, (800, 3)), rng.uniform(-0.1, 0.1, (800, 3))
    b[:100, 1] = a[:100, 1]  # some segments parallel to a face
    c, h = rng.uniform(-0.02, 0.02, 3), rng.uniform(0.01, 0.05, 3)
    exact, sampled = segment_box_distance(a, b, c, h), _brute_force(a, b, c, h)
    # The sampled minimum can only be above the true one, by at most half a sample spacing.
    assert np.all(exact <= sampled + 1e-15)
    assert np.all(sampled - exact < 1e-5)
    assert (exact < 0).any() and (exact > 0).any()


@pytest.mark.parametrize("seed", range(3))
def test_segments_clear_decides_as_the_exact_distance(seed):
    """Its bounds only skip work: every decision equals the exact distance's, also for thresholds
    a hair either side of each distance, for long, short and zero-length segments."""
    rng = np.random.default_rng(seed)
    a = rng.uniform(-0.15, 0.15, (3000, 3))
    b = a + rng.uniform(-0.15, 0.15, (3000, 3)) * rng.choice([0.0, 0.05, 1.0], (3000, 1))
    c, h = rng.uniform(-0.02, 0.02, 3), rng.uniform(0.01, 0.05, 3)
    exact = segment_box_distance(a, b, c, h)
    for need in (rng.uniform(-0.05, 0.1, 3000), exact - 1e-9, exact + 1e-9, 0.02):
        np.testing.assert_array_equal(segments_clear(a, b, c, h, need), exact >= need)
    assert segments_clear(a, b, c, h, exact - 1e-9).all() and not segments_clear(a, b, c, h, exact + 1e-9).any()


@pytest.mark.parametrize("seed", range(3))
def test_least_clearance_is_the_least_exact_distance_bit_for_bit(seed):
    """Its bounds only skip work: the same float as the least exact distance less the radii, for
    the arm's capsules along random paths (boxes that move with each sample), and for random
    segments that touch or cross a box."""
    rng = np.random.default_rng(seed)
    for _ in range(30):
        path = np.cumsum(rng.uniform(-0.05, 0.05, (61, 4)), axis=0) + rng.uniform(LOWER_RAD, UPPER_RAD)
        start, end = capsule_segments(np.clip(path, LOWER_RAD, UPPER_RAD))  # (61, capsules, 3)
        centers = rng.uniform(-0.1, 0.25, (2, 1, 1, 3)) + np.linspace(0, 0.1, 61)[None, :, None, None] * rng.normal(size=3)
        halves = rng.uniform(0.02, 0.1, (2, 1, 1, 3))
        exact = (segment_box_distance(start[None], end[None], centers, halves) - CAPSULE_RADII_M).min()
        assert least_clearance_m(start[None], end[None], centers, halves, CAPSULE_RADII_M) == exact
    a = rng.uniform(-0.1, 0.1, (500, 3))
    b = a + rng.uniform(-0.1, 0.1, (500, 3)) * rng.choice([0.0, 0.01, 1.0], (500, 1))
    c, h = rng.uniform(-0.02, 0.02, 3), rng.uniform(0.01, 0.05, 3)
    radius = rng.uniform(0.0, 0.02, 500)
    for k in (1, 7, 500):
        assert least_clearance_m(a[:k], b[:k], c, h, radius[:k]) == (segment_box_distance(a[:k], b[:k], c, h)
                                                                       - radius[:k]).min()
    assert least_clearance_m(a[:0], b[:0], c, h, 0.0) == np.inf


def test_least_clearance_at_large_coordinates_with_nan_and_wide_radii():
    """Its slack grows with the coordinates (rounding there exceeds 1e-9 m); a NaN distance gives
    NaN; radii broadcast against the segments as in the exact expression."""
    start = np.array([[1e8, 1e8, 0.0], [2.9 + 2e-9, 0.0, 0.0]])
    end = np.array([[2.9, 0.0, 0.0], [2.9 + 2e-9, 0.0, 0.0]])
    c, h = np.zeros(3), np.ones(3)
    assert least_clearance_m(start, end, c, h, 0.0) == segment_box_distance(start, end, c, h).min()
    assert np.isnan(least_clearance_m(np.zeros((2, 3)), np.ones((2, 3)), np.array([[5.0, 5, 5], [np.nan, 0, 0]]),
                                      np.full(3, 0.1), 0.0))
    radii = np.array([0.1, 0.2])
    a, b, center = np.zeros(3), np.ones(3), np.full(3, 5.0)
    assert least_clearance_m(a, b, center, np.full(3, 0.1), radii) == (
        segment_box_distance(a, b, center, np.full(3, 0.1)) - radii).min()


def test_torso_clearance_of_known_poses():
    # Arm forward or hanging straight down: the shoulder capsule keeps its 8 mm from the torso.
    assert arm_torso_clearance(np.array([0.0, 0.0, 0.0, 0.1])) == pytest.approx(0.008, abs=1e-9)
    assert arm_torso_clearance(np.array([np.pi / 2, 0.0, 0.0, 0.1])) == pytest.approx(0.008, abs=1e-9)
    # Arm down and rolled fully inwards: into the torso.
    assert arm_torso_clearance(np.array([1.5, 0.31, 0.0, 0.1])) < 0


@pytest.mark.parametrize("n_obstacles", [1, 3])
def test_sampled_scenarios_need_avoidance_and_are_clear_at_both_ends(n_obstacles):
    config = SamplerConfig(n_obstacles=n_obstacles, half_extent_range_m=(0.02, 0.05))
    rng = np.random.default_rng(7)
    t = np.linspace(0.0, 1.0, 101)[:, None]
    for _ in range(20):
        s = sample_scenario(rng, config)
        q0, q1 = np.array(s.start_rad), np.array(s.goal_rad)
        assert np.all((LOWER_RAD <= q0) & (q0 <= UPPER_RAD)) and np.all((LOWER_RAD <= q1) & (q1 <= UPPER_RAD))
        np.testing.assert_allclose(s.goal_m, hand_position(q1), atol=1e-12)
        assert len(s.obstacles) == n_obstacles and all(isinstance(b, Box) for b in s.obstacles)
        centers = np.array([b.center_m for b in s.obstacles])
        halves = np.array([b.half_extents_m for b in s.obstacles])
        assert np.all((halves >= 0.02) & (halves <= 0.05))
        assert arm_box_clearance(np.stack([q0, q1]), centers, halves).min() >= config.clearance_m
        assert arm_torso_clearance(np.stack([q0, q1])).min() >= config.torso_clearance_m
        path = q0 + t * (q1 - q0)
        assert arm_box_clearance(path, centers, halves).min() < 0.0  # the straight path hits a box


def test_sampler_is_seeded():
    a = sample_scenario(np.random.default_rng(3))
    b = sample_scenario(np.random.default_rng(3))
    c = sample_scenario(np.random.default_rng(4))
    assert a == b and a != c


@pytest.mark.parametrize("kwargs, field", [
    ({"n_obstacles": 0}, "n_obstacles"),
    ({"half_extent_range_m": (0.05, 0.02)}, "half_extent_range_m"),
    ({"half_extent_range_m": (0.0, 0.02)}, "half_extent_range_m"),
    ({"clearance_m": -0.01}, "clearance_m"),
    ({"half_extent_range_m": (0.02, 0.3)}, "half_extent_range_m"),
])
def test_sampler_config_rejects_bad_values(kwargs, field):
    with pytest.raises(ValueError, match=field):
        SamplerConfig(**kwargs)


def test_paper_scenario():
    s = paper_scenario()
    assert isinstance(s.obstacles[0], Box)
    assert s.start_rad == PAPER_THETA_INIT_RAD
    np.testing.assert_allclose(s.goal_m, hand_position(np.array(PAPER_THETA_FINAL_RAD)), atol=1e-15)
    box = s.obstacles[0]
    c, h = np.array(box.center_m), np.array(box.half_extents_m)
    # The paper's y-z square: centre (-0.06, 0.10), half side 0.08 * 1.2.
    np.testing.assert_allclose(c[1:], [-0.06, 0.10])
    np.testing.assert_allclose(h[1:], [0.096, 0.096])
    ends = np.array([PAPER_THETA_INIT_RAD, PAPER_THETA_FINAL_RAD])
    assert arm_box_clearance(ends, c, h).min() >= 0.01
    t = np.linspace(0.0, 1.0, 81)[:, None]
    path = ends[0] + t * (ends[1] - ends[0])
    assert box_signed_distance(hand_position(path), c, h).min() < -0.01  # the hand's straight path crosses it


def test_ik_reaches_sampled_targets():
    rng = np.random.default_rng(5)
    for q in rng.uniform(LOWER_RAD, UPPER_RAD, size=(30, 4)):
        q_ik, err = solve_hand_ik(hand_position(q))
        assert err < 1e-3
        assert np.all((LOWER_RAD <= q_ik) & (q_ik <= UPPER_RAD))
    _, err = solve_hand_ik(np.array([0.5, 0.0, 0.0]))  # 0.5 m away: out of reach
    assert err > 0.2
