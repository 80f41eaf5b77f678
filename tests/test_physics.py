"""The simulation's guarantees: the servos hold still, the limits hold, collisions are exact; option validation."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import nao_reach_env  # noqa: F401  (registers the env)
from nao_reach_env.benchmark import (EXCURSION_BOUND_RAD, HOLD_DRIFT_RAD, HOLD_SPEED_RAD_S, SPEED_RATIO_BOUND,
                                     hold_drift, limits_stress, stress_action)
from nao_reach_env.box import Box
from nao_reach_env.geometry import arm_box_clearance, arm_torso_clearance
from nao_reach_env.kinematics import hand_position
from nao_reach_env.motion import BoxMotion, box_center_at, motion_from_options, sample_motions
from nao_reach_env.observation import MAX_BOX_HALF_EXTENT_M, WORKSPACE_HIGH_M, WORKSPACE_LOW_M
from nao_reach_env.robot_spec import TORSO_CLEARANCE_M
from nao_reach_env.scenarios import SamplerConfig, sample_scenario, scenario_from_options
from nao_reach_env.simulation import ArmSimulation


def test_zero_command_holds_the_arm_from_1000_starts():
    """After 0.2 s of zero actions no joint moves faster than 0.002 rad/s, nor drifts 0.001 rad over 2 s."""
    result = hold_drift(seeds=tuple(range(1000)))
    assert result["starts"] == 1000 and result["settle_s"] == pytest.approx(0.2) and result["held_s"] == pytest.approx(2.0)
    assert (HOLD_SPEED_RAD_S, HOLD_DRIFT_RAD) == (0.002, 0.001)
    assert result["drifting"] == 0, result["drifting_seeds"]
    assert result["max_speed_rad_s"] <= 0.002 and result["max_drift_rad"] <= 0.001


def test_velocity_motors_do_not_hold_the_arm():
    """The check can fail: PyBullet's velocity motors let the arm creep from some of the same starts."""
    result = hold_drift(seeds=tuple(range(40)), sim_options={"control": "velocity"})
    assert result["drifting"] > 0 and result["max_speed_rad_s"] > HOLD_SPEED_RAD_S


def test_limits_hold_over_200000_steps_of_random_bang_bang_and_alternating_actions():
    """Collision steps excluded: measured speed <= 1.02 x the published limit, excursion <= 0.005 rad."""
    result = limits_stress(steps=100_000, seeds=(1, 2))
    assert result["steps"] == 200_000
    assert result["steps_without_collision"] > 150_000
    assert (SPEED_RATIO_BOUND, EXCURSION_BOUND_RAD) == (1.02, 0.005)
    assert result["max_speed_ratio"] <= 1.02, result
    assert result["max_excursion_rad"] <= 0.005, result
    assert result["max_command_ratio"] <= 0.95 + 1e-12
    assert result["max_mean_speed_ratio"] <= 1.02, result


@pytest.mark.parametrize("margin_m", [0.001, 0.005, 0.02, 0.05])
def test_collision_is_flagged_whenever_the_exact_clearance_is_below_the_margin(margin_m):
    env = gym.make("NaoReachBox-v0", terminate_on_collision=False, collision_margin_m=margin_m,
                   clearance_m=max(0.02, margin_m + 0.001)).unwrapped
    rng = np.random.default_rng(int(margin_m * 1e4))
    near = flagged_far = 0
    sign = np.ones(4)
    try:
        for episode in range(30):
            env.reset(seed=episode)
            for k in range(60):
                if k % 20 == 0:
                    sign = np.sign(rng.uniform(-1.0, 1.0, 4))
                obs, _, _, _, info = env.step(stress_action((k // 20) % 3, k, rng, sign))
                q = np.asarray(env.sim.joint_state()[0])  # the observation's q, in full precision
                box = env.sim.obstacles[0]
                box_clear = float(arm_box_clearance(q, box.center, box.half_extents)[0])
                torso_clear = float(arm_torso_clearance(q))
                torso_margin = min(margin_m, TORSO_CLEARANCE_M)  # the torso's own cap
                if box_clear < margin_m or torso_clear < torso_margin:
                    near += 1
                    assert info["collision"], (episode, k, box_clear, torso_clear)
                    if box_clear < margin_m:
                        assert any(pair.endswith("-box0") for pair in info["collision_pairs"])
                elif info["collision"]:
                    flagged_far += 1  # closer than the margin at an earlier substep only
                # The instantaneous query agrees with the exact clearance both ways.
                now: dict[str, float] = {}
                for c in env.sim.contacts(margin_m):
                    now[c.other] = min(now.get(c.other, np.inf), c.distance_m)
                assert ("box0" in now) == (box_clear < margin_m)
                assert ("torso" in now) == (torso_clear < torso_margin)
                if "box0" in now and box_clear > 0:
                    assert now["box0"] == pytest.approx(box_clear, abs=1e-9)
    finally:
        env.close()
    assert near > 20  # the runs come close often enough for the check to bite
    assert flagged_far < near


def test_collision_margin_beyond_the_contact_threshold_is_honoured():
    """A box 3 cm from the arm is a collision at a 5 cm margin and not at 2 cm."""
    q = np.array([0.0, -0.3, 0.0, 0.3])
    hand = hand_position(q)
    half = np.array([0.02, 0.02, 0.02])
    center = None
    for shift in np.linspace(0.05, 0.2, 3001):
        center = hand + np.array([0.0, 0.0, -shift])
        if arm_box_clearance(q, center, half)[0] >= 0.03:
            break
    clearance = float(arm_box_clearance(q, center, half)[0])
    assert 0.03 <= clearance < 0.0301
    sim = ArmSimulation()
    try:
        sim.set_obstacles([Box(tuple(center), tuple(half))])
        sim.reset_arm(q)
        assert not [c for c in sim.contacts(0.02) if c.other == "box0"]
        hits = [c for c in sim.contacts(0.05) if c.other == "box0"]
        assert hits and min(c.distance_m for c in hits) == pytest.approx(clearance, abs=1e-9)
    finally:
        sim.close()


def test_position_servo_tracks_a_constant_command():
    sim = ArmSimulation()
    try:
        q0 = np.array([0.0, -0.5, 0.0, 0.5])
        sim.reset_arm(q0)
        for _ in range(25):
            sim.step([0.0, 0.0, 0.0, 0.4], 0.005)
        q, qd = sim.joint_state()
        assert qd[3] == pytest.approx(0.4, abs=0.01)
        assert q[3] - q0[3] == pytest.approx(0.4 * 0.5, abs=0.02)
        assert np.allclose(q[:3], q0[:3], atol=2e-3)
    finally:
        sim.close()


def test_sim_options_are_validated():
    for kwargs, field in (({"control": "torque"}, "control"), ({"position_gain": 0.0}, "position_gain"),
                          ({"solver_iterations": 0}, "solver_iterations"), ({"substeps": 0}, "substeps")):
        with pytest.raises(ValueError, match=field):
            ArmSimulation(**kwargs)


# ---------------------------------------------------------------- validation of reset options
_START = [0.3, -0.3, 0.2, 0.5]


@pytest.mark.parametrize("options, message", [
    ({"goal": [-0.015, 0.0, 0.0]}, r"options\['goal'\]=\[-0.015, 0.0, 0.0\] lies inside the torso"),
    ({"goal": [0.0, 0.0, 0.7]}, r"options\['goal'\]=\[0.0, 0.0, 0.7\] lies outside the workspace"),
    ({"start": _START, "obstacles": [{"center": [100.0, 0.0, 0.0], "half_extents": [0.02, 0.02, 0.02]}]},
     r"options\['obstacles'\]\[0\]\['center'\]=\[100.0, 0.0, 0.0\] lies outside the workspace"),
    ({"start": _START, "obstacles": [{"center": [0.3, -0.3, 0.3], "half_extents": [0.3, 0.02, 0.02]}]},
     r"options\['obstacles'\]\[0\]\['half_extents'\]=\[0.3, 0.02, 0.02\] exceeds the largest half extent 0.25"),
])
def test_bad_options_are_rejected_before_drawing(options, message):
    rng = np.random.default_rng(5)
    before = rng.bit_generator.state
    with pytest.raises(ValueError, match=message):
        scenario_from_options(options, rng, SamplerConfig(), 0.005)
    assert rng.bit_generator.state == before


def test_options_at_the_workspace_edge_are_accepted():
    q1 = np.array([-0.4, -0.8, 0.6, 1.0])
    box = {"center": list(WORKSPACE_HIGH_M), "half_extents": [MAX_BOX_HALF_EXTENT_M] * 3}
    s = scenario_from_options({"start": _START, "goal": hand_position(q1), "obstacles": [box]},
                              np.random.default_rng(0), SamplerConfig(), 0.005)
    assert isinstance(s.obstacles[0], Box) and s.obstacles[0].center_m == tuple(WORKSPACE_HIGH_M)


def test_sampled_scenarios_and_motions_stay_in_the_workspace():
    rng = np.random.default_rng(0)
    low, high = np.asarray(WORKSPACE_LOW_M), np.asarray(WORKSPACE_HIGH_M)
    for _ in range(30):
        s = sample_scenario(rng, SamplerConfig(n_obstacles=2))
        assert all(isinstance(b, Box) for b in s.obstacles)
        assert np.all((np.asarray(s.goal_m) >= low) & (np.asarray(s.goal_m) <= high))
        ends = np.array([s.start_rad, s.goal_rad])
        # Fast, long motions: the sampler must shrink them to stay inside.
        motions = sample_motions(rng, s.obstacles, ends, (5.0, 10.0), 2.0, 0.02, "constant")
        for box, motion in zip(s.obstacles, motions):
            for t in np.linspace(0.0, 2.0, 41):
                c = box_center_at(box, motion, t)
                assert np.all((c >= low - 1e-12) & (c <= high + 1e-12)), (c, motion)


def test_a_motion_leaving_the_workspace_is_rejected():
    box = Box((0.25, -0.3, -0.2), (0.02, 0.02, 0.02))
    start = np.array(_START)
    ok = motion_from_options([{"velocity_m_s": [0.0, 0.0, 0.05], "amplitude_m": 0.05}], (box,), start)
    assert ok == (BoxMotion((0.0, 0.0, 1.0), 0.05, 0.05, 0.0),)
    with pytest.raises(ValueError, match=r"options\['motion'\]\[0\].*leaves the workspace"):
        motion_from_options([{"velocity_m_s": [1.0, 0.0, 0.0], "amplitude_m": 11.5}], (box,), start)


def _replay_stress_episode(seed: int, episode: int, options: dict,
                           sim_options: dict | None = None) -> list[tuple[bool, np.ndarray, np.ndarray]]:
    """Episode ``episode`` of `limits_stress`'s seed ``seed`` (its actions), on the scenario ``options``.

    Per step: whether it had a collision, the excursion past the position limits (rad, per joint)
    and the mean speed over the control period over the limit (per joint).
    """
    from nao_reach_env.robot_spec import LOWER_RAD, MAX_SPEED_RAD_S, UPPER_RAD

    rng, sign, actions = np.random.default_rng(seed), np.ones(4), []
    for k in range(100 * (episode + 1)):
        if k % 20 == 0:
            sign = np.sign(rng.uniform(-1.0, 1.0, 4))
        actions.append(stress_action((k // 20) % 3, k, rng, sign))
    from nao_reach_env.benchmark import _make

    env = _make(sim_options, terminate_on_collision=False)
    rows = []
    try:
        obs, _ = env.reset(seed=0, options=options)
        q_prev = obs["observation"][:4].astype(float)
        for a in actions[100 * episode:]:
            obs, _, _, _, info = env.step(a)
            q = obs["observation"][:4].astype(float)
            rows.append((bool(info["collision"]), np.maximum(q - UPPER_RAD, LOWER_RAD - q),
                         np.abs(q - q_prev) / MAX_SPEED_RAD_S / env.control_dt_s))
            q_prev = q
    finally:
        env.close()
    return rows


def test_a_joint_an_impact_pushed_past_its_limit_is_back_inside_on_the_first_free_step():
    """The wrist hits a box and pushes RElbowYaw 0.05 rad past its lower limit; once free, it is inside.

    With 50 solver iterations (this impact is milder with the default 100).
    """
    options = {"start": [1.6669689526851332, -0.8441124864334806, -1.1773842462244886, 1.4010550705475031],
               "goal": [0.07095574574133917, -0.25874256018459124, 0.23260839883626422],
               "obstacles": [{"center": [0.09929024654713368, -0.2367875726537745, 0.005819579111620218],
                              "half_extents": [0.03291522440455984, 0.02262917345957351, 0.039758226547618694]}]}
    rows = _replay_stress_episode(1, 912, options, {"solver_iterations": 50})
    hit = [past[2] for collision, past, _ in rows if collision]
    free = [float(past.max()) for collision, past, _ in rows if not collision]
    assert max(hit) > 0.03  # the impact does push the joint well past its limit
    assert max(free) <= EXCURSION_BOUND_RAD, max(free)


def test_a_joint_at_its_speed_cap_stays_under_the_limit_while_another_joint_reverses():
    """Freed from a wrist-box contact, RShoulderPitch runs at 0.95 x its limit while RShoulderRoll flips.

    With too few solver iterations the motors' speed caps are not met: it reached 1.035 x its
    limit on average over a control period.
    """
    options = {"start": [-1.268713645310944, -1.264209217489723, -0.685685108514946, 1.1495091489892235],
               "goal": [0.051152933823307836, -0.12377074775362086, -0.08046652969732507],
               "obstacles": [{"center": [0.14893429253114235, -0.1793492480387775, 0.05158449609438801],
                              "half_extents": [0.034384346962028044, 0.027686451072307192, 0.030397392710208797]}]}
    rows = _replay_stress_episode(2, 438, options)
    free = [float(mean_speed.max()) for collision, _, mean_speed in rows if not collision]
    assert any(collision for collision, _, _ in rows)
    assert max(free) > 0.94  # the joint does run near its command's limit
    assert max(free) <= SPEED_RATIO_BOUND, max(free)


def test_a_large_margin_still_lets_the_arm_move_past_the_torso():
    """At a 5 cm margin the torso counts at 6 mm: sampled starts are not collisions with it."""
    env = gym.make("NaoReachBox-v0", collision_margin_m=0.05, clearance_m=0.06)
    try:
        for seed in range(10):
            _, info = env.reset(seed=seed)
            assert not any(pair.endswith("-torso") for pair in info["collision_pairs"]), (seed, info)
    finally:
        env.close()
